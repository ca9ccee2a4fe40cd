"""How well ``[torch] mode = "demonstrated"`` recovers deliberate torch angles, on simulated lead-throughs.

``.venv/bin/python -m smartweldd.sim.torch_accuracy [N [FAMILIES]]`` simulates N demonstrations per family
with a torch tipped 30-60 deg (work) and 0-15 deg push or drag (:mod:`smartweldd.sim.torch_demo`), runs the
extraction and the fit (the stages ``process`` runs), and prints the share of fitted primitives whose two
angles are within 3 deg of the truth. A fitted segment is judged against the true primitive under its
midpoint.
"""

from __future__ import annotations

import math
import sys

import numpy as np

from smartweldd.config import parse_config
from smartweldd.errors import SmartweldError
from smartweldd.pipeline.extract import extract_seam
from smartweldd.pipeline.torch import torch_for_seam
from smartweldd.sim.demo import make_case
from smartweldd.sim.seams import prim_points

FAMILIES = ("open", "lshape", "kinks", "wp2", "polygon", "slot", "rounded_rect", "wp3")


def case_errors(family: str, seed: int, skill: str) -> list[float]:
    """Worst of (work, travel) error (deg) per fitted segment of one simulated demonstration."""
    case = make_case(family, seed, skill, 100.0, torch_angles=True)
    cfg = parse_config({"torch": {"mode": "demonstrated"}}, environ={})
    model = cfg.robot.model()
    seam = extract_seam(case.recording, cfg.pipeline, model)
    seam, _fits = torch_for_seam(seam, case.recording.q_deg, cfg.torch, model)
    prims = case.truth["prims"]
    dense = [prim_points(p, np.linspace(0.0, 1.0, 200)) for p in prims]
    out = []
    for sg in seam.segments:
        mid = sg.point_at(np.array([0.5]))[0, :2]
        k = int(np.argmin([np.min(np.linalg.norm(d - mid, axis=1)) for d in dense]))
        t = case.truth["torch"][k]
        out.append(max(abs(math.degrees(sg.work_rad) - t["work_deg"]),
                       abs(math.degrees(sg.push_rad) - t["push_deg"])))
    return out


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    n = int(args[0]) if args else 2
    families = args[1].split(",") if len(args) > 1 else list(FAMILIES)
    all_err: list[float] = []
    for fam in families:
        for seed in range(n):
            skill = ("expert", "novice", "shaky")[seed % 3]
            try:
                e = case_errors(fam, seed, skill)
            except RuntimeError as exc:  # the simulator found no IK-feasible tipped demonstration
                print(f"{fam:13s} seed {seed} {skill:7s} not simulated: {exc}", flush=True)
                continue
            except SmartweldError as exc:  # an extraction failure is a result to report
                print(f"{fam:13s} seed {seed} {skill:7s} extraction failed: {exc}", flush=True)
                continue
            all_err.extend(e)
            print(f"{fam:13s} seed {seed} {skill:7s} {len(e)} primitives, worst {max(e):.2f} deg, "
                  f"within 3 deg {sum(x <= 3.0 for x in e)}/{len(e)}", flush=True)
    if all_err:
        a = np.asarray(all_err)
        print(f"all: {int(np.sum(a <= 3.0))}/{len(a)} primitives within 3 deg ({np.mean(a <= 3.0):.1%}); "
              f"median error {np.median(a):.2f} deg, p95 {np.percentile(a, 95):.2f} deg")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
