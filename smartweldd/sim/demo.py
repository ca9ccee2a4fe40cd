"""Synthetic kinesthetic demonstrations with ground truth, built the way ``../shared/bench-public`` was. Pure.

:func:`make_case` draws a seam of one family (:mod:`smartweldd.sim.seams`), places it on the table at any
rotation (so headings cross +-pi), lets an operator of a given skill lead the torch along it
(:mod:`smartweldd.sim.operator`), solves the joints with :func:`smartweldd.kinematics.ik_path` from a start
configuration like the samples' ``q_start`` (torch down, J6 chosen so the whole winding stays inside the J6
range), and samples at 50, 100 or 250 Hz. ``truth`` has exactly the keys of bench-public ``truth.json``.

Calibration, reproduced by ``.venv/bin/python -m smartweldd.sim.calibrate`` (FK of each bench-public
demo.csv against its truth prims, and the same numbers for simulated cases beside them; dev = distance of the
TCP to the nearest true primitive, "moving" = 2 Hz low-passed speed > 1 mm/s):

=========  ========  ============  ===========  ===========  ========  =========  =========
case       skill     dev p90 (mm)  dev max      tremor (um)  tilt deg  hdg wobble speed cv
=========  ========  ============  ===========  ===========  ========  =========  =========
c000       expert    0.27          0.43         17 @ 8 Hz    3.1       2.9        0.19
c002/3/5/6 novice    0.23-0.55     0.38-0.99    26-55 @9-11  2.7-5.8   2.9-6.4    0.22-0.34
c001/4     shaky     0.43-0.80     0.81-1.10    30-44 @9-11  5.3-12.6  5.7        0.26-0.36
=========  ========  ============  ===========  ===========  ========  =========  =========

Other findings, all reproduced here:

- tremor is the > 5 Hz part of the TCP, per-axis std; its spectrum peaks at 8-11 Hz;
- the wander's spectrum has its median at 0.10-0.35 Hz; the height wanders by 0.08-0.34 mm (std);
- the tilt magnitude is constant over a recording; its azimuth is fixed in the base frame (+-29 deg wobble);
- the heading is ``travel + side * 90 deg + phi`` (lshape c005: side +1, phi 25.5 -> 115.3 deg measured),
  with a slow wobble of 3-6 deg; at a sharp corner it turns during the dwell;
- ``v_nominal`` = seam length / time spent moving: c000 562.4 mm / (79.5 s - 4.7 s still) = 7.52 (truth 7.50),
  c002 8.11 (8.11), c004 6.73 (6.86);
- dwells (speed < 1 mm/s): start 0.5-1.5 s, corners 0.8-2.4 s, end 0.6-1.1 s; starting from rest the speed
  rises at ~8 mm/s^2;
- the recording starts with the TCP 0.02-0.12 mm from the first weld point, z within 0.04 mm of the truth;
- J6 stays >= 20 deg inside its +-270 range; a cw seam starts near J6 -120..-220, a ccw one near +65..+200;
- closed seams start at a junction or, sometimes, inside a straight side (c005: the first and last prims are
  collinear halves of one side).

The noise is not made smaller than the samples show: every range above spans the samples' values.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import CubicSpline
from scipy.spatial import cKDTree

from smartweldd.kinematics import DEFAULT_MODEL, RobotModel, fk, ik, ik_path, jacobian
from smartweldd.pipeline.recording import Recording
from smartweldd.sim import operator_b
from smartweldd.sim.operator import SKILLS, draw_plan, operator_motion
from smartweldd.sim.perturb import perturbed
from smartweldd.sim.seams import (
    FAMILIES,
    Prim,
    junction_turns_deg,
    make_shape,
    prim_length,
    prim_start,
    reverse_prims,
    rotate_start,
    sample_prims,
    signed_area,
    split_line_start,
    transform_prims,
)
from smartweldd.sim.torch_demo import TorchDemo, draw_angles, tipped_poses

Array = NDArray[np.float64]

RATES_HZ = (50.0, 100.0, 250.0)
#: where seams are placed (mm, base frame): reachable with the torch down, as the samples are
REACH_R_MM = (420.0, 745.0)
REACH_Y_MM = 300.0
J6_MARGIN_DEG = 12.0


@dataclass(frozen=True)
class Case:
    """One demonstration and what the operator meant (bench-public truth.json keys)."""

    recording: Recording
    truth: dict[str, Any]


#: the operator models: "A" (smartweldd.sim.operator, calibrated on bench-public) and "B"
#: (smartweldd.sim.operator_b, written independently; the held-out check)
OPERATORS = ("A", "B")


def _rng(family: str, seed: int, skill: str, rate_hz: float, operator: str = "A") -> np.random.Generator:
    fam = FAMILIES.index(family) if family in FAMILIES else 99
    sk = SKILLS.index(skill) if skill in SKILLS else 99
    key = [int(seed) & 0xFFFFFFFF, fam, sk, int(rate_hz)]
    # model B draws from its own stream (A's key is kept as it was, so A's cases do not change)
    return np.random.default_rng(key if operator == "A" else [*key, 0xB])


#: with a tipped torch, a closed seam is demonstrated as its first part, turning at most this much (deg)
TORCH_TURN_MAX_DEG = 150.0


def open_part(prims: list[Prim]) -> list[Prim]:
    """The leading primitives of the closed chain ``prims`` whose travel direction turns at most
    TORCH_TURN_MAX_DEG in all (corners and arc sweeps), as an open seam."""
    turns = junction_turns_deg(prims, False)
    out = [prims[0]]
    total = abs(math.degrees(prims[0]["sweep"])) if prims[0]["type"] == "arc" else 0.0
    for p, turn in zip(prims[1:], turns, strict=False):
        total += abs(turn) + (abs(math.degrees(p["sweep"])) if p["type"] == "arc" else 0.0)
        if total > TORCH_TURN_MAX_DEG:
            break
        out.append(p)
    return out


def _draw_shape(family: str, rng: np.random.Generator, torch_angles: bool) -> tuple[list[Prim], bool] | None:
    """A seam of ``family`` in its own frame and whether it is closed; None when it is unusable."""
    local, closed = make_shape(family, rng)
    if closed and torch_angles:
        # a closed seam cannot be led round with a constant deliberate work angle on this robot: the torch
        # axis sweeps a cone about the vertical wider than the forearm's angle to it (J5 = 13-43 deg with the
        # torch down over the table), so J4 would have to turn a full 360 deg (range +-180 deg). A welder does
        # such a seam in parts; the demonstration is the first part, up to TORCH_TURN_MAX_DEG of turning
        local = open_part(rotate_start(local, int(rng.integers(len(local)))))
        return (local, False) if len(local) >= 2 else None
    if closed and rng.random() < 0.5:
        local = reverse_prims(local)  # cw
    return local, closed


def _reachable(P: Array) -> bool:
    r = np.hypot(P[:, 0], P[:, 1])
    return bool(np.all((r >= REACH_R_MM[0]) & (r <= REACH_R_MM[1]) & (np.abs(P[:, 1]) <= REACH_Y_MM)))


def _place(prims: list[Prim], rng: np.random.Generator) -> list[Prim] | None:
    P = sample_prims(prims, 2.0)
    c = P.mean(0)
    for _ in range(30):
        theta = float(rng.uniform(-np.pi, np.pi))
        target = np.array([rng.uniform(480, 640), rng.uniform(-170, 170)])
        cs, sn = math.cos(theta), math.sin(theta)
        shift = target - np.array([[cs, -sn], [sn, cs]]) @ c
        placed = transform_prims(prims, theta, shift)
        if _reachable(sample_prims(placed, 2.0)):
            return placed
    return None


def _choose_start(prims: list[Prim], closed: bool, rng: np.random.Generator) -> list[Prim]:
    if not closed:
        return reverse_prims(prims) if rng.random() < 0.5 else prims
    k = int(rng.integers(len(prims)))
    p = prims[k]
    if p["type"] == "line" and prim_length(p) >= 30.0 and rng.random() < 0.25:
        return split_line_start(prims, k, float(rng.uniform(0.3, 0.7)))
    return rotate_start(prims, k)


def _seed_joints(T0: Array, model: RobotModel) -> Array:
    """A torch-down start configuration for pose T0 like the samples' q_start (J5 ~ 20-40 deg)."""
    x, y = T0[0, 3], T0[1, 3]
    seed = np.array([math.degrees(math.atan2(y, x)), 25.0, 40.0, 0.0, 28.0, 0.0])
    Tref = fk(seed, model)
    h_ref = math.atan2(Tref[1, 0], Tref[0, 0])
    h0 = math.atan2(T0[1, 0], T0[0, 0])
    # J6 turns the tool about its own axis, which points down, so +J6 turns the heading clockwise
    seed[5] = math.degrees(math.remainder(h_ref - h0, 2 * math.pi))
    r = ik(T0, seed, model)
    return np.asarray(r.q_deg)


