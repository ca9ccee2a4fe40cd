"""smartweldd replay and the move-list diff it reports (smartweldd.diagnostics.compare)."""

from __future__ import annotations

import asyncio
import dataclasses
import math
import re
import socket
import time
from pathlib import Path

import numpy as np
import pytest

from smartweldd.adapters.mcap_log import DemoLog, Transition, read_demo
from smartweldd.adapters.pattern_io import load_pattern
from smartweldd.adapters.recording_io import load_csv
from smartweldd.adapters.zenoh_api import ZenohClient
from smartweldd.cli import main
from smartweldd.config import Config
from smartweldd.diagnostics.compare import diff_movelists
from smartweldd.diagnostics.demofile import record_demo
from smartweldd.diagnostics.playback import state_steps
from smartweldd.movelist import Move, MoveList, RobTarget
from smartweldd.pipeline.pattern import Pattern
from smartweldd.pipeline.recording import validate_recording

DOWN = (0.0, 1.0, 0.0, 0.0)  # tool z along base -z


def _rt(x: float, y: float, z: float = 20.0, quat: tuple[float, ...] = DOWN) -> RobTarget:
    return RobTarget((x, y, z), quat, (0, 0, 0, 0))  # type: ignore[arg-type]


def _program(wp: int = 1, dx: float = 0.0) -> list[Move]:
    return [
        Move("MoveJ", "approach", wp, _rt(500 + dx, 0, 70)),
        Move("MoveL", "approach", wp, _rt(500 + dx, 0)),
        Move("MoveL", "weld", wp, _rt(600 + dx, 0)),
        Move("MoveC", "weld", wp, _rt(600 + dx, 100), _rt(650 + dx, 50)),
        Move("MoveJ", "weld", wp, _rt(600 + dx, 100)),
        Move("MoveL", "weld", wp, _rt(500 + dx, 100)),
        Move("MoveL", "depart", wp, _rt(500 + dx, 100, 70)),
    ]


def _ml(moves: list[Move], speed: float = 8.0) -> MoveList:
    return MoveList(speed, "ccw", (0.0, 0.0, 30.0, 0.0, 60.0, -180.0), tuple(moves))


def _shift(m: Move, dx: float = 0.0, *, via_dx: float = 0.0) -> Move:
    t = m.target
    via = m.via
    if via is not None and via_dx:
        via = dataclasses.replace(via, pos_mm=(via.pos_mm[0] + via_dx, via.pos_mm[1], via.pos_mm[2]))
    return dataclasses.replace(m, target=dataclasses.replace(t, pos_mm=(t.pos_mm[0] + dx, *t.pos_mm[1:])),
                               via=via)


def test_identical_lists_are_equal() -> None:
    a = _ml(_program(1) + _program(2, 200))
    d = diff_movelists(a, MoveList.from_dict(a.to_dict()))
    assert d.equal and not d.changes
    assert d.max_moved_mm == 0.0
    assert "equal" in d.render()


def test_moves_within_tolerance_are_equal() -> None:
    a = _ml(_program())
    b = _ml([_shift(m, 0.09) for m in _program()])
    d = diff_movelists(a, b)
    assert d.equal
    assert math.isclose(d.max_moved_mm, 0.09, abs_tol=1e-9)


def test_moved_target_beyond_tolerance_is_reported() -> None:
    moves = _program()
    moves[2] = _shift(moves[2], 0.15)
    d = diff_movelists(_ml(_program()), _ml(moves))
    assert not d.equal
    assert [(c.change, c.old_index, c.new_index) for c in d.changes] == [("changed", 2, 2)]
    assert "target moved 0.150 mm" in d.render()


def test_moved_via_point_is_reported() -> None:
    moves = _program()
    moves[3] = _shift(moves[3], via_dx=0.5)
    d = diff_movelists(_ml(_program()), _ml(moves))
    assert [c.old_index for c in d.changes] == [3]
    assert "via moved 0.500 mm" in d.changes[0].details


