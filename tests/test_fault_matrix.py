"""The fault matrix of docs/reliability.md, in-process columns: every cell state x controller loss, stall,
garbage on the link, duplicated button edges, a motion error, disk full (issue 15).

One real cell for the whole module (the simulated controller over TCP on 127.0.0.1, the daemon, the HMI as a
real Zenoh client on loopback), because a cell costs a second to start and there are 48 tests. Each test
brings the cell back to idle first (:meth:`Cell.reset`, the operator's own ways out), drives it into the state
the way an operator would, injects the fault, and checks the state afterwards, what the HMI was told and
what is on disk. The data directory is a small tmpfs of its own when the tests run as root, so "disk full" is
a real ENOSPC; otherwise those tests are skipped. The SIGKILL and SIGTERM columns need a daemon process of
their own: tests/test_fault_matrix_signals.py.

How each state is held long enough to inject into it: ``processing`` by stopping the pipeline worker with
SIGSTOP (a real process, stopped by the kernel; SIGCONT lets it finish), ``executing`` and ``homing`` by
slowing the simulated controller's clock once the motion runs.
"""

from __future__ import annotations

import asyncio
import contextlib
import errno
import os
import signal
import subprocess
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import pytest_asyncio

from smartweldd.adapters.zenoh_api import ClientEvent, ZenohClient
from smartweldd.api.models import Status
from smartweldd.commands.demo_cycle import sim_cell
from smartweldd.config import Config, load_config
from smartweldd.daemon import Daemon
from smartweldd.protocol.behaviour import motion_error
from smartweldd.protocol.constants import Button, ErrorCode
from smartweldd.sim.controller import SimController
from smartweldd.sim.faults import Faults

REPO = Path(__file__).resolve().parents[1]
STATES = ["idle", "lead_through", "recording", "processing", "ready", "executing", "homing", "fault"]
#: the sim's speed while the cell is driven (the "open" demonstration: 9.7 s of it take 0.3 s)
FAST = 30.0
#: the sim's speed that holds a motion: servo ticks of 0.2 s, the arm crawls
CRAWL = 0.05

pytestmark = pytest.mark.asyncio(loop_scope="module")


def _status(ev: ClientEvent) -> Status | None:
    return ev.payload if isinstance(ev.payload, Status) else None


