"""The confidence verdict on an extracted seam: which segments an operator should check, and why. Pure.

The extraction always produces a program; this stage says where it is not sure, so a wrong program is not
welded silently (issue 8). It runs in two steps:

1. :func:`review_evidence` measures, per segment, how well the chosen model is supported, in the recording's
   own noise units (``sigma``, the operator's wander measured by the first segmentation pass) - so the same
   numbers mean the same thing for an expert and for a shaky operator:

   - ``kind_margin``: the model-selection cost (the segmentation's own criterion: squared distance in noise
     units plus the model penalty) of the other kind (line <-> arc) minus that of the chosen kind; small or
     negative: the second-best hypothesis is nearly as likely;
   - ``merge_margin``: the cost of this segment and the next as one primitive minus that of the two (only
     where they meet without a corner or a dwell);
   - ``xy_margin``: the smaller of the two margins above from the positions alone (no torch heading), with
     exact fits (TLS line, Taubin circle): where the geometry alone cannot decide, the heading did;
   - ``split_gain``: how much a best cut of the segment into two primitives lowers the cost (a feature the
     segmentation may have missed: a kink hidden in a line, an arc's end given to a line);
   - ``resid_mm`` / ``resid_x_sigma``: the worst 5 mm window of mean distance from the points to the final
     primitive (a missed feature, or a bias the joint fit could not remove);
   - ``uncert_mm``: the expected position error of the primitive's ends from the wander alone,
     ``2 sigma sqrt(l_corr / L)`` (a short segment fitted to a shaky operator's points is not well pinned);
   - ``heading_off_deg``: the median torch heading over the segment minus the seam tangent and the operator's
     constant offset (the geometry and the torch tell different stories);
   - ``length_mm`` between its junctions;
   - at its junctions (where the path's worst deviation mostly is): ``junction_unc_mm`` / ``kink_unc_mm``, the
     two meeting fits' pinning errors combined (at any junction / at a kink without a corner), and
     ``joint_gap_mm``, the junction point's distance from the demonstrated track.

2. :func:`verdict` turns the evidence into review items with thresholds (``review_*`` in
   :class:`~smartweldd.pipeline.tuning.Tuning`), calibrated as a classifier of wrong vs correct programs on
   operator model A's benchmark seeds only (``python -m smartweldd.bench.review_calibration``, disclosed in
   docs/accuracy.md).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import NDArray

from smartweldd.pipeline.fitting import Circle2, Line2, fit_circle_taubin, fit_line_tls
from smartweldd.pipeline.pieces import Piece, Stretch, join_chunks, piece_points, piece_sample_indices
from smartweldd.pipeline.robust import median
from smartweldd.pipeline.seam import ReviewItem
from smartweldd.pipeline.segmentation import SegParams, _Moments, hypothesis_costs
from smartweldd.pipeline.tuning import DEFAULT as D
from smartweldd.pipeline.tuning import Tuning

Array = NDArray[np.float64]

__all__ = ["ReviewInputs", "ReviewItem", "SegmentEvidence", "review_evidence", "review_seam", "verdict"]

WINDOW_MM = 5.0
#: "not applicable" for a margin (no alternative of that sort): far above any threshold, and finite for JSON
NO_ALTERNATIVE = 1e9


@dataclass(frozen=True)
class ReviewInputs:
    """What the verdict looks at (plain values from the earlier stages)."""

    heading_rad: Array              # torch heading per sample
    h_rel_rad: float                # its constant offset from the travel direction
    sigma_mm: float                 # the operator's wander, as the first (under-segmenting) pass measured it
    pieces: list[Piece]
    dwell_before: list[bool]
    is_corner: list[bool]           # per junction k (between piece k-1 and k)
    tangents_rad: list[float]       # travel direction at each segment start
    sweeps_rad: list[float]         # signed sweep per segment (0 on a line)
    lengths_mm: list[float]         # per segment, between its junctions
    st_heading: list[Array] | None = None  # per stretch: torch heading minus offset at each resampled point
    wobble_rad: float | None = None        # the operator's heading wobble (pass 1); None: heading not used
    joints: list[Array] | None = None      # junction points, joints[k] between segment k-1 and k (n + 1)
    turns_rad: list[float] | None = None   # signed turn at each junction (n + 1)
    filtered_xy: Array | None = None       # the low-passed TCP per sample (N, 2)


@dataclass(frozen=True)
class SegmentEvidence:
    """How well segment ``segment``'s model is supported (see the module docstring; noise units unless mm)."""

    segment: int
    kind: str
    length_mm: float
    sigma_mm: float
    kind_margin: float
    merge_margin: float
    xy_margin: float
    split_gain: float
    resid_mm: float
    resid_x_sigma: float
    uncert_mm: float
    heading_off_deg: float
    # structural checks (issue 8: the wrong programs that carried no review were mostly these)
    sweep_deg: float = 0.0             # |sweep| of an arc, 0 on a line
    kink_margin: float = NO_ALTERNATIVE     # arc: cost of two lines with a kink minus the arc's (with heading)
    kink_margin_xy: float = NO_ALTERNATIVE  # ... from the positions alone
    turn_next_deg: float = NO_ALTERNATIVE   # line followed by a line without dwell or corner: their turn
    turn_gap_mm: float = 0.0           # a corner at either end: its distance from where the torch turned
    arc_end_turn_deg: float = 0.0      # arc: the program's turn at an end without a corner (0: tangent)
    corners: int = 0                   # corners (MoveJ) at its two ends
    # how well the fit is pinned at the 1 mm level (issue 8: most held-out misses are 1.0-1.6 mm off)
    drift_mm: float = 0.0              # worst l_corr-window mean of the signed residual to the final primitive
    end_drift_mm: float = 0.0          # ... over the first / last end_window_mm (the worse end)
    se_end_mm: float = 0.0             # block-jackknife standard error of the free fit at its two ends (worse)
    pin_mm: float = 0.0                # the final primitive's ends from the segment's own free fit (worse)
    heading_trend_deg: float = 0.0     # torch-minus-seam heading, second half minus first half of the segment
    # where the program's path meets its neighbour (issue 8: most 1.0-1.4 mm misses are at a junction)
    junction_unc_mm: float = 0.0       # worse end: the two pinning errors (uncert_mm) of the segments meeting there
    kink_unc_mm: float = 0.0           # ... at an end that is a kink without a corner (turn kink_lo_deg..corner)
    joint_gap_mm: float = 0.0          # worse end: the junction point's distance from the demonstrated track

    def to_dict(self) -> dict[str, object]:
        return asdict(self)


