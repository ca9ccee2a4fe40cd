"""``smartweldd hmi --config FILE``: the operator HMI in the browser.

A process of its own (the daemon's event loop stays lean): a Zenoh client of the cell named by
``daemon.cell_id`` and an HTTP + WebSocket server on ``hmi.host:hmi.port`` (127.0.0.1 by default) for one
page, usable on a 10" touch panel. It reconnects by itself when the daemon restarts. Exit 0 on SIGTERM or
Ctrl-C, 2 on a bad config or a port in use. See docs/hmi.md.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import signal

from smartweldd.adapters.logging import configure_logging
from smartweldd.commands.arguments import hmi_arguments as add_arguments  # noqa: F401  (the parser)
from smartweldd.config import load_config


async def _serve(cfg, host: str | None, port: int | None) -> None:  # type: ignore[no-untyped-def]
    from smartweldd.hmi.server import serve

    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, stop.set)
    try:
        await serve(cfg, host=host, port=port, stop=stop)
    finally:
        for sig in (signal.SIGTERM, signal.SIGINT):
            loop.remove_signal_handler(sig)


def run(args: argparse.Namespace) -> int:
    cfg = load_config(args.config)
    configure_logging(cfg.daemon.log_format, level=getattr(logging, cfg.daemon.log_level.upper()))
    asyncio.run(_serve(cfg, args.host, args.port))
    return 0
