"""The outside world into state-machine events: controller link events and HMI commands.

Neither decides anything: the machine does (:mod:`smartweldd.cell.machine`). A rejected command answers
``rejected`` with the machine's reason and changes nothing.
"""

from __future__ import annotations

import collections
import time
from typing import TYPE_CHECKING, Any

import numpy as np

from smartweldd.adapters.link import ControllerLink, LinkDown, LinkUp
from smartweldd.adapters.logging import bind_cell_context, get_logger
from smartweldd.api.models import (
    AbortRequest,
    Command,
    DiscardRequest,
    ErrorInfo,
    ExecuteRequest,
    GetMovelistRequest,
    GetStatusRequest,
    HomeRequest,
    MoveListMsg,
    Reply,
    ReprocessRequest,
    SetPatternRequest,
)
from smartweldd.cell import machine as m
from smartweldd.config import WorkspaceConfig
from smartweldd.errors import BadInputError, StateError
from smartweldd.kinematics import fk
from smartweldd.pipeline.pattern import Pattern, first_off_table
from smartweldd.protocol.constants import AbortReason, Button, Colour
from smartweldd.protocol.messages import ArcReport, ButtonEdge, ControllerError, Joints
from smartweldd.protocol.messages import Progress as LinkProgress

if TYPE_CHECKING:
    from smartweldd.daemon.core import Daemon

log = get_logger("smartweldd.daemon")


class LinkInput:
    """Controller link events: samples to the recorder, button edges and link up/down to the machine."""

    def __init__(self, daemon: Daemon) -> None:
        self.d = daemon
        self._seen_edges: collections.deque[int] = collections.deque(maxlen=64)

    async def pump(self, link: ControllerLink) -> None:
        async for ev in link.events():
            try:
                self.on_event(link, ev)
            except Exception:
                log.exception("link_event_failed", link_event=type(ev).__name__)

    def on_event(self, link: ControllerLink, ev: Any) -> None:
        d = self.d
        match ev:
            case Joints():
                d.recorder.on_joints(ev)
            case ButtonEdge():
                self._on_button(ev)
            case LinkUp(session=session, state=state):
                log.info("controller_connected", session=session)
                self._seen_edges.clear()  # a new session numbers its edges afresh
                if state is not None and state.executing and d.machine.state not in (
                        m.State.EXECUTING, m.State.HOMING):
                    self._foreign_motion(link)
                d.try_dispatch(m.ControllerConnected())
                d.tasks.spawn(self._after_connect(link), "link-after-connect")
            case LinkDown(reason=reason, fatal=fatal):
                log.warning("controller_lost", reason=reason, fatal=fatal)
                d.try_dispatch(m.ControllerLost(f"controller link lost: {reason}"))
            case LinkProgress():
                d.board.on_progress(ev)
            case ControllerError():
                log.warning("controller_error", error=ev.describe())
                if d.recorder.writer is not None:
                    d.recorder.writer.add_log("error", f"controller error: {ev.describe()}")
                d.weld.on_error(ev)
            case ArcReport():
                d.weld.on_arc(ev)

    def _foreign_motion(self, link: ControllerLink) -> None:
        """The controller's first STATE says it is moving a program this daemon did not start (e.g. one it
        ran before a restart): abort it, and tell the HMI. Idle is never reported over a moving robot."""
        reason = "the controller was running a program this daemon did not start: it was aborted"
        log.warning("foreign_motion_aborted")
        self.d.board.last_error = ErrorInfo(code="link", reason=reason)
        self.d.tasks.spawn(link.abort(AbortReason.DAEMON), "link-abort-foreign")
        self.d.board.publish()

    async def _after_connect(self, link: ControllerLink) -> None:
        await link.start_stream()
        colour, blink = m.LIGHT[self.d.machine.state]
        await link.set_light(Colour[colour.upper()], blink)

    def _on_button(self, ev: ButtonEdge) -> None:
        # an edge number seen before is a resent frame or a bouncing contact; order is not assumed (a
        # reordered release may arrive before its press), so remember recent numbers, not the highest one
        if ev.edge_no in self._seen_edges:
            log.info("button_duplicate_ignored", edge_no=ev.edge_no)
            return
        self._seen_edges.append(ev.edge_no)
        d = self.d
        name = "up" if ev.button == Button.UP else "down"
        if d.recorder.writer is not None:
            d.recorder.writer.add_button(name, ev.pressed, t_s=d.recorder.demo_t(ev.t_ms or None))
        if not ev.pressed:
            return
        event: m.Event = m.UpButton() if ev.button == Button.UP else m.DownButton()
        if d.machine.state is m.State.RECORDING and isinstance(event, m.DownButton):
            d.metrics.stop_press_mono = time.monotonic()
        had_writer = d.recorder.writer is not None
        d.try_dispatch(event)
        if not had_writer and d.recorder.writer is not None:
            d.recorder.writer.add_button(name, True, t_s=0.0)  # the press that started this demonstration


