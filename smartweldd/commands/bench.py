"""``smartweldd bench``: the accuracy benchmark (issue 2 item 9); writes docs/accuracy.md.

    smartweldd bench [--cases N] [--seed S] [--jobs J] [--out docs/accuracy.md] [--public DIR] [--config FILE]

Prints the markdown table to stdout and writes it to ``--out``. Exit code 0 always when the benchmark ran
(the numbers are the result); 2 for bad arguments or config.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from smartweldd.bench.cases import case_specs
from smartweldd.bench.runner import CaseResult, report_markdown, run_cases, run_public, summary_lines
from smartweldd.config import load_config
from smartweldd.errors import BadInputError

DEFAULT_PUBLIC = Path(__file__).resolve().parents[3] / "shared" / "bench-public"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--cases", type=int, default=120, help="number of seeded cases (default 120)")
    p.add_argument("--seed", type=int, default=1, help="run seed: the same seed gives the same cases")
    p.add_argument("--jobs", type=int, default=2, help="worker processes (at most 2)")
    p.add_argument("--out", default="docs/accuracy.md", help="markdown report to write ('-' for none)")
    p.add_argument("--public", default=str(DEFAULT_PUBLIC),
                   help="bench-public folder to score as well, if present ('' to skip)")
    p.add_argument("--config", default=None, help="config file (default: built-in defaults)")
    p.add_argument("--quiet", action="store_true", help="no per-case progress on stderr")


def run(args: argparse.Namespace) -> int:
    if args.cases < 1:
        raise BadInputError(f"--cases must be at least 1, got {args.cases}")
    cfg = load_config(args.config)
    specs = case_specs(args.cases, args.seed)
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
    md = report_markdown(rows, public, command=cmd, wall_s=wall)
    print(md)
    for line in summary_lines(rows):
        print(line, file=sys.stderr)
    if args.out and args.out != "-":
        out = Path(args.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_suffix(out.suffix + ".part")
        tmp.write_text(md, encoding="utf-8")
        tmp.replace(out)
    return 0
