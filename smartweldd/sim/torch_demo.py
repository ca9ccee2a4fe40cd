"""Demonstrations with a deliberately tipped torch: work angles of 30-60 deg, travel angles of 0-15 deg. Pure.

The operator model (:mod:`smartweldd.sim.operator`) was calibrated on recordings where the operator meant the
torch to be vertical; its tilt (1.5-12.5 deg, azimuth fixed in the base frame) is how far they missed. Nobody
has recorded this cell with a deliberately tipped torch, so the model here is an assumption, stated so it can
be checked against the first real recording:

- the operator picks a work angle and a travel angle per primitive (:func:`draw_angles`): most seams keep one
  pair throughout, some change it at a primitive (a fillet on one side, a lap on the next);
- the angle changes over ``BLEND_MM`` around the junction (at a sharp corner, where they stop, that is
  during the approach to the corner);
- they hold it with a slow wobble (0.1-0.3 Hz, the heading wobble's band) of ``WOBBLE_DEG`` per skill;
  the tilt the calibrated model adds on top of a vertical torch is not added again (it is that wobble);
- the heading (tool x projected on the table) is the calibrated one: the tipped frame keeps it
  (:func:`smartweldd.pipeline.torch.tool_matrix`).

``truth["torch"]`` lists each primitive's (work, travel) pair in degrees, travel positive for push.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from smartweldd.pipeline.torch import tool_matrix
from smartweldd.sim.operator import smooth_noise
from smartweldd.sim.seams import Prim, prim_length, prim_points, prim_tangent

Array = NDArray[np.float64]

#: std of the slow angle wobble (deg) while the operator holds a deliberate angle
WOBBLE_DEG = {"expert": 0.8, "novice": 1.2, "shaky": 1.8}
#: the operator changes the angle over this many mm either side of a junction
BLEND_MM = 3.0
#: and turns the torch with the seam smoothly over this long (s)
TIME_SMOOTH_S = 0.5


@dataclass(frozen=True)
class TorchDemo:
    """Per-primitive deliberate angles (deg): work signed (+ = body to the left of travel), push signed
    (+ = push, - = drag), and the wobble std (deg)."""

    work_deg: tuple[float, ...]
    push_deg: tuple[float, ...]
    wobble_deg: float

    def truth(self) -> list[dict[str, float]]:
        return [{"work_deg": w, "push_deg": p} for w, p in zip(self.work_deg, self.push_deg, strict=True)]


def draw_angles(rng: np.random.Generator, n_prims: int, skill: str,
                work_range_deg: tuple[float, float] = (30.0, 60.0),
                travel_range_deg: tuple[float, float] = (0.0, 15.0)) -> TorchDemo:
    """One pair for the seam, changed at each primitive with probability 0.25 (same side, same push/drag)."""
    side = -1.0 if rng.random() < 0.5 else 1.0
    push = 1.0 if rng.random() < 0.6 else -1.0
    w = float(rng.uniform(*work_range_deg))
    p = float(rng.uniform(*travel_range_deg))
    ws: list[float] = []
    ps: list[float] = []
    for _ in range(n_prims):
        if ws and rng.random() < 0.25:
            w = float(rng.uniform(*work_range_deg))
            p = float(rng.uniform(*travel_range_deg))
        ws.append(side * w)
        ps.append(push * p)
    return TorchDemo(tuple(ws), tuple(ps), WOBBLE_DEG.get(skill, 1.2))


def _seam_table(prims: list[Prim], step: float = 0.1) -> tuple[Array, Array, Array, Array]:
    """Dense seam points (M, 2), arc length (M,), primitive index (M,) and tangent (M,) rad."""
    xy, s, idx, tg = [], [], [], []
    s0 = 0.0
    for i, p in enumerate(prims):
        L = prim_length(p)
        k = max(2, math.ceil(L / step) + 1)
        u = np.linspace(0.0, 1.0, k)
        xy.append(prim_points(p, u))
        s.append(s0 + u * L)
        idx.append(np.full(k, i))
        tg.append(prim_tangent(p, u))
        s0 += L
    return np.concatenate(xy), np.concatenate(s), np.concatenate(idx), np.concatenate(tg)


def tipped_poses(T_upright: Array, dt_s: float, prims: list[Prim], plan: TorchDemo,
                 rng: np.random.Generator) -> Array:
    """base_from_tool (N, 4, 4): the operator model's poses ``T_upright`` (either operator model) with the
    torch tipped to the deliberate angles of ``plan``; position and heading (tool x on the table) kept."""
    heading = np.arctan2(T_upright[:, 1, 0], T_upright[:, 0, 0])
    pos = T_upright[:, :3, 3]
    XY, S, _idx, TG = _seam_table(prims)
    _d, j = cKDTree(XY).query(pos[:, :2])
    s = S[j]
    # the angle as a function of arc length: steps at the junctions, smoothed over +-BLEND_MM
    ends = np.cumsum([prim_length(p) for p in prims])
    w_s = np.full(len(s), plan.work_deg[0])
    p_s = np.full(len(s), plan.push_deg[0])
    for i in range(1, len(prims)):
        x = np.clip((s - (ends[i - 1] - BLEND_MM)) / (2 * BLEND_MM), 0.0, 1.0)
        x = x * x * (3 - 2 * x)
        w_s += x * (plan.work_deg[i] - plan.work_deg[i - 1])
        p_s += x * (plan.push_deg[i] - plan.push_deg[i - 1])
    n = len(s)
    wob = math.radians(plan.wobble_deg) * smooth_noise(rng, n, dt_s, 0.2, 2)
    # the seam frame the operator holds the angle in: the tangent, turned over +-BLEND_MM round a corner (the
    # table's own tangent jumps there, and a torch following it would jump by the corner's angle)
    tg = np.unwrap(TG)
    k = max(1, round(2 * BLEND_MM / 0.1))
    pad = np.concatenate([np.full(k, tg[0]), tg, np.full(k, tg[-1])])
    tg_s = np.convolve(pad, np.ones(k) / k, mode="same")[k:-k]
    tangent = np.interp(s, S, tg_s)
    # ... and smoothed over TIME_SMOOTH_S: the projection of a wandering torch on the seam jumps back and forth
    # near a corner, and the operator's hand does not
    m = max(1, round(TIME_SMOOTH_S / dt_s))
    if m > 1 and n > m:
        padt = np.concatenate([np.full(m, tangent[0]), tangent, np.full(m, tangent[-1])])
        tangent = np.convolve(padt, np.ones(m) / m, mode="same")[m:-m]
    T = np.zeros((n, 4, 4))
    T[:, :3, :3] = tool_matrix(heading, tangent, np.radians(w_s) + wob[:, 0], np.radians(p_s) + wob[:, 1])
    T[:, :3, 3] = pos
    T[:, 3, 3] = 1.0
    return T
