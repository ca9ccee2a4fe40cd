"""Every command's arguments, in one module that imports nothing heavy.

``smartweldd --help``, ``smartweldd process --help`` and every argument error are answered from here alone, so
they take a few tens of ms instead of the 2 s that importing numpy, scipy, zenoh, mcap and pydantic costs on the
cell PC (issue 10). The command modules (``smartweldd/commands/<name>.py``) re-export their function as
``add_arguments`` and are imported only once the arguments parsed. Keep this module free of any import beyond
the standard library.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path

#: bench: the shared public benchmark folder next to the repository, scored when present
DEFAULT_PUBLIC = Path(__file__).resolve().parents[3] / "shared" / "bench-public"


def bench_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--cases", type=int, default=120, help="number of seeded cases (default 120)")
    p.add_argument("--seed", type=int, default=1, help="run seed: the same seed gives the same cases")
    # the operator models of smartweldd.sim.demo.OPERATORS (spelt out: this module imports no numpy)
    p.add_argument("--models", nargs="+", default=["A", "B"], choices=["A", "B"],
                   help="operator models to run (default both; B is the held-out check)")
    p.add_argument("--jobs", type=int, default=2, help="worker processes (at most 2)")
    p.add_argument("--out", default="docs/accuracy.md", help="markdown report to write ('-' for none)")
    p.add_argument("--public", default=str(DEFAULT_PUBLIC),
                   help="bench-public folder to score as well, if present ('' to skip)")
    p.add_argument("--config", default=None, help="config file (default: built-in defaults)")
    p.add_argument("--quiet", action="store_true", help="no per-case progress on stderr")
    p.add_argument("--only", nargs="+", default=None, metavar="NAME",
                   help="run only the cases whose names start with these prefixes")
    # the skills of smartweldd.bench.cases.SKILLS (spelt out: this module imports no numpy)
    p.add_argument("--skills", nargs="+", default=None, choices=["expert", "novice", "shaky"],
                   help="run only the cases of these operator skills (e.g. --skills shaky)")
    p.add_argument("--export", default=None, metavar="DIR", help="write the cases as folders, do not score")


def export_rapid_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("movelist", metavar="MOVELIST.json", help="a move list from `smartweldd process`")
    parser.add_argument("-o", "--output", metavar="WELD.mod", help="the module to write (default: stdout)")
    parser.add_argument("--module", help="RAPID module name (default: the output stem, or SmartWeldProgram)")
    parser.add_argument("--config", help="config file (travel speed, tool); defaults apply without it")
    parser.add_argument("--travel-speed", type=float, metavar="MM_S",
                        help="approach/depart/homing speed (default: workspace.travel_speed_mm_s)")


def inspect_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("demo", help="a demonstration file (.mcap, or .mcap.part of an unfinished one)")
    parser.add_argument("--events", type=int, default=8, help="list at most this many events of each kind")


def plot_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("input", help="a demonstration (.mcap, .mcap.part, .csv) or a move list (.json)")
    parser.add_argument("-o", "--output", help="write every picture on one sheet to this PNG")
    parser.add_argument("--config", help="config file (robot model, limits, pipeline parameters)")
    parser.add_argument("--pattern", help="pattern JSON for a CSV recording (default: one workpiece)")


def process_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recording", metavar="DEMO.csv|DEMO.mcap", help="the demonstration recording")
    parser.add_argument("--pattern", metavar="PATTERN.json",
                        help="workpieces to weld (default: the demonstrated one only)")
    parser.add_argument("-o", "--output", metavar="MOVELIST.json", help="where to write (default: stdout)")
    parser.add_argument("--config", metavar="FILE", help="config file (defaults apply without it)")


def replay_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("demo", help="a demonstration file written by the daemon (.mcap or .mcap.part)")
    parser.add_argument("--config", help="use this config instead of the one recorded in the file")
    parser.add_argument("--param", action="append", default=[], metavar="KEY=VALUE",
                        help="override one config key, e.g. pipeline.filter_window_s=0.5 (repeatable)")
    parser.add_argument("--tol-mm", type=float, default=0.1, help="position tolerance (default 0.1 mm)")
    parser.add_argument("--tol-deg", type=float, default=0.1, help="orientation tolerance (default 0.1 deg)")
    parser.add_argument("-o", "--output", help="also write the reprocessed move list to this JSON file")
    pub = parser.add_argument_group("playback over Zenoh")
    pub.add_argument("--publish", action="store_true", help="play the recording back over Zenoh")
    pub.add_argument("--rate", type=float, default=1.0, help="playback speed factor (default 1 = real time)")
    pub.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                     help="listen on this Zenoh endpoint, e.g. tcp/127.0.0.1:7447 (repeatable)")
    pub.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                     help="connect to this Zenoh router/peer (repeatable)")
    pub.add_argument("--cell-id", help="publish as this cell (default: the cell recorded in the file)")
    pub.add_argument("--wait-hmi", type=float, default=5.0, metavar="S",
                     help="wait at most S seconds for a subscriber before playing (default 5)")
    pub.add_argument("--hold", type=float, default=1.0,
                     help="keep answering get_status/get_movelist this many seconds after the end")


def run_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", metavar="FILE", help="config file (config/smartweldd.toml documents it)")


def sim_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", metavar="FILE", help="config file (link ports, sim section, robot)")
    parser.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    parser.add_argument("--command-port", type=int, metavar="PORT", help="link.command_port (0: any free)")
    parser.add_argument("--stream-port", type=int, metavar="PORT", help="link.stream_port (0: any free)")
    parser.add_argument("--speed-factor", type=float, metavar="X", help="override sim.speed_factor")
    parser.add_argument("--recording", metavar="FILE", help="override sim.recording (CSV or MCAP)")
    parser.add_argument("--no-scenario", action="store_true", help="no scripted operator")
    parser.add_argument("--duration", type=float, metavar="S", help="stop after S seconds (default: never)")


def watch_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--connect", action="append", metavar="ENDPOINT",
                        help="Zenoh endpoint of the daemon or the plant router (repeatable; default "
                             "tcp/127.0.0.1:7447)")
    parser.add_argument("--cell", default="cell1", help="cell id to watch (default cell1)")
    parser.add_argument("--prefix", default="smartweld", help="Zenoh key prefix (default smartweld)")
    parser.add_argument("--timeout", type=float, default=3.0, help="seconds to wait for a command's answer")
    login = parser.add_argument_group("logging in (docs/security.md)")
    login.add_argument("--config", metavar="FILE", help="a client profile (config/operator.toml, "
                       "config/viewer.toml): its [zenoh] connect, certificate and user; options below override it")
    login.add_argument("--ca", metavar="PEM", help="the CA that signed the daemon's certificate (tls/ endpoints)")
    login.add_argument("--cert", metavar="PEM", help="our certificate (mutual TLS; its CN is our identity)")
    login.add_argument("--key", metavar="PEM", help="the private key of --cert")
    login.add_argument("--user", help="user name (user/password login)")
    login.add_argument("--password-file", metavar="FILE", help="a file whose first line is the password")


def certs_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("out", metavar="DIR", type=Path, help="where the CA and the certificates go")
    parser.add_argument("--daemon-host", action="append", default=[], metavar="HOST",
                        help="a name or address HMIs use to reach the daemon (repeatable; localhost and "
                             "127.0.0.1 are always included)")
    parser.add_argument("--operator", action="append", default=[], metavar="NAME", help="an operator identity")
    parser.add_argument("--viewer", action="append", default=[], metavar="NAME", help="a viewer identity")
    parser.add_argument("--stopper", action="append", default=[], metavar="NAME",
                        help="an identity that may only abort")


def hmi_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", metavar="FILE", help="the cell's config (the daemon's); default: built-in")
    parser.add_argument("--host", help="bind this address instead of hmi.host")
    parser.add_argument("--port", type=int, help="listen on this port instead of hmi.port")


#: command name -> the function that adds its arguments to its subparser
ADD_ARGUMENTS: dict[str, Callable[[argparse.ArgumentParser], None]] = {
    "bench": bench_arguments,
    "export-rapid": export_rapid_arguments,
    "inspect": inspect_arguments,
    "plot": plot_arguments,
    "process": process_arguments,
    "replay": replay_arguments,
    "run": run_arguments,
    "sim": sim_arguments,
    "watch": watch_arguments,
    "hmi": hmi_arguments,
    "certs": certs_arguments,
}