def test_turned_target_beyond_tolerance_is_reported() -> None:
    moves = _program()
    a = math.radians(0.2) / 2  # 0.2 deg about base z on top of the vertical torch
    q = (0.0, math.cos(a), math.sin(a), 0.0)
    moves[5] = dataclasses.replace(moves[5], target=dataclasses.replace(moves[5].target, quat_wxyz=q))
    d = diff_movelists(_ml(_program()), _ml(moves))
    assert [c.old_index for c in d.changes] == [5]
    assert math.isclose(d.changes[0].turned_deg, 0.2, abs_tol=1e-6)


def test_inserted_move_is_one_addition_not_a_cascade() -> None:
    old = _program()
    new = [*old[:3], Move("MoveL", "weld", 1, _rt(610, 0)), *old[3:]]
    d = diff_movelists(_ml(old), _ml(new))
    assert [(c.change, c.new_index) for c in d.changes] == [("added", 3)]
    assert d.counts == {"added": 1, "removed": 0, "changed": 0}


def test_removed_move_and_kind_change() -> None:
    old = _program()
    new = [*old[:4], *old[5:]]  # the corner MoveJ is gone
    d = diff_movelists(_ml(old), _ml(new))
    assert [(c.change, c.old_index) for c in d.changes] == [("removed", 4)]
    kind = [*old[:2], dataclasses.replace(old[2], kind="MoveJ"), *old[3:]]
    d = diff_movelists(_ml(old), _ml(kind))
    assert [c.change for c in d.changes] == ["changed"]
    assert "kind MoveL -> MoveJ" in d.changes[0].details


def test_far_moved_workpiece_counts_as_removed_and_added() -> None:
    d = diff_movelists(_ml(_program(1) + _program(2, 200)), _ml(_program(1) + _program(2, 700)))
    assert d.counts["removed"] == 7 and d.counts["added"] == 7 and d.counts["changed"] == 0


def test_header_differences() -> None:
    d = diff_movelists(_ml(_program(), 8.0), _ml(_program(), 8.5))
    assert not d.equal and d.header == ("speed 8.000 -> 8.500 mm/s",)
    ccw = _ml(_program())
    cw = dataclasses.replace(ccw, direction="cw", home_joints_deg=(0.0, 0.0, 30.0, 0.0, 60.0, 180.0))
    d = diff_movelists(ccw, cw)
    assert any(h.startswith("direction ccw -> cw") for h in d.header)
    assert any(h.startswith("home") for h in d.header)


