"""Segmentation stage on constructed 2-D paths with known answers."""

from __future__ import annotations

import numpy as np

from smartweldd.pipeline.segmentation import STEP_MM, SegParams, resample_by_arclength, segment_points


def _line(p0: tuple[float, float], p1: tuple[float, float]) -> np.ndarray:
    a, b = np.asarray(p0, float), np.asarray(p1, float)
    n = max(2, int(np.linalg.norm(b - a) / 0.05))
    return a + np.linspace(0, 1, n)[:, None] * (b - a)


def _arc(c: tuple[float, float], r: float, a0: float, sweep: float) -> np.ndarray:
    n = max(2, int(abs(r * sweep) / 0.05))
    a = a0 + np.linspace(0, sweep, n)
    return np.stack([c[0] + r * np.cos(a), c[1] + r * np.sin(a)], axis=1)


def _path(*parts: np.ndarray, noise: float = 0.03, seed: int = 0) -> np.ndarray:
    """Resampled (0.5 mm) path through the parts, with white noise and a slow 0.1 mm wander."""
    P = np.vstack(parts)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))])
    _, Q = resample_by_arclength(s, P, STEP_MM)
    rng = np.random.default_rng(seed)
    k = np.arange(len(Q))
    wander = 0.1 * np.stack([np.sin(k / 20.0 + 1.0), np.cos(k / 15.0)], axis=1)
    return Q + wander + rng.normal(0, noise, Q.shape)


PRM = SegParams(sigma_mm=0.1)


def _kinds(segs: list[tuple[str, int, int]]) -> str:
    return "".join("L" if k == "line" else "A" for k, _, _ in segs)


def test_straight_line_is_one_line_despite_wander() -> None:
    assert _kinds(segment_points(_path(_line((0, 0), (150, 20))), PRM)) == "L"


def test_line_arc_line_with_tangent_junctions() -> None:
    # line along +x, 90 deg arc r = 25 turning left, line along +y
    P = _path(_line((0, 0), (60, 0)), _arc((60, 25), 25, -np.pi / 2, np.pi / 2), _line((85, 25), (85, 90)))
    segs = segment_points(P, PRM)
    assert _kinds(segs) == "LAL"
    # the break points land near the true tangent points (arc length 60 and 60 + 39.3)
    assert abs(segs[0][2] * STEP_MM - 60.0) < 3.0
    assert abs(segs[1][2] * STEP_MM - (60.0 + 25 * np.pi / 2)) < 3.0


def test_small_arc_r8_is_recognised() -> None:
    P = _path(_line((0, 0), (40, 0)), _arc((40, 8), 8, -np.pi / 2, np.pi / 2), _line((48, 8), (48, 50)))
    segs = segment_points(P, PRM)
    assert _kinds(segs) == "LAL"


def test_short_line_10mm_between_corners_is_kept() -> None:
    # sharp corners come with dwells, which split the stretches before the DP; within one stretch the DP
    # alone (no fillet preference) keeps the 10 mm line
    P = _path(_line((0, 0), (40, 0)), _line((40, 0), (40, 10)), _line((40, 10), (80, 10)))
    prm = SegParams(sigma_mm=0.1, penalty_sharp_turn=0.0)
    assert _kinds(segment_points(P, prm)) == "LLL"


def test_sharp_polyline_without_dwell_becomes_a_fillet() -> None:
    # a 90 deg arc of r = 8 is within 0.5 mm of a 3-piece polyline; without a dwell it is the arc
    P = _path(_line((0, 0), (30, 0)), _arc((30, 8), 8, -np.pi / 2, np.pi / 2), _line((38, 8), (38, 40)),
              noise=0.05)
    assert _kinds(segment_points(P, SegParams(sigma_mm=0.2))) == "LAL"
    assert _kinds(segment_points(P, SegParams(sigma_mm=0.2, penalty_sharp_turn=0.0))) != "LAL"


def test_s_curve_splits_into_two_opposite_arcs() -> None:
    a = _arc((0, 30), 30, -np.pi / 2, np.radians(60))
    end = a[-1]
    c2 = 2 * end - np.array([0, 30])
    a0 = np.arctan2(end[1] - c2[1], end[0] - c2[0])
    b = _arc((c2[0], c2[1]), 30, a0, -np.radians(60))
    segs = segment_points(_path(a, b), PRM)
    assert _kinds(segs) == "AA"
    assert abs(segs[0][2] * STEP_MM - 30 * np.radians(60)) < 3.0


