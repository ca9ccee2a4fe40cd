"""Stage 7: the weld speed and height. Pure numpy.

Thesis 3.2.7 averaged the TCP speed over *all* samples, so every second of dwell at the start, the end and the
corners dragged the programmed speed down (by 5-15 % on the bench-public recordings). Here it is the mean
speed over the moving samples only, which is the operator's travel speed along the seam.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from smartweldd.pipeline.robust import median

Array = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


def travel_speed_mm_s(speed_mm_s: Array, moving: BoolArray) -> float:
    """Mean TCP speed over the moving samples (mm/s)."""
    if not moving.any():
        return 0.0
    return float(np.mean(speed_mm_s[moving]))


def seam_height_mm(z_mm: Array, moving: BoolArray) -> float:
    """Seam height: median TCP z over the moving samples (robust to a torch lifted at a corner)."""
    zz = z_mm[moving] if moving.any() else z_mm
    return median(zz)


def shoelace_area_mm2(xy: Array) -> float:
    """Signed area of the closed polygon xy (M, 2): positive for counter-clockwise."""
    x, y = xy[:, 0], xy[:, 1]
    return float(0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))
