"""The extraction pipeline: one validated recording in, one :class:`~smartweldd.pipeline.seam.Seam` out.

FK -> filtering -> dwell detection -> segmentation -> fitting -> junctions/corners -> orientation -> speed.
Pure: no I/O, no logging; the processing diagnostics go into ``Seam.diagnostics`` as plain arrays for the
daemon's MCAP log and the plot tool.

Where the thesis failed and what is done instead (issue 2, 3.):
- corners: thesis Algorithm 3.2 took a cluster of close samples and used one *sample* as the MoveJ target.
  Here a corner is a dwell with re-orientation or a tangent turn >= ``corner_min_deg`` between fitted
  primitives, and it is placed where those primitives intersect;
- closure: for a closed seam the last segment ends exactly at the first one's start (the junction is computed
  like any other), and a start point in the middle of a primitive fits one primitive to both of its halves;
- arcs: Taubin + LM, the sweep taken from the side the data went (not the thesis's s < t test, eq. 3.22);
- speed: over moving samples only (thesis 3.2.7 averaged all samples).

``Seam.origin_mm`` is the first TCP sample (in the table plane, at the seam height): the operator puts the
torch on the first weld point before pressing record, so it is the W1 origin of the pattern (bench-public
README) to within ~0.1 mm. Copies rotate about it, so an origin taken from the fitted geometry instead would
move a 180 deg copy by twice its error.
"""

# ruff: noqa: B023 - extract_seam's junction helper is a closure over the state of the refinement iteration
# that defines it and is only called within that iteration

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from smartweldd.config import PipelineConfig
from smartweldd.errors import ProcessingError
from smartweldd.kinematics import RobotModel
from smartweldd.pipeline import filtering as flt
from smartweldd.pipeline.fitting import (
    Circle2,
    Line2,
    Primitive,
    Tangency,
    fit_primitive,
    junction_point,
    refine_jointly,
    turn_angle_rad,
)
from smartweldd.pipeline.orientation import heading_rel_rad, segment_headings
from smartweldd.pipeline.recording import Recording
from smartweldd.pipeline.seam import Seam, Segment
from smartweldd.pipeline.segmentation import (
    L_CORR_MM,
    STEP_MM,
    SegParams,
    _Moments,
    resample_by_arclength,
    segment_points,
)
from smartweldd.pipeline.speed import seam_height_mm, shoelace_area_mm2, travel_speed_mm_s

Array = NDArray[np.float64]

#: stretches of movement shorter than this between two dwells are ignored (a nudge, not a seam piece)
MIN_STRETCH_MM = 3.0
#: points this close to a junction are left out of the fits: the filter and the operator round junctions
TRIM_MM = 0.5
#: an intersection farther than this from the data junction is not where the operator turned
MAX_JUNCTION_SHIFT_MM = 6.0
TANGENT_MAX_SHIFT_MM = 40.0
LINE_JUNCTION_SHIFT_MM = 15.0
SLIVER_MM = 5.0
SHORT_LINE_MM = 15.0
#: a zigzag of lines is one line if that line fits within this many times the measured wander
ZIGZAG_MAX_RMS = 1.25
#: the measured wander is never taken as smaller than this (tremor alone is ~0.02 mm)
SIGMA_FLOOR_MM = 0.05
#: a piece keeps at least this many resampled points when its break points move
MIN_PIECE_PTS = 8
#: evidence (noise units) above which a junction touching an arc is a kink rather than a tangency
TANGENCY_MAX_COST = 8.0
#: a junction touching an arc whose turn, as the torch heading measures it, is below this is tangent
HEADING_SMOOTH_DEG = 5.0
#: an arc bending less than this over its length, or this large, is a line
MIN_ARC_SWEEP_DEG = 15.0
MAX_ARC_RADIUS_MM = 2000.0
GENTLE_ARC_DEG = 30.0
#: weights (as a number of path points) of the anchors in the joint fit: the first TCP sample, which the
#: operator places on the first weld point before pressing record (bench-public README; 0.02-0.12 mm there),
#: and the mean TCP of a corner dwell, where the operator holds the torch on the corner
START_ANCHOR_WEIGHT = 100.0
DWELL_ANCHOR_WEIGHT = 60.0
PASS1_PENALTY_BOOST = 3.0
#: a corner without a dwell is anchored at the mean of the samples within this radius of it that move slower
#: than this many times the dwell speed, if they span at least this long (a brief stop)
SLOW_CORNER_RADIUS_MM = 3.0
SLOW_CORNER_SPEED_FACTOR = 2.0
SLOW_CORNER_MIN_S = 0.3
#: the heading wobble is never taken as smaller than this (rad; experts wobble by 2-3 deg)
WOBBLE_FLOOR_RAD = float(np.radians(1.5))
#: a kink hidden in an "arc": the torch heading must fit a step this much better than a ramp (SSE ratio) ...
KINK_HEADING_RATIO = 0.35
#: ... the heading blend the operator makes while passing a kink (mm either side), left out of that test
KINK_BLEND_MM = 3.0
#: ... and each of the two lines must be at least this long
KINK_SIDE_MM = 5.0


@dataclass
class _Piece:
    """A primitive being built: its kind, the resampled points it owns (chunks), and its fit."""

    kind: str
    chunks: list[tuple[int, int, int]]  # (stretch, i0, i1 inclusive)
    prim: Primitive | None = None
    rms: float = 0.0
    extra: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class _Geo:
    prim: Primitive
    p0: Array
    p1: Array
    sweep: float
    tan0: float  # travel direction at the start (rad, any branch)


