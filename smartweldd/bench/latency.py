"""Stop press -> move list at a Zenoh client, through the daemon and the simulated controller (issue 10).

The measurement of ``smartweldd.commands.demo_cycle --bench``, for any recording: the simulated controller
streams it over TCP (``sim.stream_rate_hz``), the scripted operator presses the buttons, the daemon records,
processes and publishes, and a Zenoh client on loopback waits for the move list. Every time is on the one
``time.monotonic`` clock of this process:

- ``daemon``: the stop press handled -> ``publish`` called (the daemon's own metric);
- ``zenoh``: ``publish`` called -> the sample reaches the client's Zenoh callback thread;
- ``client``: the stop press -> the move list event returned to the client's coroutine (what an HMI shows).

Two clients watch every run: one in the daemon's process and event loop, like ``demo_cycle --bench`` (whatever
keeps that process busy after the publish - the GIL, the loop - delays it too), and one in a separate process,
as a real HMI is (``python -m smartweldd.bench.latency``, which prints the ``time.monotonic`` of its Zenoh
thread and of its coroutine; CLOCK_MONOTONIC is one clock for every process of the machine).

**Fast-forward** (``fast_forward`` > 1): the simulated controller runs that many times faster than real time
until ``real_tail_s`` before the stop press, then at real speed. Its samples are the same (one per stream
period of *its* clock, which is what the daemon records), only sent sooner, so a minute of demonstration takes
half a minute. The daemon's incremental work while recording (:mod:`smartweldd.pipeline.incremental`) has the
real-speed tail to catch up in, and what the stop press costs is measured as in real time. 2.5 is the most
that keeps one sample per stream period (the controller's servo tick is 4 ms, the stream period 10 ms).
"""

from __future__ import annotations

import asyncio
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import zenoh

from smartweldd.adapters.zenoh_api import ApiError, ClientEvent, ZenohClient
from smartweldd.api.models import MoveListMsg, Status
from smartweldd.commands.demo_cycle import sim_cell
from smartweldd.config import Config
from smartweldd.pipeline.recording import Recording
from smartweldd.sim.controller import SimController
from smartweldd.sim.scenario import Scenario


class TimedClient(ZenohClient):
    """A :class:`ZenohClient` that notes when the first move list sample reaches its Zenoh thread."""

    movelist_thread_mono: float | None = None

    def _on_sample(self, sample: zenoh.Sample) -> None:  # Zenoh thread
        if self.movelist_thread_mono is None and str(sample.key_expr).endswith("/movelist"):
            self.movelist_thread_mono = time.monotonic()
        super()._on_sample(sample)


@dataclass(frozen=True)
class Latency:
    name: str
    duration_s: float
    samples: int
    workpieces: int
    ok: bool
    daemon_ms: float
    zenoh_ms: float
    client_ms: float
    pipeline_ms: float
    moves: int
    #: press -> the move list in the separate client process: its Zenoh thread, its coroutine
    external_thread_ms: float = float("nan")
    external_client_ms: float = float("nan")
    #: why there is no move list (the fault's reason), or ""
    failure: str = ""
    #: the pipeline's timings of the stop press (``ProcessResult.timings``): ``incremental`` 2 = the program
    #: was planned before the press, 1 = the end was re-fitted and planned, 0 = all redone
    timings: dict[str, float] = field(default_factory=dict)


def _link_up(e: ClientEvent) -> bool:
    return isinstance(e.payload, Status) and e.payload.controller_link == "up"


def _movelist_or_fault(e: ClientEvent) -> bool:
    return e.topic == "movelist" or (isinstance(e.payload, Status) and e.payload.state == "fault")


async def _real_speed_before_stop(sim: SimController, sc: Scenario, fast_forward: float,
                                  real_tail_s: float) -> None:
    """Fast-forward the scenario, then real speed from ``real_tail_s`` before its stop press."""
    await asyncio.sleep(max(0.0, sc.record_end_s - real_tail_s) / fast_forward)
    sim.speed_factor = 1.0


