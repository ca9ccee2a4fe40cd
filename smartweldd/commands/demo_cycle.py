"""``make run``: one full weld cycle on the simulated cell, end to end, in one process.

``python -m smartweldd.commands.demo_cycle --config config/sim.toml`` starts the simulated controller
(:class:`smartweldd.sim.controller.SimController`, real TCP on 127.0.0.1) and the daemon
(:class:`smartweldd.daemon.Daemon`, Zenoh router on loopback), then watches the cell as an HMI would,
through a Zenoh client: the scripted operator turns lead-through on, records a demonstration of the sample
seam (``sim.family``), stops, turns lead-through off; the daemon processes it, homes, auto-confirms (the sim
config only), executes on every workpiece of ``daemon.pattern_file`` and homes again. It prints each state,
the move list, the progress per workpiece and where the MCAP file and its plots are, and exits 0 (1 on a
fault or a timeout, 2 on bad config).

Both servers use free ports chosen at start (the ports in the config are for a separately started daemon), so
a second run or a test running alongside cannot collide with it.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import socket
import sys
import time
from collections import Counter
from collections.abc import AsyncIterator
from typing import Any

from smartweldd.adapters.logging import configure_logging
from smartweldd.adapters.recording_io import load_recording
from smartweldd.adapters.sdnotify import Notifier
from smartweldd.adapters.zenoh_api import ClientEvent, ZenohClient
from smartweldd.api.models import MoveListMsg, Progress, Status
from smartweldd.config import Config, load_config
from smartweldd.daemon import Daemon
from smartweldd.errors import SmartweldError
from smartweldd.sim.controller import SimController
from smartweldd.sim.demo import demo_for_scenario
from smartweldd.sim.egm import free_udp_port
from smartweldd.sim.faults import Faults
from smartweldd.sim.scenario import Scenario


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", default="config/sim.toml", metavar="FILE", help="the sim config")
    parser.add_argument("--data-dir", metavar="DIR", help="where the MCAP goes (default: daemon.data_dir)")
    parser.add_argument("--timeout", type=float, default=110.0, metavar="S", help="give up after S seconds")
    parser.add_argument("--verbose", action="store_true", help="show the daemon's log lines")
    parser.add_argument("--no-hmi", action="store_true",
                        help="do not start the browser HMI (by default it runs beside the cycle, on hmi.port)")
    parser.add_argument("--bench", metavar="FAMILY:SEED,...",
                        help="instead of a cycle: measure stop-recording press -> published move list at "
                             "real speed (250 Hz) for these synthetic demonstrations, with and without the "
                             "pattern")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def scenario_for(cfg: Config) -> Scenario:
    """The scripted operator's demonstration: ``sim.recording`` if set, else a synthetic ``sim.family``."""
    rec = (load_recording(cfg.sim.recording) if cfg.sim.recording
           else demo_for_scenario(cfg.sim.family, cfg.sim.seed, rate_hz=250.0))
    return Scenario(rec)


def cell_config(cfg: Config, sim: SimController, zenoh_port: int, data_dir: str | None) -> Config:
    """The daemon's config: the file's, pointed at this simulator and a free loopback Zenoh port."""
    daemon = cfg.daemon if data_dir is None else cfg.daemon.model_copy(update={"data_dir": data_dir})
    return cfg.model_copy(update={
        "link": sim.link_config(),
        "zenoh": cfg.zenoh.model_copy(update={"listen": [f"tcp/127.0.0.1:{zenoh_port}"], "connect": []}),
        "daemon": daemon})


TOPICS = ("status", "movelist", "progress")


@contextlib.asynccontextmanager
async def sim_cell(cfg: Config, *, scenario: Scenario | None = None, faults: Faults | None = None,
                   data_dir: str | None = None, zenoh_port: int | None = None,
                   notifier: Notifier | None = None,
                   autostart: bool = True) -> AsyncIterator[tuple[SimController, Daemon]]:
    """A running simulated cell: the SimController (ephemeral ports) and a started Daemon pointed at it.

    The daemon runs in a task; leaving the block triggers its shutdown and waits for it (bounded). Also what
    the end-to-end tests use. ``autostart=False``: the scripted operator waits for ``sim.start_scenario()``.
    """
    sc = scenario_for(cfg) if scenario is None else scenario
    if cfg.link.stream == "egm":  # the EGM port too is chosen free, as the TCP ports are
        cfg = cfg.model_copy(update={"link": cfg.link.model_copy(update={"egm_port": free_udp_port()})})
    async with SimController(cfg, sc, ports=(0, 0), faults=faults, autostart_scenario=autostart) as sim:
        daemon = Daemon(cell_config(cfg, sim, zenoh_port or free_port(), data_dir), notifier=notifier)
        stop = asyncio.Event()
        task = asyncio.create_task(daemon.run(stop.wait), name=f"daemon-{daemon.cell_id}")
        try:
            started = asyncio.ensure_future(daemon.started())
            await asyncio.wait({started, task}, return_when=asyncio.FIRST_COMPLETED)
            if task.done():
                started.cancel()
                task.result()  # raises what stopped the daemon
            yield sim, daemon
        finally:
            stop.set()
            async with asyncio.timeout(daemon.cfg.daemon.shutdown_timeout_s + 5):
                await task


