"""The weld process through the whole cell (issue 14): the real daemon and the simulated controller over real
TCP, the HMI status over a real Zenoh session on loopback, and the weld run's MCAP written and read back.

A normal weld strikes and ends the arc around every weld of the program; an ignition failure and an arc lost
mid-seam stop the robot, and the status (``stopped_at``, the fault reason) and the MCAP (a foxglove.Log line
and ``/cell/arc`` with the position) say where on the seam it stopped.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from simcell import sim_config
from test_foxglove_schemas import validate_mcap

from smartweldd.adapters.zenoh_api import ClientEvent, ZenohClient
from smartweldd.api.models import Status
from smartweldd.commands.demo_cycle import sim_cell
from smartweldd.config import Config
from smartweldd.movelist import MoveList
from smartweldd.sim.faults import Faults

REPO = Path(__file__).resolve().parents[1]


def _cfg(tmp_path: Path, process: str = "arc") -> Config:
    return sim_config(tmp_path, speed=8.0, link={"heartbeat_s": 0.5, "peer_timeout_s": 5.0},
                      weld={"process": process, "job": 7, "preflow_s": 0.2, "arc_start_timeout_s": 0.5,
                            "crater_fill_s": 0.2, "burnback_s": 0.05, "postflow_s": 0.2})


def _state(name: str):  # type: ignore[no-untyped-def]
    def pred(ev: ClientEvent) -> bool:
        return isinstance(ev.payload, Status) and ev.payload.state == name
    return pred


def _runs(ml: MoveList) -> list[tuple[int, int]]:
    """(first, last) move index of every run of arc moves."""
    out: list[tuple[int, int]] = []
    for i, m in enumerate(ml.moves):
        if m.extras.get("arc"):
            if out and out[-1][1] == i - 1:
                out[-1] = (out[-1][0], i)
            else:
                out.append((i, i))
    return out


def _read(path: Path) -> tuple[list[dict], list[dict]]:
    """The run log's /cell/arc events and /log lines, in order."""
    arcs, logs = [], []
    with open(path, "rb") as f:
        for _schema, channel, msg in make_reader(f).iter_messages(log_time_order=True):
            if channel.topic == "/cell/arc":
                arcs.append(json.loads(msg.data))
            elif channel.topic == "/log":
                logs.append(json.loads(msg.data))
    return arcs, logs


async def _until_program(hmi: ZenohClient) -> None:
    await hmi.wait_for(_state("homing"), timeout_s=90.0)  # processed: the move list exists, not yet running


def _run_log(daemon) -> Path:  # type: ignore[no-untyped-def]
    logs = [p for p in daemon.metrics.demos if "-weld" in p.name]
    assert len(logs) == 1, daemon.metrics.demos
    return logs[0]


async def test_a_weld_strikes_and_ends_the_arc_around_every_weld(tmp_path: Path) -> None:
    async with sim_cell(_cfg(tmp_path), data_dir=str(tmp_path)) as (sim, daemon), \
            ZenohClient([daemon.cfg.zenoh.listen[0]], cell_id=daemon.cell_id, timeout_s=90.0) as hmi:
        await hmi.wait_for(_state("executing"), timeout_s=90.0)
        running = daemon.status()
        await hmi.wait_for(_state("ready"), timeout_s=90.0)
        await daemon.recorder.wait_written(2, timeout_s=30.0)  # the demonstration and the weld run
        ml = daemon.demo.movelist
        assert ml is not None
        reports = list(sim.arc.reports)
        path = _run_log(daemon)
    assert running.weld_process == "arc" and running.stopped_at is None
    runs = _runs(ml)
    assert runs
    want = [(e, k) for first, last in runs for e, k in
            (("gas_on", first), ("arc_on", first), ("arc_off", last), ("gas_off", last))]
    arcs, logs = _read(path)
    assert [(a["event"], a["move_index"]) for a in arcs] == want
    assert [(r.event.name.lower(), r.move_index) for r in reports] == want  # what the controller sent
    for a in arcs:
        if a["event"] == "gas_on":  # the arc starts at rest on the weld's start point
            start = ml.moves[a["move_index"] - 1].target.pos_mm
            assert np.allclose(a["pos_mm"], start, atol=0.05)
    texts = [r["message"] for r in logs]
    assert any("weld process arc (welding)" in t for t in texts)
    assert sum(t.startswith("arc: arc on at move") for t in texts) == len(runs)
    assert validate_mcap(path)["foxglove.Log"] >= 4 * len(runs)