async def stop_to_movelist(cfg: Config, name: str, rec: Recording, pattern_file: str | None,
                           data_dir: Path, *, fast_forward: float = 1.0, real_tail_s: float = 8.0) -> Latency:
    """One demonstration streamed, recorded and processed; the times of its move list."""
    if not 1.0 <= fast_forward <= 2.5:
        raise ValueError(f"fast_forward must be within [1, 2.5], got {fast_forward}")
    c = cfg.model_copy(update={
        "sim": cfg.sim.model_copy(update={"speed_factor": fast_forward, "recording": None}),
        "daemon": cfg.daemon.model_copy(update={"pattern_file": pattern_file, "write_plots": False,
                                                "auto_confirm": False})})
    sc = Scenario(rec)
    async with sim_cell(c, scenario=sc, data_dir=str(data_dir), autostart=False) as (sim, daemon), \
            TimedClient([daemon.cfg.zenoh.listen[0]], cell_id=daemon.cell_id) as hmi:
        await hmi.wait_for(_link_up, timeout_s=20.0)
        ext = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "smartweldd.bench.latency", daemon.cfg.zenoh.listen[0], daemon.cell_id,
            str(sc.duration_s + 120), stdout=asyncio.subprocess.PIPE)
        assert ext.stdout is not None
        try:  # subscribed (or given up): the scenario may start
            ready = await asyncio.wait_for(ext.stdout.readline(), 90.0)
        except TimeoutError:
            ready = b""
        sim.start_scenario()
        slow = asyncio.create_task(_real_speed_before_stop(sim, sc, fast_forward, real_tail_s))
        try:
            ev = await hmi.wait_for(_movelist_or_fault, timeout_s=sc.duration_s + 120)
        finally:
            slow.cancel()
        t_client = time.monotonic()
        try:
            out, _ = await asyncio.wait_for(ext.communicate(), 60.0)
        except TimeoutError:
            ext.kill()
            out = b""
        lines = out.decode().strip().splitlines()
        got = json.loads(lines[-1]) if ready.startswith(b"subscribed") and lines and lines[-1].startswith("{") \
            else {}
        m = daemon.metrics
        ok = ev.topic == "movelist" and m.stop_press_mono is not None
        nan = float("nan")
        press = m.stop_press_mono if m.stop_press_mono is not None else t_client
        pub = m.movelist_published_mono
        thread = hmi.movelist_thread_mono
        moves = len(ev.payload.movelist.moves) if isinstance(ev.payload, MoveListMsg) else 0
        failure = ""
        if isinstance(ev.payload, Status) and ev.payload.last_error is not None:
            failure = ev.payload.last_error.reason
        return Latency(name, rec.duration_s, m.samples_recorded, len(daemon.pattern.workpieces), ok,
                       (m.stop_to_movelist_s or nan) * 1e3,
                       (thread - pub) * 1e3 if thread is not None and pub is not None else nan,
                       (t_client - press) * 1e3, (m.processing_s or nan) * 1e3, moves,
                       (got.get("thread", nan) - press) * 1e3, (got.get("client", nan) - press) * 1e3, failure,
                       dict(m.processing_timings))


async def _external_client(endpoint: str, cell_id: str, timeout_s: float) -> dict[str, float]:
    """The separate HMI process: subscribe, say so on stdout, wait for the move list, print its times."""
    for attempt in range(5):  # on a loaded machine the first connect can time out
        try:
            async with TimedClient([endpoint], cell_id=cell_id) as hmi:
                print("subscribed", flush=True)
                await hmi.wait_for(_movelist_or_fault, timeout_s=timeout_s)
                t = time.monotonic()
                return {"thread": hmi.movelist_thread_mono or float("nan"), "client": t}
        except ApiError:
            if attempt == 4:
                raise
            await asyncio.sleep(1.0)
    raise AssertionError("unreachable")


def run(cfg: Config, cases: list[tuple[str, Recording, str | None]], data_dir: Path, *,
        fast_forward: float = 1.0) -> list[Latency]:
    """Each (name, recording, pattern file or None) in turn, each in a fresh simulated cell."""
    async def all_cases() -> list[Latency]:
        out = []
        for name, rec, pattern_file in cases:
            out.append(await stop_to_movelist(cfg, name, rec, pattern_file, data_dir, fast_forward=fast_forward))
        return out
    return asyncio.run(all_cases())


if __name__ == "__main__":
    # the separate client process of stop_to_movelist: ENDPOINT CELL_ID TIMEOUT_S
    print(json.dumps(asyncio.run(_external_client(sys.argv[1], sys.argv[2], float(sys.argv[3])))), flush=True)
