"""The recorder: the demonstration's MCAP file, its joint samples, and the live TCP path on Zenoh.

One :class:`~smartweldd.adapters.mcap.DemoWriter` (its own thread) per demonstration. While recording, every
joint sample goes into the file and into the sample buffers that become the recording the pipeline reads; the
live path is decimated here, and only here, to ``zenoh.path_decimation_hz`` of *sample* time. Buttons,
transitions and controller errors are logged into the open file on the demonstration's clock (the controller's,
0 at its first sample).
"""

from __future__ import annotations

import asyncio
import itertools
import math
from collections.abc import Callable, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from smartweldd import __version__
from smartweldd.adapters.foxglove_live import LiveView
from smartweldd.adapters.heap import release_free_memory
from smartweldd.adapters.logging import CellLogContext, get_logger
from smartweldd.adapters.mcap import DemoWriter
from smartweldd.adapters.storage import apply_retention
from smartweldd.adapters.zenoh_api import ZenohApi
from smartweldd.config import Config
from smartweldd.daemon.demo import DemoState
from smartweldd.daemon.metrics import Metrics
from smartweldd.daemon.samples import SampleBuffer
from smartweldd.daemon.tasks import BackgroundTasks, Signal
from smartweldd.errors import RecordingError
from smartweldd.kinematics import RobotModel, fk_pose
from smartweldd.protocol.messages import Joints

log = get_logger("smartweldd.daemon")


class PathDecimator:
    """The one decimation of the live path (the daemon's recorder owns it; publishers send what they get).

    Keeps at most ``rate_hz`` TCP points per second of *sample* time (not wall time, so a replayed or
    sped-up recording decimates the same). A time that goes backwards means a new recording: start over."""

    def __init__(self, rate_hz: float) -> None:
        if not (rate_hz > 0 and math.isfinite(rate_hz)):
            raise ValueError(f"rate_hz must be positive, got {rate_hz}")
        self.period_s = 1.0 / rate_hz
        self._next_t: float | None = None

    def reset(self) -> None:
        self._next_t = None

    def keep(self, t_s: float) -> bool:
        """True if the sample at ``t_s`` is to be published."""
        if self._next_t is not None and t_s < self._next_t - self.period_s:
            self._next_t = None  # time went back past the last kept point: a new recording
        if self._next_t is not None and t_s < self._next_t:
            return False
        # advance on a fixed grid, so jitter in the sample times does not slow the rate; after a gap, restart
        nxt = t_s + self.period_s if self._next_t is None else self._next_t + self.period_s
        self._next_t = nxt if nxt > t_s else t_s + self.period_s
        return True


def _wrap_s(ms: int, ms0: int) -> float:
    """Seconds from ``ms0`` on the controller's 32-bit millisecond clock (it wraps after 49.7 days)."""
    return ((ms - ms0) % (1 << 32)) / 1000.0


def _tcp_mm(q: tuple[float, ...], reported: Sequence[float] | None, model: RobotModel) -> list[float]:
    """The TCP (mm) of a sample: the controller's own, else FK of ``q``."""
    if reported is not None:
        return [float(x) for x in reported]
    return [float(x) for x in fk_pose(np.asarray(q)[None], model)[0][0]]


