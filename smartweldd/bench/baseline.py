"""A faithful implementation of the thesis's own algorithm (Ch. 3.2 and 4), the benchmark's baseline. Pure.

It is deliberately NOT improved; its known weaknesses are reproduced as the thesis describes the method:

- 3.2.1: the TCP is filtered with a centred moving average (M samples, odd) and gamma_i is the direction of
  the forward difference p_{i+1} - p_i (atan of the slope; arctan2 so it spans (-pi, pi], as the text's
  "discontinuous in -pi" implies), backward difference for the last sample. Where gamma reaches the
  discontinuity it is adjusted by -2 pi - only in that one direction, as the text says, so a crossing the
  other way still jumps (thesis experiment 1 lost MoveLs "in the proximity of the discontinuity value -pi").
- 3.2.2 Algorithm 3.1: MoveL while |gamma_i - n| and |gamma_{i+1} - n| stay below eps_out and the run is
  longer than min_moveLength; "not MoveL" until gamma stays within eps_in of its reference for min_moveLength.
- 3.2.3 Algorithm 3.2: inside "not MoveL", consecutive filtered points closer than neighb_radius in x and y
  are MoveJ (its target is the last such index); the rest are MoveC; MoveC shorter than eps_movec merge into
  the adjacent MoveJ.
- 3.2.4 Algorithm 3.3: a MoveC segment splits where the sign of diff(gamma) (its concavity) changes and
  keeps the new sign for min_concavitychange indexes.
- 3.2.5: Kasa's algebraic circle fit (eq. 3.10-3.17), the half-angle parameters s, t (3.18-3.19), the midpoint
  (3.20-3.21), ccw when s < t (3.22), and the eps_wrongarc test that picks the complementary arc.
- 3.2.6: MoveL/MoveJ keep the demonstrated orientation (raw samples), turned by the rotation that aligns the
  tool z with base -z, q_fin = q q_dem (3.28). MoveC points get the torch vertical with tool x towards the
  circle centre, or turned by 180 deg, by the concavity and direction rule: direction ccw when J6 at the start
  of the recording is greater than at its end; cw: concavity -1 -> towards the centre, +1 -> turned;
  ccw: the opposite.
- 3.2.7: the speed is the mean TCP speed over ALL samples (dwell included); z is the z of the first recorded
  point; a MoveL/MoveJ followed by a MoveC is replaced by the arc's start point; approach = MoveJ above the
  first filtered point + MoveL down; depart = MoveL up from the last point.
- 3.1: home with J6 = -180 deg for cw, +180 deg for ccw demonstrations.
- 4.1-4.2: every robtarget (via included) is placed by H_W1^R H_Wk^W1; even-numbered workpieces are welded
  backwards (4.7-4.9: reversed order, each move aimed at the previous move's target).

The thesis gives no numbers for eps_out, eps_in, min_moveLength, neighb_radius, eps_movec,
min_concavitychange, eps_wrongarc or M. The values below are ours, in seconds / mm/s so that the same
parameters mean the same at 50, 100 and 250 Hz (the thesis counted samples at one fixed rate); they are the
only adaptation. They are the best of a 16-point grid (eps_out 0.2/0.35 rad, min_moveLength 0.5/1 s, M
0.3/0.6 s, neighb 1/2.5 mm/s) on 24 benchmark cases, by the number of failed geometry criteria, so the
baseline gets its best shot. Confdata is not in the thesis (the robot picked the nearest configuration);
here every target gets the confdata of the IK solution nearest to the previous one, walking from home.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from smartweldd.kinematics import RobotModel, confdata, fk, ik, quat_from_matrix
from smartweldd.movelist import Move, MoveList, RobTarget
from smartweldd.pipeline.interpolate import pose_from_robtarget
from smartweldd.pipeline.pattern import WorkpiecePose
from smartweldd.pipeline.recording import Recording
from smartweldd.pipeline.seam import tool_matrix_from_heading

Array = NDArray[np.float64]


@dataclass(frozen=True)
class ThesisParams:
    """The thesis's parameters (names as in Ch. 3.2); values ours (see the module docstring)."""

    cma_window_s: float = 0.6          # M, the centred moving average window (2.2.2)
    eps_out_rad: float = 0.2           # leave MoveL when gamma moves this far from its reference
    eps_in_rad: float = 0.12           # re-enter MoveL when gamma stays this close
    min_move_length_s: float = 0.5     # min_moveLength (indexes = this * rate)
    neighb_speed_mm_s: float = 2.5     # neighb_radius = this / rate: points this close per sample are MoveJ
    eps_movec_mm: float = 5.0          # MoveC shorter than this merge into the adjacent MoveJ
    min_concavity_change_s: float = 0.5
    eps_wrongarc_mm: float = 2.0
    approach_offset_mm: float = 50.0


