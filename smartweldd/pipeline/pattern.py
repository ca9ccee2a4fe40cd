"""Workpiece patterns: where the copies of the demonstrated workpiece lie on the table (thesis Ch. 4.1). Pure.

Frame convention (``../shared/bench-public/README.md``): every pose is relative to W1, whose origin is the
first TCP point of the demonstration and whose axes are parallel to the robot base. Workpiece k is placed by
rotating by ``rz_deg`` about z (counter-clockwise positive) around the W1 origin, then translating by
(x_mm, y_mm). This is the thesis's H_W1^R * H_Wk^W1 construction: a base-frame point p of the
demonstration maps to ``o + Rz(rz) (p - o) + (x, y, 0)`` with o the W1 origin, and an orientation R to
``Rz(rz) R`` (the torch heading turns by rz).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from smartweldd.errors import PatternError
from smartweldd.kinematics import matrix_from_quat, quat_from_matrix, rot_z
from smartweldd.movelist import Move, RobTarget
from smartweldd.pipeline.seam import Seam, Segment, Vec3

Array = NDArray[np.float64]


@dataclass(frozen=True)
class WorkpiecePose:
    """Pose of one workpiece relative to W1: translation (mm) and rotation about z (deg, ccw positive)."""

    x_mm: float = 0.0
    y_mm: float = 0.0
    rz_deg: float = 0.0

    def transform_points(self, p_mm: Array, origin_mm: Vec3 | Array) -> Array:
        """Base-frame points (..., 3) of the demonstrated workpiece -> the same points on this workpiece."""
        o = np.asarray(origin_mm, dtype=float)
        R = rot_z(math.radians(self.rz_deg))
        p = np.asarray(p_mm, dtype=float)
        return o + (p - o) @ R.T + np.array([self.x_mm, self.y_mm, 0.0])

    def transform_robtarget(self, t: RobTarget, origin_mm: Vec3 | Array) -> RobTarget:
        """Position about the W1 origin, orientation premultiplied by Rz(rz); conf kept (recomputed later)."""
        pos = self.transform_points(np.asarray(t.pos_mm), origin_mm)
        R = rot_z(math.radians(self.rz_deg)) @ matrix_from_quat(np.asarray(t.quat_wxyz))
        q = quat_from_matrix(R)
        return RobTarget((float(pos[0]), float(pos[1]), float(pos[2])),
                         (float(q[0]), float(q[1]), float(q[2]), float(q[3])), t.conf)

    def transform_move(self, m: Move, origin_mm: Vec3 | Array) -> Move:
        """Every robtarget of a move, the MoveC via point included."""
        via = None if m.via is None else self.transform_robtarget(m.via, origin_mm)
        return replace(m, target=self.transform_robtarget(m.target, origin_mm), via=via)

    def transform_seam(self, seam: Seam) -> Seam:
        """The whole seam on this workpiece: points about the W1 origin ``seam.origin_mm``, headings + rz."""
        o = seam.origin_mm
        rz = math.radians(self.rz_deg)

        def pt(p: Vec3) -> Vec3:
            q = self.transform_points(np.asarray(p, dtype=float), o)
            return (float(q[0]), float(q[1]), float(q[2]))

        segs = tuple(replace(s, start_mm=pt(s.start_mm), end_mm=pt(s.end_mm),
                             center_mm=None if s.center_mm is None else pt(s.center_mm),
                             heading_start_rad=s.heading_start_rad + rz,
                             heading_end_rad=s.heading_end_rad + rz)
                     for s in seam.segments)
        return replace(seam, segments=segs, origin_mm=pt(o))


IDENTITY = WorkpiecePose()


@dataclass(frozen=True)
class Pattern:
    """The workpieces in welding order; the first is the demonstrated one (normally the identity)."""

    workpieces: tuple[WorkpiecePose, ...] = (IDENTITY,)

    def __post_init__(self) -> None:
        if not self.workpieces:
            raise PatternError("a pattern needs at least one workpiece", key="workpieces")

    @staticmethod
    def single() -> Pattern:
        return Pattern((IDENTITY,))

    @staticmethod
    def from_dict(d: Any, *, source: str | None = None) -> Pattern:
        """Validate ``{"workpieces": [{"x_mm", "y_mm", "rz_deg"}, ...]}``; PatternError names the entry."""
        if not isinstance(d, dict):
            raise PatternError("a pattern must be a JSON object", path=source)
        unknown = sorted(set(d) - {"workpieces"})
        if unknown:
            raise PatternError("unknown key", path=source, key=unknown[0])
        raw = d.get("workpieces")
        if not isinstance(raw, list) or not raw:
            raise PatternError("workpieces must be a non-empty list", path=source, key="workpieces")
        out = []
        for i, w in enumerate(raw):
            where = f"workpieces[{i}]"
            if not isinstance(w, dict):
                raise PatternError(f"{where} must be an object", path=source, key=where)
            extra = sorted(set(w) - {"x_mm", "y_mm", "rz_deg"})
            if extra:
                raise PatternError(f"{where}: unknown key", path=source, key=f"{where}.{extra[0]}")
            vals = []
            for k in ("x_mm", "y_mm", "rz_deg"):
                v = w.get(k, 0.0)
                if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                    raise PatternError(f"{where}: {k} must be a finite number, got {v!r}", path=source,
                                       key=f"{where}.{k}")
                vals.append(float(v))
            out.append(WorkpiecePose(*vals))
        return Pattern(tuple(out))

    def to_dict(self) -> dict[str, Any]:
        return {"workpieces": [{"x_mm": w.x_mm, "y_mm": w.y_mm, "rz_deg": w.rz_deg} for w in self.workpieces]}


def first_off_table(pattern: Pattern, seam_mm: Array, origin_mm: Vec3 | Array, x_mm: tuple[float, float],
                    y_mm: tuple[float, float]) -> tuple[int, str, str] | None:
    """The first workpiece whose copy of the demonstrated points ``seam_mm`` (N, 3) leaves the table (the
    workspace box's x/y extent, mm): ``(index, field, reason)`` with ``field`` like ``workpieces.1.y_mm``; None
    when every copy stays on it. The final word stays with the feasibility check of the whole program."""
    for i, w in enumerate(pattern.workpieces):
        p = w.transform_points(np.asarray(seam_mm, dtype=float), origin_mm)
        for axis, key, (lo, hi) in ((0, "x_mm", x_mm), (1, "y_mm", y_mm)):
            vals = p[:, axis]
            if vals.min() < lo or vals.max() > hi:
                worst = float(vals.min() if vals.min() < lo else vals.max())
                return i, f"workpieces.{i}.{key}", (
                    f"workpiece {i + 1} (x {w.x_mm:g} mm, y {w.y_mm:g} mm, rz {w.rz_deg:g} deg) puts the seam "
                    f"off the table: {key[0]} reaches {worst:.0f} mm, the table is {lo:g}..{hi:g} mm")
    return None


def rotate_seam_start(seam: Seam, start_segment: int) -> Seam:
    """A closed seam started at the junction before segment ``start_segment`` (same path, same direction)."""
    if start_segment == 0:
        return seam
    if not seam.closed:
        raise ValueError("only a closed seam can start elsewhere")
    n = len(seam.segments)
    k = start_segment % n
    merged = _merge_split_start(seam)
    if merged is not None:
        # the demonstration started inside a straight side: moving the start elsewhere joins its two halves
        # again (one MoveL per side); old segment n-1 begins the joined side, which is now segment 0
        seam, k, n = merged, (0 if k == n - 1 else k), n - 1
        if k == 0:
            return seam
    # keep the headings continuous: the segments moved behind the old end lie one full turn further round
    # (the tangent of a simple closed curve winds by exactly +-2 pi; the closing junction's turn is not part
    # of the segment headings, hence the rounding)
    turn = 2 * math.pi * round((seam.segments[-1].heading_end_rad - seam.segments[0].heading_start_rad)
                               / (2 * math.pi))
    shifted = tuple(replace(s, heading_start_rad=s.heading_start_rad + turn,
                            heading_end_rad=s.heading_end_rad + turn) for s in seam.segments[:k])
    segs = seam.segments[k:] + shifted
    corners = seam.corner_after[k:] + seam.corner_after[:k]
    return replace(seam, segments=segs, corner_after=corners, origin_mm=seam.origin_mm)


def _merge_split_start(seam: Seam) -> Seam | None:
    """The closed seam with its last and first segments joined when they are two collinear halves of one
    line meeting smoothly at the start (the operator began inside a side); None otherwise."""
    if len(seam.segments) < 3 or seam.corner_after[-1]:
        return None
    a, b = seam.segments[-1], seam.segments[0]
    if a.kind != "line" or b.kind != "line":
        return None
    da = np.subtract(a.end_mm, a.start_mm)[:2]
    db = np.subtract(b.end_mm, b.start_mm)[:2]
    cos = float(np.dot(da, db) / max(np.linalg.norm(da) * np.linalg.norm(db), 1e-12))
    if cos < math.cos(math.radians(2.0)) or np.linalg.norm(np.subtract(a.end_mm, b.start_mm)) > 0.5:
        return None
    la, lb = a.length_mm, b.length_mm
    joined = Segment("line", a.start_mm, b.end_mm, b.heading_start_rad, b.heading_end_rad,
                     source=a.source + b.source,
                     work_rad=(la * a.work_rad + lb * b.work_rad) / max(la + lb, 1e-9),
                     push_rad=(la * a.push_rad + lb * b.push_rad) / max(la + lb, 1e-9))
    return replace(seam, segments=(joined, *seam.segments[1:-1]), corner_after=seam.corner_after[:-1])


def reverse_seam(seam: Seam) -> Seam:
    """The same path welded backwards (thesis 4.2): segments reversed, start/end swapped, sweeps negated.

    Every point of the path keeps its torch heading (the torch stands the same way over the workpiece, only
    the travel runs the other way), so the headings are the forward ones read backwards. The corner flags
    follow their junctions: a corner MoveJ stays at the same corner.
    """
    segs = tuple(
        Segment(kind=s.kind, start_mm=s.end_mm, end_mm=s.start_mm, heading_start_rad=s.heading_end_rad,
                heading_end_rad=s.heading_start_rad, center_mm=s.center_mm, radius_mm=s.radius_mm,
                sweep_rad=None if s.sweep_rad is None else -s.sweep_rad, source=s.source,
                # the torch leans to the same side of the joint (the normal flips with the travel), and a
                # push stays a push: the travel angle is a property of the process, not of the direction
                work_rad=-s.work_rad, push_rad=s.push_rad)
        for s in reversed(seam.segments))
    n = len(seam.segments)
    if seam.closed:
        # forward junction j lies after segment j; reversed junction i lies after reversed segment i, i.e.
        # between forward segments n-1-i and n-2-i: forward junction n-2-i (mod n)
        corners = tuple(seam.corner_after[(n - 2 - i) % n] for i in range(n))
    else:
        corners = tuple(reversed(seam.corner_after))
    direction = {"cw": "ccw", "ccw": "cw", None: None}[seam.direction]
    return replace(seam, segments=segs, corner_after=corners, direction=direction)  # type: ignore[arg-type]


def turn_torch(seam: Seam, turn_rad: float) -> Seam:
    """A constant turn of the torch about its own axis (e.g. pi), for copies whose J6 would leave range."""
    if turn_rad == 0.0:
        return seam
    segs = tuple(replace(s, heading_start_rad=s.heading_start_rad + turn_rad,
                         heading_end_rad=s.heading_end_rad + turn_rad) for s in seam.segments)
    return replace(seam, segments=segs, heading_rel_rad=seam.heading_rel_rad + turn_rad)