def test_kink_of_15_deg_splits_the_line() -> None:
    d = np.array([np.cos(np.radians(15)), np.sin(np.radians(15))])
    P = _path(_line((0, 0), (50, 0)), _line((50, 0), tuple(np.array([50, 0]) + 50 * d)))
    segs = segment_points(P, PRM)
    assert _kinds(segs) == "LL"
    assert abs(segs[0][2] * STEP_MM - 50.0) < 2.0


def test_resample_ignores_standing_still() -> None:
    s = np.array([0.0, 1.0, 1.0, 1.0, 2.0])
    v = np.array([[0.0], [1.0], [5.0], [5.0], [2.0]])
    grid, out = resample_by_arclength(s, v, 0.5)
    assert np.allclose(grid, [0, 0.5, 1.0, 1.5, 2.0])
    assert np.allclose(out[:, 0], [0, 0.5, 1.0, 1.5, 2.0])


def _travel_heading(P: np.ndarray) -> np.ndarray:
    d = np.gradient(P, axis=0)
    return np.unwrap(np.arctan2(d[:, 1], d[:, 0]))


def test_heading_costs_tell_a_line_from_an_arc() -> None:
    from smartweldd.pipeline.segmentation import _Moments

    line = _path(_line((0, 0), (40, 10)), noise=0.0)
    arc = _path(_arc((0, 30), 30, -np.pi / 2, np.radians(60)), noise=0.0)
    for P, is_arc in ((line, False), (arc, True)):
        mom = _Moments(P, _travel_heading(P))
        i, j = np.array([5]), np.array([len(P) - 6])
        r = mom.costs(i, j)[2] if is_arc else np.array([np.inf])
        h_line, h_arc = mom.heading_costs(i, j, r, STEP_MM)
        # the wander (0.1 mm over ~10 mm) turns the tangent by ~1 deg; the wrong model misses by tens of deg
        good, bad = (h_arc, h_line) if is_arc else (h_line, h_arc)
        assert float(good[0]) < len(P) * np.radians(2.0) ** 2  # rms under 2 deg
        if is_arc:
            assert float(bad[0]) > 30 * float(good[0])


def test_torch_heading_splits_a_kink_the_points_cannot() -> None:
    # points exactly on a wide circle (r = 150, 20 deg) that a shaky operator's wander makes of a 20 deg kink;
    # the torch heading steps at the kink, constant along both chords: two lines with it, an arc without
    arc = _path(_arc((0, 150), 150, -np.pi / 2, np.radians(20)), noise=0.0)
    n = len(arc)
    h = np.where(np.arange(n) < n // 2, np.radians(5.0), np.radians(15.0))  # the two chords
    prm = SegParams(sigma_mm=0.35)
    assert _kinds(segment_points(arc, prm)) == "A"
    with_heading = SegParams(sigma_mm=0.35, wobble_rad=float(np.radians(3.0)))
    segs = segment_points(arc, with_heading, heading=h)
    assert _kinds(segs) == "LL"
    assert abs(segs[0][2] - n // 2) * STEP_MM < 3.0


def test_torch_heading_keeps_a_small_arc_on_polyline_points() -> None:
    # a 45 deg arc of r = 20 between lines, its points those of a two-piece polyline (the fillet rule makes it
    # an arc without a dwell): the heading turning steadily along it keeps it one
    c = np.array([30.0, 20.0])
    a_end = c + 20 * np.array([np.cos(np.radians(-45)), np.sin(np.radians(-45))])
    mid = np.array([30.0 + 20 * np.tan(np.radians(22.5)), 0.0])
    P = _path(_line((0, 0), (30, 0)), _line((30, 0), tuple(mid)), _line(tuple(mid), tuple(a_end)),
              _line(tuple(a_end), tuple(a_end + 30 * np.array([np.sqrt(0.5), np.sqrt(0.5)]))), noise=0.0)
    s = np.arange(len(P)) * STEP_MM
    arc_len = 20 * np.radians(45)
    h = np.interp(s, [0, 30, 30 + arc_len, 1e6], np.radians([0, 0, 45, 45]))
    kinds_points = _kinds(segment_points(P, SegParams(sigma_mm=0.35)))
    kinds_heading = _kinds(segment_points(P, SegParams(sigma_mm=0.35, wobble_rad=float(np.radians(3.0))),
                                          heading=h))
    assert kinds_points == kinds_heading == "LAL"