def _j6_estimate(T: Array, q0: Array) -> Array:
    """J6 along the path (deg), approximately: the heading change plus the J1 change, from q0."""
    h = np.unwrap(np.arctan2(T[:, 1, 0], T[:, 0, 0]))
    j1 = np.unwrap(np.arctan2(T[:, 1, 3], T[:, 0, 3]))
    return np.asarray(q0[5] - np.degrees(h - h[0]) + np.degrees(j1 - j1[0]))


IK_RATE_HZ = 50.0


def _joints(t: Array, T: Array, tremor: Array, q0: Array, model: RobotModel) -> Array | None:
    """Joints (N, 6) for poses T plus a positional tremor, or None when IK fails or jumps branches.

    The slow motion is solved exactly at <= 50 Hz knots (ik_path, warm-started from q0) and interpolated by a
    cubic spline; the 8-12 Hz tremor (tens of um) is added through the Jacobian (dq = J^-1 [dx; 0]), so a
    250 Hz minute-long demonstration costs a fraction of a second.
    """
    n = len(t)
    step = max(1, round((1.0 / float(t[1] - t[0])) / IK_RATE_HZ)) if n > 1 else 1
    knots = np.unique(np.concatenate([np.arange(0, n, step), [n - 1]]))
    r = ik_path(T[knots], q0, model, block=16)
    if not np.all(r.ok) or np.max(np.abs(np.diff(r.q_deg, axis=0)), initial=0.0) > 8.0:
        return None  # unreachable or a branch jump: not a real demonstration
    q = CubicSpline(t[knots], r.q_deg, axis=0)(t) if step > 1 else r.q_deg.copy()
    # put the exact poses back (the spline is within um of them), then add the tremor
    J, Tc = jacobian(q, model)
    dx = np.zeros((n, 6))
    dx[:, :3] = T[:, :3, 3] + tremor - Tc[:, :3, 3]
    dq = np.linalg.solve(J, dx[..., None])[..., 0]
    return np.asarray(q + np.degrees(dq))


