"""``python -m smartweldd.bench.soak --minutes N``: repeated full weld cycles against the simulated cell.

The simulated controller (100 Hz joint stream) runs in this process; the daemon is a real ``smartweldd run``
child process, so what is measured is the daemon alone: its RSS (plus its pipeline worker's), its open file
descriptors and the size of its ``data_dir``, sampled every ``--every`` seconds and after each cycle. Each
cycle is what an operator does: lead-through on, record the scripted demonstration, stop, the move list is
processed, executed (``auto_confirm``, the sim config), and the robot homes (ready again, the list kept);
the next cycle starts with lead-through.

The verdict (issue 15): RSS within 10 % of its value after the first cycle, and flat file descriptors.
Output: one line per sample on stdout (CSV), a summary at the end; ``--csv FILE`` also writes the samples.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from smartweldd.adapters.zenoh_api import ClientEvent, ZenohClient
from smartweldd.api.models import Status
from smartweldd.commands.demo_cycle import free_port, scenario_for
from smartweldd.config import Config, load_config
from smartweldd.sim.controller import SimController
from smartweldd.sim.egm import free_udp_port

REPO = Path(__file__).resolve().parents[2]
SIM_TOML = REPO / "config" / "sim.toml"


@dataclass
class Sample:
    t_s: float
    cycles: int
    rss_mb: float
    worker_rss_mb: float
    fds: int
    disk_mb: float


def _rss_mb(pid: int) -> float:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return 0.0


def _children(pid: int) -> list[int]:
    out: list[int] = []
    try:
        for task in Path(f"/proc/{pid}/task").iterdir():
            out += [int(x) for x in (task / "children").read_text().split()]
    except OSError:
        pass
    return out


def _disk_mb(folder: Path) -> float:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file()) / 1e6


def measure(pid: int, data_dir: Path, t0: float, cycles: int) -> Sample:
    try:
        fds = len(os.listdir(f"/proc/{pid}/fd"))
    except OSError:
        fds = -1
    return Sample(time.monotonic() - t0, cycles, _rss_mb(pid), sum(_rss_mb(c) for c in _children(pid)), fds,
                  _disk_mb(data_dir))


def _state(ev: ClientEvent) -> str | None:
    return ev.payload.state if isinstance(ev.payload, Status) else None


async def soak(minutes: float, every_s: float, data_dir: Path, speed: float, out: list[Sample],
               verbose: bool, stream: str = "egm") -> None:
    base = load_config(SIM_TOML, environ={})
    egm_port = free_udp_port() if stream == "egm" else base.link.egm_port
    cfg: Config = base.model_copy(update={
        "sim": base.sim.model_copy(update={"speed_factor": speed}),
        # liveness as on a cell PC (the sim file's 1 s is for quick tests; this machine's load is not a fault)
        "link": base.link.model_copy(update={"stream_rate_hz": 100.0, "heartbeat_s": 0.5, "peer_timeout_s": 3.0,
                                             "stream": stream, "egm_port": egm_port}),
    })
    async with SimController(cfg, scenario_for(cfg), ports=(0, 0), autostart_scenario=False) as sim:
        cmd, st = sim.ports
        zport = free_port()
        env = {**os.environ, "SMARTWELDD__LINK__COMMAND_PORT": str(cmd), "SMARTWELDD__LINK__STREAM_PORT": str(st),
               "SMARTWELDD__LINK__STREAM": f'"{stream}"', "SMARTWELDD__LINK__EGM_PORT": str(egm_port),
               "SMARTWELDD__LINK__STREAM_RATE_HZ": "100.0", "SMARTWELDD__LINK__HEARTBEAT_S": "0.5",
               "SMARTWELDD__LINK__PEER_TIMEOUT_S": "3.0",
               "SMARTWELDD__DAEMON__EXECUTE_TIMEOUT_S": "1800", "SMARTWELDD__SIM__SPEED_FACTOR": str(speed),
               "SMARTWELDD__DAEMON__DATA_DIR": f'"{data_dir}"', "SMARTWELDD__DAEMON__LOG_FORMAT": '"json"',
               "SMARTWELDD__ZENOH__LISTEN": f'["tcp/127.0.0.1:{zport}"]'}
        proc = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "smartweldd", "run", "--config", str(SIM_TOML), cwd=REPO, env=env,
            stdout=asyncio.subprocess.DEVNULL, stderr=None if verbose else asyncio.subprocess.DEVNULL)
        t0 = time.monotonic()
        cycles = 0
        try:
            async with await _hmi(zport, cfg.daemon.cell_id) as hmi:
                await hmi.wait_for(lambda e: _state(e) == "idle", timeout_s=60.0)
                sampler = asyncio.create_task(_sample_every(proc.pid, data_dir, t0, every_s, out, lambda: cycles))
                try:
                    while time.monotonic() - t0 < minutes * 60:
                        sim.start_scenario()
                        ev = await hmi.wait_for(lambda e: _state(e) in ("executing", "fault"), timeout_s=600.0)
                        if _state(ev) == "fault":  # a fault before execution (a link lost under load): say so
                            raise RuntimeError(f"cycle {cycles + 1} ended in fault: {ev.payload}")
                        # executed and homed: ready again (the move list is kept for another run)
                        ev = await hmi.wait_for(lambda e: _state(e) in ("ready", "idle", "fault"), timeout_s=900.0)
                        if _state(ev) == "fault":
                            raise RuntimeError(f"cycle {cycles + 1} ended in fault: {ev.payload}")
                        cycles += 1
                        s = measure(proc.pid, data_dir, t0, cycles)
                        out.append(s)
                        _print(s)
                finally:
                    sampler.cancel()
        finally:
            proc.terminate()
            try:
                async with asyncio.timeout(10):
                    await proc.wait()
            except TimeoutError:
                proc.kill()
                await proc.wait()


async def _hmi(port: int, cell_id: str) -> ZenohClient:
    """An HMI client, once the daemon's Zenoh router listens (it starts a second or two after the process)."""
    deadline = time.monotonic() + 60.0
    while True:
        client = ZenohClient([f"tcp/127.0.0.1:{port}"], cell_id=cell_id, timeout_s=30.0)
        try:
            await client.__aenter__()
            await client.__aexit__(None, None, None)
            return ZenohClient([f"tcp/127.0.0.1:{port}"], cell_id=cell_id, timeout_s=30.0)
        except Exception:
            if time.monotonic() > deadline:
                raise
            await asyncio.sleep(0.5)


