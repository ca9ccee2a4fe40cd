"""Run the accuracy benchmark: our pipeline and the thesis baseline on every case, scored, as a table.

Each case: simulate the demonstration (smartweldd.sim.demo), run ``smartweldd.pipeline.process.process``
(an infeasible program counts as a failure, with its reason), run the thesis baseline
(smartweldd.bench.baseline) through the same feasibility check, score both (smartweldd.bench.scoring), and
compute the case's noise floor. Cases run in at most two worker processes (the machine has two cores).
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from smartweldd.bench.baseline import thesis_movelist
from smartweldd.bench.cases import CaseSpec, build_case
from smartweldd.bench.scoring import CRITERIA, CaseScore, failed_score, noise_floor_case, score
from smartweldd.config import Config
from smartweldd.errors import SmartweldError
from smartweldd.pipeline.feasibility import check_program
from smartweldd.pipeline.pattern import Pattern
from smartweldd.pipeline.process import ProcessInfeasibleError, process
from smartweldd.pipeline.recording import Recording

Array = NDArray[np.float64]
MAX_JOBS = 2


@dataclass
class MethodResult:
    correct: bool
    failed: list[str]
    reasons: list[str]
    max_dev_mm: float
    deviations_mm: Array
    runtime_s: float
    out_of_range: bool
    error: str | None = None
    speed_mm_s: float = math.nan
    #: entries of the move list's "review" (the confidence verdict); 0 when the engine was confident
    review: int = 0


@dataclass
class CaseResult:
    name: str
    family: str
    skill: str
    rate_hz: float
    seed: int
    pattern: str
    n_workpieces: int
    ours: MethodResult
    baseline: MethodResult
    floor_ok: bool
    floor_mm: float
    operator: str = "A"
    extras: dict[str, Any] = field(default_factory=dict)


def _method(s: CaseScore, runtime: float, oor: bool, error: str | None, speed: float,
            review: int = 0) -> MethodResult:
    return MethodResult(s.correct, s.failed(), s.reasons, s.max_dev_mm, s.deviations_mm, runtime, oor, error,
                        speed, review)


def _joint_limit(problems: Iterable[Any]) -> bool:
    return any(getattr(p, "kind", "") == "joint_limit" for p in problems)


def run_ours(rec: Recording, truth: dict[str, Any], cfg: Config) -> MethodResult:
    pattern = Pattern.from_dict({"workpieces": truth["pattern"]})
    t0 = time.perf_counter()
    try:
        res = process(rec, pattern, cfg)
        ml, rep, err = res.movelist, res.report, None
    except ProcessInfeasibleError as exc:
        ml, rep = exc.result.movelist, exc.result.report
        err = "infeasible: " + "; ".join(str(p) for p in rep.problems[:2])
    except SmartweldError as exc:
        dt = time.perf_counter() - t0
        return _method(failed_score(truth, f"error: {exc}"), dt, False, str(exc), math.nan)
    except Exception as exc:  # a crash is a failed case, reported with its type, never a crashed benchmark
        msg = f"crash: {type(exc).__name__}: {exc}"
        return _method(failed_score(truth, msg), time.perf_counter() - t0, False, msg, math.nan)
    dt = time.perf_counter() - t0
    s = score(ml, truth, rep.ok)
    if err:
        s.reasons.insert(0, err)
    return _method(s, dt, _joint_limit(rep.problems), err, float(ml.speed_mm_s), len(ml.review))


def run_baseline(rec: Recording, truth: dict[str, Any], cfg: Config) -> MethodResult:
    t0 = time.perf_counter()
    try:
        ml = thesis_movelist(rec, truth["pattern"], cfg)
        dt = time.perf_counter() - t0
        # the thesis had no confdata, so its program is checked without the conf comparison
        rep = check_program(ml, cfg, check_conf=False)
    except Exception as exc:  # the baseline may break on odd input; that is a failed case
        msg = f"crash: {type(exc).__name__}: {exc}"
        return _method(failed_score(truth, msg), time.perf_counter() - t0, False, msg, math.nan)
    s = score(ml, truth, rep.ok)
    return _method(s, dt, _joint_limit(rep.problems), None, float(ml.speed_mm_s))


def run_one(rec: Recording, truth: dict[str, Any], cfg: Config, *, name: str, pattern: str,
            seed: int) -> CaseResult:
    ours = run_ours(rec, truth, cfg)
    base = run_baseline(rec, truth, cfg)
    fok, fmm = noise_floor_case(rec.q_deg, rec.t_s, truth, cfg.robot.model())
    return CaseResult(name, truth["family"], truth["skill"], float(truth["rate_hz"]), seed, pattern,
                      len(truth["pattern"]), ours, base, fok, fmm, str(truth.get("operator", "A")))


def run_spec(args: tuple[CaseSpec, Config]) -> CaseResult:
    spec, cfg = args
    t0 = time.perf_counter()
    case = build_case(spec)
    sim_s = time.perf_counter() - t0
    r = run_one(case.recording, case.truth, cfg, name=spec.name, pattern=spec.pattern, seed=spec.seed)
    r.extras["sim_s"] = sim_s
    return r


def run_cases(specs: list[CaseSpec], cfg: Config, jobs: int = 2,
              progress: Callable[[int, int, CaseResult], None] | None = None) -> list[CaseResult]:
    jobs = max(1, min(MAX_JOBS, jobs))
    work = [(s, cfg) for s in specs]
    out: list[CaseResult] = []
    if jobs == 1:
        for i, w in enumerate(work):
            out.append(run_spec(w))
            if progress:
                progress(i + 1, len(work), out[-1])
        return out
    with mp.get_context("fork").Pool(jobs) as pool:
        for i, r in enumerate(pool.imap(run_spec, work, chunksize=1)):
            out.append(r)
            if progress:
                progress(i + 1, len(work), r)
    return out


def run_public(root: Path, cfg: Config) -> list[CaseResult]:
    """Score the bench-public samples (demo.csv, pattern.json, truth.json per folder)."""
    from smartweldd.adapters.recording_io import load_csv

    out = []
    for d in sorted(p for p in root.iterdir() if (p / "truth.json").is_file()):
        truth = json.loads((d / "truth.json").read_text(encoding="utf-8"))
        pat = json.loads((d / "pattern.json").read_text(encoding="utf-8"))
        truth = dict(truth, pattern=pat["workpieces"])
        rec = load_csv(d / "demo.csv")
        out.append(run_one(rec, truth, cfg, name=d.name, pattern=f"{len(pat['workpieces'])} wp",
                           seed=int(truth.get("case_seed", 0))))
    return out


# ------------------------------------------------------------------------------------------ report
def _pct(k: int, n: int) -> str:
    return f"{k}/{n} ({100.0 * k / n:.0f} %)" if n else "-"


def _dev(results: list[MethodResult]) -> str:
    d = [r.deviations_mm for r in results if r.deviations_mm.size]
    if not d:
        return "-"
    a = np.concatenate(d)
    a = a[np.isfinite(a)]
    p = np.percentile(a, [50, 90, 99])
    return f"{p[0]:.2f} / {p[1]:.2f} / {p[2]:.2f} / {a.max():.2f}"


def _group(rows: list[CaseResult], key: Callable[[CaseResult], str]) -> dict[str, list[CaseResult]]:
    g: dict[str, list[CaseResult]] = {}
    for r in rows:
        g.setdefault(key(r), []).append(r)
    return g


def review_rates(rows: list[CaseResult]) -> tuple[int, int, int, int]:
    """(wrong with a review entry, wrong, correct with a review entry, correct) for our programs."""
    wrong = [r for r in rows if not r.ours.correct]
    right = [r for r in rows if r.ours.correct]
    return (sum(r.ours.review > 0 for r in wrong), len(wrong), sum(r.ours.review > 0 for r in right),
            len(right))


def _summary_rows(rows: list[CaseResult]) -> list[str]:
    """One column pair (ours, baseline) of the summary table for one operator model's cases."""
    n, ours, base = len(rows), [r.ours for r in rows], [r.baseline for r in rows]
    ex = [r for r in rows if r.skill == "expert"]
    rt_o, rt_b = np.array([r.runtime_s for r in ours]), np.array([r.runtime_s for r in base])
    fl = sum(r.floor_ok for r in rows)
    ww, nw, wr, nr = review_rates(rows)
    none_o = sum(r.error is not None and not r.error.startswith("infeasible") for r in ours)
    return [
        f"{_pct(sum(r.correct for r in ours), n)} | {_pct(sum(r.correct for r in base), n)}",
        f"{_pct(sum(r.ours.correct for r in ex), len(ex))} | {_pct(sum(r.baseline.correct for r in ex), len(ex))}",
        f"{sum(r.out_of_range for r in ours)} | {sum(r.out_of_range for r in base)}",
        f"{none_o} | {sum(r.error is not None for r in base)}",
        f"{_dev(ours)} | {_dev(base)}",
        f"{rt_o.mean():.2f} / {rt_o.max():.2f} | {rt_b.mean():.2f} / {rt_b.max():.2f}",
        f"{_pct(fl, n)} | ",
        f"{100.0 * (sum(r.correct for r in ours) - fl) / n:+.0f} points | ",
        f"{_pct(ww, nw)} | ",
        f"{_pct(wr, nr)} | ",
    ]


