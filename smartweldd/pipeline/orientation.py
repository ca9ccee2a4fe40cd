"""Stage 6: the torch heading the operator held, and the heading at every segment end. Pure numpy.

Thesis 3.2.6 copied the demonstrated quaternions at MoveL/MoveJ targets and, on arcs, pointed the tool at the
centre with a concavity-and-direction rule; that rule flipped the torch by 180 deg on partial or reversed
demonstrations and caused 50-58 % of its failed executions. Here the torch is vertical and its heading is
``tangent angle + heading_rel``, where ``heading_rel`` is ONE robust estimate over the whole demonstration:
the circular mean of (recorded heading - travel direction) over the moving samples. Everything is done with
unit complex numbers and unwrapped angles, so a heading crossing +-pi changes nothing. Each segment's
unwrapped heading is then moved by whole turns to the one nearest the heading the operator actually had
there, so the J6 winding follows the demonstration and there is never a flip.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


def heading_rel_rad(heading_rad: Array, vel_xy: Array, moving: BoolArray) -> float:
    """Circular mean of heading minus travel direction over moving samples (rad, in (-pi, pi])."""
    v = vel_xy[:, 0] + 1j * vel_xy[:, 1]
    sp = np.abs(v)
    use = moving & (sp > 1e-6)
    if not use.any():
        return 0.0
    # exp(i heading) * conj(v) = |v| exp(i (heading - travel)): weighted by speed, since a direction measured
    # while barely moving is mostly noise
    z = np.exp(1j * heading_rad[use]) * np.conj(v[use])
    return float(np.angle(np.sum(z)))


def nearest_turn(model_rad: float, recorded_rad: float) -> float:
    """``model_rad + 2 pi k`` nearest ``recorded_rad``."""
    return float(model_rad + 2 * np.pi * np.round((recorded_rad - model_rad) / (2 * np.pi)))


def segment_headings(tangent_start_rad: list[float], sweeps_rad: list[float], corner_before: list[bool],
                     h_rel: float, recorded_start_rad: list[float]) -> list[tuple[float, float]]:
    """Unwrapped (heading_start, heading_end) per segment.

    ``tangent_start_rad[k]`` is the travel direction at the start of segment k (any branch); ``sweeps_rad[k]``
    its signed sweep (0 for lines); ``corner_before[k]`` whether a MoveJ re-orients before it (True for
    k = 0);
    ``recorded_start_rad[k]`` the operator's unwrapped heading near its start. Headings are continuous across
    smooth junctions and kinks (a kink turns the tangent by its angle, the heading follows), and at corners
    restart on the whole turn nearest the recording.
    """
    out: list[tuple[float, float]] = []
    prev_end_tan = 0.0
    for k, (tan0, sw) in enumerate(zip(tangent_start_rad, sweeps_rad, strict=True)):
        # continue the tangent angle from the previous end by the wrapped turn: never a jump of 2 pi
        tan = tan0 if k == 0 else prev_end_tan + float(np.angle(np.exp(1j * (tan0 - prev_end_tan))))
        h0 = tan + h_rel
        if k == 0 or corner_before[k]:
            h0 = nearest_turn(h0, recorded_start_rad[k])
            tan = h0 - h_rel
        out.append((h0, h0 + sw))
        prev_end_tan = tan + sw
    return out
