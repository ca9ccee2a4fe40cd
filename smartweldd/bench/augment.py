"""Model A's cases with issue 8's perturbations laid on (:mod:`smartweldd.sim.perturb`): tuning material.

    python -m smartweldd.bench.augment --seed 15 --skills shaky --kinds bump hesitation

runs our pipeline (no baseline, no noise floor) on the model A cases of one run seed, each perturbed, and
prints the cases it gets wrong with the first reasons, then the count. Model B is never used here: it is the
held-out check (docs/accuracy.md).
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import sys
from typing import Any

from smartweldd.bench.cases import CaseSpec, case_specs
from smartweldd.bench.runner import MAX_JOBS, MethodResult, run_ours
from smartweldd.config import Config, load_config
from smartweldd.sim.demo import make_case
from smartweldd.sim.perturb import KINDS


def run_perturbed(args: tuple[CaseSpec, tuple[str, ...], Config]) -> tuple[str, MethodResult]:
    spec, kinds, cfg = args
    case = make_case(spec.family, spec.seed, spec.skill, spec.rate_hz, pattern=spec.pattern, perturb=kinds)
    return spec.name, run_ours(case.recording, case.truth, cfg)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m smartweldd.bench.augment", description=__doc__.split("\n")[0])
    ap.add_argument("--seed", type=int, required=True, help="model A run seed (a tuning seed)")
    ap.add_argument("--cases", type=int, default=120)
    ap.add_argument("--skills", nargs="*", default=["shaky"])
    ap.add_argument("--kinds", nargs="*", default=list(KINDS), help=f"of {', '.join(KINDS)}; none: plain A")
    ap.add_argument("--jobs", type=int, default=2)
    a = ap.parse_args(argv)
    cfg = load_config(None)
    specs = [s for s in case_specs(a.cases, a.seed, "A") if s.skill in a.skills]
    work: list[Any] = [(s, tuple(a.kinds), cfg) for s in specs]
    jobs = max(1, min(MAX_JOBS, a.jobs))
    if jobs == 1:
        results = [run_perturbed(w) for w in work]
    else:
        with mp.get_context("fork").Pool(jobs) as pool:
            results = list(pool.imap(run_perturbed, work, chunksize=1))
    for name, r in results:
        if not r.correct:
            print(f"{name}  {','.join(r.failed)}  {r.max_dev_mm:.2f} mm  {'; '.join(r.reasons[:3])}")
    ok = sum(r.correct for _, r in results)
    print(f"seed {a.seed} kinds {'+'.join(a.kinds) or 'none'} skills {'+'.join(a.skills)}: "
          f"{ok}/{len(results)} correct")
    return 0


if __name__ == "__main__":
    sys.exit(main())
