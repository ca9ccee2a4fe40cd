"""Timing benchmark (issues 2 and 10): ``python -m smartweldd.bench.perf [--runs 5] [--only ITEMS|all]``.

By default it runs items 0, 1b, 5 and 4 (the issue-10 figures, about 6 minutes); ``--only all`` runs everything.

Measures, and prints as markdown tables (the figures of ``docs/performance.md``):

0. ``help``: ``smartweldd --help`` wall time (the console script, interpreter start included), median;
1. ``cli``: ``smartweldd process`` as a subprocess on 60 s-class 250 Hz simulator recordings with a
   three-workpiece pattern, and ``ratio``: the same against the thesis baseline as a command
   (:mod:`smartweldd.bench.baseline_cli`), the two runs interleaved in the same run, as a ratio of medians;
2. ``pipeline``: the pipeline in process: ``extract_seam``, the move list's robtargets without any simulation,
   ``build_program``, and the stages of :func:`process`;
3. ``linear``: ``extract_seam`` and :func:`process` on 1, 5 and 10 min recordings at 250 Hz (a real simulated
   open-seam demonstration of 30 s played forwards, backwards, ... and cut);
4. ``latency``: stop press to move list at a Zenoh client, through the whole daemon and the simulated controller
   (:mod:`smartweldd.bench.latency`; fast-forwarded x2.5 until 8 s before each stop press, ``--fast-forward 1``
   for real speed throughout), for every seam family with 3 workpieces (``config/pattern-sim.json``; ``--workpieces
   3,1`` adds one), and ``--long 10`` for a 10-minute open-seam recording. Also split: stop press -> publish
   in the daemon, and how the stop press was processed (``incremental``);
5. ``incremental``: :class:`~smartweldd.pipeline.incremental.IncrementalSession` alone, fed each family's 250 Hz
   demonstration in 0.1 s batches, in CPU time: the snapshots, the end dwell they leave, the stop press.

This is a benchmark, not a test: it reports the load average (the VM's 2 cores are shared) with the figures.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import resource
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
from smartweldd.sim.seams import FAMILIES

REPO = Path(__file__).resolve().parents[2]

#: (name, family, seed): the 250 Hz demonstrations of item 1 and 2 (about a minute each), pattern "mixed3"
CASES = (("slot1", "slot", 1), ("poly4", "polygon", 4))
#: the demonstration the long recordings of item 3 are tiled from: an open seam (30 s), so that playing it
#: back and forth is a seam welded back along itself with J6 winding back too (a closed seam played back
#: and forth gives overlapping laps that no J6 plan fits, and process() then spends its time searching plans)
LONG_BASE = ("open", 5)
LONG_MIN = (1, 5, 10)
#: what ``--only`` / ``--skip`` select
ITEMS = ("help", "cli", "ratio", "pipeline", "linear", "latency", "incremental")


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
    times = [run_timed(cmd)[0] for _ in range(runs)]
    return statistics.median(times), min(times), max(times)


def run_timed(cmd: list[str]) -> tuple[float, float]:
    """(wall, CPU) seconds of one run of ``cmd`` from the repo; CPU is the child's user + system time.

    The CPU time is reported beside the wall time because the VM's 2 cores are shared: at a load average
    of 10 a 0.1 s command takes 0.5-1 s of wall time, while its CPU time barely changes.
    """
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    p = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if p.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} exited {p.returncode}: {p.stderr.strip()[-400:]}")
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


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


def compile_bytecode() -> None:
    """Write the package's bytecode before the commands are timed, as installing it does.

    ``pip install`` of a wheel writes every module's ``.pyc``; this repo runs as an editable install, and where
    ``PYTHONDONTWRITEBYTECODE`` is set (this VM's shells have it) no run writes them, so every timed command
    compiled each of its modules from source: 70-130 ms for the 33 modules of ``smartweldd process``, 40-60
    ms for the baseline's 17, which measured the compiler rather than the command. Both commands of the
    ratio get the same bytecode.
    """
    import compileall

    compileall.compile_dir(str(REPO / "smartweldd"), quiet=1)


def load() -> str:
    return "/".join(f"{x:.2f}" for x in os.getloadavg())


def help_item(runs: int) -> None:
    """Item 0: ``smartweldd --help`` (the console script beside this interpreter, else ``-m smartweldd``)."""
    script = Path(sys.executable).with_name("smartweldd")
    cmd = [str(script), "--help"] if script.exists() else [sys.executable, "-m", "smartweldd", "--help"]
    n = max(runs, 20)
    walls, cpus = zip(*(run_timed(cmd) for _ in range(n)), strict=True)
    print(f"\n### 0. `smartweldd --help`, median of {n}\n")
    print("| command | wall median, ms | min-max, ms | CPU median, ms | load |")
    print("|---|---|---|---|---|")
    print(f"| `{' '.join(Path(c).name if i == 0 else c for i, c in enumerate(cmd))}` | "
          f"**{statistics.median(walls) * 1e3:.0f}** | {min(walls) * 1e3:.0f}-{max(walls) * 1e3:.0f} | "
          f"{statistics.median(cpus) * 1e3:.0f} | {load()} |", flush=True)


def cli_item(cases: list[CaseFiles], runs: int) -> None:
    """Item 1: ``smartweldd process`` as a subprocess, and the imports alone."""
    print("\n### 1. `smartweldd process` (subprocess, interpreter start included), median of "
          f"{runs}\n")
    print("| recording (250 Hz) | samples | workpieces (rz) | wall median, s | min-max, s | load |")
    print("|---|---|---|---|---|---|")
    for c in cases:
        cmd = [sys.executable, "-m", "smartweldd", "process", str(c.csv), "--pattern", str(c.pattern),
               "-o", str(c.csv.parent / "movelist.json")]
        med, lo, hi = subprocess_median(cmd, runs)
        rz = ", ".join(f"{r:g}" for r in c.rz_deg)
        print(f"| {c.name}, {c.duration_s:.1f} s | {c.samples} | {c.workpieces} ({rz}) | **{med:.2f}** | "
              f"{lo:.2f}-{hi:.2f} | {load()} |", flush=True)
    imports = [sys.executable, "-c", "import smartweldd.commands.process"]
    med, lo, hi = subprocess_median(imports, runs)
    print(f"| imports only (`python -c \"import smartweldd.commands.process\"`) | - | - | {med:.2f} | "
          f"{lo:.2f}-{hi:.2f} | {load()} |", flush=True)


def ratio_item(cases: list[CaseFiles], runs: int) -> None:
    """Item 1b: ``smartweldd process`` against the thesis baseline command, interleaved, in the same run."""
    print(f"\n### 1b. `smartweldd process` / thesis baseline (subprocesses, interleaved, median of {runs})\n")
    print("| recording (250 Hz) | workpieces | smartweldd process, wall s | thesis baseline, wall s | "
          "**ratio (wall)** | process, CPU s | baseline, CPU s | ratio (CPU) | load |")
    print("|---|---|---|---|---|---|---|---|---|")
    for c in cases:
        ours = [sys.executable, "-m", "smartweldd", "process", str(c.csv), "--pattern", str(c.pattern),
                "-o", str(c.csv.parent / "movelist.json")]
        base = [sys.executable, "-m", "smartweldd.bench.baseline_cli", str(c.csv), str(c.pattern),
                str(c.csv.parent / "movelist-thesis.json")]
        t_ours, t_base = [], []
        for _ in range(runs):  # interleaved, so a change of load hits both alike
            t_ours.append(run_timed(ours))
            t_base.append(run_timed(base))
        mo, mb = (statistics.median(t[0] for t in ts) for ts in (t_ours, t_base))
        co, cb = (statistics.median(t[1] for t in ts) for ts in (t_ours, t_base))
        print(f"| {c.name}, {c.duration_s:.1f} s | {c.workpieces} | {mo:.2f} | {mb:.2f} | **{mo / mb:.2f}** | "
              f"{co:.2f} | {cb:.2f} | {co / cb:.2f} | {load()} |", flush=True)


def demo_near(family: str, duration_s: float, seeds: range = range(1, 9)) -> tuple[int, Recording]:
    """The simulator's 250 Hz demonstration of ``family`` whose duration is nearest ``duration_s``."""
    best: tuple[float, int, Recording] | None = None
    for seed in seeds:
        rec = make_case(family, seed, "novice", 250.0).recording
        d = abs(rec.duration_s - duration_s)
        if best is None or d < best[0]:
            best = (d, seed, rec)
    assert best is not None
    return best[1], best[2]


def whole_passes(rec: Recording, duration_s: float) -> Recording:
    """:func:`ping_pong` ending with the first whole pass past ``duration_s``: the operator stops at an end of
    the seam and rests there before the stop press, as in every demonstration (not in mid-motion)."""
    n_pass = int(np.ceil(duration_s / rec.duration_s))
    return ping_pong(rec, n_pass * rec.duration_s)


def _incremental(r: Any) -> str:
    mode = r.timings.get("incremental")
    return {2.0: "planned before", 1.0: "end re-fitted", 0.0: "all at the stop"}.get(mode, "batch")


def latency_item(cfg: Config, out: Path, families: list[str], long_min: list[int], workpieces: list[int],
                 fast_forward: float) -> None:
    """Item 4: stop press -> move list at a Zenoh client, daemon and simulated controller."""
    from smartweldd.adapters.logging import configure_logging
    from smartweldd.bench import latency  # zenoh, the daemon and the simulator: only for this item

    configure_logging("console", level=logging.WARNING)

    pattern3 = str(REPO / "config" / "pattern-sim.json")
    cases: list[tuple[str, Recording, str | None]] = []
    for fam in families:
        seed, rec = demo_near(fam, 60.0)
        for n in workpieces:
            cases.append((f"{fam}:{seed}", rec, pattern3 if n == 3 else None))
    fam, seed = LONG_BASE
    base = make_case(fam, seed, "novice", 250.0).recording
    for minutes in long_min:
        rec = whole_passes(base, 60.0 * minutes)
        for n in workpieces:
            cases.append((f"{fam}:{seed} x{minutes} min", rec, pattern3 if n == 3 else None))
    speed = "real speed" if fast_forward == 1.0 else \
        f"x{fast_forward:g} until 8 s before the stop press, then real speed"
    rate = 1000.0 / cfg.link.egm_period_ms if cfg.link.stream == "egm" else cfg.link.stream_rate_hz
    print(f"\n### 4. Stop press -> move list at a Zenoh client (daemon + simulated controller, {cfg.link.stream} "
          f"stream at {rate:g} Hz, {speed}; one run each)\n")
    print("| demonstration | duration, s | samples | workpieces | moves | at the stop | pipeline at the stop, ms "
          "(its CPU) | daemon: press -> publish, ms | **press -> separate client process**, ms | press -> "
          "in-process client, ms | load |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    data = out / "latency"
    data.mkdir(parents=True, exist_ok=True)
    rows = []
    for case in cases:
        r = latency.run(cfg, [case], data, fast_forward=fast_forward)[0]
        rows.append(r)
        cpu = r.timings.get("stop_cpu_s")
        print(f"| {r.name} | {r.duration_s:.1f} | {r.samples} | {r.workpieces} | {r.moves} | {_incremental(r)} | "
              f"{r.pipeline_ms:.0f} ({'-' if cpu is None else f'{cpu * 1e3:.0f}'}) | {r.daemon_ms:.0f} | "
              f"**{r.external_client_ms:.0f}**{'' if r.ok else f' FAILED: {r.failure}'} | "
              f"{r.client_ms:.0f} | {load()} |", flush=True)
    print()
    for n in workpieces:
        for what, key in (("separate client process", "external_client_ms"), ("in-process client", "client_ms")):
            short = [getattr(r, key) for r in rows if r.ok and r.workpieces == n and "min" not in r.name]
            failed = sum(1 for r in rows if not r.ok and r.workpieces == n and "min" not in r.name)
            if short:
                print(f"- {n} workpiece(s), {len(short)} demonstrations of about 60 s, press -> {what}: median "
                      f"**{statistics.median(short):.0f} ms**, worst **{max(short):.0f} ms**"
                      + (f" ({failed} failed)" if failed else ""))
            for minutes in long_min:
                lr = [getattr(r, key) for r in rows if r.ok and r.workpieces == n and f"x{minutes} min" in r.name]
                if lr:
                    print(f"- {n} workpiece(s), {minutes} min, press -> {what}: **{max(lr):.0f} ms**")


def incremental_item(cfg: Config, families: list[str], long_min: list[int] | None = None, *,
                     aside: bool = False) -> None:
    """Item 5: the incremental session on its own, in CPU time (load-independent): the 250 Hz demonstration of
    each family (and ``long_min`` minutes of the tiled open seam) fed in 0.1 s batches as the daemon feeds its
    worker, three workpieces.

    "press -> result (worker timeline)" replays the worker's day on one core: the batches are cut as the
    daemon's feeder cuts them (every 0.1 s, or when the session's look is due, once the worker is free), each
    reaches the worker when its last sample was recorded, the worker runs the jobs one after the other for
    the CPU time each took here, and the stop press (at the last sample) is answered when the finish has run
    after whatever job was still running. That is the stop press latency of a worker that has a core to
    itself, without the hops.

    ``aside``: the copies are planned in a second process as in the daemon's worker
    (:class:`smartweldd.adapters.worker.AsideWorker`); its CPU is not this process's, so the timeline is then
    that of a worker with the second core free for them.
    """
    from smartweldd.daemon.processing import FEED_PERIOD_S, LOOK_MARGIN_S
    from smartweldd.pipeline import process as process_mod
    from smartweldd.pipeline.incremental import IncrementalSession

    if aside:
        from smartweldd.adapters.worker import AsideWorker

        worker = AsideWorker("smartweldd.pipeline.process")
        worker.start()
        if not worker.ready(60.0):
            raise SystemExit("the aside process did not start")
        process_mod._aside = worker
    pattern = load_pattern(REPO / "config" / "pattern-sim.json")
    cases = [(f"{fam}:{seed}", rec) for fam in families for seed, rec in [demo_near(fam, 60.0)]]
    fam, seed = LONG_BASE
    for minutes in long_min or []:
        cases.append((f"{fam}:{seed} x{minutes} min", whole_passes(make_case(fam, seed, "novice", 250.0).recording,
                                                                   60.0 * minutes)))
    print("\n### 5. The incremental session in CPU time (250 Hz, 0.1 s batches, 3 workpieces"
          f"{', every second one planned in an aside process' if aside else ''})\n")
    print("| demonstration | end dwell, s | snapshots | their CPU, ms | last snapshot's CPU, ms | **stop press "
          "CPU**, ms | **press -> result (worker timeline)**, ms | at the stop | `process()` CPU, ms | "
          "same move list | load |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for name, rec in cases:
        held, process_mod._aside = process_mod._aside, None  # the batch result and its CPU: all here
        c0 = time.process_time()
        batch = _process_any(rec, pattern, cfg)
        c_batch = time.process_time() - c0
        process_mod._aside = held
        s = IncrementalSession(cfg, pattern)
        t = rec.t_s
        last_cpu, c_snap, free_at, n = 0.0, 0.0, -np.inf, 0
        while n < len(t):
            # the daemon's feeder: the samples recorded by the next tick (0.1 s), or by the look the session
            # asked for, taken once the worker is free again
            due = float(t[n - 1]) + min(FEED_PERIOD_S, s.next_look_s + LOOK_MARGIN_S) if n else \
                float(t[0]) + FEED_PERIOD_S
            m = max(n + 1, int(np.searchsorted(t, max(due, free_at), side="right")))
            c0 = time.process_time()
            took = s.add(t[n:m], rec.q_deg[n:m])
            cpu = time.process_time() - c0
            free_at = max(free_at, float(t[m - 1])) + cpu
            n = m
            if took:
                last_cpu = cpu
                c_snap += cpu
        c0 = time.process_time()
        try:
            got = s.finish(rec)
        except ProcessInfeasibleError as exc:
            got = exc.result
        c_finish = time.process_time() - c0
        press = float(rec.t_s[-1])
        answered = max(free_at, press) + c_finish
        full = _track_of(rec, cfg)
        dwell = float(rec.t_s[-1] - full.t_s[full.last_moving])
        same = got.movelist.to_dict() == batch.movelist.to_dict()
        print(f"| {name} | {dwell:.2f} | {s.snapshots} | {c_snap * 1e3:.0f} | {last_cpu * 1e3:.0f} | "
              f"**{got.timings.get('stop_cpu_s', float('nan')) * 1e3:.0f}** | **{(answered - press) * 1e3:.0f}** | "
              f"{_incremental(got)} | {c_batch * 1e3:.0f} | {'yes' if same else 'NO'} | {load()} |", flush=True)


def _track_of(rec: Recording, cfg: Config) -> Any:
    from smartweldd.pipeline.extract import track_tool
    from smartweldd.pipeline.tuning import tuning_from_config

    return track_tool(rec, tuning_from_config(cfg.pipeline), cfg.robot.model())


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m smartweldd.bench.perf", description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5, help="runs per figure (median)")
    ap.add_argument("--dir", default="/tmp/smartweldd-perf", help="where the generated recordings go")
    ap.add_argument("--skip", default="", help="comma-separated items to skip: " + ",".join(ITEMS))
    ap.add_argument("--only", default="help,ratio,incremental,latency",
                    help="comma-separated items to run, 'all' for every one (default: help,ratio,incremental,"
                         "latency, the figures issue 10 asks for, about 6 min)")
    ap.add_argument("--families", default=",".join(FAMILIES), help="latency: seam families (default: all)")
    ap.add_argument("--long", default="", help="latency: long demonstrations, minutes, e.g. 10 (default none)")
    ap.add_argument("--workpieces", default="3", help="latency: 1 and/or 3 workpieces (default 3)")
    ap.add_argument("--fast-forward", type=float, default=2.5,
                    help="latency: stream this many times faster than real time until 8 s before each stop "
                         "press (1 = real speed throughout; at most 2.5; socket stream only)")
    ap.add_argument("--aside", action="store_true",
                    help="incremental: plan every second workpiece in a second process, as the daemon does")
    ap.add_argument("--stream", choices=("socket", "egm"), default="socket",
                    help="latency: the joint stream the daemon records: the socket stream (100 Hz) or EGM "
                         "(250 Hz; real speed throughout, about 10 min)")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    skip = set(filter(None, args.skip.split(",")))
    if args.only != "all":
        skip |= set(ITEMS) - set(args.only.split(","))
    out = Path(args.dir)
    out.mkdir(parents=True, exist_ok=True)
    cfg = Config()
    print(f"load average (1/5/15 min) at start: {load()}", flush=True)
    cases = make_cases(out)
    if {"help", "cli", "ratio"} - skip:
        compile_bytecode()
    if "help" not in skip:
        help_item(args.runs)

    if "cli" not in skip:
        cli_item(cases, args.runs)

    if "ratio" not in skip:
        ratio_item(cases, args.runs)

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
    if "incremental" not in skip:
        incremental_item(cfg, [f for f in args.families.split(",") if f], [int(x) for x in args.long.split(",") if x],
                         aside=args.aside)
    if "latency" not in skip:
        ff = args.fast_forward
        if args.stream == "egm":  # the sim's EGM sample is one per servo tick: no fast-forward
            cfg = cfg.model_copy(update={"link": cfg.link.model_copy(update={"stream": "egm",
                                                                             "egm_bind": "127.0.0.1"})})
            ff = 1.0
        latency_item(cfg, out, [f for f in args.families.split(",") if f],
                     [int(x) for x in args.long.split(",") if x], [int(x) for x in args.workpieces.split(",")], ff)
    print(f"\nload average at end: {load()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
