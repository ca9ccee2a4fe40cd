"""The seam: what the pipeline extracts from one demonstration, before it becomes a move list.

This is the contract between the extraction stages (recording -> Seam, smartweldd.pipeline.extract) and the
program stages (Seam + pattern -> MoveList, smartweldd.pipeline.program). Pure data, no I/O.

Geometry is in the robot base frame, mm. The torch is vertical (tool z along base -z); its *heading* is the angle
(rad, about base +z, counter-clockwise from base +x) of the tool x axis in the table plane. Headings are
*unwrapped* along the seam (continuous, may leave [-pi, pi]) so J6 winding is explicit: never wrap them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class Segment:
    """One primitive of the seam, in travel order.

    kind "line": start/end are the least-squares end points.
    kind "arc": center/radius from the circle fit, ``sweep_rad`` signed (+ ccw seen from above), start/end on
    the fitted circle. The program stage splits arcs into MoveC pieces of at most ``max_arc_sweep_deg``.
    ``heading_start_rad``/``heading_end_rad``: unwrapped torch heading at the ends (equal on a line; on an arc
    they differ by ``sweep_rad``, because the torch turns with the arc).
    ``work_rad``/``push_rad``: the torch's work and travel (push positive) angle in the seam frame of this
    segment (smartweldd.pipeline.torch); 0 and 0 is the thesis's vertical torch.
    """

    kind: Literal["line", "arc"]
    start_mm: Vec3
    end_mm: Vec3
    heading_start_rad: float
    heading_end_rad: float
    center_mm: Vec3 | None = None
    radius_mm: float | None = None
    sweep_rad: float | None = None
    #: the demonstrated seam's segment indices this one draws (a start moved into a side joins two halves)
    source: tuple[int, ...] = ()
    work_rad: float = 0.0
    push_rad: float = 0.0

    @property
    def tilted(self) -> bool:
        return self.work_rad != 0.0 or self.push_rad != 0.0

    def tangent_at(self, s: NDArray[np.float64]) -> NDArray[np.float64]:
        """Travel direction in the table plane (rad, not unwrapped) at fractions s in [0, 1]."""
        s = np.asarray(s, dtype=float)
        if self.kind == "line":
            d = np.subtract(self.end_mm, self.start_mm)
            return np.full(s.shape, float(np.arctan2(d[1], d[0])))
        assert self.center_mm is not None and self.sweep_rad is not None
        c = self.center_mm
        a0 = np.arctan2(self.start_mm[1] - c[1], self.start_mm[0] - c[0])
        return np.asarray(a0 + s * self.sweep_rad + np.sign(self.sweep_rad) * np.pi / 2)

    @property
    def length_mm(self) -> float:
        if self.kind == "arc":
            assert self.radius_mm is not None and self.sweep_rad is not None
            return abs(self.radius_mm * self.sweep_rad)
        return float(np.linalg.norm(np.subtract(self.end_mm, self.start_mm)))

    def point_at(self, s: NDArray[np.float64]) -> NDArray[np.float64]:
        """Points (N, 3) at fractions s in [0, 1] along the segment."""
        s = np.asarray(s, dtype=float)
        if self.kind == "line":
            a, b = np.asarray(self.start_mm), np.asarray(self.end_mm)
            return a[None] + s[:, None] * (b - a)[None]
        assert self.center_mm is not None and self.radius_mm is not None and self.sweep_rad is not None
        c = np.asarray(self.center_mm)
        a0 = np.arctan2(self.start_mm[1] - c[1], self.start_mm[0] - c[0])
        ang = a0 + s * self.sweep_rad
        z = self.start_mm[2] + s * (self.end_mm[2] - self.start_mm[2])
        return np.stack([c[0] + self.radius_mm * np.cos(ang), c[1] + self.radius_mm * np.sin(ang), z], axis=1)

    def heading_at(self, s: NDArray[np.float64]) -> NDArray[np.float64]:
        s = np.asarray(s, dtype=float)
        return self.heading_start_rad + s * (self.heading_end_rad - self.heading_start_rad)


@dataclass(frozen=True)
class ReviewItem:
    """A reason to doubt segment ``segment`` (index into ``Seam.segments``): the operator should look at it."""

    segment: int
    reason: str


@dataclass(frozen=True)
class Seam:
    """The extracted skill: geometry, where the torch re-orients, speed, height, direction.

    ``corner_after[i]`` is True when the junction after segment i is a sharp corner (>= corner_min_deg) that
    needs a MoveJ re-orientation; for a closed seam the last entry is the closing junction (end -> start).
    Its length is len(segments) - 1 for open seams and len(segments) for closed ones.
    ``heading_rel_rad`` is the torch heading relative to the seam tangent that the operator held (constant).
    ``review`` is the confidence verdict: empty when the extraction is confident, else what to check.
    """

    segments: tuple[Segment, ...]
    corner_after: tuple[bool, ...]
    closed: bool
    direction: Literal["cw", "ccw"] | None
    z_mm: float
    speed_mm_s: float
    heading_rel_rad: float
    origin_mm: Vec3
    q_start_deg: tuple[float, ...]
    diagnostics: dict[str, Any] = field(default_factory=dict, compare=False, hash=False)
    review: tuple[ReviewItem, ...] = ()


def tool_matrix_from_heading(heading_rad: NDArray[np.float64] | float) -> NDArray[np.float64]:
    """Vertical torch (tool z = base -z) with tool x at ``heading`` in the table plane: (..., 3, 3)."""
    h = np.asarray(heading_rad, dtype=float)
    c, s = np.cos(h), np.sin(h)
    R = np.zeros((*h.shape, 3, 3))
    R[..., 0, 0] = c
    R[..., 1, 0] = s
    R[..., 0, 1] = s
    R[..., 1, 1] = -c
    R[..., 2, 2] = -1.0
    return R
