"""Fitting stage: TLS lines, unbiased circles (Taubin + LM vs Kasa), junctions, joint tangent refinement."""

from __future__ import annotations

import numpy as np
import pytest

from smartweldd.pipeline import fitting as f


def _arc(c: tuple[float, float], r: float, a0: float, sweep: float, n: int) -> np.ndarray:
    a = a0 + np.linspace(0.0, sweep, n)
    return np.stack([c[0] + r * np.cos(a), c[1] + r * np.sin(a)], axis=1)


def test_line_tls_is_orientation_free_and_oriented_by_travel() -> None:
    rng = np.random.default_rng(3)
    s = np.linspace(0, 50, 200)
    for ang in (0.0, np.pi / 2, 3.0, -2.0):
        u = np.array([np.cos(ang), np.sin(ang)])
        P = np.array([400.0, -50.0]) + s[:, None] * u + rng.normal(0, 0.05, (200, 2))
        ln = f.fit_line_tls(P)
        assert np.dot(ln.direction, u) > 0.9999
        assert ln.distance(np.array([[400.0, -50.0]]))[0] < 0.03


def test_taubin_lm_unbiased_on_short_noisy_arcs_where_kasa_is_biased_low() -> None:
    # 40 deg of a 20 mm circle with 0.15 mm noise, many seeds: Kasa's radius is biased low (thesis eq. 3.17),
    # Taubin + geometric LM is not (to within its spread)
    rng = np.random.default_rng(11)
    kasa, ours = [], []
    for _ in range(200):
        P = _arc((500.0, 30.0), 20.0, rng.uniform(-np.pi, np.pi), np.radians(40), 60)
        P = P + rng.normal(0, 0.15, P.shape)
        kasa.append(f.fit_circle_kasa(P)[1])
        ours.append(f.fit_circle(P).radius)
    kasa_bias = np.mean(kasa) - 20.0
    our_bias = np.mean(ours) - 20.0
    se = np.std(ours) / np.sqrt(len(ours))
    assert kasa_bias < -0.25
    assert abs(our_bias) < max(3 * se, 0.1)
    assert abs(our_bias) < abs(kasa_bias) / 3


def test_circle_sense_from_the_data() -> None:
    P = _arc((0.0, 0.0), 15.0, 1.0, 2.0, 50)
    assert f.fit_circle(P).ccw
    assert not f.fit_circle(P[::-1]).ccw


def test_corner_is_the_line_intersection_not_a_sample() -> None:
    a = f.Line2(point=np.array([0.0, 0.0]), direction=np.array([1.0, 0.0]))
    d = np.array([np.cos(2.0), np.sin(2.0)])
    b = f.Line2(point=np.array([10.0, 0.0]) + 5 * d, direction=d)
    J = f.junction_point(a, b, near=np.array([9.0, 1.0]), max_shift_mm=5)
    assert np.allclose(J, [10.0, 0.0], atol=1e-9)
    assert np.degrees(f.turn_angle_rad(a, b, J)) == pytest.approx(np.degrees(2.0))


def test_line_circle_junction_picks_the_intersection_nearest_the_data() -> None:
    ln = f.Line2(point=np.array([-30.0, 5.0]), direction=np.array([1.0, 0.0]))
    c = f.Circle2(center=np.array([0.0, 0.0]), radius=10.0)
    x = np.sqrt(100 - 25)
    assert np.allclose(f.junction_point(ln, c, near=np.array([-8.0, 5.0]), max_shift_mm=5), [-x, 5.0])
    assert np.allclose(f.junction_point(ln, c, near=np.array([8.0, 5.0]), max_shift_mm=5), [x, 5.0])


def test_tangent_junction_that_misses_uses_the_closest_approach() -> None:
    ln = f.Line2(point=np.array([-30.0, 10.2]), direction=np.array([1.0, 0.0]))
    c = f.Circle2(center=np.array([0.0, 0.0]), radius=10.0)
    J = f.junction_point(ln, c, near=np.array([0.5, 10.0]), max_shift_mm=5)
    assert np.allclose(J, [0.0, 10.1], atol=1e-6)


def test_joint_refinement_enforces_tangency_and_beats_independent_fits() -> None:
    # a line running tangentially into a short arc (45 deg of r = 20): the arc alone is poorly determined,
    # the tangency lends it the line's evidence
    rng = np.random.default_rng(5)
    errs_free, errs_joint = [], []
    for _ in range(30):
        s = np.linspace(0, 40, 80)
        L = np.stack([s - 40.0, np.full_like(s, 20.0)], axis=1)  # ends at (0, 20), tangent to the circle
        A = _arc((0.0, 0.0), 20.0, np.pi / 2, -np.pi / 4, 30)
        L, A = L + rng.normal(0, 0.2, L.shape), A + rng.normal(0, 0.2, A.shape)
        free = [f.fit_line_tls(L), f.fit_circle(A)]
        ln, ci = f.refine_jointly([L, A], free, [f.Tangency(0, 1)])
        assert isinstance(ln, f.Line2) and isinstance(ci, f.Circle2)
        assert abs(ln.distance(ci.center[None])[0] - ci.radius) < 0.01  # tangent
        errs_free.append(np.hypot(*free[1].center))  # type: ignore[union-attr]
        errs_joint.append(np.hypot(*ci.center))
    assert np.mean(errs_joint) < 0.85 * np.mean(errs_free)


