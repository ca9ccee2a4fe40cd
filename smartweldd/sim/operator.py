"""The operator model of the demonstration simulator: how a person leads the torch along a seam. Pure numpy.

Given the seam (primitives in travel order) and a skill, :func:`tool_poses` returns the TCP poses the operator
produces at every sample: where along the seam the torch is (speed profile with stops), how far it wanders off
the seam, its tremor, its tilt and its heading. The numbers are calibrated against the seven bench-public
recordings (see :mod:`smartweldd.sim.demo` for what was measured).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from smartweldd.sim.seams import Prim, junction_turns_deg, prim_length, prim_points, prim_tangent

Array = NDArray[np.float64]

SKILLS = ("expert", "novice", "shaky")


@dataclass(frozen=True)
class Skill:
    """Ranges (lo, hi) each case draws its operator from; lengths mm, angles deg, times s."""

    wander_mm: tuple[float, float]       # std of the slow xy wander, per axis
    wander_z_mm: tuple[float, float]     # std of the slow height wander
    tremor_mm: tuple[float, float]       # std of the 8-12 Hz tremor, per axis
    heading_wobble_deg: tuple[float, float]
    tilt_deg: tuple[float, float]
    speed_cv: tuple[float, float]        # relative speed variation while travelling


SKILL_MODELS: dict[str, Skill] = {
    "expert": Skill((0.12, 0.20), (0.06, 0.12), (0.012, 0.022), (2.0, 3.5), (1.5, 4.0), (0.10, 0.18)),
    "novice": Skill((0.14, 0.34), (0.08, 0.24), (0.022, 0.055), (3.0, 6.5), (2.5, 6.5), (0.15, 0.28)),
    "shaky": Skill((0.26, 0.47), (0.15, 0.35), (0.030, 0.065), (4.5, 7.5), (4.0, 12.5), (0.20, 0.32)),
}

SHARP_STOP_DEG = 30.0   # the operator stops and re-orients at corners this sharp (bench-public README)
V_FLOOR = 0.25          # creeping speed (mm/s) that bounds the time spent near a stop
ACCEL = (6.0, 12.0)     # mm/s^2 when starting or stopping (bench-public c004: 0 -> 9 mm/s in ~1.1 s)


def smooth_noise(rng: np.random.Generator, n: int, dt: float, fc_hz: float, dims: int = 1) -> Array:
    """Zero-mean unit-std Gaussian noise (n, dims) with a Gaussian spectrum of corner ``fc_hz``."""
    m = max(16, int(2 ** math.ceil(math.log2(n + 64))))
    w = rng.standard_normal((m, dims))
    f = np.fft.rfftfreq(m, dt)
    W = np.fft.rfft(w, axis=0) * np.exp(-0.5 * (f / fc_hz) ** 2)[:, None]
    x = np.fft.irfft(W, m, axis=0)[:n]
    return np.asarray((x - x.mean(0)) / np.maximum(x.std(0), 1e-12))


def narrowband(rng: np.random.Generator, t: Array, f_lo: float, f_hi: float, dims: int) -> Array:
    """Tremor (len(t), dims): a few sinusoids in [f_lo, f_hi] Hz with slow amplitude modulation, unit std."""
    out = np.zeros((len(t), dims))
    for d in range(dims):
        for _ in range(3):
            f = rng.uniform(f_lo, f_hi)
            out[:, d] += np.sin(2 * np.pi * f * t + rng.uniform(0, 2 * np.pi))
    env = 0.6 + 0.4 * np.abs(smooth_noise(rng, len(t), float(t[1] - t[0]) if len(t) > 1 else 0.01, 0.3, dims))
    out *= env
    return np.asarray(out / np.maximum(out.std(0), 1e-12))


@dataclass(frozen=True)
class Plan:
    """The operator's plan for one demonstration (all drawn from the skill model)."""

    v_nominal: float
    wander: float
    wander_z: float
    tremor: float
    wobble_deg: float
    tilt_deg: float
    tilt_az: float
    speed_cv: float
    accel: float
    dwell_start: float
    dwell_end: float
    corner_dwells: tuple[float, ...]


def draw_plan(rng: np.random.Generator, skill: str, n_corners: int) -> Plan:
    s = SKILL_MODELS[skill]

    def u(r: tuple[float, float]) -> float:
        return float(rng.uniform(*r))

    return Plan(v_nominal=float(rng.uniform(4.0, 12.0)), wander=u(s.wander_mm), wander_z=u(s.wander_z_mm),
                tremor=u(s.tremor_mm), wobble_deg=u(s.heading_wobble_deg), tilt_deg=u(s.tilt_deg),
                tilt_az=float(rng.uniform(-np.pi, np.pi)), speed_cv=u(s.speed_cv), accel=u(ACCEL),
                dwell_start=float(rng.uniform(0.5, 1.5)), dwell_end=float(rng.uniform(0.5, 1.2)),
                corner_dwells=tuple(float(rng.uniform(0.8, 2.4)) for _ in range(n_corners)))


