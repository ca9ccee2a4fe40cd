"""Run the numeric pipeline in a pre-warmed child process, so it does not share the daemon's GIL.

In a thread, ``process()`` competed with the event loop (250 Hz samples, Zenoh, the MCAP writer) and took
about twice its plain-interpreter time: 300-330 ms instead of 160-250 ms for three workpieces, over the 300 ms
stop-press -> move-list budget. A child process on the other core removes that contention.

The child is started with ``spawn`` (forking a process that runs Zenoh and writer threads is unsafe) and warmed
at start-up by importing the pipeline, so the first demonstration does not pay the 0.6 s import.

Why not ``concurrent.futures.ProcessPoolExecutor`` (used until issue 15): a running job there cannot be
stopped, so an abort or a timeout was a no-op while a bad recording kept the child busy for minutes, and the
interpreter's exit hook joined that job (the daemon outlived its own "stopped" by > 20 s). And its worker did
not notice a SIGKILLed parent until the job ended: 27 orphans of 100 MB each after a restart loop. Here:

- **The child dies with its parent, whatever the signal**: it asks the kernel for SIGKILL when the parent
  dies (``prctl(PR_SET_PDEATHSIG)``, Linux) and a thread in it watches the parent's sentinel pipe, which
  also covers the parent *thread* that spawned it ending first (PDEATHSIG follows the thread).
- **A job can be stopped**: cancelling :meth:`PipelineWorker.run` (abort, SIGTERM's shutdown) or its
  ``timeout_s`` passing sends SIGTERM, then SIGKILL after ``kill_grace_s``, and a fresh child is started.
- Large arguments and results cross the pipe in a thread, so the event loop never waits for a pickle.

If the child cannot start or dies, the job runs in a thread instead: slower, never lost. A thread cannot be
killed, so a timed-out thread job is abandoned (a daemon thread: it never holds up the exit).
"""

from __future__ import annotations

import asyncio
import contextlib
import ctypes
import gc
import importlib
import multiprocessing
import os
import signal
import threading
import time
from collections.abc import Callable, Iterator
from multiprocessing import resource_tracker
from multiprocessing.connection import Connection, wait
from typing import Any, TypeVar

T = TypeVar("T")

#: linux/prctl.h
_PR_SET_PDEATHSIG = 1


class WorkerTimeoutError(TimeoutError):
    """A job ran past its ``timeout_s``; the child was killed."""


class WorkerCrashedError(RuntimeError):
    """The child died during a job (killed from outside, out of memory)."""


def die_with_parent(parent_sentinel: int | None) -> None:
    """In a child: end this process as soon as its parent is gone, whatever killed the parent.

    Two mechanisms because each has a gap: PDEATHSIG is Linux only and fires when the parent *thread* that
    spawned us exits; the sentinel pipe needs a thread of ours to be scheduled.
    """
    with contextlib.suppress(OSError, AttributeError):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    if parent_sentinel is not None:
        def watch() -> None:
            wait([parent_sentinel])
            os._exit(70)  # the parent is gone: nobody wants our result

        threading.Thread(target=watch, name="parent-watch", daemon=True).start()
    if os.getppid() == 1:  # the parent died before prctl took effect
        os._exit(70)


def _child_main(conn: Connection, warm: str, aside: bool = False) -> None:
    parent = multiprocessing.parent_process()
    die_with_parent(parent.sentinel if parent is not None else None)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # a Ctrl-C in the terminal is the parent's to handle
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})  # held since the spawn (_sigint_held)
    mod = importlib.import_module(warm)  # the expensive imports happen here, once
    setup = getattr(mod, "worker_child_setup", None)
    if aside and setup is not None:
        setup(AsideWorker(warm))
    gc.freeze()  # they live as long as the child: the collector need not rescan them in every snapshot

    conn.send(("ready", os.getpid()))
    while True:
        try:
            fn, args = conn.recv()
        except (EOFError, OSError):
            return
        try:
            reply: tuple[str, Any] = ("ok", fn(*args))
        except BaseException as exc:  # the parent re-raises it
            reply = ("err", exc)
        try:
            conn.send(reply)
        except Exception as exc:  # an unpicklable result or exception: still say what happened
            conn.send(("err", RuntimeError(f"{type(reply[1]).__name__}: {reply[1]}; not picklable: {exc}")))


@contextlib.contextmanager
def _sigint_held() -> Iterator[None]:
    """Start a child with SIGINT blocked: a Ctrl-C in the terminal goes to the whole process group, and the
    spawned child would otherwise die in its imports with a traceback before ``_child_main`` can ignore it
    (the parent handles Ctrl-C and kills the child). The child inherits the spawning thread's signal mask
    through exec, so the signal waits there until ``_child_main`` ignores it (which discards it). In this
    process the signal is only held, not ignored: a Ctrl-C during the spawn is delivered when the mask is put
    back (ignoring it here lost a Ctrl-C that came during a spawn, and the cycle ran on). The same pattern as
    the standard library's ``multiprocessing.resource_tracker``, which is why that tracker is started first: a
    spawn launches it if it is not running, and its launch *unblocks* SIGINT afterwards, whatever the mask was
    before (the child then started with SIGINT open and died in its imports)."""
    resource_tracker.ensure_running()
    before = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, before)


