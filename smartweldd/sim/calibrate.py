"""Measure demonstrations against their truth, for bench-public and for the simulator side by side.

    .venv/bin/python -m smartweldd.sim.calibrate [BENCH_PUBLIC_DIR] [--sim N]

For each recording: deviation of the TCP from the nearest true primitive (p50/p90/max), tremor (per-axis std
of the > 5 Hz part), tilt, heading relative to travel (median and wobble), speed variation while moving, dwell
intervals (2 Hz low-passed speed < 1 mm/s) and v_nominal against length / moving time. These are the numbers
the module docstring of :mod:`smartweldd.sim.demo` quotes; run it to check a change of the operator model.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
from scipy.signal import butter, filtfilt

from smartweldd.bench.scoring import dist_matrix, sample_truth
from smartweldd.kinematics import fk

DEFAULT = Path(__file__).resolve().parents[3] / "shared" / "bench-public"


def measure(t: np.ndarray, q: np.ndarray, truth: dict[str, Any]) -> dict[str, Any]:
    T = fk(q)
    P = T[:, :3, 3]
    fs = 1.0 / float(np.median(np.diff(t)))
    D, _ = dist_matrix(P[:, :2], truth["prims"])
    dev = D.min(0)
    b, a = butter(3, 2.0 / (fs / 2), "low")
    lp = filtfilt(b, a, P, axis=0)
    vel = np.gradient(lp, t, axis=0)
    v = np.linalg.norm(vel, axis=1)
    moving = v > 1.5
    still = v < 1.0
    bh, ah = butter(3, 5.0 / (fs / 2), "high")
    hp = filtfilt(bh, ah, P, axis=0)
    heading = np.arctan2(T[:, 1, 0], T[:, 0, 0])
    travel = np.arctan2(vel[:, 1], vel[:, 0])
    rel = np.degrees(np.angle(np.exp(1j * (heading - travel))))[moving]
    edges = np.flatnonzero(np.diff(np.r_[0, still.astype(int), 0]))
    spans = [float(t[min(e, len(t) - 1)] - t[s]) for s, e in zip(edges[::2], edges[1::2], strict=True)]
    dwells = [round(d, 2) for d in spans if d > 0.3]
    tru = sample_truth(truth["prims"])
    length = float(np.sum(np.linalg.norm(np.diff(tru, axis=0), axis=1)))
    t_still = float(np.sum(still)) / fs
    return {"skill": truth["skill"], "rate": int(fs + 0.5),
            "dev p50/p90/max": [round(float(x), 2) for x in (*np.percentile(dev, [50, 90]), dev.max())],
            "tremor um": round(1000 * float(hp[:, 0].std()), 0),
            "tilt deg": round(float(np.degrees(np.arccos(np.clip(-T[:, 2, 2], -1, 1))).mean()), 1),
            "heading-travel median/std": [round(float(np.median(rel)), 1), round(float(np.std(rel)), 1)],
            "speed cv": round(float(v[moving].std() / v[moving].mean()), 2),
            "dwells s": dwells,
            "v_nominal / L/t_moving": [round(float(truth["v_nominal"]), 2),
                                       round(length / (float(t[-1] - t[0]) - t_still), 2)]}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("root", nargs="?", default=str(DEFAULT))
    ap.add_argument("--sim", type=int, default=6, help="also measure this many simulated cases")
    args = ap.parse_args(argv)
    root = Path(args.root)
    if root.is_dir():
        for d in sorted(p for p in root.iterdir() if (p / "truth.json").is_file()):
            truth = json.loads((d / "truth.json").read_text())
            data = np.loadtxt(d / "demo.csv", delimiter=",", skiprows=1)
            print(d.name, measure(data[:, 0], data[:, 1:7], truth))
    from smartweldd.sim.demo import make_case
    from smartweldd.sim.operator import SKILLS
    from smartweldd.sim.seams import FAMILIES

    for i in range(args.sim):
        case = make_case(FAMILIES[i % len(FAMILIES)], 1000 + i, SKILLS[i % 3], (50.0, 100.0, 250.0)[i % 3])
        print(f"sim {case.truth['family']}", measure(case.recording.t_s, case.recording.q_deg, case.truth))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