def test_s_curve_tangency_is_external() -> None:
    A = _arc((0.0, 0.0), 20.0, -np.pi / 2, np.pi / 3, 50)
    end = A[-1]
    c2 = 2 * end  # centre of the opposite arc mirrored through the junction (r = 20, external tangency)
    a2 = np.arctan2(end[1] - c2[1], end[0] - c2[0])
    B = _arc((c2[0], c2[1]), 20.0, a2, -np.pi / 3, 50)
    rng = np.random.default_rng(2)
    A, B = A + rng.normal(0, 0.1, A.shape), B + rng.normal(0, 0.1, B.shape)
    ca, cb = f.fit_circle(A), f.fit_circle(B)
    assert ca.ccw and not cb.ccw
    ra, rb = f.refine_jointly([A, B], [ca, cb], [f.Tangency(0, 1)])
    assert isinstance(ra, f.Circle2) and isinstance(rb, f.Circle2)
    assert np.hypot(*(ra.center - rb.center)) == pytest.approx(ra.radius + rb.radius, abs=1e-3)


def test_sparse_joint_fit_matches_dense(monkeypatch: pytest.MonkeyPatch) -> None:
    # long seams (many primitives) use the block-sparse LM; it must land where dense LM does
    rng = np.random.default_rng(8)
    s = np.linspace(0, 40, 80)
    L = np.stack([s - 40.0, np.full_like(s, 20.0)], axis=1) + rng.normal(0, 0.1, (80, 2))
    A = _arc((0.0, 0.0), 20.0, np.pi / 2, -np.pi / 3, 40) + rng.normal(0, 0.1, (40, 2))
    free = [f.fit_line_tls(L), f.fit_circle(A)]
    dense = f.refine_jointly([L, A], free, [f.Tangency(0, 1)])
    monkeypatch.setattr(f, "DENSE_MAX_PARAMS", 0)
    sparse = f.refine_jointly([L, A], free, [f.Tangency(0, 1)])
    assert isinstance(dense[1], f.Circle2) and isinstance(sparse[1], f.Circle2)
    assert np.allclose(dense[1].center, sparse[1].center, atol=1e-5)
    assert dense[1].radius == pytest.approx(sparse[1].radius, abs=1e-5)
    assert np.allclose(dense[0].direction, sparse[0].direction, atol=1e-7)


def _line_into_arc(kink_deg: float) -> np.ndarray:
    """60 mm of line along +x, then 90 deg of a 15 mm circle; tangent when ``kink_deg`` is 0, else the arc
    leaves the line turned by that much. Resampled every 0.5 mm (the segmentation's step)."""
    s = np.arange(0.0, 60.0, 0.5)
    L = np.stack([s, np.zeros_like(s)], axis=1)
    k = np.radians(kink_deg)
    a0 = -np.pi / 2 + k                      # start angle on the circle, centre to the left of travel
    c = L[-1] + 0.5 * np.array([1.0, 0.0]) - 15.0 * np.array([np.cos(a0), np.sin(a0)])
    A = _arc((c[0], c[1]), 15.0, a0, np.pi / 2, int(15.0 * np.pi / 2 / 0.5))
    return np.vstack([L, A])


@pytest.mark.parametrize(("kink_deg", "tangent"), [(0.0, True), (20.0, False)])
def test_a_line_run_into_the_arc_is_still_a_tangent_junction(kink_deg: float, tangent: bool) -> None:
    # the segmentation cut 6 mm too late: the line owns the start of the arc. At that break a tangent pair
    # cannot fit (the arc's first points lie off the line), at the tangent point it fits as well as a kink.
    # A real 20 deg kink, cut where it is, stays one
    from smartweldd.pipeline.pieces import Piece, Stretch, fit_piece, tangency_plausible

    rng = np.random.default_rng(4)
    P = _line_into_arc(kink_deg)
    P = P + rng.normal(0.0, 0.05, P.shape)
    st = [Stretch(P=P, idx=np.arange(len(P), dtype=float), sample_range=(0, len(P)))]
    brk = 120 + (12 if tangent else 0)
    a, b = Piece("line", [(0, 0, brk)]), Piece("arc", [(0, brk, len(P) - 1)])
    fit_piece(a, st)
    fit_piece(b, st)
    assert tangency_plausible(a, b, st, sigma=0.05) is tangent
