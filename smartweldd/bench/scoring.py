"""Score a move list against the ground truth of a demonstration (issue 2 item 9, "Correct"). Pure.

Every criterion is its own boolean, with the number behind it, for every workpiece of the pattern:

- ``path``: the commanded weld path - what the controller draws from the approach MoveL's target: MoveL
  straight, MoveC on the circle through start/via/end, MoveJ as the (short) chord - sampled every 0.25 mm,
  stays within 1.0 mm (in the table plane) of the true seam;
- ``coverage``: every point of the true seam lies within 1.0 mm of that path;
- ``height``: every weld target and via is within 1.0 mm of the seam height;
- ``lines``: each straight segment (a chain of collinear true lines) gets exactly one MoveL, or two on a
  closed seam when the weld start, or the demonstration's start, lies inside it;
- ``arcs``: each arc (a chain of co-circular true arcs) gets between 1 and ceil(sweep / 90 deg) + 1 MoveC,
  and no MoveL; no MoveC lies on a line;
- ``corners``: a weld MoveJ within 1.5 mm of every junction turning >= 30 deg (except where the weld starts or
  ends), and every weld MoveJ within 1.5 mm of a junction turning >= 8 deg (kinks may have one, smooth
  junctions and plain stretches may not);
- ``vertical``: the torch axis is within 2 deg of base -z at every weld target, via and the approach MoveL;
- ``heading``: the tool x heading at every target is within 15 deg of the demonstrated one
  (``travel + side * 90 deg + phi``); on a copy, within 15 deg of one constant turn of it (so a copy welded
  backwards with the torch kept relative to travel, a 180 deg turn, passes);
- ``speed``: within 10 % of ``v_nominal``;
- ``feasible``: the whole program stays within the joint limits (the caller's feasibility check).

Moves shorter than 1 mm are ignored when counting MoveL/MoveC per segment (they draw nothing).
The module also holds the noise floor (:func:`noise_floor_case`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares
from scipy.spatial import cKDTree

from smartweldd.kinematics import RobotModel, fk, matrix_from_quat
from smartweldd.movelist import Move, MoveList
from smartweldd.pipeline.interpolate import move_poses, pose_from_robtarget
from smartweldd.sim.demo import transform_truth_prims
from smartweldd.sim.seams import Prim, junction_turns_deg, prim_end, prim_points, prim_start, prim_tangent

Array = NDArray[np.float64]

CRITERIA = ("path", "coverage", "height", "lines", "arcs", "corners", "vertical", "heading", "speed",
            "feasible")
PATH_TOL_MM = 1.0
HEIGHT_TOL_MM = 1.0
CORNER_TOL_MM = 1.5
SHARP_DEG = 30.0
KINK_MIN_DEG = 8.0
TILT_TOL_DEG = 2.0
HEADING_TOL_DEG = 15.0
SPEED_TOL = 0.10
STEP_MM = 0.25
MIN_MOVE_MM = 1.0


# ------------------------------------------------------------------------------------------ geometry
def dist_to_prim(P: Array, p: Prim) -> tuple[Array, Array]:
    """Distance (N,) of points (N, 2) to a primitive (segment / arc with its end points) and the fraction
    (N,) of the nearest point along it."""
    P = np.asarray(P, dtype=float)
    if p["type"] == "line":
        a, b = np.asarray(p["p0"]), np.asarray(p["p1"])
        d = b - a
        L2 = max(float(d @ d), 1e-12)
        u = np.clip((P - a) @ d / L2, 0.0, 1.0)
        return np.linalg.norm(P - (a + u[:, None] * d), axis=1), u
    c = np.asarray(p["center"])
    v = P - c
    ang = np.arctan2(v[:, 1], v[:, 0])
    sw = abs(p["sweep"])
    rel = np.mod((ang - p["a0"]) * math.copysign(1.0, p["sweep"]), 2 * np.pi)
    inside = rel <= sw
    dr = np.abs(np.linalg.norm(v, axis=1) - p["radius"])
    d0 = np.linalg.norm(P - prim_start(p), axis=1)
    d1 = np.linalg.norm(P - prim_end(p), axis=1)
    dist = np.where(inside, dr, np.minimum(d0, d1))
    u = np.where(inside, rel / max(sw, 1e-12), np.where(d0 <= d1, 0.0, 1.0))
    return dist, u


def dist_matrix(P: Array, prims: list[Prim]) -> tuple[Array, Array]:
    """(n_prims, N) distances and fractions."""
    out = [dist_to_prim(P, p) for p in prims]
    return np.stack([o[0] for o in out]), np.stack([o[1] for o in out])


def sample_truth(prims: list[Prim], step: float = STEP_MM) -> Array:
    pts = []
    for p in prims:
        L = abs(p["radius"] * p["sweep"]) if p["type"] == "arc" else math.dist(p["p0"], p["p1"])
        k = max(2, math.ceil(L / step) + 1)
        pts.append(prim_points(p, np.linspace(0, 1, k)))
    return np.concatenate(pts)


def chains(prims: list[Prim], closed: bool) -> list[int]:
    """Chain id per primitive: consecutive collinear lines / co-circular arcs form one segment."""
    n = len(prims)
    turns = junction_turns_deg(prims, closed)

    def same(i: int, j: int) -> bool:
        a, b = prims[i], prims[j]
        if a["type"] != b["type"]:
            return False
        k = i if j == (i + 1) % n else j
        if abs(turns[k]) > 1.0:
            return False
        if a["type"] == "line":
            return True
        return math.dist(a["center"], b["center"]) < 0.05 and abs(a["radius"] - b["radius"]) < 0.05

    ids = [0] * n
    for i in range(1, n):
        ids[i] = ids[i - 1] if same(i - 1, i) else ids[i - 1] + 1
    if closed and n > 1 and ids[-1] != ids[0] and same(n - 1, 0):
        last = ids[-1]
        ids = [0 if x == last else x for x in ids]
    return ids


def _outer_ends(members: list[Prim]) -> list[Array]:
    """End points of a chain of primitives that are not shared between two of its members."""
    pts = [prim_start(p) for p in members] + [prim_end(p) for p in members]
    out = []
    for i, a in enumerate(pts):
        if not any(j != i and float(np.linalg.norm(a - b)) < 1e-6 for j, b in enumerate(pts)):
            out.append(a)
    return out


def wrap180(a: Array | float) -> Any:
    return (np.asarray(a) + 180.0) % 360.0 - 180.0


def circular_span_deg(a: Array) -> float:
    """Width (deg) of the smallest arc holding all angles a."""
    if len(a) <= 1:
        return 0.0
    s = np.sort(np.mod(a, 360.0))
    gaps = np.diff(np.concatenate([s, [s[0] + 360.0]]))
    return float(360.0 - gaps.max())


# ------------------------------------------------------------------------------------------ results
@dataclass
class WorkpieceScore:
    workpiece: int
    ok: dict[str, bool]
    max_dev_mm: float = math.inf
    max_gap_mm: float = math.inf
    max_dz_mm: float = math.inf
    max_tilt_deg: float = math.inf
    heading_err_deg: float = math.inf
    reasons: list[str] = field(default_factory=list)
    deviations_mm: Array = field(default_factory=lambda: np.zeros(0))


@dataclass
class CaseScore:
    correct: bool
    ok: dict[str, bool]
    max_dev_mm: float
    max_gap_mm: float
    max_dz_mm: float
    max_tilt_deg: float
    heading_err_deg: float
    speed_err_rel: float
    reasons: list[str]
    workpieces: list[WorkpieceScore]
    deviations_mm: Array

    def failed(self) -> list[str]:
        return [c for c in CRITERIA if not self.ok[c]]


def _tool_z(q_wxyz: Any) -> Array:
    return np.asarray(matrix_from_quat(np.asarray(q_wxyz, dtype=float))[:, 2])


def _heading_deg(q_wxyz: Any) -> float:
    R = matrix_from_quat(np.asarray(q_wxyz, dtype=float))
    return math.degrees(math.atan2(R[1, 0], R[0, 0]))


def _move_path(start_T: Array, m: Move) -> Array:
    """Positions (K, 3) along a move, start excluded."""
    if m.kind == "MoveJ":
        a, b = start_T[:3, 3], np.asarray(m.target.pos_mm, dtype=float)
        k = max(1, math.ceil(np.linalg.norm(b - a) / STEP_MM))
        s = np.arange(1, k + 1) / k
        return a[None] + s[:, None] * (b - a)[None]
    try:
        return move_poses(start_T, m, step_mm=STEP_MM, step_deg=180.0)[:, :3, 3]
    except ValueError:  # degenerate MoveC: the controller would refuse it; draw the chord so the path fails
        a, b = start_T[:3, 3], np.asarray(m.target.pos_mm, dtype=float)
        return np.stack([a, b])


@dataclass
class _Drawn:
    """What one workpiece's weld moves draw: the start (approach target), per weld move its sampled path,
    the true primitive it mostly lies on and its length."""

    start: Any
    weld: list[Move]
    paths: list[Array]
    prim_of: list[int]
    length: list[float]

    @property
    def all_points(self) -> Array:
        return np.concatenate([np.asarray(self.start.pos_mm)[None], *self.paths])


def _drawn(appr: list[Move], weld: list[Move], prims: list[Prim]) -> _Drawn:
    start = appr[-1].target
    T = pose_from_robtarget(start)
    paths: list[Array] = []
    for m in weld:
        paths.append(_move_path(T, m))
        T = pose_from_robtarget(m.target)
    # which true primitive each move lies on (majority of its samples), and how long it is
    prim_of: list[int] = []
    length: list[float] = []
    prev = np.asarray(start.pos_mm, dtype=float)
    for m, p in zip(weld, paths, strict=True):
        Dm, _ = dist_matrix(p[:, :2], prims)
        prim_of.append(int(np.bincount(Dm.argmin(0), minlength=len(prims)).argmax()))
        length.append(float(np.sum(np.linalg.norm(np.diff(np.vstack([prev[None], p]), axis=0), axis=1))))
        prev = np.asarray(m.target.pos_mm, dtype=float)
    return _Drawn(start, weld, paths, prim_of, length)


def _check_geometry(ws: WorkpieceScore, dr: _Drawn, prims: list[Prim], z: float) -> None:
    """path and coverage (table plane), height."""
    allp = dr.all_points
    D, _U = dist_matrix(allp[:, :2], prims)
    dev = D.min(0)
    ws.max_dev_mm = float(dev.max())
    ws.deviations_mm = dev[:: max(1, len(dev) // 800)]
    ws.ok["path"] = ws.max_dev_mm <= PATH_TOL_MM
    gaps = cKDTree(allp[:, :2]).query(sample_truth(prims))[0]
    ws.max_gap_mm = float(gaps.max())
    ws.ok["coverage"] = ws.max_gap_mm <= PATH_TOL_MM
    zs = [m.target.pos_mm[2] for m in dr.weld] + [m.via.pos_mm[2] for m in dr.weld if m.via is not None]
    zs.append(dr.start.pos_mm[2])
    ws.max_dz_mm = float(np.max(np.abs(np.asarray(zs) - z)))
    ws.ok["height"] = ws.max_dz_mm <= HEIGHT_TOL_MM


def _line_allowance(members: list[int], prims: list[Prim], closed: bool, points: tuple[Array, Array]) -> int:
    """MoveL allowed on a straight chain: 2 on a closed seam when the weld start or the demonstration's start
    lies inside it (that side may stay in two pieces), else 1."""
    if not closed:
        return 1
    ends = _outer_ends([prims[i] for i in members])
    for q in points:
        dq, _ = dist_matrix(q[None], [prims[i] for i in members])
        inside = all(float(np.linalg.norm(q - e)) > CORNER_TOL_MM for e in ends)
        if dq.min() <= PATH_TOL_MM and inside:
            return 2
    return 1


def _check_counts(ws: WorkpieceScore, dr: _Drawn, prims: list[Prim], closed: bool, origin_k: Array) -> None:
    """lines: one MoveL per straight chain; arcs: 1..ceil(sweep / 90) + 1 MoveC, no MoveL on them."""
    ch = chains(prims, closed)
    n_ch = max(ch) + 1
    n_l, n_c = [0] * n_ch, [0] * n_ch
    for m, pi, L in zip(dr.weld, dr.prim_of, dr.length, strict=True):
        if L < MIN_MOVE_MM:
            continue
        if m.kind == "MoveL":
            n_l[ch[pi]] += 1
        elif m.kind == "MoveC":
            n_c[ch[pi]] += 1
    sp = np.asarray(dr.start.pos_mm[:2])
    lines_ok, arcs_ok = True, True
    for cid in range(n_ch):
        members = [i for i in range(len(prims)) if ch[i] == cid]
        if prims[members[0]]["type"] == "line":
            allowed = _line_allowance(members, prims, closed, (sp, origin_k))
            if not (1 <= n_l[cid] <= allowed) or n_c[cid]:
                lines_ok = False
                ws.reasons.append(f"wp{ws.workpiece}: line {members} has {n_l[cid]} MoveL (allowed {allowed}), "
                                  f"{n_c[cid]} MoveC")
        else:
            sweep = sum(abs(prims[i]["sweep"]) for i in members)
            allowed = math.ceil(math.degrees(sweep) / 90.0 - 1e-6) + 1
            if not (1 <= n_c[cid] <= allowed) or n_l[cid]:
                arcs_ok = False
                ws.reasons.append(f"wp{ws.workpiece}: arc {members} ({math.degrees(sweep):.0f} deg) has "
                                  f"{n_c[cid]} MoveC (allowed {allowed}), {n_l[cid]} MoveL")
    ws.ok["lines"], ws.ok["arcs"] = lines_ok, arcs_ok


def _check_corners(ws: WorkpieceScore, dr: _Drawn, prims: list[Prim], closed: bool) -> None:
    k = ws.workpiece
    turns = junction_turns_deg(prims, closed)
    jpts = np.array([prim_end(prims[i]) for i in range(len(turns))]) if turns else np.zeros((0, 2))
    sp, ep = np.asarray(dr.start.pos_mm[:2]), np.asarray(dr.weld[-1].target.pos_mm[:2])
    mj = np.array([m.target.pos_mm[:2] for m in dr.weld if m.kind == "MoveJ"]).reshape(-1, 2)
    corners_ok = True
    for jp, a in zip(jpts, turns, strict=True):
        if abs(a) < SHARP_DEG:
            continue
        if min(np.linalg.norm(jp - sp), np.linalg.norm(jp - ep)) <= CORNER_TOL_MM:
            continue  # the weld starts or ends here: no MoveJ needed
        if mj.size == 0 or np.min(np.linalg.norm(mj - jp, axis=1)) > CORNER_TOL_MM:
            corners_ok = False
            ws.reasons.append(f"wp{k}: no MoveJ at the {a:.0f} deg corner ({jp[0]:.1f}, {jp[1]:.1f})")
    allowed_pts = jpts[np.abs(np.asarray(turns)) >= KINK_MIN_DEG] if turns else np.zeros((0, 2))
    for q in mj:
        if allowed_pts.size == 0 or np.min(np.linalg.norm(allowed_pts - q, axis=1)) > CORNER_TOL_MM:
            corners_ok = False
            ws.reasons.append(f"wp{k}: MoveJ at ({q[0]:.1f}, {q[1]:.1f}) is not at a corner or kink")
    ws.ok["corners"] = corners_ok


def _check_orientation(ws: WorkpieceScore, dr: _Drawn, prims: list[Prim], truth: dict[str, Any]) -> None:
    """vertical torch; heading = travel + side * 90 + phi at the nearest point of the move's primitive."""
    start, weld, prim_of, length = dr.start, dr.weld, dr.prim_of, dr.length
    quats = [start.quat_wxyz] + [m.target.quat_wxyz for m in weld] + [m.via.quat_wxyz for m in weld if m.via]
    tilt = [math.degrees(math.acos(max(-1.0, min(1.0, -float(_tool_z(q)[2]))))) for q in quats]
    ws.max_tilt_deg = float(max(tilt))
    ws.ok["vertical"] = ws.max_tilt_deg <= TILT_TOL_DEG
    side, phi = float(truth["side"]), float(truth["phi_deg"])

    def true_heading(pt: Any, pi: int) -> float:
        _, u = dist_to_prim(np.asarray(pt[:2], dtype=float)[None], prims[pi])
        tg = float(prim_tangent(prims[pi], u)[0])
        return math.degrees(tg) + side * 90.0 + phi

    # a MoveJ carries the heading of the segment after it (the last one, of the segment before it); moves that
    # draw nothing (< 1 mm) sit at a junction where either side's heading is ambiguous, so they are skipped
    real = [j for j in range(len(weld)) if weld[j].kind != "MoveJ" and length[j] >= MIN_MOVE_MM]
    diffs = []
    for i, m in enumerate(weld):
        pi = prim_of[i]
        if m.kind == "MoveJ":
            nxt = [j for j in real if j > i]
            prv = [j for j in real if j < i]
            pi = prim_of[nxt[0]] if nxt else (prim_of[prv[-1]] if prv else pi)
        elif length[i] < MIN_MOVE_MM:
            continue
        diffs.append(_heading_deg(m.target.quat_wxyz) - true_heading(m.target.pos_mm, pi))
        if m.via is not None:
            diffs.append(_heading_deg(m.via.quat_wxyz) - true_heading(m.via.pos_mm, pi))
    first = prim_of[real[0]] if real else prim_of[0]
    diffs.append(_heading_deg(start.quat_wxyz) - true_heading(start.pos_mm, first))
    d = wrap180(np.asarray(diffs))
    # on a copy, one constant turn of the demonstrated heading is allowed
    ws.heading_err_deg = float(np.max(np.abs(d))) if ws.workpiece == 1 else circular_span_deg(d) / 2.0
    ws.ok["heading"] = ws.heading_err_deg <= HEADING_TOL_DEG


