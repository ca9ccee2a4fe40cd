"""structlog set-up: JSON lines under systemd/journald or when not on a terminal, the console renderer on one.

Every line carries the cell ``state`` and ``demo_id``. They are kept in one process-wide holder
(:func:`set_cell_context`) rather than only in contextvars, because asyncio tasks copy the context when they
are created: a state bound in the state-machine task would never reach the lines of the link or recorder
tasks. Task-local extras bound with ``structlog.contextvars.bind_contextvars`` are merged as well.

The standard library's logs (zenoh's ``zenoh.*`` loggers, asyncio) go through
``structlog.stdlib.ProcessorFormatter``, so the journal holds one stream in one format.
"""

from __future__ import annotations

import logging
import os
import sys
from collections.abc import MutableMapping
from typing import IO, Any, Literal

import structlog

_cell: dict[str, Any] = {"state": None, "demo_id": None}


def set_cell_context(**values: Any) -> None:
    """Set what every log line shows about the cell (``state=...``, ``demo_id=...``)."""
    _cell.update(values)


def _add_cell(_logger: Any, _name: str, event: MutableMapping[str, Any]) -> MutableMapping[str, Any]:
    for k, v in _cell.items():
        event.setdefault(k, v)
    return event


def under_systemd(environ: dict[str, str] | None = None) -> bool:
    env = os.environ if environ is None else environ
    return bool(env.get("JOURNAL_STREAM") or env.get("INVOCATION_ID"))


def choose_format(fmt: Literal["auto", "json", "console"], stream: IO[str],
                  environ: dict[str, str] | None = None) -> Literal["json", "console"]:
    if fmt != "auto":
        return fmt
    if under_systemd(environ):
        return "json"
    isatty = getattr(stream, "isatty", None)
    return "console" if isatty is not None and isatty() else "json"


def configure_logging(fmt: Literal["auto", "json", "console"] = "auto", *, level: int = logging.INFO,
                      stream: IO[str] | None = None, environ: dict[str, str] | None = None) -> str:
    """Route structlog and stdlib logging to ``stream`` (stderr) in one format; returns the format chosen."""
    out = sys.stderr if stream is None else stream
    chosen = choose_format(fmt, out, environ)
    shared: list[Any] = [
        structlog.contextvars.merge_contextvars,
        _add_cell,
        structlog.stdlib.add_log_level,
        structlog.stdlib.add_logger_name,
        structlog.processors.TimeStamper(fmt="iso", utc=True),
    ]
    renderer: Any = (structlog.processors.JSONRenderer() if chosen == "json"
                     else structlog.dev.ConsoleRenderer(colors=False))
    structlog.configure(
        processors=[*shared, structlog.stdlib.ProcessorFormatter.wrap_for_formatter],
        logger_factory=structlog.stdlib.LoggerFactory(),
        wrapper_class=structlog.stdlib.BoundLogger,
        cache_logger_on_first_use=False,
    )
    formatter = structlog.stdlib.ProcessorFormatter(
        foreign_pre_chain=shared,
        processors=[structlog.stdlib.ProcessorFormatter.remove_processors_meta,
                    structlog.processors.format_exc_info, renderer],
    )
    handler = logging.StreamHandler(out)
    handler.setFormatter(formatter)
    root = logging.getLogger()
    for h in list(root.handlers):
        if getattr(h, "_smartweldd", False):
            root.removeHandler(h)
    handler._smartweldd = True  # type: ignore[attr-defined]
    root.addHandler(handler)
    root.setLevel(level)
    return chosen


def get_logger(name: str = "smartweldd") -> Any:
    return structlog.stdlib.get_logger(name)