# ------------------------------------------------------------------------------------------ evidence
def _points(pc: Piece, st: list[Stretch], st_heading: list[Array] | None) -> tuple[Array, Array | None]:
    """The piece's resampled points (trimmed like its fit) and the torch heading at them (unwrapped)."""
    P = piece_points(pc, st, trim=True)
    if st_heading is None:
        return P, None
    ntrim = round(D.trim_mm / D.step_mm)
    out = []
    for s, i0, i1 in pc.chunks:
        a, b = (i0 + ntrim, i1 - ntrim) if i1 - i0 > 6 * ntrim else (i0, i1)
        out.append(st_heading[s][a:b + 1])
    return P, np.unwrap(np.concatenate(out))


class _Hypotheses:
    """Costs of alternative hypotheses for one run of points, by the segmentation's own criterion
    (:func:`~smartweldd.pipeline.segmentation.hypothesis_costs`: position misfit in noise units, the torch
    heading's misfit in wobble units, the model penalty)."""

    def __init__(self, P: Array, H: Array | None, prm: SegParams, step: float) -> None:
        self.mom, self.prm, self.step, self.M = _Moments(P, H), prm, step, len(P)

    def whole(self) -> tuple[float, float]:
        """(as one line, as one arc)."""
        c_line, c_arc = hypothesis_costs(self.mom, np.array([0]), np.array([self.M - 1]), self.prm, self.step)
        return float(c_line[0]), float(c_arc[0])

    def best_split(self, side: int) -> tuple[float, float]:
        """Cheapest two primitives (each line or arc), and cheapest two lines (a kink), cut at least ``side``
        points from either end."""
        if 2 * side + 2 > self.M:
            return math.inf, math.inf
        j = np.arange(side, self.M - side)
        l1, a1 = hypothesis_costs(self.mom, np.zeros_like(j), j, self.prm, self.step)
        l2, a2 = hypothesis_costs(self.mom, j, np.full_like(j, self.M - 1), self.prm, self.step)
        return float(np.min(np.minimum(l1, a1) + np.minimum(l2, a2))), float(np.min(l1 + l2))


def _xy_cost(P: Array, kind: str, scale: float, tun: Tuning) -> float:
    """Cost of ``P`` fitted alone as ``kind`` from positions only (inf: not a valid arc)."""
    if kind == "line":
        return float(np.sum(fit_line_tls(P).distance(P) ** 2)) * scale + tun.seg_penalty_line
    c, r = fit_circle_taubin(P)
    length = float(np.sum(np.hypot(*np.diff(P, axis=0).T)))
    if not (np.isfinite(r) and r > 0) or r > tun.max_arc_radius_mm or \
            np.degrees(length / r) < tun.min_arc_sweep_deg:
        return math.inf
    d = np.hypot(P[:, 0] - c[0], P[:, 1] - c[1]) - r
    return float(np.sum(d * d)) * scale + tun.seg_penalty_arc


