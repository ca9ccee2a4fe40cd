"""``python -m smartweldd.bench.looplag``: how long the daemon's event loop is blocked, and by what.

The simulated controller runs on its own event loop in a thread, so the daemon's event loop carries only the
daemon: the link, the recorder, the hand-off to processing, execution, homing and the
plots of full weld cycles (``auto_confirm``, the sim config; the 250 Hz EGM stream, or ``--stream socket`` for
the 100 Hz JOINTS stream). Probes on that loop:

- a ticker: a 5 ms sleep, and how late it wakes (``lateness``), binned by the cell's state at the time;
- every loop callback that runs longer than ``--slow-ms``: its wall time, the loop thread's CPU time in it,
  the CPU time our other threads used meanwhile, and what it was (the coroutine or handle). Wall far above
  both CPU times means the process was not running at all (the OS scheduler gave the cores to others); other
  threads' CPU near the wall means the loop waited for the GIL they held;
- every garbage collection that took longer than 5 ms (they stop every thread that wants the GIL);
- over *every* callback: the most CPU the loop thread used in one (what our code itself held the loop for),
  and the most CPU the loop thread and all our other threads used together during one (an upper bound on
  what our code, GIL holders included, can have blocked it for). What a ticker's lateness has beyond that is
  the OS scheduler's: the process was runnable and not run. The aim (issue 15): no callback over ``--block-ms``.

The load average is printed beside the figures: on a machine whose run queue is longer than its cores, part
of every lateness is the OS's, not ours.
"""

from __future__ import annotations

import argparse
import asyncio
import gc
import os
import re
import sys
import tempfile
import threading
import time
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from smartweldd.commands.demo_cycle import free_port
from smartweldd.config import load_config

REPO = Path(__file__).resolve().parents[2]
SIM_TOML = REPO / "config" / "sim.toml"


@dataclass
class Probe:
    slow_s: float
    lateness: dict[str, list[float]] = field(default_factory=lambda: defaultdict(list))
    #: (wall, the loop thread's cpu, the other threads' cpu, what) of each slow callback
    slow: list[tuple[float, float, float, str]] = field(default_factory=list)
    #: every callback of the daemon's loop: how many, and the most CPU time any one used (the loop thread's
    #: own, and the loop thread's plus our other threads' meanwhile: what our code can have held it)
    callbacks: int = 0
    max_cpu: tuple[float, float, str] = (0.0, 0.0, "")
    max_busy: tuple[float, float, str] = (0.0, 0.0, "")
    #: callbacks during which our code (loop thread + other threads) used more than ``--block-ms`` of CPU
    blocking: list[tuple[float, float, float, str]] = field(default_factory=list)
    block_s: float = 0.05
    gcs: list[tuple[float, int]] = field(default_factory=list)  # (duration, generation)
    _gc_t0: float = 0.0

    def on_gc(self, phase: str, info: dict[str, int]) -> None:
        if phase == "start":
            self._gc_t0 = time.perf_counter()
        else:
            d = time.perf_counter() - self._gc_t0
            if d > 0.005:
                self.gcs.append((d, info.get("generation", -1)))

    def install_slow_callback_probe(self, loop_thread: int) -> None:
        """Time every callback the daemon's loop runs (``asyncio.events.Handle._run``); a bench-only probe."""
        original = asyncio.events.Handle._run
        probe = self

        def timed(handle: asyncio.Handle) -> None:
            if threading.get_ident() != loop_thread:  # the sim's loop
                original(handle)
                return
            w0, c0, p0 = time.perf_counter(), time.thread_time(), time.process_time()
            original(handle)
            wall = time.perf_counter() - w0
            loop_cpu = time.thread_time() - c0
            probe.callbacks += 1
            if loop_cpu > probe.max_cpu[0]:
                probe.max_cpu = (loop_cpu, wall, _what(handle))
            if wall > probe.slow_s or loop_cpu > probe.max_busy[0]:
                # the process's CPU minus the loop thread's: our other threads (the MCAP writer, Zenoh, the
                # sim's thread) while this callback ran; bounded by the wall time
                other = time.process_time() - p0 - loop_cpu
                busy = min(wall, loop_cpu + other)
                if busy > probe.max_busy[0]:
                    probe.max_busy = (busy, wall, _what(handle))
                if busy > probe.block_s:
                    probe.blocking.append((wall, loop_cpu, other, _what(handle)))
                if wall > probe.slow_s:
                    probe.slow.append((wall, loop_cpu, other, _what(handle)))

        asyncio.events.Handle._run = timed  # type: ignore[method-assign,assignment]


