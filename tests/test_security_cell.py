"""Issue 12 on the whole simulated cell (daemon and sim over real TCP and Zenoh on loopback): an unusable
request is refused with bad_input and changes nothing, and no move list of a cycle that was aborted or
faulted is ever executed - neither by auto_confirm (the sim config) nor by an operator's confirmation."""

from __future__ import annotations

import asyncio
from pathlib import Path

from simcell import sim_config, status_is

from smartweldd.adapters.zenoh_client import ClientEvent, ZenohClient
from smartweldd.api.models import Status
from smartweldd.commands.demo_cycle import sim_cell
from smartweldd.config import Config

REPO = Path(__file__).resolve().parents[1]


def _cfg(tmp_path: Path, speed: float = 15.0) -> Config:
    # this machine is shared and loaded: a 1 s silence is not what these tests are about
    return sim_config(tmp_path, speed=speed, link={"peer_timeout_s": 5.0})


async def test_a_pattern_off_the_table_is_bad_input_and_changes_nothing(tmp_path: Path) -> None:
    # issue 12: set_pattern with x = 1e300 sent the cell to fault
    async with sim_cell(_cfg(tmp_path), data_dir=str(tmp_path), autostart=False) as (_sim, daemon), \
            ZenohClient([daemon.cfg.zenoh.listen[0]], cell_id=daemon.cell_id, timeout_s=10.0) as hmi:
        await hmi.wait_for(status_is("idle", "up"))
        before = daemon.pattern
        for wp, field in (({"x_mm": 1e300, "y_mm": 0, "rz_deg": 0}, "workpieces.0.x_mm"),
                          ({"x_mm": 0, "y_mm": -5000, "rz_deg": 0}, "workpieces.0.y_mm"),
                          ({"x_mm": 0, "y_mm": 0, "rz_deg": 1e9}, "workpieces.0.rz_deg")):
            r = await hmi.command("set_pattern", {"workpieces": [wp]})
            assert r["ok"] is False and r["error"]["code"] == "bad_input", r
            assert (r["error"]["field"] == field and "off the table" in r["error"]["reason"]) or "turn" in \
                r["error"]["reason"]
        assert daemon.pattern is before and daemon.machine.state.value == "idle"
        r = await hmi.command("get_status")
        assert r["status"]["state"] == "idle" and r["status"]["last_error"] is None


async def test_abort_while_processing_drops_the_move_list(tmp_path: Path) -> None:
    # the sim config auto-confirms: before, the result of the aborted cycle went on to execute by itself
    seen: list[str] = []
    async with sim_cell(_cfg(tmp_path), data_dir=str(tmp_path), autostart=False) as (sim, daemon), \
            ZenohClient([daemon.cfg.zenoh.listen[0]], cell_id=daemon.cell_id, timeout_s=10.0) as hmi:
        await hmi.wait_for(status_is("idle", "up"))
        sim.start_scenario()
        await hmi.wait_for(status_is("processing"), timeout_s=20.0)
        r = await hmi.command("abort")
        assert r["ok"] is True, r

        def fault_or_run(ev: ClientEvent) -> bool:
            if isinstance(ev.payload, Status):
                seen.append(ev.payload.state)
                return ev.payload.state in ("fault", "executing", "ready")
            return False

        ev = await hmi.wait_for(fault_or_run, timeout_s=60.0)
        assert isinstance(ev.payload, Status) and ev.payload.state == "fault", seen
        assert ev.payload.last_error is not None
        assert "dropped" in ev.payload.last_error.reason or "aborted" in ev.payload.last_error.reason
        assert not ev.payload.has_movelist
        r = await hmi.command("get_movelist")
        assert r["ok"] and r["movelist"] is None
        r = await hmi.command("home")  # clearing the fault brings no list back
        assert r["ok"], r
        await hmi.wait_for(status_is("idle"), timeout_s=20.0)
        assert not sim.executing
    assert "executing" not in seen


async def test_a_list_from_a_faulted_cycle_is_not_executed_even_when_confirmed(tmp_path: Path) -> None:
    async with sim_cell(_cfg(tmp_path, speed=5.0), data_dir=str(tmp_path), autostart=False) as (sim, daemon), \
            ZenohClient([daemon.cfg.zenoh.listen[0]], cell_id=daemon.cell_id, timeout_s=10.0) as hmi:
        await hmi.wait_for(status_is("idle", "up"))
        sim.start_scenario()
        await hmi.wait_for(lambda e: e.topic == "progress", timeout_s=30.0)
        sim.drop_connections()  # the cycle faults while executing
        await hmi.wait_for(status_is("fault", "up"), timeout_s=15.0)
        r = await hmi.command("home")
        assert r["ok"], r
        await hmi.wait_for(status_is("ready"), timeout_s=20.0)
        r = await hmi.command("execute", {"confirm": True})
        assert r["ok"] is False and r["error"]["code"] == "rejected", r
        assert "a cycle that faulted" in r["error"]["reason"]
        assert daemon.machine.state.value == "ready"  # nothing changed
        await asyncio.sleep(0)  # a scheduling point, not a delay: whatever the refusal set off runs first
        # an operator's reprocess makes a new list in a clean cycle; that one may run again
        r = await hmi.command("reprocess")
        assert r["ok"], r
        await hmi.wait_for(status_is("executing"), timeout_s=30.0)  # (the sim config auto-confirms it)
