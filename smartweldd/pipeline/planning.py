"""J6 winding planning: choose, per workpiece, how to weld it so no program leaves the joint range. Pure.

A closed seam winds J6 by about 360 deg and a copy rotated by rz starts about -rz further round, while J6 only
has 540 deg (+-270): for a full winding only half of all start angles fit. The thesis alternated the welding
direction (4.2) and still lost 25-40 % of its failed executions to J6 out of range, because direction alone
does not move the start angle into the window. The levers, searched cheapest first:

1. the J6 branch (+-360) chosen through the conf of the approach MoveJ (always applied: the branch that
   centres the estimated winding in the range);
2. the welding direction (the thesis's even-workpieces-backwards rule is kept whenever it fits);
3. the start point of a closed seam: another segment junction, corners first (a corner start needs no MoveJ
   and moves the start heading by whole corner turns);
4. for copies, a constant turn of the torch about its own axis (180 deg, then +-90 deg), which shifts the
   start angle by that turn;
5. the home J6 sign (thesis 3.1) is kept: the MoveJ from home runs in joint space between in-range ends, so it
   cannot leave the range and is no lever here.

Every candidate is first rated analytically (J6 ~ const - heading + J1, :func:`program.estimate_j6`) and only
the best-rated ones are simulated in full (normally one per workpiece), so planning costs about one
feasibility simulation.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from typing import Any, Protocol

from smartweldd.config import Config
from smartweldd.errors import Infeasibility
from smartweldd.kinematics import RobotModel
from smartweldd.movelist import MoveList
from smartweldd.pipeline.feasibility import WalkCache, WalkHints, assess
from smartweldd.pipeline.pattern import Pattern, WorkpiecePose
from smartweldd.pipeline.program import (
    PlannedWorkpiece,
    WorkpiecePlan,
    _Step,
    approach_solution,
    assemble,
    best_j6_branch,
    build_workpiece,
    demo_seed,
    estimate_j6,
    home_joints,
    place,
    program_steps,
    seam_moves,
    seam_variant,
    step_points,
)
from smartweldd.pipeline.seam import Seam

#: problems no lever can fix: stop searching when only these remain
_UNFIXABLE = {"workspace", "speed"}
#: at most this many full simulations per workpiece
_MAX_SIMS = 8


@dataclass(frozen=True)
class PlanOutcome:
    """The chosen workpieces and, per workpiece, the problems its best plan still has (empty: feasible)."""

    parts: tuple[PlannedWorkpiece, ...]
    problems: tuple[Infeasibility, ...]
    full_simulations: int


def candidate_plans(seam: Seam, workpiece: int) -> Iterator[WorkpiecePlan]:
    """Plans for workpiece ``workpiece`` (1-based) in the order of preference (cheap and faithful first)."""
    preferred = workpiece % 2 == 0  # thesis 4.2: even-numbered workpieces backwards
    n = len(seam.segments)
    starts = [0]
    if seam.closed:
        # junction j (before segment j) is a corner when corner_after[j-1] (the closing one for j = 0)
        corners = [j for j in range(1, n) if seam.corner_after[j - 1]]
        starts += corners + [j for j in range(1, n) if j not in corners]
    turns = [0.0] + ([180.0, 90.0, -90.0] if workpiece > 1 else [])
    last_resort = [] if workpiece > 1 else [180.0, 90.0, -90.0]
    for turn in turns + last_resort:
        for start in starts:
            for rev in (preferred, not preferred):
                yield WorkpiecePlan(reversed=rev, start_segment=start, torch_turn_deg=turn)


def _reference(seam: Seam, pose: WorkpiecePose, cfg: Config, model: RobotModel) -> tuple[float, float, float]:
    """One IK at the approach of the unchanged seam on this workpiece: (J6, J1 azimuth, heading), deg."""
    built = place(seam_moves(seam, cfg, 1, first_only=True), pose, seam.origin_mm)
    q, _ok = approach_solution(built, demo_seed(seam, built), model)
    p = built.moves[0].target.pos_mm
    return float(q[5]), math.degrees(math.atan2(p[1], p[0])), math.degrees(built.heading_rad[0])


def rate(seam: Seam, pose: WorkpiecePose, plan: WorkpiecePlan, cfg: Config, model: RobotModel,
         ref: tuple[float, float, float], *, steps: dict[WorkpiecePlan, list[_Step]] | None = None) -> float:
    """Estimated J6 margin (deg) from the limits under ``plan`` on its best branch; no IK, no simulation.

    The approach J6 is the reference IK solution ``ref`` moved by the analytic J6 ~ const - heading + J1.
    ``steps``: the plans' steps rated already for another workpiece (they do not depend on its pose: the
    copies rate the same 30-100 plans, and building their steps was most of the rating).
    """
    plan_steps = None if steps is None else steps.get(plan)
    if plan_steps is None:
        plan_steps = program_steps(seam_variant(seam, plan), cfg)
        if steps is not None:
            steps[plan] = plan_steps
    pos, hs = step_points(plan_steps, pose, seam.origin_mm)
    rel = estimate_j6(pos, hs, 0.0)
    dj1 = (math.degrees(math.atan2(pos[0, 1], pos[0, 0])) - ref[1] + 180.0) % 360.0 - 180.0
    j6 = ref[0] + dj1 - (math.degrees(hs[0]) - ref[2])
    return best_j6_branch(rel, j6, model)[1]


def _problems(part: PlannedWorkpiece, seam: Seam, cfg: Config, model: RobotModel) -> list[Infeasibility]:
    ml = MoveList(seam.speed_mm_s, seam.direction, home_joints(seam, cfg), tuple(part.moves))
    rep = assess(ml, part.sim, cfg, model)
    # the simulation starts each workpiece from home: report its moves with program-wide indices later
    return list(rep.problems)


def plan_workpiece(seam: Seam, pose: WorkpiecePose, workpiece: int, cfg: Config, model: RobotModel, *,
                   cache: WalkCache | None = None, steps: dict[WorkpiecePlan, list[_Step]] | None = None,
                   ) -> tuple[PlannedWorkpiece, list[Infeasibility], int]:
    """The first plan (in preference order among those rated safe) whose full simulation is clean.

    ``steps``: shared by the workpieces of one program (see :func:`rate`)."""
    need = cfg.pipeline.plan_j6_margin_deg
    home = home_joints(seam, cfg)
    ref = _reference(seam, pose, cfg, model)
    plans = list(candidate_plans(seam, workpiece))

    # the demonstrated workpiece keeps the demonstrated heading unless nothing else fits: a torch turn there
    # would change the skill, on a copy it is one constant turn (which the operator's skill allows)
    # the thesis rule (candidate 0) is simulated first whenever its estimate is inside the range at all:
    # deviate from it only when it really fails, not merely when its margin is small
    def tier(r: tuple[float, int, WorkpiecePlan]) -> int:
        if r[1] == 0 and r[0] >= 0:
            return -1
        last = workpiece == 1 and r[2].torch_turn_deg != 0.0
        return 2 * last + (0 if r[0] >= need else 1 if r[0] >= 0 else 4)

    def order() -> Iterator[tuple[float, int, WorkpiecePlan]]:
        # candidate 0 rated alone first: when it goes first and its simulation is clean (the usual case) the
        # other 30-100 candidates are never rated (that rating was a quarter of the planning time); the order
        # is the one sorting all of them gives, since candidate 0's tier -1 sorts before every other
        first = (rate(seam, pose, plans[0], cfg, model, ref, steps=steps), 0, plans[0])
        if tier(first) == -1:
            yield first
            rest = [(rate(seam, pose, p, cfg, model, ref, steps=steps), i, p)
                    for i, p in enumerate(plans) if i > 0]
        else:
            rest = [first] + [(rate(seam, pose, p, cfg, model, ref, steps=steps), i, p)
                              for i, p in enumerate(plans) if i > 0]
        yield from sorted(rest, key=lambda r: (tier(r), r[1] if r[0] >= need else -r[0]))

    best: tuple[PlannedWorkpiece, list[Infeasibility]] | None = None
    sims = 0
    for _margin, _i, plan in order():
        if sims >= _MAX_SIMS:
            break
        part = build_workpiece(seam, pose, workpiece, plan, cfg, model, home, cache=cache)
        sims += 1
        probs = _problems(part, seam, cfg, model)
        if not probs:
            return part, [], sims
        if best is None or len(probs) < len(best[1]):
            best = (part, probs)
        if all(p.kind in _UNFIXABLE for p in probs):
            break
    assert best is not None
    return best[0], best[1], sims


class Aside(Protocol):
    """Another process for independent work (:class:`smartweldd.adapters.worker.AsideWorker`, given by the
    daemon's pipeline worker; the pipeline itself starts no process)."""

    def start(self) -> None:
        """Get ready (a recording has begun: the first job comes with its first snapshot)."""

    def __call__(self, fn: Callable[..., Any], *args: Any) -> Callable[[], Any]:
        """Run ``fn(*args)`` there; returns a call that waits for its result, or gives None when the other
        process could not take the job (then the caller runs ``fn`` itself)."""
        ...


def planned_alone(seam: Seam, pose: WorkpiecePose, workpiece: int, cfg: Config, model: RobotModel,
                  hints: WalkHints | None = None) -> tuple[PlannedWorkpiece, list[Infeasibility], int, WalkCache]:
    """:func:`plan_workpiece` with a walk cache of its own, which it returns (a job for the aside process);
    ``hints``: that workpiece's walks of an earlier program (:class:`feasibility.WalkHints`)."""
    cache = WalkCache(hints=hints)
    part, probs, n = plan_workpiece(seam, pose, workpiece, cfg, model, cache=cache, steps={})
    return part, probs, n, cache


def plan_program(seam: Seam, pattern: Pattern, cfg: Config, model: RobotModel | None = None, *,
                 cache: WalkCache | None = None, aside: Aside | None = None) -> PlanOutcome:
    """Plan every workpiece (independently: they are joined by joint-space MoveJs) and assemble them.

    ``cache`` collects the walks simulated here, so that the final check of the assembled program can
    reuse them (see :class:`feasibility.WalkCache`); its ``hints`` (an earlier program's walks) seed each
    workpiece's walks. Each workpiece is planned with a cache of its own (its
    walks never serve another workpiece: the poses differ), joined into ``cache`` in pattern order.

    ``aside``: every second workpiece (2, 4, ...) is planned in another process meanwhile (issue 10: the
    copies of the end dwell's snapshot on the second core). The result is the same either way: a workpiece's
    plan depends on nothing but the seam, its pose, its number and the config, and its cache is joined in the
    same place.
    """
    model = cfg.robot.model() if model is None else model
    parts = []
    problems: list[Infeasibility] = []
    sims = 0
    offset = 0
    steps: dict[WorkpiecePlan, list[_Step]] = {}
    waits: dict[int, Callable[[], Any]] = {}
    hints = None if cache is None else cache.hints

    def hints_of(k: int) -> WalkHints | None:
        return None if hints is None else hints.for_workpiece(k + 1)

    if aside is not None and len(pattern.workpieces) > 1:
        bare = replace(seam, diagnostics={})  # planning reads none of them, and they are 1 MB a minute
        for k, pose in enumerate(pattern.workpieces):
            if k % 2 == 1:
                waits[k] = aside(planned_alone, bare, pose, k + 1, cfg, model, hints_of(k))
    done: dict[int, tuple[PlannedWorkpiece, list[Infeasibility], int, WalkCache]] = {}
    for k, pose in enumerate(pattern.workpieces):
        if k not in waits:
            own = WalkCache(hints=hints_of(k))
            part, probs, n = plan_workpiece(seam, pose, k + 1, cfg, model, cache=own, steps=steps)
            done[k] = (part, probs, n, own)
    for k, pose in enumerate(pattern.workpieces):
        got = done.get(k)
        if got is None:
            got = waits[k]()
            if got is None:  # the aside process is gone: plan it here
                got = planned_alone(seam, pose, k + 1, cfg, model, hints_of(k))
        part, probs, n, own = got
        if cache is not None:
            cache.absorb(own)
        for p in probs:
            if p.move_index >= 0:
                p.move_index += offset
        parts.append(part)
        problems.extend(probs)
        sims += n
        offset += len(part.moves)
    return PlanOutcome(tuple(parts), tuple(problems), sims)


def planned_movelist(seam: Seam, pattern: Pattern, cfg: Config, model: RobotModel | None = None) -> MoveList:
    """Plan and assemble; the result still goes through the full :func:`feasibility.check_program`."""
    return assemble(seam, plan_program(seam, pattern, cfg, model).parts, cfg)