SUMMARY_LABELS = ("correct", "expert cases correct", "programs leaving the joint range",
                  "no program (error / crash)", "path deviation p50 / p90 / p99 / max (mm)",
                  "runtime per case mean / max (s)",
                  "noise floor (each true primitive fitted alone within 1.0 mm)",
                  "correct minus noise floor", "wrong programs carrying a review entry (aim >= 80 %)",
                  "correct programs carrying a review entry (aim <= 5 %)")


def _summary(by_model: dict[str, list[CaseResult]]) -> list[str]:
    models = sorted(by_model)
    L = ["## Summary", "", "| | " + " | ".join(f"model {m} ours | model {m} baseline" for m in models) + " |",
         "|---|" + "---|---|" * len(models)]
    cols = [_summary_rows(by_model[m]) for m in models]
    for i, label in enumerate(SUMMARY_LABELS):
        L.append(f"| {label} | " + " | ".join(c[i] for c in cols) + " |")
    return [*L, ""]


def _breakdowns(by_model: dict[str, list[CaseResult]]) -> list[str]:
    models = sorted(by_model)
    L: list[str] = []
    for title, key in (("family", lambda r: r.family), ("skill", lambda r: r.skill),
                       ("rate", lambda r: f"{int(r.rate_hz)} Hz"), ("pattern", lambda r: r.pattern)):
        head = " | ".join(f"{m} cases | {m} ours | {m} baseline | {m} noise floor" for m in models)
        L += [f"## Per {title}", "", f"| {title} | {head} |", "|---|" + "---|---|---|---|" * len(models)]
        groups = {m: _group(by_model[m], key) for m in models}
        for k in sorted(set().union(*[set(g) for g in groups.values()])):
            cells = []
            for m in models:
                g = groups[m].get(k, [])
                cells.append(f"{len(g)} | {_pct(sum(r.ours.correct for r in g), len(g))} | "
                             f"{_pct(sum(r.baseline.correct for r in g), len(g))} | "
                             f"{_pct(sum(r.floor_ok for r in g), len(g))}")
            L.append(f"| {k} | " + " | ".join(cells) + " |")
        L.append("")
    L += ["## Failures by criterion (cases failing it)", "",
          "| criterion | " + " | ".join(f"{m} ours | {m} baseline" for m in models) + " |",
          "|---|" + "---|---|" * len(models)]
    for c in CRITERIA:
        L.append(f"| {c} | " + " | ".join(f"{sum(c in r.ours.failed for r in by_model[m])} | "
                                          f"{sum(c in r.baseline.failed for r in by_model[m])}"
                                          for m in models) + " |")
    return [*L, ""]