class _Child:
    """One spawned child process and our end of its pipe."""

    def __init__(self, warm: str, aside: bool = False, name: str = "smartweldd-pipeline") -> None:
        ctx = multiprocessing.get_context("spawn")
        self.conn, child_conn = ctx.Pipe(duplex=True)
        self.proc = ctx.Process(target=_child_main, args=(child_conn, warm, aside), name=name, daemon=True)
        with _sigint_held():
            self.proc.start()
        child_conn.close()
        self.ready = False

    @property
    def pid(self) -> int | None:
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc.is_alive()

    def kill(self, grace_s: float) -> None:
        """SIGTERM, then SIGKILL after ``grace_s``; reaps the process. Blocking (run it in a thread)."""
        if self.proc.is_alive():
            self.proc.terminate()
            self.proc.join(grace_s)
        if self.proc.is_alive():
            self.proc.kill()
            self.proc.join(1.0)
        self.conn.close()


class AsideWorker:
    """A second process for the independent parts of a job in the worker's child (issue 10: the copies of a
    snapshot's program are planned there, :func:`smartweldd.pipeline.planning.plan_program`), so that a
    2-core machine gives the snapshot both cores.

    Made by the child (``warm``'s ``worker_child_setup(aside)`` hook), started by :meth:`start` (the pipeline
    calls it when a recording begins, so its 0.6 s warm-up is over by the first snapshot) and killed with the
    child: it is the child's own child and :func:`die_with_parent` (an abort kills the child, and so it).
    ``aside(fn, *args)`` sends the job and returns a call that waits for its result. Whenever it cannot take
    a job (not warm yet, died, unpicklable), that call returns None and the caller does the work itself: the
    result is the same, only later. Used from the child's one job thread only.
    """

    def __init__(self, warm: str) -> None:
        self._warm = warm
        self._child: _Child | None = None
        self._sent = 0      # jobs sent, and replies received: they come back in order
        self._received = 0
        self._replies: dict[int, tuple[str, Any]] = {}
        #: jobs it took (for the tests)
        self.jobs = 0

    def start(self) -> None:
        if self._child is not None and self._child.alive():
            return
        self._lost()
        # multiprocessing refuses children to a daemonic process (the worker's child is one) because it could
        # not clean them up; this one dies with its parent by itself (die_with_parent), and is daemonic too,
        # so the child's exit terminates it
        config = multiprocessing.current_process()._config  # type: ignore[attr-defined]
        daemonic = config.get("daemon")
        config["daemon"] = False
        try:
            self._child = _Child(self._warm, name="smartweldd-pipeline-aside")
        except Exception:  # no second process: everything is done in this one, as before
            self._child = None
        finally:
            config["daemon"] = daemonic

    @property
    def pid(self) -> int | None:
        return None if self._child is None else self._child.pid

    def ready(self, timeout_s: float = 0.0) -> bool:
        """True once the process has warmed up (waits up to ``timeout_s`` for it)."""
        child = self._child
        if child is None or not child.alive():
            return False
        if not child.ready:
            if not child.conn.poll(timeout_s):
                return False
            child.conn.recv()  # "ready"
            child.ready = True
        return True

    def _lost(self) -> None:
        child, self._child = self._child, None
        self._sent = self._received = 0
        self._replies.clear()
        if child is not None:
            with contextlib.suppress(OSError):
                child.kill(0.2)

    def __call__(self, fn: Callable[..., Any], *args: Any) -> Callable[[], Any]:
        child = self._child
        if child is None or not child.alive():
            return _none
        try:
            if not self.ready():
                return _none  # still warming up: not worth waiting for
            child.conn.send((fn, args))
        except Exception:  # a pipe gone, or a job that does not pickle: done here instead
            self._lost()
            return _none
        ticket = self._sent
        self._sent += 1
        self.jobs += 1
        return lambda: self._wait(child, ticket)

    def _wait(self, child: _Child, ticket: int) -> Any:
        if child is not self._child:
            return None
        try:
            while ticket not in self._replies:
                self._replies[self._received] = child.conn.recv()
                self._received += 1
        except (EOFError, OSError):
            self._lost()
            return None
        kind, value = self._replies.pop(ticket)
        for old in [k for k in self._replies if k < ticket]:  # replies nobody waits for any more
            del self._replies[old]
        if kind == "err":
            raise value
        return value


def _none() -> None:
    return None