def _xy_margin(k: int, inp: ReviewInputs, st: list[Stretch], tun: Tuning, scale: float) -> float:
    pc = inp.pieces[k]
    P = piece_points(pc, st, trim=True)
    own = _xy_cost(P, pc.kind, scale, tun)
    if not math.isfinite(own):
        return NO_ALTERNATIVE
    m = _xy_cost(P, "line" if pc.kind == "arc" else "arc", scale, tun) - own
    if k + 1 < len(inp.pieces) and not inp.dwell_before[k + 1] and not inp.is_corner[k + 1]:
        nb = inp.pieces[k + 1]
        Pn = piece_points(nb, st, trim=True)
        nb_own = _xy_cost(Pn, nb.kind, scale, tun)
        Pm = piece_points(Piece(pc.kind, join_chunks(pc.chunks + nb.chunks)), st, trim=True)
        for kind in dict.fromkeys((pc.kind, nb.kind)):
            m = min(m, _xy_cost(Pm, kind, scale, tun) - (own + nb_own))
    return _margin(m)


def _margin(x: float) -> float:
    return float(x) if math.isfinite(x) else NO_ALTERNATIVE


def _evidence_costs(k: int, inp: ReviewInputs, st: list[Stretch], tun: Tuning,
                    prm: SegParams) -> tuple[float, float, float, float]:
    """(kind_margin, merge_margin, split_gain, kink_margin) of segment k, all in noise units; the kink margin
    (an arc against two lines meeting at a kink, refitted on its points) only for an arc."""
    pc = inp.pieces[k]
    side = max(2, round(tun.kink_side_mm / tun.step_mm))
    hyp = _Hypotheses(*_points(pc, st, inp.st_heading), prm, tun.step_mm)
    c_line, c_arc = hyp.whole()
    own, other = (c_arc, c_line) if pc.kind == "arc" else (c_line, c_arc)
    if not math.isfinite(own):
        # the chosen kind is not valid for the moment costs (an arc the DP's Kasa radius calls too flat)
        own = min(c_line, c_arc)
    kind_margin = _margin(other - own)
    best_two, best_lines = hyp.best_split(side)
    split_gain = own - best_two
    kink_margin = NO_ALTERNATIVE
    if pc.kind == "arc":
        kink_margin = _margin(best_lines - c_arc) if math.isfinite(c_arc) else -NO_ALTERNATIVE
    merge_margin = NO_ALTERNATIVE
    if k + 1 < len(inp.pieces) and not inp.dwell_before[k + 1] and not inp.is_corner[k + 1]:
        nb = inp.pieces[k + 1]
        hb = _Hypotheses(*_points(nb, st, inp.st_heading), prm, tun.step_mm)
        nb_own = min(hb.whole())
        merged = Piece(pc.kind, join_chunks(pc.chunks + nb.chunks))
        hm = _Hypotheses(*_points(merged, st, inp.st_heading), prm, tun.step_mm)
        merge_margin = _margin(min(hm.whole()) - (own + nb_own))
    split = float(split_gain) if math.isfinite(split_gain) else -NO_ALTERNATIVE
    return kind_margin, merge_margin, split, kink_margin


def _kink_margin_xy(k: int, inp: ReviewInputs, st: list[Stretch], tun: Tuning, prm: SegParams) -> float:
    """An arc against two lines meeting at a kink, both refitted on the arc's own points, from the positions
    alone: the cost of the kink hypothesis minus that of the arc (noise units, the segmentation's criterion).
    Small: a gentle arc and a small kink explain the points nearly equally, whatever the torch did."""
    pc = inp.pieces[k]
    if pc.kind != "arc":
        return NO_ALTERNATIVE
    side = max(2, round(tun.kink_side_mm / tun.step_mm))
    hyp = _Hypotheses(piece_points(pc, st, trim=True), None, dataclasses.replace(prm, wobble_rad=None),
                      tun.step_mm)
    _, c_arc = hyp.whole()
    return _margin(hyp.best_split(side)[1] - c_arc) if math.isfinite(c_arc) else -NO_ALTERNATIVE


def _turn_next_deg(k: int, inp: ReviewInputs) -> float:
    """The turn from line k to line k + 1 where nothing but the geometry separates them (no dwell, no corner):
    the smallest kink in a seam is ``kink_min_deg``, so a turn near it is as likely one line bowed by the
    operator's wander as two."""
    n = len(inp.pieces)
    if inp.turns_rad is None or k + 1 >= n or inp.pieces[k].kind != "line" or inp.pieces[k + 1].kind != "line":
        return NO_ALTERNATIVE
    if inp.dwell_before[k + 1] or inp.is_corner[k + 1]:
        return NO_ALTERNATIVE
    return float(abs(np.degrees(inp.turns_rad[k + 1])))


