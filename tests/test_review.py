"""The confidence verdict: the move list's "review" array, where it points, how it is read back, shown by
``smartweldd watch`` before confirming, and what the extraction's checks flag (issue 8)."""

from __future__ import annotations

import dataclasses
import itertools
import json

import numpy as np
import pytest
from program_seams import slot, square

from smartweldd.adapters.zenoh_api import ClientEvent
from smartweldd.api.models import MoveListMsg
from smartweldd.bench.review_calibration import fitted_tuning, rates
from smartweldd.commands.watch import WatchState, confirm_question, event_line, render_movelist
from smartweldd.config import Config
from smartweldd.errors import BadInputError
from smartweldd.movelist import MoveList, ReviewEntry
from smartweldd.pipeline.fitting import Circle2, fit_circle_taubin, fit_line_tls
from smartweldd.pipeline.pattern import Pattern, WorkpiecePose
from smartweldd.pipeline.pieces import Piece, Stretch
from smartweldd.pipeline.program import WorkpiecePlan, build_program
from smartweldd.pipeline.review import (
    FEATURES,
    ReviewInputs,
    SegmentEvidence,
    doubt_probability,
    features,
    review_evidence,
    verdict,
)
from smartweldd.pipeline.seam import ReviewItem, Seam
from smartweldd.pipeline.tuning import DEFAULT

CFG = Config()
MODEL = CFG.robot.model()


def _with_sources(seam: Seam, review: tuple[ReviewItem, ...]) -> Seam:
    segs = tuple(dataclasses.replace(s, source=(k,)) for k, s in enumerate(seam.segments))
    return dataclasses.replace(seam, segments=segs, review=review)


def _segment_drawn(ml: MoveList, entry: ReviewEntry, seam: Seam, plan: WorkpiecePlan) -> int:
    from smartweldd.pipeline.program import seam_variant

    m = ml.moves[entry.move]
    assert m.role == "weld" and m.workpiece == entry.workpiece and not m.extras.get("corner")
    return seam_variant(seam, plan).segments[m.extras["segment"]].source[0]


def test_a_confident_move_list_has_an_empty_review_in_its_json() -> None:
    ml = build_program(square(), Pattern.single(), CFG, MODEL)
    d = json.loads(ml.to_json())
    assert d["review"] == []
    assert MoveList.from_dict(d).review == ()


def test_review_names_the_move_that_draws_the_segment_on_every_workpiece() -> None:
    seam = _with_sources(slot(), (ReviewItem(1, "a line or an arc: both explain the points nearly equally"),))
    pattern = Pattern((WorkpiecePose(0.0, 0.0, 0.0), WorkpiecePose(0.0, 0.0, 180.0)))
    plans = [WorkpiecePlan(), WorkpiecePlan(reversed=True, start_segment=2)]
    ml = build_program(seam, pattern, CFG, MODEL, plans=plans)
    assert [r.workpiece for r in ml.review] == [1, 2]
    for r, plan in zip(ml.review, plans, strict=True):
        assert _segment_drawn(ml, r, seam, plan) == 1
        assert r.reason.startswith("a line or an arc")


def test_review_survives_the_file_and_the_zenoh_message() -> None:
    seam = _with_sources(square(), (ReviewItem(2, "residual above tolerance"),))
    ml = build_program(seam, Pattern.single(), CFG, MODEL)
    back = MoveList.from_dict(json.loads(ml.to_json()))
    assert back.review == ml.review and len(back.review) == 1
    msg = MoveListMsg.from_movelist(ml, "d1")
    assert msg.to_movelist().review == ml.review
    assert json.loads(msg.to_json_bytes())["movelist"]["review"][0]["reason"] == "residual above tolerance"


@pytest.mark.parametrize("bad", [{"workpiece": 0, "move": 1, "reason": "x"},
                                 {"workpiece": 1, "move": 999, "reason": "x"},
                                 {"workpiece": 1, "move": 1, "reason": ""},
                                 {"workpiece": 1, "move": 1}, "text"])
def test_a_bad_review_entry_is_bad_input_naming_the_review(bad: object) -> None:
    d = json.loads(build_program(square(), Pattern.single(), CFG, MODEL).to_json())
    d["review"] = [bad]
    with pytest.raises(BadInputError, match="review"):
        MoveList.from_dict(d)


