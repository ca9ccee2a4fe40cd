"""Seam + pattern -> move list: approach, weld, corners, depart, home and confdata (issue 2 items 3-4). Pure.

Per workpiece k, in pattern order (thesis 3.2.7 and Ch. 4):

- approach: a MoveJ to ``approach_offset_mm`` above the first weld point, then a MoveL down onto it; welding
  starts at the target of that MoveL;
- weld: one MoveL per line (target = its end); each arc as MoveC pieces of at most ``max_arc_sweep_deg`` whose
  via point lies ON THE FITTED CIRCLE at mid-piece, so the controller's circle through start, via and end is
  the fitted one and can never be the wrong arc (the thesis took a recorded sample as its mid point); an arc
  of 180 deg or more is therefore always several MoveC;
- at a sharp corner (``seam.corner_after``), a MoveJ whose target is the corner with the NEXT segment's
  heading (the operator's re-orientation); no MoveJ where the weld starts or ends;
- depart: a MoveL up by the same offset.

The torch is vertical with the seam's unwrapped heading (``tool_matrix_from_heading``), which replaces the
thesis's concavity/direction rule (3.2.6) that caused 50-58 % of its failed executions. Each workpiece is
placed by transforming every robtarget of the demonstrated program, via points included (thesis 4.1), after
the per-workpiece plan (direction, start point, torch turn; smartweldd.pipeline.planning) has been applied to
the seam. The confdata of every robtarget comes from the joints the feasibility simulation reaches there, so
the conf is consistent with the path the controller will interpolate.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from smartweldd.config import Config
from smartweldd.kinematics import RobotModel, confdata, ik, quat_from_matrix
from smartweldd.movelist import Move, MoveList, ReviewEntry, RobTarget
from smartweldd.pipeline.feasibility import SeedFn, Simulation, WalkCache, simulate
from smartweldd.pipeline.interpolate import pose_from_robtarget
from smartweldd.pipeline.pattern import Pattern, WorkpiecePose, reverse_seam, rotate_seam_start, turn_torch
from smartweldd.pipeline.seam import Seam, Segment, tool_matrix_from_heading
from smartweldd.pipeline.torch import tool_matrix

Array = NDArray[np.float64]


@dataclass(frozen=True)
class WorkpiecePlan:
    """How one workpiece is welded: the levers of the J6 planning (smartweldd.pipeline.planning).

    ``start_segment`` indexes the demonstrated seam (closed seams only); ``j6_approach_deg`` is the J6 wanted
    at the approach MoveJ (its conf selects that branch); None centres the estimated J6 winding in the range.
    """

    reversed: bool = False
    start_segment: int = 0
    torch_turn_deg: float = 0.0
    j6_approach_deg: float | None = None


def default_plans(seam: Seam, pattern: Pattern) -> list[WorkpiecePlan]:
    """Thesis 4.2: weld the even-numbered workpieces backwards, so the J6 winding alternates."""
    return [WorkpiecePlan(reversed=(k % 2 == 1)) for k in range(len(pattern.workpieces))]


def home_joints(seam: Seam, cfg: Config) -> tuple[float, ...]:
    """Thesis 3.1: J6 = -180 for clockwise, +180 for counter-clockwise demonstrations; else as configured."""
    home = list(cfg.robot.home_deg)
    if seam.direction == "cw":
        home[5] = -180.0
    elif seam.direction == "ccw":
        home[5] = 180.0
    # a cell configured with a narrower J6 range keeps the sign but stays inside it
    home[5] = min(max(home[5], cfg.robot.joint_min_deg[5]), cfg.robot.joint_max_deg[5])
    return tuple(home)


def seam_variant(seam: Seam, plan: WorkpiecePlan) -> Seam:
    """The demonstrated seam with the plan's start point, direction and torch turn (still in W1 placement)."""
    s = seam
    if plan.start_segment:
        s = rotate_seam_start(s, plan.start_segment)
    if plan.reversed:
        s = reverse_seam(s)
    return turn_torch(s, math.radians(plan.torch_turn_deg))


#: the torch tilt at one target: (seam tangent rad, work rad, push rad), smartweldd.pipeline.torch
Tilt = tuple[float, float, float]


