"""Timing benchmark for issue 2: ``python -m smartweldd.bench.perf [--runs 5] [--dir /tmp/smartweldd-perf]``.

Measures, and prints as markdown tables (the figures of ``docs/performance.md``):

1. ``smartweldd process`` as a subprocess (interpreter start included) on 60 s-class 250 Hz simulator
   recordings with a three-workpiece pattern: median wall time of ``--runs`` runs;
2. the pipeline alone, without any feasibility simulation: ``extract_seam`` (FK, filtering, segmentation,
   fitting, speed) plus the move list's robtargets for every workpiece under the default plans (thesis 4.2
   alternation: ``seam_variant`` -> ``seam_moves`` -> ``place``, then one :class:`MoveList`); confdata is left
   unset because in this design it is read off the simulation. For comparison also ``build_program`` (the
   same plans plus the one simulation per workpiece that sets confdata, still no planning search and no
   ``check_program``) and the full in-process :func:`process` with its stage timings;
3. linear cost in the duration: ``extract_seam`` and :func:`process` on 1, 5 and 10 min recordings at
   250 Hz. The simulator makes single demonstrations of about a minute, so the long ones are a real
   simulated open-seam demonstration (30 s) played forwards, backwards, forwards, ... (joint-continuous: the
   operator welding back along the seam) and cut at exactly 1, 5 or 10 min.

The stop-press-to-move-list latency of the daemon (issue 4) is ``smartweldd.commands.demo_cycle --bench``.
This is a benchmark, not a test: it reports the load average (the VM's 2 cores are shared) with the figures.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from smartweldd.adapters.pattern_io import load_pattern
from smartweldd.adapters.recording_io import load_recording
from smartweldd.config import Config
from smartweldd.errors import SmartweldError
from smartweldd.movelist import MoveList
from smartweldd.pipeline.extract import extract_seam
from smartweldd.pipeline.pattern import Pattern
from smartweldd.pipeline.process import ProcessInfeasibleError, ProcessResult, process
from smartweldd.pipeline.program import (
    build_program,
    default_plans,
    home_joints,
    place,
    seam_moves,
    seam_variant,
)
from smartweldd.pipeline.recording import Recording, validate_recording
from smartweldd.pipeline.seam import Seam
from smartweldd.sim.demo import make_case

REPO = Path(__file__).resolve().parents[2]

#: (name, family, seed): the 250 Hz demonstrations of item 1 and 2 (about a minute each), pattern "mixed3"
CASES = (("slot1", "slot", 1), ("poly4", "polygon", 4))
#: the demonstration the long recordings of item 3 are tiled from: an open seam (30 s), so that playing it
#: back and forth is a seam welded back along itself with J6 winding back too (a closed seam played back
#: and forth gives overlapping laps that no J6 plan fits, and process() then spends its time searching plans)
LONG_BASE = ("open", 5)
LONG_MIN = (1, 5, 10)


@dataclass(frozen=True)
class CaseFiles:
    name: str
    csv: Path
    pattern: Path
    duration_s: float
    samples: int
    workpieces: int
    rz_deg: tuple[float, ...]


def _write_csv(path: Path, rec: Recording) -> None:
    np.savetxt(path, np.column_stack([rec.t_s, rec.q_deg]), delimiter=",", fmt="%.6f",
               header="t,j1,j2,j3,j4,j5,j6", comments="")


def make_cases(out: Path) -> list[CaseFiles]:
    """Write the simulator's demonstrations (deterministic in family and seed) and their patterns."""
    files = []
    for name, family, seed in CASES:
        c = make_case(family, seed, "novice", 250.0, pattern="mixed3")
        d = out / name
        d.mkdir(parents=True, exist_ok=True)
        _write_csv(d / "demo.csv", c.recording)
        (d / "pattern.json").write_text(json.dumps({"workpieces": c.truth["pattern"]}), encoding="utf-8")
        files.append(CaseFiles(name, d / "demo.csv", d / "pattern.json", c.recording.duration_s,
                               len(c.recording.t_s), len(c.truth["pattern"]),
                               tuple(float(w.get("rz_deg", 0.0)) for w in c.truth["pattern"])))
    return files


