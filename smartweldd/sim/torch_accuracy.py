"""How well ``[torch] mode = "demonstrated"`` recovers deliberate torch angles through the whole chain.

``.venv/bin/python -m smartweldd.sim.torch_accuracy [--seeds N] [--families F,..] [--operators A,B]
[--pattern STYLE]`` simulates lead-through demonstrations with a torch tipped 30-60 deg (work) and 0-15 deg
push or drag per primitive (:mod:`smartweldd.sim.torch_demo`, operator models A and B), runs
:func:`smartweldd.pipeline.process.process` on each (extraction, the torch fit, planning, the program for
every workpiece of the pattern, the feasibility check), and measures the angles **from the program's
robtargets** (:func:`program_errors`): for every weld move of every workpiece, the torch axis of its target
in the seam frame of that move, against the angles the simulated operator held on the primitive under the
move's midpoint; and the same against the true joint. A (workpiece, segment) counts as within 3 deg when
every weld move of it is, on both angles.

A program the feasibility check refuses is reported with the check's own words (move and joint). A closed
seam cannot be demonstrated with a constant deliberate work angle on this robot (``make_case`` says why): its
demonstration is the first part of it, up to 150 deg of turning.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from smartweldd.config import parse_config
from smartweldd.errors import InfeasibleError, SmartweldError
from smartweldd.kinematics import matrix_from_quat
from smartweldd.movelist import MoveList
from smartweldd.pipeline.pattern import Pattern
from smartweldd.pipeline.process import process
from smartweldd.sim.demo import make_case, transform_truth_prims
from smartweldd.sim.seams import Prim, prim_points, prim_tangent

Array = NDArray[np.float64]
FAMILIES = ("open", "lshape", "kinks", "wp2", "polygon", "slot", "rounded_rect", "wp3")
TOLERANCE_DEG = 3.0


@dataclass
class CaseResult:
    """One simulated demonstration through the chain: the worst error per (workpiece, segment)."""

    name: str
    errors: dict[tuple[int, int], float] = field(default_factory=dict)
    #: the same measured against the true joint (see program_errors)
    to_joint: dict[tuple[int, int], float] = field(default_factory=dict)
    infeasible: str | None = None
    seconds: float = 0.0


def torch_angles_in(t2: Array, quat_wxyz: Array) -> tuple[float, float]:
    """(work, push) in degrees of a robtarget's torch in the seam frame with travel direction ``t2``.

    The torch axis ``a`` points from the wire tip up the body: tool z is ``-a``. In the seam frame (t, n =
    up x t, up): ``a = -sin(push) t + cos(push) (sin(work) n + cos(work) up)`` (smartweldd/pipeline/torch.py).
    """
    t = np.array([t2[0], t2[1], 0.0])
    up = np.array([0.0, 0.0, 1.0])
    n = np.cross(up, t)
    a = -matrix_from_quat(np.asarray(quat_wxyz, dtype=float))[:, 2]
    push = math.degrees(math.asin(max(-1.0, min(1.0, -float(a @ t)))))
    work = math.degrees(math.atan2(float(a @ n), float(a @ up)))
    return work, push


def program_errors(ml: MoveList, prims: list[Prim], truth: dict[str, object]
                   ) -> tuple[dict[tuple[int, int], float], dict[tuple[int, int], float]]:
    """The worst angle error (deg) per (workpiece, segment) of the weld moves, measured on the robtargets, two
    ways: ``(fitted, to_joint)``.

    - ``fitted``: the target's torch in the seam frame of the program's own path (the move's travel
      direction: its chord, or the tangent of its circle at the target), against the angles the operator
      held on the primitive under the move's midpoint. This is the angle the program holds.
    - ``to_joint``: the same torch in the seam frame of the TRUE seam at the point nearest the target: the
      angle to the real joint, which adds the fitted path's own direction error (a short segment's fit can
      be a couple of degrees off the joint) and, on a copy welded backwards, that error twice (its torch is
      mirrored about the fitted path, docs/welding.md).

    A workpiece welded backwards has the left of travel on the other side: its expected work angle is
    negated.
    """
    torch = truth["torch"]
    origin = np.asarray(truth["origin"], dtype=float)
    poses = truth["pattern"]
    assert isinstance(torch, list) and isinstance(poses, list)
    placed = {wp: transform_truth_prims(prims, origin, poses[k]) for k, wp in enumerate(ml.workpieces)}
    u = np.linspace(0.0, 1.0, 2000)
    dense = {wp: [(prim_points(p, u), prim_tangent(p, u)) for p in ps] for wp, ps in placed.items()}
    fitted: dict[tuple[int, int], float] = {}
    joint: dict[tuple[int, int], float] = {}
    prev = np.asarray(ml.moves[0].target.pos_mm, dtype=float)
    for m in ml.moves:
        start, end = prev, np.asarray(m.target.pos_mm, dtype=float)
        prev = end
        seg = m.extras.get("segment")
        if m.role != "weld" or m.kind == "MoveJ" or seg is None or np.linalg.norm((end - start)[:2]) < 2.0:
            continue
        via = np.asarray(m.via.pos_mm[:2]) if m.kind == "MoveC" and m.via is not None else None
        own = _circle_tangent(start[:2], via, end[:2]) if via is not None else (end - start)[:2]
        own = own / np.linalg.norm(own)
        mid = (start[:2] + end[:2]) / 2 if via is None else via
        k = int(np.argmin([np.min(np.linalg.norm(pts - mid, axis=1)) for pts, _tg in dense[m.workpiece]]))
        pts, tg = dense[m.workpiece][k]
        j = int(np.argmin(np.linalg.norm(pts - end[:2], axis=1)))
        t_true = np.array([math.cos(tg[j]), math.sin(tg[j])])
        forward = float(np.dot(own, t_true)) >= 0.0
        want = torch[k]
        assert isinstance(want, dict)
        w_true = float(want["work_deg"]) * (1.0 if forward else -1.0)
        p_true = float(want["push_deg"])
        key = (int(m.workpiece), int(seg))
        for out, t2 in ((fitted, own), (joint, t_true if forward else -t_true)):
            work, push = torch_angles_in(t2, np.asarray(m.target.quat_wxyz))
            out[key] = max(out.get(key, 0.0), abs(work - w_true), abs(push - p_true))
    return fitted, joint


def _circle_tangent(a: Array, v: Array, b: Array) -> Array:
    """The travel direction at ``b`` of the circle through a, v, b (table plane; the chord if collinear)."""
    (ax, ay), (bx, by), (cx, cy) = a, v, b
    d = 2 * (ax * (by - cy) + bx * (cy - ay) + cx * (ay - by))
    if abs(d) < 1e-9:
        return np.asarray(b - a, dtype=float)
    ux = ((ax**2 + ay**2) * (by - cy) + (bx**2 + by**2) * (cy - ay) + (cx**2 + cy**2) * (ay - by)) / d
    uy = ((ax**2 + ay**2) * (cx - bx) + (bx**2 + by**2) * (ax - cx) + (cx**2 + cy**2) * (bx - ax)) / d
    r = np.asarray(b, dtype=float) - np.array([ux, uy])
    t = np.array([-r[1], r[0]])
    return t if float(np.dot(t, np.asarray(b) - np.asarray(v))) >= 0 else -t


def run_case(family: str, seed: int, skill: str, operator: str, pattern: str) -> CaseResult:
    name = f"{family} seed {seed} {skill} operator {operator}"
    t0 = time.perf_counter()
    case = make_case(family, seed, skill, 100.0, pattern=pattern, operator=operator, torch_angles=True)
    cfg = parse_config({"torch": {"mode": "demonstrated"}}, environ={})
    pat = Pattern.from_dict({"workpieces": case.truth["pattern"]})
    r = CaseResult(name)
    try:
        res = process(case.recording, pat, cfg)
    except InfeasibleError as exc:  # the planner names the move and the joint
        lines = [ln.strip(" -") for ln in str(exc).splitlines() if ln.strip()]
        r.infeasible = "; ".join(lines[:2])[:300]
        r.seconds = time.perf_counter() - t0
        return r
    r.errors, r.to_joint = program_errors(res.movelist, case.truth["prims"], case.truth)
    r.seconds = time.perf_counter() - t0
    return r


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m smartweldd.sim.torch_accuracy", description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=4, help="seeds per family, skill and operator (default 4)")
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--families", default=",".join(FAMILIES))
    ap.add_argument("--operators", default="A,B")
    ap.add_argument("--skills", default="expert,novice,shaky")
    ap.add_argument("--pattern", default="rot90", help="workpiece pattern style (default rot90: the demonstrated "
                    "workpiece and a copy turned by 90 deg)")
    args = ap.parse_args(argv)
    all_err: list[float] = []
    all_joint: list[float] = []
    infeasible = skipped = 0
    for fam in args.families.split(","):
        for op in args.operators.split(","):
            for skill in args.skills.split(","):
                for seed in range(args.first_seed, args.first_seed + args.seeds):
                    try:
                        r = run_case(fam, seed, skill, op, args.pattern)
                    except RuntimeError as exc:  # no demonstrable tipped demonstration (make_case says why)
                        skipped += 1
                        print(f"{fam:7s} seed {seed} {skill:7s} {op}: not simulated: {exc}", flush=True)
                        continue
                    except SmartweldError as exc:
                        skipped += 1
                        print(f"{fam:7s} seed {seed} {skill:7s} {op}: extraction failed: {exc}", flush=True)
                        continue
                    if r.infeasible is not None:
                        infeasible += 1
                        print(f"{fam:7s} seed {seed} {skill:7s} {op}: infeasible: {r.infeasible}", flush=True)
                        continue
                    e = list(r.errors.values())
                    all_err.extend(e)
                    all_joint.extend(r.to_joint.values())
                    ok = sum(x <= TOLERANCE_DEG for x in e)
                    okj = sum(x <= TOLERANCE_DEG for x in r.to_joint.values())
                    print(f"{fam:12s} seed {seed} {skill:7s} {op}: {ok}/{len(e)} (workpiece, segment) within "
                          f"{TOLERANCE_DEG:g} deg, worst {max(e):.2f} deg; to the joint {okj}/{len(e)}, worst "
                          f"{max(r.to_joint.values()):.2f} deg ({r.seconds:.0f} s)", flush=True)
    if all_err:
        a = np.asarray(all_err)
        b = np.asarray(all_joint)
        print(f"all: {int(np.sum(a <= TOLERANCE_DEG))}/{len(a)} within {TOLERANCE_DEG:g} deg "
              f"({np.mean(a <= TOLERANCE_DEG):.1%}); median {np.median(a):.2f} deg, p95 "
              f"{np.percentile(a, 95):.2f} deg; to the joint {int(np.sum(b <= TOLERANCE_DEG))}/{len(b)} "
              f"({np.mean(b <= TOLERANCE_DEG):.1%}), p95 {np.percentile(b, 95):.2f} deg; {infeasible} "
              f"infeasible, {skipped} not simulated")
    return 0


if __name__ == "__main__":
    sys.exit(main())
