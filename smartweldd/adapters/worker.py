"""Run the numeric pipeline in a pre-warmed child process, so it does not share the daemon's GIL.

In a thread, ``process()`` competed with the event loop (250 Hz samples, Zenoh, the MCAP writer) and took
about twice its plain-interpreter time: 300-330 ms instead of 160-250 ms for three workpieces, over the 300 ms
stop-press -> move-list budget. A child process on the other core removes that contention.

The child is started with ``spawn`` (forking a process that runs Zenoh and writer threads is unsafe) and warmed
at start-up by importing the pipeline, so the first demonstration does not pay the 0.6 s import. If the child
cannot start or dies, the job runs in a thread instead: slower, never lost.
"""

from __future__ import annotations

import asyncio
import multiprocessing
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any, TypeVar

T = TypeVar("T")


def _warm() -> bool:
    import smartweldd.pipeline.process  # noqa: F401  (the expensive imports happen here, once)

    return True


class PipelineWorker:
    """``await worker.run(fn, *args)``: in the child process when enabled and healthy, else in a thread."""

    def __init__(self, enabled: bool = True) -> None:
        self._enabled = enabled
        self._pool: ProcessPoolExecutor | None = None

    def start(self) -> None:
        if not self._enabled:
            return
        try:
            self._pool = ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn"))
            self._pool.submit(_warm)
        except (OSError, RuntimeError):
            self._pool = None

    async def run(self, fn: Callable[..., T], *args: Any) -> T:
        pool = self._pool
        if pool is not None:
            try:
                return await asyncio.get_running_loop().run_in_executor(pool, fn, *args)
            except BrokenProcessPool:
                self._pool = None  # the child died (killed, out of memory): fall back for good
                pool.shutdown(wait=False, cancel_futures=True)
        return await asyncio.to_thread(fn, *args)

    @property
    def in_process(self) -> bool:
        return self._pool is not None

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = None
