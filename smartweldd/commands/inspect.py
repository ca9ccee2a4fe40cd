"""``smartweldd inspect DEMO.mcap``: a one-screen summary of a demonstration recording.

Duration, samples, rate, gaps, button events, state transitions and moves (by kind and workpiece). Works on a
finished file, on a recovered one, and on an unfinished ``.mcap.part`` (read without its index up to the last
flushed chunk, and said to be partial). Exit 0, or 2 when the file is missing or not an MCAP demonstration.
"""

from __future__ import annotations

import argparse

from smartweldd.commands.arguments import inspect_arguments as add_arguments  # noqa: F401  (the parser)
from smartweldd.diagnostics.demofile import open_demo
from smartweldd.diagnostics.summary import Event, render
from smartweldd.errors import BadInputError
from smartweldd.movelist import MoveList


def run(args: argparse.Namespace) -> int:
    print(summary_text(args.demo, events=args.events))
    return 0


def summary_text(path: str, *, events: int = 8) -> str:
    """The summary of one demonstration file, as ``inspect`` prints it (the HMI's history shows it too)."""
    demo = open_demo(path)
    buttons = [Event(b.t_s, f"{b.button} {'pressed' if b.pressed else 'released'}") for b in demo.buttons]
    transitions = [Event(t.t_s, f"{t.from_state} -> {t.to_state} ({t.event})"
                         + (f": {t.reason}" if t.reason else "")) for t in demo.transitions]
    notes: list[str] = []
    movelist = None
    if demo.movelist is not None:
        try:
            movelist = MoveList.from_dict(demo.movelist, source=f"{path} /demo/movelist")
        except BadInputError as exc:
            notes.append(f"move list unreadable: {exc}")
    proc = demo.processing or {}
    if proc:
        status = "ok" if proc.get("ok") else f"FAILED: {proc.get('error')}"
        dur = proc.get("duration_s")
        notes.append(f"processing {status}" + (f" in {dur * 1000:.0f} ms" if isinstance(dur, float) else "")
                     + f"; pattern of {len((proc.get('pattern') or {}).get('workpieces') or [None])} "
                       "workpiece(s)")
    elif not demo.partial:
        notes.append("processing not recorded")
    if demo.recovered:
        notes.append("recovered at start-up from an unfinished .part file")
    # log lines carry wall-clock stamps; show them on the demonstration's clock like the other events
    t0 = float(demo.meta.get("started_ns", 0)) / 1e9
    errors = [line for line in demo.logs if line.level >= 4]
    for line in errors[:3]:
        notes.append(f"error log at {line.t_s - t0:.2f} s: {line.message}")
    metadata = {"demo": demo.demo_id}
    for key in ("cell_id", "started_utc", "source"):
        if demo.meta.get(key) is not None:
            metadata[key.removesuffix("_utc")] = str(demo.meta[key])
    return render(name=str(path), partial=demo.partial, t_s=demo.t_s, buttons=buttons,
                  transitions=transitions, movelist=movelist, metadata=metadata, notes=notes,
                  event_limit=events)
