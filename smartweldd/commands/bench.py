"""``smartweldd bench``: the accuracy benchmark (issue 2 item 9); writes docs/accuracy.md.

    smartweldd bench [--cases N] [--seed S] [--models A B] [--jobs J] [--out docs/accuracy.md]
                     [--public DIR] [--config FILE] [--only NAME...] [--skills SKILL...] [--export DIR]

``--cases N`` cases per operator model (A, calibrated on bench-public; B, the held-out model).
Prints the markdown table to stdout and writes it to ``--out``. ``--only b114 b080`` runs just the cases
whose names start with those prefixes (same seeds, so a failure reproduces alone); ``--skills shaky`` runs
just the cases of those operator skills (expert, novice, shaky), a quick check where the failures are;
``--export DIR`` writes
every case as a bench-public style folder (demo.csv, pattern.json, truth.json) for ``smartweldd process``
and does not score. Exit code 0 whenever the benchmark ran (the numbers are the result); 2 for bad
arguments or config.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from smartweldd.bench.cases import build_case, case_specs
from smartweldd.bench.runner import CaseResult, report_markdown, run_cases, run_public, summary_lines
from smartweldd.bench.transport import carry_section
from smartweldd.commands.arguments import bench_arguments as add_arguments  # noqa: F401  (the parser)
from smartweldd.config import load_config
from smartweldd.errors import BadInputError
from smartweldd.sim.demo import OPERATORS, Case


def export_case(case: Case, folder: Path) -> Path:
    """Write a case like a bench-public folder: demo.csv (t, j1..j6, v1..v6), pattern.json, truth.json."""
    folder.mkdir(parents=True, exist_ok=True)
    rec = case.recording
    v = np.gradient(rec.q_deg, rec.t_s, axis=0)
    data = np.column_stack([rec.t_s, rec.q_deg, v])
    header = "t,j1,j2,j3,j4,j5,j6,v1,v2,v3,v4,v5,v6"
    np.savetxt(folder / "demo.csv", data, delimiter=",", header=header, comments="",
               fmt=["%.4f"] + ["%.5f"] * 6 + ["%.4f"] * 6)
    (folder / "pattern.json").write_text(json.dumps({"workpieces": case.truth["pattern"]}, indent=1))
    (folder / "truth.json").write_text(json.dumps(case.truth, indent=1))
    return folder


def run(args: argparse.Namespace) -> int:
    if args.cases < 1:
        raise BadInputError(f"--cases must be at least 1, got {args.cases}")
    cfg = load_config(args.config)
    specs = [s for m in args.models for s in case_specs(args.cases, args.seed, m)]
    if args.only:
        specs = [s for s in specs if any(s.name.startswith(p) for p in args.only)]
        if not specs:
            raise BadInputError(f"no case name starts with {' or '.join(args.only)}")
    if args.skills:
        specs = [s for s in specs if s.skill in args.skills]
    if args.export:
        for s in specs:
            d = export_case(build_case(s), Path(args.export) / s.name)
            print(d, file=sys.stderr)
        return 0
    t0 = time.perf_counter()

    def progress(i: int, n: int, r: CaseResult) -> None:
        if not args.quiet:
            mark = "ok " if r.ours.correct else "BAD"
            print(f"[{i:3d}/{n}] {mark} {r.name}  ours {','.join(r.ours.failed) or '-'}  "
                  f"baseline {'ok' if r.baseline.correct else 'bad'}", file=sys.stderr, flush=True)

    rows = run_cases(specs, cfg, jobs=args.jobs, progress=progress)
    public = []
    if args.public and Path(args.public).is_dir():
        public = run_public(Path(args.public), cfg)
    wall = time.perf_counter() - t0
    cmd = f"smartweldd bench --cases {args.cases} --seed {args.seed} --jobs {args.jobs}"
    if list(args.models) != list(OPERATORS):
        cmd += " --models " + " ".join(args.models)
    if args.only:
        cmd += " --only " + " ".join(args.only)
    if args.skills:
        cmd += " --skills " + " ".join(args.skills)
    md = report_markdown(rows, public, command=cmd, wall_s=wall)
    print(md)
    for line in summary_lines(rows):
        print(line, file=sys.stderr)
    if args.out and args.out != "-":
        out = Path(args.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_suffix(out.suffix + ".part")
        if out.exists():  # bench.transport's section is measured separately: keep it
            md = carry_section(out.read_text(encoding="utf-8"), md)
        tmp.write_text(md, encoding="utf-8")
        tmp.replace(out)
    return 0
