"""Every tuning value of the seam extraction, in one place, with its unit and the reason for its value. Pure.

:class:`Tuning` is the single source: the extraction stages (:mod:`smartweldd.pipeline.extract`) and the
segmentation (:mod:`smartweldd.pipeline.segmentation`) read their thresholds from it and nowhere else. The
values a cell user may change are the ``[pipeline]`` keys of the config (marked ``config=True`` here);
:func:`tuning_from_config` copies them in, so the config file and this model cannot disagree. The others are
properties of the method or of how people lead a torch (tremor, wander, dwell habits) and are not meant to be
changed per cell.

Held-out discipline (issue 8): these values were tuned on operator model A (:mod:`smartweldd.sim.operator`)
with bench seed 1 and the seven bench-public recordings only; the review classifier (``review_weights``,
``review_bias``, ``review_p``) was fitted on model A bench seeds 1-4 and 7-14
(:mod:`smartweldd.bench.review_calibration`), and
the values the later issue-8 rounds added or changed (``gentle_kink_margin``, ``torch_straight_deg``,
``tangent_corner_max_deg``) were chosen on model A bench seeds 1-4; session 6's (``torch_opposite_max_deg``,
``torch_opposite_rms``, ``split_misfit_lines``) on model A seeds 7-10 (shaky cases, to find failures) and checked
on seeds 1-4 (no case worse); session 7's (``drop_excursions`` and the ``excursion_*`` values) on model A seeds
15-18 with issue 8's bumps laid on (:mod:`smartweldd.sim.perturb`, written from the issue's text, not from
model B), checked on plain model A seeds 1-4 and 15-18 (no excursion found on any of their 720 cases).
Operator model B (:mod:`smartweldd.sim.operator_b`)
is the held-out check and was never used to choose a value here.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from smartweldd.config import PipelineConfig


def _t(value: float | tuple[float, ...], unit: str, reason: str, *, config: bool = False) -> Any:
    return field(default=value, metadata={"unit": unit, "reason": reason, "config": config})


@dataclass(frozen=True)
class Tuning:
    """The extraction's knobs. ``fields(Tuning)`` metadata: ``unit``, ``reason``, ``config`` (user-settable)."""

    # ---- user-settable ([pipeline] in the config file; defaults equal the config defaults)
    filter_window_s: float = _t(0.4, "s", "path smoothing window: removes the 8-12 Hz tremor, keeps 6 mm "
                                "features at 15 mm/s", config=True)
    dwell_speed_mm_s: float = _t(1.0, "mm/s", "below it the torch is dwelling (bench-public dwells)",
                                 config=True)
    min_dwell_s: float = _t(0.4, "s", "a dwell lasts at least this; shorter slow-downs are hesitations",
                            config=True)
    min_line_mm: float = _t(15.0, "mm", "a line shorter than this inside a stretch may be taken over by a "
                            "neighbour that explains both, or be the middle of a zigzag (true lines >= 10 mm "
                            "with a dwell or >= 15 mm without)", config=True)
    min_arc_radius_mm: float = _t(8.0, "mm", "smallest fillet in the seam families", config=True)
    fit_tol_mm: float = _t(0.35, "mm", "noise level of the first segmentation pass, before the operator's own "
                           "wander is measured", config=True)
    corner_min_deg: float = _t(30.0, "deg", "a tangent turn this sharp is a corner (MoveJ re-orientation); "
                               "operators stop there (bench-public README)", config=True)
    closed_tol_mm: float = _t(5.0, "mm", "a seam ending this close to its start is closed", config=True)
    reorient_min_deg: float = _t(10.0, "deg", "a dwell where the torch turns this much re-orients",
                                 config=True)
    kink_min_deg: float = _t(8.0, "deg", "smallest kink in the seam families", config=True)
    merge_max_deg: float = _t(8.0, "deg", "neighbours meeting within this turn may be one primitive (below "
                              "the smallest kink)", config=True)
    seg_penalty_line: float = _t(8.0, "noise units", "model-selection cost of a new line", config=True)
    seg_penalty_arc: float = _t(12.0, "noise units", "model-selection cost of a new arc (one more parameter "
                                "than a line)", config=True)

    # ---- segmentation (smartweldd.pipeline.segmentation)
    step_mm: float = _t(0.5, "mm", "arc-length resampling step: speed and rate do not weigh points")
    cand_mm: float = _t(2.0, "mm", "spacing of candidate break points in the DP (refined to step_mm after)")
    max_seg_mm: float = _t(320.0, "mm", "longest candidate piece of the DP; longer lines are merged after")
    l_corr_mm: float = _t(10.0, "mm", "correlation length of the operator's wander: nearer points are not "
                          "independent evidence")
    l_corr_h_mm: float = _t(10.0, "mm", "correlation length of the heading wobble (0.25 Hz at 4-12 mm/s)")
    min_seg_mm: float = _t(4.0, "mm", "shortest piece the DP may produce")
    max_arc_radius_mm: float = _t(2000.0, "mm", "a circle wider than this is a line")
    min_arc_sweep_deg: float = _t(15.0, "deg", "an arc bending less than this over its length is a line")

    # ---- stretches and fits
    min_stretch_mm: float = _t(3.0, "mm", "movement between two dwells shorter than this is a nudge")
    hesitation_max_turn_deg: float = _t(60.0, "deg", "a stop where the path leaves this far from the way it "
                                        "came is a corner or a reversal even when the torch did not turn; "
                                        "a hesitation goes on the way it went (model A seeds 1-4: the one "
                                        "joined stop turns 28 deg; the tiled long recordings reverse 180)")
    trim_mm: float = _t(0.5, "mm", "points this near a junction stay out of the fits: the filter rounds it")
    sliver_mm: float = _t(5.0, "mm", "pieces shorter than this are the approach into a dwell (true lines "
                          ">= 10 mm, arcs >= 6 mm)")
    min_piece_pts: int = _t(8, "points", "a piece keeps this many resampled points when its breaks move")
    sigma_floor_mm: float = _t(0.05, "mm", "the measured wander is never below this (tremor alone ~0.02 mm)")
    wobble_floor_deg: float = _t(1.5, "deg", "the measured heading wobble is never below this (experts 2-3)")
    pass1_penalty_boost: float = _t(3.0, "x", "pass 1 under-segments on purpose so over-cut pieces do not "
                                    "hide the wander it measures")

    # ---- merging and model checks
    zigzag_max_rms: float = _t(1.25, "x sigma", "a zigzag of lines is one line if it fits within this many "
                               "times the measured wander")
    tangency_max_cost: float = _t(8.0, "noise units", "forcing a tangency costing more than this: a kink")
    tangent_corner_max_deg: float = _t(60.0, "deg", "a turn into an arc without a dwell up to this sharp may still "
                                       "be a tangent junction if the points allow it (a line run into a small "
                                       "fillet: the free fits meet at 30-45 deg; model A seeds 1-4)")
    tangent_break_reach_mm: float = _t(8.0, "mm", "the tangent hypothesis may move the segmentation's break this far "
                                       "(a shaky operator's line runs 5-7 mm into a fillet before the DP cuts)")
    tangent_break_step_mm: float = _t(2.0, "mm", "spacing of the moved breaks tried (the fits change little "
                                      "within it)")
    heading_smooth_deg: float = _t(5.0, "deg", "a junction the torch heading turns less than this is smooth")
    demote_torch_frac: float = _t(0.75, "x sweep", "a gentle bend is a line when the torch turned nearer 0 "
                                  "than this fraction of the fitted sweep")
    gentle_arc_deg: float = _t(30.0, "deg", "arcs sweeping less must beat a line by the arc penalty")
    kink_heading_ratio: float = _t(0.35, "SSE ratio", "a kink hidden in an arc: the heading fits a step this "
                                   "much better than a ramp")
    gentle_kink_margin: float = _t(8.0, "noise units", "a gentle arc (< gentle_arc_deg) not tangent at both "
                                   "ends must fit better than the best line-kink-line by this much (one line's "
                                   "penalty: no seam family has such an arc, a shaky operator bows a kink into one "
                                   "that fits 2-3 units better; model A seeds 1-4)")
    torch_straight_deg: float = _t(2.0, "deg", "two lines turning <= merge_max_deg are one when the torch's "
                                   "corrected turn at their junction is below this (a kink >= 8 deg turns the torch "
                                   "with it; model A seeds 1-4)")
    torch_opposite_max_deg: float = _t(12.0, "deg", "two lines turning more than merge_max_deg and up to this "
                                       "are one line when the torch turned the other way (a shaky operator's "
                                       "1.2 mm wander over 15-20 mm bows a line into two turning 8-11 deg; at a "
                                       "kink the torch turns with the seam; model A seeds 1-4 and 7-10)")
    torch_opposite_rms: float = _t(3.0, "x sigma", "... and the merged line fits within this many times the "
                                   "wander (the bow of 1.2 mm: 2.4 sigma; a kink inside one piece: 10-16 sigma)")
    split_misfit_lines: bool = _t(True, "-", "a line fitting far worse than the wander is tested for a hidden "
                                  "kink, with pass 1's boosted line penalty (pieces.kink_in_line; model A seeds "
                                  "1-4 and 7-10)")
    kink_blend_mm: float = _t(3.0, "mm", "heading blend either side of a kink, left out of the step test")
    kink_side_mm: float = _t(5.0, "mm", "each line of a split kinked arc is at least this long")

    # ---- excursions off the seam (smartweldd.pipeline.excursions)
    drop_excursions: bool = _t(True, "-", "short bumps off the seam and back are left out of the fits (issue 8)")
    excursion_window_mm: float = _t(15.0, "mm", "half window of the running median of the first pass's residual "
                                    "that the slow wander and a piece's misfit leave (a bump: 3-10 mm of path)")
    excursion_peak_mm: float = _t(1.2, "mm", "an excursion leaves the path's own course by at least this (a "
                                  "shaky operator's wander moves it < 1 mm within the window)")
    excursion_peak_sigma: float = _t(3.0, "x sigma", "... and by this many times the measured wander")
    excursion_max_s: float = _t(0.8, "s", "an excursion is over within this (the wander takes seconds)")
    excursion_flank_mm: float = _t(6.0, "mm", "the path either side of an excursion that gives its own course "
                                   "(a bump lasts 0.2-0.5 s: 1-6 mm along the seam)")

    # ---- junctions and anchors
    max_junction_shift_mm: float = _t(6.0, "mm", "an intersection farther from the data junction is not "
                                      "where the operator turned")
    tangent_max_shift_mm: float = _t(40.0, "mm", "a tangent point may lie far along a gentle junction")
    line_junction_shift_mm: float = _t(15.0, "mm", "two lines at a kink: the DP break can be mm off")
    start_anchor_weight: float = _t(100.0, "points", "the first TCP sample is on the first weld point "
                                    "(bench-public README; 0.02-0.12 mm)")
    dwell_anchor_weight: float = _t(60.0, "points", "the operator holds the torch on a corner while dwelling")
    end_anchor_s: float = _t(0.4, "s", "an open seam's end anchor is the mean TCP over this much of the end "
                             "dwell (the operator is on the end point by then), not over all of it: so the "
                             "stop press, however late, changes nothing the pipeline read (issue 10)")
    slow_corner_radius_mm: float = _t(3.0, "mm", "a corner without a dwell: slow samples this near anchor it")
    slow_corner_speed_factor: float = _t(2.0, "x dwell speed", "what counts as slow near such a corner")
    slow_corner_min_s: float = _t(0.3, "s", "the slow samples must span this long (a brief stop)")
    heading_side_near_mm: float = _t(3.0, "mm", "torch heading used 3-10 mm from a junction (blend excluded)")
    heading_side_far_mm: float = _t(10.0, "mm", "see heading_side_near_mm")
    arc_merge_rel: float = _t(0.15, "x radius", "two arcs are one when centres and radii agree to this")
    merge_arc_rms_ratio: float = _t(1.25, "x", "... and their merged fit is at most this much worse")
    merge_arc_rms_add_mm: float = _t(0.05, "mm", "... plus this")
    merge_line_free_frac: float = _t(0.75, "x merge_max_deg", "lines turning less are one line whatever the "
                                     "fit says: a shaky operator's wander bows a line by that much")
    merge_line_rms_ratio: float = _t(1.6, "x", "above that turn, the merged line fits at most this much worse")
    merge_line_rms_add_mm: float = _t(0.1, "mm", "... plus this")

    # ---- confidence verdict (the move list's "review"; smartweldd.pipeline.review)
    review_min_line_mm: float = _t(10.0, "mm", "a line shorter than this between its junctions is reviewed: "
                                   "no straight seam is shorter (min_line_mm, sliver_mm)")
    review_kink_margin: float = _t(1.0, "noise units", "an arc is reviewed when two lines meeting at a kink, "
                                   "refitted on its points, cost less than this more than the arc (positions "
                                   "alone): the kink is then as likely")
    review_turn_gap_mm: float = _t(2.0, "mm", "a corner farther than this from where the torch turned (half its "
                                   "turn) is reviewed: twice the path tolerance")
    review_heading_deg: float = _t(15.0, "deg", "a segment whose torch heading disagrees with the seam by this "
                                   "much (median), or an arc turning this much into a neighbour without a "
                                   "corner, is reviewed: the heading tolerance of a correct program")
    review_max_arc_radius_mm: float = _t(60.0, "mm", "an arc wider than this is reviewed: the seam families' "
                                         "widest fillet is 50 mm (open seams); wider, it is more likely lines "
                                         "meeting at kinks that the wander bowed into one arc")
    review_smooth_deg: float = _t(5.0, "deg", "a junction without a corner turning more than this is a kink for "
                                  "the verdict (bench-public README: smooth junctions turn under 5 deg): two "
                                  "nearly parallel fits meet there, so their pinning errors move it most")
    review_end_window_mm: float = _t(5.0, "mm", "the stretch at each end of a segment whose mean residual is "
                                     "its end drift (review): the length a weld start or end must be right over")
    review_weights: tuple[float, ...] = _t(
        (0.0, 0.388, 1.568, 0.28, 0.527, 0.002, 1.088, 0.0, 2.287, 1.76, 0.39, 0.0, 1.353, 1.616, 3.228, 1.584),
        "1 / feature unit",
        "logistic weights of review.FEATURES (ambiguity, ambiguity_xy, split, resid_x_sigma, resid_mm, "
        "uncert_mm, heading, sigma_mm, short, se_end, pin, end_drift, heading_trend, junction_unc, kink_unc, "
        "joint_gap), fitted by noisy-OR maximum likelihood, no weight below 0, on operator model A, bench run "
        "seeds 1-4 and 7-14 (1440 cases on main 224eb6b's extraction; the wrong programs the structural checks "
        "miss, and every correct one), L2 0.1 (0.1, 1 and 10 compared by leave-one-seed-out): python -m "
        "smartweldd.bench.review_calibration fit --l2 0.1 --max-false 0.03")
    review_bias: float = _t(-9.168, "logit", "the classifier's intercept (same fit)")
    review_p: float = _t(0.1199189114184416, "probability", "a segment whose doubt reaches this is reviewed: with the "
                         "structural checks, 3 % of the correct programs of the tuning seeds are flagged (a "
                         "margin under the 5 % aim for operators unlike model A; leave-one-seed-out on the 12 "
                         "tuning seeds: 38/58 wrong and 43/1382 correct flagged)")

    @property
    def wobble_floor_rad(self) -> float:
        return math.radians(self.wobble_floor_deg)


DEFAULT = Tuning()


def tuning_from_config(cfg: PipelineConfig) -> Tuning:
    """The tuning with the user-settable values taken from ``cfg`` (the ``[pipeline]`` section)."""
    keys = [f.name for f in dataclasses.fields(Tuning) if f.metadata.get("config")]
    return dataclasses.replace(DEFAULT, **{k: getattr(cfg, k) for k in keys})


def describe() -> list[tuple[str, Any, str, str, bool]]:
    """(name, default, unit, reason, user-settable) for every value, for docs and tests."""
    return [(f.name, f.default, f.metadata["unit"], f.metadata["reason"], bool(f.metadata["config"]))
            for f in dataclasses.fields(Tuning)]