@dataclass
class _Stretch:
    P: Array          # resampled xy (M, 2)
    idx: Array        # fractional sample index per resampled point (M,)
    sample_range: tuple[int, int]


def _points(pc: _Piece, st: list[_Stretch], trim: bool) -> Array:
    out = []
    ntrim = round(TRIM_MM / STEP_MM) if trim else 0
    for s, i0, i1 in pc.chunks:
        a, b = i0, i1
        if b - a > 6 * ntrim:
            a, b = a + ntrim, b - ntrim
        out.append(st[s].P[a:b + 1])
    return np.vstack(out)


def _sample_indices(pc: _Piece, st: list[_Stretch]) -> Array:
    return np.concatenate([st[s].idx[i0:i1 + 1] for s, i0, i1 in pc.chunks])


def _fit(pc: _Piece, st: list[_Stretch]) -> None:
    P = _points(pc, st, trim=True)
    prim = fit_primitive(pc.kind, P)
    if isinstance(prim, Circle2):
        # the DP judged arcs by Kasa's radius; the unbiased one may show a barely bent line: call it a line
        length = float(np.sum(np.hypot(*np.diff(P, axis=0).T)))
        if not (np.isfinite(prim.radius) and prim.radius > 0) or \
                np.degrees(length / prim.radius) < MIN_ARC_SWEEP_DEG or prim.radius > MAX_ARC_RADIUS_MM:
            pc.kind, prim = "line", fit_primitive("line", P)
    pc.prim = prim
    pc.rms = float(np.sqrt(np.mean(prim.distance(P) ** 2)))


def _same_primitive(a: _Piece, b: _Piece, st: list[_Stretch], merge_deg: float, at: Array) -> _Piece | None:
    """The merged piece if a and b are one primitive (same kind, tangent, centre; fit not worse)."""
    if a.kind != b.kind or a.prim is None or b.prim is None:
        return None
    turn = abs(np.degrees(turn_angle_rad(a.prim, b.prim, at)))
    if turn > merge_deg:
        return None
    if isinstance(a.prim, Circle2) and isinstance(b.prim, Circle2):
        r = max(a.prim.radius, b.prim.radius)
        if a.prim.ccw != b.prim.ccw or np.hypot(*(a.prim.center - b.prim.center)) > 0.15 * r or \
                abs(a.prim.radius - b.prim.radius) > 0.15 * r:
            return None
    m = _Piece(a.kind, _join_chunks(a.chunks + b.chunks))
    _fit(m, st)
    # two lines within 3/4 of merge_deg are one line whatever the fit says (wander bows a line by that
    # much); up to merge_deg (a real kink turns >= 8 deg) they must fit about as well as one; arcs always
    if m.kind == "arc" and m.rms > 1.25 * max(a.rms, b.rms) + 0.05:
        return None
    if m.kind == "line" and turn > 0.75 * merge_deg and m.rms > 1.6 * max(a.rms, b.rms) + 0.1:
        return None
    return m


def _noise_estimate(pieces: list[_Piece]) -> float:
    """Length-weighted median of the pieces' fit RMS: the operator's wander, robust to unfit features."""
    rms = np.array([pc.rms for pc in pieces])
    w = np.array([sum(i1 - i0 for _, i0, i1 in pc.chunks) for pc in pieces], dtype=float)
    order = np.argsort(rms)
    cw = np.cumsum(w[order])
    return float(rms[order][np.searchsorted(cw, 0.5 * cw[-1])])


def _wobble_estimate(pieces: list[_Piece], st_heading: list[Array]) -> float:
    """Length-weighted median RMS of the torch heading about each piece's model (constant on a line, a ramp
    on an arc), rad: the operator's heading wobble, robust to the few kinks a first pass leaves in pieces."""
    rms, w = [], []
    for pc in pieces:
        h = np.concatenate([st_heading[s][i0:i1 + 1] for s, i0, i1 in pc.chunks])
        if len(h) < 4:
            continue
        u = np.arange(len(h), dtype=float)
        res = h - np.polyval(np.polyfit(u, h, 1), u) if pc.kind == "arc" else h - h.mean()
        rms.append(float(np.sqrt(np.mean(res**2))))
        w.append(float(len(h)))
    if not rms:
        return WOBBLE_FLOOR_RAD
    order = np.argsort(rms)
    cw = np.cumsum(np.asarray(w)[order])
    return float(np.asarray(rms)[order][np.searchsorted(cw, 0.5 * cw[-1])])


def _tangency_plausible(a: _Piece, b: _Piece, st: list[_Stretch], sigma: float) -> bool:
    """Is the junction of a and b tangent, or a kink (an arc may also meet a line at 8-25 deg)?

    Fit the pair with and without the tangency: when forcing it costs more than ``TANGENCY_MAX_COST`` in the
    segmentation's noise units (squared distance integrated over the path / (sigma^2 * L_CORR_MM)), the data
    say kink. A shaky operator's independent fits can disagree by 20 deg at a true tangent junction, so the
    fitted angle alone cannot decide.
    """
    assert a.prim is not None and b.prim is not None
    Pa, Pb = _points(a, st, trim=True), _points(b, st, trim=True)
    free = refine_jointly([Pa, Pb], [a.prim, b.prim], [])
    tied = refine_jointly([Pa, Pb], free, [Tangency(0, 1)])

    def sse(prims: list[Primitive]) -> float:
        return float(np.sum(prims[0].distance(Pa) ** 2) + np.sum(prims[1].distance(Pb) ** 2))

    return (sse(tied) - sse(free)) * STEP_MM / (sigma**2 * L_CORR_MM) < TANGENCY_MAX_COST