@dataclass(frozen=True)
class _Seg:
    code: int      # 1 MoveL, 2 MoveC, 3 MoveJ
    i0: int        # first index (the previous segment's end)
    i1: int        # last index: the target
    concavity: int = 0


def cma(x: Array, m: int) -> Array:
    """Centred moving average (thesis eq. 2.3) with window m (odd), shrinking at the ends."""
    m = max(1, m | 1)
    h = m // 2
    c = np.cumsum(np.vstack([np.zeros((1, x.shape[1])), x]), axis=0)
    n = len(x)
    i = np.arange(n)
    lo = np.clip(i - h, 0, n)
    hi = np.clip(i + h + 1, 0, n)
    return np.asarray((c[hi] - c[lo]) / (hi - lo)[:, None])


def gamma_angles(p: Array) -> Array:
    """gamma (3.2.1): forward-difference direction, backward for the last point, with the -2 pi adjustment."""
    d = np.empty_like(p[:, :2])
    d[:-1] = p[1:, :2] - p[:-1, :2]
    d[-1] = p[-1, :2] - p[-2, :2]
    g = np.arctan2(d[:, 1], d[:, 0])
    out = g.copy()
    offset = 0.0
    for i in range(1, len(g)):
        # "adjust the current values of gamma by -2 pi whenever they reach this discontinuity": gamma passing
        # -pi (from about -pi to about +pi) continues below -pi; the thesis adjusts in this direction only
        if g[i] - g[i - 1] > math.pi:
            offset -= 2 * math.pi
        out[i] = g[i] + offset
    return out


def movel_detection(g: Array, eps_out: float, eps_in: float, min_len: int) -> list[tuple[int, int]]:
    """Algorithm 3.1: (segment end index, 1 = MoveL / 2 = not MoveL)."""
    segs: list[tuple[int, int]] = []
    n_len = len(g)
    movel = True
    n = g[0]
    nj = 0
    cand = 0
    for i in range(n_len - 1):
        if movel:
            if abs(g[i] - n) < eps_out and abs(g[i + 1] - n) < eps_out:
                continue
            if i - nj > min_len:
                segs.append((i, 1))
                n = g[i]
                nj = i
                cand = i
                movel = False
        else:
            if abs(g[i] - n) < eps_in and abs(g[i + 1] - n) < eps_in:
                if i - cand > min_len:
                    segs.append((cand, 2))
                    nj = cand
                    movel = True
            else:
                n = g[i + 1]
                cand = i + 1
    segs.append((n_len - 1, 1 if movel else 2))
    return segs