def _what(handle: asyncio.Handle) -> str:
    cb = getattr(handle, "_callback", None)
    task = getattr(cb, "__self__", None)
    if isinstance(task, asyncio.Task):
        coro = task.get_coro()
        frame = getattr(coro, "cr_frame", None)
        where = f" at {Path(frame.f_code.co_filename).name}:{frame.f_lineno}" if frame is not None else ""
        return f"task {task.get_name()} ({getattr(coro, '__qualname__', coro)}){where}"
    return re.sub(r" at 0x[0-9a-f]+", "", repr(cb))[:120]


async def _ticker(probe: Probe, state: Callable[[], str], cycles: int, done: asyncio.Event,
                  start_cycle: Callable[[], None], period_s: float = 0.005) -> None:
    """The lateness probe; it also starts each cycle (the scripted operator) once the cell is idle or ready."""
    loop = asyncio.get_running_loop()
    n, prev = 0, ""
    start_cycle()
    while True:
        t = loop.time()
        await asyncio.sleep(period_s)
        now = state()
        probe.lateness[now].append(loop.time() - t - period_s)
        if prev == "homing" and now in ("ready", "idle"):
            n += 1
            if n >= cycles:
                done.set()
            else:
                start_cycle()
        prev = now


class _SimThread:
    """The simulated controller on its own event loop in its own thread, so the daemon's loop carries only the
    daemon (the sim still shares the GIL: about 1 % of it at 100 Hz). ``start_scenario()`` from any thread."""

    def __init__(self, speed: float, stream: str, egm_port: int) -> None:
        from smartweldd.commands.demo_cycle import scenario_for
        from smartweldd.sim.controller import SimController

        base = load_config(SIM_TOML, environ={})
        cfg = base.model_copy(update={"sim": base.sim.model_copy(update={"speed_factor": speed}),
                                      "link": base.link.model_copy(update={"stream": stream,
                                                                           "egm_port": egm_port})})
        self.sim = SimController(cfg, scenario_for(cfg), ports=(0, 0), autostart_scenario=False)
        self.ready = threading.Event()
        self._stop: asyncio.Event | None = None
        self.loop: asyncio.AbstractEventLoop | None = None
        self.thread = threading.Thread(target=lambda: asyncio.run(self._main()), name="sim", daemon=True)
        self.thread.start()
        if not self.ready.wait(60):
            raise RuntimeError("the simulated controller did not start")

    async def _main(self) -> None:
        self.loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        async with self.sim:
            self.ready.set()
            await self._stop.wait()

    def start_scenario(self) -> None:
        assert self.loop is not None
        self.loop.call_soon_threadsafe(self.sim.start_scenario)

    def close(self) -> None:
        if self.loop is not None and self._stop is not None:
            self.loop.call_soon_threadsafe(self._stop.set)
        self.thread.join(10)


async def run(cycles: int, speed: float, slow_ms: float, stream: str = "egm", block_ms: float = 50.0) -> Probe:
    from smartweldd.daemon import Daemon
    from smartweldd.sim.egm import free_udp_port

    probe = Probe(slow_ms / 1e3, block_s=block_ms / 1e3)
    egm_port = free_udp_port() if stream == "egm" else 0
    sim = _SimThread(speed, stream, egm_port)
    try:
        with tempfile.TemporaryDirectory(prefix="smartweldd-lag-") as tmp:
            cmd, st = sim.sim.ports
            base = load_config(SIM_TOML, environ={})
            cfg = base.model_copy(update={
                "link": base.link.model_copy(update={"command_port": cmd, "stream_port": st, "heartbeat_s": 0.5,
                                                     "peer_timeout_s": 3.0, "stream": stream,
                                                     **({"egm_port": egm_port} if stream == "egm" else {})}),
                "zenoh": base.zenoh.model_copy(update={"listen": [f"tcp/127.0.0.1:{free_port()}"]}),
                # the sim file's 120 s bounds execution at its own speed (15), not a slower bench run's
                "daemon": base.daemon.model_copy(update={"data_dir": tmp, "log_format": "json",
                                                         "execute_timeout_s": 1800.0}),
            })
            daemon = Daemon(cfg)
            stop = asyncio.Event()
            task = asyncio.create_task(daemon.run(stop.wait))
            await daemon.started()
            probe.install_slow_callback_probe(threading.get_ident())
            gc.callbacks.append(probe.on_gc)
            done = asyncio.Event()
            ticker = asyncio.create_task(_ticker(probe, lambda: daemon.machine.state.value, cycles, done,
                                                 sim.start_scenario))
            try:
                await asyncio.wait_for(done.wait(), 300.0 * cycles)
                await asyncio.sleep(3.0)  # the last file's plots
            finally:
                ticker.cancel()
                gc.callbacks.remove(probe.on_gc)
                stop.set()
                await task
    finally:
        sim.close()
    return probe


