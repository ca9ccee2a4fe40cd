"""The extraction pipeline: one validated recording in, one :class:`~smartweldd.pipeline.seam.Seam` out.

:func:`extract_seam` is a sequence of named pure stages, each returning a small dataclass:

1. :func:`track_tool`        FK, filtering, dwell detection                    -> :class:`ToolTrack`
2. :func:`cut_stretches`     stretches of movement (a pause without a torch turn joins two), resampled by
                             arc length                                        -> list of :class:`Stretch`
3. :func:`segment_stretches` two-pass DP segmentation, noise measured on pass 1 -> :class:`Segmentation`
4. :func:`fit_seam_model`    merge / classify / joint refinement until stable   -> :class:`SeamModel`
5. :func:`seam_geometry`     end points, sweeps, tangents per primitive         -> list of :class:`SegmentGeometry`
6. :func:`build_seam`        headings, height, speed, diagnostics               -> :class:`Seam`
7. :func:`~smartweldd.pipeline.review.review_evidence`, :func:`~smartweldd.pipeline.review.verdict`
                             the confidence verdict (:mod:`smartweldd.pipeline.review`)

Pure: no I/O, no logging; the processing diagnostics go into ``Seam.diagnostics`` as plain arrays for the
daemon's MCAP log and the plot tool. Every threshold is in :class:`smartweldd.pipeline.tuning.Tuning`.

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

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from smartweldd.config import PipelineConfig
from smartweldd.errors import ProcessingError
from smartweldd.kinematics import RobotModel
from smartweldd.pipeline import filtering as flt
from smartweldd.pipeline.excursions import find_excursions, without_points
from smartweldd.pipeline.fitting import (
    Circle2,
    Line2,
    Primitive,
    Tangency,
    junction_point,
    refine_jointly,
    turn_angle_rad,
)
from smartweldd.pipeline.orientation import heading_rel_rad, segment_headings
from smartweldd.pipeline.pieces import (
    Piece,
    Stretch,
    absorb_short_lines,
    absorb_slivers,
    arc_sweep_rad,
    demote_flat_arcs,
    end_point,
    fit_piece,
    heading_turn_rad,
    join_chunks,
    kink_for_gentle_arc,
    kink_in_line,
    merged_if_one_primitive,
    merged_if_torch_straight,
    move_breaks,
    noise_estimate_mm,
    piece_points,
    piece_sample_indices,
    split_into_lines,
    split_kinked_arcs,
    straighten_zigzags,
    tangency_plausible,
    wobble_estimate_rad,
)
from smartweldd.pipeline.recording import Recording
from smartweldd.pipeline.review import ReviewInputs, SegmentEvidence, review_evidence, verdict
from smartweldd.pipeline.robust import median
from smartweldd.pipeline.seam import ReviewItem, Seam, Segment
from smartweldd.pipeline.segmentation import SegParams, resample_by_arclength, segment_points
from smartweldd.pipeline.speed import seam_height_mm, shoelace_area_mm2, travel_speed_mm_s
from smartweldd.pipeline.tuning import Tuning, tuning_from_config

Array = NDArray[np.float64]


# ------------------------------------------------------------------------------------------ 1. tool track
@dataclass(frozen=True)
class ToolTrack:
    """The TCP along the recording: raw and filtered positions (N, 3) mm, speed mm/s, heading rad."""

    t_s: Array
    pos_mm: Array
    filtered_mm: Array
    vel_mm_s: Array
    speed_mm_s: Array
    moving: NDArray[np.bool_]
    heading_rad: Array
    tilt_deg: Array

    @property
    def last_moving(self) -> int:
        return int(np.flatnonzero(self.moving)[-1])

    @property
    def start_xy(self) -> Array:
        """The first TCP sample: the operator put the torch on the first weld point, then pressed record."""
        return np.asarray(self.pos_mm[0, :2])

    @property
    def end_xy(self) -> Array:
        return np.asarray(self.filtered_mm[self.last_moving, :2])


def track_tool(rec: Recording, tun: Tuning, model: RobotModel, tool: flt.ToolPath | None = None) -> ToolTrack:
    """FK of every sample, the low-passed path, its speed and the moving mask (dwells excluded).

    ``tool``: the FK of ``rec`` computed already (the incremental driver does it while the operator records)."""
    t = rec.t_s
    tp = flt.tool_path(rec.q_deg, model) if tool is None else tool
    pf = flt.smooth(tp.pos_mm, t, tun.filter_window_s)
    vel = np.gradient(pf, t, axis=0)
    moving = flt.moving_mask(pf, t, dwell_speed_mm_s=tun.dwell_speed_mm_s, min_dwell_s=tun.min_dwell_s,
                             window_s=tun.filter_window_s)
    if not moving.any():
        raise ProcessingError(f"{rec.source}: the torch never moves along a seam (speed stays below "
                              f"{tun.dwell_speed_mm_s} mm/s)")
    return ToolTrack(t, tp.pos_mm, pf, vel, np.linalg.norm(vel, axis=1), moving, tp.heading_rad, tp.tilt_deg)


# ------------------------------------------------------------------------------------------ 2. stretches
def moving_runs(tr: ToolTrack, tun: Tuning) -> list[tuple[int, int]]:
    """The sample ranges (a, b exclusive) the segmentation treats as one stretch of movement each.

    A run of movement longer than ``min_stretch_mm`` of path is a stretch; two of them are one stretch when
    the torch did not re-orient (``reorient_min_deg``) while it stood between them: a *hesitation*, where the
    operator's speed dropped near zero without a corner (issue 8). Operators stop and turn the torch at
    corners; a pause inside a line or an arc is no evidence of a seam feature, and cutting the stretch there
    would let it split a line in two, or give the last few mm of an arc to the line after it and call the
    pause a corner. The segmentation finds any corner inside the joined stretch from the geometry, as it does
    where the torch turns without a dwell. A stop where the path goes on in another direction (by
    ``hesitation_max_turn_deg``: a sharp corner, or the operator going back along the seam) is no hesitation
    even when the torch did not turn, and stays a cut: joined, a back-and-forth recording became one stretch of
    hairpins whose tangency tests cost 4x the whole extraction (issue 10's 5 and 10 min recordings)."""
    s_mm = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(tr.filtered_mm[:, :2], axis=0), axis=1))])
    out: list[tuple[int, int]] = []
    for a, b, val in flt.runs(tr.moving):
        if not val or s_mm[b - 1] - s_mm[a] < tun.min_stretch_mm:
            continue
        if out:
            turned = abs(float(np.degrees(tr.heading_rad[a] - tr.heading_rad[out[-1][1] - 1])))
            if turned < tun.reorient_min_deg and \
                    _travel_turn_deg(tr.filtered_mm, s_mm, out[-1][1] - 1, a) < tun.hesitation_max_turn_deg:
                out[-1] = (out[-1][0], b)
                continue
        out.append((a, b))
    return out