def _turn_gap_mm(k: int, inp: ReviewInputs, st: list[Stretch], tun: Tuning) -> float:
    """At a corner at either end of segment k (a MoveJ there, placed where the neighbouring fits meet): how
    far it lies from the stretch of path over which the torch did its turn, from 10 % to 90 % of it (mm, the
    worse end; 0 without a corner or a torch turn). The torch turns with the seam: at the corner for an
    operator who stops there, spread over the approach or the departure for one who turns it while still
    moving (issue 8 names both). A corner point several mm outside that whole stretch was put there by fits
    that do not meet where the seam turns."""
    if inp.joints is None or inp.filtered_xy is None:
        return 0.0
    n = len(inp.pieces)
    gap = 0.0
    for j in (k, k + 1):
        if not 0 < j <= n or not inp.is_corner[j]:  # is_corner[n]: only a closed seam's closing corner
            continue
        ia, ib = piece_sample_indices(inp.pieces[j - 1], st), piece_sample_indices(inp.pieces[j % n], st)
        # the samples from 20 mm before the junction to 20 mm after it (0.5 mm resampling: 40 points)
        lo, hi = int(ia[max(0, len(ia) - 40)]), math.ceil(ib[min(len(ib) - 1, 40)])
        if hi - lo < 4:
            continue
        h = np.unwrap(inp.heading_rad[lo:hi + 1])
        m = max(2, (hi - lo) // 8)
        h_a, h_b = median(h[:m]), median(h[-m:])
        if abs(h_b - h_a) < math.radians(tun.reorient_min_deg):
            continue
        frac = (h - h_a) / (h_b - h_a)
        s0, s1 = int(np.argmax(frac >= 0.1)), int(np.argmax(frac >= 0.9))
        span = inp.filtered_xy[lo + min(s0, s1):lo + max(s0, s1) + 1]
        gap = max(gap, float(np.min(np.hypot(*(span - np.asarray(inp.joints[j])).T))))
    return gap


def _arc_end_turn_deg(k: int, inp: ReviewInputs) -> float:
    """An arc's largest turn into a neighbour at an end that is no corner (deg): an arc joins its neighbours
    tangentially or at a corner, and the move at a junction that turns without a MoveJ carries the heading of
    one side only."""
    n = len(inp.pieces)
    if inp.turns_rad is None or inp.pieces[k].kind != "arc":
        return 0.0
    return max([abs(math.degrees(inp.turns_rad[j])) for j in (k, k + 1)
                if 0 < j < len(inp.turns_rad) and (j < n or inp.is_corner[n] or inp.turns_rad[n] != 0.0)
                and not inp.is_corner[j]], default=0.0)


def _signed_distance(prim: Line2 | Circle2, P: Array) -> Array:
    if isinstance(prim, Circle2):
        return np.asarray(np.hypot(P[:, 0] - prim.center[0], P[:, 1] - prim.center[1]) - prim.radius)
    d = P - prim.point
    return np.asarray(d[:, 0] * prim.direction[1] - d[:, 1] * prim.direction[0])


def _free_fit(kind: str, P: Array) -> Line2 | Circle2 | None:
    """The segment's own fit from positions alone (TLS line, Taubin circle; None: no valid circle)."""
    if kind == "line":
        return fit_line_tls(P)
    c, r = fit_circle_taubin(P)
    return Circle2(np.asarray(c), r) if np.isfinite(r) and r > 0 else None


def _moving_mean(x: Array, w: int) -> Array:
    if len(x) <= w:
        return np.array([float(np.mean(x))])
    c = np.concatenate([[0.0], np.cumsum(x)])
    return np.asarray((c[w:] - c[:-w]) / w)


def _fit_uncertainty(k: int, inp: ReviewInputs, st: list[Stretch], tun: Tuning) -> tuple[float, float, float, float]:
    """(drift_mm, end_drift_mm, se_end_mm, pin_mm) of segment k: how well its fit is pinned at the 1 mm level.

    The fit can only be as good as the operator's slow wander lets it: tremor averages out, a drift or a lag
    over ``l_corr_mm`` does not. ``drift``: the signed residual to the final primitive averaged over
    ``l_corr_mm`` (tremor removed; what is left is a stretch the final primitive does not follow - a bump, a
    lag, an end pulled by a tangency or a neighbour). ``end_drift``: the same over the first and last
    ``review_end_window_mm`` (where the program's move ends). ``se_end``: leave out one ``l_corr_mm`` block
    of points at a time, refit, and see how far the fit moves at the segment's ends (a block jackknife: the
    standard error of the end positions given the recording's own correlated wander, not an assumed one).
    ``pin``: how far the final primitive's ends lie from the segment's own free fit (constraints and
    neighbours pulling the fit away from its points)."""
    pc = inp.pieces[k]
    assert pc.prim is not None
    P = piece_points(pc, st, trim=True)
    d = _signed_distance(pc.prim, P)
    w = max(2, round(tun.l_corr_mm / tun.step_mm))
    we = max(2, round(tun.review_end_window_mm / tun.step_mm))
    drift = float(np.max(np.abs(_moving_mean(d, w))))
    end_drift = max(abs(float(np.mean(d[:we]))), abs(float(np.mean(d[-we:]))))
    if inp.joints is None:
        return drift, end_drift, 0.0, 0.0
    ends = np.array([pc.prim.project(np.asarray(inp.joints[k])), pc.prim.project(np.asarray(inp.joints[k + 1]))])
    free = _free_fit(pc.kind, P)
    if free is None:
        return drift, end_drift, 0.0, 0.0
    pin = float(np.max(np.abs(_signed_distance(free, ends))))
    nb = len(P) // w
    if nb < 3:
        # too short for a jackknife: the wander's pinning error over so few correlation lengths
        return drift, end_drift, float(inp.sigma_mm * math.sqrt(2.0)), pin
    base = _signed_distance(free, ends)
    dev = []
    for b in range(nb):
        keep = np.ones(len(P), bool)
        keep[b * w:(b + 1) * w if b < nb - 1 else len(P)] = False
        f = _free_fit(pc.kind, P[keep])
        if f is None:
            continue
        dev.append(_signed_distance(f, ends) - base)
    if len(dev) < 3:
        return drift, end_drift, float(inp.sigma_mm * math.sqrt(2.0)), pin
    D_ = np.array(dev)
    se = np.sqrt((len(D_) - 1) / len(D_) * np.sum((D_ - D_.mean(axis=0)) ** 2, axis=0))
    return drift, end_drift, float(np.max(se)), pin


def _residual_mm(pc: Piece, st: list[Stretch], tun: Tuning) -> float:
    assert pc.prim is not None
    d = np.abs(pc.prim.distance(piece_points(pc, st, trim=True)))
    w = max(1, round(WINDOW_MM / tun.step_mm))
    if len(d) < w:
        return float(np.mean(d))
    return float(np.max(np.convolve(d, np.ones(w) / w, mode="valid")))


def _heading_off_deg(k: int, inp: ReviewInputs, st: list[Stretch], tun: Tuning) -> tuple[float, float]:
    """(median, trend) of the torch heading against the seam tangent over segment k (deg): the median of
    torch heading minus offset minus travel direction, and how much that difference changes from the first
    half of the segment to the second (its ``heading_side_far_mm`` at each end left out, where an operator
    may turn the torch while still moving). The torch follows the seam: on a true arc it turns with the
    tangent, on a true line it does not turn. Two lines meeting at a kink fitted as one arc show a trend of
    about half the sweep (the torch turned at once and the arc gradually, so the torch lags the arc's tangent
    before the kink and leads it after); an arc fitted as a line shows most of its sweep."""
    pc = inp.pieces[k]
    assert pc.prim is not None
    idx = piece_sample_indices(pc, st)
    P = piece_points(pc, st, trim=False)
    if len(idx) < 8:
        return 0.0, 0.0
    h = np.interp(idx, np.arange(len(inp.heading_rad)), inp.heading_rad)
    if isinstance(pc.prim, Circle2):
        # travel on an arc: perpendicular to the radius, in the sense the segment sweeps
        c = pc.prim.center
        travel = np.arctan2(P[:, 1] - c[1], P[:, 0] - c[0]) + np.sign(inp.sweeps_rad[k]) * np.pi / 2
    else:
        travel = np.full(len(h), inp.tangents_rad[k])
    rel = np.degrees(np.angle(np.exp(1j * (h - inp.h_rel_rad - travel))))
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(P, axis=0).T))])
    side = min(tun.heading_side_far_mm, s[-1] / 4)
    mid = (s >= side) & (s <= s[-1] - side)
    half = s < s[-1] / 2
    a, b = rel[mid & half], rel[mid & ~half]
    trend = median(b) - median(a) if len(a) >= 3 and len(b) >= 3 else 0.0
    return median(rel), float(trend)


