"""Perturbations of a model A demonstration, written from issue 8's list of what real operators do. Pure numpy.

Operator model A (:mod:`smartweldd.sim.operator`) has no short excursions off the seam and never hesitates
while moving, so a pipeline tuned on A alone could never show that it copes with them. Model B is the held-out
check and must not be tuned on; these perturbations are written independently of it (from the issue's text and
how a hand guides a torch, not from :mod:`smartweldd.sim.operator_b`) and applied on top of model A's motion,
to tune on model A's own seeds:

- **bump**: the hand leaves the seam sideways by 2-4 mm and comes back within 0.2-0.5 s (a raised-cosine
  excursion across the travel direction, while moving; the torch heading is not changed);
- **hesitation**: the speed drops to 5-15 % of the planned speed for 0.4-1.0 s without stopping, then the
  operator goes on along the same path (the motion is re-timed; the recording grows by the time lost).

Each perturbation draws from a generator of its own (:func:`perturbed`), so the seam, the motion and the
torch of the underlying model A case are those of the unperturbed case.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

KINDS = ("bump", "hesitation")
#: the bench-public convention: slower than this is standing still (truth v_nominal counts the rest)
STILL_MM_S = 1.0


def _speed(pos: Array, t: Array) -> Array:
    return np.asarray(np.linalg.norm(np.gradient(pos[:, :2], t, axis=0), axis=1))


def _moving_window(rng: np.random.Generator, t: Array, speed: Array, dur: float, taken: list[tuple[float, float]],
                   margin_s: float) -> tuple[float, float] | None:
    """A window [t0, t0 + dur] where the torch moves faster than 2 mm/s throughout, at least ``margin_s``
    away from the recording's ends and from the windows already ``taken``; None if 40 draws find none."""
    for _ in range(40):
        t0 = float(rng.uniform(t[0] + margin_s, t[-1] - margin_s - dur))
        inside = (t >= t0) & (t <= t0 + dur)
        if not inside.any() or speed[inside].min() < 2.0:
            continue
        if any(t0 < b + margin_s and t0 + dur > a - margin_s for a, b in taken):
            continue
        taken.append((t0, t0 + dur))
        return t0, t0 + dur
    return None


def add_bumps(motion: Any, rng: np.random.Generator, n: int) -> Any:
    """``n`` excursions of 2-4 mm off the travel direction and back, each lasting 0.2-0.5 s."""
    t, pos = motion.t_s, motion.pos_mm.copy()
    speed = _speed(pos, t)
    vel = np.gradient(pos[:, :2], t, axis=0)
    taken: list[tuple[float, float]] = []
    for _ in range(n):
        amp, dur = float(rng.uniform(2.0, 4.0)), float(rng.uniform(0.2, 0.5))
        w = _moving_window(rng, t, speed, dur, taken, 1.5)
        if w is None:
            continue
        inside = (t >= w[0]) & (t <= w[1])
        mid = int(np.flatnonzero(inside)[len(np.flatnonzero(inside)) // 2])
        d = vel[mid] / max(float(np.linalg.norm(vel[mid])), 1e-9)
        normal = np.array([-d[1], d[0]]) * (1.0 if rng.random() < 0.5 else -1.0)
        u = (t[inside] - w[0]) / dur
        pos[inside, :2] += amp * np.sin(np.pi * u)[:, None] ** 2 * normal[None]
    return dataclasses.replace(motion, pos_mm=pos)


def add_hesitations(motion: Any, rng: np.random.Generator, n: int) -> Any:
    """``n`` slow-downs to 5-15 % of the speed for 0.4-1.0 s, without a stop; the motion is re-timed."""
    t, pos = motion.t_s, motion.pos_mm
    dt = float(t[1] - t[0])
    speed = _speed(pos, t)
    taken: list[tuple[float, float]] = []
    # rate of progress along the original timeline: 1, dipping smoothly to eps in each hesitation
    fine = np.arange(0.0, 2.0 * (t[-1] + 10.0), dt)
    rate = np.ones_like(fine)
    for _ in range(n):
        dur, eps = float(rng.uniform(0.4, 1.0)), float(rng.uniform(0.05, 0.15))
        w = _moving_window(rng, t, speed, dur, taken, 1.5)
        if w is None:
            continue
        # the hesitation is placed in the original timeline; in the new one it starts later by the time lost so far
        lag = float(np.interp(w[0], np.concatenate([[0.0], np.cumsum(rate[:-1]) * dt]), fine) - w[0])
        a = w[0] + lag
        ramp = 0.15  # s to slow down and to speed up again
        x = fine - a
        dip = np.clip(np.minimum(x / ramp, (dur + 2 * ramp - x) / ramp), 0.0, 1.0)
        dip = dip * dip * (3 - 2 * dip)
        rate = np.minimum(rate, 1.0 - (1.0 - eps) * dip)
    tau = np.concatenate([[0.0], np.cumsum(rate[:-1]) * dt])
    m = int(np.searchsorted(tau, t[-1])) + 1
    tau = np.minimum(tau[:m], t[-1])
    t_new = np.arange(m) * dt
    new_pos = np.column_stack([np.interp(tau, t, pos[:, k]) for k in range(3)])
    v_old = np.interp(tau, t, speed)
    moved_new = float(np.sum(v_old * rate[:m] > STILL_MM_S)) * dt
    moved_old = float(np.sum(rate[:m] * (v_old > STILL_MM_S))) * dt
    tremor = np.resize(motion.tremor_mm, (m, 3))  # the tremor goes on in real time
    return dataclasses.replace(
        motion, t_s=t_new, pos_mm=new_pos, tremor_mm=tremor,
        tangent_rad=np.interp(tau, t, motion.tangent_rad), tilt_az_rad=np.interp(tau, t, motion.tilt_az_rad),
        moving_time_s=float(motion.moving_time_s + moved_new - moved_old))


def perturbed(motion: Any, seed: int, kinds: tuple[str, ...], skill: str) -> Any:
    """``motion`` with the perturbations ``kinds`` (of :data:`KINDS`), drawn from their own generator seeded
    by the case ``seed``: a shaky operator 1-3 of each, a novice 0-2, an expert 0-1."""
    unknown = set(kinds) - set(KINDS)
    if unknown:
        raise ValueError(f"unknown perturbation(s) {', '.join(sorted(unknown))}; known: {', '.join(KINDS)}")
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, 80808])
    most = {"shaky": 3, "novice": 2, "expert": 1}.get(skill, 1)
    lo = 1 if skill == "shaky" else 0
    for kind in KINDS:  # a fixed order, so a kind's draws do not depend on the order asked for
        if kind not in kinds:
            continue
        k = int(rng.integers(lo, most + 1))
        motion = add_bumps(motion, rng, k) if kind == "bump" else add_hesitations(motion, rng, k)
    return motion