def ping_pong(rec: Recording, duration_s: float) -> Recording:
    """``rec`` forwards, backwards, forwards, ... until ``duration_s``, cut there (joint-continuous)."""
    t0 = rec.t_s - rec.t_s[0]
    dt = np.diff(t0)
    ts, qs, t_end, k = [np.zeros(1)], [rec.q_deg[:1]], 0.0, 0
    while t_end < duration_s:
        q = rec.q_deg if k % 2 == 0 else rec.q_deg[::-1]
        steps = dt if k % 2 == 0 else dt[::-1]
        ts.append(t_end + np.cumsum(steps))
        qs.append(q[1:])
        t_end = float(ts[-1][-1])
        k += 1
    t, q = np.concatenate(ts), np.concatenate(qs)
    keep = t <= duration_s + 1e-9
    return validate_recording(t[keep], q[keep], f"ping-pong {rec.source} {duration_s:.0f} s")


def median_s(fn: Callable[[], Any], runs: int, warmup: int = 1) -> tuple[float, Any]:
    """Median wall time (s) of ``runs`` calls after ``warmup``; also the last result."""
    res = None
    for _ in range(warmup):
        res = fn()
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        res = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), res


def subprocess_median(cmd: list[str], runs: int) -> tuple[float, float, float]:
    """(median, min, max) wall time in s of ``cmd`` run ``runs`` times from the repo (exit code must be 0)."""
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        p = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, check=False)
        times.append(time.perf_counter() - t0)
        if p.returncode != 0:
            raise RuntimeError(f"{' '.join(cmd)} exited {p.returncode}: {p.stderr.strip()[-400:]}")
    return statistics.median(times), min(times), max(times)


def moves_only(rec: Recording, pattern: Pattern, cfg: Config) -> MoveList:
    """Item 2's "pipeline alone": extraction and every robtarget of the move list, no simulation at all."""
    model = cfg.robot.model()
    seam = extract_seam(rec, cfg.pipeline, model)
    return robtargets(seam, pattern, cfg)


def robtargets(seam: Seam, pattern: Pattern, cfg: Config) -> MoveList:
    moves = []
    for k, (pose, plan) in enumerate(zip(pattern.workpieces, default_plans(seam, pattern), strict=True)):
        moves += place(seam_moves(seam_variant(seam, plan), cfg, k + 1), pose, seam.origin_mm).moves
    return MoveList(float(seam.speed_mm_s), seam.direction, home_joints(seam, cfg), tuple(moves))


def _process_any(rec: Recording, pattern: Pattern, cfg: Config) -> ProcessResult:
    """process(); an infeasible program still has its timings."""
    try:
        return process(rec, pattern, cfg)
    except ProcessInfeasibleError as exc:
        return exc.result


def pipeline_row(c: CaseFiles, cfg: Config, runs: int) -> str:
    """Item 2 for one case, as a markdown table row (ms)."""
    rec, pattern = load_recording(c.csv), load_pattern(c.pattern)
    model = cfg.robot.model()

    def extract() -> Seam:
        return extract_seam(rec, cfg.pipeline, model)

    def pipeline_alone() -> MoveList:
        return moves_only(rec, pattern, cfg)

    def built() -> MoveList:
        return build_program(extract(), pattern, cfg, model)

    t_ex, _ = median_s(extract, runs)
    t_mv, _ = median_s(pipeline_alone, runs)
    t_bp, _ = median_s(built, runs)
    results = [_process_any(rec, pattern, cfg) for _ in range(runs + 1)][1:]

    def med(key: str) -> float:
        return statistics.median(r.timings[key] for r in results) * 1e3

    return (f"| {c.name}, {c.duration_s:.1f} s, {c.workpieces} wp | {t_ex * 1e3:.0f} | "
            f"**{t_mv * 1e3:.0f}** | {t_bp * 1e3:.0f} | {med('plan_s'):.0f} | {med('check_s'):.0f} | "
            f"{med('total_s'):.0f} | {load()} |")


