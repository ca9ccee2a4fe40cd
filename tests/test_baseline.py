"""The thesis baseline: its building blocks behave as the thesis describes, and it yields a valid MoveList."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from smartweldd.adapters.recording_io import load_csv
from smartweldd.bench.baseline import (
    ThesisParams,
    _Seg,
    arc_points,
    cma,
    gamma_angles,
    kasa_fit,
    movel_detection,
    thesis_movelist,
)
from smartweldd.config import Config
from smartweldd.kinematics import fk
from smartweldd.movelist import MoveList

DATA = Path(__file__).parent / "data" / "bench"


def _circle(cx: float, cy: float, r: float, a0: float, a1: float, n: int) -> np.ndarray:
    a = np.linspace(a0, a1, n)
    return np.column_stack([cx + r * np.cos(a), cy + r * np.sin(a), np.zeros(n)])


def test_cma_is_a_centred_moving_average() -> None:
    x = np.arange(10, dtype=float)[:, None]
    y = cma(x, 3)
    assert y[1:-1, 0] == pytest.approx(x[1:-1, 0])  # a ramp is unchanged inside
    z = cma(np.array([[0.0], [0.0], [3.0], [0.0], [0.0]]), 3)
    assert z[:, 0] == pytest.approx([0.0, 1.0, 1.0, 1.0, 0.0])


def test_gamma_is_adjusted_by_minus_2pi_in_one_direction_only() -> None:
    # cw along a circle: gamma decreases through -pi; the thesis's -2 pi adjustment keeps it continuous
    cw = _circle(0, 0, 50, -math.pi / 2 + 0.5, -math.pi / 2 - 0.5, 200)  # the bottom, heading -x
    g = gamma_angles(cw)
    assert np.max(np.abs(np.diff(g))) < 0.05 and g.min() < -math.pi
    # ccw through +pi the other way is not adjusted: gamma jumps by 2 pi (thesis experiment 1's failure)
    ccw = _circle(0, 0, 50, math.pi / 2 - 0.5, math.pi / 2 + 0.5, 200)  # the top, heading -x
    assert np.max(np.abs(np.diff(gamma_angles(ccw)))) > 6.0


def test_kasa_fit_is_exact_on_a_circle_and_biased_low_on_a_short_noisy_arc() -> None:
    c, r = kasa_fit(_circle(3, -4, 20, 0.1, 2.0, 50)[:, :2])
    assert c == pytest.approx([3, -4], abs=1e-9) and r == pytest.approx(20, abs=1e-9)
    rng = np.random.default_rng(1)
    rs = []
    for _ in range(40):
        p = _circle(0, 0, 20, 0.0, 0.6, 60)[:, :2] + rng.normal(0, 0.3, (60, 2))
        rs.append(kasa_fit(p)[1])
    assert np.median(rs) < 20.0  # the bias issue 2 asks our pipeline to avoid


def test_arc_midpoint_is_on_the_demonstrated_side() -> None:
    p = _circle(0, 0, 20, -2.5, 2.5, 100)  # a 286 deg arc: the short arc between its ends is the wrong one
    start, mid, end, _c = arc_points(p, _Seg(2, 0, 99), eps_wrongarc=2.0)
    assert np.linalg.norm(start - p[0, :2]) < 1e-6 and np.linalg.norm(end - p[-1, :2]) < 1e-6
    assert mid == pytest.approx([20.0, 0.0], abs=1e-6)


def test_movel_detection_finds_the_sides_of_a_square() -> None:
    side = np.linspace(0, 50, 250, endpoint=False)
    sq = np.concatenate([np.column_stack([side, 0 * side]), np.column_stack([50 + 0 * side, side]),
                         np.column_stack([50 - side, 50 + 0 * side])])
    g = gamma_angles(np.column_stack([sq, np.zeros(len(sq))]))
    segs = movel_detection(g, 0.25, 0.15, 50)
    kinds = [k for _, k in segs]
    assert kinds.count(1) == 3
    ends = [i for i, k in segs if k == 1][:2]
    assert ends == [249, 499]


def test_baseline_on_a_fixture_gives_a_valid_movelist() -> None:
    cfg = Config()
    truth = json.loads((DATA / "c004_polygon" / "truth.json").read_text())
    rec = load_csv(DATA / "c004_polygon" / "demo.csv")
    ml = thesis_movelist(rec, truth["pattern"], cfg)
    again = MoveList.from_dict(json.loads(ml.to_json()))
    assert again.moves == ml.moves
    assert [m.role for m in ml.moves[:2]] == ["approach", "approach"]
    assert ml.moves[0].kind == "MoveJ" and ml.moves[1].kind == "MoveL" and ml.moves[-1].role == "depart"
    weld = [m for m in ml.moves if m.role == "weld"]
    assert sum(m.kind == "MoveL" for m in weld) >= 4  # the polygon's sides
    assert sum(m.kind == "MoveJ" for m in weld) >= 3  # its corners
    # 3.2.7: z of the first point, speed averaged over all samples (dwell included)
    T = fk(rec.q_deg)
    assert all(m.target.pos_mm[2] == pytest.approx(T[0, 2, 3]) for m in weld)
    v = np.linalg.norm(np.gradient(T[:, :3, 3], rec.t_s, axis=0), axis=1)
    assert ml.speed_mm_s == pytest.approx(float(v.mean()))
    # 3.1: J6 start > end -> ccw, home J6 +180
    assert ml.direction == ("ccw" if rec.q_deg[0, 5] > rec.q_deg[-1, 5] else "cw")
    assert ml.home_joints_deg[5] == (180.0 if ml.direction == "ccw" else -180.0)


def test_baseline_welds_even_workpieces_backwards() -> None:
    cfg = Config()
    truth = json.loads((DATA / "c001_slot" / "truth.json").read_text())
    rec = load_csv(DATA / "c001_slot" / "demo.csv")
    ml = thesis_movelist(rec, truth["pattern"], cfg, ThesisParams())
    assert ml.workpieces == [1, 2, 3]
    w1 = [m for m in ml.moves if m.workpiece == 1 and m.role == "weld"]
    w2 = [m for m in ml.moves if m.workpiece == 2 and m.role == "weld"]
    assert [m.kind for m in w2] == [m.kind for m in reversed(w1)]
