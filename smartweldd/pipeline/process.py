"""One demonstration in, one checked move list out: extract -> plan/build -> check. Pure orchestration.

The daemon (off its event loop), ``smartweldd process``, ``replay`` and the benchmark all call
:func:`process`, so they cannot disagree about what a demonstration means.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from smartweldd.config import Config
from smartweldd.errors import InfeasibleError
from smartweldd.kinematics import RobotModel
from smartweldd.movelist import MoveList
from smartweldd.pipeline import blocks
from smartweldd.pipeline.extract import extract_seam
from smartweldd.pipeline.feasibility import FeasibilityReport, WalkCache, WalkHints, check_program
from smartweldd.pipeline.pattern import Pattern
from smartweldd.pipeline.planning import Aside, plan_program
from smartweldd.pipeline.program import assemble
from smartweldd.pipeline.recording import Recording
from smartweldd.pipeline.seam import Seam
from smartweldd.pipeline.torch import torch_for_seam, torch_summary


@dataclass(frozen=True)
class ProcessResult:
    """The seam, the planned move list, its feasibility report and the stage timings (s)."""

    seam: Seam
    movelist: MoveList
    report: FeasibilityReport
    timings: dict[str, float] = field(default_factory=dict)


class ProcessInfeasibleError(InfeasibleError):
    """No plan is feasible. Carries the best result found, so callers can still show or log it."""

    def __init__(self, result: ProcessResult) -> None:
        super().__init__(list(result.report.problems))
        self.result = result

    def __reduce__(self) -> tuple[type[ProcessInfeasibleError], tuple[ProcessResult]]:
        # picklable, so a process pool can hand it back to the daemon
        return (ProcessInfeasibleError, (self.result,))


#: the daemon's pipeline worker process sets this (:func:`worker_child_setup`): the copies are then planned in a
#: second process meanwhile (:func:`planning.plan_program`); None everywhere else (``smartweldd process``)
_aside: Aside | None = None


def worker_child_setup(aside: Aside) -> None:
    """Called by :mod:`smartweldd.adapters.worker` in its child process, which warms this module: from then on
    the workpieces' planning is shared with ``aside`` (the same result; on the other core)."""
    global _aside
    _aside = aside


def program_for_seam(seam: Seam, pattern: Pattern, cfg: Config, model: RobotModel | None = None, *,
                     cache: WalkCache | None = None) -> tuple[MoveList, FeasibilityReport, dict[str, float]]:
    """Plan, build and check the program for an extracted seam (no extraction); does not raise on problems.

    ``cache``: an empty walk cache to plan with (it keeps the walks; its ``hints`` seed them), else a new one."""
    model = cfg.robot.model() if model is None else model
    cache = WalkCache() if cache is None else cache  # the planner's walks, reused by the final check
    t0 = time.perf_counter()
    outcome = plan_program(seam, pattern, cfg, model, cache=cache, aside=_aside)
    # the weld process (none: unchanged) before the final check, so stitch and weave motion is checked too
    ml = assemble(seam, outcome.parts, cfg)
    if cfg.weld.process != "none":
        # imported here: a program without a weld process (the default) does not pay for the module
        from smartweldd.pipeline.weld import weld_program, with_walked_conf

        welded = weld_program(ml, cfg.weld)
        if welded is not ml:
            ml = with_walked_conf(welded, cfg, model)
    t1 = time.perf_counter()
    # the final word: the whole program, from home, honouring every conf, as the controller will run it
    report = check_program(ml, cfg, model, cache=cache)
    t2 = time.perf_counter()
    return ml, report, {"plan_s": t1 - t0, "check_s": t2 - t1,
                        "full_simulations": float(outcome.full_simulations + 1),
                        "walks_reused": float(cache.hits), "walks_solved": float(cache.misses),
                        **({"walks_seeded": float(cache.seeded), "walks_carried": float(cache.carried)}
                           if cache.hints is not None else {})}


def program_for_demo(seam: Seam, q_deg: NDArray[np.float64], pattern: Pattern, cfg: Config,
                     model: RobotModel, *, cache: WalkCache | None = None,
                     ) -> tuple[Seam, MoveList, FeasibilityReport, dict[str, float]]:
    """Everything :func:`process` does after the extraction: the torch angles, then plan, build and check.

    The torch angles (vertical: unchanged, the thesis's torch) come before planning, so the plan and the
    feasibility check see the tilted torch. Returns the seam with its torch angles; does not raise on problems.
    """
    t0 = time.perf_counter()
    seam, fits = torch_for_seam(seam, q_deg, cfg.torch, model)
    t1 = time.perf_counter()
    ml, report, timings = program_for_seam(seam, pattern, cfg, model, cache=cache)
    if cfg.torch.mode != "vertical":
        ml = replace(ml, extras={**ml.extras, "torch": torch_summary(seam, cfg.torch, fits)})
    return seam, ml, report, {"torch_s": t1 - t0, **timings}


#: a recording longer than this (s) is planned as :class:`incremental.IncrementalSession` plans it, seeding
#: each snapshot's walks from the snapshot before (:class:`feasibility.WalkHints`): with the confdata read to
#: the IK tolerance at a quadrant edge. Past the length of every accuracy-benchmark case and 60-120 s
#: demonstration, whose move lists stay as they were. It is also where the extraction goes in blocks
#: (:data:`blocks.LONG_RECORDING_S`, the same value; a test may count every recording long for the walks alone)
LONG_RECORDING_S = blocks.LONG_RECORDING_S


def long_recording(rec_or_duration: Recording | float) -> bool:
    d = rec_or_duration if isinstance(rec_or_duration, float) else rec_or_duration.duration_s
    return d > LONG_RECORDING_S


def process(rec: Recording, pattern: Pattern, cfg: Config) -> ProcessResult:
    """extract_seam -> plan and build for every workpiece -> full feasibility check.

    Raises RecordingError/ProcessingError (exit 2) for unusable demonstrations and ProcessInfeasibleError
    (an InfeasibleError, exit 3) when no plan keeps the program executable; its ``result`` holds the best one.
    """
    model = cfg.robot.model()
    t0 = time.perf_counter()
    seam = extract_seam(rec, cfg.pipeline, model)
    t1 = time.perf_counter()
    cache = WalkCache(hints=WalkHints(())) if long_recording(rec) else None
    seam, ml, report, timings = program_for_demo(seam, rec.q_deg, pattern, cfg, model, cache=cache)
    timings = {"extract_s": t1 - t0, **timings, "total_s": time.perf_counter() - t0}
    return checked_result(ProcessResult(seam, ml, report, timings))


def checked_result(result: ProcessResult) -> ProcessResult:
    """``result``, or ProcessInfeasibleError carrying it when its program failed the check."""
    if not result.report.ok:
        raise ProcessInfeasibleError(result)
    return result