def _heading_turn(a: _Piece, b: _Piece, st: list[_Stretch], J: Array, heading: Array, h_rel: float) -> float:
    """The tangent turn at junction J as the operator's torch saw it (rad).

    The torch heading is the travel direction + ``h_rel`` + a slow wobble of a few degrees, an independent
    measurement of the tangent. Residuals (heading - h_rel - fitted tangent) on each side, 3-10 mm from J
    (operators blend the heading over a few mm at a kink), correct the fitted turn: a shaky operator's free
    fits of a true tangent junction disagree by up to ~20 deg while the torch says "no turn".
    """
    assert a.prim is not None and b.prim is not None

    def side(pc: _Piece, prim: Primitive, first: bool) -> float | None:
        s_, i0, i1 = pc.chunks[0] if first else pc.chunks[-1]
        P, idx = st[s_].P[i0:i1 + 1], st[s_].idx[i0:i1 + 1]
        d = np.hypot(P[:, 0] - J[0], P[:, 1] - J[1])
        use = (d >= 3.0) & (d <= 10.0)
        if use.sum() < 4:
            return None
        h = np.interp(idx[use], np.arange(len(heading)), heading)
        tg = np.array([prim.tangent_at(q) for q in P[use]])
        res = np.angle(np.exp(1j * (h - h_rel - np.arctan2(tg[:, 1], tg[:, 0]))))
        return float(np.angle(np.mean(np.exp(1j * res))))

    ra, rb = side(a, a.prim, first=False), side(b, b.prim, first=True)
    if ra is None or rb is None:
        return float("inf")
    return turn_angle_rad(a.prim, b.prim, J) + rb - ra


