"""The HMI's pure parts and its server without a browser: button enablement from the state machine's table,
the program view, the history's file gate, and the HTTP routes on a real socket (no daemon behind it)."""

from __future__ import annotations

import asyncio
import dataclasses
import json
from pathlib import Path

import aiohttp
import numpy as np
import pytest

from smartweldd.adapters.pattern_io import load_pattern
from smartweldd.api.models import CELL_STATES
from smartweldd.cell import machine as m
from smartweldd.commands.demo_cycle import free_port
from smartweldd.config import Config, parse_config
from smartweldd.hmi import history
from smartweldd.hmi.bridge import CellBridge, daemon_endpoints
from smartweldd.hmi.buttons import BUTTON_EVENTS, button_states
from smartweldd.hmi.server import make_app
from smartweldd.hmi.view import program_view, review_entries
from smartweldd.movelist import MoveList
from smartweldd.pipeline.pattern import Pattern, WorkpiecePose, first_off_table
from smartweldd.pipeline.process import process
from smartweldd.sim.demo import demo_for_scenario

REPO = Path(__file__).resolve().parents[1]


# ---------------------------------------------------------------------------------------------- buttons
def test_every_state_offers_abort_and_only_what_the_table_accepts() -> None:
    for state in CELL_STATES:
        for link_up in (True, False):
            for has_ml in (True, False):
                b = button_states(state, link_up=link_up, has_movelist=has_ml)
                assert b["abort"] is None
                for name, event in BUTTON_EVENTS.items():
                    rule = m.TABLE[(m.State(state), type(event))]
                    if isinstance(rule, str) and name != "abort":
                        assert b[name] == rule  # refused outright in this state: disabled, with the reason


def test_buttons_in_the_states_an_operator_meets() -> None:
    idle = button_states("idle", link_up=True, has_movelist=False)
    assert idle["execute"] == "no move list is waiting for confirmation" and idle["discard"] == "nothing to discard"
    assert idle["home"] is None
    ready = button_states("ready", link_up=True, has_movelist=True)
    assert all(ready[k] is None for k in ("execute", "home", "discard", "reprocess", "set_pattern"))
    assert button_states("ready", link_up=False, has_movelist=True)["execute"] == "the controller link is down"
    executing = button_states("executing", link_up=True, has_movelist=True)
    assert [k for k, v in executing.items() if v is None] == ["abort"]
    fault = button_states("fault", link_up=True, has_movelist=False)
    assert fault["home"] is None and fault["discard"] is None and fault["execute"] is not None


# ------------------------------------------------------------------------------------------------- view
@pytest.fixture(scope="module")
def three_workpieces() -> MoveList:
    rec = demo_for_scenario("open", 1, rate_hz=250.0)
    return process(rec, load_pattern(REPO / "config" / "pattern-sim.json"), Config()).movelist


def test_program_view_draws_every_move_and_marks_every_workpiece(three_workpieces: MoveList) -> None:
    ml = three_workpieces
    v = program_view(ml, Config(), "demo-1")
    assert v["workpieces"] == 3 and len(v["moves"]) == len(ml.moves)
    assert [mv["kind"] for mv in v["moves"]] == [mv.kind for mv in ml.moves]
    assert all(len(mv["points_mm"]) >= 2 for mv in v["moves"])
    assert [mk["workpiece"] for mk in v["marks"]] == [1, 2, 3]
    for mk in v["marks"]:
        assert abs(mk["dir"][0] ** 2 + mk["dir"][1] ** 2 - 1.0) < 1e-3
    # workpiece 3 is rotated by 90 deg (config/pattern-sim.json): its welding direction turns with it
    d1, d3 = v["marks"][0]["dir"], v["marks"][2]["dir"]
    assert abs(d1[0] * d3[0] + d1[1] * d3[1]) < 0.2
    lo, hi = v["j6"]["limits_deg"]
    j_lo, j_hi = v["j6"]["range_deg"]
    assert v["j6"]["margin_deg"] == pytest.approx(min(j_lo - lo, hi - j_hi), abs=0.11)
    assert 0 < v["j6"]["margin_deg"] < 270 and v["feasible"] and v["review"] == []
    assert v["speed_mm_s"] == pytest.approx(ml.speed_mm_s, abs=0.01)
    json.dumps(v)  # what goes on the socket


def test_review_entries_are_shown_when_present(three_workpieces: MoveList) -> None:
    ml = dataclasses.replace(three_workpieces, extras={"review": [
        {"move": 3, "text": "arc of 6 mm radius fitted as a line"}, "corner at 12 s without a dwell"]})
    assert review_entries(ml) == [{"move": 3, "text": "arc of 6 mm radius fitted as a line"},
                                  {"move": None, "text": "corner at 12 s without a dwell"}]
    assert program_view(ml, Config(), None)["review"][0]["move"] == 3


def test_the_hmi_finds_the_daemon_on_loopback() -> None:
    assert daemon_endpoints(Config()) == ["tcp/127.0.0.1:7447"]
    cfg = parse_config({"hmi": {"connect": ["tcp/10.0.0.5:7447"]}}, environ={})
    assert daemon_endpoints(cfg) == ["tcp/10.0.0.5:7447"]
    assert Config().hmi.host == "127.0.0.1"


