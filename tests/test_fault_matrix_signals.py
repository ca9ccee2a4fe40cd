"""The fault matrix of docs/reliability.md, the signal columns: every cell state x SIGKILL + restart, SIGTERM.

The daemon is a real ``smartweldd run`` process; the simulated controller (TCP on 127.0.0.1) and the HMI (a
real Zenoh client on loopback) run here. One controller for the module; each test takes the daemon process
that is running (or starts one), drives it into the state, signals it, and checks what the controller did,
that no child process is left, what is on disk and, after SIGKILL, what the restarted daemon shows. The
other columns: tests/test_fault_matrix.py.
"""

from __future__ import annotations

import asyncio
import os
import signal
import sys
import time
from collections.abc import AsyncIterator, Callable
from pathlib import Path

import numpy as np
import pytest
import pytest_asyncio
from procs import children as _children
from procs import gone as _gone

from smartweldd.adapters.zenoh_api import ZenohClient
from smartweldd.api.models import Status
from smartweldd.commands.demo_cycle import free_port, scenario_for
from smartweldd.config import Config, load_config
from smartweldd.protocol.constants import Button, ErrorCode
from smartweldd.sim.controller import SimController
from smartweldd.sim.faults import Faults

REPO = Path(__file__).resolve().parents[1]
SIM_TOML = REPO / "config" / "sim.toml"
STATES = ["idle", "lead_through", "recording", "processing", "ready", "executing", "homing", "fault"]
FAST, CRAWL = 30.0, 0.05

#: 17 daemon starts: about a minute on a quiet machine, several on a loaded one
pytestmark = [pytest.mark.asyncio(loop_scope="module"), pytest.mark.slow]


async def _until(pred: Callable[[], bool], timeout_s: float = 15.0) -> None:
    async with asyncio.timeout(timeout_s):
        while not pred():  # noqa: ASYNC110 - /proc and the sim's state offer nothing to await
            await asyncio.sleep(0.02)  # poll: a subprocess daemon, /proc and its sim offer nothing to await


class Rig:
    """The simulated controller, and the daemon process currently running against it (with its HMI)."""

    def __init__(self, sim: SimController, cfg: Config, data_dir: Path) -> None:
        self.sim, self.cfg, self.data_dir = sim, cfg, data_dir
        self.proc: asyncio.subprocess.Process | None = None
        self.hmi: ZenohClient | None = None
        self.last: Status | None = None

    async def start(self) -> None:
        cmd, st = self.sim.ports
        port = free_port()
        env = {**os.environ, "SMARTWELDD__LINK__COMMAND_PORT": str(cmd), "SMARTWELDD__LINK__STREAM_PORT": str(st),
               "SMARTWELDD__LINK__PEER_TIMEOUT_S": "2.0", "SMARTWELDD__DAEMON__DATA_DIR": f'"{self.data_dir}"',
               "SMARTWELDD__DAEMON__WRITE_PLOTS": "false", "SMARTWELDD__DAEMON__AUTO_CONFIRM": "false",
               "SMARTWELDD__DAEMON__LOG_FORMAT": '"json"',
               "SMARTWELDD__ZENOH__LISTEN": f'["tcp/127.0.0.1:{port}"]'}
        self.proc = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "smartweldd", "run", "--config", str(SIM_TOML), cwd=REPO, env=env,
            stdout=asyncio.subprocess.DEVNULL, stderr=asyncio.subprocess.DEVNULL)
        deadline = time.monotonic() + 60.0
        while True:  # the router listens a second or two after the process starts
            hmi = ZenohClient([f"tcp/127.0.0.1:{port}"], cell_id=self.cfg.daemon.cell_id, timeout_s=15.0)
            try:
                await hmi.__aenter__()
                break
            except Exception:
                if time.monotonic() > deadline or self.proc.returncode is not None:
                    raise
                await asyncio.sleep(0.2)  # poll: a subprocess daemon has no event to await its Zenoh listener
        self.hmi = hmi
        await self.wait(lambda st: st.controller_link == "up", 60.0)

    async def stop_hmi(self) -> None:
        if self.hmi is not None:
            await self.hmi.__aexit__(None, None, None)
            self.hmi = None

    async def wait(self, pred: Callable[[Status], bool], timeout_s: float = 15.0) -> Status:
        """The first status the HMI receives for which ``pred`` holds (the last one seen counts too)."""
        assert self.hmi is not None
        if self.last is not None and pred(self.last):
            return self.last
        async with asyncio.timeout(timeout_s):
            while True:
                ev = await self.hmi.next_event(topics=["status"])
                assert isinstance(ev.payload, Status)
                self.last = ev.payload
                if pred(ev.payload):
                    return ev.payload

    async def wait_state(self, state: str, timeout_s: float = 15.0) -> Status:
        return await self.wait(lambda st: st.state == state, timeout_s)

    def workers(self) -> set[int]:
        assert self.proc is not None
        return {k for k in _children(self.proc.pid)
                if b"spawn_main" in Path(f"/proc/{k}/cmdline").read_bytes()}

    async def drive(self, state: str) -> None:
        """From idle into ``state`` (see tests/test_fault_matrix.py for why each hold works)."""
        sim = self.sim
        assert self.hmi is not None
        match state:
            case "lead_through":
                sim.press(Button.UP)
            case "recording" | "processing":
                sim.press(Button.UP)
                await self.wait_state("lead_through")
                sim.press(Button.DOWN)
                await self.wait_state("recording")
                t0 = sim.t_sim
                await _until(lambda: sim.t_sim - t0 >= 2.5)  # long enough to be processed
                # and one flush of messages into the file (daemon.mcap_flush_s), so a kill leaves something to
                # recover: a non-empty file may hold only the header, which recovers into a .broken file
                await _until(lambda: any(_has_message(p) for p in self.parts()))
                if state == "processing":
                    for pid in self.workers():
                        os.kill(pid, signal.SIGSTOP)  # the job waits in the pipe
                    sim.press(Button.DOWN)
            case "ready" | "executing":
                sim.start_scenario()
                await self.wait_state("ready", 60.0)
                if state == "executing":
                    sim.speed_factor = CRAWL
                    r = await self.hmi.command("execute", {"confirm": True})
                    assert r["ok"], r
                    await _until(lambda: sim.executing)
            case "homing":
                sim.press(Button.UP)
                await self.wait_state("lead_through")
                sim.q_deg = sim.q_deg + np.array([30.0, 10.0, -10.0, 0.0, 10.0, 0.0])  # moved by hand
                sim.speed_factor = CRAWL
                sim.press(Button.UP)
                await _until(lambda: sim.executing)
            case "fault":
                sim.faults = Faults(home_error=ErrorCode.INTERNAL, home_errno=41617)
                r = await self.hmi.command("home")
                assert r["ok"], r
        await self.wait_state(state)

    def parts(self) -> set[Path]:
        return set(self.data_dir.glob("*.mcap.part"))

    def files(self) -> set[Path]:
        return set(self.data_dir.glob("*.mcap"))