def _rt(p: Sequence[float] | Array, heading: float, tilt: Tilt | None = None) -> RobTarget:
    if tilt is None or (tilt[1] == 0.0 and tilt[2] == 0.0):
        R = tool_matrix_from_heading(heading)  # the thesis's vertical torch, bit for bit
    else:
        R = tool_matrix(heading, *tilt)
    q = quat_from_matrix(R)
    return RobTarget((float(p[0]), float(p[1]), float(p[2])),
                     (float(q[0]), float(q[1]), float(q[2]), float(q[3])))


@dataclass(frozen=True)
class _Built:
    """One workpiece's moves with the unwrapped heading (rad) at every target, for the J6 estimate."""

    moves: list[Move]
    heading_rad: list[float]
    via_heading_rad: dict[int, float]


@dataclass(frozen=True)
class _Step:
    """One move before it becomes a Move: position (mm) and unwrapped heading (rad), via for MoveC."""

    kind: str
    role: str
    pos: Array
    heading: float
    via: tuple[Array, float] | None = None
    extras: dict[str, object] | None = None
    tilt: Tilt | None = None
    via_tilt: Tilt | None = None


def program_steps(seam: Seam, cfg: Config) -> list[_Step]:
    """Approach, weld and depart steps of one seam, in its own placement (no quaternions yet: cheap)."""
    pc = cfg.pipeline
    up = np.array([0.0, 0.0, pc.approach_offset_mm])
    segs = seam.segments
    first = np.asarray(segs[0].start_mm, dtype=float)
    h0 = segs[0].heading_start_rad
    t0 = _tilt(segs[0], 0.0)
    steps = [_Step("MoveJ", "approach", first + up, h0, tilt=t0), _Step("MoveL", "approach", first, h0, tilt=t0)]
    max_sweep = math.radians(pc.max_arc_sweep_deg)
    for i, s in enumerate(segs):
        if s.kind == "line":
            steps.append(_Step("MoveL", "weld", np.asarray(s.end_mm, dtype=float), s.heading_end_rad,
                               extras={"segment": i}, tilt=_tilt(s, 1.0)))
        else:
            assert s.sweep_rad is not None
            n = max(1, math.ceil(abs(s.sweep_rad) / max_sweep - 1e-9))
            f = np.array([(j + 0.5) / n for j in range(n)] + [(j + 1) / n for j in range(n)])
            pts = s.point_at(f)
            hs = s.heading_at(f)
            for j in range(n):
                steps.append(_Step("MoveC", "weld", pts[n + j], float(hs[n + j]), via=(pts[j], float(hs[j])),
                                   extras={"segment": i}, tilt=_tilt(s, float(f[n + j])),
                                   via_tilt=_tilt(s, float(f[j]))))
        if i < len(segs) - 1 and seam.corner_after[i]:
            # the operator's re-orientation: the corner itself, with the next segment's heading
            steps.append(_Step("MoveJ", "weld", np.asarray(s.end_mm, dtype=float),
                               segs[i + 1].heading_start_rad, extras={"corner": True, "segment": i},
                               tilt=_tilt(segs[i + 1], 0.0)))
    last = np.asarray(segs[-1].end_mm, dtype=float)
    steps.append(_Step("MoveL", "depart", last + up, segs[-1].heading_end_rad, tilt=_tilt(segs[-1], 1.0)))
    return steps


def _tilt(s: Segment, f: float) -> Tilt | None:
    """The torch tilt of segment ``s`` at fraction ``f``; None for the vertical torch (no tangent needed)."""
    if not s.tilted:
        return None
    return (float(s.tangent_at(np.array([f]))[0]), s.work_rad, s.push_rad)


def step_points(steps: Sequence[_Step], pose: WorkpiecePose,
                origin_mm: tuple[float, float, float]) -> tuple[Array, Array]:
    """Placed positions (K, 3) and headings (K,) of every target, then every via point (for J6 estimates)."""
    pos = [st.pos for st in steps] + [st.via[0] for st in steps if st.via is not None]
    hs = [st.heading for st in steps] + [st.via[1] for st in steps if st.via is not None]
    return pose.transform_points(np.asarray(pos), origin_mm), np.asarray(hs) + math.radians(pose.rz_deg)


