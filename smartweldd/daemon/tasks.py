"""Background jobs that must not end the daemon, and signals that tests and parts can await."""

from __future__ import annotations

import asyncio
from collections.abc import Awaitable, Callable
from typing import Any

from smartweldd.adapters.logging import get_logger

log = get_logger("smartweldd.daemon")


class BackgroundTasks:
    """Jobs spawned by actions (finish an MCAP file, process, watch an execution), drained at shutdown.

    They run beside the daemon's TaskGroup rather than in it because a failed job (a plot, a lost link during a
    homing wait) must be logged and forgotten, never cancel the cell; :meth:`drain` bounds them at shutdown.
    """

    def __init__(self, drain_budget_s: float) -> None:
        self._budget_s = drain_budget_s
        self._tasks: set[asyncio.Task[Any]] = set()

    def spawn(self, coro: Awaitable[Any], name: str) -> asyncio.Task[Any]:
        """Start ``coro``; a failure is logged with ``name``, not raised."""
        async def guarded() -> Any:
            try:
                return await coro
            except asyncio.CancelledError:
                raise
            except Exception:
                log.exception("background_task_failed", task=name)
                return None
        task = asyncio.get_running_loop().create_task(guarded(), name=name)
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)
        return task

    async def drain(self) -> None:
        """Wait for the running jobs within the budget, then cancel what is left."""
        if not self._tasks:
            return
        _, pending = await asyncio.wait(set(self._tasks), timeout=self._budget_s)
        for t in pending:
            t.cancel()
        if pending:
            await asyncio.wait(pending, timeout=1.0)


class Signal:
    """Something that happens again and again (a state change, a file written): ``await wait_until(pred)``.

    :meth:`fire` is synchronous, so the state machine's dispatch (plain code on the loop) can call it.
    """

    def __init__(self) -> None:
        self._event = asyncio.Event()

    def fire(self) -> None:
        event, self._event = self._event, asyncio.Event()
        event.set()

    async def wait_until(self, pred: Callable[[], bool], timeout_s: float) -> None:
        """Return once ``pred()`` holds (checked now and after every fire); TimeoutError after ``timeout_s``."""
        async with asyncio.timeout(timeout_s):
            while not pred():
                await self._event.wait()