#: the path length over which the travel direction into and out of a stop is taken (mm)
_TRAVEL_DIR_MM = 2.0


def _travel_turn_deg(pf: Array, s_mm: Array, e: int, a: int) -> float:
    """The angle between the travel direction into sample ``e`` (over the last ``_TRAVEL_DIR_MM`` before it)
    and out of sample ``a`` (over the first ``_TRAVEL_DIR_MM`` after it), deg: 0 straight on, 180 back."""
    i0 = min(int(np.searchsorted(s_mm, s_mm[e] - _TRAVEL_DIR_MM)), e - 1)
    j1 = max(int(np.searchsorted(s_mm, s_mm[a] + _TRAVEL_DIR_MM)), a + 1)
    d_in, d_out = pf[e, :2] - pf[max(0, i0), :2], pf[min(len(pf) - 1, j1), :2] - pf[a, :2]
    n = float(np.linalg.norm(d_in) * np.linalg.norm(d_out))
    if n == 0.0:
        return 0.0
    return float(np.degrees(np.arccos(np.clip(float(np.dot(d_in, d_out)) / n, -1.0, 1.0))))


def cut_stretches(tr: ToolTrack, tun: Tuning, source: str) -> list[Stretch]:
    """The stretches of movement (:func:`moving_runs`), each resampled every ``step_mm`` of table-plane arc
    length."""
    pf = tr.filtered_mm
    s_mm = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pf[:, :2], axis=0), axis=1))])
    sample_idx = np.arange(len(tr.t_s), dtype=float)
    out: list[Stretch] = []
    for a, b in moving_runs(tr, tun):
        _, vals = resample_by_arclength(s_mm[a:b], np.column_stack([tr.pos_mm[a:b, :2], sample_idx[a:b]]),
                                        tun.step_mm)
        out.append(Stretch(P=vals[:, :2], idx=vals[:, 2], sample_range=(a, b)))
    if not out:
        raise ProcessingError(f"{source}: no stretch of movement longer than {tun.min_stretch_mm} mm")
    return out


# ------------------------------------------------------------------------------------------ 3. segmentation
@dataclass
class Segmentation:
    """Pieces of the second DP pass, the noise measured by the first, and the torch's travel reference."""

    pieces: list[Piece]
    dwell_before: list[bool]   # per piece: is the junction before it a dwell
    sigma_mm: float            # the operator's wander as the second pass's fits measure it
    sigma_measured_mm: float   # ... as the first pass measured it (diagnostics)
    wobble_rad: float          # the operator's heading wobble (pass 1)
    h_rel_rad: float           # torch heading relative to the travel direction
    st_heading: list[Array]    # per stretch: travel direction the torch gives at each resampled point
    #: sample ranges (a, b inclusive) of the excursions off the seam left out (smartweldd.pipeline.excursions),
    #: widened by the filter's half window: the travel speed is not taken over them
    excursions: list[tuple[int, int]] = field(default_factory=list)


def _seg_params(tun: Tuning, sigma: float, boost: float, wobble: float | None) -> SegParams:
    return SegParams(sigma_mm=sigma, penalty_line=tun.seg_penalty_line * boost,
                     penalty_arc=tun.seg_penalty_arc * boost, min_arc_radius_mm=tun.min_arc_radius_mm,
                     max_arc_radius_mm=tun.max_arc_radius_mm, min_arc_sweep_deg=tun.min_arc_sweep_deg,
                     min_seg_mm=tun.min_seg_mm, corner_min_deg=tun.corner_min_deg, kink_min_deg=tun.kink_min_deg,
                     penalty_sharp_turn=tun.seg_penalty_arc * boost, wobble_rad=wobble)


def _dp_pieces(st: list[Stretch], prm: SegParams, st_heading: list[Array]) -> tuple[list[Piece], list[bool]]:
    pieces: list[Piece] = []
    dwell_before: list[bool] = []
    for si, stc in enumerate(st):
        for j, (kind, i0, i1) in enumerate(segment_points(stc.P, prm, heading=st_heading[si])):
            pieces.append(Piece(kind, [(si, i0, i1)]))
            dwell_before.append(j == 0)
    for pc in pieces:
        fit_piece(pc, st)
    return pieces, dwell_before