def _summary_reasons(ws: WorkpieceScore) -> None:
    k, ok = ws.workpiece, ws.ok
    if not ok["heading"]:
        ws.reasons.append(f"wp{k}: heading off by {ws.heading_err_deg:.1f} deg")
    if not ok["path"]:
        ws.reasons.append(f"wp{k}: path deviates {ws.max_dev_mm:.2f} mm")
    if not ok["coverage"]:
        ws.reasons.append(f"wp{k}: seam not covered, gap {ws.max_gap_mm:.2f} mm")
    if not ok["height"]:
        ws.reasons.append(f"wp{k}: height off by {ws.max_dz_mm:.2f} mm")
    if not ok["vertical"]:
        ws.reasons.append(f"wp{k}: torch tilted {ws.max_tilt_deg:.1f} deg")


def score_workpiece(moves: list[Move], truth: dict[str, Any], k: int) -> WorkpieceScore:
    """Score the moves of workpiece k (1-based) against the truth placed by pattern entry k - 1."""
    pose = truth["pattern"][k - 1]
    prims = transform_truth_prims(truth["prims"], np.asarray(truth["origin"]), pose)
    closed = bool(truth["closed"])
    ws = WorkpieceScore(k, {c: False for c in CRITERIA if c not in ("speed", "feasible")})
    appr = [m for m in moves if m.role == "approach" and m.kind == "MoveL"]
    weld = [m for m in moves if m.role == "weld"]
    if not appr or not weld:
        ws.reasons.append(f"wp{k}: no approach MoveL or no weld moves")
        return ws
    dr = _drawn(appr, weld, prims)
    _check_geometry(ws, dr, prims, float(truth["z"]))
    # the demonstration's own start on this workpiece: a closed seam demonstrated from inside a side may keep
    # that side in two pieces even where the weld starts elsewhere
    _check_counts(ws, dr, prims, closed, prim_start(prims[0]))
    _check_corners(ws, dr, prims, closed)
    _check_orientation(ws, dr, prims, truth)
    _summary_reasons(ws)
    return ws


