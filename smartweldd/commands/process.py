"""``smartweldd process DEMO.csv|DEMO.mcap [--pattern PATTERN.json] [-o MOVELIST.json] [--config FILE]``.

Turns one demonstration into a checked move list for every workpiece of the pattern. The move list goes
to ``-o`` (written to a temporary file in the same folder and renamed over the target, so a reader never
sees half a file) or to stdout; a one-screen summary goes to stderr, followed by one ``review: workpiece W
move K: reason`` line per entry of the move list's ``review`` (the engine's doubts; still exit 0). Exit codes:
0 ok, 2 bad input (recording, including joints outside the configured limits, pattern, config, output folder;
nothing is written), 3 infeasible program (the reasons name the move and the joint; nothing is written).
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from pathlib import Path

from smartweldd.adapters.files import write_stdout, write_text_atomic
from smartweldd.adapters.pattern_io import load_pattern
from smartweldd.adapters.recording_io import load_recording
from smartweldd.commands.arguments import process_arguments as add_arguments  # noqa: F401  (the parser)
from smartweldd.config import Config, load_config
from smartweldd.errors import BadInputError
from smartweldd.pipeline.pattern import Pattern
from smartweldd.pipeline.process import ProcessInfeasibleError, ProcessResult, process
from smartweldd.pipeline.recording import check_joint_limits


def summary(res: ProcessResult, pattern: Pattern, cfg: Config, source: str) -> str:
    """The one-screen report: seam, moves by kind, speed, direction, each workpiece's plan, feasibility."""
    s, ml, rep = res.seam, res.movelist, res.report
    kinds = Counter(m.kind for m in ml.moves)
    segs = Counter(g.kind for g in s.segments)
    corners = sum(s.corner_after[: len(s.segments) - (0 if s.closed else 1)])
    lines = [
        f"process: {source} -> {len(ml.moves)} moves for {len(ml.workpieces)} workpiece(s) "
        f"in {res.timings.get('total_s', 0.0):.2f} s",
        f"  seam: {'closed' if s.closed else 'open'}, direction {s.direction or '-'}, "
        f"{segs.get('line', 0)} line(s), {segs.get('arc', 0)} arc(s), {corners} corner(s), "
        f"z {s.z_mm:.1f} mm",
        f"  speed: {ml.speed_mm_s:.2f} mm/s   moves: " + ", ".join(f"{kinds.get(k, 0)} {k}"
                                                            for k in ("MoveL", "MoveC", "MoveJ")),
    ]
    plans = {int(p["workpiece"]): p for p in ml.extras.get("plan", [])}
    for k, pose in enumerate(pattern.workpieces, start=1):
        p = plans.get(k, {})
        j6 = rep.j6_range_by_workpiece.get(k)
        j6s = f"J6 {j6[0]:.0f}..{j6[1]:.0f} deg" if j6 else "J6 -"
        lines.append(
            f"  workpiece {k}: at ({pose.x_mm:.1f}, {pose.y_mm:.1f}) mm rz {pose.rz_deg:.0f} deg; "
            f"{'backward' if p.get('reversed') else 'forward'}, start segment {p.get('start_segment', 0)}, "
            f"torch turn {p.get('torch_turn_deg', 0.0):.0f} deg, J6 branch {p.get('j6_branch', '-')}; {j6s}")
    lo, hi = cfg.robot.joint_min_deg[5], cfg.robot.joint_max_deg[5]
    # the problems themselves follow in the error message (exit 3), each naming the move and the joint
    lines.append(f"  feasibility: {rep.summary()} (J6 limits {lo:.0f}..{hi:.0f})")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    cfg = load_config(args.config)
    out = Path(args.output) if args.output and args.output != "-" else None
    if out is not None and not out.parent.is_dir():
        raise BadInputError("output folder does not exist", path=str(out))
    rec = load_recording(args.recording)
    # before any heavy work: a recording in the wrong unit must be refused naming the joint, not after minutes
    check_joint_limits(rec, cfg.robot.joint_min_deg, cfg.robot.joint_max_deg)
    pattern = load_pattern(args.pattern)
    try:
        res = process(rec, pattern, cfg)
    except ProcessInfeasibleError as exc:
        print(summary(exc.result, pattern, cfg, args.recording), file=sys.stderr)
        raise
    text = res.movelist.to_json() + "\n"
    if out is None:
        write_stdout(text)
    else:
        try:
            write_text_atomic(out, text)
        except OSError as exc:
            raise BadInputError(f"cannot write the move list: {exc.strerror}", path=str(out)) from exc
    print(summary(res, pattern, cfg, args.recording), file=sys.stderr)
    if out is not None:
        print(f"  wrote {out}", file=sys.stderr)
    # the confidence verdict: the program is written either way, the operator is told where to look
    for r in res.movelist.review:
        print(r.line(), file=sys.stderr)
    return 0