class PipelineWorker:
    """``await worker.run(fn, *args, timeout_s=...)``: in the child when enabled and healthy, else in a thread.

    One job at a time (the daemon processes one recording at a time). Cancelling ``run`` or its timeout kills
    the job; ``close()`` kills the child.
    """

    def __init__(self, enabled: bool = True, *, kill_grace_s: float = 1.0,
                 warm: str = "smartweldd.pipeline.process", aside: bool = True) -> None:
        self._enabled = enabled
        #: the child may start an :class:`AsideWorker` (when ``warm`` has the hook)
        self._aside = aside
        #: the module the child imports before its first job (the jobs' expensive imports)
        self._warm = warm
        self._kill_grace_s = kill_grace_s
        self._child: _Child | None = None
        self._lock: asyncio.Lock | None = None
        self._failed_starts = 0
        #: the function of the job running now (in the child or the fallback thread), None between jobs: what
        #: an abort or a shutdown would stop
        self.job: str | None = None
        self._job_changed = asyncio.Event()

    def start(self) -> None:
        """Spawn and warm the child (returns at once; the warm-up runs in the child)."""
        if not self._enabled or self._child is not None:
            return
        try:
            self._child = _Child(self._warm, self._aside)
        except (OSError, RuntimeError):
            self._child = None
            self._failed_starts += 1

    @property
    def in_process(self) -> bool:
        return self._child is not None

    @property
    def child_pid(self) -> int | None:
        return self._child.pid if self._child is not None else None

    async def run(self, fn: Callable[..., T], *args: Any, timeout_s: float | None = None) -> T:
        if self._lock is None:
            self._lock = asyncio.Lock()
        async with self._lock:
            child = self._child
            if child is not None and not child.alive():
                await self._replace(child)
                child = self._child
            self._set_job(getattr(fn, "__name__", "job"))
            try:
                if child is None:
                    return await _in_thread(fn, args, timeout_s)
                return await self._in_child(child, fn, args, timeout_s)
            finally:
                self._set_job(None)

    def _set_job(self, name: str | None) -> None:
        self.job = name
        changed, self._job_changed = self._job_changed, asyncio.Event()
        changed.set()  # wakes every wait_for_job; later ones wait on the new event

    async def wait_for_job(self, name: str) -> None:
        """Return once a job of the function ``name`` is running (the daemon's tests abort mid-job with it)."""
        while self.job != name:
            await self._job_changed.wait()

    async def _in_child(self, child: _Child, fn: Callable[..., T], args: tuple[Any, ...],
                        timeout_s: float | None) -> T:
        try:
            async with asyncio.timeout(timeout_s):
                if not child.ready:
                    await _readable(child)  # the warm-up's "ready"
                    await asyncio.to_thread(child.conn.recv)
                    child.ready = True
                await asyncio.to_thread(child.conn.send, (fn, args))
                await _readable(child)
                kind, value = await asyncio.to_thread(child.conn.recv)
        except TimeoutError:
            await self._replace(child)
            raise WorkerTimeoutError(f"processing took longer than {timeout_s:g} s; the worker was killed") \
                from None
        except asyncio.CancelledError:
            # abort or shutdown: the job must stop now, not when it is done; shielded so the kill completes
            await asyncio.shield(self._replace(child))
            raise
        except (EOFError, OSError, _ChildDied):
            await self._replace(child)
            raise WorkerCrashedError("the pipeline worker process died during the job") from None
        if kind == "err":
            raise value
        return value

    async def _replace(self, child: _Child) -> None:
        """Kill ``child`` and start a fresh one (pre-warmed for the next job)."""
        if self._child is child:
            self._child = None
        await asyncio.to_thread(child.kill, self._kill_grace_s)
        if self._failed_starts < 3:
            self.start()

    def close(self) -> None:
        child, self._child = self._child, None
        if child is not None:
            child.kill(self._kill_grace_s)


class _ChildDied(Exception):
    pass


async def _readable(child: _Child) -> None:
    """Wait until the child has sent something, or raise _ChildDied when its process ends first."""
    loop = asyncio.get_running_loop()
    done: asyncio.Future[bool] = loop.create_future()

    def on_data() -> None:
        if not done.done():
            done.set_result(True)

    def on_exit() -> None:
        if not done.done():
            done.set_result(False)

    fd, sentinel = child.conn.fileno(), child.proc.sentinel
    loop.add_reader(fd, on_data)
    loop.add_reader(sentinel, on_exit)
    try:
        got_data = await done
    finally:
        loop.remove_reader(fd)
        loop.remove_reader(sentinel)
    if not got_data and not child.conn.poll():
        raise _ChildDied


async def _in_thread(fn: Callable[..., T], args: tuple[Any, ...], timeout_s: float | None) -> T:
    """The fallback: a daemon thread (not the loop's executor, whose shutdown would wait for it)."""
    loop = asyncio.get_running_loop()
    fut: asyncio.Future[T] = loop.create_future()

    def settle(ok: bool, value: Any) -> None:
        if not fut.done():
            if ok:
                fut.set_result(value)
            else:
                fut.set_exception(value)

    def body() -> None:
        try:
            value = fn(*args)
        except BaseException as exc:
            loop.call_soon_threadsafe(settle, False, exc)
        else:
            loop.call_soon_threadsafe(settle, True, value)

    threading.Thread(target=body, name="pipeline-thread", daemon=True).start()
    t0 = time.monotonic()
    try:
        async with asyncio.timeout(timeout_s):
            return await fut
    except TimeoutError:
        raise WorkerTimeoutError(f"processing took longer than {time.monotonic() - t0:.0f} s; the job was "
                                 "abandoned (it runs in a thread, which cannot be killed)") from None