def score(movelist: MoveList, truth: dict[str, Any], feasibility_ok: bool, cfg: Any = None) -> CaseScore:
    """All criteria of issue 2's "Correct" for one case, over every workpiece of ``truth["pattern"]``."""
    wps = []
    for k in range(1, len(truth["pattern"]) + 1):
        wps.append(score_workpiece([m for m in movelist.moves if m.workpiece == k], truth, k))
    ok = {c: all(w.ok[c] for w in wps) for c in CRITERIA if c not in ("speed", "feasible")}
    v = float(truth["v_nominal"])
    speed_err = abs(float(movelist.speed_mm_s) - v) / v
    ok["speed"] = speed_err <= SPEED_TOL
    ok["feasible"] = bool(feasibility_ok)
    reasons = [r for w in wps for r in w.reasons]
    if not ok["speed"]:
        reasons.append(f"speed {movelist.speed_mm_s:.2f} vs {v:.2f} mm/s ({100 * speed_err:.0f} %)")
    if not ok["feasible"]:
        reasons.append("program leaves the joint range or is unreachable")
    return CaseScore(correct=all(ok.values()), ok={c: ok[c] for c in CRITERIA},
                     max_dev_mm=max(w.max_dev_mm for w in wps), max_gap_mm=max(w.max_gap_mm for w in wps),
                     max_dz_mm=max(w.max_dz_mm for w in wps), max_tilt_deg=max(w.max_tilt_deg for w in wps),
                     heading_err_deg=max(w.heading_err_deg for w in wps), speed_err_rel=speed_err,
                     reasons=reasons, workpieces=wps,
                     deviations_mm=np.concatenate([w.deviations_mm for w in wps]))


