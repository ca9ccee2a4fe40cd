"""foxglove.SceneUpdate messages: the program (one line strip per move) and the filtered TCP path.

Positions in m in the ``base`` frame. A scene entity carries every primitive array the official schema requires
(arrows, cubes, spheres, cylinders, lines, triangles, texts, models), empty where unused.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from smartweldd.adapters.mcap.schemas import stamp
from smartweldd.kinematics import DEFAULT_MODEL, RobotModel
from smartweldd.movelist import MoveList
from smartweldd.pipeline.interpolate import move_paths

#: thesis Fig. 3.6 colours: MoveL blue, MoveJ red, MoveC green
MOVE_COLOURS = {
    "MoveL": {"r": 0.0, "g": 0.25, "b": 1.0, "a": 1.0},
    "MoveJ": {"r": 0.9, "g": 0.0, "b": 0.0, "a": 1.0},
    "MoveC": {"r": 0.0, "g": 0.65, "b": 0.0, "a": 1.0},
}
_GREY = {"r": 0.5, "g": 0.5, "b": 0.5, "a": 1.0}
_IDENTITY = {
    "position": {"x": 0.0, "y": 0.0, "z": 0.0},
    "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
}


def line_strip(points_m: Sequence[Sequence[float]] | np.ndarray, color: Mapping[str, float],
               thickness_px: float) -> dict[str, Any]:
    """A foxglove.LinePrimitive strip (type 0) through ``points_m``, ``thickness_px`` wide on screen."""
    return {"type": 0, "pose": _IDENTITY, "thickness": thickness_px, "scale_invariant": True,
            "points": [{"x": float(p[0]), "y": float(p[1]), "z": float(p[2])} for p in points_m],
            "color": dict(color), "colors": [], "indices": []}


def scene_update(entity_id: str, ns: int, *, lines: list[dict[str, Any]]) -> dict[str, Any]:
    """A foxglove.SceneUpdate with one entity ``entity_id`` in ``base`` that stays until replaced."""
    entity = {"timestamp": stamp(ns), "frame_id": "base", "id": entity_id, "lifetime": {"sec": 0, "nsec": 0},
              "frame_locked": False, "metadata": [], "arrows": [], "cubes": [], "spheres": [], "cylinders": [],
              "lines": lines, "triangles": [], "texts": [], "models": []}
    return {"deletions": [], "entities": [entity]}


def program_scene(movelist: Mapping[str, Any], ns: int, model: RobotModel = DEFAULT_MODEL) -> dict[str, Any]:
    """The program: one line strip per move, coloured by kind, the weld moves drawn thicker."""
    ml = MoveList.from_dict(dict(movelist))
    lines = [line_strip(mp.points_mm / 1000.0, MOVE_COLOURS[mp.kind], 3.0 if mp.role == "weld" else 1.5)
             for mp in move_paths(ml, model, step_mm=2.0)]
    return scene_update("program", ns, lines=lines)


def path_scene(points_mm: Any, ns: int) -> dict[str, Any] | None:
    """The filtered TCP path (grey, at most ~2000 points), or None when ``points_mm`` is not an (N>=2, 3+) array."""
    try:
        arr = np.asarray(points_mm, dtype=float)
    except (TypeError, ValueError):
        return None
    if arr.ndim != 2 or arr.shape[1] < 3 or len(arr) < 2:
        return None
    arr = arr[:: max(1, len(arr) // 2000), :3] / 1000.0
    return scene_update("filtered_path", ns, lines=[line_strip(arr, _GREY, 2.0)])