def load() -> str:
    return "/".join(f"{x:.2f}" for x in os.getloadavg())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m smartweldd.bench.perf", description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5, help="runs per figure (median)")
    ap.add_argument("--dir", default="/tmp/smartweldd-perf", help="where the generated recordings go")
    ap.add_argument("--skip", default="", help="comma-separated items to skip: cli,pipeline,linear")
    args = ap.parse_args(argv)
    skip = set(filter(None, args.skip.split(",")))
    out = Path(args.dir)
    out.mkdir(parents=True, exist_ok=True)
    cfg = Config()
    print(f"load average (1/5/15 min) at start: {load()}", flush=True)
    cases = make_cases(out)

    if "cli" not in skip:
        print("\n### 1. `smartweldd process` (subprocess, interpreter start included), median of "
              f"{args.runs}\n")
        print("| recording (250 Hz) | samples | workpieces (rz) | wall median, s | min-max, s | load |")
        print("|---|---|---|---|---|---|")
        for c in cases:
            cmd = [sys.executable, "-m", "smartweldd", "process", str(c.csv), "--pattern", str(c.pattern),
                   "-o", str(c.csv.parent / "movelist.json")]
            med, lo, hi = subprocess_median(cmd, args.runs)
            rz = ", ".join(f"{r:g}" for r in c.rz_deg)
            print(f"| {c.name}, {c.duration_s:.1f} s | {c.samples} | {c.workpieces} ({rz}) | **{med:.2f}** | "
                  f"{lo:.2f}-{hi:.2f} | {load()} |", flush=True)
        imports = [sys.executable, "-c", "import smartweldd.commands.process"]
        med, lo, hi = subprocess_median(imports, args.runs)
        print(f"| imports only (`python -c \"import smartweldd.commands.process\"`) | - | - | {med:.2f} | "
              f"{lo:.2f}-{hi:.2f} | {load()} |", flush=True)

    if "pipeline" not in skip:
        print(f"\n### 2. The pipeline in process (ms, median of {args.runs} after one warm-up)\n")
        print("| recording | extract_seam | + robtargets of all workpieces (= pipeline alone) | "
              "extract + build_program (1 conf simulation per wp) | process(): plan | check | total | load |")
        print("|---|---|---|---|---|---|---|---|")
        for c in cases:
            print(pipeline_row(c, cfg, args.runs), flush=True)

    if "linear" not in skip:
        fam, seed = LONG_BASE
        long_case = make_case(fam, seed, "novice", 250.0, pattern="mixed3")
        base = long_case.recording
        pattern = Pattern.from_dict({"workpieces": long_case.truth["pattern"]})
        print(f"\n### 3. Cost against duration ({fam} seed {seed}, {base.duration_s:.1f} s at 250 Hz, "
              f"played back and forth; {len(pattern.workpieces)} workpieces; median of {args.runs})\n")
        print("| duration | samples | segments | extract_seam, ms | ms per min | process() total, ms | "
              "ms per min | feasible | load |")
        print("|---|---|---|---|---|---|---|---|---|")
        model = cfg.robot.model()
        for minutes in LONG_MIN:
            rec = ping_pong(base, 60.0 * minutes)
            try:
                t_ex, seam = median_s(partial(extract_seam, rec, cfg.pipeline, model), args.runs)
            except SmartweldError as exc:
                print(f"| {minutes} min | {len(rec.t_s)} | extraction refused: {exc} |")
                continue
            results = [_process_any(rec, pattern, cfg) for _ in range(args.runs)]
            tot = statistics.median(r.timings["total_s"] for r in results) * 1e3
            print(f"| {minutes} min | {len(rec.t_s)} | {len(seam.segments)} | {t_ex * 1e3:.0f} | "
                  f"{t_ex * 1e3 / minutes:.0f} | {tot:.0f} | {tot / minutes:.0f} | "
                  f"{'yes' if results[-1].report.ok else 'no'} | {load()} |", flush=True)
    print(f"\nload average at end: {load()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