def _ends(k: int, inp: ReviewInputs) -> list[tuple[int, int]]:
    """The junctions at segment k's two ends that have a neighbour: (junction index, neighbour segment). A
    closed seam's closing junction is index n (``is_corner[n]`` / ``turns_rad[n]`` describe it), also when
    seen from segment 0's start."""
    n = len(inp.pieces)
    closed = inp.turns_rad is not None and len(inp.turns_rad) > n and (
        bool(inp.is_corner[n]) or inp.turns_rad[n] != 0.0)
    out = []
    if k > 0:
        out.append((k, k - 1))
    elif closed and n > 1:
        out.append((n, n - 1))
    if k + 1 < n:
        out.append((k + 1, k + 1))
    elif closed and n > 1:
        out.append((n, 0))
    return out


def _junction_uncertainty(ev: list[SegmentEvidence], inp: ReviewInputs, tun: Tuning) -> list[SegmentEvidence]:
    """Each segment's ``junction_unc_mm`` and ``kink_unc_mm``: at the worse of its ends, the two pinning errors
    of the fits that meet there, combined (``hypot``). The path's worst deviation is mostly at a junction (on
    model A's tuning seeds 62 of the 81 segments more than 0.9 mm off have it within 3 mm of an end): the
    junction is where both fits' errors land. A kink without a corner (``review_smooth_deg`` to
    ``corner_min_deg``) is the worst place: two nearly parallel fits meet there, so a small offset of either
    slides the junction along the seam and off it (10 times the rate of misses above 1 mm of other
    junctions on those seeds)."""
    gap: dict[int, float] = {}
    out = []
    for k, e in enumerate(ev):
        ju = ku = jg = 0.0
        for j, nb in _ends(k, inp):
            u = math.hypot(e.uncert_mm, ev[nb].uncert_mm)
            ju = max(ju, u)
            turn = abs(math.degrees(inp.turns_rad[j])) if inp.turns_rad is not None else 0.0
            if not inp.is_corner[j] and tun.review_smooth_deg <= turn < tun.corner_min_deg:
                ku = max(ku, u)
            if inp.joints is not None and inp.filtered_xy is not None:
                if j not in gap:
                    d = inp.filtered_xy - np.asarray(inp.joints[j])[:2]
                    gap[j] = float(np.sqrt(np.min(np.einsum("ij,ij->i", d, d))))
                jg = max(jg, gap[j])
        out.append(dataclasses.replace(e, junction_unc_mm=ju, kink_unc_mm=ku, joint_gap_mm=jg))
    return out