def track_heading_rel_rad(tr: ToolTrack, tun: Tuning) -> float:
    """The torch heading relative to the travel direction over the track's moving samples."""
    return heading_rel_rad(tr.heading_rad, tr.vel_mm_s[:, :2], tr.moving & (tr.speed_mm_s > 2 * tun.dwell_speed_mm_s))


def segment_stretches(tr: ToolTrack, st: list[Stretch], tun: Tuning, h_rel_rad: float | None = None) -> Segmentation:
    """Two DP passes. The first, at ``fit_tol_mm`` and boosted penalties (under-segmenting on purpose: over-cut
    pieces would hide the wander), only measures this operator's wander and heading wobble; the second
    selects models against that measured noise, so an expert's small arcs and kinks are found while a shaky
    operator's wander is not cut into pieces.

    ``h_rel_rad``: the torch heading offset to use (a long recording's blocks take the first block's,
    :mod:`smartweldd.pipeline.blocks`); by default :func:`track_heading_rel_rad` of ``tr``.

    Between them, short excursions off the seam (:mod:`smartweldd.pipeline.excursions`) that the first pass
    shows are removed from ``st``, in place."""
    heading = tr.heading_rad
    h_rel = track_heading_rel_rad(tr, tun) if h_rel_rad is None else h_rel_rad
    sample_idx = np.arange(len(tr.t_s), dtype=float)
    st_heading = [np.unwrap(np.interp(stc.idx, sample_idx, heading) - h_rel) for stc in st]
    prm1 = _seg_params(tun, tun.fit_tol_mm, tun.pass1_penalty_boost, None)
    p1, _ = _dp_pieces(st, prm1, st_heading)
    sigma1 = max(tun.sigma_floor_mm, noise_estimate_mm(p1))
    dropped: list[tuple[int, int]] = []
    found = find_excursions(st, p1, sigma1, tr.t_s, tun) if tun.drop_excursions else []
    if found:
        # bumps off the seam are no evidence of it: the stretches lose them (in place, so every later stage
        # and the caller see the same points), and the first pass measures the noise again without them
        half = 0.5 * tun.filter_window_s  # the smoothed speed smears the excursion by the filter's half window
        t_at = [(np.interp(st[s].idx[i0], sample_idx, tr.t_s), np.interp(st[s].idx[i1], sample_idx, tr.t_s))
                for s, i0, i1 in found]
        dropped = [(int(np.searchsorted(tr.t_s, ta - half)), int(np.searchsorted(tr.t_s, tb + half, side="right")) - 1)
                   for ta, tb in t_at]
        st[:] = without_points(st, found)
        st_heading = [np.unwrap(np.interp(stc.idx, sample_idx, heading) - h_rel) for stc in st]
        p1, _ = _dp_pieces(st, prm1, st_heading)
        sigma1 = max(tun.sigma_floor_mm, noise_estimate_mm(p1))
    wobble = max(tun.wobble_floor_rad, wobble_estimate_rad(p1, st_heading))
    pieces, dwell_before = _dp_pieces(st, _seg_params(tun, sigma1, 1.0, wobble), st_heading)
    sigma = max(tun.sigma_floor_mm, noise_estimate_mm(pieces))
    return Segmentation(pieces, dwell_before, sigma, sigma1, wobble, h_rel, st_heading, dropped)


# ------------------------------------------------------------------------------------------ 4. seam model
@dataclass
class SeamModel:
    """The primitives in travel order with their junctions: ``joints[k]`` between piece k-1 and k
    (``joints[0]``, ``joints[n]`` the seam ends), corner flags and signed turns (rad) per junction."""

    pieces: list[Piece]
    dwell_before: list[bool]
    closed: bool
    tied: bool                 # closed, and the start lies inside one primitive (first and last share it)
    joints: list[Array]
    is_corner: list[bool]
    turns: list[float]
    tangent_at: set[int]


def clean_pieces(pieces: list[Piece], dwell_before: list[bool], st: list[Stretch], sigma: float, tun: Tuning,
                 heading: Array) -> None:
    """Merge neighbours that are one primitive (collinear pieces of a long line, a pause mid-line), absorb
    slivers and short lines, split kinked arcs and straighten zigzags; in place."""
    absorb_slivers(pieces, dwell_before, st)
    absorb_short_lines(pieces, dwell_before, st, sigma, tun)
    merged = True
    while merged and len(pieces) > 1:
        merged = False
        for k in range(len(pieces) - 1):
            m = merged_if_one_primitive(pieces[k], pieces[k + 1], st, tun.merge_max_deg,
                                        end_point(pieces[k], st, first=False))
            if m is None:
                m = merged_if_torch_straight(pieces[k], pieces[k + 1], st, tun, heading, sigma)
            if m is not None:
                pieces[k:k + 2] = [m]
                dwell_before[k:k + 2] = [dwell_before[k]]
                merged = True
                break
    split_kinked_arcs(pieces, dwell_before, st, sigma, tun, heading)
    straighten_zigzags(pieces, dwell_before, st, sigma, tun)