def movej_detection(p: Array, i0: int, i1: int, radius: float, eps_movec: float) -> list[_Seg]:
    """Algorithm 3.2 on one "not MoveL" segment (i0, i1]: MoveJ clusters and the MoveC between them."""
    idx = np.arange(i0 + 1, i1 + 1)
    if idx.size == 0:
        return []
    nxt = np.minimum(idx + 1, len(p) - 1)
    close = (np.abs(p[nxt, 0] - p[idx, 0]) < radius) & (np.abs(p[nxt, 1] - p[idx, 1]) < radius)
    out: list[_Seg] = []
    start = i0
    k = 0
    while k < len(idx):
        j = k
        while j + 1 < len(idx) and close[j + 1] == close[k]:
            j += 1
        code = 3 if close[k] else 2
        out.append(_Seg(code, start, int(idx[j])))
        start = int(idx[j])
        k = j + 1
    # MoveC shorter than eps_movec merge with an adjacent MoveJ, if present (the MoveJ keeps its target)
    merged: list[_Seg] = []
    for k, s in enumerate(out):
        if s.code == 2:
            length = float(np.sum(np.linalg.norm(np.diff(p[s.i0:s.i1 + 1, :2], axis=0), axis=1)))
            near_j = (k > 0 and out[k - 1].code == 3) or (k + 1 < len(out) and out[k + 1].code == 3)
            if length < eps_movec and near_j:
                continue
        merged.append(s)
    return merged


def movec_detection(g: Array, s: _Seg, min_cc: int) -> list[_Seg]:
    """Algorithm 3.3: split a MoveC segment where its concavity (sign of diff gamma) changes for good."""
    c = np.sign(np.diff(g[s.i0:s.i1 + 1]))
    if len(c) == 0:
        return [_Seg(2, s.i0, s.i1, 1)]
    head = c[:min_cc]
    fc = -1 if np.sum(head < 0) > np.sum(head > 0) else 1
    out = []
    start = s.i0
    i = min_cc
    while i < len(c) - min_cc:
        if c[i] != fc and np.all(c[i:i + min_cc] == -fc):
            out.append(_Seg(2, start, s.i0 + i, fc))
            start = s.i0 + i
            fc = -fc
            i += min_cc
        else:
            i += 1
    out.append(_Seg(2, start, s.i1, fc))
    return out


def kasa_fit(p: Array) -> tuple[Array, float]:
    """Kasa's algebraic circle fit (thesis eq. 3.10-3.17): centre (2,), radius."""
    x, y = p[:, 0], p[:, 1]
    A = np.column_stack([x, y, np.ones_like(x)])
    a, b, c = np.linalg.lstsq(A, x * x + y * y, rcond=None)[0]
    return np.array([a / 2, b / 2]), float(math.sqrt(max(4 * c + a * a + b * b, 0.0)) / 2)


def arc_points(p: Array, s: _Seg, eps_wrongarc: float) -> tuple[Array, Array, Array, Array]:
    """3.2.5: (start, mid, end) on the Kasa circle and its centre."""
    pts = p[s.i0:s.i1 + 1, :2]
    c, r = kasa_fit(pts)
    a, b = pts[0], pts[-1]
    # half-angle parameters (3.18-3.19): 2 atan(dy / (dx + r))
    sa = 2 * math.atan((a[1] - c[1]) / (a[0] - c[0] + r)) if abs(a[0] - c[0] + r) > 1e-12 else math.pi
    ta = 2 * math.atan((b[1] - c[1]) / (b[0] - c[0] + r)) if abs(b[0] - c[0] + r) > 1e-12 else math.pi
    ccw = sa < ta

    def mid(s_: float, t_: float) -> Array:
        return c + r * np.array([math.cos((s_ + t_) / 2), math.sin((s_ + t_) / 2)])

    m = mid(sa, ta)
    if float(np.min(np.linalg.norm(pts - m, axis=1))) > eps_wrongarc:
        m = mid(sa + 2 * math.pi, ta) if ccw else mid(sa, ta + 2 * math.pi)
    start = c + r * np.array([math.cos(sa), math.sin(sa)])
    end = c + r * np.array([math.cos(ta), math.sin(ta)])
    return start, m, end, c


