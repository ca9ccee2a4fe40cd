"""The processing runner: a recording in, a published move list (or a named failure) out.

The pipeline runs in :class:`~smartweldd.adapters.worker.PipelineWorker` (a pre-warmed child process, so it does
not share the event loop's GIL). A reprocess writes a new MCAP file ``<demo>-r<n>`` holding the same samples, so
a replay of that file reproduces its list; the first processing of a demonstration writes into the
demonstration's own file, which keeps logging buttons and transitions until this job ends. Only the latest job's
result counts: an older one still running when a reprocess starts is logged as stale and changes nothing.

While the operator records, the samples go to the worker in batches (:meth:`ProcessingRunner.recording_started`),
where :mod:`smartweldd.pipeline.incremental` runs the pipeline on the recording so far whenever the torch comes
to rest; at the stop press the worker then redoes only what the end of the recording changed (issue 10: the
move list at the HMI 100 ms after the press). The result is the one :func:`~smartweldd.pipeline.process.process`
gives for the whole recording.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from smartweldd.adapters.heap import release_free_memory
from smartweldd.adapters.logging import get_logger
from smartweldd.adapters.mcap import DemoWriter
from smartweldd.adapters.pattern_io import load_pattern
from smartweldd.adapters.worker import PipelineWorker, WorkerCrashedError, WorkerTimeoutError
from smartweldd.adapters.zenoh_api import ZenohApi
from smartweldd.api.models import ErrorCode
from smartweldd.cell import machine as m
from smartweldd.config import Config, PipelineConfig
from smartweldd.daemon.demo import DemoState
from smartweldd.daemon.metrics import Metrics
from smartweldd.daemon.recorder import Recorder
from smartweldd.daemon.tasks import BackgroundTasks
from smartweldd.errors import BadInputError, MissingDependencyError, SmartweldError
from smartweldd.pipeline.incremental import session_feed, session_finish
from smartweldd.pipeline.pattern import Pattern
from smartweldd.pipeline.process import ProcessInfeasibleError, ProcessResult, process
from smartweldd.pipeline.recording import Recording, check_joint_limits, validate_recording

log = get_logger("smartweldd.daemon")

#: the recording goes to the worker in batches of at least this (s): a 250 Hz stream sample by sample would
#: cost a pickle and a pipe round trip per sample
FEED_PERIOD_S = 0.1
#: a batch the session asked for is sent this long after its look is due, so that the sample completing the
#: settle has arrived (one period of the 100 Hz socket stream, and a little)
LOOK_MARGIN_S = 0.012

#: feeds one event to the state machine (with the error code a fault gets); False if rejected
TryDispatch = Callable[..., bool]


@dataclass
class Outcome:
    """One processing job's result: the move list, or why not (``infeasible`` = the best plan and its problems)."""

    result: ProcessResult | None
    infeasible: ProcessResult | None
    error: str | None
    duration_s: float


