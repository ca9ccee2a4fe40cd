"""The daemon when the controller stops in a way RAPID cannot report (issue 9): a protective stop or the
motors going off during EXECUTE or HOME. The only sign is STATE (program_running 0 / motors_on 0); the v1
daemon waited execute_timeout_s (30 min) for an EXEC_DONE that never comes. Real daemon, real sim, real
TCP and Zenoh on 127.0.0.1."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from simcell import sim_config, status_is

from smartweldd.adapters.zenoh_api import ZenohClient
from smartweldd.api.models import Status
from smartweldd.commands.demo_cycle import sim_cell
from smartweldd.config import Config

REPO = Path(__file__).resolve().parents[1]


def _cfg(tmp_path: Path) -> Config:
    return sim_config(tmp_path, speed=3.0)


@pytest.mark.parametrize("stop", ["protective_stop", "motors_off"])
async def test_a_stop_the_controller_cannot_report_faults_within_a_second(tmp_path: Path, stop: str) -> None:
    async with sim_cell(_cfg(tmp_path), data_dir=str(tmp_path), autostart=False) as (sim, daemon), \
            ZenohClient([daemon.cfg.zenoh.listen[0]], cell_id=daemon.cell_id, timeout_s=60.0) as hmi:
        await hmi.wait_for(status_is("idle"))
        sim.start_scenario()
        await hmi.wait_for(lambda e: e.topic == "progress", timeout_s=60.0)
        t0 = time.monotonic()
        if stop == "protective_stop":
            sim.protective_stop()
        else:
            sim.set_motors(False)
        ev = await hmi.wait_for(status_is("fault"), timeout_s=5.0)
        assert time.monotonic() - t0 < 1.0
        assert isinstance(ev.payload, Status) and ev.payload.last_error is not None
        word = "program stopped" if stop == "protective_stop" else "motors went off"
        assert word in ev.payload.last_error.reason
        assert daemon.status().state == "fault"
