"""One MCAP file per demonstration: written while it happens, readable after a crash, replayable exactly.

Files. ``<data_dir>/<demo_id>.mcap.part`` while the demonstration is being written (zstd chunks, flushed about
once a second), renamed to ``<demo_id>.mcap`` by :meth:`DemoWriter.finish`. After a crash or a power cut the
``.part`` file holds everything up to its last flush; :func:`recover` (called by the daemon at start-up)
rewrites each leftover ``.part`` into a finished, indexed ``.mcap`` (marked ``recovered``).

Channels (all JSON, schema encoding ``jsonschema``; Foxglove's well-known types where they fit, in m):

==========================  =========================  ==================================================
topic                       schema                     content
==========================  =========================  ==================================================
``/demo/meta``              ``smartweld.DemoMeta``     once at start: demo_id, cell_id, started_utc, version,
                                                       the full config (``Config.model_dump``), source
``/demo/joints``            ``smartweld.JointSample``  every raw sample: ``{t_s, q_deg[6], ctrl_ms}``
``/tf``                     ``foxglove.FrameTransform`` the torch (TCP, FK of each sample): base -> torch
``/cell/buttons``           ``smartweld.Button``       ``{t_s, button: up|down, pressed}``
``/cell/transitions``       ``smartweld.Transition``   ``{t_s, from, to, event, reason}``
``/log``                    ``foxglove.Log``           a human line per button, transition and note
``/demo/processing``        ``smartweld.Processing``   what reproduces the move list: ``{params, pattern,
                                                       ok, error, duration_s}`` (params = config.pipeline
                                                       dump incl. overrides; pattern = pattern dict or null)
``/demo/movelist``          ``smartweld.MoveList``     the move list dict (smartweldd.movelist JSON shape)
``/scene/program``          ``foxglove.SceneUpdate``   the program: lines coloured by move type (MoveL blue,
                                                       MoveJ red, MoveC green, as in the thesis Fig. 3.6)
``/demo/diagnostics``       ``smartweld.Diagnostics``  ``Seam.diagnostics`` (filtered path, segments, fitted
                                                       circles...), numpy arrays as lists
``/scene/diagnostics``      ``foxglove.SceneUpdate``   the filtered TCP path (grey), when diagnostics hold it
==========================  =========================  ==================================================

Readers (used by ``smartweldd replay|plot|inspect`` and ``load_recording``):

- :func:`read_recording(path) -> Recording <read_recording>`: the joint samples as a validated
  :class:`smartweldd.pipeline.recording.Recording` (``t_s`` from 0, ``q_deg``), for ``.mcap`` or ``.part``.
- :func:`read_demo(path) -> DemoLog <read_demo>`: everything: ``t_s``, ``q_deg``, ``ctrl_ms``, ``tcp_mm``
  (N, 3), ``tcp_quat_wxyz`` (N, 4), ``buttons`` [:class:`ButtonEvent`], ``transitions`` [:class:`Transition`],
  ``logs`` [:class:`LogLine`], ``movelist`` (dict or None: the last one written), ``diagnostics`` (dict or
  None), ``params`` (dict: the pipeline parameters that produced the move list), ``pattern`` (dict or None),
  ``processing`` (the last ``/demo/processing`` message), ``meta`` (the ``/demo/meta`` message),
  ``demo_id``, ``partial`` (read without an index: a ``.part`` or damaged file) and ``recovered``.
  ``DemoLog.recording()`` gives the Recording.

Replay reproduces the move list exactly with ``process(log.recording(), log.pattern, cfg)`` where ``cfg``
is the recorded config with ``pipeline`` replaced by ``log.params``.

Write cost. The event loop only appends to a queue (about 1 µs); a writer thread serialises, runs FK in
batches for the torch transforms, compresses and flushes, so 250 Hz costs the loop nothing measurable.
"""

from __future__ import annotations

import json
import math
import os
import queue
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import IO, Any

import numpy as np
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, make_reader
from mcap.writer import CompressionType, Writer

from smartweldd.errors import RecordingError
from smartweldd.kinematics import DEFAULT_MODEL, RobotModel, fk_pose
from smartweldd.pipeline.recording import Recording, validate_recording

