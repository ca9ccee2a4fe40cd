"""The daemon end to end: real TCP to the simulated controller, real Zenoh on loopback, a Zenoh HMI client.

One full cycle (the thesis 3.1 button script, processing, auto-confirmation, execution, homing), the status
transitions in order, the move list equal to what ``smartweldd process`` makes of the MCAP file the daemon
wrote, commands refused in the wrong state, and two cells sharing one Zenoh network.
"""

from __future__ import annotations

import asyncio
import json
from pathlib import Path

import pytest
from simcell import sim_config, status_is

from smartweldd.adapters.mcap_log import read_demo
from smartweldd.adapters.zenoh_api import ZenohClient
from smartweldd.api.models import MoveListMsg, Progress, Status
from smartweldd.cli import main as cli_main
from smartweldd.commands.demo_cycle import free_port, sim_cell
from smartweldd.config import Config, load_config
from smartweldd.daemon import Daemon
from smartweldd.movelist import MoveList
from smartweldd.protocol.constants import ExecStatus

REPO = Path(__file__).resolve().parents[1]
SIM_TOML = REPO / "config" / "sim.toml"
#: the full thesis flow; consecutive repeats (heartbeats) are collapsed
CYCLE = ["idle", "lead_through", "recording", "processing", "homing", "ready", "executing", "homing", "ready"]
# processing may also finish before the operator switches lead-through off (thesis 3.1 allows either order)
CYCLE_PROCESSED_FIRST = ["idle", "lead_through", "recording", "processing", "ready", "homing", "ready",
                         "executing", "homing", "ready"]


def _states(events: list[Status]) -> list[str]:
    out: list[str] = []
    for st in events:
        if not out or out[-1] != st.state:
            out.append(st.state)
    return out


async def test_full_cycle_over_tcp_and_zenoh(tmp_path: Path) -> None:
    cfg = sim_config(tmp_path)
    async with sim_cell(cfg, data_dir=str(tmp_path), autostart=False) as (sim, daemon):
        endpoint = daemon.cfg.zenoh.listen[0]
        async with ZenohClient([endpoint], cell_id=daemon.cell_id, timeout_s=5.0) as hmi:
            first = await hmi.wait_for(lambda e: e.topic == "status", timeout_s=5.0)
            assert isinstance(first.payload, Status) and first.payload.state == "idle"
            await asyncio.wait_for(_until_link_up(hmi), 5.0)

            # commands that do not apply are refused with the machine's reason, and change nothing
            r = await hmi.command("discard")
            assert r["ok"] is False and r["error"]["code"] == "rejected" and r["error"]["state"] == "idle"
            assert "nothing to discard" in r["error"]["reason"]
            r = await hmi.command("execute", {"confirm": True})
            assert r["ok"] is False and r["error"]["code"] == "rejected"
            r = await hmi.command("execute", {})
            assert r["ok"] is False and r["error"]["code"] == "invalid_request"
            assert r["error"]["field"] == "confirm"
            r = await hmi.command("get_status")
            assert r["ok"] and r["status"]["state"] == "idle" and r["status"]["controller_link"] == "up"

            sim.start_scenario()
            statuses: list[Status] = [first.payload]
            movelists: list[MoveListMsg] = []
            progress: list[Progress] = []
            async with asyncio.timeout(30.0):
                while _states(statuses) not in (CYCLE, CYCLE_PROCESSED_FIRST):
                    ev = await hmi.next_event(topics=["status", "movelist", "progress"], timeout_s=30.0)
                    if isinstance(ev.payload, Status):
                        statuses.append(ev.payload)
                        assert ev.payload.state != "fault", ev.payload.last_error
                        if ev.payload.state == "executing" and _states(statuses)[-2] != "executing":
                            r = await hmi.command("discard")  # refused while the robot moves
                            assert r["ok"] is False and r["error"]["code"] == "rejected"
                            assert r["error"]["state"] in ("executing", "homing")
                    elif isinstance(ev.payload, MoveListMsg):
                        movelists.append(ev.payload)
                        first_timings = dict(daemon.metrics.processing_timings)
                    elif isinstance(ev.payload, Progress):
                        progress.append(ev.payload)
            r = await hmi.command("get_movelist")

            # reprocess with other parameters: a bad key is refused naming it; a good one gives a new list
            bad = await hmi.command("reprocess", {"params": {"fit_tol": 0.5}})
            assert bad["ok"] is False and bad["error"]["code"] == "bad_input"
            assert bad["error"]["field"] == "pipeline.fit_tol"
            assert "unknown parameter" in bad["error"]["reason"]
            ok = await hmi.command("reprocess", {"params": {"fit_tol_mm": 0.5}})
            assert ok["ok"] and ok["status"]["state"] == "processing"
            ev = await hmi.wait_for(lambda e: e.topic == "movelist", timeout_s=10.0)
            assert isinstance(ev.payload, MoveListMsg) and ev.payload.demo_id == f"{movelists[0].demo_id}-r1"
            # auto_confirm runs a new list once; leaving the block stops the daemon while it executes, which
            # must abort the motion and still stop cleanly
            await hmi.wait_for(status_is("executing"), timeout_s=10.0)
    assert not sim.executing
    assert _states(statuses) in (CYCLE, CYCLE_PROCESSED_FIRST)
    assert len(movelists) == 1
    # the recording went to the worker while it was recorded, and the stop press finished that session
    # (its result is process()'s for the whole recording: checked below against `smartweldd process`)
    assert "incremental" in first_timings, first_timings
    ml = movelists[0].to_movelist()
    assert r["ok"] and r["movelist"]["movelist"] == movelists[0].movelist_dict()
    assert [p.move for p in progress] == sorted(p.move for p in progress)
    assert progress[-1].move == len(ml.moves)
    first_run, *later = sim.log.exec_done
    assert first_run.status == ExecStatus.OK and first_run.n_done == len(ml.moves)
    # the shutdown stopped the second run (or it never started, when the stop came before the upload)
    assert all(d.status == ExecStatus.ABORTED for d in later)

    await asyncio.to_thread(_check_mcap_and_process, tmp_path, movelists[0], daemon, cfg)


