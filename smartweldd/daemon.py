"""The cell daemon: one asyncio TaskGroup that wires the controller link, the state machine, the recorder,
the pipeline and the Zenoh API together (``smartweldd run``; docs/daemon.md).

Everything that decides *what* happens is in :mod:`smartweldd.cell.machine` (pure); this module only turns
the outside world into machine events and the machine's actions into I/O:

- link events (joint samples, ASI button edges, link up/down) -> ``Daemon._on_link_event``;
- HMI commands (Zenoh queryables) -> ``Daemon._on_command``; a rejected event answers ``rejected`` with the
  machine's reason and changes nothing;
- actions -> the recorder (:class:`~smartweldd.adapters.mcap_log.DemoWriter`, its own thread), the pipeline
  (``asyncio.to_thread(process, ...)``), the robot (one ordered command worker; motion waits in their own
  tasks so an abort is never queued behind them), and the publishers (status on every change, move list,
  decimated live path, execution progress).

Lifecycle (hypercorn style): :meth:`Daemon.run` takes an injectable ``shutdown_trigger``; ``smartweldd run``
wires SIGTERM/SIGINT to it. On shutdown the daemon sends STOPPING=1, aborts any motion, turns lead-through
off, finishes the open MCAP file, and closes Zenoh and the link - all within ``daemon.shutdown_timeout_s``.
sd_notify: READY=1 once Zenoh is open and the controller link is up, STATUS=<state> on every change,
WATCHDOG=1 from the event loop at half of WATCHDOG_USEC (a stalled loop stops the pings).
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import itertools
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import ValidationError

from smartweldd import __version__
from smartweldd.adapters.link import ControllerLink, LinkDown, LinkUp
from smartweldd.adapters.logging import get_logger, set_cell_context
from smartweldd.adapters.mcap_log import DemoWriter, recover
from smartweldd.adapters.pattern_io import load_pattern
from smartweldd.adapters.sdnotify import Notifier
from smartweldd.adapters.worker import PipelineWorker
from smartweldd.adapters.zenoh_api import PathDecimator, ZenohApi
from smartweldd.api.models import (
    AbortRequest,
    Command,
    DiscardRequest,
    ErrorCode,
    ErrorInfo,
    ExecuteRequest,
    GetMovelistRequest,
    GetStatusRequest,
    HomeRequest,
    MoveListMsg,
    Progress,
    Reply,
    ReprocessRequest,
    SetPatternRequest,
    Status,
)
from smartweldd.cell import machine as m
from smartweldd.config import Config, PipelineConfig
from smartweldd.errors import BadInputError, ConfigError, LinkError, SmartweldError, StateError
from smartweldd.kinematics import fk_pose
from smartweldd.movelist import MoveList
from smartweldd.pipeline.pattern import Pattern
from smartweldd.pipeline.process import ProcessInfeasibleError, process
from smartweldd.pipeline.recording import validate_recording
from smartweldd.protocol.constants import Button, Colour, ExecStatus
from smartweldd.protocol.messages import ButtonEdge, ControllerError, Joints
from smartweldd.protocol.messages import Progress as LinkProgress

log = get_logger("smartweldd.daemon")


def check_config(cfg: Config) -> None:
    """Cross-section rules pydantic cannot see per section."""
    if cfg.daemon.auto_confirm and not cfg.sim.enabled:
        raise ConfigError("daemon.auto_confirm executes without an operator's confirmation: it is allowed "
                          "only with sim.enabled = true", key="daemon.auto_confirm")


def _leaves(eg: BaseExceptionGroup) -> list[BaseException]:
    out: list[BaseException] = []
    for e in eg.exceptions:
        out.extend(_leaves(e) if isinstance(e, BaseExceptionGroup) else [e])
    return out


class _Shutdown(Exception):
    """Raised inside the TaskGroup to end it when the shutdown trigger fires."""


@dataclass
class Metrics:
    """What the daemon measured, for tests and the benchmark (monotonic seconds)."""

    stop_press_mono: float | None = None
    movelist_published_mono: float | None = None
    processing_s: float | None = None
    samples_recorded: int = 0
    rejected_events: int = 0
    demos: list[Path] = field(default_factory=list)

    @property
    def stop_to_movelist_s(self) -> float | None:
        if self.stop_press_mono is None or self.movelist_published_mono is None:
            return None
        return self.movelist_published_mono - self.stop_press_mono


class Daemon:
    """One cell. ``await Daemon(cfg).run(shutdown_trigger)``; see the module docstring."""

    def __init__(self, cfg: Config, *, notifier: Notifier | None = None) -> None:
        check_config(cfg)
        self.cfg = cfg
        self.cell_id = cfg.daemon.cell_id
        self.data_dir = Path(cfg.daemon.data_dir)
        self.notifier = notifier if notifier is not None else Notifier()
        self.machine = m.CellMachine()
        self.model = cfg.robot.model()
        self.pattern: Pattern = load_pattern(cfg.daemon.pattern_file)
        self.metrics = Metrics()
        self.link: ControllerLink | None = None
        self.api: ZenohApi | None = None
        self._tg: asyncio.TaskGroup | None = None
        self._since = datetime.now(UTC)
        self._since_mono = time.monotonic()
        self._last_error: ErrorInfo | None = None
        self._progress: Progress | None = None
        self._demo_id: str | None = None
        #: the demonstration's own id (reprocessed move lists get ``<base>-r<n>``)
        self._demo_base: str | None = None
        self._writer: DemoWriter | None = None
        self._recording = False
        self._t_ms0: int | None = None
        self._samples_t: list[float] = []
        self._samples_q: list[tuple[float, ...]] = []
        self._rec_t: np.ndarray | None = None
        self._rec_q: np.ndarray | None = None
        self._movelist: MoveList | None = None
        self._movelist_gen = 0
        self._auto_confirmed_gen = -1
        self._proc_job = 0
        self._reprocess_n = 0
        self._motion_gen = 0
        self._seen_edges: collections.deque[int] = collections.deque(maxlen=64)
        #: controller clock (ms) of the last joint sample: the time base of events in the MCAP file
        self._last_ctrl_ms: int | None = None
        self._robot_q: asyncio.Queue[tuple[int, list[m.Action]]] = asyncio.Queue()
        self._path_decimator = PathDecimator(cfg.zenoh.path_decimation_hz)
        self._background: set[asyncio.Task[Any]] = set()
        self._ready_sent = False
        self._stopping = False
        self._started = asyncio.Event()
        self._worker = PipelineWorker(cfg.daemon.process_in_subprocess)

    # ------------------------------------------------------------------------------------------ lifecycle
    async def run(self, shutdown_trigger: Callable[[], Awaitable[Any]] | None = None) -> None:
        """Run until ``shutdown_trigger()`` returns (default: forever); raises only on a real failure."""
        self.data_dir.mkdir(parents=True, exist_ok=True)
        recovered = await asyncio.to_thread(recover, self.data_dir)
        for p in recovered:
            log.warning("mcap_recovered", path=str(p))
        self._publish_context()
        trigger = shutdown_trigger or asyncio.Event().wait
        self._worker.start()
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
            self._worker.close()

    async def _run(self, trigger: Callable[[], Awaitable[Any]]) -> None:
        try:
            async with ControllerLink(self.cfg.link) as link, \
                    ZenohApi(self.cfg.zenoh, self.cell_id, self._on_command) as api:
                self.link, self.api = link, api
                self._publish_status()
                try:
                    async with asyncio.TaskGroup() as tg:
                        self._tg = tg
                        tg.create_task(self._link_pump(link), name="daemon-link-events")
                        tg.create_task(self._robot_worker(link), name="daemon-robot-commands")
                        tg.create_task(self._ready_when_up(link), name="daemon-ready")
                        tg.create_task(self._watchdog(), name="daemon-watchdog")
                        tg.create_task(self._wait_shutdown(trigger), name="daemon-shutdown")
                        self._started.set()
                except* _Shutdown:
                    pass
                finally:
                    self._tg = None
                    await self._close_writer()  # also on a failure: the demonstration stays readable
                    await self._drain_background()
        finally:
            self.link = self.api = None
            self.notifier.notify("STATUS=stopped")
            log.info("daemon_stopped")

    async def started(self, timeout_s: float = 10.0) -> None:
        async with asyncio.timeout(timeout_s):
            await self._started.wait()

    async def _wait_shutdown(self, trigger: Callable[[], Awaitable[Any]]) -> None:
        await trigger()
        self._stopping = True
        log.info("daemon_stopping", state=self.machine.state.value)
        self.notifier.notify("STOPPING=1", "STATUS=stopping")
        try:
            async with asyncio.timeout(self.cfg.daemon.shutdown_timeout_s * 0.8):
                await self._leave_robot_safe()
                await self._close_writer()
        except (TimeoutError, SmartweldError) as exc:
            log.warning("shutdown_incomplete", error=str(exc))
        raise _Shutdown()

    async def _leave_robot_safe(self) -> None:
        link = self.link
        if link is None or not link.is_connected:
            return
        state = self.machine.state
        if state in (m.State.EXECUTING, m.State.HOMING):
            self._motion_gen += 1
            with contextlib.suppress(LinkError):
                await link.abort()
            log.warning("shutdown_aborted_motion", state=state.value)
        if self.machine.context.lead_through:
            with contextlib.suppress(LinkError):
                await link.set_lead_through(False)
        with contextlib.suppress(LinkError):
            await link.set_light(Colour.OFF)
        with contextlib.suppress(LinkError):
            await link.stop_stream()

    async def _ready_when_up(self, link: ControllerLink) -> None:
        while not link.is_connected:
            try:
                await link.connected(timeout_s=3600.0)
            except LinkError as exc:
                if "refused" in str(exc):
                    raise  # a protocol version mismatch: retrying cannot help
        if not self._ready_sent:
            self._ready_sent = True
            self.notifier.notify("READY=1", f"STATUS={self.machine.state.value}")
            log.info("daemon_ready", controller=f"{self.cfg.link.host}", zenoh=self.cfg.zenoh.listen)

    async def _watchdog(self) -> None:
        interval = self.notifier.watchdog_interval_s()
        if interval is None:
            return
        while True:
            self.notifier.notify("WATCHDOG=1")
            await asyncio.sleep(interval)

    def _spawn(self, coro: Awaitable[Any], name: str) -> asyncio.Task[Any]:
        """A background job: it must never end the daemon, so failures are logged, not raised."""
        async def guarded() -> Any:
            try:
                return await coro
            except asyncio.CancelledError:
                raise
            except Exception:
                log.exception("background_task_failed", task=name)
                return None
        task = asyncio.get_running_loop().create_task(guarded(), name=name)
        self._background.add(task)
        task.add_done_callback(self._background.discard)
        return task

    async def _drain_background(self) -> None:
        if not self._background:
            return
        budget = self.cfg.daemon.shutdown_timeout_s * 0.2
        _, pending = await asyncio.wait(set(self._background), timeout=budget)
        for t in pending:
            t.cancel()
        if pending:
            await asyncio.wait(pending, timeout=1.0)

    # ---------------------------------------------------------------------------------- the state machine
    def dispatch(self, event: m.Event, *, error_code: ErrorCode | None = None) -> list[m.Action]:
        """Feed one event to the machine and carry out its actions; StateError propagates, nothing changed."""
        before = self.machine.state
        try:
            actions = self.machine.handle(event)
        except StateError as exc:
            self.metrics.rejected_events += 1
            log.info("event_rejected", cell_event=event.name, reason=exc.reason)
            raise
        after = self.machine.state
        if after is not before:
            self._since = datetime.now(UTC)
            self._since_mono = time.monotonic()
            reason = self.machine.context.fault_reason if after is m.State.FAULT else None
            if after is m.State.FAULT:
                code = error_code or ("link" if isinstance(event, m.ControllerLost) else "failed")
                self._last_error = ErrorInfo(code=code, reason=reason or event.name)
            elif before is m.State.IDLE or after is m.State.RECORDING:
                self._last_error = None  # a new cycle starts
            if after is not m.State.EXECUTING:
                self._progress = None
            if self._writer is not None:
                self._writer.add_transition(before.value, after.value, event.name, reason, t_s=self._demo_t())
            log.info("state_changed", from_state=before.value, to_state=after.value, cell_event=event.name,
                     reason=reason)
        self._carry_out(actions)
        if after is m.State.READY and self.cfg.daemon.auto_confirm and not self.machine.context.lead_through \
                and self.machine.context.link_up and self._movelist_gen != self._auto_confirmed_gen:
            # the sim config only (check_config): confirm once per new move list, as an operator would
            self._auto_confirmed_gen = self._movelist_gen
            log.info("auto_confirm", demo_id=self._demo_id)
            self._try_dispatch(m.ExecuteCmd(confirmed=True))
        return actions

    def _try_dispatch(self, event: m.Event, *, error_code: ErrorCode | None = None) -> bool:
        try:
            self.dispatch(event, error_code=error_code)
            return True
        except StateError:
            return False

    def _carry_out(self, actions: list[m.Action]) -> None:
        robot: list[m.Action] = []
        stopped = False
        for a in actions:
            if isinstance(a, m.StartRecording):
                self._start_recording()
            elif isinstance(a, m.StopRecording):
                self._stop_recording()
                stopped = True
            elif isinstance(a, m.CancelRecording):
                self._stop_recording()
                self._rec_t = self._rec_q = None
                self._spawn(self._close_writer(), "mcap-finish")
            elif isinstance(a, m.Process):
                self._start_processing(dict(a.params))
            elif isinstance(a, m.DiscardMoveList):
                self._movelist = None
                self._rec_t = self._rec_q = None
            elif isinstance(a, m.Abort):
                self._motion_gen += 1  # anything queued for the robot before the abort is void
                self._spawn(self._send_abort(), "robot-abort")
            elif isinstance(a, m.PublishStatus):
                self._publish_status()
            else:
                robot.append(a)
        if stopped and not any(isinstance(a, m.Process) for a in actions):
            self._spawn(self._close_writer(), "mcap-finish")  # not processed (e.g. link lost): finish it now
        if robot:
            self._robot_q.put_nowait((self._motion_gen, robot))

    # --------------------------------------------------------------------------------------- link events
    async def _link_pump(self, link: ControllerLink) -> None:
        async for ev in link.events():
            try:
                self._on_link_event(link, ev)
            except Exception:
                log.exception("link_event_failed", link_event=type(ev).__name__)

    def _on_link_event(self, link: ControllerLink, ev: Any) -> None:
        if isinstance(ev, Joints):
            self._on_joints(ev)
        elif isinstance(ev, ButtonEdge):
            self._on_button(ev)
        elif isinstance(ev, LinkUp):
            log.info("controller_connected", session=ev.session)
            self._seen_edges.clear()  # a new session numbers its edges afresh
            self._try_dispatch(m.ControllerConnected())
            self._spawn(self._after_connect(link), "link-after-connect")
        elif isinstance(ev, LinkDown):
            log.warning("controller_lost", reason=ev.reason, fatal=ev.fatal)
            self._try_dispatch(m.ControllerLost(f"controller link lost: {ev.reason}"))
        elif isinstance(ev, LinkProgress):
            self._on_progress(ev)
        elif isinstance(ev, ControllerError):
            log.warning("controller_error", error=ev.describe())
            if self._writer is not None:
                self._writer.add_log("error", f"controller error: {ev.describe()}")

    async def _after_connect(self, link: ControllerLink) -> None:
        await link.start_stream()
        colour, blink = m.LIGHT[self.machine.state]
        await link.set_light(Colour[colour.upper()], blink)

    def _demo_t(self, ctrl_ms: int | None = None) -> float | None:
        """Seconds on the demonstration's clock (the controller's, 0 at its first sample), for the MCAP."""
        ms = self._last_ctrl_ms if ctrl_ms is None else ctrl_ms
        if self._t_ms0 is None or ms is None:
            return None
        return ((ms - self._t_ms0) % (1 << 32)) / 1000.0

    def _on_joints(self, j: Joints) -> None:
        self._last_ctrl_ms = j.t_ms
        if not self._recording:
            return
        if self._t_ms0 is None:
            self._t_ms0 = j.t_ms
        t_s = ((j.t_ms - self._t_ms0) % (1 << 32)) / 1000.0
        if self._samples_t and t_s <= self._samples_t[-1]:
            return  # a duplicate or reordered sample: the recording must be strictly increasing
        q = tuple(float(x) for x in j.joints_deg)
        self._samples_t.append(t_s)
        self._samples_q.append(q)
        self.metrics.samples_recorded += 1
        if self._writer is not None:
            self._writer.add_joints(t_s, q, ctrl_ms=j.t_ms)
        if self.api is not None and self._path_decimator.keep(t_s):
            if j.tcp_pos_mm is not None:
                pos = [float(x) for x in j.tcp_pos_mm]
            else:
                pos = fk_pose(np.asarray(q)[None], self.model)[0][0].tolist()
            self.api.publish_path(t_s, pos, demo_id=self._demo_id)

    def _on_button(self, ev: ButtonEdge) -> None:
        # an edge number seen before is a resent frame or a bouncing contact; order is not assumed (a
        # reordered release may arrive before its press), so remember recent numbers, not the highest one
        if ev.edge_no in self._seen_edges:
            log.info("button_duplicate_ignored", edge_no=ev.edge_no)
            return
        self._seen_edges.append(ev.edge_no)
        name = "up" if ev.button == Button.UP else "down"
        if self._writer is not None:
            self._writer.add_button(name, ev.pressed, t_s=self._demo_t(ev.t_ms or None))
        if not ev.pressed:
            return
        event: m.Event = m.UpButton() if ev.button == Button.UP else m.DownButton()
        if self.machine.state is m.State.RECORDING and isinstance(event, m.DownButton):
            self.metrics.stop_press_mono = time.monotonic()
        had_writer = self._writer is not None
        self._try_dispatch(event)
        if not had_writer and self._writer is not None:
            self._writer.add_button(name, True, t_s=0.0)  # the press that started this demonstration

    def _on_progress(self, ev: LinkProgress) -> None:
        ml = self._movelist
        if ml is None or self.machine.state is not m.State.EXECUTING:
            return
        if not 0 <= ev.move_index < len(ml.moves):
            return
        move = ml.moves[ev.move_index]
        wps = ml.workpieces
        self._progress = Progress(demo_id=self._demo_id, move=ev.move_index + 1, moves=len(ml.moves),
                                  workpiece=wps.index(move.workpiece) + 1, workpieces=len(wps),
                                  kind=move.kind, role=move.role)
        if self.api is not None:
            self.api.publish_progress(self._progress)
        self._publish_status()

    # ------------------------------------------------------------------------------------------ recording
    def _new_demo_id(self) -> str:
        base = f"{datetime.now(UTC):%Y%m%dT%H%M%S}Z-{self.cell_id}"
        for n in itertools.count():
            demo_id = base if n == 0 else f"{base}-{n}"
            if not any((self.data_dir / f"{demo_id}{s}").exists() for s in (".mcap", ".mcap.part")):
                return demo_id
        raise AssertionError("unreachable")

    def _start_recording(self) -> None:
        if self._writer is not None:
            self._spawn(self._close_writer(), "mcap-finish")
        self._demo_id = self._demo_base = self._new_demo_id()
        self._reprocess_n = 0
        self._writer = DemoWriter(self.data_dir, self._demo_id, model=self.model,
                                  flush_interval_s=self.cfg.daemon.mcap_flush_s,
                                  meta={"cell_id": self.cell_id, "version": __version__,
                                        "config": self.cfg.model_dump(mode="json")})
        self._writer.add_transition("lead_through", "recording", "down_button")
        self._samples_t, self._samples_q, self._t_ms0 = [], [], None
        self._rec_t = self._rec_q = None
        self._movelist = None
        self._path_decimator.reset()
        self._recording = True
        self._publish_context()
        log.info("recording_started", path=str(self._writer.part_path))

    def _stop_recording(self) -> None:
        if not self._recording:
            return
        self._recording = False
        self._rec_t = np.asarray(self._samples_t, dtype=float)
        self._rec_q = np.asarray(self._samples_q, dtype=float).reshape(-1, 6)
        log.info("recording_stopped", samples=len(self._rec_t),
                 duration_s=round(float(self._rec_t[-1]), 2) if len(self._rec_t) else 0.0)

    async def _close_writer(self) -> Path | None:
        w, self._writer = self._writer, None
        if w is None:
            return None
        path = await asyncio.to_thread(w.finish)
        self.metrics.demos.append(path)
        log.info("mcap_written", path=str(path), samples=w.samples)
        return path

    # ----------------------------------------------------------------------------------------- processing
    def _pipeline_cfg(self, params: dict[str, Any]) -> Config:
        if not params:
            return self.cfg
        merged = {**self.cfg.pipeline.model_dump(), **params}
        try:
            pipeline = PipelineConfig.model_validate(merged)
        except ValidationError as exc:
            err = exc.errors()[0]
            key = "pipeline." + ".".join(str(x) for x in err["loc"])
            what = "unknown parameter" if err["type"] == "extra_forbidden" else f"invalid value: {err['msg']}"
            raise BadInputError(f"reprocess: {what}", key=key) from exc
        return self.cfg.model_copy(update={"pipeline": pipeline})

    def _start_processing(self, params: dict[str, Any]) -> None:
        self._proc_job += 1
        self._spawn(self._process(self._proc_job, params), f"process-{self._proc_job}")

    async def _process(self, job: int, params: dict[str, Any]) -> None:
        t, q = self._rec_t, self._rec_q
        demo_id = self._demo_id
        writer = self._writer
        if writer is None or params:
            # a reprocess: a new file holding the same samples, so replay of that file reproduces its list
            self._reprocess_n += 1
            demo_id = f"{self._demo_base}-r{self._reprocess_n}"
            meta = {"cell_id": self.cell_id, "version": __version__, "reprocess_of": self._demo_base,
                    "config": self.cfg.model_dump(mode="json")}
            writer = DemoWriter(self.data_dir, demo_id, model=self.model,
                                flush_interval_s=self.cfg.daemon.mcap_flush_s, meta=meta)
            if t is not None and q is not None:
                for ti, qi in zip(t, q, strict=True):
                    writer.add_joints(float(ti), qi)
        # else: the demonstration's own file; it keeps logging buttons and transitions until this job ends
        cfg = self._pipeline_cfg(params)
        pattern = self.pattern
        t0 = time.perf_counter()
        result = None
        infeasible = None
        error: str | None = None
        try:
            if t is None or q is None:
                raise SmartweldError("there is no recording to process")
            rec = validate_recording(t, q, source=str(writer.part_path))
            result = await self._worker.run(process, rec, pattern, cfg)
        except ProcessInfeasibleError as exc:
            error = str(exc)
            infeasible = exc.result
        except SmartweldError as exc:
            error = str(exc)
        except Exception as exc:
            log.exception("processing_crashed")
            error = f"internal error while processing: {type(exc).__name__}: {exc}"
        dt = time.perf_counter() - t0
        if job != self._proc_job:
            log.info("processing_result_stale", job=job)
        elif result is not None:
            self._movelist = result.movelist
            self._movelist_gen += 1
            self._demo_id = demo_id
            if self.api is not None:
                self.api.publish_movelist(result.movelist, demo_id)
            self.metrics.movelist_published_mono = time.monotonic()
            self.metrics.processing_s = dt
            log.info("movelist_published", moves=len(result.movelist.moves), ms=round(dt * 1e3, 1),
                     timings=result.timings)
        if job == self._proc_job:
            if result is not None:
                self._try_dispatch(m.ProcessingDone())
            else:
                log.warning("processing_failed", error=error)
                self._try_dispatch(m.ProcessingFailed(error or "processing failed"),
                                   error_code="infeasible" if infeasible is not None else "bad_input")
        if writer.finished:  # the daemon is stopping and closed the file already
            return
        writer.add_processing(params=cfg.pipeline.model_dump(mode="json"), pattern=pattern.to_dict(),
                              ok=result is not None, error=error, duration_s=dt,
                              extra={"timings": result.timings if result is not None else None})
        if result is not None:
            writer.add_movelist(result.movelist.to_dict())
            writer.add_diagnostics(result.seam.diagnostics)
        elif infeasible is not None:
            # no accepted move list (replay must not treat it as one), but the best plan and its problems
            # are what a person needs to see, so they go with the diagnostics
            writer.add_diagnostics({**infeasible.seam.diagnostics,
                                    "infeasible_movelist": infeasible.movelist.to_dict(),
                                    "problems": [p.as_dict() for p in infeasible.report.problems]})
        if self._writer is writer:
            self._writer = None  # from here on nothing else writes to it
        path = await asyncio.to_thread(writer.finish)
        self.metrics.demos.append(path)
        log.info("mcap_written", path=str(path), samples=writer.samples)
        if self.cfg.daemon.write_plots and result is not None:
            await self._write_plots(path)

    async def _write_plots(self, mcap_path: Path) -> None:
        try:
            from smartweldd.diagnostics.plots import write_demo_plots
        except ImportError:
            return
        try:
            pngs = await asyncio.to_thread(write_demo_plots, mcap_path)
            log.info("plots_written", count=len(pngs) if pngs else 0)
        except Exception as exc:  # pictures must never break the cycle
            log.warning("plots_failed", error=f"{type(exc).__name__}: {exc}")

    # ------------------------------------------------------------------------------------------ the robot
    async def _robot_worker(self, link: ControllerLink) -> None:
        """Carries out robot actions in order; a batch queued before an abort is dropped."""
        while True:
            gen, actions = await self._robot_q.get()
            for a in actions:
                if gen != self._motion_gen:
                    log.info("robot_actions_dropped_after_abort", actions=[type(x).__name__ for x in actions])
                    break
                try:
                    await self._robot_action(link, a)
                except LinkError as exc:
                    log.warning("robot_command_failed", action=type(a).__name__, error=str(exc))
                    if isinstance(a, (m.Upload, m.Execute, m.Home)) and link.is_connected:
                        self._try_dispatch(m.MotionError(f"{type(a).__name__.lower()} failed: {exc}"))
                    break

    async def _robot_action(self, link: ControllerLink, a: m.Action) -> None:
        if isinstance(a, m.SetLeadThrough):
            await link.set_lead_through(a.on)
        elif isinstance(a, m.SetLight):
            with contextlib.suppress(LinkError, KeyError):
                await link.set_light(Colour[a.colour.upper()], a.blink)
        elif isinstance(a, m.Upload):
            if self._movelist is None:
                raise LinkError("no move list to upload")
            n = await link.upload(self._movelist)
            log.info("movelist_uploaded", moves=n)
        elif isinstance(a, m.Execute):
            await link.execute()
            self._spawn(self._watch_execution(link, self._motion_gen), "robot-execution")
        elif isinstance(a, m.Home):
            self._spawn(self._home(link, self._motion_gen), "robot-home")

    async def _watch_execution(self, link: ControllerLink, gen: int) -> None:
        try:
            done = await link.wait_exec_done(self.cfg.daemon.execute_timeout_s)
        except LinkError as exc:
            if gen == self._motion_gen and link.is_connected and self.machine.state is m.State.EXECUTING:
                self._motion_gen += 1
                with contextlib.suppress(LinkError):
                    await link.abort()
                self._try_dispatch(m.MotionError(str(exc)))
            return
        if gen != self._motion_gen or self.machine.state is not m.State.EXECUTING:
            return
        if done.status == ExecStatus.OK:
            log.info("execution_done", moves=done.n_done)
            self._try_dispatch(m.ExecutionDone())
        else:
            err = link.last_controller_error
            detail = err.describe() if err is not None else "no error detail"
            what = f"execution {done.status.name.lower()} after {done.n_done} moves"
            self._try_dispatch(m.MotionError(f"{what}: {detail}"))

    async def _home(self, link: ControllerLink, gen: int) -> None:
        ml = self._movelist
        sign = 1 if ml is not None and ml.home_joints_deg[5] > 0 else -1
        try:
            await link.home(sign)
        except LinkError as exc:
            if gen == self._motion_gen and link.is_connected and self.machine.state is m.State.HOMING:
                self._try_dispatch(m.MotionError(f"homing failed: {exc}"))
            return
        if gen == self._motion_gen:
            self._try_dispatch(m.HomingDone())

    async def _send_abort(self) -> None:
        link = self.link
        if link is None or not link.is_connected:
            return
        try:
            await link.abort()
        except LinkError as exc:
            log.warning("abort_failed", error=str(exc))

    # ----------------------------------------------------------------------------------------- publishing
    def status(self) -> Status:
        ctx = self.machine.context
        return Status(cell_id=self.cell_id, state=self.machine.state.value, since=self._since,
                      age_s=max(0.0, time.monotonic() - self._since_mono), demo_id=self._demo_id,
                      controller_link="up" if ctx.link_up else "down", progress=self._progress,
                      last_error=self._last_error, has_movelist=self._movelist is not None)

    def _publish_context(self) -> None:
        set_cell_context(state=self.machine.state.value, demo_id=self._demo_id, cell_id=self.cell_id)

    def _publish_status(self) -> None:
        self._publish_context()
        st = self.status()
        if self.api is not None:
            self.api.publish_status(st)
        self.notifier.notify(f"STATUS={st.state}" + (f" ({st.last_error.reason[:200]})"
                                                      if st.state == "fault" and st.last_error else ""))

    # ------------------------------------------------------------------------------------------- commands
    async def _on_command(self, cmd: Command) -> Reply:
        """The Zenoh command handler (on the event loop); StateError etc. become error replies in the API."""
        name = cmd.NAME
        if self._stopping:
            raise StateError(self.machine.state.value, name, "the daemon is shutting down")
        if isinstance(cmd, GetStatusRequest):
            return Reply(command=name, status=self.status())
        if isinstance(cmd, GetMovelistRequest):
            body = MoveListMsg.from_movelist(self._movelist, self._demo_id) if self._movelist else None
            return Reply(command=name, status=self.status(), movelist=body)
        if isinstance(cmd, SetPatternRequest):
            return self._set_pattern(cmd)
        event: m.Event
        if isinstance(cmd, ExecuteRequest):
            event = m.ExecuteCmd(confirmed=cmd.confirm is True)
        elif isinstance(cmd, AbortRequest):
            event = m.AbortCmd()
        elif isinstance(cmd, HomeRequest):
            event = m.HomeCmd()
        elif isinstance(cmd, DiscardRequest):
            event = m.DiscardCmd()
        elif isinstance(cmd, ReprocessRequest):
            self._pipeline_cfg(dict(cmd.params))  # a bad key fails here, naming it, before anything changes
            event = m.ReprocessCmd(params=dict(cmd.params))
        else:  # pragma: no cover - the API validates names
            raise StateError(self.machine.state.value, name, "unknown command")
        before = self.machine.state
        self.dispatch(event)
        after = self.machine.state
        msg = f"{before.value} -> {after.value}" if after is not before else f"accepted in {after.value}"
        return Reply(command=name, message=msg, status=self.status())

    def _set_pattern(self, cmd: SetPatternRequest) -> Reply:
        state = self.machine.state
        if state in (m.State.EXECUTING, m.State.PROCESSING, m.State.HOMING):
            raise StateError(state.value, cmd.NAME, f"cannot change the pattern while {state.value}")
        self.pattern = Pattern.from_dict({"workpieces": [w.model_dump() for w in cmd.workpieces]},
                                         source="set_pattern")
        message = f"pattern set: {len(cmd.workpieces)} workpiece(s)"
        if state is m.State.READY:
            # the waiting move list was made for the old pattern: rebuild it before anyone can execute it
            self.dispatch(m.ReprocessCmd())
            message += "; reprocessing"
        return Reply(command=cmd.NAME, message=message, status=self.status())


__all__ = ["Daemon", "Metrics", "check_config"]
