"""The hardened command surface of the daemon's ZenohApi (issue 12), over real Zenoh sessions on loopback:
payload size and JSON depth limits before parsing, every exception answered, a per-client rate limit and an
in-flight bound with bounded memory, abort never limited, and squatters reported instead of fatal."""

from __future__ import annotations

import asyncio
import contextlib
import json
import socket
from collections.abc import AsyncIterator
from datetime import UTC, datetime

import pytest
import zenoh

from smartweldd.adapters.zenoh_client import ZenohClient
from smartweldd.adapters.zenoh_server import RateLimiter, ZenohApi
from smartweldd.adapters.zenoh_session import session_config
from smartweldd.api.keys import CellKeys
from smartweldd.api.models import COMMANDS, Command, Reply, Status, json_depth, parse_command
from smartweldd.config import ZenohConfig
from smartweldd.errors import BadInputError

KEYS = CellKeys("smartweld", "cell1")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Handler:
    """Answers every command; ``crash`` makes it raise a bug; records what it was asked."""

    def __init__(self) -> None:
        self.received: list[str] = []
        self.crash: BaseException | None = None

    async def __call__(self, cmd: Command) -> Reply:
        self.received.append(cmd.NAME)
        if self.crash is not None:
            raise self.crash
        return Reply(command=cmd.NAME, message="done")


def cfg(port: int, **kw: object) -> ZenohConfig:
    return ZenohConfig(mode="router", listen=[f"tcp/127.0.0.1:{port}"], status_heartbeat_s=0.1,
                       **kw)  # type: ignore[arg-type]


@pytest.fixture
async def served() -> AsyncIterator[tuple[ZenohApi, Handler, int]]:
    port = free_port()
    handler = Handler()
    async with ZenohApi(cfg(port, rate_limit_per_s=5.0, rate_burst=10), "cell1", handler) as api:
        api.publish_status(Status(cell_id="cell1", state="idle", since=datetime.now(UTC), controller_link="up"))
        yield api, handler, port


def client(port: int, **kw: object) -> ZenohClient:
    return ZenohClient([f"tcp/127.0.0.1:{port}"], cell_id="cell1", timeout_s=5.0, **kw)  # type: ignore[arg-type]


# ------------------------------------------------------------------------------------ before parsing

def test_json_depth_is_counted_without_recursion() -> None:
    deep = "[" * 100_000 + "]" * 100_000
    assert json_depth(deep, 16) == 17  # stops counting past the limit: one pass, no RecursionError
    assert json_depth('{"a": "[[[[[[", "b": [1, [2]]}', 16) == 3  # brackets inside strings do not count
    assert json_depth('{"a": "\\\\"}', 16) == 1
    with pytest.raises(BadInputError, match="nested deeper than 16"):
        parse_command("set_pattern", '{"workpieces": ' + deep + "}")
    parse_command("set_pattern", {"workpieces": [{"x_mm": 1, "y_mm": 2, "rz_deg": 3}]}.__repr__()
                  .replace("'", '"'))  # the deepest real request (3) passes


async def test_a_deeply_nested_payload_is_answered_on_every_command(served: tuple[ZenohApi, Handler, int]) -> None:
    # issue 12: 100 000-deep JSON got no reply on all 8 commands (a RecursionError in a task nobody awaited)
    _api, handler, port = served
    deep = ("[" * 100_000 + "]" * 100_000).encode()  # 200 kB: over the size limit
    deep_small = ('{"a": ' + "[" * 20_000 + "]" * 20_000 + "}").encode()  # 40 kB: under it, too deep
    async with client(port, subscribe=False) as c:
        for name in COMMANDS:
            answer = await c.command(name, deep)
            assert answer["ok"] is False and answer["error"]["code"] == "invalid_request", (name, answer)
            assert "over the limit" in answer["error"]["reason"]
            answer = await c.command(name, deep_small)
            assert answer["ok"] is False and answer["error"]["code"] == "invalid_request", (name, answer)
            assert "nested deeper than 16" in answer["error"]["reason"]
    assert handler.received == []  # refused before parsing: nothing reached the cell


async def test_an_oversized_payload_is_refused_before_parsing(served: tuple[ZenohApi, Handler, int]) -> None:
    _api, handler, port = served
    big = json.dumps({"params": {f"k{i}": 1.0 for i in range(20_000)}}).encode()  # ~200 kB
    async with client(port, subscribe=False) as c:
        answer = await c.command("reprocess", big)
    assert answer["error"]["code"] == "invalid_request" and "over the limit of 65536" in answer["error"]["reason"]
    assert handler.received == []


@pytest.mark.parametrize("bug", [RecursionError("deep"), ZeroDivisionError("x"), KeyError("k")])
async def test_every_exception_in_a_command_becomes_an_error_reply(served: tuple[ZenohApi, Handler, int],
                                                                   bug: BaseException) -> None:
    _api, handler, port = served
    handler.crash = bug
    async with client(port, subscribe=False) as c:
        answer = await c.command("home")
        assert answer["ok"] is False and answer["error"]["code"] == "internal"
        assert type(bug).__name__ in answer["error"]["reason"]
        handler.crash = None
        assert (await c.command("home"))["ok"] is True  # the API lives on


# ------------------------------------------------------------------------------------- rate and bound

