"""The program as the page draws it: a top view of every move, the workpieces, the speed and the J6 margin.

Built once per move list, off the event loop (the J6 margin comes from the feasibility simulation of the
whole program, about a second for three workpieces), and sent to every page as plain JSON. Pure: a move list
and the config in, a dict out. Lengths mm in the robot base frame; the page maps base x to "up" and base y to
"left", the view from above with the robot behind the table.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from smartweldd.config import Config
from smartweldd.movelist import MoveList
from smartweldd.pipeline.feasibility import check_program
from smartweldd.pipeline.interpolate import move_paths

#: points per drawn move at most (a MoveC is sampled every mm; the page needs far fewer)
MAX_POINTS_PER_MOVE = 48


def _xy(points: Any) -> list[list[float]]:
    p = np.asarray(points, dtype=float)
    if len(p) > MAX_POINTS_PER_MOVE:
        keep = np.unique(np.linspace(0, len(p) - 1, MAX_POINTS_PER_MOVE).round().astype(int))
        p = p[keep]
    return [[round(float(x), 2), round(float(y), 2)] for x, y in p[:, :2]]


def table_view(cfg: Config) -> dict[str, Any]:
    """The table the page draws under everything: the workspace box's footprint (mm)."""
    return {"x_mm": list(cfg.workspace.x_mm), "y_mm": list(cfg.workspace.y_mm)}


def review_entries(ml: MoveList) -> list[dict[str, Any]]:
    """The move list's review entries (field ``review``, on the list or on a move), each as
    ``{"move": index or None, "text": ...}``; an empty list when the list has none."""
    out: list[dict[str, Any]] = []

    def add(move: int | None, entry: Any) -> None:
        items = entry if isinstance(entry, list) else [entry]
        for e in items:
            if isinstance(e, dict):
                idx = e.get("move", e.get("move_index", move))
                text = e.get("text") or e.get("message") or e.get("reason") or ", ".join(
                    f"{k} {v}" for k, v in e.items() if k not in ("move", "move_index"))
                out.append({"move": idx if isinstance(idx, int) else move, "text": str(text)})
            elif e is not None:
                out.append({"move": move, "text": str(e)})

    if "review" in ml.extras:
        add(None, ml.extras["review"])
    for i, mv in enumerate(ml.moves):
        if "review" in mv.extras:
            add(i, mv.extras["review"])
    return out


def workpiece_marks(ml: MoveList, paths: list[Any]) -> list[dict[str, Any]]:
    """Per workpiece: where its number goes (the start of its first weld move) and the welding direction
    (a unit vector along the first weld move, in the table plane)."""
    marks = []
    for wp in ml.workpieces:
        welds = [p for p in paths if p.workpiece == wp and p.role == "weld" and len(p.points_mm) >= 2]
        if not welds:
            continue
        pts = np.asarray(welds[0].points_mm, dtype=float)[:, :2]
        start = pts[0]
        # the direction over the first few mm (a MoveC's chord would point across its arc)
        far = next((q for q in pts[1:] if np.hypot(*(q - start)) >= 5.0), pts[-1])
        d = far - start
        n = float(np.hypot(*d)) or 1.0
        marks.append({"workpiece": wp, "at_mm": [round(float(start[0]), 2), round(float(start[1]), 2)],
                      "dir": [round(float(d[0]) / n, 4), round(float(d[1]) / n, 4)]})
    return marks


def program_view(ml: MoveList, cfg: Config, demo_id: str | None) -> dict[str, Any]:
    """Everything the program panel shows, as JSON-ready values."""
    model = cfg.robot.model()
    paths = move_paths(ml, model, step_mm=2.0)
    report = check_program(ml, cfg, model)
    lo, hi = model.limits_deg[5]
    j6_lo, j6_hi = report.j6_range_deg
    by_wp = {str(wp): round(float(min(a - lo, hi - b)), 1) for wp, (a, b) in report.j6_range_by_workpiece.items()}
    margin = float(min(j6_lo - lo, hi - j6_hi))
    weld = ml.extras.get("weld")
    process = weld.get("process") if isinstance(weld, dict) else None
    welding = process in ("arc", "dry_run")
    # with a weld process: whether the arc burns on each move (a stitch gap is a weld move with it off) and
    # which moves are generated weave points, so the page draws beads, gaps, arc starts and the weave
    moves = [{"index": p.index, "kind": p.kind, "role": p.role, "workpiece": p.workpiece,
              "points_mm": _xy(p.points_mm),
              **({"arc": bool(ml.moves[p.index].extras.get("arc", False)),
                  "weave": bool(ml.moves[p.index].extras.get("weave"))} if welding else {})} for p in paths]
    weld_mm = sum(float(np.sum(np.linalg.norm(np.diff(np.asarray(p.points_mm), axis=0), axis=1)))
                  for p in paths if p.role == "weld")
    return {
        "demo_id": demo_id,
        "speed_mm_s": round(ml.speed_mm_s, 2),
        "direction": ml.direction,
        "workpieces": len(ml.workpieces),
        "moves": moves,
        "kinds": {k: sum(1 for m in ml.moves if m.kind == k) for k in ("MoveL", "MoveC", "MoveJ")},
        "marks": workpiece_marks(ml, paths),
        "j6": {"margin_deg": round(margin, 1) if math.isfinite(margin) else None,
               "range_deg": [round(float(j6_lo), 1), round(float(j6_hi), 1)],
               "limits_deg": [float(lo), float(hi)], "margin_by_workpiece_deg": by_wp},
        "feasible": report.ok,
        "problems": [str(p) for p in report.problems],
        "review": review_entries(ml),
        "weld_length_mm": round(weld_mm, 1),
        "weld_time_s": round(weld_mm / ml.speed_mm_s, 1),
        "weld_process": process if welding else "none",
        "weld": _weld_summary(weld) if welding and isinstance(weld, dict) else None,
    }


def _weld_summary(weld: dict[str, Any]) -> dict[str, Any]:
    """The schedule line of the program panel, and which segments stitch or weave."""
    raw = weld.get("segments")
    segs: list[Any] = raw if isinstance(raw, list) else []
    return {"preflow_s": weld.get("preflow_s"), "crater_fill_s": weld.get("crater_fill_s"),
            "stitch_segments": [d.get("segment") for d in segs if isinstance(d, dict) and "stitch" in d],
            "weave_segments": [d.get("segment") for d in segs if isinstance(d, dict) and "weave" in d]}
