"""Stage 1-3: tool path from the joints, low-pass filtering, speed and dwell detection. Pure numpy/scipy.

Thesis 3.1 filtered the TCP with a centred moving average whose length was a number of *samples*; here every
window is in seconds so the same config works at 50, 100 and 250 Hz. The filter is a Savitzky-Golay smoother
(quadratic) over ``filter_window_s``: it removes the operator's 8-12 Hz tremor (tens of um) while keeping the
curvature of small arcs better than a moving average of the same length. The geometric fit later uses the raw
TCP (resampled by arc length), so the filter only shapes the speed profile and the arc-length parametrisation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from smartweldd.kinematics import RobotModel, fk
from smartweldd.pipeline.robust import median

Array = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


FK_CHUNK = 4096


@dataclass(frozen=True)
class ToolPath:
    """Per-sample tool pose in the base frame: TCP (N, 3) mm, tool-x heading (N,) rad *unwrapped*, tilt."""

    pos_mm: Array
    heading_rad: Array
    tilt_deg: Array


def tool_path(q_deg: Array, model: RobotModel) -> ToolPath:
    """Vectorised FK of a whole recording. The heading is the tool x axis projected into the table plane.

    It is unwrapped with np.unwrap, so a heading that crosses +-pi stays continuous (the wrap at -pi broke the
    thesis's experiment 1, thesis 3.2.2).
    """
    q = np.atleast_2d(q_deg)
    pos = np.empty((len(q), 3))
    x_axis = np.empty((len(q), 3))
    tz = np.empty(len(q))
    # in chunks: FK builds every link frame (N, 7, 4, 4); whole 10-minute recordings would not stay in cache
    for a in range(0, len(q), FK_CHUNK):
        T = fk(q[a:a + FK_CHUNK], model)
        pos[a:a + FK_CHUNK] = T[:, :3, 3]
        x_axis[a:a + FK_CHUNK] = T[:, :3, 0]
        tz[a:a + FK_CHUNK] = T[:, 2, 2]
    heading = np.unwrap(np.arctan2(x_axis[:, 1], x_axis[:, 0]))
    tilt = np.degrees(np.arccos(np.clip(-tz, -1.0, 1.0)))
    return ToolPath(pos_mm=pos, heading_rad=heading, tilt_deg=tilt)


def window_samples(t_s: Array, window_s: float, *, minimum: int = 3) -> int:
    """An odd number of samples spanning ``window_s`` at the recording's median rate."""
    dt = median(np.diff(t_s))
    n = round(window_s / dt)
    n = max(minimum, n)
    if n % 2 == 0:
        n += 1
    limit = len(t_s) if len(t_s) % 2 == 1 else len(t_s) - 1
    return max(1, min(n, limit))


def smooth(x: Array, t_s: Array, window_s: float) -> Array:
    """Savitzky-Golay (order 2) along axis 0 over ``window_s`` seconds; edges by polynomial fit."""
    n = window_samples(t_s, window_s, minimum=5)
    if n < 5:
        return np.array(x, dtype=float)
    return savgol_quadratic(np.asarray(x, dtype=float), n)


def savgol_quadratic(x: Array, window: int) -> Array:
    """Savitzky-Golay smoothing (polynomial order 2) along axis 0, with scipy's ``mode="interp"`` ends.

    Written in numpy because importing scipy.signal for this one call cost 0.6 s of every ``smartweldd
    process`` run (its budget is 1.5 s). Matches ``scipy.signal.savgol_filter(x, window, 2, axis=0,
    mode="interp")`` to rounding (tested): the interior is a convolution with the least-squares smoothing
    coefficients, and the first/last ``window // 2`` samples take the value of a quadratic fitted to the
    first/last whole window.
    """
    if window % 2 == 0:
        window += 1
    half = window // 2
    n = x.shape[0]
    if n < window:
        return x.copy()
    u = np.arange(-half, half + 1, dtype=float)
    A = np.vander(u, 3, increasing=True)  # (window, 3): 1, u, u^2
    P = np.linalg.pinv(A)  # rows: coefficients of 1, u, u^2 as weights over the window
    flat = x.reshape(n, -1)
    out = np.empty_like(flat)
    # interior: the fitted value at u = 0 is the dot product with P[0]; a sliding window view vectorises it
    win = np.lib.stride_tricks.sliding_window_view(flat, window, axis=0)  # (n - window + 1, cols, window)
    out[half:n - half] = win @ P[0]
    for lo, rows in ((0, np.arange(0, half)), (n - window, np.arange(n - half, n))):
        coef = P @ flat[lo:lo + window]  # (3, cols)
        uu = (rows - lo - half).astype(float)
        out[rows] = np.vander(uu, 3, increasing=True) @ coef
    return out.reshape(x.shape)


def speed_mm_s(pos_f_mm: Array, t_s: Array) -> Array:
    """TCP speed (N,) from the filtered path, central differences on the actual time stamps."""
    v = np.gradient(pos_f_mm, t_s, axis=0)
    return np.asarray(np.linalg.norm(v, axis=1))


def chord_speed_mm_s(pos_f_mm: Array, t_s: Array, window_s: float) -> Array:
    """Displacement over a centred window divided by its duration (N,).

    Jitter while the operator holds still (a shaky operator's tremor makes the instantaneous speed flicker
    above 1 mm/s at a corner, bench-public c004) averages out over the window; steady travel gives its speed.
    """
    n = len(t_s)
    h = max(1, window_samples(t_s, window_s) // 2)
    i0 = np.clip(np.arange(n) - h, 0, n - 1)
    i1 = np.clip(np.arange(n) + h, 0, n - 1)
    d = np.linalg.norm(pos_f_mm[i1] - pos_f_mm[i0], axis=1)
    return np.asarray(d / np.maximum(t_s[i1] - t_s[i0], 1e-9))


def runs(mask: BoolArray) -> list[tuple[int, int, bool]]:
    """Maximal runs of equal values: (i0, i1 exclusive, value)."""
    m = np.asarray(mask, dtype=bool)
    if m.size == 0:
        return []
    edges = np.flatnonzero(m[1:] != m[:-1]) + 1
    starts = np.concatenate([[0], edges])
    ends = np.concatenate([edges, [m.size]])
    return [(int(a), int(b), bool(m[a])) for a, b in zip(starts, ends, strict=True)]


def moving_mask(pos_f_mm: Array, t_s: Array, *, dwell_speed_mm_s: float, min_dwell_s: float,
                window_s: float) -> BoolArray:
    """True where the operator travels along the seam; False in dwells (start, end, corners).

    A sample is still when its chord speed is below ``dwell_speed_mm_s``. Still runs shorter than
    ``min_dwell_s`` are slow-downs, not dwells, and count as moving; moving runs that travel less than 2 mm
    between two dwells are fidgeting inside one dwell and count as still.
    """
    v = chord_speed_mm_s(pos_f_mm, t_s, min(window_s, min_dwell_s))
    moving = v >= dwell_speed_mm_s
    # 1) fidgets: short moving bursts inside a dwell
    for a, b, val in runs(moving):
        if val and a > 0 and b < len(moving):
            travel = float(np.sum(np.linalg.norm(np.diff(pos_f_mm[a:b + 1], axis=0), axis=1)))
            if travel < 2.0:
                moving[a:b] = False
    # 2) slow-downs: short still runs between moving ones (interior only; start/end pauses stay)
    for a, b, val in runs(moving):
        if not val and a > 0 and b < len(moving) and t_s[b - 1] - t_s[a] < min_dwell_s:
            moving[a:b] = True
    return moving