def _demote_flat_arcs(pieces: list[_Piece], st: list[_Stretch], joints: list[Array], sigma: float,
                      cfg: PipelineConfig, heading: Array) -> bool:
    """Turn arcs that are not clearly arcs into lines; True if any changed.

    An arc must sweep at least ``MIN_ARC_SWEEP_DEG`` between its refined end points and must fit its points
    better than a line by more than the extra model-selection penalty of an arc; otherwise a shaky operator's
    bowed line or a blended kink would become a MoveC on a straight segment.
    """
    changed = False
    scale = STEP_MM / (sigma**2 * L_CORR_MM)
    for k, pc in enumerate(pieces):
        if not isinstance(pc.prim, Circle2):
            continue
        P = _points(pc, st, trim=True)
        p0, p1 = pc.prim.project(joints[k]), pc.prim.project(joints[k + 1])
        sweep_signed = float(np.degrees(_arc_sweep(pc.prim, p0, p1, _points(pc, st, trim=False))))
        sweep = abs(sweep_signed)
        line = fit_primitive("line", P)
        # the torch turns with an arc and not on a line: the operator's heading change over the piece says
        # which one a gentle bend is (a shaky operator's wander bows a line by as much as a wide arc bends it)
        idx = _sample_indices(pc, st)
        q = max(1, len(idx) // 4)
        turned = float(np.degrees(np.interp(idx[-q:], np.arange(len(heading)), heading).mean() -
                                  np.interp(idx[:q], np.arange(len(heading)), heading).mean()))
        torch_says_line = abs(turned) < abs(turned - 0.75 * sweep_signed)
        gain = (float(np.sum(line.distance(P) ** 2)) - float(np.sum(pc.prim.distance(P) ** 2))) * scale
        # the gain test only for gentle bends: a tight arc can fit worse than a line while its break points
        # are still being found, and a line there would need sharp turns without a dwell
        if sweep < MIN_ARC_SWEEP_DEG or pc.prim.radius > MAX_ARC_RADIUS_MM or \
                (sweep < GENTLE_ARC_DEG and (gain < cfg.seg_penalty_arc - cfg.seg_penalty_line or
                                             torch_says_line)):
            pc.kind = "line"
            _fit(pc, st)
            changed = True
    return changed


def _kink_in_arc(pc: _Piece, st: list[_Stretch], sigma: float, cfg: PipelineConfig,
                 heading: Array) -> int | None:
    """The resampled index of a kink that the DP took for an arc (line, 8-25 deg kink, line), or None.

    A wide circle through a kink fits a shaky operator's points about as well as two lines do (the apex is
    within ~1 mm of the circle and the wander is 0.4 mm), so the points alone often cannot tell. The torch
    heading can: on an arc it turns steadily with the arc length, at a kink it steps within a few mm while
    the operator passes it (and is constant along both lines). The kink is accepted when a step fits the
    heading much better than a ramp (``KINK_HEADING_RATIO``) AND the two lines fit the points at least as
    well as the arc (no model penalties here: the heading is the evidence that decides the model, the points
    only have to agree with it).
    """
    if pc.kind != "arc" or len(pc.chunks) != 1 or not isinstance(pc.prim, Circle2):
        return None
    s_, i0, i1 = pc.chunks[0]
    side = round(KINK_SIDE_MM / STEP_MM)
    blend = round(KINK_BLEND_MM / STEP_MM)
    n = i1 - i0 + 1
    if n < 2 * side + 2 * blend + 3:
        return None
    th = np.unwrap(np.interp(st[s_].idx[i0:i1 + 1], np.arange(len(heading)), heading))
    x = np.arange(n) * STEP_MM
    # prefix sums for the heading fits on "all points except the blend window around m"
    cols = np.stack([np.ones(n), x, x * x, th, x * th, th * th], axis=1)
    cum = np.vstack([np.zeros((1, 6)), np.cumsum(cols, axis=0)])
    m = np.arange(side, n - side)
    lo, hi = np.maximum(m - blend, 0), np.minimum(m + blend + 1, n)
    L, R = cum[lo], cum[n] - cum[hi]
    with np.errstate(divide="ignore", invalid="ignore"):
        sse_step = (L[:, 5] - L[:, 3] ** 2 / L[:, 0]) + (R[:, 5] - R[:, 3] ** 2 / R[:, 0])
        S = L + R
        n_, sx, sxx, sy, sxy, syy = (S[:, k] for k in range(6))
        cxx, cxy, cyy = sxx - sx * sx / n_, sxy - sx * sy / n_, syy - sy * sy / n_
        sse_ramp = cyy - cxy * cxy / cxx
        ratio = sse_step / np.maximum(sse_ramp, 1e-12)
    ratio = np.where(np.isfinite(ratio), ratio, np.inf)
    kh = int(np.argmin(ratio))
    if not ratio[kh] < KINK_HEADING_RATIO:
        return None
    # the points: best two-line split near the heading step, exact costs in the segmentation's noise units
    P = st[s_].P[i0:i1 + 1]
    mom = _Moments(P)
    near = m[np.abs(m - m[kh]) <= 2 * blend]
    line_a, _, _ = mom.costs(np.zeros_like(near), near)
    line_b, _, _ = mom.costs(near, np.full_like(near, n - 1))
    scale = STEP_MM / (sigma**2 * L_CORR_MM)
    two = (line_a + line_b) * scale
    arc = float(np.sum(pc.prim.distance(P) ** 2)) * scale
    j = int(np.argmin(two))
    if not two[j] < arc:
        return None
    mk = int(near[j])
    la, lb = fit_primitive("line", P[:mk + 1]), fit_primitive("line", P[mk:])
    assert isinstance(la, Line2) and isinstance(lb, Line2)
    u, v = la.direction, lb.direction
    turn = abs(float(np.degrees(np.arctan2(u[0] * v[1] - u[1] * v[0], u @ v))))
    turn = min(turn, 180.0 - turn)  # fitted line directions carry no travel sense
    if turn < cfg.kink_min_deg:
        return None
    return i0 + mk


def _split_kinked_arcs(pieces: list[_Piece], dwell_before: list[bool], st: list[_Stretch], sigma: float,
                       cfg: PipelineConfig, heading: Array) -> bool:
    """Replace each arc that is a line-kink-line (see :func:`_kink_in_arc`) by two lines; True if any."""
    changed = False
    k = 0
    while k < len(pieces):
        mk = _kink_in_arc(pieces[k], st, sigma, cfg, heading)
        if mk is None:
            k += 1
            continue
        s_, i0, i1 = pieces[k].chunks[0]
        a, b = _Piece("line", [(s_, i0, mk)]), _Piece("line", [(s_, mk, i1)])
        _fit(a, st)
        _fit(b, st)
        pieces[k:k + 1] = [a, b]
        dwell_before[k:k + 1] = [dwell_before[k], False]
        changed = True
        k += 2
    return changed


def _move_breaks(pieces: list[_Piece], st: list[_Stretch], joints: list[Array],
                 dwell_before: list[bool]) -> None:
    """Move each break point inside a stretch to the resampled point nearest the refined junction."""
    for k in range(1, len(pieces)):
        if dwell_before[k]:
            continue
        a, b = pieces[k - 1], pieces[k]
        sa, a0, a1 = a.chunks[-1]
        sb, b0, b1 = b.chunks[0]
        if sa != sb or a1 != b0:
            continue
        lo, hi = a0 + MIN_PIECE_PTS, b1 - MIN_PIECE_PTS
        if hi <= lo:
            continue
        P = st[sa].P[lo:hi + 1]
        m = lo + int(np.argmin(np.hypot(P[:, 0] - joints[k][0], P[:, 1] - joints[k][1])))
        a.chunks[-1] = (sa, a0, m)
        b.chunks[0] = (sb, m, b1)


def _absorb_slivers(pieces: list[_Piece], dwell_before: list[bool], st: list[_Stretch]) -> None:
    """Fold pieces shorter than ``SLIVER_MM`` into their neighbour in the same stretch.

    True lines are >= 10 mm and arcs >= 6 mm; a sliver is the operator's approach into a corner dwell that
    the DP cut off."""
    k = 0
    while k < len(pieces) and len(pieces) > 2:
        pc = pieces[k]
        length = sum(i1 - i0 for _, i0, i1 in pc.chunks) * STEP_MM
        if length >= SLIVER_MM:
            k += 1
            continue
        prev_ok = k > 0 and not dwell_before[k]
        next_ok = k + 1 < len(pieces) and not dwell_before[k + 1]
        if prev_ok:
            nb = pieces[k - 1]
            nb.chunks = _join_chunks(nb.chunks + pc.chunks)
            _fit(nb, st)
        elif next_ok:
            nb = pieces[k + 1]
            nb.chunks = _join_chunks(pc.chunks + nb.chunks)
            _fit(nb, st)
            dwell_before[k + 1] = dwell_before[k]
        elif k + 1 < len(pieces):
            dwell_before[k + 1] = True  # an isolated nudge between two dwells: dropped
        del pieces[k]
        del dwell_before[k]


def _piece_cost(pc: _Piece, st: list[_Stretch], scale: float, cfg: PipelineConfig) -> float:
    P = _points(pc, st, trim=True)
    assert pc.prim is not None
    pen = cfg.seg_penalty_arc if pc.kind == "arc" else cfg.seg_penalty_line
    return float(np.sum(pc.prim.distance(P) ** 2)) * scale + pen


def _absorb_short_lines(pieces: list[_Piece], dwell_before: list[bool], st: list[_Stretch], sigma: float,
                        cfg: PipelineConfig) -> None:
    """Let a neighbour take over a short line (< ``SHORT_LINE_MM``) when one primitive explains both better.

    The DP judged the pieces by approximate (Kasa) costs; here the exact fits decide, with the segmentation's
    penalties: the first 30-40 deg of an arc that the DP gave to a short line with two kinks goes back to the
    arc, a short line between a kink and its long neighbour goes back to the neighbour.
    """
    scale = STEP_MM / (sigma**2 * L_CORR_MM)
    k = 0
    while k < len(pieces) and len(pieces) > 2:
        pc = pieces[k]
        length = sum(i1 - i0 for _, i0, i1 in pc.chunks) * STEP_MM
        if pc.kind != "line" or length >= SHORT_LINE_MM:
            k += 1
            continue
        best: tuple[float, int, _Piece] | None = None
        for side in (-1, 1):
            j = k + side
            if j < 0 or j >= len(pieces) or dwell_before[max(j, k)]:
                continue
            nb = pieces[j]
            keep = _piece_cost(pc, st, scale, cfg) + _piece_cost(nb, st, scale, cfg)
            m = _Piece(nb.kind, _join_chunks(nb.chunks + pc.chunks if side < 0 else pc.chunks + nb.chunks))
            _fit(m, st)
            if m.kind != nb.kind:
                continue
            gain = keep - _piece_cost(m, st, scale, cfg)
            if gain > 0 and (best is None or gain > best[0]):
                best = (gain, j, m)
        if best is None:
            k += 1
            continue
        _, j, m = best
        lo = min(j, k)
        pieces[lo:lo + 2] = [m]
        dwell_before[lo:lo + 2] = [dwell_before[lo]]
        k = lo


def _straighten_zigzags(pieces: list[_Piece], dwell_before: list[bool], st: list[_Stretch], sigma: float,
                        cfg: PipelineConfig) -> None:
    """Merge line, short line, line turning one way and then back (each less than a corner) into one line.

    Seam kinks stand alone on long sides (a vertex pushed out in the middle of a side), so two turns of
    opposite sense within ``SHORT_LINE_MM`` and without a dwell are the operator's wander around one line,
    which the DP can cut into pieces when the wobble of the torch happens to agree. Accepted when the merged
    line fits about as well as the pieces (the rule :func:`_same_primitive` applies to two lines) or within
    the operator's measured wander ``sigma`` (short pieces fit a shaky operator's points far better)."""
    k = 1
    while k + 1 < len(pieces):
        a, b, c = pieces[k - 1], pieces[k], pieces[k + 1]
        length = sum(i1 - i0 for _, i0, i1 in b.chunks) * STEP_MM
        if not (a.kind == b.kind == c.kind == "line") or dwell_before[k] or dwell_before[k + 1] or \
                length >= SHORT_LINE_MM or a.prim is None or b.prim is None or c.prim is None:
            k += 1
            continue
        t1 = float(np.degrees(turn_angle_rad(a.prim, b.prim, _end_point(a, st, first=False))))
        t2 = float(np.degrees(turn_angle_rad(b.prim, c.prim, _end_point(b, st, first=False))))
        if t1 * t2 >= 0 or max(abs(t1), abs(t2)) >= cfg.corner_min_deg:
            k += 1
            continue
        m = _Piece("line", _join_chunks(a.chunks + b.chunks + c.chunks))
        _fit(m, st)
        if m.rms > max(1.6 * max(a.rms, b.rms, c.rms) + 0.1, ZIGZAG_MAX_RMS * sigma):
            k += 1
            continue
        pieces[k - 1:k + 2] = [m]
        dwell_before[k - 1:k + 2] = [dwell_before[k - 1]]


def _join_chunks(ch: list[tuple[int, int, int]]) -> list[tuple[int, int, int]]:
    out: list[tuple[int, int, int]] = []
    for c in ch:
        if out and out[-1][0] == c[0] and out[-1][2] == c[1]:
            out[-1] = (c[0], out[-1][1], c[2])
        else:
            out.append(c)
    return out


def _end_point(pc: _Piece, st: list[_Stretch], first: bool) -> Array:
    s, i0, i1 = pc.chunks[0] if first else pc.chunks[-1]
    return np.asarray(st[s].P[i0 if first else i1])


def _arc_sweep(c: Circle2, start: Array, end: Array, data: Array) -> float:
    """Signed sweep from start to end in the data's travel sense, the multiple of 2 pi nearest the data."""
    ang = np.unwrap(np.arctan2(data[:, 1] - c.center[1], data[:, 0] - c.center[0]))
    data_sweep = float(ang[-1] - ang[0])
    a0 = np.arctan2(start[1] - c.center[1], start[0] - c.center[0])
    a1 = np.arctan2(end[1] - c.center[1], end[0] - c.center[0])
    raw = float(np.angle(np.exp(1j * (a1 - a0))))
    return raw + 2 * np.pi * round((data_sweep - raw) / (2 * np.pi))


def extract_seam(rec: Recording, cfg: PipelineConfig, model: RobotModel) -> Seam:
    """Turn a validated recording into the seam skill (see the module docstring for the stages)."""
    t = rec.t_s
    tp = flt.tool_path(rec.q_deg, model)
    pos = tp.pos_mm
    pf = flt.smooth(pos, t, cfg.filter_window_s)
    vel = np.gradient(pf, t, axis=0)
    speed = np.linalg.norm(vel, axis=1)
    moving = flt.moving_mask(pf, t, dwell_speed_mm_s=cfg.dwell_speed_mm_s, min_dwell_s=cfg.min_dwell_s,
                             window_s=cfg.filter_window_s)
    if not moving.any():
        raise ProcessingError(f"{rec.source}: the torch never moves along a seam (speed stays below "
                              f"{cfg.dwell_speed_mm_s} mm/s)")
    # arc length of the filtered path in the table plane: the resampling parameter
    s_mm = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pf[:, :2], axis=0), axis=1))])
    sample_idx = np.arange(len(t), dtype=float)
    stretches: list[_Stretch] = []
    for a, b, val in flt.runs(moving):
        if not val or s_mm[b - 1] - s_mm[a] < MIN_STRETCH_MM:
            continue
        _, vals = resample_by_arclength(s_mm[a:b], np.column_stack([pos[a:b, :2], sample_idx[a:b]]))
        stretches.append(_Stretch(P=vals[:, :2], idx=vals[:, 2], sample_range=(a, b)))
    if not stretches:
        raise ProcessingError(f"{rec.source}: no stretch of movement longer than {MIN_STRETCH_MM} mm")

    # two passes: the first, at the configured noise level, only serves to measure this operator's wander
    # (the fit residual); the second selects models against that measured noise, so an expert's small arcs and
    # kinks are found while a shaky operator's wander is not cut into pieces.
    sigma = cfg.fit_tol_mm
    heading = tp.heading_rad
    h_rel = heading_rel_rad(heading, vel[:, :2], moving & (speed > 2 * cfg.dwell_speed_mm_s))
    # the travel direction the torch heading gives at every resampled point, continuous along each stretch
    st_heading = [np.unwrap(np.interp(stc.idx, sample_idx, heading) - h_rel) for stc in stretches]
    wobble: float | None = None
    for _pass in range(2):
        # pass 1 under-segments on purpose (high penalties): over-cut pieces would hide the wander
        boost = PASS1_PENALTY_BOOST if _pass == 0 else 1.0
        prm = SegParams(sigma_mm=sigma, penalty_line=cfg.seg_penalty_line * boost,
                        penalty_arc=cfg.seg_penalty_arc * boost, min_arc_radius_mm=cfg.min_arc_radius_mm,
                        corner_min_deg=cfg.corner_min_deg, kink_min_deg=cfg.kink_min_deg,
                        penalty_sharp_turn=cfg.seg_penalty_arc * boost, wobble_rad=wobble)
        pieces: list[_Piece] = []
        dwell_before: list[bool] = []  # per piece: is the junction before it a dwell
        for si, stc in enumerate(stretches):
            for j, (kind, i0, i1) in enumerate(segment_points(stc.P, prm, heading=st_heading[si])):
                pieces.append(_Piece(kind, [(si, i0, i1)]))
                dwell_before.append(j == 0)
        for pc in pieces:
            _fit(pc, stretches)
        sigma = max(SIGMA_FLOOR_MM, _noise_estimate(pieces))
        if _pass == 0:
            sigma_measured = sigma
            wobble = max(WOBBLE_FLOOR_RAD, _wobble_estimate(pieces, st_heading))

    last_moving = int(np.flatnonzero(moving)[-1])
    start_xy = pos[0, :2]  # the operator put the torch on the first weld point, then pressed record
    end_xy = pf[last_moving, :2]
    # merge / classify / refine until the model is stable: the refinement can show that two pieces are one
    # primitive after all, or that an "arc" bends less than an arc must (then it is a line and we go again)
    for _outer in range(3):
        # merge neighbours that are one primitive (collinear pieces of a long line, a pause mid-line)
        _absorb_slivers(pieces, dwell_before, stretches)
        _absorb_short_lines(pieces, dwell_before, stretches, sigma, cfg)
        merged = True
        while merged and len(pieces) > 1:
            merged = False
            for k in range(len(pieces) - 1):
                m = _same_primitive(pieces[k], pieces[k + 1], stretches, cfg.merge_max_deg,
                                    _end_point(pieces[k], stretches, first=False))
                if m is not None:
                    pieces[k:k + 2] = [m]
                    dwell_before[k:k + 2] = [dwell_before[k]]
                    merged = True
                    break
        _split_kinked_arcs(pieces, dwell_before, stretches, sigma, cfg, heading)
        _straighten_zigzags(pieces, dwell_before, stretches, sigma, cfg)

        closed = bool(np.hypot(*(start_xy - end_xy)) <= cfg.closed_tol_mm) and len(pieces) >= 2

        # the closing junction: one primitive through the start point (split there), or a real junction
        tied = False
        if closed:
            m = _same_primitive(pieces[-1], pieces[0], stretches, cfg.merge_max_deg, start_xy)
            if m is not None:
                tied = True
                pieces[0].prim = pieces[-1].prim = m.prim

        n = len(pieces)

        def junctions(corner_flags: list[bool] | None) -> tuple[list[Array], list[bool], list[float]]:
            """J[k] between piece k-1 and k (J[0], J[n] the seam ends); corner flags; signed turns (rad)."""
            joints: list[Array] = [np.zeros(2)] * (n + 1)
            is_corner = [False] * (n + 1)
            turns = [0.0] * (n + 1)
            for k in range(1, n + 1):
                if k == n and not closed:
                    break
                a, b = pieces[k - 1], pieces[k % n]
                assert a.prim is not None and b.prim is not None
                if k == n and tied:
                    joints[k] = a.prim.project(start_xy)
                    continue
                if dwell_before[k % n] or k == n:
                    i_end = stretches[a.chunks[-1][0]].sample_range[1] - 1
                    i_beg = stretches[b.chunks[0][0]].sample_range[0]
                    near = pf[i_end:i_beg + 1, :2].mean(axis=0) if k < n else 0.5 * (start_xy + end_xy)
                    reorient = abs(float(np.degrees(heading[i_beg] - heading[i_end]))) if k < n else 0.0
                else:
                    near = _end_point(a, stretches, first=False)
                    reorient = 0.0
                if k in tangent_at:
                    # a tangent junction is the tangent point, wherever the (rounded) data put the break
                    J = junction_point(a.prim, b.prim, near, max_shift_mm=TANGENT_MAX_SHIFT_MM)
                elif isinstance(a.prim, Line2) and isinstance(b.prim, Line2):
                    # two lines meet where they cross; at a kink the DP break can be several mm off
                    J = junction_point(a.prim, b.prim, near, max_shift_mm=LINE_JUNCTION_SHIFT_MM)
                else:
                    J = junction_point(a.prim, b.prim, near, max_shift_mm=MAX_JUNCTION_SHIFT_MM)
                turns[k] = turn_angle_rad(a.prim, b.prim, J)
                tdeg = abs(np.degrees(turns[k]))
                is_corner[k] = bool(tdeg >= cfg.corner_min_deg or
                                    (reorient >= cfg.reorient_min_deg and tdeg >= cfg.kink_min_deg))
                if corner_flags is not None:
                    is_corner[k] = corner_flags[k]
                if k == n and not is_corner[k]:
                    # a smooth closing junction: along the tangent the geometry cannot place it, the first TCP
                    # sample (on the first weld point by protocol) can
                    J = 0.5 * (a.prim.project(start_xy) + b.prim.project(start_xy))
                joints[k] = J
            if closed:
                joints[0] = joints[n]
            else:
                assert pieces[0].prim is not None and pieces[-1].prim is not None
                joints[0] = pieces[0].prim.project(start_xy)
                joints[n] = pieces[-1].prim.project(end_xy)
            return joints, is_corner, turns

        tangent_at: set[int] = set()
        joints, is_corner, turns = junctions(None)
        # smooth junctions touching an arc are tangent (line-arc, S-curves); fit everything together with that
        # constraint, move the break points to where the refined primitives meet, and fit once more
        block = list(range(n))
        if tied:
            block[n - 1] = 0
        tangencies = []
        for k in range(1, n + 1 if closed else n):
            if (k == n and tied) or is_corner[k]:
                continue
            pa, pb = pieces[k - 1], pieces[k % n]
            if "arc" in (pa.kind, pb.kind) and abs(np.degrees(turns[k])) < cfg.corner_min_deg and \
                    (_tangency_plausible(pa, pb, stretches, sigma) or
                     abs(np.degrees(_heading_turn(pa, pb, stretches, joints[k], heading, h_rel)))
                     < HEADING_SMOOTH_DEG):
                tangencies.append(Tangency(block[k - 1], block[k % n]))
                tangent_at.add(k)
        # anchors: (block, point, weight)
        anchors: list[tuple[int, Array, float]] = [(block[0], pos[0, :2], START_ANCHOR_WEIGHT)]
        if closed and not tied:
            anchors.append((block[n - 1], pos[0, :2], START_ANCHOR_WEIGHT))
        if not closed and last_moving + 1 < len(t):
            anchors.append((block[n - 1], pos[last_moving + 1:, :2].mean(axis=0), DWELL_ANCHOR_WEIGHT))
        for k in range(1, n):
            if dwell_before[k] and is_corner[k]:
                i_end = stretches[pieces[k - 1].chunks[-1][0]].sample_range[1]
                i_beg = stretches[pieces[k].chunks[0][0]].sample_range[0]
                if i_beg > i_end:
                    dm = pos[i_end:i_beg, :2].mean(axis=0)
                    anchors += [(block[k - 1], dm, DWELL_ANCHOR_WEIGHT), (block[k], dm, DWELL_ANCHOR_WEIGHT)]
            elif is_corner[k]:
                # a sharp corner without a detected dwell: the operator still stopped there, only not long or
                # still enough for the dwell detector; the slow samples near the corner sit on it, while two
                # lines meeting at 30-45 deg place their intersection 1.5-2x their offset error along them
                a_, b_ = stretches[pieces[k].chunks[0][0]].sample_range
                near = np.flatnonzero((np.hypot(pos[a_:b_, 0] - joints[k][0], pos[a_:b_, 1] - joints[k][1])
                                       < SLOW_CORNER_RADIUS_MM) &
                                      (speed[a_:b_] < SLOW_CORNER_SPEED_FACTOR * cfg.dwell_speed_mm_s))
                if near.size and t[a_ + near[-1]] - t[a_ + near[0]] >= SLOW_CORNER_MIN_S:
                    dm = pos[a_ + near, :2].mean(axis=0)
                    anchors += [(block[k - 1], dm, DWELL_ANCHOR_WEIGHT), (block[k], dm, DWELL_ANCHOR_WEIGHT)]
        for it in range(2):
            pts: list[list[Array]] = [[] for _ in range(n)]
            wts: list[list[Array]] = [[] for _ in range(n)]
            for k, pc in enumerate(pieces):
                P = _points(pc, stretches, trim=True)
                pts[block[k]].append(P)
                wts[block[k]].append(np.ones(len(P)))
            for bi, pt, w in anchors:
                pts[bi].append(pt[None])
                wts[bi].append(np.array([np.sqrt(w)]))
            nb = max(block) + 1
            prims = [pieces[block.index(i)].prim for i in range(nb)]
            refined = refine_jointly([np.vstack(pts[i]) for i in range(nb)], prims, tangencies,  # type: ignore[arg-type]
                                     point_weights=[np.concatenate(wts[i]) for i in range(nb)])
            for k, pc in enumerate(pieces):
                pc.prim = refined[block[k]]
            joints, _, turns = junctions(is_corner)
            if it == 0:
                _move_breaks(pieces, stretches, joints, dwell_before)
        demoted = _demote_flat_arcs(pieces, stretches, joints, sigma, cfg, heading)
        mergeable = any(pieces[k].kind == pieces[k + 1].kind == "line" and
                        abs(np.degrees(turns[k + 1])) <= cfg.merge_max_deg for k in range(len(pieces) - 1))
        if not (demoted or mergeable):
            break

    z = seam_height_mm(pos[:, 2], moving)
    v = travel_speed_mm_s(speed, moving)

    # geometry per segment: end points on the primitive, sweep, tangent angle at the start
    geo: list[_Geo] = []
    for k, pc in enumerate(pieces):
        assert pc.prim is not None
        p0, p1 = np.asarray(pc.prim.project(joints[k])), np.asarray(pc.prim.project(joints[k + 1]))
        if isinstance(pc.prim, Circle2):
            sweep = _arc_sweep(pc.prim, p0, p1, _points(pc, stretches, trim=False))
            t0 = pc.prim.tangent_at(p0)
            geo.append(_Geo(pc.prim, p0, p1, sweep, float(np.arctan2(t0[1], t0[0]))))
        else:
            d = p1 - p0
            t0 = d / np.linalg.norm(d) if np.linalg.norm(d) > 1e-9 else pc.prim.direction
            geo.append(_Geo(pc.prim, p0, p1, 0.0, float(np.arctan2(t0[1], t0[0]))))
    recorded = []
    for pc, g in zip(pieces, geo, strict=True):
        idx = _sample_indices(pc, stretches)
        head = idx[: max(1, len(idx) // 4)].astype(int)
        # the operator's heading near the segment start, as the branch of (tangent + h_rel) it sits on
        rel = np.angle(np.exp(1j * (heading[head] - g.tan0 - h_rel)))
        recorded.append(float(np.median(heading[head] - rel)))
    corner_before = [True] + [is_corner[k] for k in range(1, n)]
    hs = segment_headings([g.tan0 for g in geo], [g.sweep for g in geo], corner_before, h_rel, recorded)
    segments = []
    for g, (h0, h1) in zip(geo, hs, strict=True):
        s0 = (float(g.p0[0]), float(g.p0[1]), z)
        s1 = (float(g.p1[0]), float(g.p1[1]), z)
        if isinstance(g.prim, Circle2):
            c = g.prim.center
            segments.append(Segment("arc", s0, s1, h0, h1, center_mm=(float(c[0]), float(c[1]), z),
                                    radius_mm=float(g.prim.radius), sweep_rad=float(g.sweep)))
        else:
            segments.append(Segment("line", s0, s1, h0, h0))
    corner_after = tuple(is_corner[k] for k in range(1, n + 1)) if closed else \
        tuple(is_corner[k] for k in range(1, n))
    direction = None
    if closed:
        poly = np.vstack([sg.point_at(np.linspace(0, 1, 16, endpoint=False))[:, :2] for sg in segments])
        direction = "ccw" if shoelace_area_mm2(poly) > 0 else "cw"

    diagnostics = {
        "t_s": t, "tcp_raw_mm": pos, "tcp_filtered_mm": pf, "speed_mm_s": speed, "moving_mask": moving,
        "heading_rad": heading, "tilt_deg": tp.tilt_deg,
        "segments": [{"kind": pc.kind, "i0": int(_sample_indices(pc, stretches)[0]),
                      "i1": int(np.ceil(_sample_indices(pc, stretches)[-1]))} for pc in pieces],
        "circles": [{"center": [float(pc.prim.center[0]), float(pc.prim.center[1])],
                     "radius": float(pc.prim.radius)} for pc in pieces if isinstance(pc.prim, Circle2)],
        "corners": [[float(joints[k][0]), float(joints[k][1]), z] for k in range(1, n + 1) if is_corner[k]],
        "fit_rms_mm": [pc.rms for pc in pieces],
        "turns_deg": [float(np.degrees(turns[k])) for k in range(1, n + 1)],
        "heading_rel_deg": float(np.degrees(h_rel)),
        "noise_mm": sigma_measured,
    }
    return Seam(segments=tuple(segments), corner_after=corner_after, closed=closed,
                direction=direction, z_mm=z, speed_mm_s=v, heading_rel_rad=h_rel,  # type: ignore[arg-type]
                origin_mm=(float(start_xy[0]), float(start_xy[1]), z),
                q_start_deg=tuple(float(x) for x in rec.q_deg[0]),
                diagnostics=diagnostics)
