"""The extraction of a long recording: blocks of about a minute each, extracted alone and joined at corners.

Issue 10: the stop press of a 10-minute demonstration must give the program within 300 ms, and the
incremental session (:mod:`smartweldd.pipeline.incremental`) can only do the work before the press that it
can *reuse* exactly at the press. The batch stages (:func:`extract.extract_seam`) read statistics of the
whole recording in every segment (the torch heading offset ``h_rel``, the noise and wobble the segmentation
runs with, one joint Levenberg-Marquardt over every primitive), so a new pass changes the settled part's fit
in its last digits, and nothing of the snapshot before can be taken bit for bit. A long recording
(:data:`LONG_RECORDING_S`, past every accuracy-benchmark case and 60-120 s demonstration, whose seams stay as
they were) is therefore extracted as a sequence of *blocks*:

- **Where a block ends** (:func:`block_cuts`): at the first stop, once the block spans at least
  :data:`BLOCK_MIN_S` of recording, where the path leaves in another direction (by
  ``hesitation_max_turn_deg``: a corner the operator stopped at, or the operator going back along the seam),
  in the middle of that dwell. Such a stop is a cut between two stretches in the batch stages too
  (:func:`extract.moving_runs`) and a corner of the seam (30 deg and more), so the block boundary puts no
  corner where the batch seam has none. The rule reads the recording only up to the next stretch's first
  ``min_stretch_mm``, so a boundary, once there, stays where it is however the recording goes on.
- **A block is extracted alone**: the batch stages on the track sliced to the block (the noise and wobble
  the segmentation runs with are the block's own, as they are a 60 s demonstration's; the torch heading
  offset ``h_rel`` is the first block's for every block, and so is the seam height: one value each for the
  whole seam, as in the batch stages, fixed once the first block is), as an open seam (its ends are the
  dwells it starts and ends in: the dwell's first ``end_anchor_s`` anchors its end, the dwell's middle
  sample its start). The
  filtered track is the whole recording's, sliced, so a block's inputs are the same arrays in every snapshot
  that has the block: the incremental session keeps each block's result and reuses it when the sliced track is
  equal bit for bit (:class:`BlockCache`), and the stop press re-extracts the last block only. The settled
  blocks' segments are then the same bit for bit too, and so are their robtargets and walks: the planner
  takes the snapshot before's walk of an identical run as it is (:attr:`feasibility.WalkHints.exact`).
- **Joined** (:func:`join_blocks`): at each boundary the two primitives meet where the batch stages put a
  dwell junction (:func:`fitting.junction_point` near the dwell's mean TCP), always a corner (a MoveJ
  re-orientation: the heading restarts on the operator's branch); a seam that ends at its start is closed at
  its start point as the batch stages close it (without the "tied" case of a primitive through the start).
  Each block's torch headings come from its own ``h_rel``; its review items and evidence are the block's,
  renumbered.

So the extraction of a long recording is a well-defined function of the recording (``process()`` offline and
the daemon's session give the same seam), and the same function whether a block was reused or not: a block's
result depends on nothing but its slice of the track. Pure: no I/O.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from itertools import pairwise

import numpy as np
from numpy.typing import NDArray

from smartweldd.pipeline.extract import (
    FittedSeam,
    ToolTrack,
    _segments,
    _travel_turn_deg,
    check_seam_finite,
    cut_stretches,
    fit_and_review,
    moving_runs,
    seam_geometry,
    segment_stretches,
    torch_headings,
    track_heading_rel_rad,
)
from smartweldd.pipeline.fitting import Circle2, Line2, Primitive, junction_point, turn_angle_rad
from smartweldd.pipeline.pieces import piece_sample_indices
from smartweldd.pipeline.recording import Recording
from smartweldd.pipeline.review import SegmentEvidence
from smartweldd.pipeline.seam import ReviewItem, Seam, Segment
from smartweldd.pipeline.speed import seam_height_mm, shoelace_area_mm2, travel_speed_mm_s
from smartweldd.pipeline.tuning import Tuning

Array = NDArray[np.float64]

#: a recording longer than this (s) is extracted in blocks (this module) and planned with its walks seeded
#: from the snapshot before (:class:`feasibility.WalkHints`, :func:`process.long_recording`): past the length
#: of every accuracy-benchmark case and 60-120 s demonstration, whose move lists stay as they were
LONG_RECORDING_S = 180.0

#: a block spans at least this much recording (s) before it may end: as long as a usual demonstration, so its
#: own noise and wobble (the segmentation's) are as well measured as a 60 s demonstration's
BLOCK_MIN_S = 60.0

_FIELDS = ("t_s", "pos_mm", "filtered_mm", "vel_mm_s", "speed_mm_s", "moving", "heading_rad", "tilt_deg")


def is_long(duration_s: float) -> bool:
    return duration_s > LONG_RECORDING_S


def block_cuts(tr: ToolTrack, tun: Tuning) -> list[int]:
    """The sample indices where the blocks start, and the recording's length last: ``[0, c1, ..., N]``.

    A cut is the middle sample of a dwell between two stretches (:func:`extract.moving_runs`) that is still
    throughout (no short burst of movement in it), where the path goes on in another direction by
    ``hesitation_max_turn_deg`` or more, and that ends a block of at least :data:`BLOCK_MIN_S`."""
    n = len(tr.t_s)
    pf = tr.filtered_mm
    s_mm = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pf[:, :2], axis=0), axis=1))])
    runs = moving_runs(tr, tun)
    cuts = [0]
    for (_, b0), (a1, _) in pairwise(runs):
        if tr.t_s[b0 - 1] - tr.t_s[cuts[-1]] < BLOCK_MIN_S or a1 - b0 < 2 or tr.moving[b0:a1].any():
            continue
        if _travel_turn_deg(pf, s_mm, b0 - 1, a1) < tun.hesitation_max_turn_deg:
            continue
        cuts.append((b0 + a1) // 2)
    cuts.append(n)
    return cuts


def sliced(tr: ToolTrack, a: int, b: int) -> ToolTrack:
    """The track of samples a..b-1 (views)."""
    return ToolTrack(*(getattr(tr, f)[a:b] for f in _FIELDS))


def same_track(x: ToolTrack, y: ToolTrack) -> bool:
    """Bit for bit the same track (the inputs of a block's extraction)."""
    return len(x.t_s) == len(y.t_s) and all(np.array_equal(getattr(x, f), getattr(y, f)) for f in _FIELDS)


@dataclass
class Block:
    """One block: its first sample in the recording, its track (a slice of the recording's) and its fit."""

    a: int
    track: ToolTrack
    h_rel_rad: float
    fitted: FittedSeam


def _block_tuning(tun: Tuning) -> Tuning:
    # a block is an open seam: only the whole recording can end where it started
    return replace(tun, closed_tol_mm=-1.0)


def extract_block(tr: ToolTrack, a: int, b: int, tun: Tuning, source: str, h_rel_rad: float) -> Block:
    """The batch stages on samples a..b-1 of the track, as an open seam, with the torch heading offset
    ``h_rel_rad``."""
    # a copy: a view would keep the whole track of the snapshot that made the block alive in the cache
    sub = ToolTrack(*(np.array(x) for x in (getattr(sliced(tr, a, b), f) for f in _FIELDS)))
    btun = _block_tuning(tun)
    st = cut_stretches(sub, btun, f"{source} (samples {a}-{b - 1})")
    seg = segment_stretches(sub, st, btun, h_rel_rad)
    return Block(a, sub, h_rel_rad, fit_and_review(sub, st, seg, btun))


class BlockCache:
    """The blocks extracted so far, by their sample range; a block is reused only when its slice of the new
    track is the cached one bit for bit (then its extraction, a pure function of that slice, is too)."""

    def __init__(self) -> None:
        self._blocks: dict[tuple[int, int], Block] = {}
        self.hits = 0
        self.misses = 0

    def block(self, tr: ToolTrack, a: int, b: int, h_rel_rad: float, make: Callable[[], Block]) -> Block:
        got = self._blocks.get((a, b))
        if got is not None and got.h_rel_rad == h_rel_rad and same_track(got.track, sliced(tr, a, b)):
            self.hits += 1
            return got
        self.misses += 1
        blk = make()
        self._blocks[(a, b)] = blk
        return blk

    def keep_only(self, blocks: list[Block]) -> None:
        """Forget every block but these (a block whose range will not come again is of no use)."""
        self._blocks = {(b.a, b.a + len(b.track.t_s)): b for b in blocks}


def extract_blocks(tr: ToolTrack, tun: Tuning, source: str, cache: BlockCache | None = None) -> list[Block]:
    """Every block of the track, extracted (or taken from ``cache``)."""
    cuts = block_cuts(tr, tun)
    # one torch heading offset for the whole seam, as the batch stages have: the first block's (an operator
    # holds the torch the same way all along; a block of a recording played back and forth, an odd number of
    # passes, would otherwise take the majority's and turn the torch by 180 deg from one block to the next)
    h_rel = track_heading_rel_rad(sliced(tr, cuts[0], cuts[1]), tun)
    out = []
    for a, b in pairwise(cuts):
        def make(a: int = a, b: int = b) -> Block:
            return extract_block(tr, a, b, tun, source, h_rel)
        out.append(make() if cache is None else cache.block(tr, a, b, h_rel, make))
    if cache is not None:
        cache.keep_only(out)
    return out


def _boundary(tr: ToolTrack, left: Block, right: Block, tun: Tuning) -> tuple[Array, float]:
    """The junction between the last primitive of ``left`` and the first of ``right`` (a dwell corner, as
    :func:`extract.place_junctions` places one), and the turn there (rad)."""
    pa, pb = left.fitted.model.pieces[-1].prim, right.fitted.model.pieces[0].prim
    assert pa is not None and pb is not None
    i_end = left.a + left.track.last_moving
    i_beg = right.a + int(np.flatnonzero(right.track.moving)[0])
    near = tr.filtered_mm[i_end:i_beg + 1, :2].mean(axis=0)
    shift = tun.line_junction_shift_mm if isinstance(pa, Line2) and isinstance(pb, Line2) \
        else tun.max_junction_shift_mm
    J = junction_point(pa, pb, near, max_shift_mm=shift)
    return J, turn_angle_rad(pa, pb, J)


def _speed_mask(tr: ToolTrack, blocks: list[Block]) -> NDArray[np.bool_]:
    """The moving samples the travel speed is taken over: not those of an excursion off the seam that a
    block's segmentation left out (as :func:`extract.build_seam` takes it)."""
    keep = tr.moving.copy()
    for blk in blocks:
        for a, b in blk.fitted.segmentation.excursions:
            keep[blk.a + a:blk.a + b + 1] = False
    return keep if keep.any() else tr.moving


def _closing(tr: ToolTrack, pa: Primitive | None, pb: Primitive | None, tun: Tuning) -> tuple[Array, float, bool]:
    """The junction closing a seam from its last primitive ``pa`` to its first ``pb``, as
    :func:`extract.place_junctions` closes one: (point, turn, corner)."""
    assert pa is not None and pb is not None
    near = 0.5 * (tr.start_xy + tr.end_xy)
    shift = tun.line_junction_shift_mm if isinstance(pa, Line2) and isinstance(pb, Line2) \
        else tun.max_junction_shift_mm
    J = junction_point(pa, pb, near, max_shift_mm=shift)
    turn = turn_angle_rad(pa, pb, J)
    corner = bool(abs(np.degrees(turn)) >= tun.corner_min_deg)
    if not corner:
        # a smooth closing junction: the first TCP sample places it (on the first weld point by protocol)
        J = 0.5 * (pa.project(tr.start_xy) + pb.project(tr.start_xy))
    return J, turn, corner


def join_blocks(rec: Recording, tr: ToolTrack, blocks: list[Block], tun: Tuning) -> Seam:
    """The seam of the whole recording from its blocks (the module docstring)."""
    models = [b.fitted.model for b in blocks]
    joints = [list(m.joints) for m in models]
    corners = [list(m.is_corner) for m in models]
    turns = [list(m.turns) for m in models]
    for g in range(len(blocks) - 1):
        J, turn = _boundary(tr, blocks[g], blocks[g + 1], tun)
        joints[g][-1], joints[g + 1][0] = J, J
        corners[g][-1] = True  # the junction after the block's last piece
        turns[g][-1] = turn
    n_pieces = sum(len(m.pieces) for m in models)
    closed = bool(np.hypot(*(tr.start_xy - tr.end_xy)) <= tun.closed_tol_mm) and n_pieces >= 2
    if closed:
        J, turn, closing = _closing(tr, models[-1].pieces[-1].prim, models[0].pieces[0].prim, tun)
        joints[-1][-1], joints[0][0] = J, J
        corners[-1][-1], turns[-1][-1] = closing, turn
    # the seam height of the first block too (one value for the whole seam, fixed once that block is): the
    # settled blocks' robtargets are then the same bit for bit in every snapshot, and so their walks
    # (feasibility.WalkHints.exact)
    z = seam_height_mm(blocks[0].track.pos_mm[:, 2], blocks[0].track.moving)
    segments: list[Segment] = []
    corner_after: list[bool] = []
    review: list[ReviewItem] = []
    evidence: list[SegmentEvidence] = []
    diag_segments: list[dict[str, object]] = []
    circles: list[dict[str, object]] = []
    corner_pts: list[list[float]] = []
    rms: list[float] = []
    turns_deg: list[float] = []
    for g, (blk, mdl) in enumerate(zip(blocks, models, strict=True)):
        f = blk.fitted
        m = replace(mdl, joints=joints[g], is_corner=corners[g], turns=turns[g])
        geo = seam_geometry(f.stretches, m)
        k0 = len(segments)
        for sg in _segments(geo, torch_headings(blk.track, f.stretches, m, geo, f.segmentation.h_rel_rad), z):
            segments.append(replace(sg, source=tuple(k0 + s for s in sg.source)))
        n = len(m.pieces)
        last = g == len(blocks) - 1
        corner_after += [m.is_corner[k] for k in range(1, n + (0 if last and not closed else 1))]
        review += [ReviewItem(r.segment + k0, r.reason) for r in f.review]
        evidence += [replace(ev, segment=ev.segment + k0) for ev in f.evidence]
        for pc in m.pieces:
            idx = piece_sample_indices(pc, f.stretches)
            diag_segments.append({"kind": pc.kind, "i0": int(idx[0]) + blk.a, "i1": int(np.ceil(idx[-1])) + blk.a})
            if isinstance(pc.prim, Circle2):
                circles.append({"center": [float(pc.prim.center[0]), float(pc.prim.center[1])],
                                "radius": float(pc.prim.radius)})
            rms.append(pc.rms)
        corner_pts += [[float(m.joints[k][0]), float(m.joints[k][1]), z] for k in range(1, n + 1)
                       if m.is_corner[k]]
        turns_deg += [float(np.degrees(m.turns[k])) for k in range(1, n + 1)]
    direction = None
    if closed:
        poly = np.vstack([sg.point_at(np.linspace(0, 1, 16, endpoint=False))[:, :2] for sg in segments])
        direction = "ccw" if shoelace_area_mm2(poly) > 0 else "cw"
    first = blocks[0].fitted.segmentation
    diagnostics: dict[str, object] = {
        "t_s": tr.t_s, "tcp_raw_mm": tr.pos_mm, "tcp_filtered_mm": tr.filtered_mm, "speed_mm_s": tr.speed_mm_s,
        "moving_mask": tr.moving, "heading_rad": tr.heading_rad, "tilt_deg": tr.tilt_deg,
        "segments": diag_segments, "circles": circles, "corners": corner_pts, "fit_rms_mm": rms,
        "turns_deg": turns_deg, "heading_rel_deg": float(np.degrees(first.h_rel_rad)),
        "noise_mm": first.sigma_measured_mm,
        "review": [{"segment": r.segment, "reason": r.reason} for r in review],
        "review_evidence": [ev.to_dict() for ev in evidence],
        "blocks": [{"i0": b.a, "i1": b.a + len(b.track.t_s), "segments": len(b.fitted.model.pieces),
                    "heading_rel_deg": float(np.degrees(b.fitted.segmentation.h_rel_rad)),
                    "noise_mm": b.fitted.segmentation.sigma_measured_mm} for b in blocks],
    }
    start = tr.start_xy
    seam = Seam(segments=tuple(segments), corner_after=tuple(corner_after), closed=closed,
                direction=direction, z_mm=z, speed_mm_s=travel_speed_mm_s(tr.speed_mm_s, _speed_mask(tr, blocks)),  # type: ignore[arg-type]
                heading_rel_rad=first.h_rel_rad, origin_mm=(float(start[0]), float(start[1]), z),
                q_start_deg=tuple(float(x) for x in rec.q_deg[0]), diagnostics=diagnostics, review=tuple(review))
    return check_seam_finite(seam, rec.source)


def extract_long(rec: Recording, tr: ToolTrack, tun: Tuning, cache: BlockCache | None = None) -> Seam:
    """The seam of a long recording from its track (the module docstring)."""
    return join_blocks(rec, tr, extract_blocks(tr, tun, rec.source, cache), tun)