def close_seam(tr: ToolTrack, pieces: list[Piece], st: list[Stretch], tun: Tuning) -> tuple[bool, bool]:
    """(closed, tied): closed when the seam ends near its start; tied when one primitive runs through the
    start point (it is then split there, and both halves share one fit)."""
    closed = bool(np.hypot(*(tr.start_xy - tr.end_xy)) <= tun.closed_tol_mm) and len(pieces) >= 2
    if not closed:
        return False, False
    m = merged_if_one_primitive(pieces[-1], pieces[0], st, tun.merge_max_deg, tr.start_xy)
    if m is None:
        return True, False
    pieces[0].prim = pieces[-1].prim = m.prim
    return True, True


@dataclass(frozen=True)
class Junctions:
    joints: list[Array]
    is_corner: list[bool]
    turns: list[float]


def _junction_near(tr: ToolTrack, st: list[Stretch], a: Piece, b: Piece, k: int, n: int,
                   dwell: bool) -> tuple[Array, float]:
    """Where the data put junction k, and how far the torch re-oriented there (deg, dwells only)."""
    if k == n:
        return 0.5 * (tr.start_xy + tr.end_xy), 0.0
    i_end = st[a.chunks[-1][0]].sample_range[1] - 1
    i_beg = st[b.chunks[0][0]].sample_range[0]
    if dwell and i_beg >= i_end:
        near = tr.filtered_mm[i_end:i_beg + 1, :2].mean(axis=0)
        return near, abs(float(np.degrees(tr.heading_rad[i_beg] - tr.heading_rad[i_end])))
    return end_point(a, st, first=False), 0.0


def place_junctions(tr: ToolTrack, st: list[Stretch], mdl: SeamModel, tun: Tuning,
                    corner_flags: list[bool] | None) -> Junctions:
    """Junction points, corner flags (``corner_flags`` keeps given ones) and signed turns of ``mdl``."""
    pieces, n, closed = mdl.pieces, len(mdl.pieces), mdl.closed
    joints: list[Array] = [np.zeros(2)] * (n + 1)
    is_corner = [False] * (n + 1)
    turns = [0.0] * (n + 1)
    for k in range(1, n + 1 if closed else n):
        a, b = pieces[k - 1], pieces[k % n]
        assert a.prim is not None and b.prim is not None
        if k == n and mdl.tied:
            joints[k] = a.prim.project(tr.start_xy)
            continue
        near, reorient = _junction_near(tr, st, a, b, k, n, mdl.dwell_before[k % n])
        if k in mdl.tangent_at:
            # a tangent junction is the tangent point, wherever the (rounded) data put the break
            shift = tun.tangent_max_shift_mm
        elif isinstance(a.prim, Line2) and isinstance(b.prim, Line2):
            # two lines meet where they cross; at a kink the DP break can be several mm off
            shift = tun.line_junction_shift_mm
        else:
            shift = tun.max_junction_shift_mm
        J = junction_point(a.prim, b.prim, near, max_shift_mm=shift)
        turns[k] = turn_angle_rad(a.prim, b.prim, J)
        tdeg = abs(np.degrees(turns[k]))
        is_corner[k] = bool(tdeg >= tun.corner_min_deg or
                            (reorient >= tun.reorient_min_deg and tdeg >= tun.kink_min_deg))
        if corner_flags is not None:
            is_corner[k] = corner_flags[k]
        if k == n and not is_corner[k]:
            # a smooth closing junction: along the tangent the geometry cannot place it, the first TCP
            # sample (on the first weld point by protocol) can
            J = 0.5 * (a.prim.project(tr.start_xy) + b.prim.project(tr.start_xy))
        joints[k] = J
    if closed:
        joints[0] = joints[n]
    else:
        assert pieces[0].prim is not None and pieces[-1].prim is not None
        joints[0] = pieces[0].prim.project(tr.start_xy)
        joints[n] = pieces[-1].prim.project(tr.end_xy)
    return Junctions(joints, is_corner, turns)


def _blocks(mdl: SeamModel) -> list[int]:
    """Fit block per piece: a tied closed seam's last piece shares the first one's primitive."""
    block = list(range(len(mdl.pieces)))
    if mdl.tied:
        block[-1] = 0
    return block


def find_tangencies(tr: ToolTrack, st: list[Stretch], mdl: SeamModel, seg: Segmentation,
                    tun: Tuning) -> list[Tangency]:
    """Smooth junctions touching an arc are tangent (line-arc, S-curves); records them in ``mdl.tangent_at``.

    The tangency test weighs its misfit in units of the first pass's noise (``sigma_measured_mm``): the second
    pass over-segments on purpose, so its pieces' residuals understate the operator's wander (by 20-40 % for
    a shaky operator) and would call a tangent junction whose arc ran a few mm into the line a kink."""
    n, block = len(mdl.pieces), _blocks(mdl)
    tangencies = []
    for k in range(1, n + 1 if mdl.closed else n):
        if k == n and mdl.tied:
            continue
        pa, pb = mdl.pieces[k - 1], mdl.pieces[k % n]
        if "arc" not in (pa.kind, pb.kind):
            continue
        if mdl.is_corner[k]:
            # a sharp turn into an arc without a dwell: where a line ran into a small fillet while the torch
            # turned (issue 8), the free fits meet at 30-45 deg; the points decide, with the break moved
            if mdl.dwell_before[k % n] or abs(np.degrees(mdl.turns[k])) >= tun.tangent_corner_max_deg or \
                    not tangency_plausible(pa, pb, st, seg.sigma_measured_mm):
                continue
            mdl.is_corner[k] = False
        elif not (abs(np.degrees(mdl.turns[k])) < tun.corner_min_deg and
                  (tangency_plausible(pa, pb, st, seg.sigma_measured_mm) or
                   abs(np.degrees(heading_turn_rad(pa, pb, st, mdl.joints[k], tr.heading_rad, seg.h_rel_rad)))
                   < tun.heading_smooth_deg)):
            continue
        tangencies.append(Tangency(block[k - 1], block[k % n]))
        mdl.tangent_at.add(k)
    return tangencies


