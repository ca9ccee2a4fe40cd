"""How the simulated controller moves: one move -> a timed joint trajectory, or the error it stops with. Pure.

The paths are the controller's own (smartweldd.pipeline.interpolate, shared with the feasibility check):
MoveL/MoveC in Cartesian space with orientation interpolation, solved by warm-started IK at every 1 mm / 1 deg
step (:func:`smartweldd.kinematics.ik_path`); MoveJ linear in joint space to the IK solution its confdata
selects. A move is planned when it starts, from the joints the robot actually has, like the real controller,
and it is checked before the robot moves: a joint that would leave its range, a target out of reach or a wrist
flip stops the program with :class:`MotionError` naming the move and the joint.

Timing: every step takes the longest of its TCP distance over the programmed speed, its torch rotation over
the orientation speed (speeddata v_ori, 500 deg/s in v-data) and each joint's travel over its speed limit.
Acceleration is not modelled (the real path takes a little longer at each ``fine`` stop); the simulator runs
the program's geometry exactly, which is what the tests compare with the truth.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from smartweldd.errors import InfeasibleError
from smartweldd.kinematics import RobotModel, angle_between_quats_deg, fk, fk_pose, ik_path
from smartweldd.movelist import Move
from smartweldd.pipeline.interpolate import move_poses, movej_joints, solve_target
from smartweldd.protocol.constants import ErrorCode

Array = NDArray[np.float64]

#: ABB speeddata v_ori of the v-data family (deg/s)
V_ORI_DEG_S = 500.0
#: a joint stepping more than this between two 1 mm samples is a wrist flip (the controller refuses it)
MAX_JOINT_STEP_DEG = 20.0


class MotionError(Exception):
    """The controller stops: ``code`` (ErrorCode), the move, the joint (1..6, 0 none) and its value (deg)."""

    def __init__(self, code: ErrorCode, move_index: int, joint: int = 0, value_deg: float = 0.0,
                 detail: str = "") -> None:
        self.code = code
        self.move_index = move_index
        self.joint = joint
        self.value_deg = value_deg
        self.detail = detail
        where = f" on J{joint} = {value_deg:.1f} deg" if joint else ""
        super().__init__(f"move {move_index}: {code.name}{where} {detail}".rstrip())


@dataclass(frozen=True)
class Trajectory:
    """Joints ``q_deg`` (K+1, 6) at times ``t_s`` (K+1,) from 0; row 0 is where the move started."""

    t_s: Array
    q_deg: Array

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1])

    def at(self, t: float) -> Array:
        """Joints (6,) at time t (s) into the move, clamped to its ends; linear between samples."""
        if t <= 0.0:
            return self.q_deg[0].copy()
        if t >= self.t_s[-1]:
            return self.q_deg[-1].copy()
        k = int(np.searchsorted(self.t_s, t, side="right"))
        t0, t1 = self.t_s[k - 1], self.t_s[k]
        s = (t - t0) / (t1 - t0) if t1 > t0 else 1.0
        return np.asarray(self.q_deg[k - 1] + s * (self.q_deg[k] - self.q_deg[k - 1]))


def _timed(q: Array, model: RobotModel, speed_mm_s: float, joint_speed_deg_s: Array) -> Trajectory:
    pos, quat = fk_pose(q, model)
    ds = np.linalg.norm(np.diff(pos, axis=0), axis=1)
    dth = angle_between_quats_deg(quat[:-1], quat[1:])
    dq = np.abs(np.diff(q, axis=0)) / joint_speed_deg_s[None]
    dt = np.maximum.reduce([ds / max(speed_mm_s, 1e-6), dth / V_ORI_DEG_S, dq.max(axis=1)])
    return Trajectory(np.concatenate([[0.0], np.cumsum(dt)]), q)


def _check_limits(q: Array, model: RobotModel, move_index: int) -> None:
    lo, hi = np.asarray(model.lower_deg), np.asarray(model.upper_deg)
    bad = (q < lo) | (q > hi)
    if np.any(bad):
        k, j = np.argwhere(bad)[0]
        lim = lo[j] if q[k, j] < lo[j] else hi[j]
        raise MotionError(ErrorCode.JOINT_LIMIT, move_index, int(j) + 1, float(q[k, j]),
                          f"(limit {lim:.0f} deg)")


def plan_move(q_start_deg: Array, move: Move, move_index: int, model: RobotModel, *, speed_mm_s: float,
              joint_speed_deg_s: Sequence[float], step_mm: float = 1.0, step_deg: float = 1.0) -> Trajectory:
    """The trajectory of one move from the current joints; MotionError where the controller would stop."""
    q0 = np.asarray(q_start_deg, dtype=float)
    vmax = np.asarray(joint_speed_deg_s, dtype=float)
    if move.kind == "MoveJ":
        try:
            q_to = solve_target(move.target, q0, model, move_index=move_index)
        except InfeasibleError as exc:
            raise MotionError(ErrorCode.OUT_OF_REACH, move_index, detail=str(exc.problems[0])) from exc
        _check_limits(q_to[None], model, move_index)
        q = np.concatenate([q0[None], movej_joints(q0, q_to, step_deg)])
        return _timed(q, model, speed_mm_s, vmax)
    try:
        poses = move_poses(fk(q0, model), move, step_mm, step_deg)
    except ValueError as exc:
        raise MotionError(ErrorCode.BAD_MOVE, move_index, detail=str(exc)) from exc
    r = ik_path(poses, q0, model)
    if not np.all(r.ok):
        k = int(np.argmin(r.ok))
        raise MotionError(ErrorCode.OUT_OF_REACH, move_index,
                          detail=f"at {np.round(poses[k, :3, 3], 1).tolist()} mm")
    q = np.concatenate([q0[None], r.q_deg])
    _check_limits(q, model, move_index)
    step = np.abs(np.diff(q, axis=0)).max(axis=1)
    if np.any(step > MAX_JOINT_STEP_DEG):
        raise MotionError(ErrorCode.SINGULARITY, move_index,
                          detail=f"joint step {float(step.max()):.0f} deg between 1 mm samples")
    return _timed(q, model, speed_mm_s, vmax)


def plan_joint_move(q_start_deg: Array, q_target_deg: Array, model: RobotModel, *, speed_mm_s: float,
                    joint_speed_deg_s: Sequence[float], move_index: int = -1) -> Trajectory:
    """A MoveAbsJ to ``q_target_deg`` (homing): linear in joint space."""
    q0 = np.asarray(q_start_deg, dtype=float)
    q1 = np.asarray(q_target_deg, dtype=float)
    _check_limits(q1[None], model, move_index)
    q = np.concatenate([q0[None], movej_joints(q0, q1, 1.0)])
    return _timed(q, model, speed_mm_s, np.asarray(joint_speed_deg_s, dtype=float))