def seam_moves(seam: Seam, cfg: Config, workpiece: int, *, first_only: bool = False) -> _Built:
    """Approach, weld and depart moves of one seam, in its own placement (confdata not yet set).

    ``first_only``: just the approach move, as the whole list would start (the planner's reference IK needs
    no more, and building every robtarget of a long seam three times for it cost more than the IK)."""
    moves: list[Move] = []
    heads: list[float] = []
    vias: dict[int, float] = {}
    steps = program_steps(seam, cfg)
    for st in steps[:1] if first_only else steps:
        v = None
        if st.via is not None:
            v = _rt(st.via[0], st.via[1], st.via_tilt)
            vias[len(moves)] = st.via[1]
        moves.append(Move(st.kind, st.role, workpiece, _rt(st.pos, st.heading, st.tilt), v,  # type: ignore[arg-type]
                          dict(st.extras or {})))
        heads.append(st.heading)
    return _Built(moves, heads, vias)


def place(built: _Built, pose: WorkpiecePose, origin_mm: tuple[float, float, float]) -> _Built:
    """Every robtarget (via points included) onto workpiece ``pose``; headings turn by rz."""
    rz = math.radians(pose.rz_deg)
    return _Built([pose.transform_move(m, origin_mm) for m in built.moves],
                  [h + rz for h in built.heading_rad], {k: h + rz for k, h in built.via_heading_rad.items()})


def _wrap180(a: Array) -> Array:
    return (np.asarray(a) + 180.0) % 360.0 - 180.0


def estimate_j6(pos_mm: Array, heading_rad: Array, j6_approach_deg: float) -> Array:
    """J6 (deg) estimated at every point from the headings alone, given J6 at point 0 (the approach).

    For a vertical torch, turning the tool about base z is a J6 turn the other way plus what J1 turns:
    J6 ~ const - heading + J1, with J1 ~ atan2(y, x) of the TCP. Checked against the full simulation on the
    bench demos to a few degrees (the wrist offsets make J1 not exactly the TCP azimuth); the planner keeps
    ``plan_j6_margin_deg`` of margin for that before it simulates.
    """
    p = np.asarray(pos_mm, dtype=float)
    hs = np.degrees(np.asarray(heading_rad, dtype=float))
    j1 = np.degrees(np.arctan2(p[:, 1], p[:, 0]))
    j1 = j1[0] + _wrap180(j1 - j1[0])
    return j6_approach_deg - (hs - hs[0]) + (j1 - j1[0])


def _built_points(built: _Built) -> tuple[Array, Array]:
    pos = [m.target.pos_mm for m in built.moves] + [built.moves[k].via.pos_mm  # type: ignore[union-attr]
                                                   for k in built.via_heading_rad]
    hs = built.heading_rad + list(built.via_heading_rad.values())
    return np.asarray(pos), np.asarray(hs)


def approach_solution(built: _Built, seed_deg: Array, model: RobotModel) -> tuple[Array, bool]:
    """IK at the approach MoveJ target from ``seed_deg``, with J1 and J4 normalised into [-180, 180)."""
    T = pose_from_robtarget(built.moves[0].target)
    r = ik(T, seed_deg, model, iters=80)
    q = r.q_deg.copy()
    q[0] = _wrap180(q[0])
    q[3] = _wrap180(q[3])
    return q, bool(r.ok[0])


def best_j6_branch(j6_est_rel: Array, j6_raw_deg: float, model: RobotModel) -> tuple[float, float]:
    """(J6 at the approach, margin deg): the +-360 branch that centres the estimated winding in the range."""
    lo, hi = model.lower_deg[5], model.upper_deg[5]
    rel = j6_est_rel - j6_est_rel[0]
    best = (j6_raw_deg, -math.inf)
    for k in range(-2, 3):
        j = j6_raw_deg + 360.0 * k
        margin = min(j + rel.min() - lo, hi - (j + rel.max()))
        if margin > best[1]:
            best = (j, float(margin))
    return best


