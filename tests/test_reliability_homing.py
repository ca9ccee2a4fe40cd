"""A home that fails (issue 15: "the cell sat in homing >= 25 s with no motion and no fault").

RAPID (rapid/SmartWeldMotion.mod) can fail a home in four ways, and the simulator does each exactly as the
RAPID would (sim/faults.py):

- ``errno``: MoveAbsJ in SwGoHome raises an ERRNO its ERROR handler catches: ERROR(code, move -1), then
  HOME_DONE(ERROR); the ACK OK went out before (``Faults.home_error``);
- ``refused``: SwCmdHome refuses HOME with the motors off: ERROR(MOTORS_OFF) + ACK REFUSED (C3);
- ``stopped``: a protective stop during MoveAbsJ, which RAPID cannot catch: no HOME_DONE, only STATE
  program_running 0 (M5);
- ``slow``: the arm never gets home (the sim's clock nearly stopped: a speed override at its minimum):
  bounded by ``link.home_timeout_s``, then the daemon aborts the motion.

Each must end in fault with the reason on the HMI, within the bound the config states for it. Real daemon,
real sim over TCP on 127.0.0.1, the HMI as a real Zenoh client on loopback.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from simcell import sim_config, status_is

from smartweldd.adapters.zenoh_api import ZenohClient
from smartweldd.api.models import Status
from smartweldd.commands.demo_cycle import sim_cell
from smartweldd.config import Config
from smartweldd.protocol.constants import ErrorCode
from smartweldd.sim.faults import Faults

REPO = Path(__file__).resolve().parents[1]
#: the home timeout of these tests (config: link.home_timeout_s, 120 s on a cell PC)
HOME_TIMEOUT_S = 1.5


def _cfg(tmp_path: Path) -> Config:
    return sim_config(tmp_path, speed=3.0, link={"home_timeout_s": HOME_TIMEOUT_S})


CASES = {
    # how it fails: (the Faults, the words the HMI's reason must hold, the config bound it must come within)
    "errno_joint_limit": (Faults(home_error=ErrorCode.JOINT_LIMIT), ["homing failed", "JOINT_LIMIT"], "command"),
    "errno_internal": (Faults(home_error=ErrorCode.INTERNAL, home_errno=41617),
                       ["homing failed", "INTERNAL", "errno 41617"], "command"),
    "refused": (Faults(), ["homing failed", "MOTORS_OFF"], "command"),
    "stopped": (Faults(), ["homing failed", "program stopped"], "command"),
    "slow": (Faults(), ["homing failed", "not done within 1.5 s"], "home"),
}


@pytest.mark.parametrize("how", list(CASES))
async def test_a_failed_home_faults_with_the_reason_on_the_hmi(tmp_path: Path, how: str) -> None:
    faults, words, bound = CASES[how]
    cfg = _cfg(tmp_path)
    async with sim_cell(cfg, faults=faults, data_dir=str(tmp_path), autostart=False) as (sim, daemon), \
            ZenohClient([daemon.cfg.zenoh.listen[0]], cell_id=daemon.cell_id, timeout_s=30.0) as hmi:
        await hmi.wait_for(status_is("idle", "up"))
        # the operator left the arm away from home, so homing has a way to go
        sim.q_deg = np.asarray(cfg.robot.home_deg, dtype=float) + np.array([40.0, 10.0, -10.0, 20.0, 15.0, 0.0])
        q_before = sim.q_deg.copy()
        if how == "refused":
            sim.set_motors(False)
        r = await hmi.command("home")
        assert r["ok"], r
        await hmi.wait_for(status_is("homing"), timeout_s=5.0)
        t0 = time.monotonic()
        if how == "stopped":
            await hmi.wait_for(lambda e: sim.executing, timeout_s=5.0)  # MoveAbsJ runs
            sim.protective_stop()
        elif how == "slow":
            sim.speed_factor = 0.05  # the arm crawls (servo ticks of 0.2 s): not home within home_timeout_s
        limit = cfg.link.command_timeout_s if bound == "command" else HOME_TIMEOUT_S + cfg.link.command_timeout_s
        ev = await hmi.wait_for(status_is("fault"), timeout_s=limit)
        waited = time.monotonic() - t0
        st = ev.payload
        assert isinstance(st, Status) and st.last_error is not None
        for w in words:
            assert w in st.last_error.reason, (w, st.last_error.reason)
        assert daemon.status().state == "fault"
        if how == "slow":
            assert waited >= HOME_TIMEOUT_S * 0.9  # the fault is the home timeout's, not something else's
            # the daemon aborted the crawling motion: the controller answered HOME_DONE(ABORTED)
            await hmi.wait_for(lambda e: not sim.executing, timeout_s=5.0)
        if how.startswith("errno"):
            assert sim.log.errors_sent[-1].code is faults.home_error
            assert np.allclose(sim.q_deg, q_before)  # MoveAbsJ raised before the arm moved
        # the fault is not a dead end: with the cause gone, home from the HMI clears it
        sim.faults = Faults()
        sim.speed_factor = 20.0  # home well within HOME_TIMEOUT_S
        if how == "refused":
            sim.set_motors(True)
        if how == "stopped":
            sim.restart_program()
            await hmi.wait_for(status_is("fault", "up"), timeout_s=10.0)
        r = await hmi.command("home")
        assert r["ok"], r
        await hmi.wait_for(status_is("idle"), timeout_s=30.0)
        assert np.allclose(sim.q_deg[:5], np.asarray(cfg.robot.home_deg)[:5], atol=1e-6)