def _align(R_dem: Array) -> Array:
    """3.2.6: rotate the demonstrated tool frame so its z axis points along base -z (q_fin = q q_dem)."""
    z = R_dem[:, 2]
    target = np.array([0.0, 0.0, -1.0])
    axis = np.cross(z, target)
    s = float(np.linalg.norm(axis))
    ang = math.atan2(s, float(z @ target))
    if s < 1e-12:
        return R_dem
    k = axis / s
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    R = np.eye(3) + math.sin(ang) * K + (1 - math.cos(ang)) * K @ K
    return np.asarray(R @ R_dem)


def _rt(xy: Any, z: float, R: Array) -> RobTarget:
    q = quat_from_matrix(R)
    return RobTarget((float(xy[0]), float(xy[1]), float(z)), tuple(float(x) for x in q))  # type: ignore[arg-type]


def _arc_R(pt: Array, c: Array, concavity: int, ccw_demo: bool) -> Array:
    towards = math.atan2(c[1] - pt[1], c[0] - pt[0])
    flip = (concavity == 1) if not ccw_demo else (concavity == -1)
    return np.asarray(tool_matrix_from_heading(towards + (math.pi if flip else 0.0)))


def segment(rec: Recording, params: ThesisParams, model: RobotModel) -> tuple[list[_Seg], Array, Array]:
    """Algorithms 3.1-3.3: the segments, the filtered TCP, and the raw poses."""
    T = fk(rec.q_deg, model)
    dt = float(np.median(np.diff(rec.t_s)))
    rate = 1.0 / dt
    p = cma(T[:, :3, 3], round(params.cma_window_s * rate))
    g = gamma_angles(p)
    min_len = max(2, round(params.min_move_length_s * rate))
    labels = movel_detection(g, params.eps_out_rad, params.eps_in_rad, min_len)
    segs: list[_Seg] = []
    prev = 0
    for end, code in labels:
        if code == 1:
            segs.append(_Seg(1, prev, end))
        else:
            for s in movej_detection(p, prev, end, params.neighb_speed_mm_s * dt, params.eps_movec_mm):
                if s.code == 2:
                    segs.extend(movec_detection(g, s, max(2, round(params.min_concavity_change_s * rate))))
                else:
                    segs.append(s)
        prev = end
    return [s for s in segs if s.i1 > s.i0], p, T


def demo_program(rec: Recording, params: ThesisParams, model: RobotModel) -> tuple[list[Move], str, Array]:
    """The move list of the demonstrated workpiece (3.2.7): moves, direction, W1 origin."""
    segs, p, T = segment(rec, params, model)
    z0 = float(T[0, 2, 3])
    ccw = bool(rec.q_deg[0, 5] > rec.q_deg[-1, 5])
    moves: list[Move] = []
    off = params.approach_offset_mm
    R0 = _align(T[0, :3, :3])
    moves.append(Move("MoveJ", "approach", 1, _rt(p[0], z0 + off, R0)))
    moves.append(Move("MoveL", "approach", 1, _rt(p[0], z0, R0)))
    for s in segs:
        if s.code == 2:
            if s.i1 - s.i0 < 3:
                continue
            a, m, b, c = arc_points(p, s, params.eps_wrongarc_mm)
            start_rt = _rt(a, z0, _arc_R(a, c, s.concavity, ccw))
            last = moves[-1]
            if last.role == "weld" and last.kind in ("MoveL", "MoveJ"):
                moves[-1] = Move(last.kind, "weld", 1, start_rt)  # the arc's start replaces the target
            moves.append(Move("MoveC", "weld", 1, _rt(b, z0, _arc_R(b, c, s.concavity, ccw)),
                              _rt(m, z0, _arc_R(m, c, s.concavity, ccw))))
        else:
            rt = _rt(p[s.i1], z0, _align(T[s.i1, :3, :3]))
            moves.append(Move("MoveL", "weld", 1, rt) if s.code == 1 else Move("MoveJ", "weld", 1, rt))
    end = moves[-1].target
    moves.append(Move("MoveL", "depart", 1, RobTarget((end.pos_mm[0], end.pos_mm[1], z0 + off),
                                                       end.quat_wxyz)))
    return moves, ("ccw" if ccw else "cw"), T[0, :3, 3]