def demo_seed(seam: Seam, built: _Built) -> Array:
    """An IK seed for the approach of a placed seam: the demonstration's first joints, turned along."""
    q = np.asarray(seam.q_start_deg, dtype=float).copy()
    o = np.asarray(seam.origin_mm)
    p = np.asarray(built.moves[0].target.pos_mm)
    dj1 = math.degrees(math.atan2(p[1], p[0]) - math.atan2(o[1], o[0]))
    dj1 = (dj1 + 180.0) % 360.0 - 180.0
    h_demo = seam.segments[0].heading_start_rad
    q[0] += dj1
    q[5] += dj1 - math.degrees(built.heading_rad[0] - h_demo)
    return q


def corner_seeds(built: _Built, offset: int, q_approach: Array) -> dict[int, SeedFn]:
    """Seeds for the MoveJs of one workpiece: the approach branch, each corner J6 turned by -dheading."""
    qa = np.array(q_approach, dtype=float)

    def approach(_q_prev: Array) -> Array:
        return qa

    seeds: dict[int, SeedFn] = {offset: approach}
    for k in range(1, len(built.moves)):
        if built.moves[k].kind == "MoveJ":
            dh = math.degrees(built.heading_rad[k] - built.heading_rad[k - 1])

            def fn(q_prev: Array, d: float = dh) -> Array:
                s = np.array(q_prev, dtype=float)
                s[5] -= d
                return s
            seeds[offset + k] = fn
    return seeds


def _conf4(c: NDArray[np.int64]) -> tuple[int, int, int, int]:
    return (int(c[0]), int(c[1]), int(c[2]), int(c[3]))


def _off_edges(q_deg: NDArray[np.float64], edge_deg: float) -> NDArray[np.float64]:
    """``q_deg`` with J1, J4 and J6 within ``edge_deg`` of a multiple of 90 deg put on it (0: unchanged)."""
    if edge_deg <= 0.0:
        return q_deg
    q = np.array(q_deg, dtype=float)
    for j in (0, 3, 5):
        edge = 90.0 * np.round(q[..., j] / 90.0)
        q[..., j] = np.where(np.abs(q[..., j] - edge) <= edge_deg, edge, q[..., j])
    return q


def with_conf(moves: Sequence[Move], sim: Simulation, model: RobotModel, edge_deg: float = 0.0) -> list[Move]:
    """Every robtarget's confdata from the joints the simulation reached at it.

    ``edge_deg`` > 0: a joint that close to a quadrant edge counts as on it, i.e. in the quadrant above. A
    symmetric pose puts J4 at 0 +- 1e-7, where the quadrant is the sign of the round-off of whichever walk
    reached it; a program whose walks are only known to the IK tolerance (seeded from an earlier program's,
    :class:`feasibility.WalkHints`, which sets ``conf_edge_deg``) reads its confdata so, or two walks that
    agree to 1e-5 deg would write different move lists. Either quadrant is the same pose: the check allows
    0.5 deg at an edge (:func:`interpolate.conf_matches`)."""
    conf_t = confdata(_off_edges(sim.target_q_deg, edge_deg), model)
    out = []
    for k, m in enumerate(moves):
        t = replace(m.target, conf=_conf4(conf_t[k]))
        via = m.via
        if via is not None and k in sim.via_q_deg:
            via = replace(via, conf=_conf4(confdata(_off_edges(sim.via_q_deg[k], edge_deg), model)))
        out.append(replace(m, target=t, via=via))
    return out


@dataclass(frozen=True)
class PlannedWorkpiece:
    """One workpiece built under a plan: its moves (conf set), simulation and what was chosen."""

    workpiece: int
    plan: WorkpiecePlan
    moves: list[Move]
    sim: Simulation
    j6_est_range_deg: tuple[float, float]
    j6_approach_deg: float