def _has_message(part: Path) -> bool:
    """Does the growing ``.part`` file already hold a readable message (read-only, as recovery reads it)?"""
    from mcap.reader import NonSeekingReader

    try:
        with open(part, "rb") as f:
            for _ in NonSeekingReader(f).iter_messages(log_time_order=False):
                return True
    except Exception:  # a record cut in the middle of a write: not yet
        return False
    return False


@pytest_asyncio.fixture(loop_scope="module", scope="module")
async def rig(tmp_path_factory: pytest.TempPathFactory) -> AsyncIterator[Rig]:
    data_dir = tmp_path_factory.mktemp("signals")
    base = load_config(SIM_TOML, environ={})
    cfg = base.model_copy(update={"sim": base.sim.model_copy(update={"family": "open", "seed": 1,
                                                                      "speed_factor": FAST})})
    async with SimController(cfg, scenario_for(cfg), ports=(0, 0), autostart_scenario=False) as sim:
        r = Rig(sim, cfg, data_dir)
        try:
            yield r
        finally:
            await r.stop_hmi()
            if r.proc is not None and r.proc.returncode is None:
                r.proc.kill()
                await r.proc.wait()


async def _fresh(rig: Rig) -> Status:
    """A daemon in idle with the link up (started if none is running), and the controller as it was."""
    sim = rig.sim
    sim.faults = Faults()
    sim.speed_factor = FAST
    if rig.proc is None or rig.proc.returncode is not None:
        await rig.stop_hmi()
        rig.last = None
        await rig.start()
    st = await rig.wait(lambda st: st.controller_link == "up")
    if st.state != "idle":  # the restarted daemon of the last test is in idle: anything else is a bug
        raise AssertionError(f"a fresh daemon is in {st.state}, not idle")
    return st


@pytest.mark.parametrize("state", STATES)
async def test_sigkill_and_restart(rig: Rig, state: str) -> None:
    await _fresh(rig)
    await rig.drive(state)
    assert rig.proc is not None
    kids = _children(rig.proc.pid)
    files = rig.files()
    rig.proc.kill()
    await rig.proc.wait()
    await rig.stop_hmi()
    # the controller notices at once (both sockets close with the process): lead-through off, motion stopped
    await _until(lambda: not rig.sim.lead_through and not rig.sim.executing, 10.0)
    # no child outlives the daemon: the pipeline worker (SIGSTOPped or not) and the resource tracker
    await _until(lambda: all(_gone(k) for k in kids), 10.0)
    st = await _fresh(rig)  # the restart: in idle, or _fresh fails
    assert st.last_error is None  # a fault is not persisted; nothing moves
    assert not rig.parts()  # a .part left by the kill was recovered into a readable .mcap at start-up
    if state in ("recording", "processing"):
        assert len(rig.files() - files) == 1


@pytest.mark.parametrize("state", STATES)
async def test_sigterm(rig: Rig, state: str) -> None:
    await _fresh(rig)
    await rig.drive(state)
    assert rig.proc is not None
    kids = _children(rig.proc.pid)
    files = rig.files()
    t0 = time.monotonic()
    rig.proc.send_signal(signal.SIGTERM)
    async with asyncio.timeout(rig.cfg.daemon.shutdown_timeout_s + 5.0):
        rc = await rig.proc.wait()
    took = time.monotonic() - t0
    await rig.stop_hmi()
    assert rc == 0
    assert took < rig.cfg.daemon.shutdown_timeout_s + 2.0  # the drain is bounded by the config, not by a job
    # the daemon left the controller safe: motion aborted, lead-through off, stream stopped
    await _until(lambda: not rig.sim.lead_through and not rig.sim.executing, 5.0)
    await _until(lambda: all(_gone(k) for k in kids), 10.0)
    assert not rig.parts()  # the open demonstration was finished, not left half-written
    if state in ("recording", "processing"):
        assert len(rig.files() - files) == 1
