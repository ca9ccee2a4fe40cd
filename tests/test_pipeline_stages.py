"""Filtering, dwell detection, orientation and speed stages on constructed inputs with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from smartweldd.kinematics import DEFAULT_MODEL, ik
from smartweldd.pipeline import filtering as flt
from smartweldd.pipeline.orientation import heading_rel_rad, nearest_turn, segment_headings
from smartweldd.pipeline.seam import tool_matrix_from_heading
from smartweldd.pipeline.speed import seam_height_mm, shoelace_area_mm2, travel_speed_mm_s


def test_tool_path_heading_is_unwrapped_across_pi() -> None:
    # torch turning from +170 deg to -170 deg (i.e. 190 deg) at one point: the heading must not jump 360
    h = np.radians(np.linspace(170.0, 190.0, 21))
    T = np.zeros((21, 4, 4))
    T[:, :3, :3] = tool_matrix_from_heading(h)
    T[:, :3, 3] = [550.0, 0.0, 20.0]
    T[:, 3, 3] = 1
    q = [ik(T[0], np.array([0.0, 20.0, 45.0, 0.0, 25.0, 170.0])).q_deg]
    for k in range(1, 21):
        q.append(ik(T[k], q[-1]).q_deg)
    tp = flt.tool_path(np.array(q), DEFAULT_MODEL)
    assert np.allclose(np.degrees(tp.heading_rad), np.degrees(h), atol=1e-4)
    assert np.all(tp.tilt_deg < 1e-4)


@pytest.mark.parametrize("rate", [50.0, 100.0, 250.0])
def test_filter_kills_tremor_keeps_the_path_at_any_rate(rate: float) -> None:
    t = np.arange(0, 10, 1 / rate)
    path = np.column_stack([8.0 * t, 5 * np.sin(0.3 * t), np.zeros_like(t)])
    tremor = 0.03 * np.column_stack([np.sin(2 * np.pi * 10 * t), np.cos(2 * np.pi * 9 * t), np.zeros_like(t)])
    f = flt.smooth(path + tremor, t, 0.4)
    inner = slice(int(rate), -int(rate))
    assert np.abs(f - path)[inner].max() < 0.01  # tremor down by > 3x, the slow path kept
    assert flt.window_samples(t, 0.4) == pytest.approx(0.4 * rate, abs=1.0)


def test_moving_mask_finds_start_corner_and_end_dwells_and_ignores_fidgets() -> None:
    rate = 100.0
    t = np.arange(0, 12, 1 / rate)
    # still 0-1 s, move 1-5 s at 10 mm/s, dwell 5-6.5 s (with 0.5 mm/s fidgeting), move 6.5-11, still
    v = np.where((t > 1) & (t < 5), 10.0, 0.0) + np.where((t > 6.5) & (t < 11), 10.0, 0.0)
    x = np.cumsum(v) / rate
    rng = np.random.default_rng(1)
    y = np.where((t > 5) & (t < 6.5), 0.05 * np.sin(2 * np.pi * 3 * t), 0.0) + rng.normal(0, 0.01, len(t))
    p = np.column_stack([x, y, np.zeros_like(t)])
    m = flt.moving_mask(flt.smooth(p, t, 0.4), t, dwell_speed_mm_s=1.0, min_dwell_s=0.4, window_s=0.4)
    runs = [(round(t[a], 1), round(t[b - 1], 1), val) for a, b, val in flt.runs(m)]
    assert [r[2] for r in runs] == [False, True, False, True, False]
    assert runs[1][0] == pytest.approx(1.0, abs=0.25) and runs[2][0] == pytest.approx(5.0, abs=0.25)
    assert runs[3][0] == pytest.approx(6.5, abs=0.25) and runs[4][0] == pytest.approx(11.0, abs=0.25)


def test_short_slowdown_is_not_a_dwell() -> None:
    t = np.arange(0, 6, 0.01)
    v = np.where((t > 0.5) & (t < 5.5), 8.0, 0.0)
    v[(t > 3.0) & (t < 3.2)] = 0.3  # 0.2 s slow-down, shorter than min_dwell_s
    p = np.column_stack([np.cumsum(v) * 0.01, np.zeros_like(t), np.zeros_like(t)])
    m = flt.moving_mask(p, t, dwell_speed_mm_s=1.0, min_dwell_s=0.4, window_s=0.4)
    assert [val for _, _, val in flt.runs(m)] == [False, True, False]


def test_heading_rel_circular_mean_across_pi() -> None:
    # travel along +x; torch heading around +-180 deg (tool x pointing backwards), noisy both sides of pi
    rng = np.random.default_rng(0)
    h = np.pi + rng.normal(0, 0.05, 500)
    h = np.where(rng.random(500) < 0.5, h, h - 2 * np.pi)  # half wrapped
    vel = np.tile([5.0, 0.0], (500, 1))
    rel = heading_rel_rad(h, vel, np.ones(500, dtype=bool))
    assert abs(math.remainder(rel - math.pi, 2 * math.pi)) < 0.01


def test_segment_headings_follow_arcs_continue_smoothly_and_pick_the_operators_turn() -> None:
    # line along +x, ccw half circle, line back along -x; torch 90 deg right of travel
    tangents = [0.0, 0.0, math.pi]
    sweeps = [0.0, math.pi, 0.0]
    rel = -math.pi / 2
    # the operator's recorded heading at the start is on the branch 2 pi higher: the seam must stay there
    hs = segment_headings(tangents, sweeps, [True, False, False], rel, [rel + 2 * math.pi, 0.0, 0.0])
    assert hs[0] == pytest.approx((rel + 2 * math.pi, rel + 2 * math.pi))
    assert hs[1] == pytest.approx((rel + 2 * math.pi, rel + 3 * math.pi))
    assert hs[2][0] == pytest.approx(rel + 3 * math.pi)  # continuous, not wrapped back
    # a corner (MoveJ) re-picks the branch nearest the recording
    hs2 = segment_headings([0.0, math.pi / 2], [0.0, 0.0], [True, True], rel,
                           [rel, rel + math.pi / 2 - 2 * math.pi])
    assert hs2[1][0] == pytest.approx(rel + math.pi / 2 - 2 * math.pi)
    assert nearest_turn(0.1, 6.3) == pytest.approx(0.1 + 2 * math.pi)


def test_travel_speed_excludes_dwell() -> None:
    speed = np.concatenate([np.zeros(100), np.full(400, 8.0), np.zeros(300), np.full(200, 6.0)])
    moving = speed > 1
    assert travel_speed_mm_s(speed, moving) == pytest.approx((400 * 8 + 200 * 6) / 600)
    assert speed.mean() < 0.65 * travel_speed_mm_s(speed, moving)  # what the thesis's mean over all gave


def test_height_and_direction() -> None:
    z = np.concatenate([np.full(50, 40.0), np.full(500, 20.0) + np.sin(np.arange(500)) * 0.2])
    moving = np.arange(550) >= 50
    assert seam_height_mm(z, moving) == pytest.approx(20.0, abs=0.05)
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    assert shoelace_area_mm2(square) == pytest.approx(1.0)
    assert shoelace_area_mm2(square[::-1]) == pytest.approx(-1.0)
