"""A validated joint recording: the input of the extraction pipeline. Pure numpy, no I/O.

The loaders (``smartweldd.adapters.recording_io``: CSV and MCAP) parse bytes into arrays and hand them to
:func:`validate_recording`, which is the one place that decides whether a demonstration is usable. Every
rejection is a :class:`~smartweldd.errors.RecordingError` (exit code 2) that names the problem and, where
there is one, the line and the column.

Radians rule. A recording is taken to be in radians when *every* joint value of the whole recording lies
within ``+-2*pi`` (6.283). In degrees that would mean all six joints within +-6.3 deg for the entire
demonstration: the GoFa stretched straight up with the wrist at its J5 = 0 singularity, where the torch
cannot reach a table seam at all (a welding pose has J2, J3 and J5 at tens of degrees, see the bench-public
recordings). In radians, on the other hand, every possible pose of the arm satisfies it except a J6 winding
beyond one turn, so the rule
has no false negatives that matter and no false positives on a real weld demonstration.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from smartweldd.errors import RecordingError

Array = NDArray[np.float64]

#: the shortest demonstration worth processing (issue 2: "a recording under 2 s" is bad input)
MIN_DURATION_S = 2.0
#: every |q| below this over a whole recording means radians (see the module docstring)
RADIANS_BOUND = 2.0 * np.pi
COLUMNS = ("t", "j1", "j2", "j3", "j4", "j5", "j6")


@dataclass(frozen=True)
class Recording:
    """Joint positions ``q_deg`` (N, 6) in degrees at strictly increasing times ``t_s`` (N,) in seconds.

    ``source`` names where it came from (a file path), for messages.
    """

    t_s: Array
    q_deg: Array
    source: str = "<memory>"

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0])

    @property
    def rate_hz(self) -> float:
        return float((len(self.t_s) - 1) / self.duration_s)


def _where(i: int, line_offset: int | None) -> str:
    return f"line {i + line_offset}" if line_offset is not None else f"sample {i}"


def validate_recording(t_s: Array, q_deg: Array, source: str = "<memory>",
                       line_offset: int | None = None) -> Recording:
    """Check a recording and return it as a :class:`Recording` (float64 copies).

    ``line_offset`` maps sample index i to a file line ``i + line_offset`` in messages (2 for a CSV with one
    header line); without it messages say "sample i".
    Raises RecordingError for: wrong shape, NaN/inf (naming line and column), time not strictly increasing
    (naming the line), a duration under 2 s, and joints that look like radians.
    """
    t = np.asarray(t_s, dtype=float)
    q = np.asarray(q_deg, dtype=float)
    if t.ndim != 1:
        raise RecordingError(f"time must be a 1-D array, got shape {t.shape}", path=source)
    if q.ndim != 2 or q.shape[1] != 6:
        raise RecordingError(f"joints must have shape (N, 6), got {q.shape}", path=source)
    if q.shape[0] != t.shape[0]:
        raise RecordingError(f"{t.shape[0]} time stamps but {q.shape[0]} joint samples", path=source)
    if t.shape[0] < 2:
        raise RecordingError(f"recording has {t.shape[0]} sample(s); need at least 2", path=source)
    data = np.column_stack([t, q])
    bad = ~np.isfinite(data)
    if bad.any():
        i, j = np.argwhere(bad)[0]
        kind = "NaN" if np.isnan(data[i, j]) else "infinite value"
        raise RecordingError(f"{kind} in column {COLUMNS[j]!r} at {_where(int(i), line_offset)}", path=source,
                             line=None if line_offset is None else int(i) + line_offset)
    dt = np.diff(t)
    if (dt <= 0).any():
        i = int(np.flatnonzero(dt <= 0)[0]) + 1
        raise RecordingError(
            f"time is not strictly increasing at {_where(i, line_offset)} "
            f"(t = {t[i]:g} s after {t[i - 1]:g} s)",
            path=source, line=None if line_offset is None else i + line_offset)
    duration = float(t[-1] - t[0])
    if duration < MIN_DURATION_S:
        raise RecordingError(f"recording lasts {duration:.3f} s; need at least {MIN_DURATION_S:g} s",
                             path=source)
    if float(np.abs(q).max()) < RADIANS_BOUND:
        raise RecordingError(
            f"joints look like radians (every |q| < {RADIANS_BOUND:.3f} over the whole recording); "
            "joint positions must be in degrees", path=source)
    return Recording(t_s=t.copy(), q_deg=q.copy(), source=source)