PART = ".part"
SUFFIX = ".mcap"
#: JSON flattening of numpy values in diagnostics
_JSONABLE = (str, int, float, bool, type(None))

# ----------------------------------------------------------------------------------------------- schemas
_TIME = {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}}
_VEC3 = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}}
_QUAT = {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}}
_COLOR = {"type": "object", "properties": {k: {"type": "number"} for k in "rgba"}}
_POSE = {"type": "object", "properties": {"position": _VEC3, "orientation": _QUAT}}

SCHEMAS: dict[str, dict[str, Any]] = {
    "foxglove.FrameTransform": {
        "title": "foxglove.FrameTransform",
        "type": "object",
        "properties": {
            "timestamp": _TIME,
            "parent_frame_id": {"type": "string"},
            "child_frame_id": {"type": "string"},
            "translation": _VEC3,
            "rotation": _QUAT,
        },
    },
    "foxglove.Log": {
        "title": "foxglove.Log",
        "type": "object",
        "properties": {
            "timestamp": _TIME,
            "level": {"type": "integer", "description": "1 debug .. 5 fatal"},
            "message": {"type": "string"},
            "name": {"type": "string"},
            "file": {"type": "string"},
            "line": {"type": "integer"},
        },
    },
    "foxglove.SceneUpdate": {
        "title": "foxglove.SceneUpdate",
        "type": "object",
        "properties": {
            "deletions": {"type": "array", "items": {"type": "object"}},
            "entities": {
                "type": "array",
                "items": {
                    "type": "object",
                    "properties": {
                        "timestamp": _TIME,
                        "frame_id": {"type": "string"},
                        "id": {"type": "string"},
                        "lifetime": _TIME,
                        "frame_locked": {"type": "boolean"},
                        "metadata": {"type": "array", "items": {"type": "object"}},
                        "lines": {
                            "type": "array",
                            "items": {
                                "type": "object",
                                "properties": {
                                    "type": {"type": "integer", "description": "0 strip, 1 loop, 2 list"},
                                    "pose": _POSE,
                                    "thickness": {"type": "number"},
                                    "scale_invariant": {"type": "boolean"},
                                    "points": {"type": "array", "items": _VEC3},
                                    "color": _COLOR,
                                    "colors": {"type": "array", "items": _COLOR},
                                    "indices": {"type": "array", "items": {"type": "integer"}},
                                },
                            },
                        },
                    },
                },
            },
        },
    },
    "smartweld.DemoMeta": {"title": "smartweld.DemoMeta", "type": "object"},
    "smartweld.JointSample": {
        "title": "smartweld.JointSample",
        "type": "object",
        "properties": {
            "t_s": {"type": "number"},
            "ctrl_ms": {"type": ["integer", "null"]},
            "q_deg": {"type": "array", "items": {"type": "number"}, "minItems": 6, "maxItems": 6},
        },
    },
    "smartweld.Button": {
        "title": "smartweld.Button",
        "type": "object",
        "properties": {
            "t_s": {"type": "number"},
            "button": {"enum": ["up", "down"]},
            "pressed": {"type": "boolean"},
        },
    },
    "smartweld.Transition": {
        "title": "smartweld.Transition",
        "type": "object",
        "properties": {
            "t_s": {"type": "number"},
            "from": {"type": "string"},
            "to": {"type": "string"},
            "event": {"type": "string"},
            "reason": {"type": ["string", "null"]},
        },
    },
    "smartweld.Processing": {"title": "smartweld.Processing", "type": "object"},
    "smartweld.MoveList": {"title": "smartweld.MoveList", "type": "object"},
    "smartweld.Diagnostics": {"title": "smartweld.Diagnostics", "type": "object"},
}