def review_evidence(inp: ReviewInputs, st: list[Stretch], tun: Tuning) -> list[SegmentEvidence]:
    """The evidence for every segment (see the module docstring)."""
    sigma = inp.sigma_mm
    prm = SegParams(sigma_mm=sigma, penalty_line=tun.seg_penalty_line, penalty_arc=tun.seg_penalty_arc,
                    min_arc_radius_mm=tun.min_arc_radius_mm, max_arc_radius_mm=tun.max_arc_radius_mm,
                    min_arc_sweep_deg=tun.min_arc_sweep_deg, min_seg_mm=tun.min_seg_mm,
                    wobble_rad=inp.wobble_rad if inp.st_heading is not None else None)
    out = []
    for k, pc in enumerate(inp.pieces):
        km, mm, sg, kink = _evidence_costs(k, inp, st, tun, prm)
        res = _residual_mm(pc, st, tun)
        L = max(inp.lengths_mm[k], tun.step_mm)
        drift, end_drift, se_end, pin = _fit_uncertainty(k, inp, st, tun)
        head_off, head_trend = _heading_off_deg(k, inp, st, tun)
        out.append(SegmentEvidence(
            segment=k, kind=pc.kind, length_mm=float(inp.lengths_mm[k]), sigma_mm=float(sigma),
            kind_margin=float(km), merge_margin=float(mm),
            xy_margin=_xy_margin(k, inp, st, tun, tun.step_mm / (sigma ** 2 * tun.l_corr_mm)),
            split_gain=sg,
            resid_mm=res, resid_x_sigma=res / sigma, uncert_mm=float(2 * sigma * math.sqrt(tun.l_corr_mm / L)),
            heading_off_deg=head_off, heading_trend_deg=head_trend,
            sweep_deg=float(abs(np.degrees(inp.sweeps_rad[k]))),
            kink_margin=kink, kink_margin_xy=_kink_margin_xy(k, inp, st, tun, prm),
            turn_next_deg=_turn_next_deg(k, inp),
            turn_gap_mm=_turn_gap_mm(k, inp, st, tun), arc_end_turn_deg=_arc_end_turn_deg(k, inp),
            corners=sum(bool(inp.is_corner[j]) for j in (k, k + 1) if 0 < j < len(inp.is_corner)),
            drift_mm=drift, end_drift_mm=end_drift, se_end_mm=se_end, pin_mm=pin))
    return _junction_uncertainty(out, inp, tun)