def _poses(motion: Any, side: float, phi: float, prims: list[Prim], skill: str, rate_hz: float,
           torch_seed: list[int] | None) -> tuple[Array, TorchDemo | None]:
    """The operator's tool poses; with ``torch_seed``, tipped to deliberate angles drawn from a generator of
    their own (so the seam and the motion are those of the same case without them)."""
    if torch_seed is None:
        return motion.poses(side, phi), None
    trng = np.random.default_rng([int(torch_seed[0]) & 0xFFFFFFFF, 7114, *torch_seed[1:]])
    tplan = draw_angles(trng, len(prims), skill)
    return tipped_poses(motion.poses(side, phi), 1.0 / rate_hz, prims, tplan, trng), tplan


def _motion(prims: list[Prim], closed: bool, z: float, skill: str, rate_hz: float, rng: np.random.Generator,
            operator: str, n_corners: int, perturb: tuple[int, tuple[str, ...]]) -> Any:
    """The operator's motion by model ``operator``; model A's with the perturbations ``perturb`` = (case
    seed, kinds) laid on."""
    if operator != "A":
        return operator_b.demonstrate(prims, closed, z, skill, rate_hz, rng)
    motion = operator_motion(prims, closed, z, draw_plan(rng, skill, n_corners), rate_hz, rng)
    return perturbed(motion, perturb[0], perturb[1], skill) if perturb[1] else motion


