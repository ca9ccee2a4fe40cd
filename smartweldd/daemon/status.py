"""The cell status: what the HMI (Zenoh), systemd (sd_notify STATUS=) and every log line say about the cell."""

from __future__ import annotations

import time
from datetime import UTC, datetime

from smartweldd.adapters.logging import CellLogContext
from smartweldd.adapters.sdnotify import Notifier
from smartweldd.adapters.zenoh_api import ZenohApi
from smartweldd.api.models import ErrorCode, ErrorInfo, Progress, SeamStop, Status
from smartweldd.cell import machine as m
from smartweldd.daemon.demo import DemoState
from smartweldd.daemon.weldrun import weld_process
from smartweldd.protocol.messages import Progress as LinkProgress


class StatusBoard:
    """Keeps the state's start time, the last error and the execution progress; publishes the status."""

    def __init__(self, cell_id: str, machine: m.CellMachine, demo: DemoState, notifier: Notifier,
                 log_ctx: CellLogContext) -> None:
        self.cell_id, self.machine, self.demo, self.notifier, self.log_ctx = (
            cell_id, machine, demo, notifier, log_ctx)
        #: where the status goes (set by the daemon while Zenoh is open)
        self.api: ZenohApi | None = None
        self.last_error: ErrorInfo | None = None
        self.progress: Progress | None = None
        #: where the last arc fault stopped the robot (daemon/weldrun.py)
        self.stopped_at: SeamStop | None = None
        self._since = datetime.now(UTC)
        self._since_mono = time.monotonic()

    def on_transition(self, before: m.State, event: m.Event, error_code: ErrorCode | None) -> str | None:
        """The machine left ``before`` on ``event``; returns the fault reason when it entered ``fault``."""
        after = self.machine.state
        self._since = datetime.now(UTC)
        self._since_mono = time.monotonic()
        reason = self.machine.context.fault_reason if after is m.State.FAULT else None
        if after is m.State.FAULT:
            code = error_code or ("link" if isinstance(event, m.ControllerLost) else "failed")
            self.last_error = ErrorInfo(code=code, reason=reason or event.name)
        elif before is m.State.IDLE or after is m.State.RECORDING:
            self.last_error = None  # a new cycle starts
        if after is not m.State.EXECUTING:
            self.progress = None
        return reason

    def tell(self, reason: str, code: ErrorCode = "failed") -> None:
        """A failure that is not a fault (a file that could not be written) in ``last_error``, published now."""
        self.last_error = ErrorInfo(code=code, reason=reason)
        self.publish()

    def on_progress(self, ev: LinkProgress) -> None:
        """The controller started move ``ev.move_index`` of the executing list."""
        ml = self.demo.movelist
        if ml is None or self.machine.state is not m.State.EXECUTING:
            return
        if not 0 <= ev.move_index < len(ml.moves):
            return
        move = ml.moves[ev.move_index]
        wps = ml.workpieces
        self.progress = Progress(demo_id=self.demo.demo_id, move=ev.move_index + 1, moves=len(ml.moves),
                                 workpiece=wps.index(move.workpiece) + 1, workpieces=len(wps),
                                 kind=move.kind, role=move.role)
        if self.api is not None:
            self.api.publish_progress(self.progress)
        self.publish()

    def status(self) -> Status:
        ctx = self.machine.context
        return Status(cell_id=self.cell_id, state=self.machine.state.value, since=self._since,
                      age_s=max(0.0, time.monotonic() - self._since_mono), demo_id=self.demo.demo_id,
                      controller_link="up" if ctx.link_up else "down", progress=self.progress,
                      last_error=self.last_error, has_movelist=self.demo.movelist is not None,
                      weld_process=weld_process(self.demo.movelist), stopped_at=self.stopped_at)

    def update_log_context(self) -> None:
        self.log_ctx.update(state=self.machine.state.value, demo_id=self.demo.demo_id, cell_id=self.cell_id)

    def publish(self) -> None:
        self.update_log_context()
        st = self.status()
        if self.api is not None:
            self.api.publish_status(st)
        self.notifier.notify(f"STATUS={st.state}" + (f" ({st.last_error.reason[:200]})"
                                                      if st.state == "fault" and st.last_error else ""))