@dataclass
class Cell:
    sim: SimController
    daemon: Daemon
    hmi: ZenohClient
    cfg: Config
    data_dir: Path
    tmpfs: bool

    @property
    def state(self) -> str:
        return self.daemon.machine.state.value

    async def wait(self, pred: Callable[[Status], bool], timeout_s: float = 15.0) -> Status:
        """The daemon's status once ``pred`` holds, re-checked on every HMI event (a status is published on
        each change and every status_heartbeat_s, so this needs no clock of its own)."""
        async with asyncio.timeout(timeout_s):
            while not pred(st := self.daemon.status()):
                await self.hmi.next_event()
        return st

    async def told(self, pred: Callable[[Status], bool], timeout_s: float = 15.0) -> Status:
        """The first status *the HMI received* for which ``pred`` holds (older queued ones are passed over)."""
        ev = await self.hmi.wait_for(lambda e: (st := _status(e)) is not None and pred(st), timeout_s=timeout_s)
        st = _status(ev)
        assert st is not None
        return st

    async def wait_state(self, *states: str, timeout_s: float = 15.0) -> Status:
        return await self.wait(lambda st: st.state in states, timeout_s)

    async def link_up(self) -> None:
        await self.wait(lambda st: st.controller_link == "up")

    async def command(self, name: str, payload: dict[str, object] | None = None) -> dict[str, object]:
        r = await self.hmi.command(name, payload)
        assert r["ok"], r
        return r

    async def until(self, pred: Callable[[], bool], timeout_s: float = 10.0) -> None:
        """Until ``pred`` holds: checked on each of the sim's servo ticks and frames (``wait_until``), the
        moments the controller's or the daemon's state can change in this one-loop cell."""
        await self.sim.wait_until(pred, timeout_s)

    async def through(self) -> None:
        """Until every frame the controller sent so far has been handled by the daemon: the link's events
        are handled in order, and the recorder notes the controller clock of each joint sample it sees."""
        t_ms = self.sim._wire_ms()
        await self.sim.wait_until(lambda: (self.daemon.recorder._last_ctrl_ms or -1) > t_ms, 10.0)

    # ------------------------------------------------------------------------------------- the world
    def worker(self, sig: signal.Signals) -> None:
        pid = self.daemon.runner.worker.child_pid
        if pid is not None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, sig)

    def fill_disk(self) -> None:
        """Fill the tmpfs until the kernel says ENOSPC: a real full disk."""
        with (self.data_dir / "filler").open("ab", buffering=0) as f:
            try:
                while True:
                    f.write(b"\0" * (1 << 20))
            except OSError as exc:
                assert exc.errno == errno.ENOSPC
        assert os.statvfs(self.data_dir).f_bavail * os.statvfs(self.data_dir).f_frsize < (1 << 20)

    def free_disk(self) -> None:
        (self.data_dir / "filler").unlink(missing_ok=True)

    async def reset(self) -> None:
        """Back to idle with the link up and the simulated world as it was, by the operator's ways out."""
        while not self.hmi.events.empty():  # what the last test left unread
            self.hmi.events.get_nowait()
        self.worker(signal.SIGCONT)
        self.free_disk()
        sim = self.sim
        sim.faults = Faults()
        sim.speed_factor = FAST
        if not sim.motors_on:
            sim.set_motors(True)
        if not sim.program_running:
            # the operator restarts the program on the FlexPendant: its command socket closes, so the
            # daemon reconnects (a new session) before anything else can be asked of it
            assert self.daemon.link is not None
            sessions = self.daemon.link.stats.sessions
            sim.restart_program()
            await self.until(lambda: self.daemon.link is not None and self.daemon.link.stats.sessions > sessions
                             and self.daemon.status().controller_link == "up")
        for _ in range(12):
            await self.link_up()
            match self.state:
                case "idle":
                    return
                case "fault" | "ready":
                    await self.command("discard")
                    await self.wait_state("idle", "lead_through")
                case "lead_through":
                    sim.press(Button.UP)
                    # a fast home can be over (ready) before the first status after the press is read
                    await self.wait_state("homing", "idle", "ready")
                case "recording":
                    await self.command("abort")
                    await self.wait_state("lead_through")
                case "executing":
                    await self.command("abort")
                    await self.wait_state("ready", "fault")
                case "processing" | "homing":
                    await self.wait(lambda st: st.state not in ("processing", "homing"), 30.0)
        raise AssertionError(f"the cell did not come back to idle: {self.state}")

    # ----------------------------------------------------------------------------------- the drive
    async def drive(self, state: str) -> None:
        """From idle into ``state``, as an operator (or the controller) would get it there."""
        sim = self.sim
        match state:
            case "idle":
                pass
            case "lead_through":
                sim.press(Button.UP)
            case "recording":
                sim.press(Button.UP)
                await self.wait_state("lead_through")
                sim.press(Button.DOWN)
                await self.wait_state("recording")
                # long enough to be processed (validate_recording wants 2 s of it)
                await self.until(lambda: (self.daemon.recorder.demo_t() or 0.0) >= 2.5)
            case "processing":
                await self.drive("recording")
                self.worker(signal.SIGSTOP)  # the job waits in the pipe until SIGCONT
                sim.press(Button.DOWN)
            case "ready":
                sim.start_scenario()  # the scripted demonstration: up, down, the seam, down, up
                await self.wait_state("ready", timeout_s=60.0)
            case "executing":
                await self.drive("ready")
                sim.speed_factor = CRAWL  # the list will crawl: its first move lasts minutes
                await self.command("execute", {"confirm": True})
                await self.wait_state("executing")
                await self.until(lambda: sim.executing)
            case "homing":
                sim.press(Button.UP)
                await self.wait_state("lead_through")
                sim.q_deg = sim.q_deg + np.array([30.0, 10.0, -10.0, 0.0, 10.0, 0.0])  # moved by hand
                sim.speed_factor = CRAWL  # nothing moves in lead-through; the home to come will crawl
                sim.press(Button.UP)
                await self.wait_state("homing")
                await self.until(lambda: sim.executing)  # MoveAbsJ runs
            case "fault":
                sim.faults = Faults(home_error=ErrorCode.INTERNAL, home_errno=41617)
                await self.command("home")
        await self.wait_state(state)
        assert self.state == state


def _mount_tmpfs(where: Path, size_mb: int) -> bool:
    if os.geteuid() != 0:
        return False
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size_mb}m", "tmpfs", str(where)],
                       capture_output=True, check=False)
    return r.returncode == 0