def make_case(family: str, seed: int, skill: str = "novice", rate_hz: float = 100.0,
              pattern: list[dict[str, float]] | str | None = None,
              model: RobotModel = DEFAULT_MODEL, operator: str = "A", torch_angles: bool = False,
              perturb: tuple[str, ...] = ()) -> Case:
    """A seeded synthetic demonstration of ``family`` by an operator of ``skill`` sampled at ``rate_hz``.

    ``pattern`` is a list of ``{"x_mm", "y_mm", "rz_deg"}`` (first = the demonstrated workpiece), a style name
    for :func:`make_pattern` ("single", "row2", "row3", "rot90", "rot-90", "rot180", "rot_any", "mixed3"), or
    None (one workpiece). ``operator`` picks the operator model (:data:`OPERATORS`). Deterministic in
    (family, seed, skill, rate_hz, operator).

    ``torch_angles``: the operator tips the torch deliberately, work 30-60 deg and travel 0-15 deg per
    primitive (:mod:`smartweldd.sim.torch_demo`); ``truth["torch"]`` holds the angles. Its draws come from
    a generator of their own, so the seam and the motion are the same as without it.

    ``perturb``: kinds of :mod:`smartweldd.sim.perturb` laid on model A's motion (tuning material, issue 8).
    """
    if family not in FAMILIES:
        raise ValueError(f"unknown family {family!r}; known: {', '.join(FAMILIES)}")
    if skill not in SKILLS:
        raise ValueError(f"unknown skill {skill!r}; known: {', '.join(SKILLS)}")
    if operator not in OPERATORS:
        raise ValueError(f"unknown operator model {operator!r}; known: {', '.join(OPERATORS)}")
    rng = _rng(family, seed, skill, rate_hz, operator)
    lo, hi = np.asarray(model.lower_deg), np.asarray(model.upper_deg)
    for _attempt in range(40):
        drawn = _draw_shape(family, rng, torch_angles)
        if drawn is None:
            continue
        local, closed = drawn
        placed = _place(local, rng)
        if placed is None:
            continue
        prims = _choose_start(placed, closed, rng)
        turns = junction_turns_deg(prims, closed)
        n_corners = sum(1 for a in turns[: len(prims) - 1] if abs(a) >= 30.0)
        z = float(rng.uniform(0.0, 60.0))
        motion = _motion(prims, closed, z, skill, rate_hz, rng, operator, n_corners, (seed, perturb))
        for _k in range(12):
            side = -1.0 if rng.random() < 0.7 else 1.0
            phi = 0.0 if rng.random() < 0.7 else float(rng.choice([-1.0, 1.0]) * rng.uniform(10.0, 30.0))
            T, tplan = _poses(motion, side, phi, prims, skill, rate_hz, [seed, _k, _attempt] if torch_angles else None)
            q0 = _seed_joints(T[0], model)
            est = _j6_estimate(T, q0)
            shifts = [k for k in (-360.0, 0.0, 360.0)
                      if est.min() + k >= lo[5] + J6_MARGIN_DEG and est.max() + k <= hi[5] - J6_MARGIN_DEG]
            if not shifts:
                continue
            q0 = q0.copy()
            q0[5] += float(rng.choice(shifts))
            solved = _joints(motion.t_s, T, motion.tremor_mm, q0, model)
            if solved is None:
                continue
            q = solved
            if not (np.all(q >= lo + 3.0) and np.all(q <= hi - 3.0)):
                continue
            q = np.round(q, 5)
            t = np.round(motion.t_s, 6)
            tag = "" if operator == "A" else ":B"
            rec = Recording(t, q, f"sim{tag}:{family}:{seed}:{skill}:{int(rate_hz)}Hz")
            length = sum(prim_length(p) for p in prims)
            o = prim_start(prims[0])
            truth: dict[str, Any] = {
                "family": family, "case_seed": int(seed), "z": z, "side": side, "phi_deg": phi,
                "v_nominal": float(length / motion.moving_time_s),
                "direction": (("ccw" if signed_area(prims) > 0 else "cw") if closed else None),
                "closed": closed, "skill": skill, "rate_hz": float(rate_hz),
                "duration_s": float(t[-1] - t[0]), "origin": [float(o[0]), float(o[1])],
                "q_start": [float(x) for x in q[0]],
                "pattern": [{"x_mm": 0.0, "y_mm": 0.0, "rz_deg": 0.0}], "prims": prims,
            }
            if operator != "A":
                truth["operator"] = operator  # model A's truth keeps exactly the bench-public keys
            if tplan is not None:
                truth["torch"] = tplan.truth()
            if pattern is not None:
                truth["pattern"] = (make_pattern(truth, pattern, rng) if isinstance(pattern, str)
                                    else [dict(w) for w in pattern])
            return Case(rec, truth)
    raise RuntimeError(f"could not simulate a feasible {family} demonstration for seed {seed}")