class ProcessingRunner:
    """``start(params)`` runs the pipeline on ``demo``'s recording; the outcome is dispatched to the machine."""

    def __init__(self, cfg: Config, demo: DemoState, recorder: Recorder, metrics: Metrics,
                 tasks: BackgroundTasks, dispatch: TryDispatch,
                 refusal: Callable[[], str | None] = lambda: None) -> None:
        self.cfg, self.demo, self.recorder, self.metrics = cfg, demo, recorder, metrics
        self.tasks, self.dispatch = tasks, dispatch
        #: why a finished result may not become the move list now (None: it may)
        self.refusal = refusal
        self.pattern: Pattern = load_pattern(cfg.daemon.pattern_file)
        #: where the move list goes (set by the daemon while Zenoh is open)
        self.api: ZenohApi | None = None
        self.worker = PipelineWorker(cfg.daemon.process_in_subprocess)
        self._job = 0
        self._task: asyncio.Task[Any] | None = None
        #: why the running job was cancelled on purpose (an abort), so it ends as a failure, not silently
        self._cancel_reason: str | None = None
        #: the incremental session of the recording in progress (its key in the worker) and its feeder
        self._session_key: str | None = None
        self._sessions = 0
        self._feeder: asyncio.Task[Any] | None = None
        self._recording_over = asyncio.Event()

    def recording_started(self) -> None:
        """A recording began: feed its samples to the worker as they come, so it processes most of the
        demonstration before the stop press (:mod:`smartweldd.pipeline.incremental`)."""
        self._recording_over.set()  # a feeder of an earlier recording stops
        self._session_key = None
        if not self.worker.in_process:
            return  # in a thread it would compete with the event loop for the GIL while the samples stream
        self._sessions += 1
        key = f"{self.demo.demo_id}#{self._sessions}"
        self._session_key = key
        self._recording_over = over = asyncio.Event()
        self._feeder = self.tasks.spawn(self._feed(key, over), f"feed-{self._sessions}")

    def recording_stopped(self, *, cancelled: bool = False) -> None:
        self._recording_over.set()
        if cancelled:
            self._session_key = None

    async def _feed(self, key: str, over: asyncio.Event) -> None:
        sent = 0
        wait_s = FEED_PERIOD_S
        try:
            while not over.is_set():
                with contextlib.suppress(TimeoutError):
                    async with asyncio.timeout(wait_s):
                        await over.wait()
                if over.is_set():
                    continue
                t, q = self.recorder.samples.since(sent)
                if not len(t):
                    wait_s = FEED_PERIOD_S
                    continue
                first = sent == 0
                taken = time.monotonic()
                look_s = await self.worker.run(session_feed, key, t, q, sent, self.cfg if first else None,
                                               self.pattern if first else None,
                                               timeout_s=self.cfg.daemon.processing_timeout_s)
                sent += len(t)
                if look_s is None:  # the worker was restarted: the stop press processes the recording in one go
                    log.info("incremental_session_lost", samples=sent)
                    return
                # the next batch when the session wants to look at the rest (the sample that completes its
                # settle has then arrived), else at the next tick: a look 0.1 s late is 0.1 s more at the stop
                due = taken + min(FEED_PERIOD_S, look_s + LOOK_MARGIN_S)
                wait_s = max(0.0, due - time.monotonic())
        except (WorkerTimeoutError, WorkerCrashedError, SmartweldError) as exc:
            log.warning("incremental_feed_failed", error=str(exc))

    def pipeline_cfg(self, params: dict[str, Any]) -> Config:
        """The config with ``params`` over ``[pipeline]``; BadInputError names an unknown or invalid key."""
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

    def start(self, params: dict[str, Any]) -> None:
        self.demo.tainted = None  # a new job: a new cycle, whatever happened to the last one
        self._job += 1
        self._cancel_reason = None
        self._task = self.tasks.spawn(self._run(self._job, params), f"process-{self._job}")

    def cancel(self, reason: str) -> bool:
        """Stop the running job now (the worker process is killed); it ends in ProcessingFailed(reason).

        False when no job is running."""
        task = self._task
        if task is None or task.done():
            return False
        self._cancel_reason = reason
        task.cancel()
        return True

    async def _run(self, job: int, params: dict[str, Any]) -> None:
        try:
            writer, demo_id = await self._writer_for(params)
        except OSError as exc:
            # no file to log into (data_dir unwritable, disk full): fault with the reason, never stay here
            reason = self.recorder.open_error or f"cannot open the recording file: {exc.strerror or exc}"
            log.error("processing_failed", error=reason)
            if job == self._job:
                self.dispatch(m.ProcessingFailed(reason), error_code="failed")
            return
        cfg = self.pipeline_cfg(params)
        pattern = self.pattern
        # the first processing of a recording fed while it was recorded: the worker holds most of the result
        session, self._session_key = (self._session_key if not params else None), None
        out = await self._compute(writer, cfg, pattern, session)
        if job != self._job:
            log.info("processing_result_stale", job=job)
        else:
            self._hand_over(out, demo_id)
        if writer.finished:  # the daemon is stopping and closed the file already
            return
        self._write_extras(writer, cfg, pattern, out)
        self.recorder.detach(writer)  # from here on nothing else writes to it
        path = await self.recorder.finish(writer)
        plots = self.cfg.daemon.write_plots and out.result is not None
        del out  # the job's result and diagnostics (the move list stays in demo): freed before the trim below
        if plots:
            await self._write_plots(path)
        # the job's transients were unpickled in an executor thread, into that thread's malloc arena: without
        # this their freed pages stayed resident (the soak's +6 to +12 MB in the second cycle, issue 15)
        await asyncio.to_thread(release_free_memory)

    async def _writer_for(self, params: dict[str, Any]) -> tuple[DemoWriter, str | None]:
        writer = self.recorder.writer
        if writer is not None and not params:
            return writer, self.demo.demo_id
        # a reprocess: a new file holding the same samples, so replay of that file reproduces its list
        self.demo.reprocesses += 1
        demo_id = f"{self.demo.base_id}-r{self.demo.reprocesses}"
        writer = self.recorder.new_writer(demo_id, reprocess_of=self.demo.base_id)
        t, q = self.demo.t_s, self.demo.q_deg
        if t is not None and q is not None:
            # off the loop: 150 000 samples (10 min at 250 Hz) took about 0.5 s to queue, a stalled link
            await asyncio.to_thread(_copy_samples, writer, t, q)
        return writer, demo_id

    async def _compute(self, writer: DemoWriter, cfg: Config, pattern: Pattern, session: str | None) -> Outcome:
        t, q = self.demo.t_s, self.demo.q_deg
        t0 = time.perf_counter()
        result = infeasible = None
        error: str | None = None
        try:
            if t is None or q is None:
                raise SmartweldError("there is no recording to process")
            # off the loop: for a 10 min recording at 250 Hz the two checks took 25-65 ms (issue 15's 50 ms)
            rec = await asyncio.to_thread(_checked_recording, t, q, str(writer.part_path), cfg)
            timeout_s = self.cfg.daemon.processing_timeout_s
            if session is not None and self._feeder is not None:
                # its last batch goes in first (a snapshot it is taking is most of this job); an abort
                # cancels it with this job, which kills the worker's job
                await self._feeder
            if session is not None:
                result = await self.worker.run(session_finish, session, rec, pattern, cfg, timeout_s=timeout_s)
            else:
                result = await self.worker.run(process, rec, pattern, cfg, timeout_s=timeout_s)
        except asyncio.CancelledError:
            reason = self._cancel_reason
            task = asyncio.current_task()
            if reason is None or task is None:
                raise  # the daemon is stopping: let the cancellation through
            task.uncancel()
            self._cancel_reason = None
            error = reason
        except WorkerTimeoutError as exc:
            error = f"{exc} (daemon.processing_timeout_s = {self.cfg.daemon.processing_timeout_s:g})"
        except WorkerCrashedError as exc:
            error = str(exc)
        except ProcessInfeasibleError as exc:
            error, infeasible = str(exc), exc.result
        except SmartweldError as exc:
            error = str(exc)
        except Exception as exc:
            log.exception("processing_crashed")
            error = f"internal error while processing: {type(exc).__name__}: {exc}"
        return Outcome(result, infeasible, error, time.perf_counter() - t0)

    def _hand_over(self, out: Outcome, demo_id: str | None) -> None:
        """The latest job's outcome: publish the move list and tell the machine."""
        why_not = self.refusal() if out.result is not None else None
        if out.result is not None and why_not is not None:
            # made in a cycle that was aborted or faulted: it must never become something to execute
            log.warning("processing_result_dropped", reason=why_not, demo_id=demo_id)
            self.dispatch(m.ProcessingFailed(f"the move list was dropped: {why_not}"), error_code="failed")
            return
        if out.result is None:
            log.warning("processing_failed", error=out.error)
            code: ErrorCode = "infeasible" if out.infeasible is not None else "bad_input"
            self.dispatch(m.ProcessingFailed(out.error or "processing failed"), error_code=code)
            return
        ml = out.result.movelist
        self.demo.movelist, self.demo.demo_id = ml, demo_id
        self.demo.movelist_gen += 1
        if self.api is not None:
            self.api.publish_movelist(ml, demo_id)
        self.metrics.movelist_published_mono = time.monotonic()
        self.metrics.processing_s = out.duration_s
        self.metrics.processing_timings = dict(out.result.timings)
        log.info("movelist_published", moves=len(ml.moves), ms=round(out.duration_s * 1e3, 1),
                 timings=out.result.timings, review=len(ml.review))
        # the confidence verdict travels inside the published move list (MoveListMsg.movelist.review); the
        # log names each doubt too, so the MCAP log and the journal show what the operator was asked to check
        for r in ml.review:
            log.warning("movelist_review", workpiece=r.workpiece, move=r.move, reason=r.reason)
        self.dispatch(m.ProcessingDone())

    @staticmethod
    def _write_extras(writer: DemoWriter, cfg: Config, pattern: Pattern, out: Outcome) -> None:
        res = out.result
        writer.add_processing(params=cfg.pipeline.model_dump(mode="json"), pattern=pattern.to_dict(),
                              ok=res is not None, error=out.error, duration_s=out.duration_s,
                              extra={"timings": res.timings if res is not None else None})
        if res is not None:
            writer.add_movelist(res.movelist.to_dict())
            writer.add_diagnostics(res.seam.diagnostics)
        elif out.infeasible is not None:
            # no accepted move list (replay must not treat it as one), but the best plan and its problems
            # are what a person needs to see, so they go with the diagnostics
            bad = out.infeasible
            writer.add_diagnostics({**bad.seam.diagnostics, "infeasible_movelist": bad.movelist.to_dict(),
                                    "problems": [p.as_dict() for p in bad.report.problems]})

    async def _write_plots(self, mcap_path: Path) -> None:
        """The PNGs, drawn in a child process of their own, started for this file and ended after it.

        Not in a thread of the daemon (issue 15): matplotlib then stayed in the daemon for good (its import,
        font cache and five open font files: the soak's RSS and fd step in the second cycle), and its
        rendering holds the GIL for tens of milliseconds at a time, which the event loop felt as lag."""
        from smartweldd.diagnostics.plots import write_demo_plots  # no matplotlib here: only in the child

        plotter = PipelineWorker(self.cfg.daemon.process_in_subprocess, warm="smartweldd.diagnostics.plots")
        plotter.start()
        try:
            pngs = await plotter.run(write_demo_plots, mcap_path, timeout_s=self.cfg.daemon.processing_timeout_s)
            log.info("plots_written", count=len(pngs) if pngs else 0)
        except MissingDependencyError:
            log.info("plots_skipped", reason="matplotlib is not installed")
        except Exception as exc:  # pictures must never break the cycle
            log.warning("plots_failed", error=f"{type(exc).__name__}: {exc}")
        finally:
            await asyncio.to_thread(plotter.close)


def _checked_recording(t: Any, q: Any, source: str, cfg: Config) -> Recording:
    rec = validate_recording(t, q, source=source)
    # before any heavy work: joints outside the limits (a unit mix-up) fault at once, naming the joint
    check_joint_limits(rec, cfg.robot.joint_min_deg, cfg.robot.joint_max_deg)
    return rec


def _copy_samples(writer: DemoWriter, t: Any, q: Any) -> None:
    for ti, qi in zip(t.tolist(), q.tolist(), strict=True):
        writer.add_joints(ti, qi)