def test_a_pattern_off_the_table_is_found_naming_the_workpiece_and_axis() -> None:
    seam = np.array([[500.0, 0.0, 10.0], [560.0, 0.0, 10.0], [560.0, 40.0, 10.0]])
    ok = Pattern((WorkpiecePose(), WorkpiecePose(0.0, 200.0, 0.0), WorkpiecePose(0.0, -200.0, 90.0)))
    assert first_off_table(ok, seam, seam[0], (100.0, 950.0), (-800.0, 800.0)) is None
    off = Pattern((WorkpiecePose(), WorkpiecePose(0.0, 780.0, 0.0)))
    idx, field, reason = first_off_table(off, seam, seam[0], (100.0, 950.0), (-800.0, 800.0))  # type: ignore[misc]
    assert (idx, field) == (1, "workpieces.1.y_mm") and "workpiece 2" in reason and "820" in reason
    turned = Pattern((WorkpiecePose(), WorkpiecePose(400.0, 0.0, 180.0)))  # x 900 - 60 = fine, 900 + 0 ok
    assert first_off_table(turned, seam, seam[0], (100.0, 950.0), (-800.0, 800.0)) is None
    far = Pattern((WorkpiecePose(460.0, 0.0, 0.0),))
    assert first_off_table(far, seam, seam[0], (100.0, 950.0), (-800.0, 800.0))[1] == "workpieces.0.x_mm"  # type: ignore[index]


# ---------------------------------------------------------------------------------------------- history
def test_history_serves_only_the_daemons_own_files(tmp_path: Path) -> None:
    (tmp_path / "20261218T040000Z-sim1.mcap").write_bytes(b"x")
    (tmp_path / "20261218T040000Z-sim1.path.png").write_bytes(b"p")
    (tmp_path / "20261218T050000Z-sim1.mcap.part").write_bytes(b"unfinished")
    (tmp_path / "notes.txt").write_text("no")
    demos = history.recent(tmp_path, 10)
    assert [d.name for d in demos] == ["20261218T040000Z-sim1.mcap"]
    assert demos[0].plots == ("20261218T040000Z-sim1.path.png",)
    assert history.resolve(tmp_path, "20261218T040000Z-sim1.mcap") is not None
    for bad in ("../etc/passwd", "notes.txt", "x/../../a.mcap", ".hidden.mcap", "20261218T050000Z-sim1.mcap.part",
                "missing.mcap"):
        assert history.resolve(tmp_path, bad) is None, bad


# ------------------------------------------------------------------------------------------------ server
async def test_the_server_serves_the_page_and_says_when_no_daemon_answers(tmp_path: Path) -> None:
    (tmp_path / "d1.mcap").write_bytes(b"\x89MCAP0\r\n")
    cfg = parse_config({"daemon": {"data_dir": str(tmp_path)},
                        "hmi": {"connect": [f"tcp/127.0.0.1:{free_port()}"]}}, environ={})
    bridge = CellBridge(cfg)
    runner = aiohttp.web.AppRunner(make_app(cfg, bridge))
    await runner.setup()
    port = free_port()
    await aiohttp.web.TCPSite(runner, "127.0.0.1", port).start()
    base = f"http://127.0.0.1:{port}"
    try:
        async with aiohttp.ClientSession() as http:
            async with http.get(base + "/") as r:
                assert r.status == 200 and "ABORT" in await r.text()
            async with http.get(base + "/static/hmi.js") as r:
                assert r.status == 200 and "new WebSocket" in await r.text()
            async with http.get(base + "/api/history") as r:
                assert [d["name"] for d in (await r.json())["demos"]] == ["d1.mcap"]
            async with http.get(base + "/files/d1.mcap") as r:
                assert r.status == 200 and r.headers["Content-Disposition"].startswith("attachment")
            async with http.get(base + "/files/..%2Fetc%2Fpasswd") as r:
                assert r.status == 404
            async with http.ws_connect(base + "/ws") as ws:
                first = json.loads((await ws.receive(timeout=5)).data)
                assert first["type"] == "hello" and first["cell_id"] == "cell1"
                assert first["table"] == {"x_mm": [100.0, 950.0], "y_mm": [-800.0, 800.0]}
                assert first["params"]["fit_tol_mm"] == {"value": 0.35, "bounds": {"gt": 0}}
                await ws.send_str(json.dumps({"id": 7, "command": "home", "payload": {}}))
                await ws.send_str(json.dumps({"id": 8, "command": "get_status"}))
                replies = {}
                async with asyncio.timeout(10):
                    while len(replies) < 2:
                        msg = json.loads((await ws.receive()).data)
                        if msg["type"] == "daemon":
                            assert msg["state"] in ("connecting", "lost")
                        if msg["type"] == "reply":
                            replies[msg["id"]] = msg["reply"]
                # nobody to ask: an answer all the same, saying so (the page shows it beside the button)
                assert replies[7]["ok"] is False and replies[7]["error"]["code"] == "link"
                assert "no connection to the daemon" in replies[7]["error"]["reason"]
                assert replies[8]["error"]["reason"] == "unknown command 'get_status'"
    finally:
        await runner.cleanup()
