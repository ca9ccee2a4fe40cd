"""Fault injection for the simulated controller: what a real cell does to a daemon on a bad day.

Declarative faults are set up front in :class:`Faults`; faults at a moment the test chooses are methods of
:class:`smartweldd.sim.controller.SimController` (``drop_connections()``, ``stall(s)``, ``send_garbage(n)``).
"""

from __future__ import annotations

import asyncio
import os
from dataclasses import dataclass
from typing import TYPE_CHECKING

from smartweldd.protocol.constants import Button, Channel, Colour, ErrorCode, ExecStatus
from smartweldd.protocol.messages import ControllerError, HomeDone

if TYPE_CHECKING:
    from smartweldd.sim.controller import SimController


@dataclass(frozen=True)
class Faults:
    #: close both sockets after this many JOINTS samples (counted over the simulator's life), once
    drop_after_samples: int | None = None
    #: send every button edge twice (same edge_no): a bouncing contact or a resent frame
    duplicate_buttons: bool = False
    #: send each button's release before its press (edge numbers swapped in order)
    reorder_buttons: bool = False
    #: refuse this move index of every upload with ACK BAD_MOVE and an ERROR frame
    refuse_move: int | None = None
    #: answer HELLO with this protocol version instead of ours (a controller with other RAPID code)
    hello_version: int | None = None
    #: every HOME fails: MoveAbsJ in SwGoHome raises an ERRNO its ERROR handler catches (ERR_ROBLIMIT ->
    #: JOINT_LIMIT, ERR_OUTSIDE_REACH -> OUT_OF_REACH, any other -> INTERNAL with ``home_errno``)
    home_error: ErrorCode | None = None
    #: the raw RAPID ERRNO an INTERNAL home error carries (SwReportMotionError sends it only for INTERNAL)
    home_errno: int = 0
    #: the power source never establishes the arc for the weld that starts on this move (sim/arc.py)
    arc_no_ignition_move: int | None = None
    #: the arc-established input drops on move ``[0]`` once the TCP is ``[1]`` mm from the move's start
    arc_lost_at: tuple[int, float] | None = None


class FaultInjection:
    """The faults a test triggers at a moment it chooses, and what the controller does on a lost link or a
    stop it cannot catch (a mixin of SimController; RAPID's behaviour per row of docs/protocol.md)."""

    def drop_connections(self: SimController) -> None:
        """Close both sockets at once, as a controller restart or a pulled cable would (RST, no goodbye)."""
        for p in list(self._peers.values()):
            p.abort()  # each session's handler then does what RAPID's does (a running motion stops)
        self._stream_on = False
        self.connected.clear()

    def stall(self: SimController, seconds: float) -> None:
        """Send nothing at all (no JOINTS, no HEARTBEAT, no answers) for ``seconds`` of wall time."""
        self._stalled_until = asyncio.get_running_loop().time() + seconds

    def send_garbage(self: SimController, nbytes: int = 64, channel: Channel = Channel.STREAM) -> None:
        """Write random bytes into a channel (a corrupted stream)."""
        p = self._peers.get(channel)
        if p is not None and p.open:
            p.writer.write(b"\xff\xfe" + os.urandom(max(0, nbytes - 2)))

    def press(self: SimController, button: Button) -> None:
        """The operator presses and releases an ASI button: two edges, as SwButtonPoll reports them (with
        ``Faults.duplicate_buttons`` / ``reorder_buttons`` applied). Tests use it to put the cell into a state
        without the scripted operator."""
        self._button(button, True)
        self._button(button, False)

    def protective_stop(self: SimController, why: str = "protective stop") -> None:
        """A stop RAPID cannot catch (a collision, a protective stop): see _program_stop."""
        self._program_stop(why)

    def set_motors(self: SimController, on: bool) -> None:
        """Motors on or off (the enabling device, an emergency stop). Off during motion stops the program."""
        self.motors_on = bool(on)
        if not on and self._motion is not None:
            self._program_stop("motors off")
        self._send_state()

    def restart_program(self: SimController) -> None:
        """The operator moves the program pointer to main and starts it (FlexPendant): the motion task's
        variables are reset (the list is gone), its socket is closed, and it serves again."""
        self.program_running = True
        self._running.set()
        self._motion = None
        self._abort = None
        self._program, self._upload = [], None
        self._deferred.clear()
        cmd = self._peers.pop(Channel.COMMAND, None)
        if cmd is not None:
            cmd.abort()
        self._send_state()

    def _home_fails(self: SimController) -> bool:
        """RAPID SwGoHome's ERROR handler, when ``Faults.home_error`` is set: MoveAbsJ raised an ERRNO before
        the arm moved. SwReportMotionError sends ERROR(code, move -1; only INTERNAL carries the ERRNO), then
        HOME_DONE(ERROR, J6 where the arm is), and the motion task serves again (SkipWarn, RETURN). The ACK
        OK was sent before MoveAbsJ ran (SwCmdHome), so the daemon learns of it only from these two frames."""
        code = self.faults.home_error
        if code is None:
            return False
        errno = self.faults.home_errno if code is ErrorCode.INTERNAL else 0
        self._error(ControllerError(code, -1, 0, 0.0, errno))
        self._send(Channel.COMMAND, HomeDone(ExecStatus.ERROR, float(self.q_deg[5])))
        self._send_state()
        self._run_deferred()
        return True

    def _stop_for_link_loss(self: SimController) -> None:
        """RAPID: the background task saw the daemon's link go (SwLinkLostInMotion); the motion task stops on
        its path, leaves the move and closes its socket (SwAfterExit, reason LINK_LOST): no EXEC_DONE."""
        if self._motion is None or not self.program_running:
            return
        self.log.link_stops += 1
        self.arc.stopped(self.t_sim)
        self._motion = None
        self._abort = None
        self._deferred.clear()
        cmd = self._peers.pop(Channel.COMMAND, None)
        if cmd is not None:
            cmd.abort()
        self._link_lost_duties()
        self.light = (int(Colour.RED), True)
        self._send_state()

    def _link_lost_duties(self: SimController) -> None:
        """RAPID SwLinkLost: lead-through loses its owner (off). (The stream task's handler sets the ring.)"""
        self.lead_through = False

    def _program_stop(self: SimController, why: str) -> None:
        """A stop RAPID cannot catch (protective stop, collision, a joint limit or singularity on the path):
        the robot stops, the motion task stops (no ERROR, no EXEC_DONE, the command channel goes silent), and
        only STATE.program_running 0 tells."""
        self.log.program_stops.append(why)
        self.program_running = False
        self._running.clear()
        self._send_state()