def build_workpiece(seam: Seam, pose: WorkpiecePose, workpiece: int, plan: WorkpiecePlan, cfg: Config,
                    model: RobotModel, home: Sequence[float], *,
                    cache: WalkCache | None = None) -> PlannedWorkpiece:
    """Build, place and simulate one workpiece under ``plan`` (simulated alone from home: the MoveJ between
    workpieces runs in joint space between in-range ends, so the workpieces do not interact). ``cache``
    keeps the walks for the final check of the assembled program."""
    built = place(seam_moves(seam_variant(seam, plan), cfg, workpiece), pose, seam.origin_mm)
    q_app, _ok = approach_solution(built, demo_seed(seam, built), model)
    rel = estimate_j6(*_built_points(built), 0.0)
    if plan.j6_approach_deg is None:
        j6, _margin = best_j6_branch(rel, float(q_app[5]), model)
    else:
        j6 = float(q_app[5] + 360.0 * round((plan.j6_approach_deg - q_app[5]) / 360.0))
    q_app[5] = j6
    sim = simulate(built.moves, home, model, step_mm=cfg.pipeline.feas_step_mm,
                   step_deg=cfg.pipeline.feas_step_deg, movej_seed=corner_seeds(built, 0, q_app), cache=cache)
    moves = with_conf(built.moves, sim, model,
                      0.0 if cache is None or cache.hints is None else cache.hints.conf_edge_deg)
    est = rel + j6
    return PlannedWorkpiece(workpiece, replace(plan, j6_approach_deg=j6), moves, sim,
                            (float(est.min()), float(est.max())), j6)


def assemble(seam: Seam, parts: Sequence[PlannedWorkpiece], cfg: Config) -> MoveList:
    """The move list of the planned workpieces, in pattern order, with the plan recorded in extras."""
    moves = [m for p in parts for m in p.moves]
    plan = []
    for p in parts:
        # J6 over the workpiece itself, from the approach target on (not the transit from home)
        sim_j6 = np.append(p.sim.q_deg[p.sim.move_index >= 1, 5], p.sim.target_q_deg[0, 5])
        plan.append({"workpiece": p.workpiece, "reversed": p.plan.reversed,
                     "start_segment": p.plan.start_segment, "torch_turn_deg": p.plan.torch_turn_deg,
                     "j6_branch": math.floor(p.j6_approach_deg / 90.0),
                     "j6_approach_deg": round(p.j6_approach_deg, 2),
                     "j6_range_deg": [round(float(sim_j6.min()), 2), round(float(sim_j6.max()), 2)]})
    return MoveList(speed_mm_s=float(seam.speed_mm_s), direction=seam.direction,
                    home_joints_deg=home_joints(seam, cfg), moves=tuple(moves), extras={"plan": plan},
                    review=review_entries(seam, parts))


def review_entries(seam: Seam, parts: Sequence[PlannedWorkpiece]) -> tuple[ReviewEntry, ...]:
    """The seam's review items on every workpiece: ``move`` is the index in the move list of the first weld
    move drawing the doubtful segment (the plan may have moved the start or reversed the seam)."""
    out: list[ReviewEntry] = []
    offset = 0
    for p in parts:
        variant = seam_variant(seam, p.plan)
        first: dict[int, int] = {}
        for j, m in enumerate(p.moves):
            i = m.extras.get("segment")
            if m.role == "weld" and isinstance(i, int) and not m.extras.get("corner"):
                for src in variant.segments[i].source:
                    first.setdefault(src, offset + j)
        weld = [offset + j for j, m in enumerate(p.moves) if m.role == "weld"]
        for r in seam.review:
            out.append(ReviewEntry(p.workpiece, first.get(r.segment, weld[0] if weld else offset), r.reason))
        offset += len(p.moves)
    return tuple(out)


def build_program(seam: Seam, pattern: Pattern, cfg: Config, model: RobotModel | None = None,
                  plans: Sequence[WorkpiecePlan] | None = None) -> MoveList:
    """The move list for every workpiece of ``pattern`` under ``plans`` (default: thesis 4.2 alternation).

    No planning here (smartweldd.pipeline.planning searches the levers); the result still needs
    :func:`smartweldd.pipeline.feasibility.check_program`.
    """
    model = cfg.robot.model() if model is None else model
    plans = default_plans(seam, pattern) if plans is None else list(plans)
    if len(plans) != len(pattern.workpieces):
        raise ValueError(f"{len(plans)} plans for {len(pattern.workpieces)} workpieces")
    home = home_joints(seam, cfg)
    parts = [build_workpiece(seam, pose, k + 1, plan, cfg, model, home)
             for k, (pose, plan) in enumerate(zip(pattern.workpieces, plans, strict=True))]
    return assemble(seam, parts, cfg)