TOPICS: dict[str, str] = {
    "/demo/meta": "smartweld.DemoMeta",
    "/demo/joints": "smartweld.JointSample",
    "/tf": "foxglove.FrameTransform",
    "/cell/buttons": "smartweld.Button",
    "/cell/transitions": "smartweld.Transition",
    "/log": "foxglove.Log",
    "/demo/processing": "smartweld.Processing",
    "/demo/movelist": "smartweld.MoveList",
    "/scene/program": "foxglove.SceneUpdate",
    "/demo/diagnostics": "smartweld.Diagnostics",
    "/scene/diagnostics": "foxglove.SceneUpdate",
}

#: thesis Fig. 3.6 colours: MoveL blue, MoveJ red, MoveC green
MOVE_COLOURS = {
    "MoveL": {"r": 0.0, "g": 0.25, "b": 1.0, "a": 1.0},
    "MoveJ": {"r": 0.9, "g": 0.0, "b": 0.0, "a": 1.0},
    "MoveC": {"r": 0.0, "g": 0.65, "b": 0.0, "a": 1.0},
}
LOG_LEVELS = {"debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}


def _log_record(ns: int, level: int, message: str) -> bytes:
    """A foxglove.Log message (levels 1-5) from smartweldd."""
    return _dumps({"timestamp": _stamp(ns), "level": level, "message": message, "name": "smartweldd",
                   "file": "", "line": 0})


def _stamp(ns: int) -> dict[str, int]:
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def jsonable(x: Any) -> Any:
    """numpy arrays/scalars, tuples and dataclass-free containers -> plain JSON values (NaN -> None)."""
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, np.generic):
        return jsonable(x.item())
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, _JSONABLE):
        return x
    if isinstance(x, Mapping):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if hasattr(x, "to_dict"):
        return jsonable(x.to_dict())
    if hasattr(x, "__dataclass_fields__"):
        return {k: jsonable(getattr(x, k)) for k in x.__dataclass_fields__}
    return str(x)


def _dumps(obj: Any) -> bytes:
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()


def program_scene(movelist: Mapping[str, Any], ns: int, model: RobotModel = DEFAULT_MODEL) -> dict[str, Any]:
    """foxglove.SceneUpdate of the program: one line strip per move, coloured by kind (positions in m)."""
    from smartweldd.diagnostics.plots import geometry  # pure numpy; matplotlib is only loaded when drawing
    from smartweldd.movelist import MoveList

    ml = MoveList.from_dict(dict(movelist))
    lines = []
    for mp in geometry(ml, model, step_mm=2.0):
        pts = [{"x": p[0] / 1000, "y": p[1] / 1000, "z": p[2] / 1000} for p in mp.points_mm]
        lines.append(
            {
                "type": 0,
                "pose": _IDENTITY,
                "thickness": 3.0 if mp.role == "weld" else 1.5,
                "scale_invariant": True,
                "points": pts,
                "color": MOVE_COLOURS[mp.kind],
                "colors": [],
                "indices": [],
            }
        )
    return {
        "deletions": [],
        "entities": [
            {
                "timestamp": _stamp(ns),
                "frame_id": "base",
                "id": "program",
                "lifetime": {"sec": 0, "nsec": 0},
                "frame_locked": False,
                "metadata": [],
                "lines": lines,
            }
        ],
    }


_IDENTITY = {
    "position": {"x": 0.0, "y": 0.0, "z": 0.0},
    "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
}


