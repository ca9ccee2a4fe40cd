"""Short excursions off the seam ("bumps", issue 8): found on the first segmentation pass, left out of the fits.

A hand guiding a torch sometimes leaves the seam sideways by a few millimetres and comes back within a
fraction of a second (a jerk, a bump against the part). The seam did not do that, so those points are no
evidence of it; kept, they pull a least-squares fit by up to a millimetre, and the model selection cuts them
into short pieces of their own - MoveL and MoveJ that follow the bump, or an arc replaced by lines.

An excursion is told from the operator's slow wander and from seam features by its shape in time and along
the path, measured against the first pass's pieces (under-segmented on purpose, so a bump is not cut there):

- the residual to the piece's primitive, minus its running median over ``excursion_window_mm`` either side
  (what the slow wander and a small misfit of the piece leave), peaks above ``excursion_peak_mm`` (and above
  ``excursion_peak_sigma`` times the measured wander) on one side of the path;
- it lasts at most ``excursion_max_s`` (the wander's correlation time is seconds);
- it leaves the course the path keeps on either side of it (a circle or line fitted to the
  ``excursion_flank_mm`` of path before and after it) by ``excursion_peak_mm`` too: a seam feature that the
  first pass misfitted (a fillet's residual hump) lies on that course, a bump does not. Near a break between
  two pieces the residual is taken to the nearer of their primitives, since the first pass may put its break
  a few mm off, or at the excursion itself.

Pure numpy; the values are in :class:`smartweldd.pipeline.tuning.Tuning`.
"""

from __future__ import annotations

import itertools

import numpy as np
from numpy.typing import NDArray

from smartweldd.pipeline.fitting import Circle2, Primitive, fit_circle_taubin, fit_line_tls
from smartweldd.pipeline.pieces import Piece, Stretch
from smartweldd.pipeline.tuning import DEFAULT as D
from smartweldd.pipeline.tuning import Tuning

Array = NDArray[np.float64]


def signed_residual_mm(prim: Primitive, P: Array) -> Array:
    """Distance of each point of ``P`` (M, 2) to ``prim``, signed: left of a line's direction or outside a
    circle positive."""
    if isinstance(prim, Circle2):
        return np.asarray(np.linalg.norm(P - prim.center, axis=1) - prim.radius)
    d = P - prim.point
    return np.asarray(prim.direction[0] * d[:, 1] - prim.direction[1] * d[:, 0])


def running_median(x: Array, half: int) -> Array:
    """The median of ``x[i - half : i + half + 1]`` for each i, the ends padded with the end values
    (``np.partition``: ``np.median`` would import ``numpy.ma``, see :mod:`smartweldd.pipeline.robust`)."""
    if len(x) == 0:
        return x.copy()
    pad = np.concatenate([np.full(half, x[0]), x, np.full(half, x[-1])])
    win = np.lib.stride_tricks.sliding_window_view(pad, 2 * half + 1)
    return np.asarray(np.partition(win, half, axis=1)[:, half])


def _runs(mask: NDArray[np.bool_]) -> list[tuple[int, int]]:
    """(a, b) inclusive index ranges where ``mask`` is True."""
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1).tolist(), (np.flatnonzero(d == -1) - 1).tolist(), strict=True))


def stretch_residuals_mm(st: list[Stretch], pieces: list[Piece], near_mm: float) -> list[Array]:
    """Per stretch, each resampled point's signed residual (:func:`signed_residual_mm`) to its piece's
    primitive; within ``near_mm`` of a break inside the stretch, to whichever of the two primitives meeting
    there is nearer (the first pass may put the break a few mm off, or at an excursion). NaN where no piece
    owns a point."""
    res = [np.full(len(stc.P), np.nan) for stc in st]
    owner: list[list[tuple[int, int, Primitive]]] = [[] for _ in st]
    for pc in pieces:
        if pc.prim is None:
            continue
        for s, i0, i1 in pc.chunks:
            res[s][i0:i1 + 1] = signed_residual_mm(pc.prim, st[s].P[i0:i1 + 1])
            owner[s].append((i0, i1, pc.prim))
    reach = max(1, round(near_mm / D.step_mm))
    for s, chunks in enumerate(owner):
        chunks.sort(key=lambda c: c[0])
        for (a0, a1, pa), (b0, b1, pb) in itertools.pairwise(chunks):
            lo, hi = max(a0, a1 - reach), min(b1, b0 + reach)
            if hi <= lo:
                continue
            P = st[s].P[lo:hi + 1]
            ra, rb = signed_residual_mm(pa, P), signed_residual_mm(pb, P)
            res[s][lo:hi + 1] = np.where(np.abs(ra) <= np.abs(rb), ra, rb)
    return res


def _off_local_course_mm(P: Array, a: int, b: int, flank: int) -> float:
    """How far the points ``P[a:b + 1]`` leave the course the path keeps on either side of them: the largest
    distance to a circle (a line when the points are collinear) fitted to the ``flank`` points before and
    after. A seam feature the first pass misfitted lies on that course, an excursion does not."""
    F = np.vstack([P[a - flank:a], P[b + 1:b + 1 + flank]])
    c, r = fit_circle_taubin(F)
    prim: Primitive = Circle2(c, r) if np.isfinite(r) and 0.0 < r < D.max_arc_radius_mm else fit_line_tls(F)
    return float(np.max(prim.distance(P[a:b + 1])))


def find_excursions(st: list[Stretch], pieces: list[Piece], sigma_mm: float, t_s: Array,
                    tun: Tuning) -> list[tuple[int, int, int]]:
    """(stretch, i0, i1 inclusive) ranges of resampled points that are an excursion off the seam (module
    docstring), on the fitted first-pass ``pieces``; ``t_s`` the recording's sample times."""
    half = max(1, round(tun.excursion_window_mm / tun.step_mm))
    flank = round(tun.excursion_flank_mm / tun.step_mm)
    peak = max(tun.excursion_peak_mm, tun.excursion_peak_sigma * sigma_mm)
    low = 0.5 * peak
    out: list[tuple[int, int, int]] = []
    for s, r in enumerate(stretch_residuals_mm(st, pieces, tun.excursion_window_mm)):
        if len(r) < 2 * flank + 3 or np.isnan(r).any():
            continue
        h = r - running_median(r, half)
        t = np.interp(st[s].idx, np.arange(len(t_s)), t_s)
        for sign in (1.0, -1.0):
            for a, b in _runs(sign * h > low):
                if np.max(sign * h[a:b + 1]) < peak or t[b] - t[a] > tun.excursion_max_s:
                    continue
                # widen to where the excursion leaves and rejoins the path's own course
                while a > 0 and sign * h[a - 1] > sigma_mm:
                    a -= 1
                while b < len(h) - 1 and sign * h[b + 1] > sigma_mm:
                    b += 1
                if a < flank or b > len(h) - 1 - flank:
                    continue
                if _off_local_course_mm(st[s].P, a, b, flank) >= peak:
                    out.append((s, a, b))
    return out


def without_points(st: list[Stretch], drop: list[tuple[int, int, int]]) -> list[Stretch]:
    """The stretches with the resampled points of ``drop`` left out (their sample ranges unchanged)."""
    keep = [np.ones(len(stc.P), dtype=bool) for stc in st]
    for s, i0, i1 in drop:
        keep[s][i0:i1 + 1] = False
    return [Stretch(P=stc.P[k], idx=stc.idx[k], sample_range=stc.sample_range) if not k.all() else stc
            for stc, k in zip(st, keep, strict=True)]