async def _sample_every(pid: int, data_dir: Path, t0: float, every_s: float, out: list[Sample], cycles) -> None:  # type: ignore[no-untyped-def]
    while True:
        await asyncio.sleep(every_s)
        s = measure(pid, data_dir, t0, cycles())
        out.append(s)
        _print(s)


def _print(s: Sample) -> None:
    print(f"{s.t_s:.0f},{s.cycles},{s.rss_mb:.1f},{s.worker_rss_mb:.1f},{s.fds},{s.disk_mb:.1f}", flush=True)


def verdict(samples: list[Sample]) -> str:
    """RSS and fds after each cycle (the same moment of every cycle: homed, ready again) against the first
    cycle's; the samples taken in between show transients too (a plot child's pipe while it draws), so their
    range is printed beside, not judged."""
    ends = [s for s in samples if s.cycles >= 1 and s.t_s >= 0]
    ends = [s for i, s in enumerate(ends) if i == 0 or s.cycles != ends[i - 1].cycles]
    if not ends:
        return "no cycle completed"
    first = ends[0]
    later = [s for s in samples if s.t_s >= first.t_s]
    dev = max(abs(s.rss_mb - first.rss_mb) for s in ends) / first.rss_mb
    fds = [s.fds for s in ends]
    return (f"cycles {samples[-1].cycles} in {samples[-1].t_s / 60:.1f} min; daemon RSS after the first cycle "
            f"{first.rss_mb:.1f} MB, after each later cycle {min(s.rss_mb for s in ends):.1f}.."
            f"{max(s.rss_mb for s in ends):.1f} MB ({dev * 100:.1f} % max deviation, limit 10 %: "
            f"{'ok' if dev <= 0.10 else 'OVER'}; every sample {min(s.rss_mb for s in later):.1f}.."
            f"{max(s.rss_mb for s in later):.1f} MB); worker RSS "
            f"{min(s.worker_rss_mb for s in later):.1f}..{max(s.worker_rss_mb for s in later):.1f} MB; "
            f"fds after each cycle {min(fds)}..{max(fds)} ({'flat' if max(fds) - min(fds) <= 1 else 'NOT flat'}; "
            f"every sample {min(s.fds for s in later)}..{max(s.fds for s in later)}); "
            f"data_dir {samples[-1].disk_mb:.1f} MB")


