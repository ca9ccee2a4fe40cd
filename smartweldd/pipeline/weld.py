"""The weld process in the move list: schedule, arc on/off per move, stitch and weave as generated motion. Pure.

``[weld] process = "none"`` (default) leaves the move list as the thesis's torch mock-up. ``arc`` and
``dry_run`` add:

- a top-level ``weld`` entry: the process, pre-flow, arc-start timeout, crater fill, burnback, post-flow, the
  controller signals, and per segment its weld data (wire feed and voltage or a synergic job, travel speed)
  with its stitch and weave;
- on every move ``arc``: whether the arc burns while the torch moves to that target. Approach, depart and
  corner MoveJ moves are arc off: a MoveJ swings the TCP off the seam, so each segment between corners is
  one weld with its own start (pre-flow, trigger, wait for the arc) and end (crater fill, burnback);
- ``dry_run``: the same moves and flags; the program drives no weld output (the move list says so, the RAPID
  export and the controller honour it).

Stitch and weave are **generated motion**: the weld moves of a segment are resampled along their own path
(lines straight, MoveC on the circle through start, via and end, orientation slerped as the controller
does) and cut at every bead/gap boundary (MoveL on lines, MoveC pieces with their via on the circle) or
replaced by weave MoveLs. ABB's ``weavedata``/``seamdata``/``welddata`` need the Arc option and an ArcWare
power source; a plain GoFa has neither, so the program moves the pattern itself (docs/welding.md).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from smartweldd.config import Config, SegmentWeld, WeaveSettings, WeldConfig
from smartweldd.errors import ProcessingError
from smartweldd.kinematics import RobotModel
from smartweldd.movelist import Move, MoveList, RobTarget
from smartweldd.pipeline.feasibility import simulate
from smartweldd.pipeline.program import with_conf

Array = NDArray[np.float64]

#: resampling step of a move's path (mm): fine enough that chords of arcs deviate < 0.01 mm at r = 8 mm
PATH_STEP_MM = 0.2


@dataclass(frozen=True)
class SegmentSchedule:
    """What one segment is welded with (the [weld] defaults with its override applied)."""

    segment: int
    wire_feed_m_min: float
    voltage_v: float
    job: int | None
    speed_mm_s: float
    stitch_bead_mm: float
    stitch_gap_mm: float
    weave: WeaveSettings

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"segment": self.segment, "speed_mm_s": self.speed_mm_s}
        if self.job is not None:
            d["job"] = self.job
        else:
            d.update({"wire_feed_m_min": self.wire_feed_m_min, "voltage_v": self.voltage_v})
        if self.stitch_bead_mm > 0:
            d["stitch"] = {"bead_mm": self.stitch_bead_mm, "gap_mm": self.stitch_gap_mm}
        if self.weave.pattern != "none" and self.weave.width_mm > 0:
            d["weave"] = self.weave.model_dump()
        return d


def segment_schedule(cfg: WeldConfig, segment: int, speed_mm_s: float) -> SegmentSchedule:
    o: SegmentWeld | None = next((s for s in cfg.segments if s.segment == segment), None)

    def pick(name: str, default: Any) -> Any:
        v = getattr(o, name) if o is not None else None
        return default if v is None else v

    return SegmentSchedule(segment, pick("wire_feed_m_min", cfg.wire_feed_m_min), pick("voltage_v", cfg.voltage_v),
                           pick("job", cfg.job), float(pick("speed_mm_s", speed_mm_s)),
                           pick("stitch_bead_mm", cfg.stitch_bead_mm), pick("stitch_gap_mm", cfg.stitch_gap_mm),
                           pick("weave", cfg.weave))


# ------------------------------------------------------------------------------------------ path sampling
def _slerp(q0: Array, q1: Array, f: Array) -> Array:
    """Quaternions (k, 4) w-first between q0 and q1 (shortest way) at fractions f."""
    q0, q1 = np.asarray(q0, float), np.asarray(q1, float)
    d = float(np.dot(q0, q1))
    if d < 0:
        q1, d = -q1, -d
    if d > 0.9995:
        q = q0[None] + np.asarray(f)[:, None] * (q1 - q0)[None]
    else:
        th = math.acos(d)
        f = np.asarray(f)
        q = (np.sin((1 - f) * th)[:, None] * q0[None] + np.sin(f * th)[:, None] * q1[None]) / math.sin(th)
    return np.asarray(q / np.linalg.norm(q, axis=1, keepdims=True))


def _circle(a: Array, v: Array, b: Array) -> tuple[Array, float, Array, Array, float]:
    """Centre, radius, in-plane unit vectors (e1 towards a, e2) and the signed sweep a -> v -> b."""
    ab, av = b - a, v - a
    n = np.cross(av, ab)
    nn = float(np.dot(n, n))
    if nn < 1e-12:
        raise ProcessingError("a MoveC's start, via and end are collinear")
    c = a + (np.dot(av, av) * np.cross(ab, n) + np.dot(ab, ab) * np.cross(n, av)) / (2 * nn)
    r = float(np.linalg.norm(a - c))
    e1 = (a - c) / r
    e2 = np.cross(n / math.sqrt(nn), e1)

    def ang(p: Array) -> float:
        return math.atan2(float(np.dot(p - c, e2)), float(np.dot(p - c, e1))) % (2 * math.pi)

    # e2 is chosen so the via lies on the way from a to b in the positive sense
    return c, r, e1, e2, ang(b)


def move_path(start: RobTarget, m: Move, n: int) -> tuple[Array, Array]:
    """n points (n, 3) and quaternions (n, 4) evenly along move ``m`` from ``start`` (MoveL or MoveC)."""
    f = np.linspace(0.0, 1.0, n)
    a, b = np.asarray(start.pos_mm, float), np.asarray(m.target.pos_mm, float)
    q = _slerp(np.asarray(start.quat_wxyz), np.asarray(m.target.quat_wxyz), f)
    if m.kind == "MoveC" and m.via is not None:
        c, r, e1, e2, sweep = _circle(a, np.asarray(m.via.pos_mm, float), b)
        ang = f * sweep
        p = c[None] + r * (np.cos(ang)[:, None] * e1[None] + np.sin(ang)[:, None] * e2[None])
        return p, q
    return a[None] + f[:, None] * (b - a)[None], q


def move_length_mm(start: RobTarget, m: Move) -> float:
    if m.kind == "MoveC" and m.via is not None:
        a, b = np.asarray(start.pos_mm, float), np.asarray(m.target.pos_mm, float)
        _c, r, _e1, _e2, sweep = _circle(a, np.asarray(m.via.pos_mm, float), b)
        return r * sweep
    return float(np.linalg.norm(np.subtract(m.target.pos_mm, start.pos_mm)))


@dataclass(frozen=True)
class _Run:
    """A segment's weld moves resampled: arc length s (K,) mm, points (K, 3) mm, quaternions (K, 4) w-first."""

    s: Array
    p: Array
    q: Array

    def at(self, s: Array) -> tuple[Array, Array, Array]:
        """Points, quaternions (linear between 0.2 mm samples, normalised) and unit tangents at s."""
        s = np.clip(np.asarray(s, float), 0.0, float(self.s[-1]))
        p = np.stack([np.interp(s, self.s, self.p[:, k]) for k in range(3)], axis=1)
        q = np.stack([np.interp(s, self.s, self.q[:, k]) for k in range(4)], axis=1)
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        d = np.gradient(self.p, self.s, axis=0)
        t = np.stack([np.interp(s, self.s, d[:, k]) for k in range(3)], axis=1)
        t /= np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-12)
        return p, q, t