def end_dwell_stop(tr: ToolTrack, tun: Tuning) -> int:
    """One past the last sample of the end dwell that the open seam's end anchor averages: the first
    ``end_anchor_s`` of it (a fixed span, so a later stop press does not move the anchor)."""
    lm = tr.last_moving
    return int(np.searchsorted(tr.t_s, tr.t_s[lm] + tun.end_anchor_s, side="right"))


def _slow_corner_anchor(tr: ToolTrack, st: list[Stretch], pc: Piece, J: Array, tun: Tuning) -> Array | None:
    """A sharp corner without a detected dwell: the operator still stopped there, only not long or still
    enough for the dwell detector; the slow samples near the corner sit on it, while two lines meeting at
    30-45 deg place their intersection 1.5-2x their offset error along them."""
    a_, b_ = st[pc.chunks[0][0]].sample_range
    pos, speed = tr.pos_mm, tr.speed_mm_s
    near = np.flatnonzero((np.hypot(pos[a_:b_, 0] - J[0], pos[a_:b_, 1] - J[1]) < tun.slow_corner_radius_mm) &
                          (speed[a_:b_] < tun.slow_corner_speed_factor * tun.dwell_speed_mm_s))
    if near.size and tr.t_s[a_ + near[-1]] - tr.t_s[a_ + near[0]] >= tun.slow_corner_min_s:
        return np.asarray(pos[a_ + near, :2].mean(axis=0))
    return None


def collect_anchors(tr: ToolTrack, st: list[Stretch], mdl: SeamModel,
                    tun: Tuning) -> list[tuple[int, Array, float]]:
    """(block, point, weight) the joint fit must pass near: the first TCP sample, the end dwell, the mean
    TCP of each corner dwell (the operator holds the torch on the corner)."""
    n, block, pos = len(mdl.pieces), _blocks(mdl), tr.pos_mm
    anchors: list[tuple[int, Array, float]] = [(block[0], pos[0, :2], tun.start_anchor_weight)]
    if mdl.closed and not mdl.tied:
        anchors.append((block[n - 1], pos[0, :2], tun.start_anchor_weight))
    if not mdl.closed and tr.last_moving + 1 < len(tr.t_s):
        anchors.append((block[n - 1], pos[tr.last_moving + 1:end_dwell_stop(tr, tun), :2].mean(axis=0),
                        tun.dwell_anchor_weight))
    for k in range(1, n):
        if not mdl.is_corner[k]:
            continue
        dm: Array | None = None
        if mdl.dwell_before[k]:
            i_end = st[mdl.pieces[k - 1].chunks[-1][0]].sample_range[1]
            i_beg = st[mdl.pieces[k].chunks[0][0]].sample_range[0]
            if i_beg > i_end:
                dm = pos[i_end:i_beg, :2].mean(axis=0)
        else:
            dm = _slow_corner_anchor(tr, st, mdl.pieces[k], mdl.joints[k], tun)
        if dm is not None:
            anchors += [(block[k - 1], dm, tun.dwell_anchor_weight), (block[k], dm, tun.dwell_anchor_weight)]
    return anchors


def refine_primitives(st: list[Stretch], mdl: SeamModel, tangencies: list[Tangency],
                      anchors: list[tuple[int, Array, float]]) -> None:
    """One joint least-squares fit of all primitives with the tangencies and anchors; in place."""
    n, block = len(mdl.pieces), _blocks(mdl)
    pts: list[list[Array]] = [[] for _ in range(n)]
    wts: list[list[Array]] = [[] for _ in range(n)]
    for k, pc in enumerate(mdl.pieces):
        P = piece_points(pc, st, trim=True)
        pts[block[k]].append(P)
        wts[block[k]].append(np.ones(len(P)))
    for bi, pt, w in anchors:
        pts[bi].append(pt[None])
        wts[bi].append(np.array([np.sqrt(w)]))
    nb = max(block) + 1
    prims: list[Primitive] = [mdl.pieces[block.index(i)].prim for i in range(nb)]  # type: ignore[misc]
    refined = refine_jointly([np.vstack(pts[i]) for i in range(nb)], prims, tangencies,
                             point_weights=[np.concatenate(wts[i]) for i in range(nb)])
    for k, pc in enumerate(mdl.pieces):
        pc.prim = refined[block[k]]


