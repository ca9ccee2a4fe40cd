"""The channels of a demonstration file, their schemas, and the JSON encoding of their messages.

Every channel is JSON with schema encoding ``jsonschema``. The ``foxglove.*`` schemas are the official ones
(``schemas/``, copied verbatim from the npm package ``@foxglove/schemas`` 2.1.0, MIT), so Foxglove shows them as
its well-known types and any JSON-schema tool can check them; the ``smartweld.*`` ones are ours.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from importlib import resources
from typing import Any

import numpy as np

PART = ".part"
SUFFIX = ".mcap"
#: JSON flattening of numpy values in diagnostics
_JSONABLE = (str, int, float, bool, type(None))

FOXGLOVE_TYPES = ("foxglove.FrameTransform", "foxglove.Log", "foxglove.SceneUpdate")


def _official(name: str) -> dict[str, Any]:
    text = resources.files(__package__).joinpath("schemas", f"{name}.json").read_text(encoding="utf-8")
    schema: dict[str, Any] = json.loads(text)
    return schema


SCHEMAS: dict[str, dict[str, Any]] = {
    **{name: _official(name) for name in FOXGLOVE_TYPES},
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
    "smartweld.ArcEvent": {
        "title": "smartweld.ArcEvent",
        "type": "object",
        "required": ["event", "move_index", "workpiece", "along_mm", "pos_mm"],
        "properties": {
            "event": {"type": "string"},
            "move_index": {"type": "integer"},
            "workpiece": {"type": "integer"},
            "along_mm": {"type": "number"},
            "pos_mm": {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3},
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
    "/cell/arc": "smartweld.ArcEvent",
    "/demo/processing": "smartweld.Processing",
    "/demo/movelist": "smartweld.MoveList",
    "/scene/program": "foxglove.SceneUpdate",
    "/demo/diagnostics": "smartweld.Diagnostics",
    "/scene/diagnostics": "foxglove.SceneUpdate",
}

LOG_LEVELS = {"debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}


def stamp(ns: int) -> dict[str, int]:
    """A Foxglove time ``{sec, nsec}`` from nanoseconds since the epoch."""
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def dumps(obj: Any) -> bytes:
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()


def dumps_arrays(obj: Any) -> bytes:
    """:func:`dumps` of :func:`jsonable` ``obj`` for bodies of large numpy arrays (``Seam.diagnostics``).

    orjson writes a float64 array straight from its buffer. ``jsonable`` made a Python float and a list slot
    of every element first (about 32 bytes each, hundreds of thousands for one demonstration) in the daemon's
    MCAP writer thread; freed after the write, they left the interpreter's small-object arenas pinned by the
    few objects the event loop made meanwhile: a step of the daemon's RSS in the soak (issue 15). NaN and
    infinities become null, as ``jsonable`` makes them; what orjson cannot write goes through ``jsonable``."""
    try:
        import orjson
    except ImportError:  # a venv made before orjson was a dependency: the same JSON, the slow way
        return dumps(jsonable(obj))
    return orjson.dumps(obj, default=_jsonable_default, option=orjson.OPT_SERIALIZE_NUMPY | orjson.OPT_NON_STR_KEYS)


def _jsonable_default(x: Any) -> Any:
    if isinstance(x, np.ndarray):  # a dtype or layout orjson does not write (non-contiguous, float32 views)
        return jsonable(x)
    out = jsonable(x)
    if out is x:
        raise TypeError(f"not JSON-able: {type(x).__name__}")
    return out


def log_record(ns: int, level: int, message: str) -> dict[str, Any]:
    """A foxglove.Log message (levels 1 debug .. 5 fatal) from smartweldd."""
    return {"timestamp": stamp(ns), "level": level, "message": message, "name": "smartweldd", "file": "",
            "line": 0}


def frame_transform(ns: int, pos_mm: Sequence[float], quat_wxyz: Sequence[float]) -> dict[str, Any]:
    """A foxglove.FrameTransform base -> torch (translation in m; Foxglove's quaternion is x, y, z, w)."""
    return {"timestamp": stamp(ns), "parent_frame_id": "base", "child_frame_id": "torch",
            "translation": {"x": pos_mm[0] / 1000, "y": pos_mm[1] / 1000, "z": pos_mm[2] / 1000},
            "rotation": {"x": quat_wxyz[1], "y": quat_wxyz[2], "z": quat_wxyz[3], "w": quat_wxyz[0]}}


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
