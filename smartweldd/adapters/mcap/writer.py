"""Writing a demonstration: :class:`DemoWriter` (a writer thread per file) and :class:`McapSink` (the mcap
Writer with its channels), see :mod:`smartweldd.adapters.mcap` for the file format.

Write cost. The event loop only appends to a queue (about 1 µs); the writer thread serialises, runs FK in
batches for the torch transforms, compresses and flushes, so 250 Hz costs the loop nothing measurable. A ``tap``
sees every message the thread writes (topic, log time, JSON bytes), for a live view of the same channels.
"""

from __future__ import annotations

import os
import queue
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import IO, Any

import numpy as np
from mcap.writer import CompressionType, Writer

from smartweldd.adapters.mcap.scenes import path_scene, program_scene
from smartweldd.adapters.mcap.schemas import (
    LOG_LEVELS,
    PART,
    SCHEMAS,
    SUFFIX,
    TOPICS,
    dumps,
    dumps_arrays,
    frame_transform,
    jsonable,
    log_record,
)
from smartweldd.errors import RecordingError
from smartweldd.kinematics import DEFAULT_MODEL, RobotModel, fk_pose

#: called from the writer thread with (topic, log time in ns, message JSON) for every message written
Tap = Callable[[str, int, bytes], None]


class McapSink:
    """The mcap Writer plus its channel ids; used only from one thread."""

    def __init__(self, f: IO[bytes], *, chunk_size: int = 256 * 1024, tap: Tap | None = None) -> None:
        self.f = f
        self.tap = tap
        self.w = Writer(f, compression=CompressionType.ZSTD, chunk_size=chunk_size)
        self.w.start(profile="", library="smartweldd")
        self.channels: dict[str, int] = {}
        self.seq = 0

    def channel(self, topic: str, schema_name: str | None = None, schema_data: bytes | None = None) -> int:
        cid = self.channels.get(topic)
        if cid is None:
            name = schema_name or TOPICS[topic]
            data = schema_data if schema_data is not None else dumps(SCHEMAS.get(name, {"type": "object"}))
            sid = self.w.register_schema(name=name, encoding="jsonschema", data=data)
            cid = self.w.register_channel(topic=topic, message_encoding="json", schema_id=sid)
            self.channels[topic] = cid
        return cid

    def write(self, topic: str, ns: int, data: bytes) -> None:
        self.seq += 1
        self.w.add_message(self.channel(topic), log_time=ns, data=data, publish_time=ns, sequence=self.seq)
        if self.tap is not None:
            self.tap(topic, ns, data)