@dataclass(frozen=True)
class Timeline:
    """Arc length s (mm) and torch heading along the seam (rad, unwrapped) at every sample time."""

    t_s: Array
    s_mm: Array
    tangent_rad: Array
    moving_time_s: float


def _seam_tables(prims: list[Prim], closed: bool, ds: float = 0.05) -> tuple[Array, Array, Array, list[int]]:
    """Dense arc-length table: s (M,), xy (M, 2), tangent (M,) unwrapped with turns as steps, and the table
    index of the last point of each primitive (the next index is the first point of the next one)."""
    s_all, xy_all, tg_all = [], [], []
    s0 = 0.0
    prev_end_tan = None
    offset = 0.0
    for p in prims:
        L = prim_length(p)
        k = max(2, math.ceil(L / ds) + 1)
        u = np.linspace(0.0, 1.0, k)
        tg = prim_tangent(p, u)
        if prev_end_tan is not None:
            # continue the unwrapped tangent across the junction by the signed turn there
            jump = (tg[0] - prev_end_tan + np.pi) % (2 * np.pi) - np.pi
            offset = prev_end_tan + jump - tg[0]
        tg = tg + offset
        prev_end_tan = float(tg[-1])
        s_all.append(s0 + u * L)
        xy_all.append(prim_points(p, u))
        tg_all.append(tg)
        s0 += L
    end_idx = list(np.cumsum([len(x) for x in s_all]) - 1)
    return np.concatenate(s_all), np.concatenate(xy_all), np.concatenate(tg_all), [int(i) for i in end_idx]


def timeline(prims: list[Prim], closed: bool, plan: Plan, rate_hz: float,
             rng: np.random.Generator) -> Timeline:
    """Where along the seam the operator is at each sample, with stops at the start, sharp corners and end."""
    turns = junction_turns_deg(prims, closed)
    ends = np.cumsum([prim_length(p) for p in prims])
    L = float(ends[-1])
    corners = [float(ends[i]) for i, a in enumerate(turns[: len(prims) - 1]) if abs(a) >= SHARP_STOP_DEG]
    stops = [0.0, *corners, L]
    # speed along s: a smooth multiplicative variation, capped by constant-acceleration ramps at every stop
    ds = 0.05
    s = np.arange(0.0, L + ds / 2, ds)
    g = 1.0 + plan.speed_cv * smooth_noise(rng, len(s), ds, 1.0 / 30.0)[:, 0]  # correlation ~30 mm
    g = np.clip(g, 0.45, 1.7)
    st = np.asarray(stops)
    idx = np.searchsorted(st, s, side="right")
    prev_stop = st[np.clip(idx - 1, 0, len(st) - 1)]
    next_stop = st[np.clip(idx, 0, len(st) - 1)]
    ramp = np.sqrt(2 * plan.accel * np.minimum(s - prev_stop, np.maximum(next_stop - s, 0.0))) + V_FLOOR

    def profile(k: float) -> Array:
        return np.minimum(np.clip(k * g, 2.5, 16.0), ramp)

    # scale so the mean travel speed while moving (length / moving time) is v_nominal (bench-public truth)
    lo, hi = 0.2, 5.0 * plan.v_nominal
    for _ in range(50):
        k = 0.5 * (lo + hi)
        T = float(np.sum(ds / profile(k)[:-1]))
        if plan.v_nominal < L / T:
            hi = k
        else:
            lo = k
    v = profile(0.5 * (lo + hi))
    t_mov = np.concatenate([[0.0], np.cumsum(ds / v[:-1])])
    # insert the dwells: start, each sharp corner, end
    stop_times = np.interp(st, s, t_mov)
    dwell = [plan.dwell_start, *plan.corner_dwells[: len(st) - 2], plan.dwell_end]
    shift = np.concatenate([[0.0], np.cumsum(dwell)])  # time added before passing stop j
    total = float(t_mov[-1] + shift[-1])
    n = math.floor(total * rate_hz) + 1
    t = np.arange(n) / rate_hz
    # map sample time -> travel time (constant during dwells)
    knots_t = [0.0]
    knots_m = [0.0]
    for j, ts in enumerate(stop_times):
        knots_t.append(ts + shift[j])
        knots_m.append(ts)
        knots_t.append(ts + shift[j + 1])
        knots_m.append(ts)
    tm = np.interp(t, np.asarray(knots_t), np.asarray(knots_m))
    s_t = np.interp(tm, t_mov, s)
    return Timeline(t, s_t, np.zeros(0), float(t_mov[-1]))


def _smoothstep(x: Array) -> Array:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