# ------------------------------------------------------------------------------------------ verdict
#: the features the classifier weighs (per segment, each larger when the segment is more doubtful)
FEATURES = ("ambiguity", "ambiguity_xy", "split", "resid_x_sigma", "resid_mm", "uncert_mm", "heading", "sigma_mm",
            "short", "se_end", "pin", "end_drift", "heading_trend", "junction_unc", "kink_unc", "joint_gap")


def features(ev: SegmentEvidence) -> Array:
    """The evidence as bounded numbers of order 1 (see :data:`FEATURES`): the margin to the second-best
    hypothesis turned into an ambiguity (10 noise units = 1), the split gain (20 = 1), the residual against
    the recording's own noise (5 sigma = 1) and in mm, the wander's pinning error (mm), the heading
    disagreement (10 deg = 1), the operator's wander (mm), shortness (20 mm / length), and the fit's pinning
    at the 1 mm level: the jackknife standard error of its ends, its ends' distance from its own free fit,
    and the residual drift at its ends (mm, capped at 3), and the torch's turn against the seam's along the
    segment (10 deg = 1)."""
    amb = -min(ev.kind_margin, ev.merge_margin)
    return np.array([
        np.clip(amb, -30.0, 30.0) / 10.0,
        np.clip(-ev.xy_margin, -30.0, 30.0) / 10.0,
        np.clip(ev.split_gain, -30.0, 60.0) / 20.0,
        min(ev.resid_x_sigma, 20.0) / 5.0,
        min(ev.resid_mm, 5.0),
        min(ev.uncert_mm, 5.0),
        min(abs(ev.heading_off_deg), 90.0) / 10.0,
        ev.sigma_mm,
        min(20.0 / max(ev.length_mm, 1e-3), 4.0),
        min(ev.se_end_mm, 3.0),
        min(ev.pin_mm, 3.0),
        min(ev.end_drift_mm, 3.0),
        min(abs(ev.heading_trend_deg), 90.0) / 10.0,
        min(ev.junction_unc_mm, 5.0),
        min(ev.kink_unc_mm, 5.0),
        min(ev.joint_gap_mm, 3.0),
    ])


def doubt_probability(ev: SegmentEvidence, tun: Tuning) -> float:
    """The classifier's probability that this segment makes the program wrong (logistic in
    :func:`features`, weights ``review_weights`` / ``review_bias`` fitted by noisy-OR maximum likelihood on
    operator model A's benchmark seeds; :mod:`smartweldd.bench.review_calibration`)."""
    z = float(np.dot(np.asarray(tun.review_weights), features(ev))) + tun.review_bias
    return float(1.0 / (1.0 + math.exp(-max(min(z, 50.0), -50.0))))


def structural_doubt(ev: SegmentEvidence, tun: Tuning) -> str | None:
    """The structural checks (issue 8): a segmentation that a plausible alternative explains as well, or that
    contradicts what the seam families and the torch say. Each names its reason; fixed thresholds with a
    physical meaning (``review_*`` in :class:`~smartweldd.pipeline.tuning.Tuning`), not fitted."""
    if ev.kind == "line" and ev.length_mm < tun.review_min_line_mm:
        return (f"a line only {ev.length_mm:.1f} mm long: shorter than any straight seam ({tun.review_min_line_mm:.0f} "
                f"mm); it may belong to its neighbour")
    if ev.kind == "arc" and ev.corners == 2:
        return (f"an arc of {ev.sweep_deg:.0f} deg with a corner at both ends: an arc rounds a corner or joins "
                f"its neighbours smoothly; two lines meeting at a kink explain its points too (margin "
                f"{ev.kink_margin_xy:.1f} noise units)")
    if ev.kind == "arc" and ev.kink_margin_xy < tun.review_kink_margin:
        return (f"arc or two lines meeting at a kink: both explain the points nearly equally well (margin "
                f"{ev.kink_margin_xy:.1f} noise units)")
    if ev.kind == "arc" and ev.sweep_deg > 0.0 and \
            ev.length_mm / math.radians(ev.sweep_deg) > tun.review_max_arc_radius_mm:
        return (f"an arc of radius {ev.length_mm / math.radians(ev.sweep_deg):.0f} mm over {ev.sweep_deg:.0f} deg: "
                f"wider than any fillet of the seam families ({tun.review_max_arc_radius_mm:.0f} mm); it may be "
                f"lines meeting at kinks, bowed into one arc by the operator's wander")
    if ev.turn_next_deg < tun.kink_min_deg:
        return (f"this line and the next turn by only {ev.turn_next_deg:.1f} deg, with no dwell or corner "
                f"between them: less than the smallest kink ({tun.kink_min_deg:.0f} deg); it may be one line")
    if ev.arc_end_turn_deg > tun.review_heading_deg:
        return (f"this arc turns by {ev.arc_end_turn_deg:.0f} deg into its neighbour without a corner: an arc meets "
                f"a neighbour tangentially or at a corner, so its end may be misplaced (and the move there has "
                f"the heading of one side only)")
    if ev.turn_gap_mm > tun.review_turn_gap_mm:
        return (f"the corner at an end of this {ev.kind} is {ev.turn_gap_mm:.1f} mm from where the torch turned "
                f"(anywhere in its turn): the corner may be misplaced")
    if abs(ev.heading_off_deg) >= tun.review_heading_deg:
        return f"the torch heading disagrees with the seam by {ev.heading_off_deg:+.0f} deg over this segment"
    return None