def _model_round(tr: ToolTrack, st: list[Stretch], seg: Segmentation, tun: Tuning) -> tuple[SeamModel, bool]:
    """One merge / classify / refine round; True when it changed the model (then it runs again)."""
    pieces, dwell_before = seg.pieces, seg.dwell_before
    clean_pieces(pieces, dwell_before, st, seg.sigma_mm, tun, tr.heading_rad)
    closed, tied = close_seam(tr, pieces, st, tun)
    mdl = SeamModel(pieces, dwell_before, closed, tied, [], [], [], set())
    j = place_junctions(tr, st, mdl, tun, None)
    mdl.joints, mdl.is_corner, mdl.turns = j.joints, j.is_corner, j.turns
    tangencies = find_tangencies(tr, st, mdl, seg, tun)
    anchors = collect_anchors(tr, st, mdl, tun)
    # fit everything together, move the break points to where the refined primitives meet, fit once more
    for it in range(2):
        refine_primitives(st, mdl, tangencies, anchors)
        j = place_junctions(tr, st, mdl, tun, mdl.is_corner)
        mdl.joints, mdl.turns = j.joints, j.turns
        if it == 0:
            move_breaks(pieces, st, mdl.joints, dwell_before)
    demoted = demote_flat_arcs(pieces, st, mdl.joints, seg.sigma_mm, tun, tr.heading_rad)
    mergeable = any(pieces[k].kind == pieces[k + 1].kind == "line" and
                    abs(np.degrees(mdl.turns[k + 1])) <= tun.merge_max_deg for k in range(len(pieces) - 1))
    return mdl, demoted or mergeable


def _piece_length_mm(mdl: SeamModel, st: list[Stretch], k: int) -> float:
    """Length of piece k between its junctions, along its primitive."""
    pc = mdl.pieces[k]
    assert pc.prim is not None
    p0, p1 = np.asarray(pc.prim.project(mdl.joints[k])), np.asarray(pc.prim.project(mdl.joints[k + 1]))
    if isinstance(pc.prim, Circle2):
        return abs(arc_sweep_rad(pc.prim, p0, p1, piece_points(pc, st, trim=False))) * pc.prim.radius
    return float(np.hypot(*(p1 - p0)))


def absorb_degenerate(mdl: SeamModel, st: list[Stretch], tun: Tuning) -> bool:
    """Fold a piece that the refined junctions leave shorter than ``sliver_mm`` into its neighbour; True if
    one was. No seam feature is that short: it is the operator overshooting a corner and coming back (the
    excursion's points fit a line of their own), which would otherwise become a sub-millimetre move with a
    heading of its own at the corner."""
    n = len(mdl.pieces)
    if n <= 2:
        return False
    for k in range(n):
        if _piece_length_mm(mdl, st, k) >= tun.sliver_mm:
            continue
        pcs, dwell = mdl.pieces, mdl.dwell_before
        size = [sum(i1 - i0 for _, i0, i1 in pcs[j].chunks) if 0 <= j < n else -1 for j in (k - 1, k + 1)]
        if size[0] >= size[1]:
            pcs[k - 1].chunks = join_chunks(pcs[k - 1].chunks + pcs[k].chunks)
            fit_piece(pcs[k - 1], st)
        else:
            pcs[k + 1].chunks = join_chunks(pcs[k].chunks + pcs[k + 1].chunks)
            fit_piece(pcs[k + 1], st)
        del pcs[k], dwell[k]
        # a junction is a dwell exactly when the pieces meeting there lie in different stretches
        for j in range(1, len(pcs)):
            dwell[j] = pcs[j - 1].chunks[-1][0] != pcs[j].chunks[0][0]
        return True
    return False


def split_gentle_arcs(mdl: SeamModel, st: list[Stretch], sigma: float, tun: Tuning) -> bool:
    """Replace each gentle arc not tangent at both ends that is a rounded kink
    (:func:`~smartweldd.pipeline.pieces.kink_for_gentle_arc`) by two lines; True if any (the model is then
    refitted)."""
    n, pieces = len(mdl.pieces), mdl.pieces
    found: list[tuple[int, int]] = []
    for k, pc in enumerate(pieces):
        before = k if k > 0 else (n if mdl.closed else -1)
        if not isinstance(pc.prim, Circle2) or (before in mdl.tangent_at and (k + 1) in mdl.tangent_at):
            continue
        p0, p1 = pc.prim.project(mdl.joints[k]), pc.prim.project(mdl.joints[k + 1])
        sweep = float(np.degrees(arc_sweep_rad(pc.prim, p0, p1, piece_points(pc, st, trim=False))))
        mk = kink_for_gentle_arc(pc, st, sigma, tun, sweep)
        if mk is not None:
            found.append((k, mk))
    for k, mk in reversed(found):
        split_into_lines(pieces, mdl.dwell_before, k, mk, st)
    return bool(found)


def split_misfit_lines(mdl: SeamModel, st: list[Stretch], sigma: float, tun: Tuning) -> bool:
    """Replace each line that hides a kink (:func:`~smartweldd.pipeline.pieces.kink_in_line`) by two lines;
    True if any (the model is then refitted)."""
    if not tun.split_misfit_lines:
        return False
    pieces = mdl.pieces
    found = [(k, mk) for k, pc in enumerate(pieces) if (mk := kink_in_line(pc, st, sigma, tun)) is not None]
    for k, mk in reversed(found):
        split_into_lines(pieces, mdl.dwell_before, k, mk, st)
    return bool(found)


def fit_seam_model(tr: ToolTrack, st: list[Stretch], seg: Segmentation, tun: Tuning,
                   max_rounds: int = 3) -> SeamModel:
    """Merge / classify / refine until the model is stable: the refinement can show that two pieces are one
    primitive after all, or that an "arc" bends less than an arc must (then it is a line and we go again).
    A round that leaves a degenerate piece (:func:`absorb_degenerate`) is redone without it (at most twice,
    not counted in ``max_rounds``)."""
    rounds, redone, split, split_lines = 0, 0, False, False
    while True:
        mdl, changed = _model_round(tr, st, seg, tun)
        if redone < 2 and absorb_degenerate(mdl, st, tun):
            redone += 1
            continue
        if not split and split_gentle_arcs(mdl, st, seg.sigma_mm, tun):
            split = True
            continue
        if not split_lines and split_misfit_lines(mdl, st, seg.sigma_measured_mm, tun):
            split_lines = True
            continue
        rounds += 1
        if not changed or rounds >= max_rounds:
            return mdl


