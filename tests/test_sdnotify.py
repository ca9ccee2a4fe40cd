"""systemd integration: sd_notify datagrams against a fake NOTIFY_SOCKET, and journald-friendly logging."""

from __future__ import annotations

import asyncio
import io
import json
import logging
import os
import socket
import time
from pathlib import Path

import pytest
import structlog

from smartweldd.adapters.logging import (
    CellLogContext,
    bind_cell_context,
    choose_format,
    configure_logging,
    get_logger,
    set_cell_context,
)
from smartweldd.adapters.sdnotify import Notifier


def _receiver(addr: str) -> socket.socket:
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.bind("\0" + addr[1:] if addr.startswith("@") else addr)
    s.settimeout(2.0)
    return s


def test_path_socket(tmp_path: Path) -> None:
    addr = str(tmp_path / "notify")
    rx = _receiver(addr)
    n = Notifier({"NOTIFY_SOCKET": addr})
    assert n.enabled
    assert n.notify("READY=1", "STATUS=idle\nsecond line")
    assert rx.recv(4096) == b"READY=1\nSTATUS=idle second line"
    n.close()
    rx.close()


def test_abstract_socket() -> None:
    addr = f"@smartweldd-test-{os.getpid()}-{time.monotonic_ns()}"
    rx = _receiver(addr)
    n = Notifier({"NOTIFY_SOCKET": addr})
    assert n.notify("STOPPING=1")
    assert rx.recv(4096) == b"STOPPING=1"
    rx.close()


def test_without_systemd_it_is_a_no_op() -> None:
    n = Notifier({})
    assert not n.enabled and not n.notify("READY=1") and n.watchdog_interval_s() is None


def test_watchdog_interval_is_half_the_timeout() -> None:
    assert Notifier({"WATCHDOG_USEC": "10000000"}).watchdog_interval_s() == 5.0
    assert Notifier({"WATCHDOG_USEC": "10000000", "WATCHDOG_PID": "1"}).watchdog_interval_s() is None
    assert Notifier({"WATCHDOG_USEC": "0"}).watchdog_interval_s() is None


def test_a_full_receiver_never_blocks(tmp_path: Path) -> None:
    addr = str(tmp_path / "n")
    rx = _receiver(addr)  # never drained
    n = Notifier({"NOTIFY_SOCKET": addr})
    t0 = time.monotonic()
    results = [n.notify("WATCHDOG=1") for _ in range(2000)]
    assert time.monotonic() - t0 < 1.0
    assert results[0] and not all(results)  # the queue filled up and later sends were dropped, not waited on
    rx.close()


def test_format_choice() -> None:
    tty = io.StringIO()
    tty.isatty = lambda: True  # type: ignore[method-assign]
    assert choose_format("auto", tty, {}) == "console"
    assert choose_format("auto", tty, {"JOURNAL_STREAM": "8:1234"}) == "json"
    assert choose_format("auto", tty, {"INVOCATION_ID": "abc"}) == "json"
    assert choose_format("auto", io.StringIO(), {}) == "json"  # not a terminal
    assert choose_format("console", io.StringIO(), {"INVOCATION_ID": "x"}) == "console"


@pytest.fixture
def restore_logging():  # type: ignore[no-untyped-def]
    root = logging.getLogger()
    handlers, level = list(root.handlers), root.level
    yield
    root.handlers[:] = handlers
    root.setLevel(level)
    structlog.reset_defaults()
    set_cell_context(state=None, demo_id=None)


def test_json_lines_carry_state_and_demo_id_also_for_stdlib_loggers(restore_logging) -> None:  # type: ignore[no-untyped-def]
    out = io.StringIO()
    assert configure_logging("auto", stream=out, environ={"JOURNAL_STREAM": "8:1"}) == "json"
    set_cell_context(state="recording", demo_id="20261214T050000Z")
    get_logger("smartweldd.test").info("sample", n=3)
    logging.getLogger("zenoh.handlers").warning("callback raised %s", "boom")
    lines = [json.loads(x) for x in out.getvalue().splitlines()]
    assert len(lines) == 2
    for ln in lines:
        assert ln["state"] == "recording" and ln["demo_id"] == "20261214T050000Z"
        assert "timestamp" in ln and ln["timestamp"].endswith("Z")
    assert lines[0]["event"] == "sample" and lines[0]["n"] == 3 and lines[0]["level"] == "info"
    assert lines[1]["event"] == "callback raised boom" and lines[1]["logger"] == "zenoh.handlers"
    assert lines[1]["level"] == "warning"


def test_console_renderer_on_a_terminal(restore_logging) -> None:  # type: ignore[no-untyped-def]
    out = io.StringIO()
    out.isatty = lambda: True  # type: ignore[method-assign]
    assert configure_logging("auto", stream=out, environ={}) == "console"
    set_cell_context(state="idle", demo_id=None)
    get_logger().info("hello")
    text = out.getvalue()
    assert "hello" in text and "state=idle" in text and not text.lstrip().startswith("{")


async def test_two_cells_in_one_process_keep_their_own_log_context(restore_logging) -> None:  # type: ignore[no-untyped-def]
    """Each daemon binds its own context before starting tasks; a change reaches its tasks started earlier,
    and never the other cell's lines."""
    out = io.StringIO()
    configure_logging("json", stream=out)
    a_changed = asyncio.Event()

    async def cell(cell_id: str) -> None:
        ctx = CellLogContext(cell_id=cell_id, state="idle")
        bind_cell_context(ctx)

        async def worker() -> None:  # a task started before the state changes, like the link pump
            if cell_id == "a":
                await a_changed.wait()
            get_logger().info("tick")
        task = asyncio.create_task(worker())
        if cell_id == "a":
            ctx.update(state="recording", demo_id="d-a")
            a_changed.set()
        await task

    await asyncio.gather(asyncio.create_task(cell("a")), asyncio.create_task(cell("b")))
    lines = {ln["cell_id"]: ln for ln in map(json.loads, out.getvalue().splitlines())}
    assert lines["a"]["state"] == "recording" and lines["a"]["demo_id"] == "d-a"
    assert lines["b"]["state"] == "idle" and lines["b"]["demo_id"] is None