def plot_csv(csv: Path, png: Path) -> None:
    """The soak curve: daemon and worker RSS, and open fds, over time, from a ``--csv`` file (matplotlib)."""
    from smartweldd.diagnostics.plots import pyplot

    plt = pyplot()
    rows = [line.split(",") for line in csv.read_text().splitlines()[1:] if line]
    t = [float(r[0]) / 60 for r in rows]
    fig, (a, b) = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    a.plot(t, [float(r[2]) for r in rows], label="daemon RSS")
    a.plot(t, [float(r[3]) for r in rows], label="pipeline worker (+ plot child) RSS")
    ends = [i for i in range(len(rows)) if i and rows[i][1] != rows[i - 1][1]]
    a.plot([t[i] for i in ends], [float(rows[i][2]) for i in ends], "o", label="daemon, end of a cycle")
    if ends:
        ref = float(rows[ends[0]][2])
        a.axhspan(ref * 0.9, ref * 1.1, alpha=0.15, label="first cycle +-10 %")
    a.set_ylabel("MB")
    a.legend(fontsize=7)
    b.plot(t, [int(r[4]) for r in rows], drawstyle="steps-post")
    b.set_ylabel("daemon fds")
    b.set_xlabel("minutes")
    fig.tight_layout()
    fig.savefig(png, dpi=90)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m smartweldd.bench.soak", description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=5.0, help="how long to run cycles (default 5)")
    ap.add_argument("--every", type=float, default=30.0, metavar="S", help="sample every S seconds (default 30)")
    ap.add_argument("--speed", type=float, default=8.0,
                    help="simulated seconds per real second (default 8); the stream stays 100 frames/s of wall time")
    ap.add_argument("--data-dir", metavar="DIR", help="the daemon's data_dir (default: a temporary folder)")
    ap.add_argument("--csv", metavar="FILE", help="also write the samples here")
    ap.add_argument("--plot", metavar="PNG", help="with --csv: also draw the curve (needs matplotlib)")
    ap.add_argument("--stream", choices=("egm", "socket"), default="egm",
                    help="the joint stream: egm (250 Hz UDP, the default) or socket (100 Hz JOINTS over TCP)")
    ap.add_argument("--verbose", action="store_true", help="show the daemon's log")
    args = ap.parse_args(argv)
    samples: list[Sample] = []
    with tempfile.TemporaryDirectory(prefix="smartweldd-soak-") as tmp:
        data_dir = Path(args.data_dir or tmp)
        data_dir.mkdir(parents=True, exist_ok=True)
        print("t_s,cycles,daemon_rss_mb,worker_rss_mb,fds,data_dir_mb", flush=True)
        try:
            asyncio.run(soak(args.minutes, args.every, data_dir, args.speed, samples, args.verbose, args.stream))
        finally:
            if args.csv:
                Path(args.csv).write_text("t_s,cycles,daemon_rss_mb,worker_rss_mb,fds,data_dir_mb\n" + "".join(
                    f"{s.t_s:.0f},{s.cycles},{s.rss_mb:.1f},{s.worker_rss_mb:.1f},{s.fds},{s.disk_mb:.1f}\n"
                    for s in samples))
    print(verdict(samples))
    if args.plot and args.csv:
        plot_csv(Path(args.csv), Path(args.plot))
    return 0


if __name__ == "__main__":
    sys.exit(main())
