"""How a controller moves between robtargets: the poses of MoveL/MoveC and the joints of MoveJ. Pure numpy.

The feasibility check (smartweldd.pipeline.feasibility) and the simulated controller (smartweldd.sim) both
walk a program with these functions, so what is checked is what is executed.

- MoveL: TCP position on the straight line, orientation by slerp (ABB's linear interpolation).
- MoveC: TCP position on the circle through start, via and end; orientation slerped start -> via over the arc
  up to the via point, then via -> end. Interpolating through the via orientation (rather than start -> end
  directly) keeps the heading turning with the arc even when one piece turns the torch by more than 180 deg,
  where a plain start -> end slerp would take the short way round and wind the torch backwards.
- MoveJ: every joint linearly from start to target (ABB's axis interpolation), the target branch chosen by the
  robtarget's confdata (:func:`solve_target`).

Every sampler returns the samples *after* the start up to and including the end, so the samples of consecutive
moves concatenate without duplicates. Steps are at most ``step_mm`` of TCP travel and ``step_deg`` of torch
rotation (or of any joint, for MoveJ); issue 2 asks for 1 mm and 1 deg.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from smartweldd.errors import Infeasibility, InfeasibleError
from smartweldd.kinematics import (
    DEFAULT_MODEL,
    RobotModel,
    angle_between_quats_deg,
    confdata,
    fk,
    ik,
    matrix_from_quat,
    quat_from_matrix,
    slerp,
)
from smartweldd.movelist import Move, MoveList, RobTarget

Array = NDArray[np.float64]


def pose_from_robtarget(target: RobTarget) -> Array:
    """RobTarget -> base_from_tool transform (4, 4); position mm, quaternion [w, x, y, z]."""
    T = np.eye(4)
    T[:3, :3] = matrix_from_quat(np.asarray(target.quat_wxyz, dtype=float))
    T[:3, 3] = target.pos_mm
    return T


def _poses(pos: Array, quat: Array) -> Array:
    T = np.zeros((pos.shape[0], 4, 4))
    T[:, :3, :3] = matrix_from_quat(quat)
    T[:, :3, 3] = pos
    T[:, 3, 3] = 1.0
    return T


def _n_steps(length: float, step: float) -> int:
    return max(1, math.ceil(length / step - 1e-9))


def circle_through(p0: Array, p1: Array, p2: Array) -> tuple[Array, float, Array, Array, float, float]:
    """Circle through three 3-D points: (center, radius, u, v, angle_via, angle_end).

    ``u`` points from the center to p0 and ``v`` completes the in-plane basis so that the arc p0 -> p1 -> p2
    runs at increasing angle in [0, 2 pi); ``angle_via`` and ``angle_end`` are the angles (rad) of p1 and p2.
    Raises ValueError when the points are (nearly) collinear or coincide.
    """
    a, b = p1 - p0, p2 - p0
    n = np.cross(a, b)
    nn = float(np.dot(n, n))
    scale = max(float(np.dot(a, a)), float(np.dot(b, b)), 1e-12)
    if nn < 1e-10 * scale * scale:
        raise ValueError("MoveC start, via and end are collinear or coincide")
    # circumcenter of the triangle (p0, p1, p2)
    c = p0 + (np.dot(a, a) * np.cross(b, n) + np.dot(b, b) * np.cross(n, a)) / (2.0 * nn)
    r = float(np.linalg.norm(p0 - c))
    u = (p0 - c) / r
    v = np.cross(n / math.sqrt(nn), u)
    ang_via = math.atan2(float(np.dot(p1 - c, v)), float(np.dot(p1 - c, u))) % (2 * math.pi)
    ang_end = math.atan2(float(np.dot(p2 - c, v)), float(np.dot(p2 - c, u))) % (2 * math.pi)
    return c, r, u, v, ang_via, ang_end


def move_poses(start_T: Array, move: Move, step_mm: float = 1.0, step_deg: float = 1.0) -> Array:
    """TCP poses (K, 4, 4) the controller passes through on a MoveL or MoveC from ``start_T`` (4, 4).

    Excludes the start, ends exactly at the target; steps are at most ``step_mm`` and ``step_deg``.
    MoveJ has no Cartesian path: use :func:`movej_joints`. Raises ValueError for a degenerate MoveC.
    """
    start_T = np.asarray(start_T, dtype=float)
    p0 = start_T[:3, 3]
    q0 = quat_from_matrix(start_T[:3, :3])
    p2 = np.asarray(move.target.pos_mm, dtype=float)
    q2 = np.asarray(move.target.quat_wxyz, dtype=float)
    if move.kind == "MoveL":
        rot = float(angle_between_quats_deg(q0, q2))
        k = max(_n_steps(float(np.linalg.norm(p2 - p0)), step_mm), _n_steps(rot, step_deg))
        s = np.arange(1, k + 1) / k
        return _poses(p0[None] + s[:, None] * (p2 - p0)[None], slerp(q0, q2, s))
    if move.kind != "MoveC":
        raise ValueError(f"move_poses handles MoveL and MoveC, not {move.kind}")
    assert move.via is not None
    p1 = np.asarray(move.via.pos_mm, dtype=float)
    q1 = np.asarray(move.via.quat_wxyz, dtype=float)
    c, r, u, v, a_via, a_end = circle_through(p0, p1, p2)
    rot1 = float(angle_between_quats_deg(q0, q1))
    rot2 = float(angle_between_quats_deg(q1, q2))
    k1 = max(_n_steps(r * a_via, step_mm), _n_steps(rot1, step_deg))
    k2 = max(_n_steps(r * (a_end - a_via), step_mm), _n_steps(rot2, step_deg))
    s1 = np.arange(1, k1 + 1) / k1
    s2 = np.arange(1, k2 + 1) / k2
    ang = np.concatenate([s1 * a_via, a_via + s2 * (a_end - a_via)])
    pos = c[None] + r * (np.cos(ang)[:, None] * u[None] + np.sin(ang)[:, None] * v[None])
    pos[-1] = p2  # exact end, free of round-off
    quat = np.concatenate([slerp(q0, q1, s1), slerp(q1, q2, s2)])
    return _poses(pos, quat)


def movej_joints(q_from_deg: Array, q_to_deg: Array, step_deg: float = 1.0) -> Array:
    """Joint samples (K, 6) of a MoveJ: linear in every joint, no joint stepping more than ``step_deg``.

    Excludes the start, ends exactly at ``q_to_deg``.
    """
    qa = np.asarray(q_from_deg, dtype=float)
    qb = np.asarray(q_to_deg, dtype=float)
    k = _n_steps(float(np.max(np.abs(qb - qa))), step_deg)
    s = np.arange(1, k + 1) / k
    out = qa[None] + s[:, None] * (qb - qa)[None]
    out[-1] = qb
    return out


def shift_to_conf(q_deg: Array, conf: tuple[int, ...] | Array) -> Array:
    """Shift J1, J4 and J6 by multiples of 360 deg so that floor(q/90) equals cf1, cf4, cf6 where possible.

    A revolute joint turned by 360 deg gives the same pose, so this only picks the winding (ABB confdata
    quadrants, RAPID manual "confdata"); the arm configuration itself is not changed.
    """
    q = np.array(q_deg, dtype=float)
    for j, cf in zip((0, 3, 5), conf[:3], strict=True):
        k = math.floor((int(cf) * 90.0 + 45.0 - q[j]) / 360.0 + 0.5)
        cand = q[j] + 360.0 * k
        if math.floor(cand / 90.0) == int(cf):
            q[j] = cand
    return q


def conf_matches(q_deg: Array, conf: tuple[int, ...] | Array, tol_deg: float = 0.5) -> bool:
    """Joints (6,) lie in the cf1/cf4/cf6 quadrants of ``conf``, allowing ``tol_deg`` at a quadrant edge.

    The tolerance matters: a symmetric pose puts J4 at 0 +- 1e-14, where floor(q/90) flips between -1 and 0
    on round-off alone.
    """
    q = np.asarray(q_deg, dtype=float)
    for j, cf in zip((0, 3, 5), conf[:3], strict=True):
        if not (math.floor((q[j] - tol_deg) / 90.0) <= int(cf) <= math.floor((q[j] + tol_deg) / 90.0)):
            return False
    return True


def solve_target(target: RobTarget, q_seed_deg: Array, model: RobotModel, *, move_index: int = -1,
                 check_cfx: bool = True) -> Array:
    """Joints (6,) deg reaching ``target`` on the branch its confdata selects (what a MoveJ goes to).

    Newton IK only finds the solution near its seed, so several seeds are tried in one batch: the given
    seed, the seed moved to the nearest point of the cf6 (and cf1/cf4) quadrants, and the wrist-flipped
    seed. Each solution is shifted by whole turns to match the cf1/cf4/cf6 quadrants; the one that matches
    the conf (cfx included when ``check_cfx``) and lies nearest the seed wins. Raises InfeasibleError (kind
    "unreachable") when no seed converges; a solution in the wrong quadrant is still returned (the
    feasibility check compares it with the conf).
    """
    out = solve_targets([target], np.asarray(q_seed_deg, dtype=float)[None], model, move_indices=[move_index],
                        check_cfx=check_cfx)[0]
    if isinstance(out, InfeasibleError):
        raise out
    return out


def solve_targets(targets: list[RobTarget], q_seeds_deg: Array, model: RobotModel, *,
                  move_indices: list[int] | None = None,
                  check_cfx: bool = True) -> list[Array | InfeasibleError]:
    """:func:`solve_target` for many targets in one batched IK (one row of ``q_seeds_deg`` (K, 6) each).

    Each entry is the joints, or the InfeasibleError :func:`solve_target` would raise. The rows of the batch
    do not interact, so each answer is the one :func:`solve_target` gives alone; the feasibility check uses
    this to solve every MoveJ of a program at once.
    """
    n_seeds = 5
    all_seeds = []
    all_T = []
    for target, seed in zip(targets, np.asarray(q_seeds_deg, dtype=float), strict=True):
        conf = np.asarray(target.conf, dtype=int)
        # nearest point of each cf quadrant: the solution lies in it, so Newton starts within 90 deg of it
        j6_in = seed.copy()
        j6_in[5] = np.clip(j6_in[5], conf[2] * 90.0 + 1.0, conf[2] * 90.0 + 89.0)
        all_in = j6_in.copy()
        all_in[0] = np.clip(all_in[0], conf[0] * 90.0 + 1.0, conf[0] * 90.0 + 89.0)
        all_in[3] = np.clip(all_in[3], conf[1] * 90.0 + 1.0, conf[1] * 90.0 + 89.0)
        flipped = seed.copy()
        flipped[3] += 180.0
        flipped[4] = -flipped[4]
        flipped[5] += 180.0
        all_seeds.append(np.stack([seed, shift_to_conf(seed, conf), j6_in, all_in, shift_to_conf(flipped, conf)]))
        all_T.append(np.broadcast_to(pose_from_robtarget(target), (n_seeds, 4, 4)))
    if not targets:
        return []
    r = ik(np.concatenate(all_T), np.concatenate(all_seeds), model, iters=60)
    # every candidate shifted to its target's quadrants, and their confdata in one call
    shifted = np.stack([shift_to_conf(q, targets[k // n_seeds].conf) for k, q in enumerate(r.q_deg)])
    confs = confdata(shifted, model)
    out: list[Array | InfeasibleError] = []
    for t, target in enumerate(targets):
        rows = range(t * n_seeds, (t + 1) * n_seeds)
        seed = all_seeds[t][0]
        conf = np.asarray(target.conf, dtype=int)
        if not any(r.ok[k] for k in rows):
            move_index = -1 if move_indices is None else move_indices[t]
            out.append(InfeasibleError([Infeasibility(
                "unreachable", move_index, detail=f"no IK solution for target at {list(target.pos_mm)} mm "
                f"(residual {float(np.min(r.pos_err_mm[rows.start:rows.stop])):.1f} mm)")]))
            continue
        best: Array | None = None
        best_key: tuple[int, float] | None = None
        for k in rows:
            if not r.ok[k]:
                continue
            qs, c = shifted[k], confs[k]
            miss = int(np.sum(c[:3] != conf[:3])) * 2 + int(check_cfx and c[3] != conf[3])
            key = (miss, float(np.max(np.abs(qs - seed))))
            if best_key is None or key < best_key:
                best, best_key = qs, key
        assert best is not None
        out.append(best)
    return out


@dataclass(frozen=True)
class MovePath:
    """The TCP path of one move as drawn: ``points_mm`` (K, 3) from its start to its target."""

    index: int
    kind: str
    role: str
    workpiece: int
    points_mm: Array


def move_paths(movelist: MoveList, model: RobotModel = DEFAULT_MODEL, *, step_mm: float = 1.0) -> list[MovePath]:
    """The drawn path of every move, starting from home (FK of ``home_joints_deg``), for plots and 3D scenes.

    MoveL: the straight line; MoveC: the circle through start, via and end (the controller's own arc,
    :func:`move_poses`); MoveJ: a straight line between its end points (its true TCP path is curved in joint
    space; what matters in the picture is where the re-orientation happens).
    """
    T = fk(np.asarray(movelist.home_joints_deg, dtype=float), model)
    out: list[MovePath] = []
    for i, m in enumerate(movelist.moves):
        start = T[:3, 3].copy()
        if m.kind == "MoveJ":
            pts = np.stack([start, np.asarray(m.target.pos_mm, dtype=float)])
        else:
            try:
                poses = move_poses(T, m, step_mm=step_mm, step_deg=360.0)
                pts = np.concatenate([start[None], poses[:, :3, 3]])
            except ValueError:  # a degenerate MoveC (collinear points): draw what the numbers say, a line
                pts = np.stack([start, np.asarray(m.target.pos_mm, dtype=float)])
        out.append(MovePath(i, m.kind, m.role, m.workpiece, pts))
        T = pose_from_robtarget(m.target)
    return out