class CycleReport:
    """What the HMI side saw, in order."""

    def __init__(self) -> None:
        self.states: list[str] = []
        self.movelist: MoveListMsg | None = None
        self.workpieces_started: list[int] = []
        self.fault: str | None = None
        self.t0 = time.monotonic()

    def say(self, text: str) -> None:
        print(f"[{time.monotonic() - self.t0:6.2f} s] {text}", flush=True)

    def on_status(self, st: Status) -> None:
        if self.states and self.states[-1] == st.state:
            return
        self.states.append(st.state)
        extra = f" ({st.last_error.reason})" if st.state == "fault" and st.last_error else ""
        self.say(f"state {st.state}{extra}")
        if st.state == "fault":
            self.fault = st.last_error.reason if st.last_error else "fault"

    def on_movelist(self, msg: MoveListMsg) -> None:
        self.movelist = msg
        ml = msg.to_movelist()
        kinds = ", ".join(f"{n} {k}" for k, n in sorted(Counter(m.kind for m in ml.moves).items()))
        self.say(f"move list: {len(ml.moves)} moves ({kinds}), {ml.speed_mm_s:.1f} mm/s, "
                 f"{len(ml.workpieces)} workpieces, direction {ml.direction}")

    def on_progress(self, p: Progress) -> None:
        if not self.workpieces_started or self.workpieces_started[-1] != p.workpiece:
            self.workpieces_started.append(p.workpiece)
            self.say(f"executing workpiece {p.workpiece} of {p.workpieces} (move {p.move} of {p.moves})")

    @property
    def complete(self) -> bool:
        """Executed, then homed, then back at rest (ready for the next batch, or idle)."""
        s = self.states
        if "executing" not in s:
            return False
        after = s[len(s) - 1 - s[::-1].index("executing"):]
        return "homing" in after and after[-1] in ("ready", "idle")


def port_is_free(port: int) -> bool:
    with socket.socket() as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


@contextlib.asynccontextmanager
async def hmi_beside(cfg: Config, daemon: Daemon, config_path: str | None,
                     report: CycleReport) -> AsyncIterator[None]:
    """``smartweldd hmi`` as its own process, pointed at this cycle's daemon, for as long as the cycle runs."""
    from smartweldd.hmi.devcell import HmiProcess

    port = cfg.hmi.port if port_is_free(cfg.hmi.port) else free_port()
    hmi = HmiProcess(daemon.cfg, daemon.cfg.zenoh.listen[0], port=port, config_path=config_path)
    try:
        await asyncio.to_thread(hmi.start)
    except RuntimeError as exc:
        report.say(f"HMI did not start ({exc}); the cycle goes on without it")
        yield
        return
    report.say(f"HMI: open {hmi.url} in a browser to watch the cycle")
    try:
        yield
    finally:
        await asyncio.to_thread(hmi.stop)


async def run_cycle(cfg: Config, *, data_dir: str | None = None, timeout_s: float = 110.0,
                    hmi: bool = False, config_path: str | None = None) -> tuple[int, Daemon]:
    report = CycleReport()
    code = 1
    async with sim_cell(cfg, data_dir=data_dir, autostart=not hmi) as (sim, daemon), \
            (hmi_beside(cfg, daemon, config_path, report) if hmi else contextlib.nullcontext()):
        endpoint = daemon.cfg.zenoh.listen[0]
        report.say(f"sim controller on 127.0.0.1:{sim.ports[0]}/{sim.ports[1]}, daemon {daemon.cell_id} "
                   f"on {endpoint}, speed x{sim.speed_factor:g}")
        if daemon.recorder.live is not None:
            report.say(f"Foxglove: open a Foxglove WebSocket connection to {daemon.recorder.live.url} (live view)")
        if hmi:
            sim.start_scenario()  # once the HMI is up, so the page shows the whole cycle
        try:
            async with ZenohClient([endpoint], prefix=cfg.zenoh.prefix, cell_id=daemon.cell_id) as client, \
                    asyncio.timeout(timeout_s):
                while not report.complete and report.fault is None:
                    ev = await client.next_event(topics=TOPICS, timeout_s=timeout_s)
                    if isinstance(ev.payload, Status):
                        report.on_status(ev.payload)
                    elif isinstance(ev.payload, MoveListMsg):
                        report.on_movelist(ev.payload)
                    elif isinstance(ev.payload, Progress):
                        report.on_progress(ev.payload)
            code = 0 if report.complete else 1
        except TimeoutError:
            report.say(f"timed out after {timeout_s:.0f} s in state {report.states[-1:] or ['?']}")
    m = daemon.metrics
    if m.demos:
        mcap = m.demos[0]
        report.say(f"MCAP file: {mcap.resolve()}")
        pngs = sorted(mcap.parent.glob(f"{mcap.name[:-len('.mcap')]}*.png"))
        if pngs:
            report.say(f"plots: {', '.join(p.name for p in pngs)}")
    if m.stop_to_movelist_s is not None:
        note = ""
        if sim.speed_factor > 1.0:
            # the demonstration came faster than a person makes it, so less of it was processed before the
            # press than in a real cell: not the latency figure (that is bench.perf, at 1x)
            note = (f"; the sim ran x{sim.speed_factor:g}, so less was processed before the press than at 1x: "
                    "python -m smartweldd.bench.perf --only latency measures it at 1x")
        report.say(f"stop-recording press -> move list published: {m.stop_to_movelist_s * 1000:.0f} ms "
                   f"({m.samples_recorded} samples{note})")
    if code == 0:
        report.say(f"cycle complete: {' -> '.join(report.states)}; "
                   f"{len(report.workpieces_started)} workpieces executed")
    elif report.fault:
        report.say(f"cycle failed: {report.fault}")
    return code, daemon


