"""GoFa CRB 15000 kinematics: vectorised forward kinematics, warm-started numeric IK, ABB confdata.

The model is the thesis's (Table 2.1) in standard Denavit-Hartenberg form,
``A_i = Rz(theta_i + offset_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``, followed by the torch tool frame, a pure translation
of ``tool_mm`` in the flange frame. The numbers come from :class:`smartweldd.config.RobotConfig` and are pinned
by ``tests/data/gofa_fk_vectors.json`` to 1e-6 mm.

Conventions: lengths in mm, joint angles in degrees at the API, quaternions scalar-first ``[w, x, y, z]`` with
``w >= 0`` (ABB order). Homogeneous transforms are ``(..., 4, 4)`` arrays, ``base_from_tool``.

The wrist is not spherical (80 mm offset, a5), so there is no closed-form IK; :func:`ik` is a batched damped
Newton solver on the geometric Jacobian, and :func:`ik_path` walks a dense Cartesian path with warm starts so the
solution stays on one branch (what the controller does when it interpolates a MoveL).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


@dataclass(frozen=True)
class RobotModel:
    """DH table (mm / deg), tool translation (mm) and joint limits (deg), all from config."""

    offset_deg: tuple[float, ...] = (0.0, -90.0, 0.0, 0.0, 0.0, 0.0)
    alpha_deg: tuple[float, ...] = (-90.0, 0.0, -90.0, 90.0, -90.0, 0.0)
    d_mm: tuple[float, ...] = (265.0, 0.0, 0.0, 470.0, 0.0, 101.0)
    a_mm: tuple[float, ...] = (0.0, 440.0, 110.0, 0.0, 80.0, 0.0)
    tool_mm: tuple[float, float, float] = (32.7, 0.0, 165.54)
    lower_deg: tuple[float, ...] = (-180.0, -180.0, -225.0, -180.0, -180.0, -270.0)
    upper_deg: tuple[float, ...] = (180.0, 180.0, 85.0, 180.0, 180.0, 270.0)

    @property
    def limits_deg(self) -> Array:
        """(6, 2) array of [lower, upper] per joint."""
        return np.stack([np.asarray(self.lower_deg), np.asarray(self.upper_deg)], axis=1)


DEFAULT_MODEL = RobotModel()


# --------------------------------------------------------------------------------------------------- rotations
def quat_from_matrix(R: Array) -> Array:
    """Rotation matrices (..., 3, 3) -> unit quaternions (..., 4) as [w, x, y, z] with w >= 0."""
    R = np.asarray(R, dtype=float)
    if R.shape == (3, 3):
        return _quat_from_one_matrix(R)
    m00, m01, m02 = R[..., 0, 0], R[..., 0, 1], R[..., 0, 2]
    m10, m11, m12 = R[..., 1, 0], R[..., 1, 1], R[..., 1, 2]
    m20, m21, m22 = R[..., 2, 0], R[..., 2, 1], R[..., 2, 2]
    # Shepperd's method, branch per element for numerical stability.
    tr = m00 + m11 + m22
    q = np.empty((*R.shape[:-2], 4))
    cands = np.stack([tr, m00, m11, m22], axis=-1)
    k = np.argmax(cands, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        s0 = np.sqrt(np.maximum(1.0 + tr, 1e-300)) * 2
        s1 = np.sqrt(np.maximum(1.0 + m00 - m11 - m22, 1e-300)) * 2
        s2 = np.sqrt(np.maximum(1.0 - m00 + m11 - m22, 1e-300)) * 2
        s3 = np.sqrt(np.maximum(1.0 - m00 - m11 + m22, 1e-300)) * 2
        q0 = np.stack([0.25 * s0, (m21 - m12) / s0, (m02 - m20) / s0, (m10 - m01) / s0], axis=-1)
        q1 = np.stack([(m21 - m12) / s1, 0.25 * s1, (m01 + m10) / s1, (m02 + m20) / s1], axis=-1)
        q2 = np.stack([(m02 - m20) / s2, (m01 + m10) / s2, 0.25 * s2, (m12 + m21) / s2], axis=-1)
        q3 = np.stack([(m10 - m01) / s3, (m02 + m20) / s3, (m12 + m21) / s3, 0.25 * s3], axis=-1)
    q = np.where((k == 0)[..., None], q0, np.where((k == 1)[..., None], q1, np.where((k == 2)[..., None], q2, q3)))
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0, -q, q)


def _quat_from_one_matrix(R: Array) -> Array:
    """:func:`quat_from_matrix` of one matrix in Python floats, bit for bit the batched result.

    Building a move list converts a few hundred single robtargets, where the ~60 numpy calls on 1-element
    arrays of the batched form cost 30x the arithmetic (about 20 ms of a 3-workpiece ``process()``). The same
    IEEE operations in the same order give the same bits: the branch is the first largest candidate (as
    ``argmax``), ``max`` is ``np.maximum``, the norm sums the squares left to right as numpy's reduction of
    four elements does (tested against the batched form).
    """
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = R.tolist()
    tr = m00 + m11 + m22
    cands = (tr, m00, m11, m22)
    k = cands.index(max(cands))
    if k == 0:
        s = math.sqrt(max(1.0 + tr, 1e-300)) * 2
        q = (0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s)
    elif k == 1:
        s = math.sqrt(max(1.0 + m00 - m11 - m22, 1e-300)) * 2
        q = ((m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s)
    elif k == 2:
        s = math.sqrt(max(1.0 - m00 + m11 - m22, 1e-300)) * 2
        q = ((m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s)
    else:
        s = math.sqrt(max(1.0 - m00 - m11 + m22, 1e-300)) * 2
        q = ((m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s)
    w, x, y, z = q
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    if w < 0:
        w, x, y, z = -w, -x, -y, -z
    return np.array([w, x, y, z])


def matrix_from_quat(q_wxyz: Array) -> Array:
    """Quaternions (..., 4) [w, x, y, z] -> rotation matrices (..., 3, 3). Normalises its input."""
    q = np.asarray(q_wxyz, dtype=float)
    if q.shape == (4,):
        return _matrix_from_one_quat(q)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    R = np.empty((*q.shape[:-1], 3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - w * z)
    R[..., 0, 2] = 2 * (x * z + w * y)
    R[..., 1, 0] = 2 * (x * y + w * z)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - w * x)
    R[..., 2, 0] = 2 * (x * z - w * y)
    R[..., 2, 1] = 2 * (y * z + w * x)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def _matrix_from_one_quat(q: Array) -> Array:
    """:func:`matrix_from_quat` of one quaternion in Python floats, bit for bit the batched result (the same
    operations in the same order; see :func:`_quat_from_one_matrix` for why)."""
    w, x, y, z = q.tolist()
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def rot_z(angle_rad: Array | float) -> Array:
    """Rotation about z by angle (rad), shape (..., 3, 3)."""
    a = np.asarray(angle_rad, dtype=float)
    c, s = np.cos(a), np.sin(a)
    R = np.zeros((*a.shape, 3, 3))
    R[..., 0, 0] = c
    R[..., 0, 1] = -s
    R[..., 1, 0] = s
    R[..., 1, 1] = c
    R[..., 2, 2] = 1.0
    return R


def rotvec_from_matrix(R: Array) -> Array:
    """Rotation matrices (..., 3, 3) -> rotation vectors (..., 3) (rad), robust near 0 and pi."""
    R = np.asarray(R, dtype=float)
    cos = np.clip((np.trace(R, axis1=-2, axis2=-1) - 1) / 2, -1.0, 1.0)
    ang = np.arccos(cos)
    v = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)
    s = np.sin(ang)
    small = s < 1e-6
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(small[..., None], 0.5 * v, v * (ang / (2 * s))[..., None])
    # near pi: axis from the diagonal
    near_pi = small & (cos < 0)
    if np.any(near_pi):
        Rp = R[near_pi]
        axis = np.sqrt(np.clip((np.diagonal(Rp, axis1=-2, axis2=-1) + 1) / 2, 0, None))
        # fix signs from off-diagonal terms
        sx = np.where(Rp[:, 0, 1] + Rp[:, 1, 0] < 0, -1.0, 1.0)
        sz = np.where(Rp[:, 0, 2] + Rp[:, 2, 0] < 0, -1.0, 1.0)
        axis[:, 1] *= sx
        axis[:, 2] *= sz
        out[near_pi] = axis * np.pi
    return np.asarray(out)


def angle_between_quats_deg(q1: Array, q2: Array) -> Array:
    """Rotation angle (deg) between unit quaternions, treating q and -q as equal."""
    d = np.abs(np.sum(np.asarray(q1) * np.asarray(q2), axis=-1))
    return np.degrees(2 * np.arccos(np.clip(d, -1.0, 1.0)))


def slerp(q0: Array, q1: Array, s: Array) -> Array:
    """Spherical interpolation between two quaternions [w,x,y,z] at fractions s (N,) -> (N, 4)."""
    q0 = np.asarray(q0, float)
    q1 = np.asarray(q1, float)
    s = np.asarray(s, float)
    d = float(np.dot(q0, q1))
    if d < 0:
        q1, d = -q1, -d
    if d > 0.9995:
        q = q0[None] + s[:, None] * (q1 - q0)[None]
    else:
        th = np.arccos(d)
        q = (np.sin((1 - s) * th)[:, None] * q0 + np.sin(s * th)[:, None] * q1) / np.sin(th)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[:, :1] < 0, -q, q)


# ---------------------------------------------------------------------------------------------------- forward
def _dh_frames(q_deg: Array, model: RobotModel) -> Array:
    """Cumulative base_from_link_i transforms for i = 1..6 plus the tool: shape (N, 7, 4, 4).

    Composed column by column rather than by batched 4x4 products: with T = [R | p] and
    A_i = Rz(theta) Tz(d) Tx(a) Rx(alpha), the new columns are x' = x cos(theta) + y sin(theta),
    y' = (-x sin(theta) + y cos(theta)) cos(alpha) + z sin(alpha), z' = -(...) sin(alpha) + z cos(alpha) and
    p' = p + a x' + d z. Element-wise array operations on (N, 3) columns are ~5x faster than np.matmul on
    (N, 4, 4) stacks, which matters for FK of a whole 250 Hz recording.
    """
    q = np.atleast_2d(np.asarray(q_deg, dtype=float))
    th = np.radians(q + np.asarray(model.offset_deg))
    al = np.radians(np.asarray(model.alpha_deg))
    d = np.asarray(model.d_mm, dtype=float)
    a = np.asarray(model.a_mm, dtype=float)
    ct, st = np.cos(th), np.sin(th)
    ca, sa = np.cos(al), np.sin(al)
    n = q.shape[0]
    out = np.zeros((n, 7, 4, 4))
    out[:, :, 3, 3] = 1.0
    x = np.zeros((n, 3))
    y = np.zeros((n, 3))
    z = np.zeros((n, 3))
    x[:, 0] = 1.0
    y[:, 1] = 1.0
    z[:, 2] = 1.0
    p = np.zeros((n, 3))
    for i in range(6):
        c, s_ = ct[:, i:i + 1], st[:, i:i + 1]
        x1 = x * c + y * s_
        y1 = y * c - x * s_
        y2 = y1 * ca[i] + z * sa[i]
        z2 = z * ca[i] - y1 * sa[i]
        p = p + a[i] * x1 + d[i] * z
        x, y, z = x1, y2, z2
        out[:, i, :3, 0] = x
        out[:, i, :3, 1] = y
        out[:, i, :3, 2] = z
        out[:, i, :3, 3] = p
    tool = np.asarray(model.tool_mm, dtype=float)
    out[:, 6, :3, :3] = out[:, 5, :3, :3]
    out[:, 6, :3, 3] = p + x * tool[0] + y * tool[1] + z * tool[2]
    return out


def fk(q_deg: Array, model: RobotModel = DEFAULT_MODEL) -> Array:
    """Joint angles (N, 6) or (6,) in degrees -> base_from_tool transforms (N, 4, 4) or (4, 4)."""
    q = np.asarray(q_deg, dtype=float)
    T = _dh_frames(q, model)[:, 6]
    return T[0] if q.ndim == 1 else T


def fk_pose(q_deg: Array, model: RobotModel = DEFAULT_MODEL) -> tuple[Array, Array]:
    """Joints (N, 6) deg -> (TCP positions (N, 3) mm, quaternions (N, 4) wxyz)."""
    T = fk(np.atleast_2d(q_deg), model)
    return T[:, :3, 3], quat_from_matrix(T[:, :3, :3])


def _tool_jacobian(q_deg: Array, model: RobotModel) -> tuple[Array, Array, Array]:
    """(J (N, 6, 6), R (N, 3, 3), p (N, 3)): :func:`jacobian` without the (N, 7, 4, 4) frame stack.

    The IK calls this a few times per batch on small batches, where allocating and filling the frame stack and
    ``np.cross`` (which moves axes) cost more than the arithmetic; the same column-wise composition as
    :func:`_dh_frames`, keeping only each joint's axis and origin.
    """
    q = np.atleast_2d(np.asarray(q_deg, dtype=float))
    th = np.radians(q + np.asarray(model.offset_deg))
    al = np.radians(np.asarray(model.alpha_deg))
    ct, st = np.cos(th), np.sin(th)
    ca, sa = np.cos(al), np.sin(al)
    n = q.shape[0]
    x = np.zeros((n, 3))
    y = np.zeros((n, 3))
    z = np.zeros((n, 3))
    x[:, 0] = 1.0
    y[:, 1] = 1.0
    z[:, 2] = 1.0
    p = np.zeros((n, 3))
    axes = np.empty((6, n, 3))
    origins = np.empty((6, n, 3))
    for i in range(6):
        axes[i] = z
        origins[i] = p
        c, s_ = ct[:, i:i + 1], st[:, i:i + 1]
        x1 = x * c + y * s_
        y1 = y * c - x * s_
        y2 = y1 * ca[i] + z * sa[i]
        z2 = z * ca[i] - y1 * sa[i]
        p = p + model.a_mm[i] * x1 + model.d_mm[i] * z
        x, y, z = x1, y2, z2
    tool = model.tool_mm
    p = p + x * tool[0] + y * tool[1] + z * tool[2]
    r = p[None] - origins  # (6, N, 3)
    J = np.empty((n, 6, 6))
    a = axes
    J[:, 0, :] = (a[:, :, 1] * r[:, :, 2] - a[:, :, 2] * r[:, :, 1]).T
    J[:, 1, :] = (a[:, :, 2] * r[:, :, 0] - a[:, :, 0] * r[:, :, 2]).T
    J[:, 2, :] = (a[:, :, 0] * r[:, :, 1] - a[:, :, 1] * r[:, :, 0]).T
    J[:, 3:, :] = a.transpose(1, 2, 0)
    R = np.stack([x, y, z], axis=2)
    return J, R, p


def jacobian(q_deg: Array, model: RobotModel = DEFAULT_MODEL) -> tuple[Array, Array]:
    """Geometric Jacobian of the TCP (N, 6, 6) w.r.t. joint angles in *radians*, and the TCP transforms.

    Rows 0-2 are linear velocity (mm/rad), rows 3-5 angular velocity (rad/rad), both in the base frame.
    """
    J, R, p = _tool_jacobian(q_deg, model)
    T = np.zeros((J.shape[0], 4, 4))
    T[:, :3, :3] = R
    T[:, :3, 3] = p
    T[:, 3, 3] = 1.0
    return J, T


# ---------------------------------------------------------------------------------------------------- inverse
@dataclass(frozen=True)
class IKResult:
    """Solutions (N, 6) deg, a converged mask (N,), and the residuals (mm, deg) per target."""

    q_deg: Array
    ok: NDArray[np.bool_]
    pos_err_mm: Array
    rot_err_deg: Array
    #: smallest singular value of the Jacobian with lengths scaled to metres; < ~0.01 is near-singular
    manipulability: Array


def ik(T_target: Array, q_seed_deg: Array, model: RobotModel = DEFAULT_MODEL, *, iters: int = 30,
       tol_mm: float = 1e-4, tol_deg: float = 1e-4, max_step_deg: float = 20.0) -> IKResult:
    """Batched damped-Newton IK. Targets (N, 4, 4) (or (4, 4)), seeds (N, 6) or (6,) deg.

    Converges to the solution nearest the seed in practice; it does not search other branches. Joint limits
    are *not* applied here (the feasibility check reports them), so a winding J6 is returned as-is.
    """
    T = np.asarray(T_target, dtype=float)
    single = T.ndim == 2
    T = T.reshape(-1, 4, 4)
    n = T.shape[0]
    q = np.broadcast_to(np.asarray(q_seed_deg, dtype=float), (n, 6)).copy()
    active = np.ones(n, dtype=bool)
    pos_err = np.full(n, np.inf)
    rot_err = np.full(n, np.inf)
    # the Jacobian at each row's final q: a converged row's last evaluation is its final one, so only the rows
    # still moving when the iterations ran out are evaluated again at the end
    J_final = np.empty((n, 6, 6))
    stale = np.ones(n, dtype=bool)
    lam = 1e-4
    # scale: 1 rad of orientation error ~ 100 mm, so both parts weigh alike
    S = np.array([1.0, 1.0, 1.0, 100.0, 100.0, 100.0])
    for _ in range(iters):
        idx = np.flatnonzero(active)
        if idx.size == 0:
            break
        J, Rc, pc = _tool_jacobian(q[idx], model)
        dp = T[idx, :3, 3] - pc
        Rerr = T[idx, :3, :3] @ Rc.transpose(0, 2, 1)
        dr = rotvec_from_matrix(Rerr)
        pe = np.linalg.norm(dp, axis=1)
        re = np.degrees(np.linalg.norm(dr, axis=1))
        pos_err[idx] = pe
        rot_err[idx] = re
        J_final[idx] = J
        stale[idx] = False
        done = (pe < tol_mm) & (re < tol_deg)
        active[idx[done]] = False
        idx_go = idx[~done]
        if idx_go.size == 0:
            break
        Jg = J[~done]
        Js = Jg * S[None, :, None]
        e = np.concatenate([dp[~done], dr[~done]], axis=1) * S
        JT = Js.transpose(0, 2, 1)
        JTJ = JT @ Js  # once: it is most of an iteration's arithmetic on the small batches of a walk
        H = JTJ + lam * np.eye(6) * np.maximum(1.0, np.trace(JTJ, axis1=1, axis2=2) * 1e-8)[:, None, None]
        dq = np.linalg.solve(H, (JT @ e[..., None]))[..., 0]
        dq_deg = np.degrees(dq)
        m = np.max(np.abs(dq_deg), axis=1, keepdims=True)
        dq_deg = dq_deg * np.minimum(1.0, max_step_deg / np.maximum(m, 1e-12))
        q[idx_go] += dq_deg
        stale[idx_go] = True
    # final residuals and conditioning of the rows that moved after their last evaluation
    redo = np.flatnonzero(stale)
    if redo.size:
        J, Rc, pc = _tool_jacobian(q[redo], model)
        pos_err[redo] = np.linalg.norm(T[redo, :3, 3] - pc, axis=1)
        rot_err[redo] = np.degrees(np.linalg.norm(rotvec_from_matrix(T[redo, :3, :3] @ Rc.transpose(0, 2, 1)),
                                                  axis=1))
        J_final[redo] = J
    Jm = J_final
    Jm[:, :3] /= 1000.0
    sigma = np.asarray(np.linalg.svd(Jm, compute_uv=False)[:, -1], dtype=np.float64)
    ok = (pos_err < max(tol_mm, 1e-3) * 10) & (rot_err < max(tol_deg, 1e-3) * 10)
    if single:
        return IKResult(q[0], ok[:1], pos_err[:1], rot_err[:1], sigma[:1])
    return IKResult(q, ok, pos_err, rot_err, sigma)


def _ik_walk(T: Array, q_start_deg: Array, model: RobotModel, block: int) -> IKResult:
    """Sequential warm-started walk: each block is seeded from the previous block's end, extrapolated."""
    n = T.shape[0]
    q_out = np.empty((n, 6))
    ok = np.empty(n, dtype=bool)
    pe = np.empty(n)
    re = np.empty(n)
    sg = np.empty(n)
    prev = np.asarray(q_start_deg, dtype=float)
    vel = np.zeros(6)
    i = 0
    while i < n:
        j = min(n, i + block)
        k = np.arange(1, j - i + 1)[:, None]
        seeds = prev[None] + vel[None] * k
        r = ik(T[i:j], seeds, model)
        q_out[i:j], ok[i:j], pe[i:j], re[i:j], sg[i:j] = r.q_deg, r.ok, r.pos_err_mm, r.rot_err_deg, r.manipulability
        new_prev = r.q_deg[-1]
        vel = (new_prev - prev) / (j - i)
        prev = new_prev
        i = j
    return IKResult(q_out, ok, pe, re, sg)