def _run(start: RobTarget, moves: Sequence[Move]) -> _Run:
    ss: list[Array] = []
    ps: list[Array] = []
    qs: list[Array] = []
    s0 = 0.0
    prev = start
    for m in moves:
        L = move_length_mm(prev, m)
        n = max(2, math.ceil(L / PATH_STEP_MM) + 1)
        p, q = move_path(prev, m, n)
        # keep quaternion signs continuous for the linear interpolation in _Run.at
        if qs and float(np.dot(qs[-1][-1], q[0])) < 0:
            q = -q
        first = 0 if not ss else 1  # a move's first sample is the previous move's last
        ss.append(s0 + np.linspace(0.0, L, n)[first:])
        ps.append(p[first:])
        qs.append(q[first:])
        s0 += L
        prev = m.target
    return _Run(np.concatenate(ss), np.concatenate(ps), np.concatenate(qs))


# ------------------------------------------------------------------------------------------ patterns
def weave_offsets(w: WeaveSettings, speed_mm_s: float, length_mm: float) -> tuple[Array, Array, Array]:
    """The weave as (s along the seam mm, lateral mm (+ = left of travel), height mm) at its corner points.

    One cycle lasts ``1 / frequency_hz`` plus the dwells and advances ``speed_mm_s`` times that; dwells are
    times at an edge or the centre while the seam progress continues (a short move parallel to the seam).
    zigzag: centre, left, right, ..., back to centre at the end; v: the same with the edges raised by half the
    width (a V across the joint); triangular: forward to the left edge, straight across to the right edge,
    forward back to the centre.
    """
    v = speed_mm_s
    half = w.width_mm / 2.0
    period = 1.0 / w.frequency_hz
    pts: list[tuple[float, float, float]] = [(0.0, 0.0, 0.0)]
    s = 0.0

    def add(ds: float, y: float, z: float) -> None:
        nonlocal s
        s += ds
        pts.append((s, y, z))

    lift = half if w.pattern == "v" else 0.0
    while True:
        if w.pattern == "triangular":
            legs = [(period / 2, half, 0.0, w.dwell_left_s), (0.0, -half, 0.0, w.dwell_right_s),
                    (period / 2, 0.0, 0.0, w.dwell_centre_s)]
            advance = [v * t for t, *_ in legs]
        else:
            legs = [(period / 4, half, lift, w.dwell_left_s), (period / 4, 0.0, 0.0, w.dwell_centre_s),
                    (period / 4, -half, lift, w.dwell_right_s), (period / 4, 0.0, 0.0, w.dwell_centre_s)]
            advance = [v * t for t, *_ in legs]
        cycle = sum(advance) + v * sum(d for *_, d in legs)
        if s + cycle > length_mm + 1e-9:
            break
        for (_t, y, z, dwell), ds in zip(legs, advance, strict=True):
            if ds > 0 or y != pts[-1][1]:
                add(ds, y, z)
            if dwell > 0:
                add(v * dwell, y, z)
    if s < length_mm - 1e-9:
        add(length_mm - s, 0.0, 0.0)
    a = np.asarray(pts)
    return a[:, 0], a[:, 1], a[:, 2]


