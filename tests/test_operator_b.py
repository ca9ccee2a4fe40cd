"""Operator model B (the held-out operator of issue 8): seeded, on its own stream, and showing the habits it
was written to have - dwells or turning without a dwell at corners, hesitations, a start on the weld point."""

from __future__ import annotations

import math

import numpy as np
import pytest

from smartweldd.bench.cases import case_specs
from smartweldd.bench.scoring import dist_matrix
from smartweldd.kinematics import fk
from smartweldd.sim.demo import make_case
from smartweldd.sim.operator_b import SKILL_B, demonstrate
from smartweldd.sim.seams import junction_turns_deg, line, prim_length


def _xy(case) -> np.ndarray:  # type: ignore[no-untyped-def]
    return fk(case.recording.q_deg)[:, :2, 3]


def test_model_b_is_seeded_and_differs_from_model_a() -> None:
    a = make_case("polygon", 5, "novice", 50.0, operator="B")
    b = make_case("polygon", 5, "novice", 50.0, operator="B")
    c = make_case("polygon", 5, "novice", 50.0, operator="A")
    assert np.array_equal(a.recording.q_deg, b.recording.q_deg)
    assert a.truth["operator"] == "B" and "operator" not in c.truth
    assert a.recording.q_deg.shape != c.recording.q_deg.shape or \
        not np.allclose(a.recording.q_deg, c.recording.q_deg)


def test_model_b_cases_have_their_own_seeds_and_names() -> None:
    sa, sb = case_specs(12, 1, "A"), case_specs(12, 1, "B")
    assert {s.seed for s in sa}.isdisjoint({s.seed for s in sb})
    assert all(s.name.startswith("B") for s in sb) and all(s.name.startswith("b") for s in sa)
    assert [(s.family, s.skill, s.rate_hz, s.pattern) for s in sa] == \
        [(s.family, s.skill, s.rate_hz, s.pattern) for s in sb]
    with pytest.raises(ValueError, match="operator"):
        case_specs(3, 1, "C")


@pytest.mark.parametrize("skill", list(SKILL_B))
def test_starts_on_the_first_weld_point_and_stays_near_the_seam(skill: str) -> None:
    case = make_case("rounded_rect", 3, skill, 100.0, operator="B")
    P = _xy(case)
    assert np.linalg.norm(P[0] - np.asarray(case.truth["origin"])) < 0.1
    D, _ = dist_matrix(P, case.truth["prims"])
    d = D.min(0)
    # wander and bumps, but a demonstration of this seam: bumps are a few mm at most
    assert np.percentile(d, 50) < 0.6 and d.max() < 3.5 * SKILL_B[skill].bump_mm[1] + 1.0


def test_v_nominal_is_length_over_time_moving_faster_than_1_mm_s() -> None:
    case = make_case("slot", 9, "novice", 100.0, operator="B")
    t, P = case.recording.t_s, _xy(case)
    L = sum(prim_length(p) for p in case.truth["prims"])
    w = 50  # 0.5 s moving average, then speed
    Ps = np.stack([np.convolve(P[:, i], np.ones(w) / w, mode="same") for i in range(2)], axis=1)
    v = np.linalg.norm(np.gradient(Ps, t, axis=0), axis=1)[w:-w]
    moving_s = float(np.sum(v > 1.0) * (t[1] - t[0]))
    assert L / moving_s == pytest.approx(case.truth["v_nominal"], rel=0.12)


def test_corners_get_a_dwell_or_a_turn_while_moving_and_lines_get_hesitations() -> None:
    rng = np.random.default_rng(4)
    prims = [line(np.array([0.0, 0.0]), np.array([200.0, 0.0])), line(np.array([200.0, 0.0]),
                                                                        np.array([200.0, 150.0]))]
    assert junction_turns_deg(prims, False)[0] == pytest.approx(90.0)
    stopped, moving = 0, 0
    for _ in range(12):
        m = demonstrate(prims, False, 0.0, "shaky", 100.0, rng)
        s = np.linalg.norm(np.gradient(m.pos_mm[:, :2], m.t_s, axis=0), axis=1)
        near = np.linalg.norm(m.pos_mm[:, :2] - [200.0, 0.0], axis=1) < 3.0
        dt = m.t_s[1] - m.t_s[0]
        if np.sum(near & (s < 1.0)) * dt > 0.5:
            stopped += 1
        else:
            # the torch turned by most of the corner while the TCP kept moving
            h = np.degrees(m.travel_rad[near])
            assert h.max() - h.min() > 45.0
            moving += 1
    assert stopped >= 6 and moving >= 1
    assert math.isfinite(float(m.moving_time_s)) and m.moving_time_s > 0
