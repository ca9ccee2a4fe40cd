"""``smartweldd run --config FILE``: the always-on cell daemon (docs/daemon.md).

SIGTERM and SIGINT stop it gracefully within ``daemon.shutdown_timeout_s`` (motion aborted, MCAP finished).
Exit codes: 0 stopped cleanly, 2 bad config (including a ``data_dir`` that is a file or not writable), 4 the
controller link or Zenoh could not be used.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import signal
from pathlib import Path

from smartweldd.adapters.files import check_writable_dir
from smartweldd.adapters.logging import configure_logging
from smartweldd.commands.arguments import run_arguments as add_arguments  # noqa: F401  (the parser)
from smartweldd.config import load_config
from smartweldd.daemon import Daemon, check_config


async def serve(daemon: Daemon) -> None:
    """Run ``daemon`` until SIGTERM or SIGINT."""
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, stop.set)
    try:
        await daemon.run(stop.wait)
    finally:
        for sig in (signal.SIGTERM, signal.SIGINT):
            loop.remove_signal_handler(sig)


def run(args: argparse.Namespace) -> int:
    cfg = load_config(args.config)
    check_config(cfg)
    check_writable_dir(Path(cfg.daemon.data_dir), key="daemon.data_dir")
    configure_logging(cfg.daemon.log_format, level=getattr(logging, cfg.daemon.log_level.upper()))
    if cfg.zenoh.access.enabled:
        # Zenoh reports what its access control denied only in its own log: keep those lines (docs/security.md)
        from smartweldd.adapters.zenoh_log import start_denial_log
        start_denial_log()
    asyncio.run(serve(Daemon(cfg)))
    return 0
