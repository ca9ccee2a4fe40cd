"""The command line: ``smartweldd <command> ...``; ``main(argv) -> int`` is tested directly.

Each command lives in ``smartweldd/commands/<name>.py`` with ``add_arguments(parser)`` and ``run(args) -> int``.
The arguments themselves are defined in :mod:`smartweldd.commands.arguments`, which imports only the standard
library: ``--help`` and argument errors are answered before any command module (and numpy, scipy, zenoh, mcap,
pydantic) is imported, in tens of ms instead of 2 s (issue 10). Keep this module's imports that light too.

Exit codes (smartweldd.errors): 0 ok, 1 replay differs / failure, 2 bad input, 3 infeasible program,
4 controller link error, 130 interrupted.
"""

from __future__ import annotations

import argparse
import gc
import importlib
import sys
from types import ModuleType

# adapters.files imports only the standard library and errors: light enough for --help
from smartweldd.adapters.files import detach_stdout, flush_stdout
from smartweldd.commands.arguments import ADD_ARGUMENTS
from smartweldd.errors import OutputError, SmartweldError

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
    "hmi": "the operator HMI in the browser (HTTP + WebSocket, a Zenoh client of the cell)",
    "certs": "make the TLS certificates of the Zenoh API",
}


def _module(name: str) -> ModuleType:
    return importlib.import_module(_module_name(name))


def _module_name(name: str) -> str:
    return f"smartweldd.commands.{name.replace('-', '_')}"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="smartweldd",
        description="Teach a weld seam to an ABB GoFa by leading it once; smartweldd turns the demonstration "
                    "into a checked ABB program and runs it.",
        epilog="exit codes: 0 ok, 1 replay differs / failure, 2 bad input, 3 infeasible program, "
               "4 controller link error, 130 interrupted",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, help_text in COMMANDS.items():
        ADD_ARGUMENTS[name](sub.add_parser(name, help=help_text, description=help_text))
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    # the imports below create ~10^5 objects and no garbage: collecting during them is 30 ms of CPU (7 %) of
    # every command's start for nothing (issue 10: ``smartweldd process`` no slower than the thesis baseline)
    gc.disable()
    try:
        # imported only now: everything above answers --help and usage errors without the heavy libraries
        module = _module(args.command)
    except ModuleNotFoundError as exc:
        if exc.name != _module_name(args.command):
            raise  # a missing dependency is a broken install, not a missing command: show it as such
        print(f"smartweldd: command {args.command!r} is not available in this build", file=sys.stderr)
        return 1
    finally:
        # the imported modules live as long as the process: frozen, the collector never scans them again, which
        # is another 20-30 ms of CPU (8-10 %) in ``smartweldd process``'s pipeline run
        gc.freeze()
        gc.enable()
    try:
        rc = int(module.run(args))
        flush_stdout()  # a full disk or a closed pipe shows here, not in a traceback at exit
        return rc
    except SmartweldError as exc:
        if isinstance(exc, OutputError):
            detach_stdout()
        print(f"smartweldd {args.command}: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print(f"smartweldd {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