@dataclass(frozen=True)
class Motion:
    """What the operator does at every sample, before the torch heading offset (side, phi) is chosen."""

    t_s: Array             # (N,) s
    pos_mm: Array          # (N, 3) TCP in the base frame, without the tremor
    tremor_mm: Array       # (N, 3) the 8-12 Hz tremor to add on top
    tangent_rad: Array     # (N,) travel direction incl. the operator's wobble and corner re-orientation
    tilt_az_rad: Array     # (N,) azimuth the torch axis is tipped towards
    tilt_rad: float        # tilt magnitude
    moving_time_s: float   # time spent travelling (dwells excluded)

    def poses(self, side: float, phi_deg: float) -> Array:
        """base_from_tool (N, 4, 4) with tool x at tangent + side * 90 deg + phi (ccw positive)."""
        heading = self.tangent_rad + side * np.pi / 2 + math.radians(phi_deg)
        n = len(self.t_s)
        T = np.zeros((n, 4, 4))
        T[:, :3, :3] = tilted_tool_matrix(heading, self.tilt_az_rad, self.tilt_rad)
        T[:, :3, 3] = self.pos_mm
        T[:, 3, 3] = 1.0
        return T


def operator_motion(prims: list[Prim], closed: bool, z_mm: float, plan: Plan, rate_hz: float,
                    rng: np.random.Generator) -> Motion:
    """The whole demonstration: sample times, TCP positions, heading reference and tilt."""
    tl = timeline(prims, closed, plan, rate_hz, rng)
    t, s_t = tl.t_s, tl.s_mm
    n = len(t)
    dt = 1.0 / rate_hz
    S, XY, TG, end_idx = _seam_tables(prims, closed)
    xy = np.stack([np.interp(s_t, S, XY[:, 0]), np.interp(s_t, S, XY[:, 1])], axis=1)
    # heading: the tangent (continuous on arcs); at a sharp corner it turns during the dwell, at a kink the
    # operator blends it over a few mm while moving.
    turns = junction_turns_deg(prims, closed)
    ends = np.cumsum([prim_length(p) for p in prims])
    tang = np.interp(s_t, S, TG)
    for i, a in enumerate(turns[: len(prims) - 1]):
        sc = float(ends[i])
        a_in, a_out = TG[end_idx[i]], TG[end_idx[i] + 1]
        at = np.flatnonzero(np.abs(s_t - sc) < 1e-6)
        if abs(a) >= SHARP_STOP_DEG and at.size:
            # re-orientation inside the corner dwell, after a short hold
            t0, t1 = t[at[0]], t[at[-1]]
            d = t1 - t0
            r0 = t0 + d * rng.uniform(0.1, 0.3)
            r1 = r0 + d * rng.uniform(0.45, 0.6)
            w = _smoothstep((t[at] - r0) / max(r1 - r0, 1e-6))
            tang[at] = a_in + w * (a_out - a_in)
        elif abs(a) > 1e-3:
            near = np.flatnonzero(np.abs(s_t - sc) < 3.0)
            if near.size:
                w = _smoothstep((s_t[near] - (sc - 3.0)) / 6.0)
                tang[near] = a_in + w * (a_out - a_in)
    tang = tang + math.radians(plan.wobble_deg) * smooth_noise(rng, n, dt, 0.25)[:, 0]
    # wander: slow, isotropic in the table plane, growing in over the first second (the operator starts with
    # the torch on the first weld point); z wander likewise; tremor 8-12 Hz on top
    env = 1.0 - 0.8 * np.exp(-t / 0.8)  # bench-public: the first sample lies 0.02-0.12 mm off the point
    wxy = plan.wander * smooth_noise(rng, n, dt, 0.25, 2) * env[:, None]
    wz = plan.wander_z * smooth_noise(rng, n, dt, 0.2)[:, 0] * env
    trem = plan.tremor * narrowband(rng, t, 8.0, 12.0, 3)
    trem[:, 2] *= 0.8
    pos = np.column_stack([xy + wxy, np.full(n, z_mm) + wz])
    # tilt: constant magnitude, azimuth fixed in the base frame with a slow +-25 deg wobble (measured)
    az = plan.tilt_az + math.radians(25.0) * smooth_noise(rng, n, dt, 0.2)[:, 0]
    return Motion(t, pos, trem, tang, az, math.radians(plan.tilt_deg), tl.moving_time_s)


def tilted_tool_matrix(heading: Array, az: Array, tau: float) -> Array:
    """Tool frame with x at ``heading`` in the table plane, then tilted by tau about the base-frame axis that
    tips the tool z (nominally base -z) towards azimuth ``az``."""
    c, s = np.cos(heading), np.sin(heading)
    n = len(heading)
    R0 = np.zeros((n, 3, 3))
    R0[:, 0, 0], R0[:, 1, 0] = c, s
    R0[:, 0, 1], R0[:, 1, 1] = s, -c
    R0[:, 2, 2] = -1.0
    # Rodrigues rotation about u = (sin az, -cos az, 0) by tau
    ux, uy = np.sin(az), -np.cos(az)
    ct, st = math.cos(tau), math.sin(tau)
    K = np.zeros((n, 3, 3))
    K[:, 0, 2], K[:, 2, 0] = uy, -uy
    K[:, 1, 2], K[:, 2, 1] = -ux, ux
    uu = np.zeros((n, 3, 3))
    uvec = np.stack([ux, uy, np.zeros(n)], axis=1)
    uu[:] = uvec[:, :, None] * uvec[:, None, :]
    Rt = ct * np.eye(3)[None] + st * K + (1 - ct) * uu
    return np.asarray(Rt @ R0)
