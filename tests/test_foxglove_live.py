"""The live Foxglove view (``[foxglove] live = true``): a WebSocket client on 127.0.0.1, speaking the Foxglove
WebSocket protocol as the Foxglove app does, sees the channels of the MCAP file while a simulated cycle runs,
and every foxglove.* message it gets is valid against the official schemas (as the file's are)."""

from __future__ import annotations

import asyncio
import json
import socket
import struct
from collections import defaultdict
from pathlib import Path
from typing import Any

import aiohttp
import jsonschema
import pytest

from smartweldd.adapters.foxglove_live import LiveView
from smartweldd.adapters.mcap import SCHEMAS, TOPICS
from smartweldd.commands.demo_cycle import sim_cell
from smartweldd.config import Config, FoxgloveConfig
from smartweldd.errors import ConfigError
from tests.test_foxglove_schemas import OFFICIAL, sim_cycle_config

SUBPROTOCOL = "foxglove.sdk.v1"  # what foxglove-sdk 0.30 accepts (the older foxglove.websocket.v1 it does not)
_MESSAGE_DATA = 0x01  # binary opcode: u32 subscription id, u64 log time (ns), payload


class Viewer:
    """A minimal Foxglove WebSocket client: reads the advertised channels, subscribes by topic, and collects
    every message per topic as (log time ns, decoded JSON)."""

    def __init__(self, ws: aiohttp.ClientWebSocketResponse) -> None:
        self.ws = ws
        self.channels: dict[str, dict[str, Any]] = {}
        self.got: dict[str, list[tuple[int, Any]]] = defaultdict(list)
        self._sub_topic: dict[int, str] = {}
        self.arrived = asyncio.Event()

    async def subscribe(self, topics: list[str], timeout_s: float = 10.0) -> None:
        async with asyncio.timeout(timeout_s):
            while not set(topics) <= set(self.channels):
                await self._receive_one()
        subs = []
        for i, topic in enumerate(topics, start=len(self._sub_topic) + 1):
            self._sub_topic[i] = topic
            subs.append({"id": i, "channelId": self.channels[topic]["id"]})
        await self.ws.send_str(json.dumps({"op": "subscribe", "subscriptions": subs}))

    async def _receive_one(self) -> None:
        msg = await self.ws.receive()
        if msg.type == aiohttp.WSMsgType.TEXT:
            body = json.loads(msg.data)
            if body.get("op") == "advertise":
                self.channels.update({ch["topic"]: ch for ch in body["channels"]})
        elif msg.type == aiohttp.WSMsgType.BINARY:
            data = bytes(msg.data)
            assert data[0] == _MESSAGE_DATA, data[:1]
            sub, ns = struct.unpack_from("<IQ", data, 1)
            self.got[self._sub_topic[sub]].append((ns, json.loads(data[13:])))
            self.arrived.set()
        else:
            raise ConnectionError(f"the live view closed the WebSocket: {msg.type!r} {msg.data!r}")

    async def until(self, done: Any, timeout_s: float) -> None:
        """Receive until ``done()`` holds, at most ``timeout_s`` (a bound, not a measurement)."""
        async with asyncio.timeout(timeout_s):
            while not done():
                await self._receive_one()


def _live_config(tmp_path: Path) -> Config:
    cfg = sim_cycle_config(tmp_path)
    return cfg.model_copy(update={"foxglove": FoxgloveConfig(live=True, port=0)})


def _assert_valid(viewer: Viewer) -> int:
    """Every foxglove.* message the viewer got validates; the advertised schemas are the official ones."""
    n = 0
    for topic, msgs in viewer.got.items():
        ch = viewer.channels[topic]
        assert ch["schemaName"] == TOPICS[topic] and ch["encoding"] == "json" \
            and ch["schemaEncoding"] == "jsonschema", ch
        assert json.loads(ch["schema"]) == SCHEMAS[TOPICS[topic]]
        if not TOPICS[topic].startswith("foxglove."):
            continue
        validator = jsonschema.Draft202012Validator(OFFICIAL[TOPICS[topic]])
        for _ns, body in msgs:
            errors = sorted(validator.iter_errors(body), key=str)
            assert not errors, f"{topic}: {errors[0].message} at {list(errors[0].absolute_path)}"
            n += 1
    return n


def test_the_live_view_is_off_by_default_and_on_loopback() -> None:
    cfg = Config()
    assert cfg.foxglove.live is False and cfg.foxglove.host == "127.0.0.1" and cfg.foxglove.port == 8765


