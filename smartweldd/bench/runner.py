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
    extras: dict[str, Any] = field(default_factory=dict)


def _method(s: CaseScore, runtime: float, oor: bool, error: str | None, speed: float) -> MethodResult:
    return MethodResult(s.correct, s.failed(), s.reasons, s.max_dev_mm, s.deviations_mm, runtime, oor, error,
                        speed)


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
    return _method(s, dt, _joint_limit(rep.problems), err, float(ml.speed_mm_s))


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
                      len(truth["pattern"]), ours, base, fok, fmm)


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


def report_markdown(rows: list[CaseResult], public: list[CaseResult], *, command: str, wall_s: float) -> str:
    n = len(rows)
    ours = [r.ours for r in rows]
    base = [r.baseline for r in rows]
    L: list[str] = ["# Accuracy benchmark", ""]
    L.append(f"Reproduce with `{command}` (`make bench` runs the default). {n} seeded synthetic "
             f"demonstrations from `smartweldd.sim.demo` (calibrated on `../shared/bench-public`, see its "
             f"docstring), scored by `smartweldd.bench.scoring` against every criterion of issue 2's "
             f"\"Correct\". Wall time {wall_s:.0f} s.")
    L.append("")
    L += ["## Summary", "", "| | ours | thesis baseline |", "|---|---|---|"]
    L.append(f"| correct | {_pct(sum(r.correct for r in ours), n)} | "
             f"{_pct(sum(r.correct for r in base), n)} |")
    ex = [r for r in rows if r.skill == "expert"]
    L.append(f"| expert cases correct | {_pct(sum(r.ours.correct for r in ex), len(ex))} | "
             f"{_pct(sum(r.baseline.correct for r in ex), len(ex))} |")
    L.append(f"| programs leaving the joint range | {sum(r.out_of_range for r in ours)} | "
             f"{sum(r.out_of_range for r in base)} |")
    none_o = sum(r.error is not None and not r.error.startswith("infeasible") for r in ours)
    L.append(f"| no program (error / crash) | {none_o} | {sum(r.error is not None for r in base)} |")
    L.append(f"| path deviation p50 / p90 / p99 / max (mm) | {_dev(ours)} | {_dev(base)} |")
    rt_o = np.array([r.runtime_s for r in ours])
    rt_b = np.array([r.runtime_s for r in base])
    L.append(f"| runtime per case mean / max (s) | {rt_o.mean():.2f} / {rt_o.max():.2f} | "
             f"{rt_b.mean():.2f} / {rt_b.max():.2f} |")
    fl = sum(r.floor_ok for r in rows)
    L.append(f"| noise floor (each true primitive fitted alone within 1.0 mm) | {_pct(fl, n)} | |")
    gap = 100.0 * (sum(r.correct for r in ours) - fl) / n if n else 0.0
    L.append(f"| correct minus noise floor (issue 2: within 3 points, aim above) | {gap:+.0f} points | |")
    L.append("")
    for title, key in (("family", lambda r: r.family), ("skill", lambda r: r.skill),
                       ("rate", lambda r: f"{int(r.rate_hz)} Hz"), ("pattern", lambda r: r.pattern)):
        L += [f"## Per {title}", "", f"| {title} | cases | ours | baseline | noise floor |",
              "|---|---|---|---|---|"]
        for k, g in sorted(_group(rows, key).items()):
            L.append(f"| {k} | {len(g)} | {_pct(sum(r.ours.correct for r in g), len(g))} | "
                     f"{_pct(sum(r.baseline.correct for r in g), len(g))} | "
                     f"{_pct(sum(r.floor_ok for r in g), len(g))} |")
        L.append("")
    L += ["## Failures by criterion (cases failing it)", "", "| criterion | ours | baseline |",
          "|---|---|---|"]
    for c in CRITERIA:
        L.append(f"| {c} | {sum(c in r.failed for r in ours)} | {sum(c in r.failed for r in base)} |")
    L.append("")
    bad = sorted((r for r in rows if not r.ours.correct), key=lambda r: -r.ours.max_dev_mm
                 if math.isfinite(r.ours.max_dev_mm) else -1e9)
    L += ["## Our failed cases", ""]
    if not bad:
        L.append("None.")
    else:
        L += ["| case | seed | failed | max dev (mm) | first reasons |", "|---|---|---|---|---|"]
        for r in bad:
            why = "; ".join(r.ours.reasons[:3]).replace("|", "/")
            L.append(f"| {r.name} | {r.seed} | {', '.join(r.ours.failed)} | {r.ours.max_dev_mm:.2f} | "
                     f"{why} |")
    L.append("")
    if public:
        L += ["## bench-public samples (fixtures, not the benchmark)", "",
              "| case | ours | failed | max dev (mm) | baseline | baseline failed | noise floor |",
              "|---|---|---|---|---|---|---|"]
        for r in public:
            L.append(f"| {r.name} | {'correct' if r.ours.correct else 'WRONG'} | "
                     f"{', '.join(r.ours.failed) or '-'} | {r.ours.max_dev_mm:.2f} | "
                     f"{'correct' if r.baseline.correct else 'wrong'} | "
                     f"{', '.join(r.baseline.failed) or '-'} | "
                     f"{'ok' if r.floor_ok else 'no'} ({r.floor_mm:.2f}) |")
        L.append("")
    L += ["## Notes", "",
          "- Cases (`smartweldd.bench.cases`): families rounded_rect, slot, wp2 (S-curve), wp3 (small "
          "features), polygon, lshape, open, kinks, cycled with the skills expert/novice/shaky and "
          "50/100/250 Hz so that the first 72 cases hold every combination; patterns of 1-3 workpieces in "
          "rows or rotated by +-90, 180 deg or an arbitrary angle. The operator model and its calibration "
          "on bench-public are in `smartweldd/sim/demo.py`.",
          "- The noise floor fits each TRUE primitive on its own (least-squares line, geometric circle) to "
          "the moving samples nearest to it and asks for 1.0 mm everywhere along it; it is what a perfect "
          "segmentation with independent fits would reach.",
          "- The thesis baseline (`smartweldd.bench.baseline`) implements Algorithms 3.1-3.3, the Kasa fit, "
          "the speed averaged over all samples, z from the first point and the 3.2.6 orientation rules as "
          "written; the thesis gives no parameter values, ours are in that module. Its program is checked "
          "with the same feasibility check, without the confdata comparison (the thesis had no confdata).",
          "- Deviation percentiles pool the table-plane distance of every 0.25 mm sample of the commanded "
          "weld path (all workpieces) to the true seam.", ""]
    return "\n".join(L)


def summary_lines(rows: list[CaseResult]) -> list[str]:
    n = len(rows)
    return [f"ours {_pct(sum(r.ours.correct for r in rows), n)}, baseline "
            f"{_pct(sum(r.baseline.correct for r in rows), n)}, "
            f"noise floor {_pct(sum(r.floor_ok for r in rows), n)}"]