async def test_an_ignition_failure_stops_the_robot_and_says_where(tmp_path: Path) -> None:
    async with sim_cell(_cfg(tmp_path), data_dir=str(tmp_path)) as (sim, daemon), \
            ZenohClient([daemon.cfg.zenoh.listen[0]], cell_id=daemon.cell_id, timeout_s=90.0) as hmi:
        await _until_program(hmi)
        ml = daemon.demo.movelist
        assert ml is not None
        k = _runs(ml)[-1][0]  # the last weld of the program never ignites
        sim.faults = Faults(arc_no_ignition_move=k)
        ev = await hmi.wait_for(_state("fault"), timeout_s=90.0)
        await daemon.recorder.wait_written(2, timeout_s=30.0)
        assert not sim.executing
        tcp = sim.tcp_pose[0].copy()
        path = _run_log(daemon)
    st = ev.payload
    assert isinstance(st, Status) and st.last_error is not None and st.stopped_at is not None
    assert f"ARC_IGNITION at move {k}" in st.last_error.reason and "workpiece 1" in st.last_error.reason
    stop = st.stopped_at
    assert (stop.event, stop.move_index, stop.workpiece, stop.along_mm) == ("no_ignition", k, 1, 0.0)
    # the robot stands on the weld's start point, which is where the status says it stopped
    assert np.allclose(stop.pos_mm, ml.moves[k - 1].target.pos_mm, atol=0.05)
    assert np.allclose(stop.pos_mm, tcp, atol=0.05)
    arcs, logs = _read(path)
    assert arcs[-1]["event"] == "no_ignition" and arcs[-1]["move_index"] == k
    assert np.allclose(arcs[-1]["pos_mm"], stop.pos_mm, atol=1e-3)
    errors = [r["message"] for r in logs if r["level"] == 4]
    assert any(f"no ignition at move {k} (workpiece 1)" in t for t in errors)
    assert any("-> fault" in t and "ARC_IGNITION" in t for t in errors)
    validate_mcap(path)


async def test_an_arc_lost_mid_seam_stops_the_robot_there_and_says_where(tmp_path: Path) -> None:
    async with sim_cell(_cfg(tmp_path), data_dir=str(tmp_path)) as (sim, daemon), \
            ZenohClient([daemon.cfg.zenoh.listen[0]], cell_id=daemon.cell_id, timeout_s=90.0) as hmi:
        await _until_program(hmi)
        ml = daemon.demo.movelist
        assert ml is not None
        # the longest arc line: the arc goes out 5 mm into it
        k = max((i for i, m in enumerate(ml.moves) if m.extras.get("arc") and m.kind == "MoveL"),
                key=lambda i: float(np.linalg.norm(np.subtract(ml.moves[i].target.pos_mm,
                                                               ml.moves[i - 1].target.pos_mm))))
        sim.faults = Faults(arc_lost_at=(k, 5.0))
        ev = await hmi.wait_for(_state("fault"), timeout_s=90.0)
        await daemon.recorder.wait_written(2, timeout_s=30.0)
        assert not sim.executing
        tcp = sim.tcp_pose[0].copy()
        path = _run_log(daemon)
    st = ev.payload
    assert isinstance(st, Status) and st.last_error is not None and st.stopped_at is not None
    stop = st.stopped_at
    assert (stop.event, stop.move_index, stop.workpiece) == ("arc_lost", k, 1)
    assert 5.0 <= stop.along_mm < 6.0
    assert f"ARC_LOST at move {k}, {stop.along_mm:.1f} mm along it" in st.last_error.reason
    # stopped on the move's line, that far from its start, and the robot is there
    a, b = np.asarray(ml.moves[k - 1].target.pos_mm), np.asarray(ml.moves[k].target.pos_mm)
    assert np.allclose(stop.pos_mm, a + (b - a) / np.linalg.norm(b - a) * stop.along_mm, atol=0.05)
    assert np.allclose(stop.pos_mm, tcp, atol=0.05)
    arcs, logs = _read(path)
    assert arcs[-1]["event"] == "arc_lost" and arcs[-1]["move_index"] == k
    assert np.allclose(arcs[-1]["pos_mm"], stop.pos_mm, atol=1e-3)
    assert any(f"arc lost at move {k} (workpiece 1)" in r["message"] for r in logs if r["level"] == 4)
    validate_mcap(path)


async def test_a_dry_run_is_shown_and_strikes_no_arc(tmp_path: Path) -> None:
    async with sim_cell(_cfg(tmp_path, "dry_run"), data_dir=str(tmp_path)) as (sim, daemon), \
            ZenohClient([daemon.cfg.zenoh.listen[0]], cell_id=daemon.cell_id, timeout_s=90.0) as hmi:
        ev = await hmi.wait_for(_state("executing"), timeout_s=90.0)
        await hmi.wait_for(_state("ready"), timeout_s=90.0)
        await daemon.recorder.wait_written(2, timeout_s=30.0)
        assert sim.arc.reports == [] and sim.arc.io.trace == []
        path = _run_log(daemon)
    assert isinstance(ev.payload, Status) and ev.payload.weld_process == "dry_run"
    arcs, logs = _read(path)
    assert arcs == [] and any("weld process dry run (the arc stays off)" in r["message"] for r in logs)