@pytest.mark.parametrize("n", [60, 150])
def test_alignment_is_fast_enough(n: int) -> None:
    import time

    old = [m for k in range(n // 7 + 1) for m in _program(k + 1, 200 * k)][:n]
    new = [_shift(m, 0.3) for m in old]
    t0 = time.perf_counter()
    d = diff_movelists(_ml(old), _ml(new))
    assert time.perf_counter() - t0 < 2.0
    assert d.counts["changed"] == n


# ----------------------------------------------------------- replay on recordings made like the daemon's
BENCH = Path(__file__).parent / "data" / "bench"
CASES = ("c001_slot", "c004_polygon", "c006_open")


@pytest.fixture(scope="module")
def demos(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """One MCAP per bench fixture, written with the daemon's DemoWriter (diagnostics.demofile.record_demo)."""
    out = tmp_path_factory.mktemp("demos")
    cfg = Config()
    return {c: record_demo(out, c, load_csv(BENCH / c / "demo.csv"), load_pattern(BENCH / c / "pattern.json"),
                           cfg) for c in CASES}


@pytest.mark.parametrize("case", CASES)
def test_replay_reproduces_the_recorded_movelist_exactly(demos: dict[str, Path], case: str,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay", str(demos[case])]) == 0
    out = capsys.readouterr().out
    assert "move lists are equal" in out and "largest difference 0.0000 mm / 0.0000 deg" in out


def test_replay_writes_the_reprocessed_movelist(demos: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "again.json"
    assert main(["replay", str(demos["c001_slot"]), "-o", str(out)]) == 0
    recorded = MoveList.from_dict(read_demo(demos["c001_slot"]).movelist)
    again = MoveList.load(out)
    assert again.to_dict() == recorded.to_dict()
    assert len(again.workpieces) == 3  # the pattern came from the file, not from the command line


def test_changed_param_that_changes_the_result_exits_1_with_a_diff(
        demos: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay", str(demos["c004_polygon"]), "--param", "pipeline.filter_window_s=1.5"]) == 1
    out = capsys.readouterr().out
    assert out.startswith("move lists differ")
    # a longer filter rounds the demonstrated path differently: moves and/or the speed change
    assert re.search(r"^  ~ move \d+", out, re.MULTILINE) or "  speed " in out
    # the bare form of the key is the same key
    assert main(["replay", str(demos["c004_polygon"]), "--param", "filter_window_s=1.5"]) == 1


def test_param_that_does_not_change_the_result_exits_0(demos: dict[str, Path]) -> None:
    # the polygon's corners turn by far more than 50 deg: raising the corner threshold changes nothing
    assert main(["replay", str(demos["c004_polygon"]), "--param", "corner_min_deg=50"]) == 0


def test_config_file_replaces_the_recorded_config(demos: dict[str, Path], tmp_path: Path) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text("[pipeline]\nfilter_window_s = 1.5\n")
    assert main(["replay", str(demos["c004_polygon"]), "--config", str(cfg)]) == 1
    default = Config().pipeline.filter_window_s  # what the recording was processed with
    assert main(["replay", str(demos["c004_polygon"]), "--config", str(cfg),
                 "--param", f"filter_window_s={default}"]) == 0  # --param overrides the file


@pytest.mark.parametrize(("param", "message"), [
    ("filter_windo=1", "unknown pipeline key 'filter_windo' (did you mean 'filter_window_s'?"),
    ("pipeline.nope=1", "unknown pipeline key 'pipeline.nope'"),
    ("robot.nope=1", "unknown robot key 'robot.nope'"),
    ("filter_window_s", "expected KEY=VALUE"),
    ("filter_window_s=-1", "filter_window_s"),
    ("filter_window_s=abc", "filter_window_s"),
])
def test_bad_param_exits_2_naming_it(demos: dict[str, Path], capsys: pytest.CaptureFixture[str], param: str,
                                     message: str) -> None:
    assert main(["replay", str(demos["c006_open"]), "--param", param]) == 2
    assert message in capsys.readouterr().err


def test_replay_bad_input_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay", str(tmp_path / "none.mcap")]) == 2
    assert "none.mcap: no such file" in capsys.readouterr().err
    fake = tmp_path / "fake.mcap"
    fake.write_bytes(b"t,j1,j2\n0,1,2\n")
    assert main(["replay", str(fake)]) == 2
    assert "not an MCAP file" in capsys.readouterr().err
    assert main(["replay", str(BENCH / "c001_slot" / "demo.csv")]) == 2
    assert "not an MCAP demonstration file" in capsys.readouterr().err


# ---------------------------------------------------------------------- --publish: playback over Zenoh
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


async def test_publish_plays_the_demo_back_as_a_live_cell(demos: dict[str, Path]) -> None:
    """An HMI (a Zenoh router on loopback) sees the statuses in order, the decimated path, the move list."""
    ep = f"tcp/127.0.0.1:{_free_port()}"
    demo = read_demo(demos["c004_polygon"])  # 43 s at 50 Hz
    async with ZenohClient([], mode="router", listen=[ep], cell_id="hmi_test", timeout_s=2.0) as hmi:
        t0 = time.monotonic()
        rc = await asyncio.to_thread(main, ["replay", str(demos["c004_polygon"]), "--publish", "--rate", "20",
                                            "--connect", ep, "--cell-id", "hmi_test", "--hold", "0.2"])
        wall = time.monotonic() - t0
        assert rc == 0
        events = []
        while not hmi.events.empty():
            events.append(hmi.events.get_nowait())
    states: list[str] = []
    for e in events:
        if e.topic == "status" and e.payload is not None and (not states or states[-1] != e.payload.state):
            states.append(e.payload.state)
    assert states == ["idle", "lead_through", "recording", "processing", "ready"]
    paths = [e.payload for e in events if e.topic == "path"]
    points = [p for msg in paths for p in msg.points]
    duration = float(demo.t_s[-1])
    # decimated to zenoh.path_decimation_hz (10 Hz) of demonstration time, not the 50 Hz of the samples
    assert 0.8 * duration * 10 <= len(points) <= 1.2 * duration * 10 + 2
    assert [m.seq for m in paths] == list(range(len(paths)))
    np.testing.assert_allclose(points[0].pos_mm, demo.tcp_mm[0], atol=1e-6)
    mls = [e.payload for e in events if e.topic == "movelist"]
    assert len(mls) == 1 and mls[0].demo_id == demo.demo_id
    assert mls[0].to_movelist().to_dict() == MoveList.from_dict(demo.movelist).to_dict()
    # 43 s at 20x is about 2.2 s of playback (plus session set-up and the 0.2 s hold)
    assert duration / 20 * 0.9 < wall < duration / 20 + 3.0


async def test_publish_refuses_commands_and_answers_status(demos: dict[str, Path]) -> None:
    ep = f"tcp/127.0.0.1:{_free_port()}"
    async with ZenohClient([], mode="router", listen=[ep], cell_id="hmi_cmd", timeout_s=2.0) as hmi:
        task = asyncio.create_task(asyncio.to_thread(
            main, ["replay", str(demos["c006_open"]), "--publish", "--rate", "50", "--connect", ep,
                   "--cell-id", "hmi_cmd", "--hold", "1.5"]))
        await hmi.wait_for(lambda e: e.topic == "status" and e.payload.state == "ready", timeout_s=10.0)
        execute = await hmi.command("execute", {"confirm": True})
        status = await hmi.command("get_status")
        movelist = await hmi.command("get_movelist")
        assert await asyncio.wait_for(task, 10.0) == 0
    assert execute["ok"] is False and execute["error"]["code"] == "rejected"
    assert "replay" in execute["error"]["reason"]
    assert status["ok"] is True and status["status"]["state"] == "ready"
    assert movelist["ok"] is True and len(movelist["movelist"]["movelist"]["moves"]) > 0


def test_replay_when_processing_fails(demos: dict[str, Path], tmp_path: Path,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    # a recorded move list that the new parameters cannot reproduce at all: that differs (exit 1)
    assert main(["replay", str(demos["c004_polygon"]), "--param", "dwell_speed_mm_s=1000"]) == 1
    assert "reprocessing now fails (ProcessingError)" in capsys.readouterr().out
    # a demonstration whose processing failed at the time (the torch never moved) fails the same way: exit 0
    t = np.arange(0.0, 3.0, 0.01)
    q = np.tile([-18.96, 18.16, 47.85, -12.46, 25.27, -124.95], (len(t), 1))
    rec = validate_recording(t, q, source="still")
    still = record_demo(tmp_path, "still", rec, Pattern.single(), Config())
    assert read_demo(still).movelist is None
    assert main(["replay", str(still)]) == 0
    assert "fails as it did at the time" in capsys.readouterr().out


def _log(t_end: float, transitions: list[tuple[float, str, str]]) -> DemoLog:
    t = np.linspace(0.0, t_end, 200)
    return DemoLog(path=Path("x.mcap"), demo_id="x", t_s=t, q_deg=np.zeros((200, 6)), ctrl_ms=[],
                   tcp_mm=np.zeros((200, 3)), tcp_quat_wxyz=np.zeros((200, 4)),
                   transitions=[Transition(ts, a, b, "e", None) for ts, a, b in transitions])


def test_playback_steps_follow_the_recorded_transitions() -> None:
    steps = state_steps(_log(40.0, [(-1.9, "idle", "lead_through"), (0.0, "lead_through", "recording"),
                                    (40.0, "recording", "processing"), (40.2, "processing", "ready")]))
    assert [(s.t_s, s.state) for s in steps] == [(-1.9, "idle"), (-1.9, "lead_through"), (0.0, "recording"),
                                                 (40.0, "processing"), (40.2, "ready")]


def test_playback_puts_host_clock_events_on_the_sample_clock() -> None:
    """A sim controller at speed x15: samples span 120 s of controller time, the stop press came after 8 s."""
    steps = state_steps(_log(120.0, [(0.0, "lead_through", "recording"), (8.0, "recording", "processing"),
                                     (8.6, "processing", "ready")]))
    assert [(round(s.t_s, 6), s.state) for s in steps] == [
        (0.0, "lead_through"), (0.0, "recording"), (120.0, "processing"), (120.6, "ready")]