def demo_for_scenario(family: str = "rounded_rect", seed: int = 1, *, skill: str = "novice",
                      rate_hz: float = 250.0) -> Recording:
    """A demonstration for the simulated controller to stream (same generator as the benchmark)."""
    return make_case(family, seed, skill, rate_hz).recording


# ------------------------------------------------------------------------------------------ patterns
PATTERN_STYLES = ("single", "row2", "row3", "rot90", "rot-90", "rot180", "rot_any", "mixed3")


def transform_truth_prims(prims: list[Prim], origin: Array, pose: dict[str, float]) -> list[Prim]:
    """The demonstrated seam placed on workpiece ``pose`` (bench-public README: rotate by rz about the W1
    origin, then translate by (x, y))."""
    rz = math.radians(pose.get("rz_deg", 0.0))
    o = np.asarray(origin, dtype=float)
    cs, sn = math.cos(rz), math.sin(rz)
    shift = o + np.array([pose.get("x_mm", 0.0), pose.get("y_mm", 0.0)]) - np.array([[cs, -sn], [sn, cs]]) @ o
    return transform_prims(prims, rz, shift)


def make_pattern(truth: dict[str, Any], style: str, rng: np.random.Generator) -> list[dict[str, float]]:
    """Workpiece poses relative to W1 for ``style``: copies beside the demonstrated one, each reachable.

    Copies that cannot be placed within reach are dropped, so a pattern may come out shorter.
    """
    if style not in PATTERN_STYLES:
        raise ValueError(f"unknown pattern style {style!r}; known: {', '.join(PATTERN_STYLES)}")
    prims, o = truth["prims"], np.asarray(truth["origin"])
    any_rz = float(rng.uniform(-170, 170))
    rots: list[float] = {"single": [], "row2": [0.0], "row3": [0.0, 0.0], "rot90": [90.0], "rot-90": [-90.0],
                         "rot180": [180.0], "rot_any": [any_rz],
                         "mixed3": [float(rng.choice([90.0, -90.0, 180.0])), any_rz]}[style]
    P = sample_prims(prims, 2.0)
    extent = float(np.max(np.linalg.norm(P - P.mean(0), axis=1)))
    out = [{"x_mm": 0.0, "y_mm": 0.0, "rz_deg": 0.0}]
    placed = [P]
    for rz in rots:
        best = None
        for _ in range(40):
            ang = float(rng.choice([math.pi / 2, -math.pi / 2, 0.0, math.pi])) + float(rng.normal(0, 0.08))
            ref = placed[int(rng.integers(len(placed)))].mean(0)
            centre = ref + (2 * extent + rng.uniform(15, 50)) * np.array([math.cos(ang), math.sin(ang)])
            pose = {"x_mm": 0.0, "y_mm": 0.0, "rz_deg": rz}
            Q = sample_prims(transform_truth_prims(prims, o, pose), 2.0)
            d = centre - Q.mean(0)
            Q = Q + d
            if not _reachable(Q):
                continue
            if any(float(cKDTree(R).query(Q)[0].min()) < 15.0 for R in placed):
                continue  # would overlap a workpiece already on the table
            best = ({"x_mm": float(d[0]), "y_mm": float(d[1]), "rz_deg": rz}, Q)
            break
        if best is not None:
            out.append(best[0])
            placed.append(best[1])
    return out
