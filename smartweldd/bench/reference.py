"""The ideal program for a truth: what a perfect extraction would output. Pure.

Used to check the scorer (a perfect program must pass every criterion, a damaged one must fail the right one)
and as the "truth" row of the benchmark that shows the scorer is not the bottleneck.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from smartweldd.kinematics import quat_from_matrix
from smartweldd.movelist import Move, MoveList, RobTarget
from smartweldd.pipeline.seam import tool_matrix_from_heading
from smartweldd.sim.demo import transform_truth_prims
from smartweldd.sim.seams import junction_turns_deg, prim_points, prim_tangent, reverse_prims


def _rt(xy: Any, z: float, heading_rad: float) -> RobTarget:
    q = quat_from_matrix(tool_matrix_from_heading(heading_rad))
    return RobTarget((float(xy[0]), float(xy[1]), float(z)), tuple(float(x) for x in q))  # type: ignore[arg-type]


def ideal_movelist(truth: dict[str, Any], *, reverse_even: bool = False, turn_deg: float = 0.0,
                   offset_mm: tuple[float, float] = (0.0, 0.0), speed_mm_s: float | None = None,
                   approach_mm: float = 50.0, skip_corners: bool = False) -> MoveList:
    """MoveL per line, MoveC per <= 90 deg of arc, MoveJ at every corner >= 30 deg, for every workpiece.

    ``turn_deg`` turns the torch on copies (workpiece >= 2); ``offset_mm`` shifts every weld point (to make a
    program that is wrong by a known amount); ``skip_corners`` leaves out the corner MoveJs.
    """
    side, phi = float(truth["side"]), math.radians(float(truth["phi_deg"]))
    z = float(truth["z"])
    off = np.asarray(offset_mm, dtype=float)
    moves: list[Move] = []
    for k, pose in enumerate(truth["pattern"], start=1):
        prims = transform_truth_prims(truth["prims"], np.asarray(truth["origin"]), pose)
        back = reverse_even and k % 2 == 0
        if back:
            prims = reverse_prims(prims)
        extra = (math.pi if back else 0.0) + (math.radians(turn_deg) if k > 1 else 0.0)

        def heading(p: dict[str, Any], u: float) -> float:
            return float(prim_tangent(p, np.array([u]))[0]) + side * math.pi / 2 + phi + extra  # noqa: B023

        p0 = prim_points(prims[0], np.array([0.0]))[0] + off
        h0 = heading(prims[0], 0.0)
        moves.append(Move("MoveJ", "approach", k, _rt(p0, z + approach_mm, h0)))
        moves.append(Move("MoveL", "approach", k, _rt(p0, z, h0)))
        turns = junction_turns_deg(prims, False)
        for i, p in enumerate(prims):
            if p["type"] == "line":
                moves.append(Move("MoveL", "weld", k, _rt(np.asarray(p["p1"]) + off, z, heading(p, 1.0))))
            else:
                n = max(1, math.ceil(abs(math.degrees(p["sweep"])) / 90.0 - 1e-9))
                for j in range(n):
                    um, ue = (j + 0.5) / n, (j + 1.0) / n
                    via = _rt(prim_points(p, np.array([um]))[0] + off, z, heading(p, um))
                    end = _rt(prim_points(p, np.array([ue]))[0] + off, z, heading(p, ue))
                    moves.append(Move("MoveC", "weld", k, end, via))
            if i < len(turns) and abs(turns[i]) >= 30.0 and not skip_corners:
                nxt = prims[i + 1]
                pt = prim_points(nxt, np.array([0.0]))[0] + off
                moves.append(Move("MoveJ", "weld", k, _rt(pt, z, heading(nxt, 0.0))))
        last = moves[-1].target
        moves.append(Move("MoveL", "depart", k, RobTarget((last.pos_mm[0], last.pos_mm[1], z + approach_mm),
                                                           last.quat_wxyz)))
    v = float(truth["v_nominal"]) if speed_mm_s is None else speed_mm_s
    return MoveList(v, truth["direction"], (0.0, 0.0, 30.0, 0.0, 60.0, -180.0), tuple(moves))
