"""The weld process of the executing program, seen from the daemon (issue 14).

- **Which mode runs.** The move list's ``weld`` entry says none, arc or dry run; the status carries it
  (``weld_process``) and EXECUTE carries it to the controller (``codec.execute_message``).
- **The run log.** Every execution of a program with a weld process (arc or dry run) is written to its own
  MCAP, ``<demo_id>-weld<n>.mcap`` (the demonstration's file is finished once processing ends): the mode, each
  ARC frame as a foxglove.Log line and as ``/cell/arc`` (smartweld.ArcEvent, with the move, workpiece,
  distance along the move and TCP position), the controller errors, the state changes, and how it ended.
- **Where it stopped.** An arc fault (ARC NO_IGNITION / ARC_LOST) sets ``stopped_at`` on the status and adds
  the workpiece and the TCP position to the fault reason, so an operator (or a restart with
  ``EXECUTE(from_index = move)``) knows where the weld broke off.

A program without a weld process (``process = "none"``, the default) writes no run log, and the status
says ``weld_process: "none"``: nothing else changes for the thesis's torch mock-up.
"""

from __future__ import annotations

import itertools
from typing import TYPE_CHECKING, Literal

from smartweldd.adapters.logging import get_logger
from smartweldd.api.models import SeamStop
from smartweldd.protocol.constants import ArcEvent
from smartweldd.protocol.messages import ArcReport, ControllerError

if TYPE_CHECKING:
    from smartweldd.adapters.mcap.writer import DemoWriter
    from smartweldd.daemon.recorder import Recorder
    from smartweldd.daemon.status import StatusBoard
    from smartweldd.daemon.tasks import BackgroundTasks
    from smartweldd.movelist import MoveList

log = get_logger("smartweldd.daemon")

_MODE_TEXT = {"arc": "arc (welding)", "dry_run": "dry run (the arc stays off)", "none": "none (torch mock-up)"}


WeldProcessName = Literal["none", "arc", "dry_run"]


def weld_process(ml: MoveList | None) -> WeldProcessName | None:
    """The move list's weld process: "none", "arc" or "dry_run" (None without a move list)."""
    if ml is None:
        return None
    weld = ml.extras.get("weld")
    p = weld.get("process") if isinstance(weld, dict) else None
    if p == "arc":
        return "arc"
    return "dry_run" if p == "dry_run" else "none"


class WeldRun:
    """One per daemon: the run log of the executing program and where an arc fault stopped it."""

    def __init__(self, recorder: Recorder, board: StatusBoard, tasks: BackgroundTasks) -> None:
        self.recorder, self.board, self.tasks = recorder, board, tasks
        self.writer: DemoWriter | None = None
        #: the ARC frames of the current run, in order
        self.events: list[ArcReport] = []
        self._fault: ArcReport | None = None

    def started(self, ml: MoveList, demo_id: str | None, from_index: int = 0) -> None:
        """EXECUTE is about to go out for ``ml``."""
        self.close("a new execution started")
        self.events.clear()
        self._fault = None
        self.board.stopped_at = None
        process = weld_process(ml) or "none"
        log.info("execution_weld_process", process=process)
        if process == "none":
            return
        base = demo_id or "run"
        data_dir = self.recorder.data_dir
        run_id = next(f"{base}-weld{n}" for n in itertools.count(1)
                      if not any((data_dir / f"{base}-weld{n}{s}").exists() for s in (".mcap", ".mcap.part")))
        try:
            self.writer = self.recorder.new_writer(run_id, kind="weld_run", demo=base, weld_process=process,
                                                   from_index=from_index)
        except OSError as exc:  # the weld still runs; the journal has the events
            log.error("weld_run_log_failed", error=str(exc))
            self.writer = None
            return
        self.writer.add_log("info", f"execution of {len(ml.moves)} moves from move {from_index}: weld process "
                                    f"{_MODE_TEXT[process]}")
        self.writer.add_movelist(ml.to_dict())

    def on_arc(self, ev: ArcReport) -> None:
        """An ARC frame from the controller."""
        self.events.append(ev)
        text = ev.describe()
        if ev.is_fault:
            log.error("arc_fault", arc=ev.event.name, move=ev.move_index, workpiece=ev.workpiece,
                      along_mm=round(ev.along_mm, 2), pos_mm=[round(x, 2) for x in ev.pos_mm])
            self._fault = ev
            self.board.stopped_at = SeamStop(
                event="no_ignition" if ev.event == ArcEvent.NO_IGNITION else "arc_lost",
                move_index=ev.move_index, workpiece=ev.workpiece, along_mm=max(0.0, ev.along_mm),
                pos_mm=ev.pos_mm)
            self.board.publish()
        else:
            log.info("arc_event", arc=ev.event.name, move=ev.move_index)
        if self.writer is not None:
            self.writer.add_log("error" if ev.is_fault else "info", f"arc: {text}")
            self.writer.add_arc({"event": ev.event.name.lower(), "move_index": ev.move_index,
                                 "workpiece": ev.workpiece, "along_mm": ev.along_mm, "pos_mm": list(ev.pos_mm),
                                 "t_ms": ev.t_ms})

    def on_error(self, ev: ControllerError) -> None:
        if self.writer is not None:
            self.writer.add_log("error", f"controller error: {ev.describe()}")

    def on_transition(self, before: str, after: str, event: str, reason: str | None) -> None:
        if self.writer is not None:
            self.writer.add_transition(before, after, event, reason)

    def fault_detail(self) -> str | None:
        """Where the last arc fault of this run stopped the robot, for the fault reason."""
        ev = self._fault
        if ev is None:
            return None
        x, y, z = ev.pos_mm
        return (f"workpiece {ev.workpiece}, move {ev.move_index}, {ev.along_mm:.1f} mm along it, TCP at "
                f"({x:.1f}, {y:.1f}, {z:.1f}) mm; resume with EXECUTE from move {ev.move_index}")

    def close(self, outcome: str) -> None:
        """The run ended (or another starts): say how, and finish its file off the loop."""
        w, self.writer = self.writer, None
        if w is None:
            return
        w.add_log("info", f"execution ended: {outcome}")
        self.tasks.spawn(self.recorder.finish(w), "weld-run-finish")
