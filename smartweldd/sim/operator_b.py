"""Operator model B: a second, independent model of a person leading a cobot torch by hand. Pure numpy/scipy.

Written from how people guide a lead-through robot, not from operator model A (:mod:`smartweldd.sim.operator`)
and not calibrated on bench-public. It is the benchmark's held-out check (issue 8): the pipeline's thresholds
were never tuned on it. The person is modelled in three layers:

1. an *intent*: where along the seam they mean to be (arc length s over time), with dwells where they choose
   to stop, cruise speed changing in surges and creeps, hesitations where the speed falls close to zero without
   a full stop, slowing into corners they do not stop at, a false start and a creep past the end;
2. a *hand* that follows the intent with a lag (a first-order reach of time constant ``lag_s``: it falls
   behind at direction changes and cuts corners it does not stop at), overshoots a corner it stops at and
   comes back, rounds sharp corners when in a hurry, drifts slowly (an Ornstein-Uhlenbeck wander), bumps a few
   millimetres off the seam and back, wiggles while dwelling at the start and the end, and trembles
   (physiological tremor, 7-12 Hz band-limited noise whose amplitude grows with fatigue and comes in bursts);
3. a *wrist* that holds the torch at ``travel + side * 90 deg + phi``, turning it during a dwell at a corner
   it stops at and *while moving* at a corner it does not stop at (often starting before the corner), lagging
   the tangent on arcs, with a slow wobble; the torch tilt's magnitude and azimuth drift.

Skills differ only in the ranges below. Deterministic in the generator passed in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.signal import butter, lfilter, sosfiltfilt
from scipy.spatial.transform import Rotation

from smartweldd.sim.seams import Prim, junction_turns_deg, prim_length, prim_points, prim_tangent

Array = NDArray[np.float64]

SKILLS = ("expert", "novice", "shaky")


@dataclass(frozen=True)
class SkillB:
    """Ranges (lo, hi) each demonstration draws from. mm, s, deg, Hz; probabilities per corner / per metre."""

    cruise_mm_s: tuple[float, float]
    drift_mm: tuple[float, float]          # std of the slow wander (per axis)
    drift_tau_s: tuple[float, float]       # its correlation time
    tremor_mm: tuple[float, float]         # std of the tremor at the start (per axis)
    fatigue: tuple[float, float]           # relative tremor growth over the demonstration
    lag_s: tuple[float, float]             # hand lag behind the intent
    p_dwell: float                         # probability of stopping at a sharp corner
    overshoot_mm: tuple[float, float]      # past a corner one stops at
    cut_mm: tuple[float, float]            # rounding of a sharp corner one does not stop at (half-length)
    bumps_per_m: float                     # short excursions off the seam
    bump_mm: tuple[float, float]
    hesitations_per_m: float
    surges_per_m: float
    wobble_deg: tuple[float, float]
    tilt_deg: tuple[float, float]


SKILL_B: dict[str, SkillB] = {
    "expert": SkillB((5.0, 11.0), (0.08, 0.16), (2.0, 5.0), (0.008, 0.02), (0.0, 0.3), (0.04, 0.08), 0.95,
                     (0.2, 0.8), (0.5, 1.2), 0.0, (0.5, 1.0), 0.5, 1.0, (1.5, 3.0), (1.0, 4.0)),
    "novice": SkillB((4.0, 10.0), (0.12, 0.28), (1.5, 4.0), (0.015, 0.045), (0.1, 0.6), (0.06, 0.14), 0.85,
                     (0.4, 1.8), (0.8, 2.0), 1.0, (0.6, 1.6), 1.5, 2.0, (2.5, 5.5), (2.0, 7.0)),
    "shaky": SkillB((3.5, 9.0), (0.22, 0.45), (1.0, 3.0), (0.03, 0.08), (0.3, 1.0), (0.08, 0.20), 0.75,
                    (0.8, 3.0), (1.0, 2.5), 2.0, (0.8, 2.5), 3.0, 3.0, (4.0, 7.5), (3.0, 11.0)),
}

CORNER_DEG = 30.0     # a corner the operator may stop at (the seam families' sharp corners)
#: "moving" as bench-public's truth counts it (its v_nominal = length / time moving faster than this)
V_STILL_MM_S = 1.0
V_MIN_MM_S = 0.3      # the intent never stands still except in a dwell (keeps t(s) finite)


@dataclass(frozen=True)
class MotionB:
    """The demonstration before the torch offset (side, phi) is chosen; the interface demo.make_case uses."""

    t_s: Array
    pos_mm: Array          # (N, 3) without tremor
    tremor_mm: Array       # (N, 3)
    travel_rad: Array      # (N,) the wrist's travel reference (before side / phi)
    tilt_rad: Array        # (N,)
    tilt_az_rad: Array     # (N,)
    moving_time_s: float

    def poses(self, side: float, phi_deg: float) -> Array:
        """base_from_tool (N, 4, 4): tool x at travel + side * 90 deg + phi, tool z down, then tilted."""
        h = self.travel_rad + side * math.pi / 2 + math.radians(phi_deg)
        n = len(h)
        R0 = np.zeros((n, 3, 3))
        R0[:, 0, 0], R0[:, 1, 0] = np.cos(h), np.sin(h)
        R0[:, 0, 1], R0[:, 1, 1] = np.sin(h), -np.cos(h)
        R0[:, 2, 2] = -1.0
        # tip the tool axis towards tilt_az: rotate about the horizontal axis perpendicular to that azimuth
        axis = np.stack([np.sin(self.tilt_az_rad), -np.cos(self.tilt_az_rad), np.zeros(n)], axis=1)
        R = Rotation.from_rotvec(axis * self.tilt_rad[:, None]).as_matrix() @ R0
        T = np.zeros((n, 4, 4))
        T[:, :3, :3] = R
        T[:, :3, 3] = self.pos_mm
        T[:, 3, 3] = 1.0
        return T


# ------------------------------------------------------------------------------------------ noise sources
def _ou(rng: np.random.Generator, n: int, dt: float, tau: float, dims: int) -> Array:
    """Smooth unit-variance random drift (n, dims) of correlation time ~tau: white noise through two
    first-order lags (a hand's slow drift has a bounded velocity; a plain Ornstein-Uhlenbeck path has not)."""
    a = math.exp(-dt / (0.5 * tau))
    m = n + int(4 * tau / dt) + 8  # burn-in, so the drift starts in equilibrium
    x = lfilter([1 - a], [1.0, -a], rng.standard_normal((m, dims)), axis=0)
    x = lfilter([1 - a], [1.0, -a], x, axis=0)[m - n:]
    return np.asarray((x - x.mean(0)) / np.maximum(x.std(0), 1e-12))


def _tremor(rng: np.random.Generator, t: Array, rate: float, amp0: float, fatigue: float) -> Array:
    """Band-limited 7-12 Hz noise (N, 3), amplitude amp0 growing by ``fatigue`` over the run, with bursts."""
    n = len(t)
    hi = min(12.0, 0.45 * rate)
    sos = butter(2, [7.0, hi], btype="bandpass", fs=rate, output="sos")
    x = sosfiltfilt(sos, rng.standard_normal((n + 200, 3)), axis=0)[100:100 + n]
    x /= np.maximum(x.std(0), 1e-12)
    T = max(float(t[-1]), 1e-6)
    env = 1.0 + fatigue * t / T
    # bursts: the tremor doubles for a second or two when the operator tenses (a few per minute)
    for _ in range(rng.poisson(T / 25.0)):
        c, w = rng.uniform(0, T), rng.uniform(0.5, 2.0)
        env *= 1.0 + rng.uniform(0.5, 1.2) * np.exp(-0.5 * ((t - c) / w) ** 2)
    x[:, 2] *= 0.7
    return np.asarray(amp0 * env[:, None] * x)


# ------------------------------------------------------------------------------------------ seam tables
@dataclass(frozen=True)
class _Table:
    s: Array          # (M,) arc length mm
    xy: Array         # (M, 2)
    tangent: Array    # (M,) unwrapped, turns as steps
    corners: list[tuple[float, float]]   # (s, turn deg) of every non-smooth junction


def _table(prims: list[Prim], ds: float = 0.05) -> _Table:
    s_l, xy_l, tg_l = [], [], []
    s0, prev = 0.0, None
    for p in prims:
        L = prim_length(p)
        u = np.linspace(0.0, 1.0, max(2, math.ceil(L / ds) + 1))
        tg = prim_tangent(p, u)
        if prev is not None:
            tg = tg + (prev + math.remainder(float(tg[0]) - prev, 2 * math.pi) - tg[0])
        prev = float(tg[-1])
        s_l.append(s0 + u * L)
        xy_l.append(prim_points(p, u))
        tg_l.append(tg)
        s0 += L
    turns = junction_turns_deg(prims, False)
    ends = np.cumsum([prim_length(p) for p in prims])
    corners = [(float(ends[i]), float(a)) for i, a in enumerate(turns[: len(prims) - 1]) if abs(a) > 1.0]
    return _Table(np.concatenate(s_l), np.concatenate(xy_l), np.concatenate(tg_l), corners)


# ------------------------------------------------------------------------------------------ 1. intent
@dataclass(frozen=True)
class _Intent:
    t: Array
    s: Array                  # intended arc length at each sample
    dwells: list[tuple[float, float, float]]   # (s, t_from, t_to) of every stop
    moving_time_s: float


def _speed_profile(rng: np.random.Generator, sk: SkillB, L: float, stops: list[float],
                   slow: list[float], ds: float) -> Array:
    s = np.arange(0.0, L + ds / 2, ds)
    v = np.full(len(s), rng.uniform(*sk.cruise_mm_s))
    m = L / 1000.0
    for _ in range(rng.poisson(sk.surges_per_m * m)):   # surges and creeps of 10-40 mm
        c, w = rng.uniform(0, L), rng.uniform(10.0, 40.0)
        v *= 1.0 + rng.choice([-0.5, 0.6]) * rng.uniform(0.4, 1.0) * np.exp(-0.5 * ((s - c) / (0.4 * w)) ** 2)
    for _ in range(rng.poisson(sk.hesitations_per_m * m)):  # near-stops over 1-3 mm, never a full stop
        c, w = rng.uniform(5.0, max(L - 5.0, 5.1)), rng.uniform(1.0, 3.0)
        v *= 1.0 - rng.uniform(0.75, 0.92) * np.exp(-0.5 * ((s - c) / w) ** 2)
    for c in slow:   # slowing into a corner without stopping
        v *= 1.0 - rng.uniform(0.3, 0.6) * np.exp(-0.5 * ((s - c) / 4.0) ** 2)
    for c in stops:  # approach and departure at a constant acceleration over 3-8 mm (speed ~ sqrt(distance))
        d = np.abs(s - c) / rng.uniform(3.0, 8.0)
        v *= np.sqrt(np.clip(d, 0.0, 1.0))
    return np.asarray(np.maximum(v, V_MIN_MM_S))


def _intent(rng: np.random.Generator, sk: SkillB, tab: _Table, rate: float) -> tuple[_Intent, set[float]]:
    """Arc length over time; returns also the corners the operator stops at."""
    L = float(tab.s[-1])
    stop_corners = {c for c, a in tab.corners if abs(a) >= CORNER_DEG and rng.random() < sk.p_dwell}
    slow = [c for c, a in tab.corners if abs(a) >= CORNER_DEG and c not in stop_corners]
    false_start = float(rng.uniform(1.0, 2.5)) if rng.random() < 0.5 else None
    stops = [0.0, *sorted(stop_corners), L] + ([false_start] if false_start else [])
    ds = 0.05
    v = _speed_profile(rng, sk, L, stops, slow, ds)
    s_grid = np.arange(0.0, L + ds / 2, ds)
    t_move = np.concatenate([[0.0], np.cumsum(ds / v[:-1])])
    # dwells: start (torch placed, then a moment before moving), false start, corners, end
    dw = {0.0: rng.uniform(0.6, 1.8), L: rng.uniform(0.8, 2.0)}
    if false_start:
        dw[false_start] = rng.uniform(0.3, 0.9)
    for c in stop_corners:
        dw[c] = rng.uniform(0.7, 2.5)
    keys = sorted(dw)
    # knots (sample time, travel time): travel time stands still during each dwell
    knots_t, knots_m, dwells, shift = [0.0], [0.0], [], 0.0
    for c in keys:
        tm = float(np.interp(c, s_grid, t_move))
        knots_t += [tm + shift, tm + shift + dw[c]]
        knots_m += [tm, tm]
        dwells.append((c, tm + shift, tm + shift + dw[c]))
        shift += dw[c]
    t = np.arange(math.floor(knots_t[-1] * rate) + 1) / rate
    s = np.interp(np.interp(t, np.asarray(knots_t), np.asarray(knots_m)), t_move, s_grid)
    moving_time = float(np.sum(np.diff(t_move)[v[:-1] > V_STILL_MM_S]))
    return _Intent(t, np.clip(s, 0.0, L), dwells, moving_time), stop_corners


# ------------------------------------------------------------------------------------------ 2. hand
def _round_corners(tab: _Table, s: Array, xy: Array, cuts: dict[float, float]) -> Array:
    """Replace the path within ``d`` of each corner by a quadratic Bezier through the corner's control point."""
    out = xy.copy()
    for c, d in cuts.items():
        near = np.abs(s - c) < d
        if not near.any():
            continue
        p0 = np.array([np.interp(c - d, tab.s, tab.xy[:, k]) for k in range(2)])
        p1 = np.array([np.interp(c, tab.s, tab.xy[:, k]) for k in range(2)])
        p2 = np.array([np.interp(c + d, tab.s, tab.xy[:, k]) for k in range(2)])
        u = ((s[near] - (c - d)) / (2 * d))[:, None]
        out[near] = (1 - u) ** 2 * p0 + 2 * u * (1 - u) * p1 + u * u * p2
    return out


def _bump(t: Array, c: float, w: float) -> Array:
    x = np.clip((t - c) / w, 0.0, 1.0)
    return np.asarray(np.sin(math.pi * x) ** 2)


def _hand(rng: np.random.Generator, sk: SkillB, tab: _Table, it: _Intent, stop_corners: set[float],
          rate: float) -> Array:
    t, s = it.t, it.s
    n, dt = len(t), 1.0 / rate
    xy = np.stack([np.interp(s, tab.s, tab.xy[:, 0]), np.interp(s, tab.s, tab.xy[:, 1])], axis=1)
    tg = np.interp(s, tab.s, tab.tangent)
    cuts = {c: float(rng.uniform(*sk.cut_mm)) for c, a in tab.corners
            if abs(a) >= CORNER_DEG and c not in stop_corners}
    xy = _round_corners(tab, s, xy, cuts)
    # the hand reaches for the intent with a lag (first order, exact discretisation)
    a = math.exp(-dt / rng.uniform(*sk.lag_s))
    xy = np.asarray(lfilter([1 - a], [1.0, -a], xy - xy[0], axis=0) + xy[0])
    # overshoot past a corner one stops at, along the incoming direction, and back during the dwell
    for c, t0, _t1 in it.dwells:
        if c in stop_corners:
            d_in = float(np.interp(c - 0.2, tab.s, tab.tangent))
            o = rng.uniform(*sk.overshoot_mm)
            xy += o * _bump(t, t0 - 0.1, rng.uniform(0.5, 1.0))[:, None] * np.array([math.cos(d_in),
                                                                                   math.sin(d_in)])
    # bumps off the seam and back: a few mm sideways for a fraction of a second
    L = float(tab.s[-1])
    moving_idx = np.flatnonzero(np.gradient(s) > 0)
    for _ in range(rng.poisson(sk.bumps_per_m * L / 1000.0)):
        if moving_idx.size == 0:
            break
        i = int(rng.choice(moving_idx))
        normal = np.array([-math.sin(tg[i]), math.cos(tg[i])]) * rng.choice([-1.0, 1.0])
        xy += rng.uniform(*sk.bump_mm) * _bump(t, t[i], rng.uniform(0.25, 0.7))[:, None] * normal
    # wiggles while dwelling at the start (after the first moments) and the end
    for c, t0, t1 in (it.dwells[0], it.dwells[-1]):
        w = _bump(t, t0 + 0.3 if c == 0.0 else t0, max(t1 - t0 - 0.3, 0.2))
        xy += 0.25 * w[:, None] * _ou(rng, n, dt, 0.15, 2)
    # slow drift, faded in over the first second (the torch starts on the first weld point)
    fade = 1.0 - np.exp(-t / 1.0)
    xy += rng.uniform(*sk.drift_mm) * fade[:, None] * _ou(rng, n, dt, rng.uniform(*sk.drift_tau_s), 2)
    return np.asarray(xy)


# ------------------------------------------------------------------------------------------ 3. wrist
def _travel_reference(rng: np.random.Generator, sk: SkillB, tab: _Table, it: _Intent,
                      stop_corners: set[float], rate: float) -> Array:
    """The wrist's travel direction: the seam tangent, turned during the dwell at a stop corner, while
    moving at other corners and kinks (blended over a few mm, often starting early), lagging on arcs."""
    t, s = it.t, it.s
    dt = 1.0 / rate
    tg = np.interp(s, tab.s, tab.tangent)
    # smooth the steps at every junction over [c - before, c + after] of arc length
    for c, _turn in tab.corners:
        d_in = float(np.interp(c - 0.1, tab.s, tab.tangent))
        d_out = float(np.interp(c + 0.1, tab.s, tab.tangent))
        if c in stop_corners:
            dw = next(d for d in it.dwells if d[0] == c)
            r0 = dw[1] + rng.uniform(0.1, 0.35) * (dw[2] - dw[1])
            r1 = r0 + rng.uniform(0.35, 0.55) * (dw[2] - dw[1])
            w = np.clip((t - r0) / (r1 - r0), 0.0, 1.0)
            region = np.abs(s - c) < 1e-6
        else:
            before, after = rng.uniform(2.0, 7.0), rng.uniform(1.0, 5.0)
            w = np.clip((s - (c - before)) / (before + after), 0.0, 1.0)
            region = (s > c - before) & (s < c + after)
        tg = np.where(region, d_in + w * w * (3 - 2 * w) * (d_out - d_in), tg)
    a = math.exp(-dt / rng.uniform(0.1, 0.3))
    tg = np.asarray(lfilter([1 - a], [1.0, -a], tg - tg[0]) + tg[0])
    return np.asarray(tg + math.radians(rng.uniform(*sk.wobble_deg)) * _ou(rng, len(t), dt, 2.0, 1)[:, 0])


def demonstrate(prims: list[Prim], closed: bool, z_mm: float, skill: str, rate_hz: float,
                rng: np.random.Generator) -> MotionB:
    """The whole demonstration of ``prims`` (travel order) by an operator of ``skill`` at ``rate_hz``."""
    sk = SKILL_B[skill]
    tab = _table(prims)
    it, stop_corners = _intent(rng, sk, tab, rate_hz)
    xy = _hand(rng, sk, tab, it, stop_corners, rate_hz)
    n, dt = len(it.t), 1.0 / rate_hz
    fade = 1.0 - np.exp(-it.t / 1.0)
    z = z_mm + rng.uniform(0.6, 1.0) * np.mean(sk.drift_mm) * fade * _ou(rng, n, dt, 3.0, 1)[:, 0]
    trem = _tremor(rng, it.t, rate_hz, rng.uniform(*sk.tremor_mm), rng.uniform(*sk.fatigue))
    travel = _travel_reference(rng, sk, tab, it, stop_corners, rate_hz)
    tilt = np.radians(rng.uniform(*sk.tilt_deg) + 1.0 * _ou(rng, n, dt, 8.0, 1)[:, 0])
    az = rng.uniform(-math.pi, math.pi) + math.radians(20.0) * _ou(rng, n, dt, 5.0, 1)[:, 0]
    return MotionB(it.t, np.column_stack([xy, z]), trem, travel, np.abs(tilt), az, it.moving_time_s)