async def test_a_subscriber_gets_what_was_tapped_before_it_came() -> None:
    """The tap's bytes reach a viewer unchanged, and a once-per-demonstration topic (the program scene) is
    sent again to a viewer that subscribes after it was written."""
    view = LiveView(FoxgloveConfig(live=True, port=0))
    scene = {"deletions": [], "entities": []}
    async with view, aiohttp.ClientSession() as http, \
            http.ws_connect(f"ws://127.0.0.1:{view.port}", protocols=(SUBPROTOCOL,)) as ws:
        assert ws.protocol == SUBPROTOCOL
        view.tap("/scene/program", 1_000_000_002, json.dumps(scene).encode())
        viewer = Viewer(ws)
        await viewer.subscribe(["/scene/program"])
        await viewer.until(lambda: bool(viewer.got["/scene/program"]), timeout_s=10.0)
    assert viewer.got["/scene/program"] == [(1_000_000_002, scene)]
    assert set(viewer.channels) == set(TOPICS)
    assert _assert_valid(viewer) == 1


async def test_a_port_in_use_is_a_config_error_naming_the_keys() -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        view = LiveView(FoxgloveConfig(live=True, port=taken.getsockname()[1]))
        with pytest.raises(ConfigError, match=r"foxglove\.port.*in use"):
            async with view:
                pass


@pytest.mark.slow
async def test_a_viewer_sees_tf_and_the_scene_during_a_sim_cycle(tmp_path: Path) -> None:
    cfg = _live_config(tmp_path)
    async with sim_cell(cfg, data_dir=str(tmp_path)) as (_sim, daemon), aiohttp.ClientSession() as http:
        live = daemon.recorder.live
        assert live is not None and live.cfg.host == "127.0.0.1"
        async with http.ws_connect(f"ws://127.0.0.1:{live.port}", protocols=(SUBPROTOCOL,)) as ws:
            viewer = Viewer(ws)
            await viewer.subscribe(["/tf", "/scene/program", "/demo/joints", "/log", "/cell/transitions"])

            def executing_seen() -> bool:
                return any(body["to"] == "executing" for _ns, body in viewer.got["/cell/transitions"])

            def tf_after_scene() -> bool:  # the execution, outside any file: the torch keeps moving
                scene = viewer.got["/scene/program"]
                return bool(scene) and sum(ns > scene[0][0] for ns, _ in viewer.got["/tf"]) >= 20

            await viewer.until(lambda: executing_seen() and tf_after_scene(), timeout_s=90.0)
        # a viewer that opens later (during execution) still gets the program, once, as it subscribes
        async with http.ws_connect(f"ws://127.0.0.1:{live.port}", protocols=(SUBPROTOCOL,)) as ws2:
            late = Viewer(ws2)
            await late.subscribe(["/scene/program"])
            await late.until(lambda: bool(late.got["/scene/program"]), timeout_s=10.0)
    assert late.got["/scene/program"][-1][1] == viewer.got["/scene/program"][-1][1]
    entities = viewer.got["/scene/program"][-1][1]["entities"]
    assert entities and all(e["frame_id"] == "base" for e in entities)
    # the recording's samples came through the file's tap: the joint plots had them as they happened
    assert len(viewer.got["/demo/joints"]) > 100 and len(viewer.got["/log"]) >= 3
    assert _assert_valid(viewer) >= len(viewer.got["/tf"]) > 100
    assert _assert_valid(late) >= 1


async def test_two_views_in_one_process_do_not_share_channels() -> None:
    """Each view has its own SDK context (two daemons in one process serve two views): a message tapped into
    one never reaches a viewer of the other."""
    scene = {"deletions": [], "entities": []}
    a, b = LiveView(FoxgloveConfig(live=True, port=0)), LiveView(FoxgloveConfig(live=True, port=0))
    async with a, b, aiohttp.ClientSession() as http, \
            http.ws_connect(f"ws://127.0.0.1:{b.port}", protocols=(SUBPROTOCOL,)) as ws:
        assert a.port != b.port
        a.tap("/scene/program", 1, json.dumps(scene).encode())  # latched in a only
        viewer = Viewer(ws)
        await viewer.subscribe(["/scene/program", "/log"])
        b.tap("/scene/diagnostics", 2, json.dumps(scene).encode())  # not subscribed: must not arrive
        b.tap("/scene/program", 3, json.dumps(scene).encode())
        await viewer.until(lambda: bool(viewer.got["/scene/program"]), timeout_s=10.0)
    # (b's own message may come twice: live, and again as the latched copy if it raced the subscription)
    assert {m[0] for m in viewer.got["/scene/program"]} == {3} and "/scene/diagnostics" not in viewer.got