def ik_path(T_path: Array, q_start_deg: Array, model: RobotModel = DEFAULT_MODEL, *, block: int = 12,
            stride: int = 4) -> IKResult:
    """IK along a dense path (N, 4, 4) from a known start configuration, staying on its branch.

    Two passes, so the cost is a few batched calls instead of one per block of points:
    1. every ``stride``-th point is walked sequentially in blocks (:func:`_ik_walk`): every point of a block is
       seeded with the last solution of the previous block, extrapolated linearly. With path steps of <= 1 mm /
       1 deg the seeds are within a few degrees, where Newton converges on the same branch;
    2. all the points in between are solved in ONE batched call, seeded by linear interpolation between the
       coarse solutions around them (already within a fraction of a degree).
    Any stretch where pass 2 did not converge, or where the joints jump between neighbours, is redone by the
    sequential walk, so the result never depends on the shortcut.
    """
    T = np.asarray(T_path, dtype=float)
    n = T.shape[0]
    q0 = np.asarray(q_start_deg, dtype=float)
    if n <= 3 * stride or stride <= 1:
        return _ik_walk(T, q0, model, block)
    coarse = np.arange(stride - 1, n, stride)
    if coarse[-1] != n - 1:
        coarse = np.append(coarse, n - 1)
    rc = _ik_walk(T[coarse], q0, model, max(1, block // 2))
    # seeds for every point: interpolate between the start and the coarse solutions
    knots_i = np.concatenate([[-1], coarse])
    knots_q = np.vstack([q0[None], rc.q_deg])
    idx = np.arange(n)
    seeds = np.empty((n, 6))
    for jn in range(6):
        seeds[:, jn] = np.interp(idx, knots_i, knots_q[:, jn])
    is_fine = np.ones(n, dtype=bool)  # np.setdiff1d / np.isin would import numpy.ma (pipeline.robust)
    is_fine[coarse] = False
    fine = idx[is_fine]
    q_out = np.empty((n, 6))
    ok = np.empty(n, dtype=bool)
    pe = np.empty(n)
    re = np.empty(n)
    sg = np.empty(n)
    q_out[coarse], ok[coarse], pe[coarse], re[coarse], sg[coarse] = (
        rc.q_deg, rc.ok, rc.pos_err_mm, rc.rot_err_deg, rc.manipulability)
    rf = ik(T[fine], seeds[fine], model)
    q_out[fine], ok[fine], pe[fine], re[fine], sg[fine] = (
        rf.q_deg, rf.ok, rf.pos_err_mm, rf.rot_err_deg, rf.manipulability)
    # a branch jump shows as a joint step far above what neighbouring seeds allowed
    full = np.vstack([q0[None], q_out])
    step = np.abs(np.diff(full, axis=0)).max(axis=1)
    seed_step = np.abs(np.diff(np.vstack([q0[None], seeds]), axis=0)).max(axis=1)
    bad = (~ok & is_fine) | (step > 2.0 * seed_step + 2.0)
    if np.any(bad):
        first = int(np.flatnonzero(bad)[0])
        start = max(0, first - stride)
        q_prev = q0 if start == 0 else q_out[start - 1]
        rw = _ik_walk(T[start:], q_prev, model, block)
        q_out[start:], ok[start:], pe[start:], re[start:], sg[start:] = (
            rw.q_deg, rw.ok, rw.pos_err_mm, rw.rot_err_deg, rw.manipulability)
    return IKResult(q_out, ok, pe, re, sg)


# ---------------------------------------------------------------------------------------------------- confdata
def confdata(q_deg: Array, model: RobotModel = DEFAULT_MODEL) -> NDArray[np.int64]:
    """ABB confdata [cf1, cf4, cf6, cfx] for joints (N, 6) or (6,) deg.

    cf1, cf4, cf6 are the quadrant numbers floor(q/90) of axes 1, 4 and 6 (RAPID manual, confdata). cfx packs
    the arm configuration as on ABB 6-axis arms: bit 0 set when axis 5 is negative (wrist flipped), bit 1 when
    the elbow is "down" (axis 3 beyond the straight-arm angle), bit 2 when the wrist centre lies behind axis 1.
    """
    q = np.atleast_2d(np.asarray(q_deg, dtype=float))
    cf1 = np.floor(q[:, 0] / 90.0)
    cf4 = np.floor(q[:, 3] / 90.0)
    cf6 = np.floor(q[:, 5] / 90.0)
    F = _dh_frames(q, model)
    wc = F[:, 3, :3, 3]  # origin of frame 4 (wrist centre region)
    heading = np.radians(q[:, 0])
    forward = wc[:, 0] * np.cos(heading) + wc[:, 1] * np.sin(heading)
    # straight-arm angle of joint 3 in this DH model: upper arm (a3, d4) vs. lower arm
    elbow_straight = -np.degrees(np.arctan2(model.d_mm[3], model.a_mm[2])) + 90.0
    bit0 = (q[:, 4] < 0).astype(int)
    bit1 = (q[:, 2] < elbow_straight - 180.0).astype(int)
    bit2 = (forward < 0).astype(int)
    cfx = bit0 + 2 * bit1 + 4 * bit2
    out = np.stack([cf1, cf4, cf6, cfx], axis=1).astype(np.int64)
    return out[0] if np.asarray(q_deg).ndim == 1 else out
