"""structlog set-up: JSON lines under systemd/journald or when not on a terminal, the console renderer on one.

Every line carries the cell's ``cell_id``, ``state`` and ``demo_id``. They live in one :class:`CellLogContext`
per daemon, bound with ``structlog.contextvars`` (:func:`bind_cell_context`) by the daemon before it starts its
tasks. asyncio tasks copy the context when they are created, so a plain value bound later in one task would never
reach the others; the bound holder is shared by reference, so every task of *that* daemon sees its changes, and a
second daemon in the same process (its own task, its own holder) does not overwrite them. Other task-local extras
bound with ``structlog.contextvars.bind_contextvars`` are merged as usual. Lines logged from threads no daemon
started (zenoh's own callbacks) carry no cell fields: they belong to no one cell.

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

#: the contextvars key (structlog adds its own prefix) holding the current daemon's CellLogContext
_CELL_KEY = "smartweldd_cell"


class CellLogContext:
    """What every log line shows about one cell; mutable, so a change reaches tasks started before it."""

    def __init__(self, **values: Any) -> None:
        self.values: dict[str, Any] = {"cell_id": None, "state": None, "demo_id": None, **values}

    def update(self, **values: Any) -> None:
        self.values.update(values)


def bind_cell_context(ctx: CellLogContext) -> None:
    """Bind ``ctx`` in the current context (and so in every task created from it from now on)."""
    structlog.contextvars.bind_contextvars(**{_CELL_KEY: ctx})


def set_cell_context(**values: Any) -> None:
    """Update the bound cell context (``state=...``, ``demo_id=...``); binds a new one if there is none."""
    ctx = structlog.contextvars.get_contextvars().get(_CELL_KEY)
    if not isinstance(ctx, CellLogContext):
        ctx = CellLogContext()
        bind_cell_context(ctx)
    ctx.update(**values)


def _add_cell(_logger: Any, _name: str, event: MutableMapping[str, Any]) -> MutableMapping[str, Any]:
    # merge_contextvars (which runs first) put the holder itself under _CELL_KEY: expand it into fields
    ctx = event.pop(_CELL_KEY, None)
    if isinstance(ctx, CellLogContext):
        for k, v in ctx.values.items():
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
