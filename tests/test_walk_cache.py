"""The feasibility walk cache is passed explicitly, reuses the planner's walks, and never crosses branches."""

from __future__ import annotations

import math
import os
import signal
from dataclasses import replace
from typing import Any

import numpy as np
from program_seams import square

from smartweldd.adapters.worker import AsideWorker
from smartweldd.config import Config
from smartweldd.movelist import MoveList
from smartweldd.pipeline.feasibility import FeasibilityReport, WalkCache, WalkHints, check_program
from smartweldd.pipeline.pattern import Pattern, WorkpiecePose
from smartweldd.pipeline.planning import plan_program
from smartweldd.pipeline.program import assemble
from smartweldd.pipeline.seam import Seam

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


def test_copies_planned_in_an_aside_process_give_the_same_program_and_cache() -> None:
    # issue 10: the daemon's worker plans every second workpiece in a second process; the move list, the
    # final check and the cache it reuses must be the ones planned here, bit for bit
    s = square()
    pattern = Pattern((*PATTERN.workpieces, WorkpiecePose(60.0, -140.0, 180.0)))
    here = WalkCache()
    ml_here = assemble(s, plan_program(s, pattern, CFG, MODEL, cache=here).parts, CFG)
    aside = AsideWorker("smartweldd.pipeline.planning")
    aside.start()
    try:
        assert aside.ready(60.0), "the aside process did not warm up"
        there = WalkCache()
        ml_there = assemble(s, plan_program(s, pattern, CFG, MODEL, cache=there, aside=aside).parts, CFG)
        assert aside.jobs == 1  # workpiece 2 went there
        assert ml_there.to_dict() == ml_here.to_dict()
        assert (there.hits, there.misses) == (here.hits, here.misses)
        rep_here, rep_there = check_program(ml_here, CFG, MODEL, cache=here), \
            check_program(ml_there, CFG, MODEL, cache=there)
        assert rep_there.problems == rep_here.problems
        assert np.array_equal(rep_there.joint_trajectory_deg, rep_here.joint_trajectory_deg)
        # with walk hints (a long recording's snapshots): the aside process gets its workpiece's and seeds alike
        def planned_with(hints: WalkHints) -> tuple[dict[str, Any], dict[str, Any], WalkCache, WalkCache]:
            h_here, h_there = WalkCache(hints=hints), WalkCache(hints=hints)
            ml_h_here = assemble(s, plan_program(s, pattern, CFG, MODEL, cache=h_here).parts, CFG)
            ml_h_there = assemble(s, plan_program(s, pattern, CFG, MODEL, cache=h_there, aside=aside).parts, CFG)
            return ml_h_here.to_dict(), ml_h_there.to_dict(), h_here, h_there

        hints = WalkHints.of(here)
        d_here, d_there, h_here, h_there = planned_with(hints)
        assert aside.jobs == 2
        assert d_there == d_here
        # the same program: every clean walk is taken as it is (WalkHints.exact), here and there alike
        assert h_there.carried == h_here.carried > 0
        # without those, the walks are seeded from the hints' joints, here and there alike
        d_here, d_there, h_here, h_there = planned_with(replace(hints, exact={}))
        assert aside.jobs == 3
        assert d_there == d_here
        assert h_there.seeded == h_here.seeded > 0
        assert h_here.carried == 0
        # the process gone (killed from outside): the workpiece is planned here instead, with the same result
        pid = aside.pid
        assert pid is not None
        os.kill(pid, signal.SIGKILL)
        aside._child.proc.join(10.0)  # type: ignore[union-attr]
        again = assemble(s, plan_program(s, pattern, CFG, MODEL, aside=aside).parts, CFG)
        assert again.to_dict() == ml_here.to_dict()
        assert aside.jobs == 3
    finally:
        aside._lost()


def _program_and_cache(seam: Seam, cache: WalkCache) -> tuple[MoveList, FeasibilityReport]:
    ml = assemble(seam, plan_program(seam, PATTERN, CFG, MODEL, cache=cache).parts, CFG)
    return ml, check_program(ml, CFG, MODEL, cache=cache)


def test_walks_seeded_from_an_earlier_program_give_its_move_list_and_joints() -> None:
    # issue 10: a long demonstration's end snapshot plans with the walks of the snapshot before it as IK
    # seeds; its seam is a little different (here: the torch heading offset 4 deg further round, the square
    # 1.5 mm larger), and the walks must still be the sequential ones to the IK tolerance, with the same
    # move list (the confdata at J4 ~ 0 included: with hints, with_conf puts a joint at a quadrant edge on it)
    earlier = WalkCache()
    _program_and_cache(replace(square(size=78.5), heading_rel_rad=math.radians(-4.0)), earlier)
    s = square()
    plain_cache = WalkCache(hints=WalkHints(()))  # no seeds: every walk sequential, the confdata read alike
    ml_plain, rep_plain = _program_and_cache(s, plain_cache)
    seeded = WalkCache(hints=WalkHints.of(earlier))
    ml_seeded, rep_seeded = _program_and_cache(s, seeded)
    assert seeded.seeded > 0 and plain_cache.seeded == 0
    assert seeded.seeded == seeded.misses  # every walk solved from its seeds
    assert ml_seeded.to_dict() == ml_plain.to_dict()
    assert rep_seeded.ok and rep_plain.ok
    assert not np.array_equal(rep_seeded.joint_trajectory_deg, rep_plain.joint_trajectory_deg)  # really seeded
    np.testing.assert_allclose(rep_seeded.joint_trajectory_deg, rep_plain.joint_trajectory_deg, atol=1e-3)


def test_a_walk_whose_seeds_leave_the_branch_is_walked_point_after_point() -> None:
    s = square()
    cache = WalkCache()
    ml, _rep = _program_and_cache(s, cache)
    bad = []
    for moves, counts, q in cache.walks():
        flipped = q.copy()
        half = len(q) // 2
        flipped[half:, 3] += 180.0  # the wrist-flipped branch from mid-run on: the same poses, other joints
        flipped[half:, 4] *= -1.0
        flipped[half:, 5] += 180.0
        bad.append((moves, counts, flipped))
    hinted = WalkCache(hints=WalkHints(tuple(bad)))
    got = check_program(ml, CFG, MODEL, cache=hinted)
    assert hinted.misses > 0 and hinted.seeded == 0  # every seeded walk jumped branches: none was taken
    want = check_program(ml, CFG, MODEL)
    assert got.problems == want.problems
    assert np.array_equal(got.joint_trajectory_deg, want.joint_trajectory_deg)  # the sequential walks, exactly