class DemoWriter:
    """Writes one demonstration to ``<data_dir>/<demo_id>.mcap.part``; :meth:`finish` renames it to ``.mcap``.

    Every ``add_*`` only queues (safe from the event loop or any thread); a writer thread does the work.
    Times: ``t_s`` is seconds on the demonstration's clock (the controller time of the first sample is 0);
    the MCAP log time is ``started_ns + t_s``. Events without ``t_s`` use the host clock since start.
    """

    def __init__(
        self,
        data_dir: str | Path,
        demo_id: str,
        *,
        meta: Mapping[str, Any] | None = None,
        model: RobotModel = DEFAULT_MODEL,
        flush_interval_s: float = 1.0,
        clock_ns: Callable[[], int] = time.time_ns,
        tap: Tap | None = None,
    ) -> None:
        self.data_dir = Path(data_dir)
        self.data_dir.mkdir(parents=True, exist_ok=True)
        self.demo_id = demo_id
        self.part_path = self.data_dir / f"{demo_id}{SUFFIX}{PART}"
        self.path = self.data_dir / f"{demo_id}{SUFFIX}"
        self._model = model
        self._tap = tap
        self._clock_ns = clock_ns
        self._mono0 = time.monotonic()
        self.started_ns = clock_ns()
        self._flush_interval_s = flush_interval_s
        self._q: queue.SimpleQueue[tuple[str, Any] | None] = queue.SimpleQueue()
        self._error: BaseException | None = None
        self._finished = False
        self.samples = 0
        self._f = open(self.part_path, "wb")  # noqa: SIM115 - closed by the writer thread
        self._thread = threading.Thread(target=self._run, name=f"mcap-{demo_id}", daemon=True)
        self._thread.start()
        head = {
            "demo_id": demo_id,
            "started_utc": datetime.fromtimestamp(self.started_ns / 1e9, UTC).isoformat(),
            "started_ns": self.started_ns,
        }
        head.update(meta or {})
        self._put("json", ("/demo/meta", None, jsonable(head)))

    # -- producer side (any thread)
    def _put(self, kind: str, item: Any) -> None:
        if self._finished:
            raise RuntimeError(f"demo {self.demo_id}: writer already finished")
        if self._error is not None:
            return  # the writer thread has stopped (disk full, I/O error): queueing would only grow memory
        self._q.put((kind, item))

    @property
    def error(self) -> BaseException | None:
        """Why the writer thread stopped writing (ENOSPC, EIO), or None; :meth:`finish` raises it."""
        return self._error

    @property
    def finished(self) -> bool:
        """True once :meth:`finish` was called: nothing more can be added."""
        return self._finished

    def elapsed_s(self) -> float:
        return time.monotonic() - self._mono0

    def add_joints(self, t_s: float, q_deg: Sequence[float], ctrl_ms: int | None = None) -> None:
        """One raw joint sample (deg) at ``t_s`` (s since the first sample)."""
        self.samples += 1
        self._put("joint", (float(t_s), tuple(float(x) for x in q_deg), ctrl_ms))

    def add_button(self, button: str, pressed: bool, t_s: float | None = None) -> None:
        t = self.elapsed_s() if t_s is None else t_s
        self._put("json", ("/cell/buttons", t, {"t_s": t, "button": button, "pressed": bool(pressed)}))
        self.add_log("info", f"{button} button {'pressed' if pressed else 'released'}", t_s=t)

    def add_transition(
        self, from_state: str, to_state: str, event: str, reason: str | None = None, t_s: float | None = None
    ) -> None:
        t = self.elapsed_s() if t_s is None else t_s
        self._put(
            "json",
            (
                "/cell/transitions",
                t,
                {"t_s": t, "from": from_state, "to": to_state, "event": event, "reason": reason},
            ),
        )
        msg = f"state {from_state} -> {to_state} on {event}" + (f": {reason}" if reason else "")
        self.add_log("error" if to_state == "fault" else "info", msg, t_s=t)

    def add_log(self, level: str, message: str, t_s: float | None = None) -> None:
        t = self.elapsed_s() if t_s is None else t_s
        self._put("log", (t, LOG_LEVELS.get(level, 2), message))

    def add_processing(
        self,
        *,
        params: Mapping[str, Any],
        pattern: Mapping[str, Any] | None,
        ok: bool,
        error: str | None = None,
        duration_s: float | None = None,
        extra: Mapping[str, Any] | None = None,
    ) -> None:
        """What produced (or failed to produce) the move list: enough for replay to redo it exactly."""
        body = {"params": params, "pattern": pattern, "ok": ok, "error": error, "duration_s": duration_s}
        body.update(extra or {})
        self._put("json", ("/demo/processing", None, body))  # made JSON-able in the writer thread

    def add_arc(self, event: Mapping[str, Any], t_s: float | None = None) -> None:
        """A step of the weld process or an arc fault, with where on the seam (smartweld.ArcEvent)."""
        self._put("json", ("/cell/arc", self.elapsed_s() if t_s is None else t_s, dict(event)))

    def add_movelist(self, movelist: Mapping[str, Any]) -> None:
        self._put("movelist", movelist)

    def add_diagnostics(self, diagnostics: Mapping[str, Any]) -> None:
        """Seam.diagnostics (numpy arrays welcome): converted in the writer thread, so the caller must not
        change them afterwards. 15k-sample arrays take ~0.1 s to convert: never on the event loop."""
        self._put("diagnostics", diagnostics)

    def finish(self) -> Path:
        """Drain the queue, write the index, rename to ``.mcap``; blocking (call it off the event loop)."""
        if not self._finished:
            self._finished = True
            self._q.put(None)
        self._thread.join()
        if self._error is not None:
            raise RecordingError(
                f"writing the demonstration failed: {self._error}", path=str(self.part_path)
            ) from self._error
        if self.part_path.exists():
            os.replace(self.part_path, self.path)
        return self.path

    # -- writer thread
    def _run(self) -> None:
        try:
            sink = McapSink(self._f, tap=self._tap)
            messages = _Messages(sink, self._model, self.started_ns, self._clock_ns)
            for topic in TOPICS:  # channels up front: a recovered file knows every topic
                sink.channel(topic)
            last_flush = time.monotonic()
            done = False
            while not done:
                batch: list[tuple[str, Any]] = []
                try:
                    item = self._q.get(timeout=max(0.05, self._flush_interval_s / 4))
                    while True:
                        if item is None:
                            done = True
                            break
                        batch.append(item)
                        if len(batch) >= 2000:
                            break
                        item = self._q.get_nowait()
                except queue.Empty:
                    pass
                messages.write(batch)
                if done or time.monotonic() - last_flush >= self._flush_interval_s:
                    sink.w.flush()  # closes the chunk: everything so far survives a crash
                    self._f.flush()
                    last_flush = time.monotonic()
            sink.w.finish()
        except BaseException as exc:  # surfaced by finish()
            self._error = exc
        finally:
            try:
                self._f.close()  # flushes what is buffered: on a full disk this raises too
            except OSError as exc:
                if self._error is None:
                    self._error = exc  # surfaced by finish(), not lost with the thread