def _failed_cases(rows: list[CaseResult], model: str) -> list[str]:
    bad = sorted((r for r in rows if not r.ours.correct), key=lambda r: -r.ours.max_dev_mm
                 if math.isfinite(r.ours.max_dev_mm) else -1e9)
    L = [f"## Our failed cases, model {model}", ""]
    if not bad:
        return [*L, "None.", ""]
    L += ["| case | seed | failed | review | max dev (mm) | first reasons |", "|---|---|---|---|---|---|"]
    for r in bad:
        why = "; ".join(r.ours.reasons[:3]).replace("|", "/")
        L.append(f"| {r.name} | {r.seed} | {', '.join(r.ours.failed)} | {r.ours.review} | "
                 f"{r.ours.max_dev_mm:.2f} | {why} |")
    return [*L, ""]


def _public(public: list[CaseResult]) -> list[str]:
    if not public:
        return []
    L = ["## bench-public samples (fixtures, not the benchmark)", "",
         "| case | ours | failed | review | max dev (mm) | baseline | baseline failed | noise floor |",
         "|---|---|---|---|---|---|---|---|"]
    for r in public:
        L.append(f"| {r.name} | {'correct' if r.ours.correct else 'WRONG'} | {', '.join(r.ours.failed) or '-'} | "
                 f"{r.ours.review} | {r.ours.max_dev_mm:.2f} | {'correct' if r.baseline.correct else 'wrong'} | "
                 f"{', '.join(r.baseline.failed) or '-'} | {'ok' if r.floor_ok else 'no'} ({r.floor_mm:.2f}) |")
    return [*L, ""]