# ------------------------------------------------------------------------------------------ 5. geometry
@dataclass(frozen=True)
class SegmentGeometry:
    prim: Primitive
    p0: Array
    p1: Array
    sweep: float  # signed (rad), 0 on a line
    tan0: float   # travel direction at the start (rad, any branch)


def seam_geometry(st: list[Stretch], mdl: SeamModel) -> list[SegmentGeometry]:
    """End points on each primitive (its junctions projected), the sweep, the tangent angle at the start."""
    geo: list[SegmentGeometry] = []
    for k, pc in enumerate(mdl.pieces):
        assert pc.prim is not None
        p0, p1 = np.asarray(pc.prim.project(mdl.joints[k])), np.asarray(pc.prim.project(mdl.joints[k + 1]))
        if isinstance(pc.prim, Circle2):
            sweep = arc_sweep_rad(pc.prim, p0, p1, piece_points(pc, st, trim=False))
            t0 = pc.prim.tangent_at(p0)
            geo.append(SegmentGeometry(pc.prim, p0, p1, sweep, float(np.arctan2(t0[1], t0[0]))))
        else:
            d = p1 - p0
            t0 = d / np.linalg.norm(d) if np.linalg.norm(d) > 1e-9 else pc.prim.direction
            geo.append(SegmentGeometry(pc.prim, p0, p1, 0.0, float(np.arctan2(t0[1], t0[0]))))
    return geo


