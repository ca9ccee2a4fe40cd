"""The command line: ``smartweldd <command> ...``; ``main(argv) -> int`` is tested directly.

Each command lives in ``smartweldd/commands/<name>.py`` with ``add_arguments(parser)`` and ``run(args) -> int``.
Exit codes (smartweldd.errors): 0 ok, 1 replay differs / failure, 2 bad input, 3 infeasible program,
4 controller link error, 130 interrupted.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from smartweldd.errors import SmartweldError

COMMANDS = {
    "run": "run the cell daemon",
    "sim": "run the simulated controller",
    "process": "turn a demonstration into a checked move list",
    "bench": "run the accuracy benchmark",
    "replay": "reprocess a recorded demonstration and compare",
    "plot": "draw a demonstration or a move list",
    "export-rapid": "write a standalone RAPID module from a move list",
    "inspect": "summarise an MCAP recording",
    "watch": "terminal HMI over Zenoh",
}


def _module(name: str):  # type: ignore[no-untyped-def]
    return importlib.import_module(f"smartweldd.commands.{name.replace('-', '_')}")


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="smartweldd",
        description="Teach a weld seam to an ABB GoFa by leading it once; smartweldd turns the demonstration "
                    "into a checked ABB program and runs it.",
        epilog="exit codes: 0 ok, 1 replay differs / failure, 2 bad input, 3 infeasible program, "
               "4 controller link error, 130 interrupted",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, help_text in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        if only is None or only == name:
            try:
                _module(name).add_arguments(p)
            except ModuleNotFoundError:
                p.set_defaults(_missing=True)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    only = argv[0] if argv and argv[0] in COMMANDS else None
    args = build_parser(only).parse_args(argv)
    if getattr(args, "_missing", False):
        print(f"smartweldd: command {args.command!r} is not available in this build", file=sys.stderr)
        return 1
    try:
        return int(_module(args.command).run(args))
    except SmartweldError as exc:
        print(f"smartweldd {args.command}: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print(f"smartweldd {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