def test_watch_shows_the_review_before_the_confirmation() -> None:
    seam = _with_sources(square(), (ReviewItem(0, "the torch heading disagrees with the seam by +20 deg"),))
    msg = MoveListMsg.from_movelist(build_program(seam, Pattern.single(), CFG, MODEL), "d7")
    r = msg.movelist.review[0]
    shown = "\n".join(render_movelist(msg))
    assert "REVIEW" in shown and f"move #{r.move + 1}" in shown and "heading disagrees" in shown
    q = confirm_question(WatchState(cell_id="cell1", movelist=msg))
    assert q.index("heading disagrees") < q.index("execute") and "despite 1 review item" in q
    line = event_line(ClientEvent("movelist", "cell1", payload=msg))
    assert line is not None and "REVIEW 1" in line
    quiet = MoveListMsg.from_movelist(build_program(square(), Pattern.single(), CFG, MODEL), "d8")
    shown = "\n".join(render_movelist(quiet)) + confirm_question(WatchState(cell_id="cell1", movelist=quiet))
    assert "REVIEW" not in shown


def test_process_writes_the_program_exits_0_and_prints_the_review_on_stderr(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    # bench case b047 (model A seed 1, kinks, shaky, 50 Hz, a copy rotated by 90 deg): short lines between
    # kinks that the verdict doubts; the program is still written, with the doubt named on every workpiece
    from smartweldd.bench.cases import build_case, case_specs
    from smartweldd.cli import main
    from smartweldd.commands.bench import export_case

    case = build_case(case_specs(48, 1)[47])
    folder = export_case(case, tmp_path / "b047")
    out = tmp_path / "ml.json"
    rc = main(["process", str(folder / "demo.csv"), "--pattern", str(folder / "pattern.json"), "-o", str(out)])
    err = capsys.readouterr().err
    assert rc == 0
    ml = MoveList.load(out)
    assert ml.review and {r.workpiece for r in ml.review} == set(range(1, len(case.truth["pattern"]) + 1))
    lines = [ln for ln in err.splitlines() if ln.startswith("review: ")]
    assert lines == [r.line() for r in ml.review]
    assert all(ml.moves[r.move].role == "weld" and ml.moves[r.move].workpiece == r.workpiece for r in ml.review)


def _evidence(**kw: float) -> SegmentEvidence:
    base = dict(segment=0, kind="line", length_mm=40.0, sigma_mm=0.1, kind_margin=1e9, merge_margin=1e9,
                xy_margin=1e9, split_gain=-5.0, resid_mm=0.2, resid_x_sigma=2.0, uncert_mm=0.1, heading_off_deg=1.0)
    return SegmentEvidence(**{**base, **kw})  # type: ignore[arg-type]


def test_the_classifier_has_one_weight_per_feature() -> None:
    assert len(DEFAULT.review_weights) == len(FEATURES) == len(features(_evidence()))


def test_the_verdict_names_an_ambiguous_segment_and_leaves_a_clear_one_alone() -> None:
    clear = _evidence()
    # (no structural check fires on it: the classifier alone names it)
    doubtful = _evidence(segment=3, kind_margin=-25.0, merge_margin=-25.0, xy_margin=-25.0, heading_off_deg=12.0,
                         uncert_mm=1.5, sigma_mm=0.4, length_mm=12.0, se_end_mm=2.0)
    assert doubt_probability(clear, DEFAULT) < DEFAULT.review_p <= doubt_probability(doubtful, DEFAULT)
    items = verdict([clear, doubtful], DEFAULT)
    assert [i.segment for i in items] == [3] and "doubt" in items[0].reason
    # a sliver is always named, whatever the classifier says
    assert [i.segment for i in verdict([_evidence(segment=1, length_mm=2.0)], DEFAULT)] == [1]


def test_calibration_recovers_a_planted_rule_and_its_false_flag_bound() -> None:
    # wrong programs are exactly those with an ambiguous segment; the fit must find that feature, and the
    # threshold must keep the correct programs under the asked false-flag rate
    rows = []
    for i in range(200):
        wrong = i % 10 == 0
        ev = _evidence(kind_margin=-20.0 if wrong else 30.0 + i % 7, heading_off_deg=float(i % 9))
        rows.append({"run_seed": 1 + i % 2, "name": f"c{i}", "correct": not wrong,
                     "evidence": [_evidence(segment=1).to_dict(), ev.to_dict()]})
    tun = fitted_tuning(rows, l2=1.0, max_false=0.03)
    assert tun.review_weights[FEATURES.index("ambiguity")] > 0
    ww, nw, wr, nr = rates(rows, tun)
    assert ww == nw == 20 and wr <= 0.03 * nr


# ------------------------------------------------------------------------------------------ structural checks
def _inputs(P: np.ndarray, pieces: list[Piece], heading: np.ndarray | None = None,
            **kw: object) -> tuple[ReviewInputs, list[Stretch]]:
    """ReviewInputs for points P (one stretch, 0.5 mm apart, one sample per point) cut into ``pieces``."""
    n = len(pieces)
    st = [Stretch(P=P, idx=np.arange(len(P), dtype=float), sample_range=(0, len(P)))]
    h = np.zeros(len(P)) if heading is None else heading
    geo = dict(dwell_before=[False] * n, is_corner=[False] * (n + 1), tangents_rad=[0.0] * n,
               sweeps_rad=[0.0] * n, lengths_mm=[0.5 * (pc.chunks[0][2] - pc.chunks[0][1]) for pc in pieces],
               joints=[P[pc.chunks[0][1]] for pc in pieces] + [P[-1]], turns_rad=[0.0] * (n + 1),
               filtered_xy=P)
    geo.update(kw)
    return ReviewInputs(heading_rad=h, h_rel_rad=0.0, sigma_mm=0.1, pieces=pieces, **geo), st  # type: ignore[arg-type]


def _polyline(corners: list[tuple[float, float]], step: float = 0.5) -> np.ndarray:
    out = []
    for a, b in itertools.pairwise(corners):
        a_, b_ = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        m = max(2, round(np.hypot(*(b_ - a_)) / step))
        out.append(a_ + (b_ - a_) * np.linspace(0, 1, m, endpoint=False)[:, None])
    return np.vstack([*out, np.asarray(corners[-1], dtype=float)[None]])


def test_an_arc_that_two_kinked_lines_explain_as_well_is_reviewed_and_a_real_arc_is_not() -> None:
    # 60 mm with a 16 deg kink in the middle, fitted as one arc (what model A's b119 got); and a 90 deg arc
    def arc_piece(P: np.ndarray) -> Piece:
        c, r = fit_circle_taubin(P)
        return Piece("arc", [(0, 0, len(P) - 1)], prim=Circle2(np.asarray(c), float(r)))

    t = np.radians(16.0)
    kinked = _polyline([(0.0, 0.0), (30.0, 0.0), (30.0 + 30.0 * np.cos(t), 30.0 * np.sin(t))])
    inp, st = _inputs(kinked, [arc_piece(kinked)], sweeps_rad=[t])
    ev = review_evidence(inp, st, DEFAULT)[0]
    assert ev.kink_margin_xy < DEFAULT.review_kink_margin
    assert "two lines meeting at a kink" in (verdict([ev], DEFAULT) or [ReviewItem(0, "")])[0].reason
    u = np.linspace(0.0, np.pi / 2, 95)
    real = np.column_stack([30.0 * np.sin(u), 30.0 * (1 - np.cos(u))])
    inp, st = _inputs(real, [arc_piece(real)], u, sweeps_rad=[np.pi / 2])
    ev = review_evidence(inp, st, DEFAULT)[0]
    assert ev.kink_margin_xy > 10.0 and verdict([ev], DEFAULT) == []


def test_a_corner_placed_away_from_where_the_torch_turned_is_reviewed() -> None:
    # an L of two 40 mm lines; the torch turns by 90 deg at once at the corner (or 6 mm before it), or
    # gradually over the last 15 mm before it while still moving (issue 8: real operators do): only the
    # corner 6 mm away from the whole turn is doubtful
    P = _polyline([(0.0, 0.0), (40.0, 0.0), (40.0, 40.0)])
    k = 80  # the corner's point index
    pieces = [Piece("line", [(0, 0, k)], prim=fit_line_tls(P[:k + 1])),
              Piece("line", [(0, k, len(P) - 1)], prim=fit_line_tls(P[k:]))]
    i = np.arange(len(P))
    ramp = np.clip((i - (k - 30)) / 30.0, 0.0, 1.0) * np.pi / 2
    for heading, gap, flagged in ((np.where(i < k, 0.0, np.pi / 2), 0.0, False),
                                  (np.where(i < k - 12, 0.0, np.pi / 2), 6.0, True),
                                  (ramp, 1.5, False)):
        inp, st = _inputs(P, pieces, heading, is_corner=[False, True, False], tangents_rad=[0.0, np.pi / 2],
                          turns_rad=[0.0, np.pi / 2, 0.0])
        evs = review_evidence(inp, st, DEFAULT)
        assert evs[0].turn_gap_mm == pytest.approx(gap, abs=0.6)
        assert any("from where the torch turned" in i.reason for i in verdict(evs, DEFAULT)) is flagged


@pytest.mark.parametrize(("kw", "words"), [
    (dict(se_end_mm=3.0), "when a part of its points is left out"),
    (dict(heading_trend_deg=60.0), "may be two primitives"),
    (dict(kink_unc_mm=2.0, junction_unc_mm=2.0), "at a kink without a corner"),
])
def test_the_classifier_names_the_evidence_that_weighs_most(kw: dict, words: str) -> None:  # type: ignore[type-arg]
    items = verdict([_evidence(segment=1, sigma_mm=0.4, uncert_mm=0.5, length_mm=12.0, **kw)], DEFAULT)
    assert [i.segment for i in items] == [1] and words in items[0].reason


def test_the_fit_pinning_and_the_torch_trend_evidence() -> None:
    # a clean 60 mm line is pinned to a few micrometres; the same line with a 1 mm bump over its last 10 mm
    # has ends that move when a block is left out (jackknife) and a free fit away from a line held straight
    P = _polyline([(0.0, 0.0), (60.0, 0.0)])
    piece = Piece("line", [(0, 0, len(P) - 1)], prim=fit_line_tls(P))
    ev = review_evidence(*_inputs(P, [piece]), DEFAULT)[0]
    assert ev.se_end_mm < 0.01 and ev.pin_mm < 0.01 and ev.drift_mm < 0.01
    B = P.copy()
    B[:, 1] += np.clip((B[:, 0] - 50.0) / 10.0, 0.0, 1.0)
    bumped = Piece("line", [(0, 0, len(B) - 1)], prim=fit_line_tls(P))
    ev = review_evidence(*_inputs(B, [bumped]), DEFAULT)[0]
    assert ev.se_end_mm > 0.1 and ev.pin_mm > 0.2 and ev.end_drift_mm > 0.5
    # 60 mm with a 16 deg kink in the middle fitted as one arc, the torch turning at the kink: the torch's
    # heading against the arc's tangent (lagging it before the kink, leading it after) grows by about half
    # the sweep from the first half to the second
    t = np.radians(16.0)
    kinked = _polyline([(0.0, 0.0), (30.0, 0.0), (30.0 + 30.0 * np.cos(t), 30.0 * np.sin(t))])
    c, r = fit_circle_taubin(kinked)
    arc = Piece("arc", [(0, 0, len(kinked) - 1)], prim=Circle2(np.asarray(c), float(r)))
    heading = np.where(np.arange(len(kinked)) < 60, 0.0, t)
    ev = review_evidence(*_inputs(kinked, [arc], heading, sweeps_rad=[t]), DEFAULT)[0]
    assert ev.heading_trend_deg == pytest.approx(8.0, abs=3.0)


def test_the_junction_evidence_sees_both_fits_and_the_track() -> None:
    # two 40 mm lines meeting at a 15 deg kink without a corner: the junction carries both fits' pinning
    # errors, and being a kink it counts as one; with a corner there it is no kink; a junction point 1 mm off
    # the demonstrated track is seen as such
    t = np.radians(15.0)
    P = _polyline([(0.0, 0.0), (40.0, 0.0), (40.0 + 40.0 * np.cos(t), 40.0 * np.sin(t))])
    k = 80
    pieces = [Piece("line", [(0, 0, k)], prim=fit_line_tls(P[:k + 1])),
              Piece("line", [(0, k, len(P) - 1)], prim=fit_line_tls(P[k:]))]
    joints = [P[0], P[k], P[-1]]
    for corner in (False, True):
        inp, st = _inputs(P, pieces, is_corner=[False, corner, False], tangents_rad=[0.0, t],
                          turns_rad=[0.0, t, 0.0], joints=joints)
        evs = review_evidence(inp, st, DEFAULT)
        for e in evs:
            assert e.junction_unc_mm == pytest.approx(np.hypot(evs[0].uncert_mm, evs[1].uncert_mm))
            assert e.kink_unc_mm == (0.0 if corner else e.junction_unc_mm)
            assert e.joint_gap_mm < 0.05
    off = [P[0], P[k] + np.array([0.0, -1.0]), P[-1]]
    inp, st = _inputs(P, pieces, turns_rad=[0.0, t, 0.0], joints=off)
    assert [e.joint_gap_mm for e in review_evidence(inp, st, DEFAULT)] == pytest.approx([1.0, 1.0], abs=0.05)


@pytest.mark.parametrize(("kw", "words"), [
    (dict(length_mm=8.0), "shorter than any straight seam"),
    (dict(kind="arc", corners=2, sweep_deg=20.0, kink_margin_xy=6.0), "corner at both ends"),
    (dict(turn_next_deg=6.3), "it may be one line"),
    (dict(kind="arc", sweep_deg=30.0, length_mm=60.0, kink_margin_xy=50.0), "wider than any fillet"),
    (dict(kind="arc", arc_end_turn_deg=19.5, kink_margin_xy=50.0), "without a corner"),
    (dict(heading_off_deg=-18.0), "torch heading disagrees"),
])
def test_each_structural_check_names_its_reason(kw: dict, words: str) -> None:  # type: ignore[type-arg]
    items = verdict([_evidence(segment=2, **kw)], DEFAULT)
    assert [i.segment for i in items] == [2] and words in items[0].reason
    assert verdict([_evidence(segment=2)], DEFAULT) == []
