"""The confidence verdict on an extracted seam: which segments an operator should check, and why. Pure.

The extraction always produces a program; this stage says where it is not sure, so a wrong program is not
welded silently (issue 8). Each check uses the recording's own noise (``sigma``, the operator's measured
wander, and the torch heading) rather than fixed amplitudes, so it scales from an expert to a shaky operator:

- *ambiguous segmentation*: the model-selection cost (the segmentation's own criterion: squared distance in
  noise units plus the model penalty, independent fits) of the chosen pieces and of an alternative differ by
  less than ``review_margin`` either way: two neighbours that might be one primitive, or a piece that might be
  a line or an arc (the extraction may have decided on other evidence, the torch heading; then it is close);
- *residual*: somewhere along a primitive (a 5 mm window) the points sit farther from it, on average, than
  ``review_residual_x_sigma`` times the noise and ``review_residual_min_mm`` - the primitive does not explain
  them (a missed feature, or a bias the fit could not remove);
- *heading*: the torch heading over a segment disagrees with the seam tangent plus the operator's constant
  offset by more than ``review_heading_deg`` (the geometry and the torch tell different stories);
- *short*: a segment shorter than ``sliver_mm`` between its junctions (no seam feature is that short).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from smartweldd.pipeline.fitting import Circle2, fit_circle_taubin, fit_line_tls
from smartweldd.pipeline.pieces import Piece, Stretch, join_chunks, piece_points, piece_sample_indices
from smartweldd.pipeline.seam import ReviewItem
from smartweldd.pipeline.tuning import Tuning

Array = NDArray[np.float64]

__all__ = ["ReviewInputs", "ReviewItem", "review_seam"]

WINDOW_MM = 5.0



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


def _kind_cost(pc: Piece, kind: str, st: list[Stretch], scale: float, tun: Tuning) -> float | None:
    """Model-selection cost of ``pc``'s points fitted alone as ``kind`` (None: not a valid arc).

    Circles by Taubin's fit alone (near-unbiased; the LM polish the extraction applies changes these costs by
    far less than ``review_margin`` and was most of this stage's time)."""
    P = piece_points(pc, st, trim=True)
    if kind == "line":
        return float(np.sum(fit_line_tls(P).distance(P) ** 2)) * scale + tun.seg_penalty_line
    c, r = fit_circle_taubin(P)
    length = float(np.sum(np.hypot(*np.diff(P, axis=0).T)))
    if not (np.isfinite(r) and r > 0) or r > tun.max_arc_radius_mm or \
            np.degrees(length / r) < tun.min_arc_sweep_deg:
        return None  # the extraction would call it a line (pieces.fit_piece)
    d = np.hypot(P[:, 0] - c[0], P[:, 1] - c[1]) - r
    return float(np.sum(d * d)) * scale + tun.seg_penalty_arc


def _ambiguity(k: int, inp: ReviewInputs, st: list[Stretch], tun: Tuning, scale: float,
               alone: dict[tuple[int, str], float | None]) -> str | None:
    """``alone``: memo of each piece's cost fitted on its own (piece k is also the neighbour of k - 1)."""
    pc = inp.pieces[k]

    def cost(j: int, kind: str) -> float | None:
        if (j, kind) not in alone:
            alone[(j, kind)] = _kind_cost(inp.pieces[j], kind, st, scale, tun)
        return alone[(j, kind)]

    own = cost(k, pc.kind)
    other_kind = "line" if pc.kind == "arc" else "arc"
    other = cost(k, other_kind)
    if own is None:
        return None
    if other is not None and abs(other - own) < tun.review_margin:
        return f"{pc.kind} or {other_kind}: both explain the points nearly equally well"
    if k + 1 >= len(inp.pieces) or inp.dwell_before[k + 1] or inp.is_corner[k + 1]:
        return None
    nb = inp.pieces[k + 1]
    nb_cost = cost(k + 1, nb.kind)
    if nb_cost is None:
        return None
    for kind in dict.fromkeys((pc.kind, nb.kind)):
        merged = _kind_cost(Piece(kind, join_chunks(pc.chunks + nb.chunks)), kind, st, scale, tun)
        if merged is not None and abs(merged - (own + nb_cost)) < tun.review_margin:
            return f"this {pc.kind} and the next {nb.kind} may be one {kind}: both segmentations nearly " \
                   f"equally likely"
    return None


def _residual(pc: Piece, st: list[Stretch], sigma: float, tun: Tuning) -> str | None:
    assert pc.prim is not None
    d = np.abs(pc.prim.distance(piece_points(pc, st, trim=True)))
    w = max(1, round(WINDOW_MM / tun.step_mm))
    if len(d) < w:
        return None
    worst = float(np.max(np.convolve(d, np.ones(w) / w, mode="valid")))
    limit = max(tun.review_residual_x_sigma * sigma, tun.review_residual_min_mm)
    if worst > limit:
        return f"the path leaves the fitted {pc.kind} by {worst:.2f} mm on average over {WINDOW_MM:.0f} mm " \
               f"(noise {sigma:.2f} mm): residual above tolerance"
    return None


def _heading(k: int, inp: ReviewInputs, st: list[Stretch], tun: Tuning) -> str | None:
    pc = inp.pieces[k]
    assert pc.prim is not None
    idx = piece_sample_indices(pc, st)
    P = piece_points(pc, st, trim=False)
    if len(idx) < 8:
        return None
    h = np.interp(idx, np.arange(len(inp.heading_rad)), inp.heading_rad)
    if isinstance(pc.prim, Circle2):
        # travel on an arc: perpendicular to the radius, in the sense the segment sweeps
        c = pc.prim.center
        travel = np.arctan2(P[:, 1] - c[1], P[:, 0] - c[0]) + np.sign(inp.sweeps_rad[k]) * np.pi / 2
    else:
        travel = np.full(len(h), inp.tangents_rad[k])
    res = np.degrees(np.angle(np.exp(1j * (h - inp.h_rel_rad - travel))))
    off = float(np.median(res))
    if abs(off) > tun.review_heading_deg:
        return f"the torch heading disagrees with the seam by {off:+.0f} deg over this segment"
    return None


def review_seam(inp: ReviewInputs, st: list[Stretch], tun: Tuning) -> list[ReviewItem]:
    """Every doubt about the extracted seam, at most one (the first found) per segment."""
    scale = tun.step_mm / (inp.sigma_mm ** 2 * tun.l_corr_mm)
    out: list[ReviewItem] = []
    alone: dict[tuple[int, str], float | None] = {}
    for k, pc in enumerate(inp.pieces):
        if inp.lengths_mm[k] < tun.sliver_mm:
            why: str | None = f"a {pc.kind} only {inp.lengths_mm[k]:.1f} mm long between its junctions"
        else:
            why = _ambiguity(k, inp, st, tun, scale, alone) or _residual(pc, st, inp.sigma_mm, tun) or \
                _heading(k, inp, st, tun)
        if why:
            out.append(ReviewItem(k, why))
    return out
