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

from collections.abc import Sequence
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
    #: sample i is file line ``i + line_offset`` (a CSV), or None (messages then say "sample i")
    line_offset: int | None = None

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0])

    @property
    def rate_hz(self) -> float:
        return float((len(self.t_s) - 1) / self.duration_s)


def _where(i: int, line_offset: int | None) -> str:
    return f"line {i + line_offset}" if line_offset is not None else f"sample {i}"


def validate_recording(t_s: Array, q_deg: Array, source: str = "<memory>",
                       line_offset: int | None = None, *, copy: bool = True) -> Recording:
    """Check a recording and return it as a :class:`Recording` (float64 copies).

    ``line_offset`` maps sample index i to a file line ``i + line_offset`` in messages (2 for a CSV with one
    header line); without it messages say "sample i". ``copy=False`` keeps the caller's arrays (a loader that
    built them for this recording alone; a 1 h CSV holds 50 MB of them).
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
    # t and q checked apart: stacking them would copy the whole recording once more
    bad_t, bad_q = ~np.isfinite(t), ~np.isfinite(q)
    if bad_t.any() or bad_q.any():
        i = int(np.flatnonzero(bad_t | bad_q.any(axis=1))[0])
        j = 0 if bad_t[i] else 1 + int(np.flatnonzero(bad_q[i])[0])
        value = t[i] if j == 0 else q[i, j - 1]
        kind = "NaN" if np.isnan(value) else "infinite value"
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
    if copy:
        t, q = t.copy(), q.copy()
    return Recording(t_s=t, q_deg=q, source=source, line_offset=line_offset)


#: how far a recorded joint may pass a configured limit (encoder noise at a hard stop) before it is refused
LIMIT_TOLERANCE_DEG = 0.5
#: the slack J6 gets on each side (see check_joint_limits)
J6_TURN_DEG = 360.0


def check_joint_limits(rec: Recording, lower_deg: Sequence[float], upper_deg: Sequence[float]) -> None:
    """Refuse a recording whose joints leave ``[lower_deg, upper_deg]`` (6 values each, deg).

    Run before any heavy work: a recording in the wrong unit (degrees scaled once more by 57.3) or a corrupt
    joint otherwise goes through the whole pipeline and comes out as thousands of workspace problems that
    never name the cause. J1..J5 must lie inside their limits, J6 within one turn of them. Raises
    RecordingError naming the joint, the sample (and line), the value and the limits; the first offending
    sample in time is reported.
    """
    lo = np.asarray(lower_deg, dtype=float) - LIMIT_TOLERANCE_DEG
    hi = np.asarray(upper_deg, dtype=float) + LIMIT_TOLERANCE_DEG
    # J6 only within one turn of its range: the planner chooses each workpiece's J6 branch itself (thesis 3.1),
    # so only the torch angle modulo 360 of the demonstration matters
    lo[5] -= J6_TURN_DEG
    hi[5] += J6_TURN_DEG
    out = (rec.q_deg < lo) | (rec.q_deg > hi)
    rows = np.flatnonzero(out.any(axis=1))
    if rows.size == 0:
        return
    i = int(rows[0])
    j = int(np.flatnonzero(out[i])[0])
    v = float(rec.q_deg[i, j])
    n_bad = int(out[:, j].sum())
    lim_lo, lim_hi = lo[j] + LIMIT_TOLERANCE_DEG, hi[j] - LIMIT_TOLERANCE_DEG
    raise RecordingError(
        f"J{j + 1} = {v:.1f} deg at {_where(i, rec.line_offset)} (t = {rec.t_s[i]:g} s) is outside the joint "
        f"limits [{lim_lo:g}, {lim_hi:g}] deg ({n_bad} of {len(rec.t_s)} samples of J{j + 1} are); "
        "is the recording in degrees?", path=rec.source,
        line=None if rec.line_offset is None else i + rec.line_offset)