def _check_mcap_and_process(tmp_path: Path, published: MoveListMsg, daemon: Daemon, cfg: Config) -> None:
    # the MCAP file: finished, with the samples, the button script, the transitions and the same move list
    mcaps = sorted(p for p in tmp_path.glob("*.mcap") if "-r" not in p.name)
    assert len(mcaps) == 1 and not list(tmp_path.glob("*.part"))
    log = read_demo(mcaps[0])
    assert log.demo_id == published.demo_id and len(log.t_s) == daemon.metrics.samples_recorded > 50
    # the file closes when processing ends: the operator's lead-through-off press is in it only if it came first
    presses = [(b.button, b.pressed) for b in log.buttons if b.pressed]
    assert presses[:2] == [("down", True), ("down", True)]
    assert presses[2:3] in ([], [("up", True)])
    assert [(t.from_state, t.to_state) for t in log.transitions][:2] == [("lead_through", "recording"),
                                                                         ("recording", "processing")]
    assert MoveList.from_dict(log.movelist) == published.to_movelist()
    assert log.params == cfg.pipeline.model_dump(mode="json")

    # the reprocessed list has its own file: the same samples, the new parameters
    (r1,) = tmp_path.glob("*-r1.mcap")
    log_r1 = read_demo(r1)
    assert log_r1.params["fit_tol_mm"] == 0.5 and log_r1.meta["reprocess_of"] == published.demo_id
    assert (log_r1.q_deg == log.q_deg).all() and log_r1.movelist is not None

    # `smartweldd process` on the recording the daemon wrote gives exactly the move list it published
    out = tmp_path / "process.json"
    assert cli_main(["process", str(mcaps[0]), "--config", str(SIM_TOML), "-o", str(out)]) == 0
    assert json.loads(out.read_text()) == published.movelist_dict()


async def _until_link_up(hmi: ZenohClient) -> None:
    while True:
        ev = await hmi.next_event(topics=["status"])
        if isinstance(ev.payload, Status) and ev.payload.controller_link == "up":
            return


async def test_two_cells_on_one_zenoh_network(tmp_path: Path) -> None:
    # cell A is the router; cell B joins it as a peer; one HMI client sees both, each under its own key
    port = free_port()
    base = load_config(SIM_TOML, environ={})
    dead_link = base.link.model_copy(update={"command_port": free_port(), "stream_port": free_port()})

    def cell(cell_id: str, zenoh: dict[str, object]) -> Daemon:
        cfg = base.model_copy(update={
            "link": dead_link, "zenoh": base.zenoh.model_copy(update=zenoh),
            "daemon": base.daemon.model_copy(update={"cell_id": cell_id, "data_dir": str(tmp_path / cell_id),
                                                     "pattern_file": None})})
        return Daemon(cfg)

    a = cell("cellA", {"mode": "router", "listen": [f"tcp/127.0.0.1:{port}"]})
    b = cell("cellB", {"mode": "peer", "listen": [], "connect": [f"tcp/127.0.0.1:{port}"]})
    stop = asyncio.Event()
    tasks = [asyncio.create_task(a.run(stop.wait))]
    await a.started()
    tasks.append(asyncio.create_task(b.run(stop.wait)))
    await b.started()
    try:
        async with ZenohClient([f"tcp/127.0.0.1:{port}"], cell_id="*", timeout_s=5.0) as hmi:
            seen: dict[str, Status] = {}
            alive: set[str] = set()
            async with asyncio.timeout(10.0):
                while len(seen) < 2 or len(alive) < 2:
                    ev = await hmi.next_event()
                    if ev.topic == "alive" and ev.alive:
                        alive.add(ev.cell_id)
                    elif isinstance(ev.payload, Status):
                        assert ev.payload.cell_id == ev.cell_id  # the key and the payload agree
                        seen[ev.cell_id] = ev.payload
            assert set(seen) == {"cellA", "cellB"} == alive
            ra = await hmi.command("get_status", cell_id="cellA")
            rb = await hmi.command("get_status", cell_id="cellB")
            assert ra["status"]["cell_id"] == "cellA" and rb["status"]["cell_id"] == "cellB"
            assert ra["status"]["controller_link"] == "down"  # no controller behind either: still served
            # a command goes to one cell only: cell B refuses, cell A never hears of it
            handled_a = a.api.commands_handled if a.api else -1
            r = await hmi.command("home", cell_id="cellB")
            assert r["ok"] is False and "link" in r["error"]["reason"]
            assert a.api is not None and a.api.commands_handled == handled_a
            # B goes away: the HMI sees its token go, A stays
            await _stop_one(b, tasks[1])
            ev = await hmi.wait_for(lambda e: e.topic == "alive" and e.alive is False, timeout_s=5.0)
            assert ev.cell_id == "cellB"
    finally:
        stop.set()
        await asyncio.wait_for(asyncio.gather(*tasks, return_exceptions=True), 10.0)


async def _stop_one(daemon: Daemon, task: asyncio.Task[None]) -> None:
    # the daemons share one shutdown event in this test; cancelling B's task is the other way to end one
    task.cancel()
    with pytest.raises(asyncio.CancelledError):
        await asyncio.wait_for(task, 5.0)
    assert daemon.api is None