@pytest_asyncio.fixture(loop_scope="module", scope="module")
async def cell(tmp_path_factory: pytest.TempPathFactory) -> AsyncIterator[Cell]:
    data_dir = tmp_path_factory.mktemp("matrix") / "data"
    data_dir.mkdir()
    tmpfs = _mount_tmpfs(data_dir, 48)
    base = load_config(REPO / "config" / "sim.toml", environ={})
    cfg = base.model_copy(update={
        "sim": base.sim.model_copy(update={"family": "open", "seed": 1, "speed_factor": FAST}),
        # 2 s of silence is a lost link (the sim file's 1 s is for quick tests; this machine is loaded)
        "link": base.link.model_copy(update={"peer_timeout_s": 2.0, "heartbeat_s": 0.2}),
        "daemon": base.daemon.model_copy(update={
            "data_dir": str(data_dir), "pattern_file": None, "write_plots": False, "auto_confirm": False,
            "min_free_mb": 2.0}),
    })
    try:
        async with sim_cell(cfg, data_dir=str(data_dir), autostart=False) as (sim, daemon), \
                ZenohClient([daemon.cfg.zenoh.listen[0]], cell_id=daemon.cell_id, timeout_s=15.0) as hmi:
            c = Cell(sim, daemon, hmi, cfg, data_dir, tmpfs)
            await c.wait_state("idle")
            await c.link_up()
            try:
                yield c
            finally:
                c.worker(signal.SIGCONT)
    finally:
        if tmpfs:
            await asyncio.to_thread(subprocess.run, ["umount", "-l", str(data_dir)], check=False)


# --------------------------------------------------------------------------------- link faults
#: the state after the link is lost in each state (the transition table's answer, here end to end)
AFTER_LOSS = {"idle": "idle", "lead_through": "fault", "recording": "fault", "processing": "fault",
              "ready": "ready", "executing": "fault", "homing": "fault", "fault": "fault"}


async def _link_fault(c: Cell, state: str, inject: Callable[[], None], bound_s: float) -> None:
    await c.reset()
    await c.drive(state)
    assert c.daemon.link is not None
    sessions = c.daemon.link.stats.sessions
    demos = len(c.daemon.metrics.demos)
    inject()
    after = AFTER_LOSS[state]
    if after == "fault" and state != "fault":
        st = await c.told(lambda st: st.state == "fault", timeout_s=bound_s)
        assert st.last_error is not None and "lost" in st.last_error.reason, st.last_error
    # it reconnects by itself (a new session), and the state is the table's
    await c.wait(lambda st: c.daemon.link is not None and c.daemon.link.stats.sessions > sessions
                 and st.controller_link == "up", timeout_s=bound_s + 10.0)
    assert c.state == after
    await c.told(lambda st: st.state == after and st.controller_link == "up")
    if state in ("lead_through", "recording"):
        assert not c.sim.lead_through  # RAPID SwLinkLost: lead-through has no owner any more
    if state in ("executing", "homing"):
        assert not c.sim.executing  # RAPID SwLinkLostInMotion: the motion stopped with the link
    if state == "recording":  # the partial demonstration was finished into a readable file
        paths = await c.daemon.recorder.wait_written(demos + 1, timeout_s=10.0)
        assert paths[-1].suffix == ".mcap" and paths[-1].exists()


@pytest.mark.parametrize("state", STATES)
async def test_controller_loss(cell: Cell, state: str) -> None:
    # RST on both sockets (a controller restart): noticed at once, not after peer_timeout_s
    await _link_fault(cell, state, cell.sim.drop_connections, bound_s=cell.cfg.link.peer_timeout_s)


@pytest.mark.parametrize("state", STATES)
async def test_stall(cell: Cell, state: str) -> None:
    # nothing at all for longer than peer_timeout_s: noticed within it (plus a status period)
    timeout = cell.cfg.link.peer_timeout_s
    await _link_fault(cell, state, lambda: cell.sim.stall(timeout + 1.0),
                      bound_s=timeout + cell.cfg.zenoh.status_heartbeat_s + 1.0)


@pytest.mark.parametrize("state", STATES)
async def test_garbage_on_the_link(cell: Cell, state: str) -> None:
    # bytes that are no frame (bad magic, CRC): the session ends with a protocol error and reconnects
    await _link_fault(cell, state, lambda: cell.sim.send_garbage(64), bound_s=cell.cfg.link.peer_timeout_s)


# ------------------------------------------------------------------------------------- buttons
#: the press in each state, and the state one press (not two) leads to
PRESS = {"idle": (Button.UP, "lead_through"), "lead_through": (Button.DOWN, "recording"),
         "recording": (Button.DOWN, "processing"), "processing": (Button.UP, "processing"),
         "ready": (Button.UP, "lead_through"), "executing": (Button.UP, "executing"),
         "homing": (Button.UP, "homing"), "fault": (Button.UP, "fault")}


