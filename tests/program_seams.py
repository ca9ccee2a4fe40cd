"""Hand-made seams for the program-stage tests (lines, arcs, corners, closed and open), and the bench truths
turned into Seam objects, so the program, planning and feasibility tests do not depend on extraction."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from smartweldd.kinematics import ik
from smartweldd.pipeline.seam import Seam, Segment, tool_matrix_from_heading

BENCH = Path(__file__).parent / "data" / "bench"


def _tangent(p: dict, s: float) -> float:
    if p["type"] == "line":
        return math.atan2(p["p1"][1] - p["p0"][1], p["p1"][0] - p["p0"][0])
    a = p["a0"] + s * p["sweep"]
    return a + math.copysign(math.pi / 2, p["sweep"])


def seam_from_prims(prims: list[dict], z: float, closed: bool, side: float = -1.0, phi_deg: float = 0.0,
                    speed: float = 8.0, corner_min_deg: float = 30.0,
                    q_start: tuple[float, ...] | None = None) -> Seam:
    """Segments from bench-style primitives; heading = tangent + side*90 deg + phi, unwrapped."""
    off = side * math.pi / 2 + math.radians(phi_deg)
    segs: list[Segment] = []
    prev_end = None
    for p in prims:
        t0, t1 = _tangent(p, 0.0), _tangent(p, 1.0)
        h0 = t0 + off
        if prev_end is not None:
            h0 = prev_end + (h0 - prev_end + math.pi) % (2 * math.pi) - math.pi
        h1 = h0 + (t1 - t0)
        if p["type"] == "line":
            segs.append(Segment("line", (*p["p0"], z), (*p["p1"], z), h0, h0))
        else:
            c, r, a0, sw = p["center"], p["radius"], p["a0"], p["sweep"]
            st = (c[0] + r * math.cos(a0), c[1] + r * math.sin(a0), z)
            en = (c[0] + r * math.cos(a0 + sw), c[1] + r * math.sin(a0 + sw), z)
            segs.append(Segment("arc", st, en, h0, h1, (c[0], c[1], z), r, sw))
        prev_end = h1
    n = len(segs)
    corners = []
    for i in range(n if closed else n - 1):
        a, b = segs[i], segs[(i + 1) % n]
        turn = (b.heading_start_rad - a.heading_end_rad + math.pi) % (2 * math.pi) - math.pi
        corners.append(abs(math.degrees(turn)) >= corner_min_deg)
    total = segs[-1].heading_end_rad - segs[0].heading_start_rad
    direction = None
    if closed:
        direction = "ccw" if total > 0 else "cw"
    if q_start is None:
        q_start = operator_start(segs)
    return Seam(tuple(segs), tuple(corners), closed, direction, z, speed, off, segs[0].start_mm,
                tuple(q_start))


def operator_start(segs: list[Segment]) -> tuple[float, ...]:
    """The joints an operator would hold at the first point: the IK solution whose J6 branch keeps the
    demonstration's own winding inside +-270 deg (J6 ~ J1 - heading + 11 deg on the GoFa, vertical torch)."""
    p = np.asarray(segs[0].start_mm)
    j1 = math.degrees(math.atan2(p[1], p[0]))
    h = np.degrees([s.heading_start_rad for s in segs] + [segs[-1].heading_end_rad])
    j6 = j1 - h[0] + 11.0
    rel = -(h - h[0])
    j6 += 360.0 * round((0.5 * (-270 - rel.min() + 270 - rel.max()) - j6) / 360.0)
    T = np.eye(4)
    T[:3, :3] = tool_matrix_from_heading(segs[0].heading_start_rad)
    T[:3, 3] = p
    r = ik(T, np.array([j1, 20.0, 40.0, 0.0, 30.0, j6]), iters=80)
    assert r.ok[0], "test seam start out of reach"
    return tuple(float(x) for x in r.q_deg)


def bench_seam(case: str) -> Seam:
    t = json.loads((BENCH / case / "truth.json").read_text())
    return seam_from_prims(t["prims"], t["z"], t["closed"], t["side"], t["phi_deg"], t["v_nominal"],
                           q_start=tuple(t["q_start"]))


def square(center=(600.0, 0.0), size=80.0, z=10.0, cw=True, rot_deg=0.0) -> Seam:
    """A closed square with four 90 deg corners."""
    c = np.asarray(center)
    pts = [(-1, -1), (-1, 1), (1, 1), (1, -1)] if cw else [(-1, -1), (1, -1), (1, 1), (-1, 1)]
    R = np.array([[math.cos(math.radians(rot_deg)), -math.sin(math.radians(rot_deg))],
                  [math.sin(math.radians(rot_deg)), math.cos(math.radians(rot_deg))]])
    P = [c + R @ (np.asarray(p) * size / 2) for p in pts]
    prims = [{"type": "line", "p0": list(P[i]), "p1": list(P[(i + 1) % 4])} for i in range(4)]
    return seam_from_prims(prims, z, True)


def slot(center=(600.0, 0.0), length=80.0, r=25.0, z=10.0) -> Seam:
    """A closed ccw slot: two lines joined smoothly by two 180 deg arcs (no corners)."""
    cx, cy = center
    h = length / 2
    prims = [
        {"type": "line", "p0": [cx - h, cy - r], "p1": [cx + h, cy - r]},
        {"type": "arc", "center": [cx + h, cy], "radius": r, "a0": -math.pi / 2, "sweep": math.pi},
        {"type": "line", "p0": [cx + h, cy + r], "p1": [cx - h, cy + r]},
        {"type": "arc", "center": [cx - h, cy], "radius": r, "a0": math.pi / 2, "sweep": math.pi},
    ]
    return seam_from_prims(prims, z, True)


def open_l(start=(560.0, -40.0), z=10.0) -> Seam:
    """An open seam: a line, a sharp 90 deg corner, a line, then a 90 deg arc."""
    x, y = start
    prims = [
        {"type": "line", "p0": [x, y], "p1": [x + 60, y]},
        {"type": "line", "p0": [x + 60, y], "p1": [x + 60, y + 50]},
        {"type": "arc", "center": [x + 30, y + 50], "radius": 30.0, "a0": 0.0, "sweep": math.pi / 2},
    ]
    return seam_from_prims(prims, z, False)