def _reason(ev: SegmentEvidence, tun: Tuning) -> str | None:
    """Why one segment is doubtful, or None: the feature that adds most to its doubt, in words."""
    if ev.length_mm < tun.sliver_mm:
        return f"a {ev.kind} only {ev.length_mm:.1f} mm long between its junctions"
    why = structural_doubt(ev, tun)
    if why:
        return why
    p = doubt_probability(ev, tun)
    if p < tun.review_p:
        return None
    contrib = np.asarray(tun.review_weights) * features(ev)
    top = FEATURES[int(np.argmax(contrib))]
    other = "line" if ev.kind == "arc" else "arc"
    why = {
        "ambiguity": (f"{ev.kind} or {other}: both explain the points nearly equally well"
                      if ev.kind_margin <= ev.merge_margin else
                      f"this {ev.kind} and the next may be one primitive: both segmentations nearly equally "
                      f"likely") + f" (margin {min(ev.kind_margin, ev.merge_margin):.1f} noise units)",
        "ambiguity_xy": f"{ev.kind}: the points alone do not tell it from the other segmentation (margin "
                        f"{ev.xy_margin:.1f} noise units)",
        "split": f"this {ev.kind} may hide a feature: two primitives explain its points better (by "
                 f"{ev.split_gain:.1f} noise units)",
        "resid_x_sigma": f"the path leaves the fitted {ev.kind} by {ev.resid_mm:.2f} mm on average over "
                         f"{WINDOW_MM:.0f} mm (noise {ev.sigma_mm:.2f} mm): residual above tolerance",
        "resid_mm": f"the path leaves the fitted {ev.kind} by {ev.resid_mm:.2f} mm on average over "
                    f"{WINDOW_MM:.0f} mm: residual above tolerance",
        "heading": f"the torch heading disagrees with the seam by {ev.heading_off_deg:+.0f} deg over this "
                   f"segment",
        "se_end": f"the fitted {ev.kind}'s ends move by {ev.se_end_mm:.1f} mm when a part of its points is left "
                  f"out: its position is not known to 1 mm; check the weld path along it",
        "pin": f"an end of the fitted {ev.kind} lies {ev.pin_mm:.1f} mm from where its own points put it (pulled "
               f"by a neighbour or a tangency); check the weld path there",
        "end_drift": f"the demonstration runs {ev.end_drift_mm:.2f} mm to one side of the fitted {ev.kind} near an "
                     f"end; check the weld path there",
        "junction_unc": f"where this {ev.kind} meets its neighbour, the wander pins the two fits only to about "
                        f"{ev.junction_unc_mm:.1f} mm together: the junction may lie off the seam; check the weld "
                        f"path there",
        "kink_unc": f"this {ev.kind} meets its neighbour at a kink without a corner, where two nearly parallel fits "
                    f"pinned only to about {ev.kink_unc_mm:.1f} mm together can slide the kink off the seam; check "
                    f"the weld path at the kink",
        "joint_gap": f"a junction of this {ev.kind} lies {ev.joint_gap_mm:.1f} mm from where the torch went: the "
                     f"fits meet off the demonstrated path; check the weld path there",
        "heading_trend": f"the torch turned {ev.heading_trend_deg:+.0f} deg against the seam along this {ev.kind}: "
                         f"it may be two primitives (a line and an arc, or two lines at a kink)",
    }.get(top, f"a {ev.length_mm:.0f} mm {ev.kind} demonstrated with {ev.sigma_mm:.2f} mm wander: its ends are "
               f"only known to about {ev.uncert_mm:.1f} mm")
    return f"{why} (doubt {p:.0%})"


def verdict(evidence: list[SegmentEvidence], tun: Tuning) -> list[ReviewItem]:
    """Review items from the evidence: at most one per segment."""
    out = []
    for ev in evidence:
        why = _reason(ev, tun)
        if why:
            out.append(ReviewItem(ev.segment, why))
    return out


def review_seam(inp: ReviewInputs, st: list[Stretch], tun: Tuning) -> list[ReviewItem]:
    """Every doubt about the extracted seam, at most one per segment."""
    return verdict(review_evidence(inp, st, tun), tun)