#: a workpiece turned by more than this is a typo, not a pattern (deg)
MAX_RZ_DEG = 360.0


def check_pattern_on_table(cmd: SetPatternRequest, ws: WorkspaceConfig) -> None:
    """Refuse (BadInputError -> ``bad_input``) a pattern that cannot be on the table: a shift larger than the
    workspace box moves every point of any seam out of it (issue 12: x = 1e300 faulted the cell)."""
    span_x, span_y = ws.x_mm[1] - ws.x_mm[0], ws.y_mm[1] - ws.y_mm[0]
    for i, w in enumerate(cmd.workpieces):
        if abs(w.x_mm) > span_x:
            raise BadInputError(f"set_pattern: workpiece {i + 1} is off the table: x_mm = {w.x_mm:g} is beyond "
                                f"the workspace's {span_x:g} mm in x", key=f"workpieces.{i}.x_mm")
        if abs(w.y_mm) > span_y:
            raise BadInputError(f"set_pattern: workpiece {i + 1} is off the table: y_mm = {w.y_mm:g} is beyond "
                                f"the workspace's {span_y:g} mm in y", key=f"workpieces.{i}.y_mm")
        if abs(w.rz_deg) > MAX_RZ_DEG:
            raise BadInputError(f"set_pattern: workpiece {i + 1}: rz_deg = {w.rz_deg:g} is more than one turn",
                                key=f"workpieces.{i}.rz_deg")


class CommandHandler:
    """The Zenoh command handler (on the event loop); StateError etc. become error replies in the API."""

    def __init__(self, daemon: Daemon) -> None:
        self.d = daemon

    async def __call__(self, cmd: Command) -> Reply:
        d = self.d
        # the API runs this in a task of its own context: bind this cell's log context there too
        bind_cell_context(d.log_ctx)
        name = cmd.NAME
        if d.stopping:
            raise StateError(d.machine.state.value, name, "the daemon is shutting down")
        match cmd:
            case GetStatusRequest():
                return Reply(command=name, status=d.status())
            case GetMovelistRequest():
                ml = d.demo.movelist
                body = MoveListMsg.from_movelist(ml, d.demo.demo_id) if ml else None
                return Reply(command=name, status=d.status(), movelist=body)
            case SetPatternRequest():
                return self._set_pattern(cmd)
        event = self._event_for(cmd)
        before = d.machine.state
        d.dispatch(event)
        after = d.machine.state
        msg = f"{before.value} -> {after.value}" if after is not before else f"accepted in {after.value}"
        return Reply(command=name, message=msg, status=d.status())

    def _event_for(self, cmd: Command) -> m.Event:
        match cmd:
            case ExecuteRequest(confirm=confirm):
                if self.d.demo.tainted is not None and self.d.machine.state is m.State.READY:
                    raise StateError(self.d.machine.state.value, cmd.NAME,
                                     f"the move list comes from a cycle that {self.d.demo.tainted}: reprocess "
                                     "or record again before executing")
                return m.ExecuteCmd(confirmed=confirm is True)
            case AbortRequest():
                return m.AbortCmd()
            case HomeRequest():
                return m.HomeCmd()
            case DiscardRequest():
                return m.DiscardCmd()
            case ReprocessRequest(params=params):
                self.d.runner.pipeline_cfg(dict(params))  # a bad key fails here, naming it, before anything changes
                return m.ReprocessCmd(params=dict(params))
            case _:  # pragma: no cover - the API validates names
                raise StateError(self.d.machine.state.value, cmd.NAME, "unknown command")

    def _set_pattern(self, cmd: SetPatternRequest) -> Reply:
        d = self.d
        state = d.machine.state
        if state in (m.State.EXECUTING, m.State.PROCESSING, m.State.HOMING):
            raise StateError(state.value, cmd.NAME, f"cannot change the pattern while {state.value}")
        check_pattern_on_table(cmd, d.cfg.workspace)  # any seam: bad_input, before anything changes
        pattern = Pattern.from_dict({"workpieces": [w.model_dump() for w in cmd.workpieces]},
                                    source="set_pattern")
        if d.demo.q_deg is not None and len(d.demo.q_deg):
            # with a demonstration at hand, a copy that would leave the table is refused now, naming the
            # field, instead of failing later as an infeasible program (and a fault)
            model = d.cfg.robot.model()
            tcp = fk(np.asarray(d.demo.q_deg[::10]), model)[:, :3, 3]
            ws = d.cfg.workspace
            off = first_off_table(pattern, tcp, tcp[0], ws.x_mm, ws.y_mm)
            if off is not None:
                raise BadInputError(f"set_pattern: {off[2]}", key=off[1])
        d.runner.pattern = pattern
        message = f"pattern set: {len(cmd.workpieces)} workpiece(s)"
        if state is m.State.READY:
            # the waiting move list was made for the old pattern: rebuild it before anyone can execute it
            d.dispatch(m.ReprocessCmd())
            message += "; reprocessing"
        return Reply(command=cmd.NAME, message=message, status=d.status())