class Recorder:
    """Start, stop and cancel a recording; feed it samples; finish its file. ``written`` fires per file."""

    def __init__(self, cfg: Config, demo: DemoState, metrics: Metrics, tasks: BackgroundTasks, *,
                 model: RobotModel, log_ctx: CellLogContext) -> None:
        self.cfg = cfg
        self.data_dir = Path(cfg.daemon.data_dir)
        self.demo, self.metrics, self.tasks, self.model, self.log_ctx = demo, metrics, tasks, model, log_ctx
        #: where the live path goes (set by the daemon while Zenoh is open)
        self.api: ZenohApi | None = None
        #: the live Foxglove view (set by the daemon while it serves one): every file's tap, and the samples
        #: and transitions while no file is written
        self.live: LiveView | None = None
        #: the open file: the demonstration's own until processing of it ends
        self.writer: DemoWriter | None = None
        self.recording = False
        #: fires each time a file is finished (``metrics.demos`` has grown)
        self.written = Signal()
        self._t_ms0: int | None = None
        #: controller clock (ms) of the last joint sample: the time base of events in the MCAP file
        self._last_ctrl_ms: int | None = None
        #: the samples of the current recording (compact numpy, not per-sample Python objects); the processing
        #: runner reads the new ones while recording (``samples.since``) for the incremental pipeline
        self.samples = SampleBuffer()
        self._decimator = PathDecimator(cfg.zenoh.path_decimation_hz)
        #: why the current recording has no file (it could not be opened), or None
        self.open_error: str | None = None
        #: tells the HMI that a file could not be written (the daemon wires it to the status board); the
        #: cycle goes on, because the samples are kept in memory (issue 15, disk full while recording)
        self.on_file_error: Callable[[str], None] = lambda reason: None
        self._told_error: DemoWriter | None = None

    # ------------------------------------------------------------------------------------ the recording
    def new_writer(self, demo_id: str, **meta: Any) -> DemoWriter:
        """A writer for ``demo_id`` with the cell's metadata (and ``meta``) in the file's header."""
        return DemoWriter(self.data_dir, demo_id, model=self.model, flush_interval_s=self.cfg.daemon.mcap_flush_s,
                          tap=self.live.tap if self.live is not None else None,
                          meta={"cell_id": self.cfg.daemon.cell_id, "version": __version__, **meta,
                                "config": self.cfg.model_dump(mode="json")})

    def start(self) -> None:
        if self.writer is not None:
            self.tasks.spawn(self.close(), "mcap-finish")
        self.demo.demo_id = self.demo.base_id = self._new_demo_id()
        self.demo.reprocesses = 0
        try:
            self.writer = self.new_writer(self.demo.demo_id)
            self.writer.add_transition("lead_through", "recording", "down_button")
        except OSError as exc:
            # the samples are still kept in memory; processing then faults naming the file (a way out)
            self.writer = None
            self.open_error = f"cannot open the recording file in {self.data_dir}: {exc.strerror or exc}"
            log.error("recording_file_failed", error=self.open_error)
        else:
            self.open_error = None
        self.samples.clear()
        self._t_ms0 = None
        self.demo.forget_recording()
        self.demo.movelist = None
        self._decimator.reset()
        self.recording = True
        self.log_ctx.update(demo_id=self.demo.demo_id)
        log.info("recording_started", path=str(self.writer.part_path) if self.writer is not None else None)

    def stop(self) -> None:
        """End the recording: the samples become ``demo.t_s`` / ``demo.q_deg``; the file stays open."""
        if not self.recording:
            return
        self.recording = False
        t, q = self.samples.take()
        self.demo.t_s, self.demo.q_deg = t, q
        log.info("recording_stopped", samples=len(t), duration_s=round(float(t[-1]), 2) if len(t) else 0.0)

    def cancel(self) -> None:
        self.stop()
        self.demo.forget_recording()
        self.tasks.spawn(self.close(), "mcap-finish")

    def on_joints(self, j: Joints) -> None:
        self._last_ctrl_ms = j.t_ms
        if self.live is not None and not (self.recording and self.writer is not None):
            self.live.publish_joints(j)  # (while a file is written, its tap sends the sample)
        if not self.recording:
            return
        if self._t_ms0 is None:
            self._t_ms0 = j.t_ms
        t_s = _wrap_s(j.t_ms, self._t_ms0)
        last = self.samples.last_t
        if last is not None and t_s <= last:
            return  # a duplicate or reordered sample: the recording must be strictly increasing
        q = tuple(float(x) for x in j.joints_deg)
        self.samples.append(t_s, q)
        self.metrics.samples_recorded += 1
        if self.writer is not None:
            self.writer.add_joints(t_s, q, ctrl_ms=j.t_ms)
            if self.writer.error is not None and self._told_error is not self.writer:
                _file_failed(self, self.writer)
        if self.api is not None and self._decimator.keep(t_s):
            self.api.publish_path(t_s, _tcp_mm(q, j.tcp_pos_mm, self.model), demo_id=self.demo.demo_id)

    def log_transition(self, from_state: str, to_state: str, event: str, reason: str | None) -> None:
        """A state change into the open file (on the demonstration's clock), else to the live view."""
        if self.writer is not None:
            self.writer.add_transition(from_state, to_state, event, reason, t_s=self.demo_t())
        elif self.live is not None:
            self.live.publish_transition(from_state, to_state, event, reason)

    def demo_t(self, ctrl_ms: int | None = None) -> float | None:
        """Seconds on the demonstration's clock for an event at ``ctrl_ms`` (default: the last sample)."""
        ms = self._last_ctrl_ms if ctrl_ms is None else ctrl_ms
        if self._t_ms0 is None or ms is None:
            return None
        return _wrap_s(ms, self._t_ms0)

    def _new_demo_id(self) -> str:
        base = f"{datetime.now(UTC):%Y%m%dT%H%M%S}Z-{self.cfg.daemon.cell_id}"
        for n in itertools.count():
            demo_id = base if n == 0 else f"{base}-{n}"
            if not any((self.data_dir / f"{demo_id}{s}").exists() for s in (".mcap", ".mcap.part")):
                return demo_id
        raise AssertionError("unreachable")

    # ------------------------------------------------------------------------------------------ the file
    def detach(self, writer: DemoWriter) -> None:
        """``writer`` is being finished by its owner (processing): log nothing more into it."""
        if self.writer is writer:
            self.writer = None

    async def close(self) -> Path | None:
        """Finish the open file, if any (off the loop); returns its final path."""
        w, self.writer = self.writer, None
        return None if w is None else await self.finish(w)

    async def finish(self, writer: DemoWriter) -> Path:
        """Finish ``writer``'s file (off the loop); its final path, or its ``.part`` path if it could not be
        written (the HMI is told; the ``.part`` keeps what reached the disk and is recovered at start-up)."""
        try:
            path = await asyncio.to_thread(writer.finish)
        except RecordingError:
            if self._told_error is not writer:
                _file_failed(self, writer)
            return writer.part_path
        self.metrics.demos.append(path)
        log.info("mcap_written", path=str(path), samples=writer.samples)
        self.written.fire()
        await self.apply_retention()
        # the demonstration's transient memory (its writer's chunks, the arrays and pickles of its processing)
        # is freed by now; give the pages back, so a cycle ends with the same footprint as the last (the soak)
        await asyncio.to_thread(release_free_memory)
        return path

    async def apply_retention(self) -> None:
        """Delete the oldest demonstrations past ``daemon.retention_*`` (off the loop); never the current one."""
        d = self.cfg.daemon
        keep = {x for x in (self.demo.base_id, self.demo.demo_id) if x}
        try:
            removed = await asyncio.to_thread(apply_retention, self.data_dir, d.retention_max_mb,
                                              d.retention_max_age_days, keep=keep)
        except OSError as exc:
            log.warning("retention_failed", error=str(exc))
            return
        if removed:
            log.info("retention_removed", demos=removed)

    async def wait_written(self, n: int, timeout_s: float) -> list[Path]:
        """Every finished file, once there are at least ``n``."""
        await self.written.wait_until(lambda: len(self.metrics.demos) >= n, timeout_s)
        return list(self.metrics.demos)


def _file_failed(rec: Recorder, writer: DemoWriter) -> None:
    """Tell the HMI, once per file, that ``writer`` could not write (ENOSPC, EIO), naming the file."""
    rec._told_error = writer
    err = writer.error
    why = err.strerror if isinstance(err, OSError) and err.strerror else str(err)
    reason = (f"the recording file {writer.part_path} could not be written: {why}; the recording goes on "
              "in memory, the file keeps what reached the disk")
    log.error("recording_file_failed", error=reason)
    rec.on_file_error(reason)
