"""Stage 4: segmentation of the moving stretches of the path into lines and arcs. Pure numpy.

The thesis (Algorithms 3.1-3.3) thresholded the per-sample direction angle gamma against a reference value.
That broke on three things: the wrap of gamma at -pi, the operator's low-frequency wander (0.1-0.6 mm) that
moves gamma by more than any threshold on a slow line, and small arcs whose gamma changes fast. Here instead:

1. the path is resampled by arc length (``STEP_MM``), so neither the operator's speed nor the sample rate nor
   dwelling weighs points; angles never appear, so nothing wraps;
2. the stretch is cut into primitives by *dynamic programming with model selection*: over candidate break
   points every ``CAND_MM``, choose the partition that minimises
   ``sum_seg (integral of squared fit distance) / (sigma^2 * L_CORR) + penalty(kind)``. Line and circle
   residuals of every candidate segment come in O(1) from prefix sums of the point moments (a circle's
   geometric error is approximated by Kasa's algebraic one divided by 4 r^2), so the table is vectorised.
   ``L_CORR`` is the correlation length of the operator's wander: points closer than that are not independent
   evidence, which is what stops slow wander from being cut into many short lines. An arc costs more than a
   line, so a stretch is a line unless a circle fits clearly better; arcs need r >= 0.75 * min_arc_radius_mm.
   The band of candidate lengths is bounded (``MAX_SEG_MM``), so the cost is linear in the path length;
   collinear pieces of a longer line are merged afterwards.
3. each break point is then refined to the resampling step.

S-curves split by themselves: no single circle fits two arcs bending opposite ways.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from smartweldd.pipeline.tuning import DEFAULT as _D

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

# the values and their reasons live in smartweldd.pipeline.tuning; these names are the segmentation's view
STEP_MM = _D.step_mm
CAND_MM = _D.cand_mm
MAX_SEG_MM = _D.max_seg_mm
L_CORR_MM = _D.l_corr_mm
L_CORR_H_MM = _D.l_corr_h_mm


@dataclass(frozen=True)
class SegParams:
    """Model-selection knobs for one DP run (the extraction builds them from its Tuning; the defaults are
    the Tuning defaults, for tests)."""

    sigma_mm: float = _D.fit_tol_mm
    penalty_line: float = _D.seg_penalty_line
    penalty_arc: float = _D.seg_penalty_arc
    min_arc_radius_mm: float = _D.min_arc_radius_mm
    max_arc_radius_mm: float = _D.max_arc_radius_mm
    min_arc_sweep_deg: float = _D.min_arc_sweep_deg
    min_seg_mm: float = _D.min_seg_mm
    #: a line-line turn this sharp inside a stretch of movement is suspicious: operators stop at corners
    corner_min_deg: float = _D.corner_min_deg
    kink_min_deg: float = _D.kink_min_deg
    #: extra cost of such a turn when it competes with a fillet arc
    penalty_sharp_turn: float = _D.seg_penalty_arc
    #: the operator's heading wobble (rad); None: the torch heading is not used
    wobble_rad: float | None = None


def resample_by_arclength(s_mm: Array, values: Array, step_mm: float = STEP_MM) -> tuple[Array, Array]:
    """Resample ``values`` (N, k), given at path positions ``s_mm`` (N,, non-decreasing), every ``step_mm``.

    Returns (positions s (M,), values (M, k)). Repeated s (standing still) keep the first value.
    """
    s = np.asarray(s_mm, dtype=float)
    keep = np.concatenate([[True], np.diff(s) > 1e-9])
    s, v = s[keep], np.asarray(values, dtype=float)[keep]
    total = s[-1] - s[0]
    m = max(2, int(np.floor(total / step_mm)) + 1)
    grid = s[0] + np.linspace(0.0, total, m)
    out = np.column_stack([np.interp(grid, s, v[:, k]) for k in range(v.shape[1])])
    return grid, out


class _Moments:
    """Prefix sums of point moments for O(1) line/circle residuals of any index range [i, j]."""

    def __init__(self, P: Array, heading: Array | None = None) -> None:
        self.offset = P.mean(axis=0)
        x = P[:, 0] - self.offset[0]
        y = P[:, 1] - self.offset[1]
        z = x * x + y * y
        cols = np.stack([np.ones_like(x), x, y, x * x, x * y, y * y, z, x * z, y * z, z * z], axis=1)
        self.cum = np.vstack([np.zeros((1, cols.shape[1])), np.cumsum(cols, axis=0)])
        self.hcum: Array | None = None
        if heading is not None:
            # the heading relative to the travel direction, kept unwrapped (it is not centred: a line's
            # direction is compared with it on the right branch)
            u = np.arange(len(P), dtype=float)
            h = np.asarray(heading, dtype=float)
            hc = np.stack([u, u * u, h, u * h, h * h], axis=1)
            self.hcum = np.vstack([np.zeros((1, 5)), np.cumsum(hc, axis=0)])

    def heading_costs(self, i: IntArray, j: IntArray, r: Array, step: float) -> tuple[Array, Array]:
        """Misfit (rad^2, summed over points) of the heading for [i, j] as a line and as an arc.

        Along a line the torch heading (minus the operator's constant offset) is the line's direction, along
        an arc of radius r it turns by step / r per point, the way the data turn."""
        assert self.hcum is not None
        S = self.cum[j + 1] - self.cum[i]
        n, sx, sy, sxx, sxy, syy = (S[..., k] for k in range(6))
        cxx = sxx - sx * sx / n
        cxy = sxy - sx * sy / n
        cyy = syy - sy * sy / n
        H = self.hcum[j + 1] - self.hcum[i]
        su, suu, sh, suh, shh = (H[..., k] for k in range(5))
        phi0 = 0.5 * np.arctan2(2 * cxy, cxx - cyy)
        phi = phi0 + np.pi * np.round((sh / n - phi0) / np.pi)
        line = np.maximum(shh - 2 * phi * sh + n * phi * phi, 0.0)
        cuu = suu - su * su / n
        cuh = suh - su * sh / n
        chh = shh - sh * sh / n
        with np.errstate(divide="ignore", invalid="ignore"):
            b = np.sign(cuh) * step / r
            arc = np.where(np.isfinite(b), np.maximum(chh - 2 * b * cuh + b * b * cuu, 0.0), np.inf)
        return line, arc

    def costs(self, i: IntArray, j: IntArray) -> tuple[Array, Array, Array]:
        """(line SSE, circle SSE, circle radius) for inclusive index ranges [i, j] (broadcast arrays)."""
        S = self.cum[j + 1] - self.cum[i]
        n, sx, sy, sxx, sxy, syy, sz, sxz, syz, szz = (S[..., k] for k in range(10))
        cxx = sxx - sx * sx / n
        cxy = sxy - sx * sy / n
        cyy = syy - sy * sy / n
        tr = cxx + cyy
        line_sse = np.maximum(0.5 * (tr - np.sqrt((cxx - cyy) ** 2 + 4 * cxy * cxy)), 0.0)
        # Kasa: minimise sum (z - a x - b y - c)^2, normal equations solved by Cramer's rule
        a11, a12, a13, a22, a23, a33 = sxx, sxy, sx, syy, sy, n
        b1, b2, b3 = sxz, syz, sz
        c11 = a22 * a33 - a23 * a23
        c12 = a13 * a23 - a12 * a33
        c13 = a12 * a23 - a13 * a22
        c22 = a11 * a33 - a13 * a13
        c23 = a12 * a13 - a11 * a23
        c33 = a11 * a22 - a12 * a12
        det = a11 * c11 + a12 * c12 + a13 * c13
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / det
            a = (c11 * b1 + c12 * b2 + c13 * b3) * inv
            b = (c12 * b1 + c22 * b2 + c23 * b3) * inv
            c = (c13 * b1 + c23 * b2 + c33 * b3) * inv
            res = np.maximum(szz - (a * b1 + b * b2 + c * b3), 0.0)
            r2 = c + 0.25 * (a * a + b * b)
            r = np.sqrt(np.where(r2 > 0, r2, np.nan))
            circ_sse = res / (4.0 * r2)
        circ_sse = np.where(np.isfinite(circ_sse) & (r2 > 0), circ_sse, np.inf)
        return line_sse, circ_sse, np.where(np.isfinite(r), r, np.inf)


def hypothesis_costs(mom: _Moments, i: IntArray, j: IntArray, prm: SegParams,
                     step: float) -> tuple[Array, Array]:
    """Model-selection cost of [i, j] as a line and as an arc (inf: not a valid arc, or shorter than
    ``min_seg_mm``): the DP's criterion, also used by the review to score whole alternative hypotheses."""
    line_sse, circ_sse, r = mom.costs(i, j)
    length = (j - i) * step
    scale = step / (prm.sigma_mm**2 * L_CORR_MM)
    c_line = line_sse * scale + prm.penalty_line
    if prm.wobble_rad is not None and mom.hcum is not None:
        # the torch heading as a second, independent witness (see segment_points)
        h_line, h_arc = mom.heading_costs(i, j, r, step)
        hscale = step / (prm.wobble_rad**2 * L_CORR_H_MM)
        c_line = c_line + h_line * hscale
        circ_sse = circ_sse + h_arc * hscale / scale
    sweep_deg = np.degrees(length / np.where(np.isfinite(r) & (r > 0), r, np.inf))
    arc_ok = (r >= 0.75 * prm.min_arc_radius_mm) & (r <= prm.max_arc_radius_mm) & \
        (sweep_deg >= prm.min_arc_sweep_deg)
    c_arc = np.where(arc_ok, circ_sse * scale + prm.penalty_arc, np.inf)
    too_short = length < prm.min_seg_mm - 1e-9
    return np.where(too_short, np.inf, c_line), np.where(too_short, np.inf, c_arc)


def _seg_cost(mom: _Moments, i: IntArray, j: IntArray, prm: SegParams,
              step: float) -> tuple[Array, NDArray[np.bool_]]:
    """Model-selection cost of [i, j] as the better of line and arc, and whether that is the arc."""
    c_line, c_arc = hypothesis_costs(mom, i, j, prm, step)
    is_arc = np.asarray(c_arc < c_line)
    return np.asarray(np.where(is_arc, c_arc, c_line), dtype=float), is_arc


def segment_points(P: Array, prm: SegParams, step: float = STEP_MM,
                   heading: Array | None = None) -> list[tuple[str, int, int]]:
    """Partition resampled points P (M, 2) into primitives: [(kind, i0, i1 inclusive)], consecutive ones share
    their break point index.

    ``heading`` (M,, rad, unwrapped), the torch heading at each point minus the operator's offset from the
    travel direction, with ``prm.wobble_rad``, adds to each candidate's cost the heading's misfit (about the
    line's direction; about a ramp of the circle's curvature for an arc) in units of the wobble: the torch
    follows the travel direction, so it tells a small arc (heading turns steadily) from a kink or a short
    polyline (heading steps, constant in between) where a shaky operator's points cannot.
    """
    M = len(P)
    if M < 3:
        return [("line", 0, M - 1)]
    mom = _Moments(P, heading if prm.wobble_rad is not None else None)
    cstep = max(1, round(CAND_MM / step))
    cand = np.arange(0, M, cstep)  # sorted and unique; np.unique would import numpy.ma (pipeline.robust)
    if cand[-1] != M - 1:
        cand = np.append(cand, M - 1)
    K = len(cand)
    band = max(1, int(np.ceil(MAX_SEG_MM / CAND_MM)))
    # cost table C[b, k] for the segment cand[b - 1 - k] .. cand[b]
    bi = np.arange(K)[:, None]
    ai = bi - 1 - np.arange(band)[None, :]
    valid = ai >= 0
    ai_c = np.where(valid, ai, 0)
    cost, is_arc = _seg_cost(mom, cand[ai_c], cand[bi.repeat(band, axis=1)], prm, step)
    cost = np.where(valid, cost, np.inf)
    best = np.full(K, np.inf)
    best[0] = 0.0
    back = np.zeros(K, dtype=np.int64)
    for b in range(1, K):
        lo = max(0, b - band)
        tot = best[b - 1::-1][: b - lo] + cost[b, : b - lo]
        k = int(np.argmin(tot))
        best[b] = tot[k]
        back[b] = b - 1 - k
    if not np.isfinite(best[K - 1]):
        return [("line", 0, M - 1)]
    cuts = [K - 1]
    while cuts[-1] != 0:
        cuts.append(int(back[cuts[-1]]))
    cuts.reverse()
    segs = []
    for a, b in itertools.pairwise(cuts):
        k = b - 1 - a
        segs.append(("arc" if bool(is_arc[b, k]) else "line", int(cand[a]), int(cand[b])))
    segs = _refine_breaks(mom, segs, prm, step, cstep)
    return _fillets_for_sharp_turns(P, mom, segs, prm, step)


def _direction(P: Array) -> Array:
    d = P - P.mean(axis=0)
    u = np.linalg.eigh(d.T @ d)[1][:, 1]
    return u if np.dot(P[-1] - P[0], u) >= 0 else -u


def _fillets_for_sharp_turns(P: Array, mom: _Moments, segs: list[tuple[str, int, int]], prm: SegParams,
                             step: float) -> list[tuple[str, int, int]]:
    """Replace polylines with sharp turns by line-arc-line where a fillet explains the data as well.

    The operator stops and re-orients at every sharp corner (bench-public README), so a line-line turn of
    ``corner_min_deg`` or more *without* a dwell is most likely a small arc that the DP cut into a few short
    lines (a 90 deg arc of r = 8 mm is within 0.5 mm of a three-piece polyline). Each such chain is re-fitted
    as line + arc + line with both break points searched near it; the arc version wins unless the polyline
    is better by more than ``penalty_sharp_turn`` per sharp turn it needs.
    """
    def turn_deg(u: Array, v: Array) -> float:
        return float(np.degrees(np.arctan2(u[0] * v[1] - u[1] * v[0], u @ v)))

    k = 0
    segs = list(segs)
    while k < len(segs) - 1:
        if not (segs[k][0] == "line" and segs[k + 1][0] == "line"):
            k += 1
            continue
        dirs = [_direction(P[a:b + 1]) for kind, a, b in segs[k:k + 3] if kind == "line"]
        t1 = turn_deg(dirs[0], dirs[1])
        t2 = turn_deg(dirs[1], dirs[2]) if len(dirs) == 3 else 0.0
        short_middle = len(dirs) == 3 and (segs[k + 1][2] - segs[k + 1][1]) * step < 15.0
        m = k + 1
        if abs(t1) >= prm.corner_min_deg:
            # extend the chain over a short middle line that turns sharply again
            if short_middle and abs(t2) >= prm.corner_min_deg:
                m += 1
            n_sharp = m - k
        elif short_middle and min(abs(t1), abs(t2)) >= prm.kink_min_deg and t1 * t2 > 0:
            # two kinks the same way within 15 mm: kinks sit alone on long sides, so this is an arc
            m += 1
            n_sharp = 1
        elif k + 2 < len(segs) and segs[k + 2][0] == "arc" and \
                (segs[k + 1][2] - segs[k + 1][1]) * step < 15.0 and abs(t1) >= prm.kink_min_deg:
            # line, short line, arc with kinks the same way: the short line (and the end of the line before
            # it) is an arc running into the next one (S-curves after a corner); re-fit as line + arc
            if _into_arc(P, mom, segs, k, t1, prm, step):
                k += 2
            else:
                k += 1
            continue
        else:
            k += 1
            continue
        a0, a1 = segs[k][1], segs[k][2]
        b0, b1 = segs[m][1], segs[m][2]
        reach = round(25.0 / step)
        lo_min = a0 + round(prm.min_seg_mm / step)
        hi_max = b1 - round(prm.min_seg_mm / step)
        ii = np.arange(max(lo_min, a1 - reach), a1 + 1)
        jj = np.arange(b0, min(hi_max, b0 + reach) + 1)
        if ii.size == 0 or jj.size == 0:
            k = m + 1
            continue
        I, J = np.meshgrid(ii, jj, indexing="ij")
        ok = round(prm.min_seg_mm / step) <= J - I
        line_a, _, _ = mom.costs(np.full_like(I, a0), I)
        line_b, _, _ = mom.costs(J, np.full_like(J, b1))
        _, circ, r = mom.costs(I, J)
        scale = step / (prm.sigma_mm**2 * L_CORR_MM)
        sweep = np.degrees((J - I) * step / np.maximum(r, 1e-9))
        valid = ok & (r >= 0.75 * prm.min_arc_radius_mm) & (r <= prm.max_arc_radius_mm) & \
            (sweep >= prm.min_arc_sweep_deg)
        total = np.where(valid, (line_a + circ + line_b) * scale, np.inf) + \
            2 * prm.penalty_line + prm.penalty_arc
        current = sum(float(_kind_cost(mom, kd, np.array([i0]), np.array([i1]), prm, step)[0])
                      for kd, i0, i1 in segs[k:m + 1]) + (n_sharp + 1) * prm.penalty_line
        best = np.unravel_index(int(np.argmin(total)), total.shape)
        if np.isfinite(total[best]) and total[best] < current + n_sharp * prm.penalty_sharp_turn:
            i, j = int(I[best]), int(J[best])
            segs[k:m + 1] = [("line", a0, i), ("arc", i, j), ("line", j, b1)]
            k += 2
        else:
            k = m + 1
    return segs


def _into_arc(P: Array, mom: _Moments, segs: list[tuple[str, int, int]], k: int, t1: float, prm: SegParams,
              step: float) -> bool:
    """segs[k] line, segs[k+1] short line, segs[k+2] arc: replace k, k+1 by line + arc if that is cheaper."""
    _, a0, a1 = segs[k]
    _, b0, b1 = segs[k + 1]
    _, c0, c1 = segs[k + 2]
    # the short line must also turn into the arc the same way
    d1 = _direction(P[b0:b1 + 1])
    Q = P[c0:min(c1, c0 + round(8.0 / step)) + 1]
    if len(Q) < 3:
        return False
    d2 = _direction(Q)
    t2 = float(np.degrees(np.arctan2(d1[0] * d2[1] - d1[1] * d2[0], d1 @ d2)))
    if abs(t2) < prm.kink_min_deg or t1 * t2 <= 0:
        return False
    reach = round(25.0 / step)
    ii = np.arange(max(a0 + round(prm.min_seg_mm / step), a1 - reach), a1 + 1)
    ii = ii[b1 - ii >= round(prm.min_seg_mm / step)]
    if ii.size == 0:
        return False
    line_a, _, _ = mom.costs(np.full_like(ii, a0), ii)
    _, circ, r = mom.costs(ii, np.full_like(ii, b1))
    scale = step / (prm.sigma_mm**2 * L_CORR_MM)
    sweep = np.degrees((b1 - ii) * step / np.maximum(r, 1e-9))
    valid = (r >= 0.75 * prm.min_arc_radius_mm) & (r <= prm.max_arc_radius_mm) & \
        (sweep >= prm.min_arc_sweep_deg)
    total = np.where(valid, (line_a + circ) * scale, np.inf) + prm.penalty_line + prm.penalty_arc
    current = float(_kind_cost(mom, "line", np.array([a0]), np.array([a1]), prm, step)[0]) + \
        float(_kind_cost(mom, "line", np.array([b0]), np.array([b1]), prm, step)[0]) + 2 * prm.penalty_line
    j = int(np.argmin(total))
    if not (np.isfinite(total[j]) and total[j] < current + prm.penalty_sharp_turn):
        return False
    i = int(ii[j])
    segs[k:k + 2] = [("line", a0, i), ("arc", i, b1)]
    return True


def _kind_cost(mom: _Moments, kind: str, i: IntArray, j: IntArray, prm: SegParams, step: float) -> Array:
    line_sse, circ_sse, _ = mom.costs(i, j)
    scale = step / (prm.sigma_mm**2 * L_CORR_MM)
    sse = circ_sse if kind == "arc" else line_sse
    length = (j - i) * step
    return np.where(length < prm.min_seg_mm - 1e-9, np.inf, sse * scale)


def _refine_breaks(mom: _Moments, segs: list[tuple[str, int, int]], prm: SegParams, step: float,
                   cstep: int) -> list[tuple[str, int, int]]:
    """Move each break point within +-one candidate step to the best resampled index, kinds kept."""
    segs = list(segs)
    for k in range(len(segs) - 1):
        ka, a0, m0 = segs[k]
        kb, _, b1 = segs[k + 1]
        m = np.arange(max(a0 + 1, m0 - cstep), min(b1 - 1, m0 + cstep) + 1)
        if m.size == 0:
            continue
        tot = _kind_cost(mom, ka, np.full_like(m, a0), m, prm, step) + \
            _kind_cost(mom, kb, m, np.full_like(m, b1), prm, step)
        if not np.isfinite(tot).any():
            continue
        mb = int(m[int(np.argmin(tot))])
        segs[k] = (ka, a0, mb)
        segs[k + 1] = (kb, mb, b1)
    return segs
