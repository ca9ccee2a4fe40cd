"""The cell daemon: one asyncio TaskGroup that wires the controller link, the state machine, the recorder,
the processing runner, the robot commander and the Zenoh API together (``smartweldd run``; docs/daemon.md).

Everything that decides *what* happens is in :mod:`smartweldd.cell.machine` (pure); the daemon turns the
outside world into machine events and hands the machine's actions to the part whose job they are:

- link events (joint samples, ASI button edges, link up/down) and HMI commands (Zenoh queryables) come in
  through :mod:`smartweldd.daemon.inputs`; a rejected event answers ``rejected`` with the machine's reason and
  changes nothing;
- recording actions go to the :class:`~smartweldd.daemon.recorder.Recorder` (the MCAP writer in its own thread,
  the samples, the decimated live path);
- ``Process`` goes to the :class:`~smartweldd.daemon.processing.ProcessingRunner`, which runs the pipeline in a
  pre-warmed child process (:class:`~smartweldd.adapters.worker.PipelineWorker`), publishes the move list and
  writes it, with the diagnostics and plots, into the MCAP file;
- robot actions go to the :class:`~smartweldd.daemon.commander.RobotCommander` (one ordered command worker;
  motion waits in their own tasks so an abort is never queued behind them);
- ``PublishStatus`` goes to the :class:`~smartweldd.daemon.status.StatusBoard` (Zenoh status, sd_notify STATUS=,
  the log context).

Lifecycle (hypercorn style): :meth:`Daemon.run` takes an injectable ``shutdown_trigger``; ``smartweldd run``
wires SIGTERM/SIGINT to it. On shutdown the daemon sends STOPPING=1, aborts any motion, turns lead-through
off, finishes the open MCAP file, and closes Zenoh and the link - all within ``daemon.shutdown_timeout_s``.
sd_notify: READY=1 once Zenoh is open and the controller link is up, STATUS=<state> on every change,
WATCHDOG=1 from the event loop at half of WATCHDOG_USEC (a stalled loop stops the pings).
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any

from smartweldd.adapters.foxglove_live import LiveView
from smartweldd.adapters.link import ControllerLink
from smartweldd.adapters.logging import CellLogContext, bind_cell_context, get_logger
from smartweldd.adapters.mcap import recover
from smartweldd.adapters.sdnotify import Notifier
from smartweldd.adapters.storage import room_problem
from smartweldd.adapters.zenoh_api import ZenohApi
from smartweldd.api.models import ErrorCode, ErrorInfo, Status
from smartweldd.cell import machine as m
from smartweldd.config import Config, is_loopback_host
from smartweldd.daemon.commander import RobotCommander
from smartweldd.daemon.demo import DemoState
from smartweldd.daemon.inputs import CommandHandler, LinkInput
from smartweldd.daemon.metrics import Metrics
from smartweldd.daemon.processing import ProcessingRunner
from smartweldd.daemon.recorder import Recorder
from smartweldd.daemon.status import StatusBoard
from smartweldd.daemon.tasks import BackgroundTasks, Signal
from smartweldd.daemon.weldrun import WeldRun
from smartweldd.errors import ConfigError, LinkError, SmartweldError, StateError
from smartweldd.pipeline.pattern import Pattern

log = get_logger("smartweldd.daemon")


def check_config(cfg: Config) -> None:
    """Cross-section rules. The config validators (smartweldd/config.py) already refuse auto_confirm off the
    local sim and an unauthenticated listener off loopback; this re-checks a Config built in code."""
    if cfg.daemon.auto_confirm and not (cfg.sim.enabled and is_loopback_host(cfg.link.host)):
        raise ConfigError("daemon.auto_confirm executes without an operator's confirmation: it is allowed "
                          "only with sim.enabled = true and link.host on loopback", key="daemon.auto_confirm")


def _leaves(eg: BaseExceptionGroup[BaseException]) -> list[BaseException]:
    out: list[BaseException] = []
    for e in eg.exceptions:
        out.extend(_leaves(e) if isinstance(e, BaseExceptionGroup) else [e])
    return out


def result_refusal(demo: DemoState, machine: m.CellMachine) -> str | None:
    """Why a finished processing result may not become the move list (None: it may): its cycle faulted or
    was aborted, or the cell has left processing (issue 12)."""
    if demo.tainted is not None:
        return f"its cycle {demo.tainted}"
    if machine.state is not m.State.PROCESSING:
        return f"the cell is {machine.state.value}, not processing"
    return None


class _Shutdown(Exception):
    """Raised inside the TaskGroup to end it when the shutdown trigger fires."""


class Daemon:
    """One cell. ``await Daemon(cfg).run(shutdown_trigger)``; see the module docstring."""

    def __init__(self, cfg: Config, *, notifier: Notifier | None = None) -> None:
        check_config(cfg)
        self.cfg = cfg
        self.cell_id = cfg.daemon.cell_id
        self.data_dir = Path(cfg.daemon.data_dir)
        self.notifier = notifier if notifier is not None else Notifier()
        self.machine = m.CellMachine()
        self.metrics = Metrics()
        self.demo = DemoState()
        self.log_ctx = CellLogContext(cell_id=self.cell_id, state=self.machine.state.value)
        self.tasks = BackgroundTasks(cfg.daemon.shutdown_timeout_s * 0.2)
        self.board = StatusBoard(self.cell_id, self.machine, self.demo, self.notifier, self.log_ctx)
        self.recorder = Recorder(cfg, self.demo, self.metrics, self.tasks, model=cfg.robot.model(),
                                 log_ctx=self.log_ctx)
        self.recorder.on_file_error = self.board.tell  # disk full while writing: the HMI is told
        self.runner = ProcessingRunner(cfg, self.demo, self.recorder, self.metrics, self.tasks,
                                       self.try_dispatch, refusal=lambda: result_refusal(self.demo, self.machine))
        self.commander = RobotCommander(cfg.daemon, self.demo, self.machine, self.tasks, self.try_dispatch)
        self.weld = self.commander.weld = WeldRun(self.recorder, self.board, self.tasks)
        self.link: ControllerLink | None = None
        self.api: ZenohApi | None = None
        #: set once shutdown began: commands are refused from then on
        self.stopping = False
        #: fires on every state change (``await daemon.wait_state(...)``)
        self.state_changed = Signal()
        self._started = asyncio.Event()
        self._ready_sent = False
        self._auto_confirmed_gen = -1

    @property
    def pattern(self) -> Pattern:
        return self.runner.pattern

    # ------------------------------------------------------------------------------------------ lifecycle
    async def run(self, shutdown_trigger: Callable[[], Awaitable[Any]] | None = None) -> None:
        """Run until ``shutdown_trigger()`` returns (default: forever); raises only on a real failure."""
        bind_cell_context(self.log_ctx)  # before any task starts, so all of them carry this cell's fields
        self.data_dir.mkdir(parents=True, exist_ok=True)
        recovered = await asyncio.to_thread(recover, self.data_dir)
        for p in recovered:
            log.warning("mcap_recovered", path=str(p))
        await self.recorder.apply_retention()
        self.board.update_log_context()
        trigger = shutdown_trigger or asyncio.Event().wait
        self.runner.worker.start()
        try:
            await self._run(trigger)
        except BaseExceptionGroup as eg:
            # one deliberate error (a refused controller link, Zenoh that cannot open) ends the daemon with
            # its own message and exit code rather than a task group's traceback
            leaves = _leaves(eg)
            errors = [e for e in leaves if isinstance(e, SmartweldError)]
            if errors and len(errors) == len(leaves):
                raise errors[0] from eg
            raise
        finally:
            self.runner.worker.close()

    async def _run(self, trigger: Callable[[], Awaitable[Any]]) -> None:
        links = LinkInput(self)
        live = LiveView(self.cfg.foxglove, model=self.recorder.model, name=f"smartweldd {self.cell_id}") \
            if self.cfg.foxglove.live else None
        try:
            async with ControllerLink(self.cfg.link) as link, \
                    ZenohApi(self.cfg.zenoh, self.cell_id, CommandHandler(self)) as api, \
                    live if live is not None else contextlib.nullcontext(None):
                self.recorder.live = live
                self.link = self.commander.link = link
                self.api = self.recorder.api = self.runner.api = self.board.api = api
                self.board.publish()
                try:
                    async with asyncio.TaskGroup() as tg:
                        tg.create_task(links.pump(link), name="daemon-link-events")
                        tg.create_task(self.commander.run(link), name="daemon-robot-commands")
                        tg.create_task(self._ready_when_up(link), name="daemon-ready")
                        tg.create_task(self.notifier.watchdog(), name="daemon-watchdog")
                        tg.create_task(self._wait_shutdown(trigger), name="daemon-shutdown")
                        self._started.set()
                except* _Shutdown:
                    pass
                finally:
                    await self.recorder.close()  # also on a failure: the demonstration stays readable
                    await self.tasks.drain()
        finally:
            self.link = self.commander.link = None
            self.api = self.recorder.api = self.runner.api = self.board.api = None
            self.recorder.live = None
            self.notifier.notify("STATUS=stopped")
            log.info("daemon_stopped")

    async def started(self, timeout_s: float = 10.0) -> None:
        async with asyncio.timeout(timeout_s):
            await self._started.wait()

    async def wait_state(self, state: m.State | str, timeout_s: float = 10.0) -> None:
        """Return once the machine is in ``state`` (now or after a later change); TimeoutError otherwise."""
        want = m.State(state)
        await self.state_changed.wait_until(lambda: self.machine.state is want, timeout_s)

    async def demos_written(self, n: int, timeout_s: float = 5.0) -> list[Path]:
        """Every MCAP file this daemon finished, once there are at least ``n``."""
        return await self.recorder.wait_written(n, timeout_s)

    async def _wait_shutdown(self, trigger: Callable[[], Awaitable[Any]]) -> None:
        await trigger()
        self.stopping = True
        log.info("daemon_stopping", state=self.machine.state.value)
        self.notifier.notify("STOPPING=1", "STATUS=stopping")
        try:
            async with asyncio.timeout(self.cfg.daemon.shutdown_timeout_s * 0.8):
                await self.commander.leave_safe()
                await self.recorder.close()
        except (TimeoutError, SmartweldError) as exc:
            log.warning("shutdown_incomplete", error=str(exc))
        raise _Shutdown()

    async def _ready_when_up(self, link: ControllerLink) -> None:
        while not link.is_connected:
            try:
                await link.connected(timeout_s=3600.0)
            except LinkError as exc:
                if exc.fatal:
                    raise  # e.g. another protocol version (IncompatibleControllerError): retrying cannot help
        if not self._ready_sent:
            self._ready_sent = True
            self.notifier.notify("READY=1", f"STATUS={self.machine.state.value}")
            log.info("daemon_ready", controller=f"{self.cfg.link.host}", zenoh=self.cfg.zenoh.listen)

    # ---------------------------------------------------------------------------------- the state machine
    def dispatch(self, event: m.Event, *, error_code: ErrorCode | None = None) -> list[m.Action]:
        """Feed one event to the machine and carry out its actions; StateError propagates, nothing changed."""
        before = self.machine.state
        try:
            if isinstance(event, m.DownButton) and before is m.State.LEAD_THROUGH:
                self._check_room(event)
            actions = self.machine.handle(event)
        except StateError as exc:
            self.metrics.rejected_events += 1
            log.info("event_rejected", cell_event=event.name, reason=exc.reason)
            raise
        after = self.machine.state
        if after is m.State.FAULT and before is not m.State.FAULT:
            self.demo.tainted = "faulted"
        elif isinstance(event, m.AbortCmd) and before is m.State.PROCESSING:
            self.demo.tainted = "was aborted while processing"
        if isinstance(event, m.AbortCmd) and before is m.State.PROCESSING:
            # the machine has nothing to stop (no motion), but the pipeline must not run on: it ends in
            # ProcessingFailed, hence fault with this reason on the HMI
            self.runner.cancel("processing aborted by the operator")
        if after is not before:
            reason = self.board.on_transition(before, event, error_code)
            self.recorder.log_transition(before.value, after.value, event.name, reason)
            self.weld.on_transition(before.value, after.value, event.name, reason)
            log.info("state_changed", from_state=before.value, to_state=after.value, cell_event=event.name,
                     reason=reason)
        self._carry_out(actions)
        if after is not before:
            self.state_changed.fire()
        self._auto_confirm()
        return actions

    def _check_room(self, event: m.Event) -> None:
        """No new recording without room for it: the press is refused and the HMI told why (issue 15).

        A statvfs and a probe file on the loop: well under a millisecond on a local disk."""
        problem = room_problem(self.data_dir, self.cfg.daemon.min_free_mb)
        if problem is None:
            return
        log.warning("recording_refused", reason=problem)
        self.board.last_error = ErrorInfo(code="failed", reason=problem)
        self.board.publish()
        raise StateError(self.machine.state.value, event.name, problem)

    def try_dispatch(self, event: m.Event, *, error_code: ErrorCode | None = None) -> bool:
        """:meth:`dispatch` for events that may be refused (late results, buttons): False if rejected."""
        try:
            self.dispatch(event, error_code=error_code)
            return True
        except StateError:
            return False

    def _carry_out(self, actions: list[m.Action]) -> None:
        robot: list[m.Action] = []
        for a in actions:
            match a:
                case m.StartRecording():
                    self.recorder.start()
                    self.runner.recording_started()
                case m.StopRecording():
                    self.recorder.stop()
                    self.runner.recording_stopped()
                case m.CancelRecording():
                    self.recorder.cancel()
                    self.runner.recording_stopped(cancelled=True)
                case m.Process(params=params):
                    self.runner.start(dict(params))
                case m.DiscardMoveList():
                    self.demo.discard()
                case m.Abort():
                    self.commander.abort()
                case m.PublishStatus():
                    self.board.publish()
                case m.SetLeadThrough() | m.SetLight() | m.Upload() | m.Execute() | m.Home():
                    robot.append(a)
                case _:  # pragma: no cover - coverage of the action types is checked by a test
                    log.error("action_unhandled", action=type(a).__name__)
        stopped = any(isinstance(a, m.StopRecording) for a in actions)
        if stopped and not any(isinstance(a, m.Process) for a in actions):
            self.tasks.spawn(self.recorder.close(), "mcap-finish")  # not processed (e.g. link lost): finish now
        if robot:
            self.commander.enqueue(robot)

    def _auto_confirm(self) -> None:
        ctx = self.machine.context
        if self.machine.state is m.State.READY and self.cfg.daemon.auto_confirm and not ctx.lead_through \
                and ctx.link_up and self.demo.movelist_gen != self._auto_confirmed_gen \
                and self.demo.tainted is None:
            # the sim config only (check_config): confirm once per new move list, as an operator would
            self._auto_confirmed_gen = self.demo.movelist_gen
            log.info("auto_confirm", demo_id=self.demo.demo_id)
            self.try_dispatch(m.ExecuteCmd(confirmed=True))

    def status(self) -> Status:
        return self.board.status()
