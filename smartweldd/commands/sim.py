"""``smartweldd sim --config FILE``: run the simulated controller until SIGINT/SIGTERM.

It listens on ``link.command_port`` and ``link.stream_port`` of the config (``--command-port`` and
``--stream-port`` override them; 0 picks free ports, which are printed) on 127.0.0.1 unless ``--host`` says
otherwise, and plays the scripted operator (thesis 3.1) over ``sim.recording`` (CSV or MCAP) or a synthetic
``sim.family`` demonstration, starting when the daemon starts the joint stream.
``--no-scenario`` keeps the arm still.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import signal
import sys

from smartweldd.adapters.recording_io import load_recording
from smartweldd.commands.arguments import sim_arguments as add_arguments  # noqa: F401  (the parser)
from smartweldd.config import Config, load_config
from smartweldd.sim.controller import SimController
from smartweldd.sim.scenario import Scenario


def scenario_from(cfg: Config, recording: str | None = None) -> Scenario:
    """The scripted operator over ``recording`` / ``sim.recording``, else a synthetic ``sim.family`` demo."""
    path = recording or cfg.sim.recording
    if path:
        return Scenario(load_recording(path))
    from smartweldd.sim.demo import demo_for_scenario  # numpy-heavy; only when a synthetic demo is wanted

    return Scenario(demo_for_scenario(cfg.sim.family, cfg.sim.seed, rate_hz=250.0))


async def serve(sim: SimController, duration_s: float | None) -> None:
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, stop.set)
    async with sim:
        cmd, st = sim.ports
        print(f"smartweldd sim: listening on {sim.host} command port {cmd}, stream port {st} "
              f"(speed factor {sim.speed_factor:g}, scenario {'on' if sim.scenario else 'off'})", flush=True)
        with contextlib.suppress(TimeoutError):
            async with asyncio.timeout(duration_s):
                await stop.wait()
    print(f"smartweldd sim: stopped after {sim.log.connections} connection(s), "
          f"{sim.log.samples_sent} joint samples sent", flush=True)


def run(args: argparse.Namespace) -> int:
    cfg = load_config(args.config)
    ports = (cfg.link.command_port if args.command_port is None else args.command_port,
             cfg.link.stream_port if args.stream_port is None else args.stream_port)
    scenario = None if args.no_scenario else scenario_from(cfg, args.recording)
    sim = SimController(cfg, scenario, host=args.host, ports=ports, speed_factor=args.speed_factor)
    try:
        asyncio.run(serve(sim, args.duration))
    except OSError as exc:
        print(f"smartweldd sim: cannot listen on {args.host} ports {ports}: {exc.strerror}", file=sys.stderr)
        return 4
    return 0
