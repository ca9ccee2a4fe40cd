"""The pipeline worker (issue 15): it dies with its parent whatever the signal, and a job can be stopped by
cancellation or a timeout, the child killed (SIGKILL when it ignores SIGTERM) and replaced."""

from __future__ import annotations

import asyncio
import operator
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from procs import gone as _gone

from smartweldd.adapters.worker import PipelineWorker, WorkerCrashedError, WorkerTimeoutError

REPO = Path(__file__).resolve().parents[1]


async def _until_gone(pid: int, timeout_s: float = 10.0) -> None:
    async with asyncio.timeout(timeout_s):
        while not _gone(pid):  # noqa: ASYNC110 - /proc offers nothing to await
            await asyncio.sleep(0.02)  # poll: /proc offers nothing to await


def _stubborn(seconds: float) -> None:
    """A job that ignores SIGTERM: only SIGKILL stops it."""
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    time.sleep(seconds)


@pytest.fixture
async def worker():  # type: ignore[no-untyped-def]
    w = PipelineWorker(True, kill_grace_s=0.3)
    w.start()
    yield w
    w.close()


async def test_a_job_runs_in_the_child_and_errors_come_back(worker: PipelineWorker) -> None:
    assert await worker.run(operator.add, 2, 3) == 5
    assert worker.child_pid != os.getpid()
    with pytest.raises(ZeroDivisionError):
        await worker.run(operator.truediv, 1, 0)
    assert await worker.run(operator.mul, 4, 5) == 20  # the child survived the error


async def test_a_timeout_kills_the_job_and_a_fresh_child_takes_the_next(worker: PipelineWorker) -> None:
    await worker.run(operator.add, 0, 0)
    old = worker.child_pid
    assert old is not None
    with pytest.raises(WorkerTimeoutError, match=r"longer than 0\.5 s"):
        await worker.run(time.sleep, 60, timeout_s=0.5)
    await _until_gone(old)
    assert worker.child_pid not in (None, old)
    assert await worker.run(operator.add, 1, 1) == 2


async def test_cancelling_a_job_kills_the_child_even_if_it_ignores_sigterm(worker: PipelineWorker) -> None:
    await worker.run(operator.add, 0, 0)
    old = worker.child_pid
    assert old is not None
    job = asyncio.create_task(worker.run(_stubborn, 60))
    await asyncio.sleep(0.3)  # let the job start ignoring SIGTERM
    job.cancel()
    with pytest.raises(asyncio.CancelledError):
        await job
    await _until_gone(old)  # SIGKILL after the grace
    assert await worker.run(operator.add, 2, 2) == 4


async def test_a_child_killed_from_outside_is_reported_and_replaced(worker: PipelineWorker) -> None:
    await worker.run(operator.add, 0, 0)
    old = worker.child_pid
    assert old is not None
    job = asyncio.create_task(worker.run(time.sleep, 60))
    await asyncio.sleep(0.3)  # time passes: the child is inside its 60 s job when it is killed
    os.kill(old, signal.SIGKILL)
    with pytest.raises(WorkerCrashedError):
        await job
    assert await worker.run(operator.add, 3, 3) == 6 and worker.child_pid != old


def _aside_pid() -> int | None:
    """In the worker's child: start the aside process (as a recording's first feed does), return its pid."""
    from smartweldd.pipeline import process

    aside = process._aside
    if aside is None:
        return None
    aside.start()
    return aside.pid  # type: ignore[attr-defined, no-any-return]


async def test_the_aside_process_dies_with_the_worker_child(worker: PipelineWorker) -> None:
    # the copies' planner (issue 10) is the child's own child: killing the child (an abort, a timeout)
    # must not leave it behind
    aside = await worker.run(_aside_pid)
    assert aside is not None and not _gone(aside)
    child = worker.child_pid
    assert child is not None
    os.kill(child, signal.SIGKILL)
    await _until_gone(aside)


PARENT = textwrap.dedent("""
    import asyncio, sys, time
    from smartweldd.adapters.worker import PipelineWorker

    async def main():
        w = PipelineWorker(True)
        w.start()
        await w.run(abs, -1)  # the child is up and warm
        print(w.child_pid, flush=True)
        await w.run(time.sleep, 600)  # busy when the parent is killed

    asyncio.run(main())
""")


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM, signal.SIGSEGV])
def test_the_child_dies_with_its_parent_whatever_the_signal(sig: signal.Signals) -> None:
    parent = subprocess.Popen([sys.executable, "-c", PARENT], stdout=subprocess.PIPE, text=True, cwd=REPO)
    try:
        assert parent.stdout is not None
        child = int(parent.stdout.readline())
        assert not _gone(child)
        parent.send_signal(sig)
        parent.wait(timeout=10)
        asyncio.run(_until_gone(child))
    finally:
        parent.kill()
        parent.wait()
