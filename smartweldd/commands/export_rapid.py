"""``smartweldd export-rapid MOVELIST.json [-o WELD.mod]``: a standalone RAPID module for the controller.

The module name is the output file's stem made into a RAPID identifier (``--module`` overrides it). The
travel speed and the torch TCP come from the config (``workspace.travel_speed_mm_s``, ``robot.tool_mm``). Bad
input exits 2 with the file and key named, and nothing is written: the text is complete before the file is
touched, and it is written to a temporary file in the same folder and renamed over the target.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from smartweldd.adapters.files import write_text_atomic
from smartweldd.adapters.rapid_export import TorchTool, export_module, rapid_name
from smartweldd.commands.arguments import export_rapid_arguments as add_arguments  # noqa: F401  (the parser)
from smartweldd.config import load_config
from smartweldd.errors import BadInputError
from smartweldd.movelist import MoveList


def run(args: argparse.Namespace) -> int:
    cfg = load_config(args.config)
    ml = MoveList.load(args.movelist)
    out = Path(args.output) if args.output and args.output != "-" else None
    module = args.module or (rapid_name(out.stem) if out is not None else "SmartWeldProgram")
    travel = cfg.workspace.travel_speed_mm_s if args.travel_speed is None else args.travel_speed
    try:
        text = export_module(ml, module_name=module, travel_speed_mm_s=travel,
                             tool=TorchTool(tcp_mm=cfg.robot.tool_mm), source=Path(args.movelist).name)
    except ValueError as exc:
        raise BadInputError(str(exc)) from exc
    if out is None:
        sys.stdout.write(text)
        return 0
    if not out.parent.is_dir():
        raise BadInputError("output folder does not exist", path=str(out))
    write_text_atomic(out, text, encoding="ascii")
    n = len(ml.moves)
    print(f"export-rapid: wrote {out} (module {module}, {n} moves, {len(ml.workpieces)} workpiece(s))",
          file=sys.stderr)
    return 0