def failed_score(truth: dict[str, Any], reason: str) -> CaseScore:
    """The score of a case for which no program came out (bad input, infeasible, crash)."""
    ok = {c: False for c in CRITERIA}
    return CaseScore(False, ok, math.inf, math.inf, math.inf, math.inf, math.inf, math.inf, [reason], [],
                     np.zeros(0))


# ------------------------------------------------------------------------------------------ noise floor
def _fit_line(P: Array) -> tuple[Array, Array]:
    c = P.mean(0)
    _, _, vt = np.linalg.svd(P - c, full_matrices=False)
    return c, vt[0]


def _fit_circle(P: Array) -> tuple[Array, float]:
    x, y = P[:, 0], P[:, 1]
    A = np.column_stack([x, y, np.ones_like(x)])
    a, b, c = np.linalg.lstsq(A, x * x + y * y, rcond=None)[0]
    c0 = np.array([a / 2, b / 2])
    r0 = math.sqrt(max(c + c0 @ c0, 1e-9))

    def res(p: Array) -> Array:
        return np.asarray(np.hypot(x - p[0], y - p[1]) - p[2])

    sol = least_squares(res, np.array([c0[0], c0[1], r0]), method="lm")
    return sol.x[:2], float(sol.x[2])


def noise_floor_case(q_deg: Array, t_s: Array, truth: dict[str, Any],
                     model: RobotModel | None = None) -> tuple[bool, float]:
    """Fit each TRUE primitive on its own (least-squares line / geometric circle) to the moving samples
    nearest to it; (all within 1.0 mm of the truth, worst deviation mm). Workpiece 1 only (the demonstration).
    """
    T = fk(np.asarray(q_deg, dtype=float)) if model is None else fk(np.asarray(q_deg, dtype=float), model)
    P = T[:, :3, 3]
    dt = float(np.median(np.diff(t_s)))
    w = max(1, round(0.3 / dt))
    ker = np.ones(w) / w
    Ps = np.stack([np.convolve(P[:, i], ker, mode="same") for i in range(2)], axis=1)
    v = np.linalg.norm(np.gradient(Ps, t_s, axis=0), axis=1)
    moving = v > 1.0
    moving[: w] &= False
    moving[-w:] &= False
    prims = truth["prims"]
    xy = P[moving, :2]
    D, _ = dist_matrix(xy, prims)
    owner = D.argmin(0)
    worst = 0.0
    for i, p in enumerate(prims):
        pts = xy[owner == i]
        if len(pts) < 5:
            return False, math.inf
        if p["type"] == "line":
            c, u = _fit_line(pts)
            nrm = np.array([-u[1], u[0]])
            e = max(abs(float((np.asarray(p["p0"]) - c) @ nrm)), abs(float((np.asarray(p["p1"]) - c) @ nrm)))
        else:
            c, r = _fit_circle(pts)
            tp = prim_points(p, np.linspace(0, 1, 50))
            e = float(np.max(np.abs(np.linalg.norm(tp - c, axis=1) - r)))
        worst = max(worst, e)
    dz = abs(float(np.mean(P[moving, 2])) - float(truth["z"]))
    worst = max(worst, dz)
    return worst <= PATH_TOL_MM, worst