NOTES = [
    "## Notes", "",
    "- Cases (`smartweldd.bench.cases`): families rounded_rect, slot, wp2 (S-curve), wp3 (small features), "
    "polygon, lshape, open, kinks, cycled with the skills expert/novice/shaky and 50/100/250 Hz so that the "
    "first 72 cases hold every combination; patterns of 1-3 workpieces in rows or rotated by +-90, 180 deg or "
    "an arbitrary angle. Both operator models get the same families, skills, rates and patterns, each from its "
    "own seeds (`case_seed`).",
    "- Operator model A (`smartweldd/sim/operator.py`) is calibrated on bench-public (`smartweldd/sim/demo.py`). "
    "Operator model B (`smartweldd/sim/operator_b.py`) was written independently from how people lead a "
    "torch; it is the held-out check: no pipeline threshold was tuned on it.",
    "- Held-out discipline (issue 8): the extraction's thresholds (`smartweldd/pipeline/tuning.py`) were chosen on "
    "model A with run seed 1 (cases b000-b119) and on bench-public, and the issue-8 changes (hesitations, "
    "tangent junctions cut late, kinks bowed into gentle arcs, lines bowed in two, lines run into fillets) were "
    "chosen and checked on model A run seeds 1-4; the review verdict's classifier (weights, "
    "threshold) was fitted on model A run seeds 1, 2, 3 and 4 (480 cases) with "
    "`python -m smartweldd.bench.review_calibration fit` and nothing else. Model B's cases (run seed 1, seeds "
    "`case_seed(1, i, 'B')`) and model A run seed 5 were only run to report. Model "
    "B itself was corrected twice after its first runs, each time in the model and not in the pipeline: its "
    "stops decelerated with a non-physical creep that no bench-public recording shows (now constant "
    "deceleration, and `v_nominal` counts time moving faster than 1 mm/s as bench-public's truth does), and "
    "its drift had an unbounded velocity (now two-lag filtered noise).",
    "- The noise floor fits each TRUE primitive on its own (least-squares line, geometric circle) to the moving "
    "samples nearest to it and asks for 1.0 mm everywhere along it; it is what a perfect segmentation with "
    "independent fits would reach.",
    "- The review rates count cases whose move list has at least one `review` entry (the confidence verdict, "
    "`smartweldd.pipeline.review`: per-segment evidence in the recording's own noise units, weighed by a "
    "logistic classifier calibrated as described above).",
    "- The thesis baseline (`smartweldd.bench.baseline`) implements Algorithms 3.1-3.3, the Kasa fit, the speed "
    "averaged over all samples, z from the first point and the 3.2.6 orientation rules as written; the thesis "
    "gives no parameter values, ours are in that module. Its program is checked with the same feasibility "
    "check, without the confdata comparison (the thesis had no confdata).",
    "- Deviation percentiles pool the table-plane distance of every 0.25 mm sample of the commanded weld path "
    "(all workpieces) to the true seam.", ""]


def report_markdown(rows: list[CaseResult], public: list[CaseResult], *, command: str, wall_s: float) -> str:
    by_model = _group(rows, lambda r: r.operator)
    L: list[str] = ["# Accuracy benchmark", ""]
    L.append(f"Reproduce with `{command}` (`make bench` runs the default). "
             + ", ".join(f"{len(g)} seeded synthetic demonstrations by operator model {m}"
                         for m, g in sorted(by_model.items()))
             + ", scored by `smartweldd.bench.scoring` against every criterion of issue 2's \"Correct\". "
             f"Wall time {wall_s:.0f} s.")
    L.append("")
    L += _summary(by_model) + _breakdowns(by_model)
    for m in sorted(by_model):
        L += _failed_cases(by_model[m], m)
    L += _public(public) + NOTES
    return "\n".join(L)


def summary_lines(rows: list[CaseResult]) -> list[str]:
    out = []
    for m, g in sorted(_group(rows, lambda r: r.operator).items()):
        n = len(g)
        ww, nw, wr, nr = review_rates(g)
        out.append(f"model {m}: ours {_pct(sum(r.ours.correct for r in g), n)}, baseline "
                   f"{_pct(sum(r.baseline.correct for r in g), n)}, noise floor "
                   f"{_pct(sum(r.floor_ok for r in g), n)}; review on wrong {_pct(ww, nw)}, on correct "
                   f"{_pct(wr, nr)}")
    return out
