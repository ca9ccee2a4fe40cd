"""The pieces of a seam being extracted: which resampled points each primitive owns, its fit, and the edits
the extraction makes to a list of pieces (merge, absorb, split, demote). Pure numpy.

A :class:`Stretch` is one stretch of movement between two dwells, resampled by arc length; a :class:`Piece`
owns chunks of stretches (a primitive may span a dwell in the middle of a line). Every threshold comes from
:class:`smartweldd.pipeline.tuning.Tuning` (``D`` for the values a user cannot change, ``tun`` otherwise).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from smartweldd.pipeline.fitting import (
    Circle2,
    Line2,
    Primitive,
    Tangency,
    fit_primitive,
    refine_jointly,
    turn_angle_rad,
)
from smartweldd.pipeline.segmentation import IntArray, _Moments
from smartweldd.pipeline.tuning import DEFAULT as D
from smartweldd.pipeline.tuning import Tuning

Array = NDArray[np.float64]


@dataclass
class Piece:
    """A primitive being built: its kind, the resampled points it owns (chunks), and its fit."""

    kind: str
    chunks: list[tuple[int, int, int]]  # (stretch, i0, i1 inclusive)
    prim: Primitive | None = None
    rms: float = 0.0
    extra: dict[str, float] = field(default_factory=dict)


@dataclass
class Stretch:
    P: Array          # resampled xy (M, 2)
    idx: Array        # fractional sample index per resampled point (M,)
    sample_range: tuple[int, int]


def piece_points(pc: Piece, st: list[Stretch], trim: bool) -> Array:
    out = []
    ntrim = round(D.trim_mm / D.step_mm) if trim else 0
    for s, i0, i1 in pc.chunks:
        a, b = i0, i1
        if b - a > 6 * ntrim:
            a, b = a + ntrim, b - ntrim
        out.append(st[s].P[a:b + 1])
    return np.vstack(out)


def piece_sample_indices(pc: Piece, st: list[Stretch]) -> Array:
    return np.concatenate([st[s].idx[i0:i1 + 1] for s, i0, i1 in pc.chunks])


def fit_piece(pc: Piece, st: list[Stretch]) -> None:
    P = piece_points(pc, st, trim=True)
    prim = fit_primitive(pc.kind, P)
    if isinstance(prim, Circle2):
        # the DP judged arcs by Kasa's radius; the unbiased one may show a barely bent line: call it a line
        length = float(np.sum(np.hypot(*np.diff(P, axis=0).T)))
        if not (np.isfinite(prim.radius) and prim.radius > 0) or \
                np.degrees(length / prim.radius) < D.min_arc_sweep_deg or prim.radius > D.max_arc_radius_mm:
            pc.kind, prim = "line", fit_primitive("line", P)
    pc.prim = prim
    pc.rms = float(np.sqrt(np.mean(prim.distance(P) ** 2)))


def merged_if_one_primitive(a: Piece, b: Piece, st: list[Stretch], merge_deg: float, at: Array) -> Piece | None:
    """The merged piece if a and b are one primitive (same kind, tangent, centre; fit not worse)."""
    if a.kind != b.kind or a.prim is None or b.prim is None:
        return None
    turn = abs(np.degrees(turn_angle_rad(a.prim, b.prim, at)))
    if turn > merge_deg:
        return None
    if isinstance(a.prim, Circle2) and isinstance(b.prim, Circle2):
        r = max(a.prim.radius, b.prim.radius)
        if a.prim.ccw != b.prim.ccw or np.hypot(*(a.prim.center - b.prim.center)) > D.arc_merge_rel * r or \
                abs(a.prim.radius - b.prim.radius) > D.arc_merge_rel * r:
            return None
    m = Piece(a.kind, join_chunks(a.chunks + b.chunks))
    fit_piece(m, st)
    # two lines within 3/4 of merge_deg are one line whatever the fit says (wander bows a line by that
    # much); up to merge_deg (a real kink turns >= 8 deg) they must fit about as well as one; arcs always
    if m.kind == "arc" and m.rms > D.merge_arc_rms_ratio * max(a.rms, b.rms) + D.merge_arc_rms_add_mm:
        return None
    if m.kind == "line" and turn > D.merge_line_free_frac * merge_deg and \
            m.rms > D.merge_line_rms_ratio * max(a.rms, b.rms) + D.merge_line_rms_add_mm:
        return None
    return m


def merged_if_torch_straight(a: Piece, b: Piece, st: list[Stretch], tun: Tuning, heading: Array,
                             sigma: float) -> Piece | None:
    """The merged line if two lines are one line by the torch.

    A shaky operator's wander (up to 1 mm over 20-30 mm) bows one line into two that turn 6-8 deg and fit
    their points far better than one; the torch, which follows the travel direction, does not turn there
    (its corrected turn, :func:`heading_turn_rad`, is below ``D.torch_straight_deg``), while at a seam kink
    (>= ``tun.kink_min_deg``) it turns with the seam. Lines turning more than ``tun.merge_max_deg`` (a 1.2 mm
    wander over 15-20 mm: 8-11 deg, as much as the smallest kinks) are one line only when the torch turned
    the *other* way (up to ``D.torch_opposite_max_deg``) and the merged line fits within
    ``D.torch_opposite_rms`` times the wander ``sigma``: the torch's wobble (3-7 deg) cannot turn a true kink
    of 8-12 deg around, and a merged line that fits far worse hides a kink inside one of the pieces."""
    if not (a.kind == b.kind == "line") or a.prim is None or b.prim is None:
        return None
    J = end_point(a, st, first=False)
    fitted = float(np.degrees(turn_angle_rad(a.prim, b.prim, J)))
    if abs(fitted) > max(tun.merge_max_deg, D.torch_opposite_max_deg):
        return None
    torch = float(np.degrees(heading_turn_rad(a, b, st, J, heading, 0.0)))
    straight = abs(fitted) <= tun.merge_max_deg and abs(torch) < D.torch_straight_deg
    # the torch turned the other way: a kink turns the torch with the seam, a wander bows only the path
    # (only above merge_max_deg: below it the torch's wobble flips the sign of a small turn as often as not)
    opposite = tun.merge_max_deg < abs(fitted) <= D.torch_opposite_max_deg and np.isfinite(torch) and \
        torch * fitted < 0.0
    if not (straight or opposite):
        return None
    m = Piece("line", join_chunks(a.chunks + b.chunks))
    fit_piece(m, st)
    if opposite and not straight and m.rms > D.torch_opposite_rms * sigma:
        # the DP break is not where the path bends: a true kink inside one of the pieces tilts its fit and
        # the torch, read either side of the wrong break, sees no turn; one line would then cut the kink
        return None
    return m


def noise_estimate_mm(pieces: list[Piece]) -> float:
    """Length-weighted median of the pieces' fit RMS: the operator's wander, robust to unfit features."""
    rms = np.array([pc.rms for pc in pieces])
    w = np.array([sum(i1 - i0 for _, i0, i1 in pc.chunks) for pc in pieces], dtype=float)
    order = np.argsort(rms)
    cw = np.cumsum(w[order])
    return float(rms[order][np.searchsorted(cw, 0.5 * cw[-1])])


def wobble_estimate_rad(pieces: list[Piece], st_heading: list[Array]) -> float:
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
        return D.wobble_floor_rad
    order = np.argsort(rms)
    cw = np.cumsum(np.asarray(w)[order])
    return float(np.asarray(rms)[order][np.searchsorted(cw, 0.5 * cw[-1])])


def tangency_plausible(a: Piece, b: Piece, st: list[Stretch], sigma: float) -> bool:
    """Is the junction of a and b tangent, or a kink (an arc may also meet a line at 8-25 deg)?

    Fit the pair with and without the tangency: when forcing it costs more than ``D.tangency_max_cost`` in the
    segmentation's noise units (squared distance integrated over the path / (sigma^2 * D.l_corr_mm)), the data
    say kink. A shaky operator's independent fits can disagree by 20 deg at a true tangent junction, so the
    fitted angle alone cannot decide.

    The tangent hypothesis may put its break elsewhere: where a line ran a few mm into an arc (or an arc into
    the line), the points of the wrong side cannot lie on a tangent pair, so the tangency looks costly at the
    segmentation's break while it fits as well as the kink once the break sits at the tangent point. It is
    therefore tried, when it fails at the break, with the break moved by up to ``D.tangent_break_reach_mm``
    either way, and so is the kink: the best of each hypothesis is compared. A moved break is found again by
    the refinement (:func:`move_breaks`).
    """
    assert a.prim is not None and b.prim is not None
    Pa, Pb = piece_points(a, st, trim=True), piece_points(b, st, trim=True)
    free = refine_jointly([Pa, Pb], [a.prim, b.prim], [])
    scale = D.step_mm / (sigma**2 * D.l_corr_mm)

    def sse(prims: list[Primitive], Qa: Array, Qb: Array) -> float:
        return float(np.sum(prims[0].distance(Qa) ** 2) + np.sum(prims[1].distance(Qb) ** 2))

    best_free = sse(free, Pa, Pb)
    best_tied = sse(refine_jointly([Pa, Pb], free, [Tangency(0, 1)]), Pa, Pb)
    if (best_tied - best_free) * scale < D.tangency_max_cost:
        return True
    sa, a0, a1 = a.chunks[-1]
    sb, b0, b1 = b.chunks[0]
    if sa == sb and a1 == b0:
        reach = round(D.tangent_break_reach_mm / D.step_mm)
        step = max(1, round(D.tangent_break_step_mm / D.step_mm))
        for shift in range(-reach, reach + 1, step):
            m = a1 + shift
            if shift == 0 or m - a0 < D.min_piece_pts or b1 - m < D.min_piece_pts:
                continue
            Qa = piece_points(Piece(a.kind, [*a.chunks[:-1], (sa, a0, m)]), st, trim=True)
            Qb = piece_points(Piece(b.kind, [(sb, m, b1), *b.chunks[1:]]), st, trim=True)
            best_tied = min(best_tied, sse(refine_jointly([Qa, Qb], free, [Tangency(0, 1)]), Qa, Qb))
            best_free = min(best_free, sse(refine_jointly([Qa, Qb], free, []), Qa, Qb))
    return (best_tied - best_free) * scale < D.tangency_max_cost


def heading_turn_rad(a: Piece, b: Piece, st: list[Stretch], J: Array, heading: Array, h_rel: float) -> float:
    """The tangent turn at junction J as the operator's torch saw it (rad).

    The torch heading is the travel direction + ``h_rel`` + a slow wobble of a few degrees, an independent
    measurement of the tangent. Residuals (heading - h_rel - fitted tangent) on each side, 3-10 mm from J
    (operators blend the heading over a few mm at a kink), correct the fitted turn: a shaky operator's free
    fits of a true tangent junction disagree by up to ~20 deg while the torch says "no turn".
    """
    assert a.prim is not None and b.prim is not None

    def side(pc: Piece, prim: Primitive, first: bool) -> float | None:
        s_, i0, i1 = pc.chunks[0] if first else pc.chunks[-1]
        P, idx = st[s_].P[i0:i1 + 1], st[s_].idx[i0:i1 + 1]
        d = np.hypot(P[:, 0] - J[0], P[:, 1] - J[1])
        use = (d >= D.heading_side_near_mm) & (d <= D.heading_side_far_mm)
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


def demote_flat_arcs(pieces: list[Piece], st: list[Stretch], joints: list[Array], sigma: float,
                      tun: Tuning, heading: Array) -> bool:
    """Turn arcs that are not clearly arcs into lines; True if any changed.

    An arc must sweep at least ``D.min_arc_sweep_deg`` between its refined end points and must fit its points
    better than a line by more than the extra model-selection penalty of an arc; otherwise a shaky operator's
    bowed line or a blended kink would become a MoveC on a straight segment.
    """
    changed = False
    scale = D.step_mm / (sigma**2 * D.l_corr_mm)
    for k, pc in enumerate(pieces):
        if not isinstance(pc.prim, Circle2):
            continue
        P = piece_points(pc, st, trim=True)
        p0, p1 = pc.prim.project(joints[k]), pc.prim.project(joints[k + 1])
        sweep_signed = float(np.degrees(arc_sweep_rad(pc.prim, p0, p1, piece_points(pc, st, trim=False))))
        sweep = abs(sweep_signed)
        line = fit_primitive("line", P)
        # the torch turns with an arc and not on a line: the operator's heading change over the piece says
        # which one a gentle bend is (a shaky operator's wander bows a line by as much as a wide arc bends it)
        idx = piece_sample_indices(pc, st)
        q = max(1, len(idx) // 4)
        turned = float(np.degrees(np.interp(idx[-q:], np.arange(len(heading)), heading).mean() -
                                  np.interp(idx[:q], np.arange(len(heading)), heading).mean()))
        torch_says_line = abs(turned) < abs(turned - D.demote_torch_frac * sweep_signed)
        gain = (float(np.sum(line.distance(P) ** 2)) - float(np.sum(pc.prim.distance(P) ** 2))) * scale
        # the gain test only for gentle bends: a tight arc can fit worse than a line while its break points
        # are still being found, and a line there would need sharp turns without a dwell
        if sweep < D.min_arc_sweep_deg or pc.prim.radius > D.max_arc_radius_mm or \
                (sweep < D.gentle_arc_deg and (gain < tun.seg_penalty_arc - tun.seg_penalty_line or
                                             torch_says_line)):
            pc.kind = "line"
            fit_piece(pc, st)
            changed = True
    return changed


def kink_in_arc(pc: Piece, st: list[Stretch], sigma: float, tun: Tuning,
                 heading: Array) -> int | None:
    """The resampled index of a kink that the DP took for an arc (line, 8-25 deg kink, line), or None.

    A wide circle through a kink fits a shaky operator's points about as well as two lines do (the apex is
    within ~1 mm of the circle and the wander is 0.4 mm), so the points alone often cannot tell. The torch
    heading can: on an arc it turns steadily with the arc length, at a kink it steps within a few mm while
    the operator passes it (and is constant along both lines). The kink is accepted when a step fits the
    heading much better than a ramp (``D.kink_heading_ratio``) AND the two lines fit the points at least as
    well as the arc (no model penalties here: the heading is the evidence that decides the model, the points
    only have to agree with it).
    """
    if pc.kind != "arc" or len(pc.chunks) != 1 or not isinstance(pc.prim, Circle2):
        return None
    s_, i0, i1 = pc.chunks[0]
    side = round(D.kink_side_mm / D.step_mm)
    blend = round(D.kink_blend_mm / D.step_mm)
    n = i1 - i0 + 1
    if n < 2 * side + 2 * blend + 3:
        return None
    th = np.unwrap(np.interp(st[s_].idx[i0:i1 + 1], np.arange(len(heading)), heading))
    x = np.arange(n) * D.step_mm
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
    if not ratio[kh] < D.kink_heading_ratio:
        return None
    # the points: best two-line split near the heading step, exact costs in the segmentation's noise units
    P = st[s_].P[i0:i1 + 1]
    near = m[np.abs(m - m[kh]) <= 2 * blend]
    scale = D.step_mm / (sigma**2 * D.l_corr_mm)
    two = _split_lines_cost(P, near) * scale
    arc = float(np.sum(pc.prim.distance(P) ** 2)) * scale
    j = int(np.argmin(two))
    if not two[j] < arc:
        return None
    mk = int(near[j])
    if _split_turn_deg(P, mk) < tun.kink_min_deg:
        return None
    return i0 + mk


def _split_lines_cost(P: Array, m: IntArray) -> Array:
    """The squared-distance cost of two lines fitted to ``P[:k + 1]`` and ``P[k:]``, for each split k in m."""
    mom = _Moments(P)
    line_a, _, _ = mom.costs(np.zeros_like(m), m)
    line_b, _, _ = mom.costs(m, np.full_like(m, len(P) - 1))
    return line_a + line_b


def _best_two_lines(P: Array, sigma: float) -> tuple[IntArray, Array, int, float] | None:
    """The two-line splits of ``P`` that leave each line ``D.kink_side_mm`` long: the splits m, their costs in
    the segmentation's noise units (``sigma``), the index of the cheapest and that unit's scale; None if ``P``
    is too short for two such lines."""
    n, side = len(P), round(D.kink_side_mm / D.step_mm)
    if n < 2 * side + 3:
        return None
    m = np.arange(side, n - side)
    scale = D.step_mm / (sigma**2 * D.l_corr_mm)
    two = _split_lines_cost(P, m) * scale
    return m, two, int(np.argmin(two)), scale


def split_into_lines(pieces: list[Piece], dwell_before: list[bool], k: int, mk: int, st: list[Stretch]) -> None:
    """Replace the one-chunk piece k by two fitted lines meeting at resampled index mk (no dwell between)."""
    s_, i0, i1 = pieces[k].chunks[0]
    a, b = Piece("line", [(s_, i0, mk)]), Piece("line", [(s_, mk, i1)])
    fit_piece(a, st)
    fit_piece(b, st)
    pieces[k:k + 1] = [a, b]
    dwell_before[k:k + 1] = [dwell_before[k], False]


def _split_turn_deg(P: Array, mk: int) -> float:
    """The turn between lines fitted to ``P[:mk + 1]`` and ``P[mk:]`` (deg, 0-90: a fitted line's direction
    carries no travel sense)."""
    la, lb = fit_primitive("line", P[:mk + 1]), fit_primitive("line", P[mk:])
    assert isinstance(la, Line2) and isinstance(lb, Line2)
    u, v = la.direction, lb.direction
    turn = abs(float(np.degrees(np.arctan2(u[0] * v[1] - u[1] * v[0], u @ v))))
    return min(turn, 180.0 - turn)


def kink_for_gentle_arc(pc: Piece, st: list[Stretch], sigma: float, tun: Tuning, sweep_deg: float) -> int | None:
    """The resampled index of the kink of a gentle "arc" that is not tangent at both ends, or None.

    The seam families' arcs are fillets, slots and circles: they meet their neighbours tangentially and
    sweep >= 40 deg. An arc sweeping less than ``D.gentle_arc_deg`` with a corner, a kink or a seam end at
    one end at least is a line-kink-line rounded by the operator: a shaky operator's hand bows two lines meeting at
    8-25 deg into a wide arc (r 150-230 mm) that fits its points *better* than the two lines by 2-3 noise
    units, and the torch, which blends its heading over the whole kink, cannot tell either. Model selection
    then takes the two lines unless the arc beats them by more than ``D.gentle_kink_margin`` noise units, a
    prior against arcs no seam family has. The split must turn by ``tun.kink_min_deg`` .. ``corner_min_deg``
    and leave each line ``D.kink_side_mm`` long."""
    if pc.kind != "arc" or len(pc.chunks) != 1 or not isinstance(pc.prim, Circle2) or \
            abs(sweep_deg) >= D.gentle_arc_deg:
        return None
    s_, i0, i1 = pc.chunks[0]
    P = st[s_].P[i0:i1 + 1]
    split = _best_two_lines(P, sigma)
    if split is None:
        return None
    m, two, j, scale = split
    arc = float(np.sum(pc.prim.distance(P) ** 2)) * scale
    if not two[j] - arc < D.gentle_kink_margin:
        return None
    return _kink_index(P, int(m[j]), i0, tun)


def _kink_index(P: Array, mk: int, i0: int, tun: Tuning) -> int | None:
    """``i0 + mk`` when the two lines meeting at resampled point ``mk`` of ``P`` turn like a kink
    (``tun.kink_min_deg`` .. ``corner_min_deg``), else None."""
    return i0 + mk if tun.kink_min_deg <= _split_turn_deg(P, mk) < tun.corner_min_deg else None


def kink_in_line(pc: Piece, st: list[Stretch], sigma: float, tun: Tuning) -> int | None:
    """The resampled index of a kink inside a line that fits its points far worse than the operator's wander,
    or None.

    The DP can take a kink of 8-12 deg for a wide arc (it fits the rounded kink better than one line, and one
    arc costs less than two lines); once the refined ends show the "arc" sweeps too little to be one, it is
    demoted to a line, and that line cuts the kink (its RMS 3-5 times the wander, the path 1.3 mm off at the
    apex). Model selection between one line and two lines meeting at a kink, with the segmentation's line
    penalty boosted as in pass 1 (``D.pass1_penalty_boost``: only a split the under-segmenting pass would make
    too), in units of the honest noise ``sigma``. The split must turn by ``tun.kink_min_deg`` ..
    ``corner_min_deg`` and leave each line ``D.kink_side_mm`` long."""
    if pc.kind != "line" or len(pc.chunks) != 1:
        return None
    s_, i0, i1 = pc.chunks[0]
    P = st[s_].P[i0:i1 + 1]
    split = _best_two_lines(P, sigma)
    if split is None:
        return None
    m, two, j, scale = split
    one = float(_Moments(P).costs(np.zeros(1, dtype=int), np.full(1, len(P) - 1))[0][0]) * scale
    if not one - two[j] > tun.seg_penalty_line * D.pass1_penalty_boost:
        return None
    return _kink_index(P, int(m[j]), i0, tun)


def split_kinked_arcs(pieces: list[Piece], dwell_before: list[bool], st: list[Stretch], sigma: float,
                       tun: Tuning, heading: Array) -> bool:
    """Replace each arc that is a line-kink-line (see :func:`kink_in_arc`) by two lines; True if any."""
    changed = False
    k = 0
    while k < len(pieces):
        mk = kink_in_arc(pieces[k], st, sigma, tun, heading)
        if mk is None:
            k += 1
            continue
        split_into_lines(pieces, dwell_before, k, mk, st)
        changed = True
        k += 2
    return changed


def move_breaks(pieces: list[Piece], st: list[Stretch], joints: list[Array],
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
        lo, hi = a0 + D.min_piece_pts, b1 - D.min_piece_pts
        if hi <= lo:
            continue
        P = st[sa].P[lo:hi + 1]
        m = lo + int(np.argmin(np.hypot(P[:, 0] - joints[k][0], P[:, 1] - joints[k][1])))
        a.chunks[-1] = (sa, a0, m)
        b.chunks[0] = (sb, m, b1)


def absorb_slivers(pieces: list[Piece], dwell_before: list[bool], st: list[Stretch]) -> None:
    """Fold pieces shorter than ``D.sliver_mm`` into their neighbour in the same stretch.

    True lines are >= 10 mm and arcs >= 6 mm; a sliver is the operator's approach into a corner dwell that
    the DP cut off."""
    k = 0
    while k < len(pieces) and len(pieces) > 2:
        pc = pieces[k]
        length = sum(i1 - i0 for _, i0, i1 in pc.chunks) * D.step_mm
        if length >= D.sliver_mm:
            k += 1
            continue
        prev_ok = k > 0 and not dwell_before[k]
        next_ok = k + 1 < len(pieces) and not dwell_before[k + 1]
        if prev_ok:
            nb = pieces[k - 1]
            nb.chunks = join_chunks(nb.chunks + pc.chunks)
            fit_piece(nb, st)
        elif next_ok:
            nb = pieces[k + 1]
            nb.chunks = join_chunks(pc.chunks + nb.chunks)
            fit_piece(nb, st)
            dwell_before[k + 1] = dwell_before[k]
        elif k + 1 < len(pieces):
            dwell_before[k + 1] = True  # an isolated nudge between two dwells: dropped
        del pieces[k]
        del dwell_before[k]


def piece_cost(pc: Piece, st: list[Stretch], scale: float, tun: Tuning) -> float:
    P = piece_points(pc, st, trim=True)
    assert pc.prim is not None
    pen = tun.seg_penalty_arc if pc.kind == "arc" else tun.seg_penalty_line
    return float(np.sum(pc.prim.distance(P) ** 2)) * scale + pen


def absorb_short_lines(pieces: list[Piece], dwell_before: list[bool], st: list[Stretch], sigma: float,
                        tun: Tuning) -> None:
    """Let a neighbour take over a short line (< ``tun.min_line_mm``) when one primitive explains both better.

    The DP judged the pieces by approximate (Kasa) costs; here the exact fits decide, with the segmentation's
    penalties: the first 30-40 deg of an arc that the DP gave to a short line with two kinks goes back to the
    arc, a short line between a kink and its long neighbour goes back to the neighbour.
    """
    scale = D.step_mm / (sigma**2 * D.l_corr_mm)
    k = 0
    while k < len(pieces) and len(pieces) > 2:
        pc = pieces[k]
        length = sum(i1 - i0 for _, i0, i1 in pc.chunks) * D.step_mm
        if pc.kind != "line" or length >= tun.min_line_mm:
            k += 1
            continue
        best: tuple[float, int, Piece] | None = None
        for side in (-1, 1):
            j = k + side
            if j < 0 or j >= len(pieces) or dwell_before[max(j, k)]:
                continue
            nb = pieces[j]
            keep = piece_cost(pc, st, scale, tun) + piece_cost(nb, st, scale, tun)
            m = Piece(nb.kind, join_chunks(nb.chunks + pc.chunks if side < 0 else pc.chunks + nb.chunks))
            fit_piece(m, st)
            if m.kind != nb.kind:
                continue
            gain = keep - piece_cost(m, st, scale, tun)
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


def straighten_zigzags(pieces: list[Piece], dwell_before: list[bool], st: list[Stretch], sigma: float,
                        tun: Tuning) -> None:
    """Merge line, short line, line turning one way and then back (each less than a corner) into one line.

    Seam kinks stand alone on long sides (a vertex pushed out in the middle of a side), so two turns of
    opposite sense within ``tun.min_line_mm`` and without a dwell are the operator's wander around one line,
    which the DP can cut into pieces when the wobble of the torch happens to agree. Accepted when the merged
    line fits about as well as the pieces (the rule :func:`merged_if_one_primitive` applies to two lines) or within
    the operator's measured wander ``sigma`` (short pieces fit a shaky operator's points far better)."""
    k = 1
    while k + 1 < len(pieces):
        a, b, c = pieces[k - 1], pieces[k], pieces[k + 1]
        length = sum(i1 - i0 for _, i0, i1 in b.chunks) * D.step_mm
        if not (a.kind == b.kind == c.kind == "line") or dwell_before[k] or dwell_before[k + 1] or \
                length >= tun.min_line_mm or a.prim is None or b.prim is None or c.prim is None:
            k += 1
            continue
        t1 = float(np.degrees(turn_angle_rad(a.prim, b.prim, end_point(a, st, first=False))))
        t2 = float(np.degrees(turn_angle_rad(b.prim, c.prim, end_point(b, st, first=False))))
        if t1 * t2 >= 0 or max(abs(t1), abs(t2)) >= tun.corner_min_deg:
            k += 1
            continue
        m = Piece("line", join_chunks(a.chunks + b.chunks + c.chunks))
        fit_piece(m, st)
        if m.rms > max(D.merge_line_rms_ratio * max(a.rms, b.rms, c.rms) + D.merge_line_rms_add_mm,
                       D.zigzag_max_rms * sigma):
            k += 1
            continue
        pieces[k - 1:k + 2] = [m]
        dwell_before[k - 1:k + 2] = [dwell_before[k - 1]]


def join_chunks(ch: list[tuple[int, int, int]]) -> list[tuple[int, int, int]]:
    out: list[tuple[int, int, int]] = []
    for c in ch:
        if out and out[-1][0] == c[0] and out[-1][2] == c[1]:
            out[-1] = (c[0], out[-1][1], c[2])
        else:
            out.append(c)
    return out


def end_point(pc: Piece, st: list[Stretch], first: bool) -> Array:
    s, i0, i1 = pc.chunks[0] if first else pc.chunks[-1]
    return np.asarray(st[s].P[i0 if first else i1])


def arc_sweep_rad(c: Circle2, start: Array, end: Array, data: Array) -> float:
    """Signed sweep from start to end in the data's travel sense, the multiple of 2 pi nearest the data."""
    ang = np.unwrap(np.arctan2(data[:, 1] - c.center[1], data[:, 0] - c.center[0]))
    data_sweep = float(ang[-1] - ang[0])
    a0 = np.arctan2(start[1] - c.center[1], start[0] - c.center[0])
    a1 = np.arctan2(end[1] - c.center[1], end[0] - c.center[0])
    raw = float(np.angle(np.exp(1j * (a1 - a0))))
    return raw + 2 * np.pi * round((data_sweep - raw) / (2 * np.pi))