def _link_up(e: ClientEvent) -> bool:
    return isinstance(e.payload, Status) and e.payload.controller_link == "up"


def _movelist_or_fault(e: ClientEvent) -> bool:
    return e.topic == "movelist" or (isinstance(e.payload, Status) and e.payload.state == "fault")


async def bench_latency(cfg: Config, cases: list[tuple[str, int]], data_dir: str | None = None) -> list[dict[str, Any]]:
    """Stop press -> move list on the HMI, at real speed (speed factor 1: the full 250 Hz stream).

    Measured twice per case on the same clock: in the daemon (button frame handled -> ``publish`` called) and
    at a Zenoh client (button frame handled -> move list received by the client).
    """
    rows = []
    for family, seed in cases:
        for pattern_file in (cfg.daemon.pattern_file, None):
            c = cfg.model_copy(update={
                "sim": cfg.sim.model_copy(update={"family": family, "seed": seed, "speed_factor": 1.0}),
                "daemon": cfg.daemon.model_copy(update={"pattern_file": pattern_file, "write_plots": False,
                                                        "auto_confirm": False})})
            sc = scenario_for(c)
            async with sim_cell(c, scenario=sc, data_dir=data_dir, autostart=False) as (sim, daemon), \
                    ZenohClient([daemon.cfg.zenoh.listen[0]], cell_id=daemon.cell_id) as hmi:
                await hmi.wait_for(_link_up, timeout_s=10.0)
                sim.start_scenario()
                ev = await hmi.wait_for(_movelist_or_fault, timeout_s=sc.duration_s + 60)
                t_client = time.monotonic()
                m = daemon.metrics
                ok = ev.topic == "movelist" and m.stop_press_mono is not None
                rows.append({"demo": f"{family}:{seed}", "duration_s": sc.recording.duration_s,
                             "samples": m.samples_recorded, "workpieces": len(daemon.pattern.workpieces),
                             "ok": ok, "daemon_ms": (m.stop_to_movelist_s or float("nan")) * 1e3,
                             "client_ms": (t_client - (m.stop_press_mono or t_client)) * 1e3,
                             "process_ms": (m.processing_s or float("nan")) * 1e3})
                r = rows[-1]
                print(f"{r['demo']:<12} {r['duration_s']:5.1f} s {r['samples']:6d} samples "
                      f"{r['workpieces']} wp  "
                      f"daemon {r['daemon_ms']:6.0f} ms  client {r['client_ms']:6.0f} ms  "
                      f"pipeline {r['process_ms']:6.0f} ms  {'ok' if ok else 'FAILED'}", flush=True)
    return rows


def run(args: argparse.Namespace) -> int:
    cfg = load_config(args.config)
    configure_logging("console", level=logging.INFO if args.verbose else logging.WARNING)
    if args.bench:
        cases = [(c.split(":")[0], int(c.split(":")[1])) for c in args.bench.split(",")]
        rows = asyncio.run(bench_latency(cfg, cases, data_dir=args.data_dir))
        for wp in sorted({r["workpieces"] for r in rows}):
            vals = sorted(r["client_ms"] for r in rows if r["workpieces"] == wp and r["ok"])
            if vals:
                print(f"median over {len(vals)} ({wp} workpiece(s)): {vals[len(vals) // 2]:.0f} ms "
                      f"(min {vals[0]:.0f}, max {vals[-1]:.0f})")
        return 0 if all(r["ok"] for r in rows) else 1
    code, _ = asyncio.run(run_cycle(cfg, data_dir=args.data_dir, timeout_s=args.timeout, hmi=not args.no_hmi,
                                    config_path=args.config))
    return code


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="smartweldd-demo-cycle", description=__doc__.splitlines()[0])
    add_arguments(parser)
    args = parser.parse_args(argv)
    try:
        return run(args)
    except SmartweldError as exc:
        print(f"demo cycle: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        # asyncio.run cancelled the cycle first: the motion was aborted and the sim, daemon and HMI closed
        print("demo cycle: interrupted; the robot was stopped and everything closed", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
