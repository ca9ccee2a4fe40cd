"""``python -m smartweldd.bench.memory``: the memory bounds of issue 15, measured.

- ``recorder``: one 10 min recording at 250 Hz (150 000 samples) through the daemon's real Recorder and MCAP
  writer (its own thread), fed on an asyncio loop in 100 ms bursts of 25 samples (4x real time, so it takes
  2.5 min); reports the process's peak RSS, the bytes the sample buffer holds, and the longest the loop was
  blocked (a 5 ms ticker measures lateness; on a loaded machine that includes the OS's scheduling) while
  recording, during the stop -> hand-off to processing, and while the processing runner checks the recording
  (in a thread, as the daemon does).
- ``process``: a 1 h CSV at 250 Hz (900 000 rows: the start pose held for most of the hour, then a real
  demonstration) through ``smartweldd process`` in a child process; reports its peak RSS.
"""

from __future__ import annotations

import argparse
import asyncio
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
DEMO = REPO / "tests" / "data" / "bench" / "c004_polygon" / "demo.csv"


def _peak_rss_mb(who: int = resource.RUSAGE_SELF) -> float:
    return resource.getrusage(who).ru_maxrss / 1024  # KiB on Linux


async def _ticker(lag: list[float], period_s: float = 0.005) -> None:
    loop = asyncio.get_running_loop()
    while True:
        t = loop.time()
        await asyncio.sleep(period_s)
        lag.append(loop.time() - t - period_s)


async def bench_recorder(minutes: float, speedup: float) -> dict[str, float]:
    from smartweldd.adapters.logging import CellLogContext
    from smartweldd.config import Config
    from smartweldd.daemon.demo import DemoState
    from smartweldd.daemon.metrics import Metrics
    from smartweldd.daemon.processing import _checked_recording
    from smartweldd.daemon.recorder import Recorder
    from smartweldd.daemon.tasks import BackgroundTasks
    from smartweldd.protocol.messages import Joints

    with tempfile.TemporaryDirectory(prefix="smartweldd-mem-") as tmp:
        cfg = Config().model_copy(update={"daemon": Config().daemon.model_copy(update={"data_dir": tmp})})
        demo, metrics = DemoState(), Metrics()
        rec = Recorder(cfg, demo, metrics, BackgroundTasks(5.0), model=cfg.robot.model(),
                       log_ctx=CellLogContext())
        rss0 = _peak_rss_mb()
        n = int(minutes * 60 * 250)
        rng = np.random.default_rng(1)
        q0 = np.array([0.0, 20.0, 30.0, 0.0, 40.0, -120.0])
        lag: list[float] = []
        ticker = asyncio.create_task(_ticker(lag))
        rec.start()
        burst = 25
        for i0 in range(0, n, burst):
            for i in range(i0, min(n, i0 + burst)):
                q = q0 + 5.0 * np.sin(i / 2500.0) + rng.normal(0, 0.01, 6)
                j1, j2, j3, j4, j5, j6 = (float(x) for x in q)  # six joints, as Joints types them
                rec.on_joints(Joints(sample=i, t_ms=i * 4, joints_deg=(j1, j2, j3, j4, j5, j6)))
            await asyncio.sleep(burst / 250.0 / speedup)
        rec_lag = max(lag)
        rec_p99 = float(np.percentile(lag, 99))
        rec_med = float(np.median(lag))
        lag.clear()
        t0 = time.perf_counter()
        rec.stop()  # the hand-off: the buffer becomes demo.t_s / demo.q_deg
        handoff_s = time.perf_counter() - t0
        await asyncio.sleep(0.05)
        handoff_lag = max([*lag, handoff_s])
        # the processing runner's checks of the recording (validate, joint limits), off the loop as it runs them
        lag.clear()
        t0 = time.perf_counter()
        await asyncio.to_thread(_checked_recording, demo.t_s, demo.q_deg, "bench", cfg)
        checks_s = time.perf_counter() - t0
        await asyncio.sleep(0.05)
        checks_lag = max(lag)
        await rec.close()
        ticker.cancel()
        return {"samples": float(n), "rss_before_mb": rss0, "peak_rss_mb": _peak_rss_mb(),
                "stop_call_ms": handoff_s * 1e3, "checks_ms": checks_s * 1e3,
                "max_loop_lag_checks_ms": checks_lag * 1e3,
                "buffer_bytes_per_sample": (demo.t_s.nbytes + demo.q_deg.nbytes) / n,  # type: ignore[union-attr]
                "loop_lag_recording_median_ms": rec_med * 1e3, "loop_lag_recording_p99_ms": rec_p99 * 1e3,
                "max_loop_lag_recording_ms": rec_lag * 1e3, "max_loop_lag_handoff_ms": handoff_lag * 1e3}


def make_long_csv(path: Path, hours: float = 1.0, rate_hz: float = 250.0) -> None:
    from smartweldd.adapters.recording_io import load_csv

    rec = load_csv(DEMO)
    demo_t = rec.t_s - rec.t_s[0]
    n = int(hours * 3600 * rate_hz)
    t = np.arange(n) / rate_hz
    hold = t[-1] - demo_t[-1] - 1.0
    q = np.empty((n, 6))
    m = t < hold
    q[m] = rec.q_deg[0] + np.random.default_rng(1).normal(0, 0.002, (int(m.sum()), 6))
    for j in range(6):
        q[~m, j] = np.interp(t[~m] - hold, demo_t, rec.q_deg[:, j])
    with path.open("w") as f:
        f.write("t,j1,j2,j3,j4,j5,j6,v1,v2,v3,v4,v5,v6\n")
        np.savetxt(f, np.column_stack([t, q, np.zeros((n, 6))]), fmt=["%.4f"] + ["%.5f"] * 6 + ["%.4f"] * 6,
                   delimiter=",")


def bench_process(hours: float) -> dict[str, float]:
    with tempfile.TemporaryDirectory(prefix="smartweldd-mem-") as tmp:
        csv = Path(tmp) / "demo1h.csv"
        make_long_csv(csv, hours)
        t0 = time.perf_counter()
        r = subprocess.run([sys.executable, "-m", "smartweldd", "process", str(csv), "-o", str(Path(tmp) / "ml.json")],
                           capture_output=True, text=True, check=False)
        wall = time.perf_counter() - t0
        if r.returncode != 0:
            raise SystemExit(f"process failed ({r.returncode}): {r.stderr}")
        return {"rows": hours * 3600 * 250, "csv_mb": csv.stat().st_size / 1e6,
                "peak_rss_mb": _peak_rss_mb(resource.RUSAGE_CHILDREN), "wall_s": wall}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m smartweldd.bench.memory", description=__doc__.split("\n\n")[0])
    ap.add_argument("what", choices=["recorder", "process", "all"], nargs="?", default="all")
    ap.add_argument("--minutes", type=float, default=10.0, help="recorder: recording length (default 10)")
    ap.add_argument("--speedup", type=float, default=4.0, help="recorder: feed this much faster than real time")
    ap.add_argument("--hours", type=float, default=1.0, help="process: CSV length (default 1)")
    args = ap.parse_args(argv)
    if args.what in ("recorder", "all"):
        res = asyncio.run(bench_recorder(args.minutes, args.speedup))
        print("recorder: " + ", ".join(f"{k} {v:.1f}" for k, v in res.items()), flush=True)
    if args.what in ("process", "all"):
        res = bench_process(args.hours)
        print("process: " + ", ".join(f"{k} {v:.1f}" for k, v in res.items()), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