# ------------------------------------------------------------------------------------------ 6. the seam
def torch_headings(tr: ToolTrack, st: list[Stretch], mdl: SeamModel, geo: list[SegmentGeometry],
                   h_rel: float) -> list[tuple[float, float]]:
    """(start, end) unwrapped heading per segment: the seam's tangent + ``h_rel``, on the branch the
    operator's torch took near each segment start (J6 winding follows the demonstration)."""
    heading = tr.heading_rad
    recorded = []
    for pc, g in zip(mdl.pieces, geo, strict=True):
        idx = piece_sample_indices(pc, st)
        head = idx[: max(1, len(idx) // 4)].astype(int)
        rel = np.angle(np.exp(1j * (heading[head] - g.tan0 - h_rel)))
        recorded.append(median(heading[head] - rel))
    n = len(mdl.pieces)
    corner_before = [True] + [mdl.is_corner[k] for k in range(1, n)]
    return segment_headings([g.tan0 for g in geo], [g.sweep for g in geo], corner_before, h_rel, recorded)


def _segments(geo: list[SegmentGeometry], hs: list[tuple[float, float]], z: float) -> list[Segment]:
    out = []
    for k, (g, (h0, h1)) in enumerate(zip(geo, hs, strict=True)):
        s0 = (float(g.p0[0]), float(g.p0[1]), z)
        s1 = (float(g.p1[0]), float(g.p1[1]), z)
        if isinstance(g.prim, Circle2):
            c = g.prim.center
            out.append(Segment("arc", s0, s1, h0, h1, center_mm=(float(c[0]), float(c[1]), z),
                               radius_mm=float(g.prim.radius), sweep_rad=float(g.sweep), source=(k,)))
        else:
            out.append(Segment("line", s0, s1, h0, h0, source=(k,)))
    return out


def _diagnostics(tr: ToolTrack, st: list[Stretch], mdl: SeamModel, seg: Segmentation, z: float,
                 review: list[ReviewItem], evidence: list[SegmentEvidence]) -> dict[str, object]:
    n = len(mdl.pieces)
    return {
        "t_s": tr.t_s, "tcp_raw_mm": tr.pos_mm, "tcp_filtered_mm": tr.filtered_mm, "speed_mm_s": tr.speed_mm_s,
        "moving_mask": tr.moving, "heading_rad": tr.heading_rad, "tilt_deg": tr.tilt_deg,
        "segments": [{"kind": pc.kind, "i0": int(piece_sample_indices(pc, st)[0]),
                      "i1": int(np.ceil(piece_sample_indices(pc, st)[-1]))} for pc in mdl.pieces],
        "circles": [{"center": [float(pc.prim.center[0]), float(pc.prim.center[1])],
                     "radius": float(pc.prim.radius)} for pc in mdl.pieces if isinstance(pc.prim, Circle2)],
        "corners": [[float(mdl.joints[k][0]), float(mdl.joints[k][1]), z] for k in range(1, n + 1)
                    if mdl.is_corner[k]],
        "fit_rms_mm": [pc.rms for pc in mdl.pieces],
        "turns_deg": [float(np.degrees(mdl.turns[k])) for k in range(1, n + 1)],
        "heading_rel_deg": float(np.degrees(seg.h_rel_rad)),
        "noise_mm": seg.sigma_measured_mm,
        "review": [{"segment": r.segment, "reason": r.reason} for r in review],
        "review_evidence": [ev.to_dict() for ev in evidence],
    }


def _speed_mask(tr: ToolTrack, seg: Segmentation) -> NDArray[np.bool_]:
    """The moving samples the travel speed is taken over: an excursion off the seam (and the filter's
    smear of it) adds sideways speed the weld must not copy."""
    if not seg.excursions:
        return tr.moving
    keep = tr.moving.copy()
    for a, b in seg.excursions:
        keep[a:b + 1] = False
    return keep if keep.any() else tr.moving


def build_seam(rec: Recording, tr: ToolTrack, st: list[Stretch], seg: Segmentation, mdl: SeamModel,
               geo: list[SegmentGeometry], review: list[ReviewItem],
               evidence: list[SegmentEvidence] | None = None) -> Seam:
    """The seam skill: segments with headings, corners, height, speed, closure, diagnostics."""
    z = seam_height_mm(tr.pos_mm[:, 2], tr.moving)
    v = travel_speed_mm_s(tr.speed_mm_s, _speed_mask(tr, seg))
    segments = _segments(geo, torch_headings(tr, st, mdl, geo, seg.h_rel_rad), z)
    n = len(mdl.pieces)
    corner_after = tuple(mdl.is_corner[k] for k in range(1, n + 1 if mdl.closed else n))
    direction = None
    if mdl.closed:
        poly = np.vstack([sg.point_at(np.linspace(0, 1, 16, endpoint=False))[:, :2] for sg in segments])
        direction = "ccw" if shoelace_area_mm2(poly) > 0 else "cw"
    start = tr.start_xy
    return Seam(segments=tuple(segments), corner_after=corner_after, closed=mdl.closed,
                direction=direction, z_mm=z, speed_mm_s=v, heading_rel_rad=seg.h_rel_rad,  # type: ignore[arg-type]
                origin_mm=(float(start[0]), float(start[1]), z),
                q_start_deg=tuple(float(x) for x in rec.q_deg[0]),
                diagnostics=_diagnostics(tr, st, mdl, seg, z, review, evidence or []),
                review=tuple(review))


def _review_inputs(tr: ToolTrack, seg: Segmentation, mdl: SeamModel, geo: list[SegmentGeometry]) -> ReviewInputs:
    lengths = [abs(g.sweep) * g.prim.radius if isinstance(g.prim, Circle2) else float(np.hypot(*(g.p1 - g.p0)))
               for g in geo]
    # the first pass's noise: the second pass over-segments on purpose, so its residuals understate the wander
    return ReviewInputs(tr.heading_rad, seg.h_rel_rad, seg.sigma_measured_mm, mdl.pieces, mdl.dwell_before,
                        mdl.is_corner, [g.tan0 for g in geo], [g.sweep for g in geo], lengths,
                        seg.st_heading, seg.wobble_rad, mdl.joints, mdl.turns, tr.filtered_mm[:, :2])


@dataclass(frozen=True)
class FittedSeam:
    """Stages 4, 5 and 7 done: what :func:`build_seam` turns into the seam (with a track for its diagnostics).

    Kept by the incremental driver (:mod:`smartweldd.pipeline.incremental`), which rebuilds the seam of a
    longer recording from it when the fit cannot have changed."""

    stretches: list[Stretch]
    segmentation: Segmentation
    model: SeamModel
    geometry: list[SegmentGeometry]
    review: list[ReviewItem]
    evidence: list[SegmentEvidence]


def fit_and_review(tr: ToolTrack, st: list[Stretch], seg: Segmentation, tun: Tuning) -> FittedSeam:
    """Stages 4, 5 and 7 on a segmentation (edited in place by the fit)."""
    mdl = fit_seam_model(tr, st, seg, tun)
    geo = seam_geometry(st, mdl)
    evidence = review_evidence(_review_inputs(tr, seg, mdl, geo), st, tun)
    return FittedSeam(st, seg, mdl, geo, verdict(evidence, tun), evidence)


def seam_of(rec: Recording, tr: ToolTrack, f: FittedSeam) -> Seam:
    """Stage 6 and the finiteness check."""
    return check_seam_finite(build_seam(rec, tr, f.stretches, f.segmentation, f.model, f.geometry, f.review,
                                        f.evidence), rec.source)


def extract_seam(rec: Recording, cfg: PipelineConfig | Tuning, model: RobotModel) -> Seam:
    """Turn a validated recording into the seam skill: the stages of the module docstring, in order."""
    tun = cfg if isinstance(cfg, Tuning) else tuning_from_config(cfg)
    tr = track_tool(rec, tun, model)
    from smartweldd.pipeline import blocks  # a long recording's extraction in blocks (it imports this module)

    if blocks.is_long(rec.duration_s):
        return blocks.extract_long(rec, tr, tun)
    st = cut_stretches(tr, tun, rec.source)
    seg = segment_stretches(tr, st, tun)
    return seam_of(rec, tr, fit_and_review(tr, st, seg, tun))


def check_seam_finite(seam: Seam, source: str) -> Seam:
    """The last word before a program is built from the seam: every number finite, else a ProcessingError
    (exit 2) naming the segment - never a program, nor a crash deeper down."""
    for k, sg in enumerate(seam.segments):
        vals = [*sg.start_mm, *sg.end_mm, sg.heading_start_rad, sg.heading_end_rad]
        vals += [*(sg.center_mm or ()), sg.radius_mm or 0.0, sg.sweep_rad or 0.0]
        if not np.all(np.isfinite(vals)):
            raise ProcessingError(f"{source}: segment {k} ({sg.kind}) of the extracted seam has no finite "
                                  f"geometry; the demonstration cannot be turned into a program")
    if not (np.isfinite(seam.speed_mm_s) and np.isfinite(seam.z_mm)):
        raise ProcessingError(f"{source}: the extracted seam has no finite speed or height")
    return seam