def _reverse(moves: list[Move]) -> list[Move]:
    """Thesis 4.2 (4.7-4.9): weld backwards; each move aims at the target of the move before it."""
    appr = [m for m in moves if m.role == "approach"]
    weld = [m for m in moves if m.role == "weld"]
    dep = [m for m in moves if m.role == "depart"]
    pts = [appr[-1].target] + [m.target for m in weld]  # A, B, C, ...
    out = []
    for j in range(len(weld) - 1, -1, -1):
        m = weld[j]
        out.append(Move(m.kind, "weld", m.workpiece, pts[j], m.via))
    end = pts[-1]
    off = appr[0].target.pos_mm[2] - appr[-1].target.pos_mm[2]
    up = RobTarget((end.pos_mm[0], end.pos_mm[1], end.pos_mm[2] + off), end.quat_wxyz)
    a = pts[0]
    dep_t = RobTarget((a.pos_mm[0], a.pos_mm[1], a.pos_mm[2] + off), a.quat_wxyz)
    wp = appr[0].workpiece
    return [Move("MoveJ", "approach", wp, up), Move("MoveL", "approach", wp, end),
            *out, Move("MoveL", "depart", dep[0].workpiece if dep else wp, dep_t)]


def _with_conf(moves: list[Move], home: Array, model: RobotModel) -> list[Move]:
    q = home.copy()
    out = []
    for m in moves:
        via = None
        if m.via is not None:
            r = ik(pose_from_robtarget(m.via), q, model)
            q = r.q_deg
            c = confdata(q, model)
            via = RobTarget(m.via.pos_mm, m.via.quat_wxyz, tuple(int(x) for x in c))  # type: ignore[arg-type]
        r = ik(pose_from_robtarget(m.target), q, model)
        q = r.q_deg
        c = confdata(q, model)
        out.append(Move(m.kind, m.role, m.workpiece,
                        RobTarget(m.target.pos_mm, m.target.quat_wxyz, tuple(int(x) for x in c)),  # type: ignore[arg-type]
                        via))
    return out


def thesis_movelist(rec: Recording, pattern: list[dict[str, float]] | None, cfg: Any,
                    params: ThesisParams | None = None) -> MoveList:
    """The thesis's program for a demonstration and a pattern (list of {"x_mm","y_mm","rz_deg"})."""
    params = ThesisParams() if params is None else params
    model = cfg.robot.model()
    moves, direction, origin = demo_program(rec, params, model)
    pattern = pattern or [{"x_mm": 0.0, "y_mm": 0.0, "rz_deg": 0.0}]
    allm: list[Move] = []
    for k, w in enumerate(pattern, start=1):
        pose = WorkpiecePose(float(w.get("x_mm", 0.0)), float(w.get("y_mm", 0.0)),
                             float(w.get("rz_deg", 0.0)))
        mk = [Move(m.kind, m.role, k, m.target, m.via) for m in moves]
        mk = [pose.transform_move(m, origin) for m in mk]
        if k % 2 == 0:
            mk = _reverse(mk)
        allm.extend(mk)
    home = np.asarray(cfg.robot.home_deg, dtype=float).copy()
    home[5] = 180.0 if direction == "ccw" else -180.0
    allm = _with_conf(allm, home, model)
    # 3.2.7: the mean over ALL samples of the end-effector speed (dwell included)
    T = fk(rec.q_deg, model)
    v = np.linalg.norm(np.gradient(T[:, :3, 3], rec.t_s, axis=0), axis=1)
    speed = float(np.mean(v))
    return MoveList(speed, direction, tuple(float(x) for x in home), tuple(allm),  # type: ignore[arg-type]
                    {"generator": "thesis-baseline"})
