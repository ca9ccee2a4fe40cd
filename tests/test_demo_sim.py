"""The demonstration simulator: seeded, faithful to its truth, with dwells, +-pi headings and J6 in range."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np
import pytest

from smartweldd.bench.scoring import dist_matrix
from smartweldd.kinematics import DEFAULT_MODEL, fk
from smartweldd.pipeline.recording import Recording
from smartweldd.sim.demo import demo_for_scenario, make_case, make_pattern, transform_truth_prims
from smartweldd.sim.operator import SKILL_MODELS
from smartweldd.sim.seams import FAMILIES, junction_turns_deg, prim_end, prim_length

DATA = Path(__file__).parent / "data" / "bench"


def _dev(case) -> np.ndarray:  # type: ignore[no-untyped-def]
    P = fk(case.recording.q_deg)[:, :2, 3]
    D, _ = dist_matrix(P, case.truth["prims"])
    return D.min(0)


def test_same_seed_same_case_and_different_seed_differs() -> None:
    a = make_case("wp2", 11, "novice", 100.0)
    b = make_case("wp2", 11, "novice", 100.0)
    c = make_case("wp2", 12, "novice", 100.0)
    np.testing.assert_array_equal(a.recording.q_deg, b.recording.q_deg)
    assert a.truth == b.truth
    assert c.recording.q_deg.shape != a.recording.q_deg.shape or not np.allclose(c.recording.q_deg,
                                                                                 a.recording.q_deg)


def test_truth_has_exactly_the_bench_public_keys() -> None:
    ref = json.loads((DATA / "c001_slot" / "truth.json").read_text())
    case = make_case("slot", 3, "shaky", 50.0, pattern="row2")
    assert set(case.truth) == set(ref)
    assert case.truth["closed"] is True and case.truth["direction"] in ("cw", "ccw")
    assert len(case.truth["pattern"]) >= 1
    assert case.truth["pattern"][0] == {"x_mm": 0.0, "y_mm": 0.0, "rz_deg": 0.0}
    assert case.truth["q_start"] == pytest.approx(list(case.recording.q_deg[0]))
    assert case.truth["duration_s"] == pytest.approx(case.recording.duration_s)


@pytest.mark.parametrize("rate", [50.0, 100.0, 250.0])
def test_sampled_at_the_rate_and_starts_on_the_first_weld_point(rate: float) -> None:
    case = make_case("polygon", 5, "expert", rate)
    dt = np.diff(case.recording.t_s)
    assert dt == pytest.approx(np.full(dt.shape, 1.0 / rate), abs=2e-6)
    p0 = fk(case.recording.q_deg[0])[:3, 3]
    assert np.hypot(*(p0[:2] - case.truth["origin"])) < 0.3
    assert abs(p0[2] - case.truth["z"]) < 0.2
    # ... and ends on the last one (within the operator's wander)
    end = prim_end(case.truth["prims"][-1])
    assert np.hypot(*(fk(case.recording.q_deg[-1])[:2, 3] - end)) < 1.5


@pytest.mark.parametrize("skill", ["expert", "novice", "shaky"])
def test_fk_of_the_recording_stays_within_the_skills_wander(skill: str) -> None:
    hi = SKILL_MODELS[skill].wander_mm[1]
    for fam in ("rounded_rect", "lshape"):
        dev = _dev(make_case(fam, 21, skill, 50.0))
        assert dev.max() < 4.5 * hi, (fam, dev.max())
        # the noise is real: not smaller than the samples show (expert p90 0.27 mm in bench-public c000)
        assert np.percentile(dev, 90) > 0.05


def test_shaky_wanders_more_than_expert() -> None:
    e = np.mean([np.percentile(_dev(make_case("polygon", s, "expert", 50.0)), 90) for s in range(2)])
    k = np.mean([np.percentile(_dev(make_case("polygon", s, "shaky", 50.0)), 90) for s in range(2)])
    assert k > 1.5 * e


def test_operator_dwells_at_every_sharp_corner_and_at_start_and_end() -> None:
    case = make_case("polygon", 8, "novice", 100.0)
    t, q = case.recording.t_s, case.recording.q_deg
    P = fk(q)[:, :2, 3]
    prims = case.truth["prims"]
    turns = junction_turns_deg(prims, True)
    for i, a in enumerate(turns[:-1]):
        if abs(a) < 30:
            continue
        c = prim_end(prims[i])
        near = np.linalg.norm(P - c, axis=1) < 1.5
        assert near.sum() * (t[1] - t[0]) > 0.6, f"no dwell at the {a:.0f} deg corner {i}"
    o = np.asarray(case.truth["origin"])
    assert np.sum(np.linalg.norm(P - o, axis=1)[t < 2.0] < 0.6) * (t[1] - t[0]) > 0.4


def test_torch_reorients_at_corners_by_the_turn() -> None:
    case = make_case("lshape", 4, "expert", 100.0)
    T = fk(case.recording.q_deg)
    h = np.degrees(np.unwrap(np.arctan2(T[:, 1, 0], T[:, 0, 0])))
    turns = junction_turns_deg(case.truth["prims"], True)
    # over the whole closed seam the heading winds by the total turning minus the closing junction
    assert h[-1] - h[0] == pytest.approx(sum(turns[:-1]), abs=15.0)


def test_headings_cross_pi_and_j6_stays_inside_its_range() -> None:
    lo, hi = DEFAULT_MODEL.lower_deg[5], DEFAULT_MODEL.upper_deg[5]
    crossed = 0
    for i, fam in enumerate(FAMILIES):
        case = make_case(fam, 100 + i, "novice", 50.0)
        q = case.recording.q_deg
        assert q[:, 5].min() > lo and q[:, 5].max() < hi
        T = fk(q)
        h = np.arctan2(T[:, 1, 0], T[:, 0, 0])
        crossed += bool(np.any(np.abs(np.diff(h)) > np.pi))
        # torch roughly down, as the samples: J5 well away from its singularity
        assert np.all(np.abs(q[:, 4]) > 5)
    assert crossed >= 5


def test_heading_convention_side_and_phi() -> None:
    case = make_case("polygon", 2, "expert", 50.0)
    tr = case.truth
    T = fk(case.recording.q_deg)
    # mid first side: heading - travel == side * 90 + phi (within the operator's wobble)
    p = tr["prims"][0]
    travel = np.degrees(np.arctan2(p["p1"][1] - p["p0"][1], p["p1"][0] - p["p0"][0]))
    P = T[:, :2, 3]
    D, U = dist_matrix(P, [p])
    mid = np.flatnonzero((D[0] < 1.0) & (U[0] > 0.3) & (U[0] < 0.7))
    h = np.degrees(np.arctan2(T[mid, 1, 0], T[mid, 0, 0]))
    rel = (h - travel - tr["side"] * 90 - tr["phi_deg"] + 180) % 360 - 180
    assert abs(np.median(rel)) < 5.0


def test_patterns_are_reachable_and_do_not_overlap() -> None:
    case = make_case("rounded_rect", 9, "expert", 50.0, pattern="mixed3")
    pat = case.truth["pattern"]
    assert 2 <= len(pat) <= 3
    pts = []
    for w in pat:
        prims = transform_truth_prims(case.truth["prims"], np.asarray(case.truth["origin"]), w)
        ends = np.array([prim_end(p) for p in prims])
        r = np.hypot(ends[:, 0], ends[:, 1])
        assert np.all((r > 400) & (r < 760))
        pts.append(ends.mean(0))
    for i in range(len(pts)):
        for j in range(i):
            assert np.linalg.norm(pts[i] - pts[j]) > 50
    rng = np.random.default_rng(0)
    assert make_pattern(case.truth, "single", rng) == [{"x_mm": 0.0, "y_mm": 0.0, "rz_deg": 0.0}]
    assert make_pattern(case.truth, "rot180", rng)[1]["rz_deg"] == 180.0


def test_families_have_their_features() -> None:
    wp3 = make_case("wp3", 1, "expert", 50.0).truth["prims"]
    assert min(prim_length(p) for p in wp3 if p["type"] == "line") >= 10.0
    assert all(p["radius"] >= 8.0 for p in wp3 if p["type"] == "arc")
    wp2 = make_case("wp2", 1, "expert", 50.0).truth["prims"]
    arcs = [p for p in wp2 if p["type"] == "arc"]
    assert any(a["sweep"] * b["sweep"] < 0 for a, b in itertools.pairwise(arcs))  # an S-curve
    kinks = make_case("kinks", 1, "expert", 50.0).truth
    turns = [abs(a) for a in junction_turns_deg(kinks["prims"], True)]
    assert any(8 <= a <= 25 for a in turns)
    op = make_case("open", 1, "expert", 50.0).truth
    assert op["closed"] is False and op["direction"] is None


def test_unknown_family_or_skill_is_an_error() -> None:
    with pytest.raises(ValueError, match="family"):
        make_case("triangle-ish", 1, "expert", 50.0)
    with pytest.raises(ValueError, match="skill"):
        make_case("slot", 1, "drunk", 50.0)


def test_demo_for_scenario_gives_a_250hz_recording() -> None:
    # its speed is a benchmark figure (docs/performance.md), not a test assertion
    rec = demo_for_scenario("rounded_rect", 1)
    assert isinstance(rec, Recording)
    assert rec.rate_hz == pytest.approx(250.0, rel=1e-3)


def test_perturbations_keep_the_seam_and_change_only_what_they_say() -> None:
    # issue 8's bumps and hesitations laid on model A (smartweldd.sim.perturb): the same seam and pattern;
    # bumps move the TCP 2-4 mm off for < 0.6 s each and nowhere else; hesitations lengthen the recording
    base = make_case("open", 3, "shaky", 50.0, pattern="row2")
    bumped = make_case("open", 3, "shaky", 50.0, pattern="row2", perturb=("bump",))
    slow = make_case("open", 3, "shaky", 50.0, pattern="row2", perturb=("hesitation",))
    assert bumped.truth["prims"] == base.truth["prims"] == slow.truth["prims"]
    assert bumped.truth["pattern"] == base.truth["pattern"]
    off = np.linalg.norm(fk(bumped.recording.q_deg)[:, :2, 3] - fk(base.recording.q_deg)[:, :2, 3], axis=1)
    moved = off > 0.3
    edges = np.flatnonzero(np.diff(moved.astype(int)))
    assert 1 <= len(edges) // 2 <= 3 and 2.0 <= off.max() <= 4.1
    assert all(b - a < 0.6 * 50.0 for a, b in zip(edges[::2], edges[1::2], strict=True))
    assert slow.recording.duration_s > base.recording.duration_s + 0.2
    assert slow.truth["v_nominal"] < base.truth["v_nominal"]
    with pytest.raises(ValueError, match="unknown perturbation"):
        make_case("open", 3, "shaky", 50.0, perturb=("sneeze",))