def test_rate_limiter_buckets_per_client_and_command_with_bounded_memory() -> None:
    now = [0.0]
    lim = RateLimiter(5.0, 10, max_clients=100, clock=lambda: now[0])
    assert sum(lim.allow("a", "get_movelist") for _ in range(50)) == 10  # the burst, then refused
    assert lim.allow("b", "get_movelist") and lim.allow("a", "get_status")  # others are untouched
    now[0] += 1.0
    assert sum(lim.allow("a", "get_movelist") for _ in range(50)) == 5  # refilled at 5/s
    for i in range(10_000):  # made-up client ids cannot grow memory
        lim.allow(f"forged-{i}", "home")
    assert len(lim) == 100


async def test_a_flood_gets_errors_while_status_and_abort_keep_flowing(
        served: tuple[ZenohApi, Handler, int]) -> None:
    # issue 12: get_movelist at 1000/s answered 1529 of 8849 and the daemon's RSS grew by 150 MB
    api, handler, port = served
    loop = asyncio.get_running_loop()
    answers: asyncio.Queue[bytes] = asyncio.Queue()
    n = 2000
    async with client(port) as watcher:
        await watcher.next_event(topics=["status"], timeout_s=5.0)
        with zenoh.open(session_config("client", connect=[f"tcp/127.0.0.1:{port}"])) as flooder:
            def on_reply(reply: zenoh.Reply) -> None:  # Zenoh thread
                body = reply.ok.payload.to_bytes() if reply.ok is not None else reply.err.payload.to_bytes()
                loop.call_soon_threadsafe(answers.put_nowait, body)

            for _ in range(n):  # fire and forget: nothing waits for an answer before the next query
                flooder.get(KEYS.cmd("get_movelist"), zenoh.handlers.Callback(on_reply, indirect=False),
                            payload=b"{}", timeout=10.0)
            inflight_max = len(api.commands.tasks)
            # meanwhile the watcher still sees heartbeats and may abort
            beats = [await watcher.next_event(topics=["status"], timeout_s=5.0) for _ in range(3)]
            assert all(isinstance(b.payload, Status) for b in beats)
            assert (await watcher.command("abort"))["ok"] is True
            got = [json.loads(await asyncio.wait_for(answers.get(), 10.0)) for _ in range(n)]
    codes = [a["error"]["code"] if not a["ok"] else "ok" for a in got]
    assert len(got) == n  # every query was answered, none left hanging
    assert codes.count("ok") <= 10 + 5 * 10 and codes.count("ok") >= 10  # the burst (plus refill), no more
    assert set(codes) <= {"ok", "rate_limited", "busy"} and codes.count("rate_limited") > n // 2
    assert inflight_max <= api.cfg.max_inflight
    assert handler.received.count("get_movelist") == codes.count("ok") and "abort" in handler.received


# ------------------------------------------------------------------------------------------ squatters

async def test_a_squatted_token_is_reported_and_the_daemon_starts() -> None:
    # issue 12: declaring the cell's liveliness token first made the daemon exit with 4 in 3 of 5 starts
    port = free_port()
    plant = session_config("router", listen=[f"tcp/127.0.0.1:{port}"])
    with zenoh.open(plant), zenoh.open(session_config("client", connect=[f"tcp/127.0.0.1:{port}"])) as squatter:
        token = squatter.liveliness().declare_token(KEYS.alive)
        fake_pub = squatter.declare_publisher(KEYS.status)
        daemon_cfg = ZenohConfig(mode="client", listen=[], connect=[f"tcp/127.0.0.1:{port}"])
        for _ in range(3):  # every start, not most
            async with ZenohApi(daemon_cfg, "cell1", Handler()) as api:
                alert = await api.wait_for_alert("holds smartweld/cell1/alive")
                assert "squatter" in alert
                for _ in range(50):  # until the daemon's watch is routed to the squatter (declarations travel)
                    fake_pub.put(b'{"cell_id": "cell1"}')
                    with contextlib.suppress(TimeoutError):
                        await api.wait_for_alert("a foreign session publishes on smartweld/cell1/status",
                                                 timeout_s=0.1)
                        break
                assert any("publishes on smartweld/cell1/status" in a for a in api.alerts)
                api.publish_status(Status(cell_id="cell1", state="idle", since=datetime.now(UTC),
                                          controller_link="up"))
                async with client(port) as hmi:  # the HMI is told, in the status itself
                    ev = await hmi.wait_for(lambda e: e.topic == "status" and isinstance(e.payload, Status)
                                            and bool(e.payload.alerts), timeout_s=5.0)
                    assert any("alive" in a for a in ev.payload.alerts)  # type: ignore[union-attr]
                    assert (await hmi.command("get_status"))["ok"] is True  # and it still serves
        token.undeclare()


async def test_a_crashing_background_task_is_noticed_not_lost() -> None:
    # every task of the API runs in its TaskGroup: a bug in the heartbeat ends the API with that error
    port = free_port()
    api = ZenohApi(cfg(port), "cell1", Handler())

    async def broken() -> None:
        raise RuntimeError("heartbeat bug")

    api._heartbeat_loop = broken  # type: ignore[method-assign]
    with pytest.raises(BaseExceptionGroup) as ei:
        async with api:
            await asyncio.sleep(5.0)  # cancelled by the group as soon as the task fails
    assert ei.group_contains(RuntimeError, match="heartbeat bug")
