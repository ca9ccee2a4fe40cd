"""``smartweldd plot DEMO.mcap|DEMO.csv|MOVELIST.json [-o out.png]``: draw a demonstration or a move list.

Without ``-o`` it writes one PNG per picture next to the input (``<name>.path.png``, ``.trajectory.png``,
``.workpieces.png``, ``.speed.png``, ``.j6.png``), the same files the daemon writes after processing; with
``-o`` it writes all pictures on one sheet. A move list alone gives the trajectory, the workpieces and J6
(from the feasibility simulation); a recording (MCAP, or CSV which is processed first) adds the recorded vs
filtered path and the speed with the dwell. matplotlib is the optional extra ``plot`` (exit 2 without it).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from smartweldd.commands.arguments import plot_arguments as add_arguments  # noqa: F401  (the parser)
from smartweldd.config import load_config
from smartweldd.diagnostics import plots
from smartweldd.errors import BadInputError
from smartweldd.movelist import MoveList


def run(args: argparse.Namespace) -> int:
    src = Path(args.input)
    if not src.is_file():
        raise BadInputError("no such file", path=str(src))
    name = src.name.lower()
    plots.pyplot()  # before any work: without matplotlib this is a clear exit 2, not a traceback at the end
    if name.endswith((".mcap", ".mcap.part")):
        data = plots.plot_data_for_demo(src, config_path=args.config)
    else:
        cfg = load_config(args.config)
        if name.endswith(".json"):
            data = plots.plot_data_for_movelist(MoveList.load(src), cfg, title=str(src))
        elif name.endswith(".csv"):
            from smartweldd.adapters.pattern_io import load_pattern
            from smartweldd.adapters.recording_io import load_csv
            from smartweldd.pipeline.process import process

            result = process(load_csv(src), load_pattern(args.pattern), cfg)
            data = plots.plot_data_for_movelist(result.movelist, cfg, title=str(src),
                                                diagnostics=result.seam.diagnostics)
        else:
            raise BadInputError("cannot plot this file: expected .mcap, .mcap.part, .csv or .json",
                                path=str(src))
    if args.output:
        written = [plots.write_sheet(data, args.output)]
    else:
        written = plots.write_plots(data, src.parent, plots.stem_of(src))
    for p in written:
        print(p)
    if not written:
        print(f"smartweldd plot: nothing to draw in {src}", file=sys.stderr)
        return 1
    return 0