def report(probe: Probe) -> str:
    lines = [f"load average {' '.join(f'{x:.1f}' for x in os.getloadavg())} on {os.cpu_count()} cores"]
    allv = np.concatenate([np.asarray(v) for v in probe.lateness.values()]) * 1e3
    lines.append(f"{'state':<14}{'ticks':>7}{'p50 ms':>9}{'p99 ms':>9}{'max ms':>9}")
    for name, v in [*sorted(probe.lateness.items()), ("all", list(allv / 1e3))]:
        a = np.asarray(v) * 1e3
        lines.append(f"{name:<14}{len(a):>7}{np.median(a):>9.1f}{np.percentile(a, 99):>9.1f}{a.max():>9.1f}")
    lines.append(f"callbacks over {probe.slow_s * 1e3:.0f} ms: {len(probe.slow)} (wall ms, cpu ms of the loop thread "
                 "and of our other threads meanwhile, what)")
    for wall, cpu, other, what in sorted(probe.slow, reverse=True)[:15]:
        lines.append(f"  {wall * 1e3:7.1f} {cpu * 1e3:7.1f} {other * 1e3:7.1f}  {what}")
    cpu, wall, what = probe.max_cpu
    lines.append(f"our code: {probe.callbacks} callbacks; the most loop-thread CPU in one: {cpu * 1e3:.1f} ms "
                 f"(wall {wall * 1e3:.1f} ms: {what})")
    busy, wall, what = probe.max_busy
    lines.append(f"the most CPU of the loop thread plus all our other threads (the GIL's holders; the sim's thread "
                 f"too) in one callback: {busy * 1e3:.1f} ms (wall {wall * 1e3:.1f} ms: {what})")
    lines.append(f"callbacks in which that CPU was over {probe.block_s * 1e3:.0f} ms (blocked by our code): "
                 f"{len(probe.blocking)}")
    for wall, cpu, other, what in sorted(probe.blocking, reverse=True)[:10]:
        lines.append(f"  {wall * 1e3:7.1f} {cpu * 1e3:7.1f} {other * 1e3:7.1f}  {what}")
    if probe.gcs:
        d = np.asarray([g[0] for g in probe.gcs]) * 1e3
        lines.append(f"garbage collections over 5 ms: {len(d)}, max {d.max():.1f} ms "
                     f"(generations {sorted({g[1] for g in probe.gcs})})")
    else:
        lines.append("garbage collections over 5 ms: none")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m smartweldd.bench.looplag", description=__doc__.split("\n\n")[0])
    ap.add_argument("--cycles", type=int, default=2, help="full weld cycles to run (default 2)")
    ap.add_argument("--speed", type=float, default=4.0, help="the sim's speed factor (default 4)")
    ap.add_argument("--slow-ms", type=float, default=20.0, help="report callbacks longer than this (default 20)")
    ap.add_argument("--block-ms", type=float, default=50.0,
                    help="the aim: no callback of ours uses more CPU than this (default 50, issue 15)")
    ap.add_argument("--stream", choices=("egm", "socket"), default="egm",
                    help="the joint stream: egm (250 Hz UDP, the default) or socket (100 Hz JOINTS over TCP)")
    args = ap.parse_args(argv)
    print(f"nice {os.nice(0)}, stream {args.stream}, speed {args.speed:g}", flush=True)
    probe = asyncio.run(run(args.cycles, args.speed, args.slow_ms, args.stream, args.block_ms))
    print(report(probe))
    return 0


if __name__ == "__main__":
    sys.exit(main())
