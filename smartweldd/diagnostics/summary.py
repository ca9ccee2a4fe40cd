"""The one-screen summary of a demonstration recording (``smartweldd inspect``). Pure: values in, text out.

It answers the first questions about a weld that went wrong: was the recording complete (partial file?),
was the joint stream steady (rate, gaps - a stalled controller link shows as a large dt), did the buttons and
states go as the operator meant (thesis 3.1: up = lead-through, down = start/stop recording), and what program
came out.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from smartweldd.movelist import MoveList
from smartweldd.pipeline.robust import median


@dataclass(frozen=True)
class Timing:
    """Sample timing of a joint stream.

    ``rate_hz`` is the nominal rate (from the median dt), ``gaps`` the count of intervals longer than twice
    the nominal dt, ``largest_dt_s`` the longest interval.
    """

    samples: int
    duration_s: float
    rate_hz: float
    largest_dt_s: float
    gaps: int


def timing(t_s: NDArray[np.float64]) -> Timing:
    t = np.asarray(t_s, dtype=float)
    if t.size < 2:
        return Timing(int(t.size), 0.0, 0.0, 0.0, 0)
    dt = np.diff(t)
    nominal = median(dt)
    rate = 1.0 / nominal if nominal > 0 else 0.0
    return Timing(int(t.size), float(t[-1] - t[0]), rate, float(dt.max()), int(np.sum(dt > 2.0 * nominal)))


@dataclass(frozen=True)
class Event:
    """A timed event for the summary: ``t_s`` from the start of the recording, ``text`` as printed."""

    t_s: float
    text: str


def _moves_block(ml: MoveList) -> list[str]:
    kinds = Counter(m.kind for m in ml.moves)
    by_kind = ", ".join(f"{kinds[k]} {k}" for k in ("MoveL", "MoveC", "MoveJ") if kinds[k])
    lines = [f"moves      {len(ml.moves)}: {by_kind}"
             + f"; speed {ml.speed_mm_s:.2f} mm/s; direction {ml.direction or '-'}"]
    for wp in ml.workpieces:
        mine = [m for m in ml.moves if m.workpiece == wp]
        k = Counter(m.kind for m in mine)
        weld = sum(1 for m in mine if m.role == "weld")
        lines.append(f"  workpiece {wp}: {len(mine)} moves ({weld} weld) "
                     + " ".join(f"{k[x]}x{x}" for x in ("MoveL", "MoveC", "MoveJ") if k[x]))
    return lines


def _events_block(title: str, events: list[Event], limit: int) -> list[str]:
    if not events:
        return [f"{title:<10} none"]
    lines = [f"{title:<10} {len(events)}"]
    shown = events if len(events) <= limit else events[: limit - 1]
    lines += [f"  {e.t_s:8.2f} s  {e.text}" for e in shown]
    if len(events) > limit:
        lines.append(f"  ... {len(events) - len(shown) - 1} more ...")
        lines.append(f"  {events[-1].t_s:8.2f} s  {events[-1].text}")
    return lines


def render(*, name: str, partial: bool, t_s: NDArray[np.float64] | None, buttons: list[Event],
           transitions: list[Event], movelist: MoveList | None, metadata: dict[str, Any] | None = None,
           notes: list[str] | None = None, event_limit: int = 8) -> str:
    """The summary text. ``partial`` marks a recovered or unfinished file (read without its index)."""
    tag = "  [PARTIAL: unfinished file, read up to its last flushed chunk]" if partial else ""
    lines = [f"{name}{tag}"]
    for k, v in (metadata or {}).items():
        lines.append(f"{k:<10} {v}")
    if t_s is None or len(t_s) == 0:
        lines.append("samples    none")
    else:
        tm = timing(t_s)
        lines.append(f"duration   {tm.duration_s:.2f} s")
        lines.append(f"samples    {tm.samples}")
        lines.append(f"rate       {tm.rate_hz:.1f} Hz")
        lines.append(f"gaps       {tm.gaps} (dt > 2x nominal); largest dt {tm.largest_dt_s * 1000:.1f} ms")
    lines += _events_block("buttons", buttons, event_limit)
    lines += _events_block("states", transitions, event_limit)
    if movelist is None:
        lines.append("moves      none recorded")
    else:
        lines += _moves_block(movelist)
    lines += list(notes or [])
    return "\n".join(lines)