def _rt(p: Array, q: Array, conf: tuple[int, int, int, int]) -> RobTarget:
    return RobTarget((float(p[0]), float(p[1]), float(p[2])), (float(q[0]), float(q[1]), float(q[2]), float(q[3])),
                     conf)


def _stitch_cuts(length: float, bead: float, gap: float) -> list[tuple[float, float, bool]]:
    """(s0, s1, arc on) intervals covering [0, length]: beads and gaps from the segment start."""
    if bead <= 0:
        return [(0.0, length, True)]
    out = []
    s = 0.0
    on = True
    while s < length - 1e-9:
        e = min(length, s + (bead if on else gap))
        out.append((s, e, on))
        s, on = e, not on
    return out


def _expand_run(start: RobTarget, moves: list[Move], sched: SegmentSchedule, list_speed_mm_s: float) -> list[Move]:
    """The weld moves of one segment as stitch beads/gaps and weave motion; arc flag and speed on each."""
    run = _run(start, moves)
    L = float(run.s[-1])
    proto = moves[-1]
    conf = proto.target.conf
    base = {k: v for k, v in proto.extras.items() if k not in ("speed_mm_s", "arc")}
    weave = sched.weave if (sched.weave.pattern != "none" and sched.weave.width_mm > 0) else None
    out: list[Move] = []
    for s0, s1, on in _stitch_cuts(L, sched.stitch_bead_mm, sched.stitch_gap_mm):
        if on and weave is not None:
            ws, wy, wz = weave_offsets(weave, sched.speed_mm_s, s1 - s0)
            p, q, t = run.at(s0 + ws)
            up = np.array([0.0, 0.0, 1.0])
            left = np.cross(up[None], t)
            left /= np.maximum(np.linalg.norm(left, axis=1, keepdims=True), 1e-12)
            pts = p + wy[:, None] * left + wz[:, None] * up[None]
            for k in range(1, len(ws)):
                dt = (ws[k] - ws[k - 1]) / sched.speed_mm_s
                chord = float(np.linalg.norm(pts[k] - pts[k - 1]))
                # a straight crossing (no seam progress) takes the time of a quarter period
                dt = dt if dt > 1e-9 else 0.25 / weave.frequency_hz
                v = round(max(chord / dt, 0.5), 1)  # 0.1 mm/s: a handful of speeddata, not one per move
                out.append(Move("MoveL", "weld", proto.workpiece, _rt(pts[k], q[k], conf), None,
                                {**base, "arc": True, "weave": True, "speed_mm_s": v}))
            continue
        extras = {**base, "arc": bool(on)}
        if sched.speed_mm_s != list_speed_mm_s:
            extras["speed_mm_s"] = sched.speed_mm_s
        # cut the original moves at s0 and s1, keeping lines as MoveL and arcs as MoveC pieces
        acc = 0.0
        prev = start
        for m in moves:
            Lm = move_length_mm(prev, m)
            a, b = max(s0, acc), min(s1, acc + Lm)
            if b > a + 1e-6:
                pe, qe, _ = run.at(np.array([b]))
                if m.kind == "MoveC":
                    pm, qm, _ = run.at(np.array([(a + b) / 2]))
                    via = _rt(pm[0], qm[0], m.via.conf if m.via is not None else conf)
                    out.append(Move("MoveC", "weld", m.workpiece, _rt(pe[0], qe[0], m.target.conf), via, extras))
                else:
                    out.append(Move("MoveL", "weld", m.workpiece, _rt(pe[0], qe[0], m.target.conf), None, extras))
            acc += Lm
            prev = m.target
    return out