class _Messages:
    """The writer thread's half of a DemoWriter: queued items into MCAP messages (JSON, FK for ``/tf``)."""

    def __init__(self, sink: McapSink, model: RobotModel, started_ns: int, clock_ns: Callable[[], int]) -> None:
        self.sink, self.model, self.started_ns, self._clock_ns = sink, model, started_ns, clock_ns

    def _ns(self, t_s: float | None) -> int:
        """The log time of an item at ``t_s`` on the demonstration's clock (None: the host clock, now)."""
        if t_s is None:
            return self._clock_ns()
        return self.started_ns + round(t_s * 1e9)

    def write(self, batch: list[tuple[str, Any]]) -> None:
        joints = [it for kind, it in batch if kind == "joint"]
        if joints:  # FK in one call per batch: the torch transforms cost the loop nothing
            pos, quat = fk_pose(np.array([j[1] for j in joints]), self.model)
        ji = 0
        for kind, item in batch:
            match kind:
                case "joint":
                    t, q6, ctrl = item
                    ns = self._ns(t)
                    self.sink.write("/demo/joints", ns, dumps({"t_s": t, "q_deg": list(q6), "ctrl_ms": ctrl}))
                    self.sink.write("/tf", ns, dumps(frame_transform(ns, pos[ji].tolist(), quat[ji].tolist())))
                    ji += 1
                case "json":
                    topic, t, body = item
                    self.sink.write(topic, self._ns(t), dumps(jsonable(body)))
                case "log":
                    t, level, message = item
                    ns = self._ns(t)
                    self.sink.write("/log", ns, dumps(log_record(ns, level, message)))
                case "movelist":
                    self._movelist(jsonable(item))
                case "diagnostics":
                    self._diagnostics(item)

    def _movelist(self, movelist: dict[str, Any]) -> None:
        ns = self._clock_ns()
        self.sink.write("/demo/movelist", ns, dumps(movelist))
        try:
            self.sink.write("/scene/program", ns, dumps(program_scene(movelist, ns, self.model)))
        except Exception as exc:  # the scene is a picture; never lose the move list over it
            self.sink.write("/log", ns, dumps(log_record(ns, 3, f"no program scene: {exc}")))

    def _diagnostics(self, diagnostics: Mapping[str, Any]) -> None:
        ns = self._clock_ns()
        self.sink.write("/demo/diagnostics", ns, dumps_arrays({str(k): v for k, v in diagnostics.items()}))
        keys = ("filtered_path_mm", "filtered_mm", "tcp_filtered_mm", "filtered_path")
        path = next((diagnostics[k] for k in keys if k in diagnostics), None)
        scene = path_scene(path, ns) if path is not None else None
        if scene is not None:
            self.sink.write("/scene/diagnostics", ns, dumps(scene))