def _path_scene(points_mm: Any, ns: int) -> dict[str, Any] | None:
    try:
        arr = np.asarray(points_mm, dtype=float)
    except (TypeError, ValueError):
        return None
    if arr.ndim != 2 or arr.shape[1] < 3 or len(arr) < 2:
        return None
    arr = arr[:: max(1, len(arr) // 2000), :3] / 1000.0
    pts = [{"x": float(p[0]), "y": float(p[1]), "z": float(p[2])} for p in arr]
    return {
        "deletions": [],
        "entities": [
            {
                "timestamp": _stamp(ns),
                "frame_id": "base",
                "id": "filtered_path",
                "lifetime": {"sec": 0, "nsec": 0},
                "frame_locked": False,
                "metadata": [],
                "lines": [
                    {
                        "type": 0,
                        "pose": _IDENTITY,
                        "thickness": 2.0,
                        "scale_invariant": True,
                        "points": pts,
                        "color": {"r": 0.5, "g": 0.5, "b": 0.5, "a": 1.0},
                        "colors": [],
                        "indices": [],
                    }
                ],
            }
        ],
    }


# ------------------------------------------------------------------------------------------------ writer
class _McapSink:
    """The mcap Writer plus its channel ids; used only from one thread."""

    def __init__(self, f: IO[bytes], *, chunk_size: int = 256 * 1024) -> None:
        self.f = f
        self.w = Writer(f, compression=CompressionType.ZSTD, chunk_size=chunk_size)
        self.w.start(profile="", library="smartweldd")
        self.channels: dict[str, int] = {}
        self.seq = 0

    def channel(self, topic: str, schema_name: str | None = None, schema_data: bytes | None = None) -> int:
        cid = self.channels.get(topic)
        if cid is None:
            name = schema_name or TOPICS[topic]
            data = schema_data if schema_data is not None else _dumps(SCHEMAS.get(name, {"type": "object"}))
            sid = self.w.register_schema(name=name, encoding="jsonschema", data=data)
            cid = self.w.register_channel(topic=topic, message_encoding="json", schema_id=sid)
            self.channels[topic] = cid
        return cid

    def write(self, topic: str, ns: int, data: bytes) -> None:
        self.seq += 1
        self.w.add_message(self.channel(topic), log_time=ns, data=data, publish_time=ns, sequence=self.seq)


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
    ) -> None:
        self.data_dir = Path(data_dir)
        self.data_dir.mkdir(parents=True, exist_ok=True)
        self.demo_id = demo_id
        self.part_path = self.data_dir / f"{demo_id}{SUFFIX}{PART}"
        self.path = self.data_dir / f"{demo_id}{SUFFIX}"
        self._model = model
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
        self._q.put((kind, item))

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
    def _ns(self, t_s: float | None) -> int:
        if t_s is None:
            return self._clock_ns()
        return self.started_ns + round(t_s * 1e9)

    def _run(self) -> None:
        try:
            sink = _McapSink(self._f)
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
                self._write_batch(sink, batch)
                if done or time.monotonic() - last_flush >= self._flush_interval_s:
                    sink.w.flush()  # closes the chunk: everything so far survives a crash
                    self._f.flush()
                    last_flush = time.monotonic()
            sink.w.finish()
        except BaseException as exc:  # surfaced by finish()
            self._error = exc
        finally:
            self._f.close()

    def _write_batch(self, sink: _McapSink, batch: list[tuple[str, Any]]) -> None:
        joints = [it for kind, it in batch if kind == "joint"]
        poses: dict[int, tuple[Any, Any]] = {}
        if joints:
            q = np.array([j[1] for j in joints])
            pos, quat = fk_pose(q, self._model)
            poses = {i: (pos[i], quat[i]) for i in range(len(joints))}
        ji = 0
        for kind, item in batch:
            if kind == "joint":
                t, q6, ctrl = item
                ns = self._ns(t)
                sink.write("/demo/joints", ns, _dumps({"t_s": t, "q_deg": list(q6), "ctrl_ms": ctrl}))
                p, qt = poses[ji]
                ji += 1
                sink.write(
                    "/tf",
                    ns,
                    _dumps(
                        {
                            "timestamp": _stamp(ns),
                            "parent_frame_id": "base",
                            "child_frame_id": "torch",
                            "translation": {"x": p[0] / 1000, "y": p[1] / 1000, "z": p[2] / 1000},
                            "rotation": {"x": qt[1], "y": qt[2], "z": qt[3], "w": qt[0]},
                        }
                    ),
                )
            elif kind == "json":
                topic, t, body = item
                sink.write(topic, self._ns(t), _dumps(jsonable(body)))
            elif kind == "log":
                t, level, message = item
                ns = self._ns(t)
                sink.write("/log", ns, _log_record(ns, level, message))
            elif kind == "movelist":
                item = jsonable(item)
                ns = self._clock_ns()
                sink.write("/demo/movelist", ns, _dumps(item))
                try:
                    sink.write("/scene/program", ns, _dumps(program_scene(item, ns, self._model)))
                except Exception as exc:  # the scene is a picture; never lose the move list over it
                    sink.write("/log", ns, _log_record(ns, 3, f"no program scene: {exc}"))
            elif kind == "diagnostics":
                item = jsonable(item)
                ns = self._clock_ns()
                sink.write("/demo/diagnostics", ns, _dumps(item))
                path = next(
                    (
                        item[k]
                        for k in ("filtered_path_mm", "filtered_mm", "tcp_filtered_mm", "filtered_path")
                        if k in item
                    ),
                    None,
                )
                scene = _path_scene(path, ns) if path is not None else None
                if scene is not None:
                    sink.write("/scene/diagnostics", ns, _dumps(scene))


# ------------------------------------------------------------------------------------------------ readers
@dataclass(frozen=True)
class ButtonEvent:
    t_s: float
    button: str
    pressed: bool


@dataclass(frozen=True)
class Transition:
    t_s: float
    from_state: str
    to_state: str
    event: str
    reason: str | None


@dataclass(frozen=True)
class LogLine:
    t_s: float
    level: int
    message: str


@dataclass
class DemoLog:
    """Everything one demonstration file holds (see the module docstring)."""

    path: Path
    demo_id: str
    t_s: np.ndarray
    q_deg: np.ndarray
    ctrl_ms: list[int | None]
    tcp_mm: np.ndarray
    tcp_quat_wxyz: np.ndarray
    buttons: list[ButtonEvent] = field(default_factory=list)
    transitions: list[Transition] = field(default_factory=list)
    logs: list[LogLine] = field(default_factory=list)
    movelist: dict[str, Any] | None = None
    diagnostics: dict[str, Any] | None = None
    processing: dict[str, Any] | None = None
    meta: dict[str, Any] = field(default_factory=dict)
    partial: bool = False
    recovered: bool = False

    @property
    def params(self) -> dict[str, Any]:
        return dict((self.processing or {}).get("params") or {})

    @property
    def pattern(self) -> dict[str, Any] | None:
        p = (self.processing or {}).get("pattern")
        return dict(p) if p is not None else None

    @property
    def config(self) -> dict[str, Any]:
        return dict(self.meta.get("config") or {})

    def recording(self) -> Recording:
        return validate_recording(self.t_s, self.q_deg, source=str(self.path))


def _iter_raw(path: Path) -> tuple[list[tuple[str, str, int, bytes]], bool, dict[str, dict[str, str]]]:
    """(topic, schema name, log_time, data) in file order, whether it was read without an index, metadata."""
    out: list[tuple[str, str, int, bytes]] = []
    with open(path, "rb") as f:
        if not path.name.endswith(PART):
            try:
                reader = make_reader(f)
                meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
                for schema, channel, msg in reader.iter_messages(log_time_order=False):
                    out.append((channel.topic, schema.name if schema else "", msg.log_time, msg.data))
                return out, False, meta
            except (McapError, EOFError, ValueError, KeyError, OSError, AssertionError):
                out.clear()
                f.seek(0)
        try:
            for schema, channel, msg in NonSeekingReader(f).iter_messages(log_time_order=False):
                out.append((channel.topic, schema.name if schema else "", msg.log_time, msg.data))
        except Exception:
            pass
    return out, True, {}


def read_demo(path: str | Path) -> DemoLog:
    """Read a demonstration file (finished ``.mcap``, or a ``.part`` up to its last flush)."""
    p = Path(path)
    if not p.exists():
        raise RecordingError("no such recording", path=str(p))
    raw, partial, meta_records = _iter_raw(p)
    t: list[float] = []
    q: list[list[float]] = []
    ctrl: list[int | None] = []
    tcp: list[list[float]] = []
    quat: list[list[float]] = []
    log = DemoLog(
        path=p,
        demo_id=p.name.split(".")[0],
        t_s=np.zeros(0),
        q_deg=np.zeros((0, 6)),
        ctrl_ms=[],
        tcp_mm=np.zeros((0, 3)),
        tcp_quat_wxyz=np.zeros((0, 4)),
        partial=partial,
    )
    for topic, _schema, _ns, data in raw:
        try:
            body = json.loads(data)
        except ValueError:
            continue
        if topic == "/demo/joints":
            t.append(float(body["t_s"]))
            q.append([float(x) for x in body["q_deg"]])
            ctrl.append(body.get("ctrl_ms"))
        elif topic == "/tf":
            tr, ro = body["translation"], body["rotation"]
            tcp.append([tr["x"] * 1000, tr["y"] * 1000, tr["z"] * 1000])
            quat.append([ro["w"], ro["x"], ro["y"], ro["z"]])
        elif topic == "/cell/buttons":
            log.buttons.append(ButtonEvent(float(body["t_s"]), body["button"], bool(body["pressed"])))
        elif topic == "/cell/transitions":
            log.transitions.append(
                Transition(float(body["t_s"]), body["from"], body["to"], body["event"], body.get("reason"))
            )
        elif topic == "/log":
            ts = body.get("timestamp", {})
            log.logs.append(
                LogLine(
                    ts.get("sec", 0) + ts.get("nsec", 0) / 1e9,
                    int(body.get("level", 2)),
                    str(body.get("message", "")),
                )
            )
        elif topic == "/demo/movelist":
            log.movelist = body
        elif topic == "/demo/diagnostics":
            log.diagnostics = body
        elif topic == "/demo/processing":
            log.processing = body
        elif topic == "/demo/meta":
            log.meta = body
            log.demo_id = str(body.get("demo_id", log.demo_id))
    log.t_s = np.asarray(t, dtype=float).reshape(-1)
    log.q_deg = np.asarray(q, dtype=float).reshape(-1, 6)
    log.ctrl_ms = ctrl
    log.tcp_mm = np.asarray(tcp, dtype=float).reshape(-1, 3)
    log.tcp_quat_wxyz = np.asarray(quat, dtype=float).reshape(-1, 4)
    log.recovered = "smartweld.recovered" in meta_records
    if log.recovered:
        log.partial = True
    return log


def read_recording(path: str | Path) -> Recording:
    """The joint samples of a demonstration file as a validated Recording (RecordingError if unusable)."""
    log = read_demo(path)
    if len(log.t_s) == 0:
        raise RecordingError("the file holds no joint samples (/demo/joints)", path=str(log.path))
    return log.recording()


def recover(data_dir: str | Path) -> list[Path]:
    """Rewrite every leftover ``*.mcap.part`` in ``data_dir`` into a finished, indexed ``.mcap``.

    Messages up to the last flush are kept, with their original schemas and topics; the file gets an MCAP
    metadata record ``smartweld.recovered``. Returns the recovered paths. A file with nothing readable is
    renamed ``.mcap.broken`` (kept for a person, never reread).
    """
    d = Path(data_dir)
    out: list[Path] = []
    if not d.is_dir():
        return out
    for part in sorted(d.glob(f"*{SUFFIX}{PART}")):
        final = part.with_name(part.name[: -len(PART)])
        raw: list[tuple[str, str, int, bytes, bytes]] = []
        with open(part, "rb") as f:
            try:
                for schema, channel, msg in NonSeekingReader(f).iter_messages(log_time_order=False):
                    raw.append(
                        (
                            channel.topic,
                            schema.name if schema else "",
                            msg.log_time,
                            msg.data,
                            schema.data if schema else b"",
                        )
                    )
            except Exception:
                pass
        if not raw:
            os.replace(part, part.with_name(part.name[: -len(PART)] + ".broken"))
            continue
        tmp = part.with_name(part.name + ".tmp")
        with open(tmp, "wb") as f:
            sink = _McapSink(f)
            for topic, schema_name, ns, data, schema_data in raw:
                sink.channel(topic, schema_name, schema_data)
                sink.write(topic, ns, data)
            sink.w.add_metadata(
                "smartweld.recovered",
                {
                    "from": part.name,
                    "messages": str(len(raw)),
                    "recovered_utc": datetime.now(UTC).isoformat(),
                },
            )
            sink.w.finish()
        os.replace(tmp, final)
        part.unlink()
        out.append(final)
    return out