@pytest.mark.parametrize("state", STATES)
async def test_duplicated_button_edges(cell: Cell, state: str) -> None:
    """Every edge sent twice with the same edge number (a bouncing contact, a resent frame): it acts once."""
    await cell.reset()
    await cell.drive(state)
    button, after = PRESS[state]
    if state == "recording":
        cell.worker(signal.SIGSTOP)  # the stop press leads to processing, which is held there
    cell.sim.faults = Faults(duplicate_buttons=True)
    cell.sim.press(button)
    await cell.through()  # both copies of both edges are through the daemon
    # one transition, not two: a doubled up in ready would have gone on to homing, a doubled down in
    # lead_through would have stopped the recording it started
    assert cell.state == after
    st = await cell.wait_state(after)
    if state in ("executing", "homing"):
        assert st.last_error is None


# ----------------------------------------------------------------------------------- motion error
@pytest.mark.parametrize("state", STATES)
async def test_motion_error(cell: Cell, state: str) -> None:
    """In motion: a stop the controller cannot report (protective stop) faults within a second. Outside
    motion: an ERROR frame from the controller changes nothing (nothing runs that it could belong to)."""
    await cell.reset()
    await cell.drive(state)
    if state in ("executing", "homing"):
        cell.sim.protective_stop()
        st = await cell.wait_state("fault", timeout_s=cell.cfg.link.command_timeout_s)
        assert st.last_error is not None and "program stopped" in st.last_error.reason
        return
    cell.sim._error(motion_error(ErrorCode.JOINT_LIMIT, 3))  # what RAPID's SwSendError sends
    await cell.through()
    assert cell.state == state
    st = await cell.wait(lambda st: True)
    assert st.state == state, st
    assert cell.daemon.link is not None and cell.daemon.link.last_controller_error is not None
    assert cell.daemon.link.last_controller_error.code is ErrorCode.JOINT_LIMIT


# ------------------------------------------------------------------------------------- disk full
@pytest.mark.parametrize("state", STATES)
async def test_disk_full(cell: Cell, state: str) -> None:
    """The data directory's file system fills up (a real ENOSPC on a tmpfs of the test's own)."""
    if not cell.tmpfs:
        pytest.skip("a real full disk needs a tmpfs of its own (run as root)")
    await cell.reset()
    parts = set(cell.data_dir.glob("*.part"))
    if state in ("recording", "processing"):
        # a real demonstration, so that it makes a move list: the disk fills while it records, or while
        # the pipeline works on it (the worker held with SIGSTOP until the disk is full)
        if state == "processing":
            cell.worker(signal.SIGSTOP)
        cell.sim.start_scenario()
        await cell.wait_state(state, timeout_s=30.0)
        cell.fill_disk()
        cell.worker(signal.SIGCONT)
        # the samples are kept in memory: the demonstration still becomes a move list, and the HMI is told
        # that its file could not be written (the .part file keeps what reached the disk)
        st = await cell.told(lambda st: st.last_error is not None and "could not be written" in
                             st.last_error.reason, timeout_s=30.0)
        assert "No space left on device" in st.last_error.reason  # type: ignore[union-attr]
        st = await cell.wait_state("ready", "fault", timeout_s=30.0)
        assert st.state == "ready" and st.has_movelist, st
        assert set(cell.data_dir.glob("*.part")) - parts  # what reached the disk, for recovery
        return
    await cell.drive(state)
    cell.fill_disk()
    if state in ("executing", "homing"):
        cell.sim.speed_factor = FAST  # the motion goes on to its end: nothing is written while it runs
        st = await cell.wait_state("ready", "idle", "fault", timeout_s=60.0)
        assert st.state in ("ready", "idle"), st
        return
    # nothing runs and nothing is written: the state stays; the next recording is refused, the HMI says why
    assert cell.state == state
    if state == "fault":
        await cell.command("discard")
        await cell.wait_state("idle")
    if state in ("fault", "ready", "idle"):
        cell.sim.press(Button.UP)
        await cell.wait_state("lead_through")
    cell.sim.press(Button.DOWN)
    st = await cell.told(lambda st: st.last_error is not None and "disk full" in st.last_error.reason, 10.0)
    assert st.state == "lead_through"
    assert "daemon.min_free_mb" in st.last_error.reason  # type: ignore[union-attr]
    assert set(cell.data_dir.glob("*.part")) == parts  # no half-made file
