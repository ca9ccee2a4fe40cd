"""The feasibility walk cache is passed explicitly, reuses the planner's walks, and never crosses branches."""

from __future__ import annotations

import numpy as np
from program_seams import square

from smartweldd.config import Config
from smartweldd.pipeline.feasibility import WalkCache, check_program
from smartweldd.pipeline.pattern import Pattern, WorkpiecePose
from smartweldd.pipeline.planning import plan_program
from smartweldd.pipeline.program import assemble

CFG = Config()
MODEL = CFG.robot.model()
PATTERN = Pattern((WorkpiecePose(0.0, -140.0, 0.0), WorkpiecePose(0.0, 0.0, 90.0)))


def test_final_check_reuses_every_planned_walk_and_reports_the_same() -> None:
    s = square()
    cache = WalkCache()
    ml = assemble(s, plan_program(s, PATTERN, CFG, MODEL, cache=cache).parts, CFG)
    solved = cache.misses
    with_cache = check_program(ml, CFG, MODEL, cache=cache)
    # every Cartesian run of the final check was simulated by the planner (the MoveJ targets are solved
    # again from their conf, which lands on the same IK root within 1e-5 deg)
    assert cache.misses == solved
    assert cache.hits > 0
    without = check_program(ml, CFG, MODEL)
    assert with_cache.ok and without.ok
    assert with_cache.problems == without.problems
    np.testing.assert_allclose(with_cache.joint_trajectory_deg, without.joint_trajectory_deg, atol=1e-3)


def test_a_start_beyond_the_tolerance_is_solved_again() -> None:
    s = square()
    cache = WalkCache(start_tol_deg=1e-3)
    ml = assemble(s, plan_program(s, PATTERN, CFG, MODEL, cache=cache).parts, CFG)
    check_program(ml, CFG, MODEL, cache=cache)
    hits = cache.hits
    strict = WalkCache(start_tol_deg=0.0)
    strict._runs = cache._runs  # the same stored walks, but no start is close enough now
    # with a zero tolerance only bit-identical starts hit; the final check's MoveJ solves are not
    rep = check_program(ml, CFG, MODEL, cache=strict)
    assert rep.ok
    assert strict.misses >= 1 and strict.hits < hits


def test_the_cache_is_bounded() -> None:
    s = square()
    cache = WalkCache(max_runs=2)
    plan_program(s, PATTERN, CFG, MODEL, cache=cache)
    assert sum(len(v) for v in cache._runs.values()) <= 2