def weld_program(ml: MoveList, cfg: WeldConfig) -> MoveList:
    """The move list with the weld process of ``cfg`` (unchanged for ``process = "none"``)."""
    if cfg.process == "none":
        return ml
    moves = list(ml.moves)
    out: list[Move] = []
    segs_seen: dict[int, SegmentSchedule] = {}
    i = 0
    while i < len(moves):
        m = moves[i]
        seg = m.extras.get("segment")
        if m.role != "weld" or m.kind == "MoveJ" or seg is None or not out:
            out.append(replace(m, extras={**m.extras, "arc": False}))
            i += 1
            continue
        j = i
        while (j < len(moves) and moves[j].role == "weld" and moves[j].kind != "MoveJ"
               and moves[j].extras.get("segment") == seg and moves[j].workpiece == m.workpiece):
            j += 1
        sched = segs_seen.setdefault(int(seg), segment_schedule(cfg, int(seg), float(ml.speed_mm_s)))
        plain = (sched.stitch_bead_mm <= 0 and (sched.weave.pattern == "none" or sched.weave.width_mm <= 0))
        if plain:
            for m2 in moves[i:j]:
                e = {**m2.extras, "arc": True}
                if sched.speed_mm_s != float(ml.speed_mm_s):
                    e["speed_mm_s"] = sched.speed_mm_s
                out.append(replace(m2, extras=e))
        else:
            out.extend(_expand_run(out[-1].target, moves[i:j], sched, float(ml.speed_mm_s)))
        i = j
    weld = {"process": cfg.process, "preflow_s": cfg.preflow_s, "arc_start_timeout_s": cfg.arc_start_timeout_s,
            "crater_fill_s": cfg.crater_fill_s, "burnback_s": cfg.burnback_s, "postflow_s": cfg.postflow_s,
            "signals": {"do_torch": cfg.do_torch, "do_gas": cfg.do_gas, "go_job": cfg.go_job,
                        "ao_wire_feed": cfg.ao_wire_feed, "ao_voltage": cfg.ao_voltage, "di_arc_ok": cfg.di_arc_ok},
            "segments": [segs_seen[k].to_dict() for k in sorted(segs_seen)]}
    return replace(ml, moves=tuple(out), extras={**ml.extras, "weld": weld})


def with_walked_conf(ml: MoveList, cfg: Config, model: RobotModel) -> MoveList:
    """The move list with every target's confdata from a walk of the whole program (like program.with_conf).

    The generated stitch and weave points first carry their segment's conf; a wrist quadrant can change
    inside a segment, so they take the conf the walk reaches, as every other target does. MoveJ targets keep
    theirs (the walk honours them, which is how the planned J6 branch is kept).
    """
    sim = simulate(ml.moves, ml.home_joints_deg, model, step_mm=cfg.pipeline.feas_step_mm,
                   step_deg=cfg.pipeline.feas_step_deg)
    moves = with_conf(ml.moves, sim, model)
    fixed = [m if m.kind != "MoveJ" else old for m, old in zip(moves, ml.moves, strict=True)]
    return replace(ml, moves=tuple(fixed))
