"""The simulated controller's weld process: what RAPID's ``SwArcStart``, ``SwArcEnd`` and ``SwTrapArcLost``
(rapid/SmartWeldMotion.mod) do with the weld signals, and a power source behind them.

EXECUTE's ``process`` says what happens with the MOVE arc flags (docs/protocol.md, rows A1-A5):

- ``NONE``: nothing (the thesis's torch mock-up); ``DRY_RUN``: the same motion, no weld output is touched and
  no ARC frame is sent;
- ``ARC``: before the first arc move of a run, at rest on its start point, the controller sets the weld data
  (job, or wire feed and voltage), switches the gas on (ARC GAS_ON), waits ``preflow_ms``, sets the torch
  trigger and waits for the arc-established input at most ``arc_timeout_ms``. The arc comes: ARC ARC_ON, and
  the torch moves. It does not: trigger and gas off, ARC NO_IGNITION, ERROR(ARC_IGNITION, move, 0),
  EXEC_DONE(ERROR). After the last arc move of a run, at rest: ``crater_fill_ms`` with the arc on, trigger
  off (ARC ARC_OFF), ``burnback_ms`` and ``postflow_ms``, gas off (ARC GAS_OFF).
- While an arc move runs, the input dropping (arc lost) stops the robot where it is: trigger and gas off,
  ARC ARC_LOST with the move, the distance from the move's start and the TCP position, ERROR(ARC_LOST, move,
  distance), EXEC_DONE(ERROR). ``EXECUTE(from_index = that move)`` resumes: the arc is struck again where
  the robot stands and the weld goes on to the move's target.

Every step happens at its exact simulated time (the servo loop's tick only decides when it is noticed), and
each ARC frame carries that time on the wire clock. The power source establishes the arc
:data:`IGNITION_S` after the trigger, unless a fault says otherwise: ``Faults.arc_no_ignition_move`` (the
arc never comes for the weld starting on that move) and ``Faults.arc_lost_at = (move, mm)`` (the input
drops once the TCP is that far from the move's start), or :meth:`SimArc.lose_arc` at a moment a test picks.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from smartweldd.protocol.constants import ArcEvent, Channel, ErrorCode, ExecStatus, WeldProcess
from smartweldd.protocol.messages import ArcReport, ControllerError, Execute, UploadMove

if TYPE_CHECKING:
    from smartweldd.sim.controller import SimController
    from smartweldd.sim.motion_task import _Motion

#: the simulated power source establishes the arc this long after the torch trigger (s)
IGNITION_S = 0.05


@dataclass
class WeldIO:
    """The weld signals as the controller's I/O sees them, and every change with its simulated time."""

    torch: bool = False  #: the torch trigger DO
    gas: bool = False  #: the gas valve DO
    job: int = -1  #: the job group output
    wire_feed_m_min: float = 0.0  #: the wire feed AO
    voltage_v: float = 0.0  #: the voltage AO
    arc_ok: bool = False  #: the arc-established DI (driven by the power source)
    trace: list[tuple[float, str, float]] = field(default_factory=list)

    def set(self, t: float, name: str, value: float | bool) -> None:
        if getattr(self, name) != value:
            setattr(self, name, value)
            self.trace.append((t, name, float(value)))


@dataclass
class _Step:
    t: float
    action: Callable[[], None]


class SimArc:
    """The weld process of one SimController (``sim.arc``); the motion task calls the three hooks."""

    def __init__(self) -> None:
        self.io = WeldIO()
        self.execute = Execute()
        #: every ARC frame sent, in order (for tests)
        self.reports: list[ArcReport] = []
        self.lit = False
        self._steps: list[_Step] = []
        self._failed = False
        self._lose_now = False
        #: where the running move started (CRobT at its start TRAP in RAPID)
        self._move_start = np.zeros(3)

    # ------------------------------------------------------------------------------------------ the hooks
    def begin(self, msg: Execute) -> None:
        """EXECUTE accepted: the process and schedule of this run."""
        self.execute = msg
        self._steps.clear()
        self._failed = False
        self._lose_now = False

    def move_started(self, sim: SimController) -> None:
        """RAPID SwTrapStarted: remember where the move starts (for the distance in a fault report)."""
        self._move_start = np.asarray(sim.tcp_pose[0], dtype=float)

    def before_move(self, sim: SimController, m: _Motion) -> bool:
        """Before move ``m.index`` starts (the robot at rest on its start point): True when it may go; False
        while the weld starts or ends (or it failed: the motion is finished then)."""
        if self.execute.process != WeldProcess.ARC:
            return True
        if not self._steps:
            want = m.moves[m.index].arc
            if want and not self.lit:
                self._plan_start(sim, m)
            elif not want and self.lit:
                self._plan_end(sim, m, m.index - 1)
            else:
                return True
        return self._run_steps(sim, m)

    def at_end(self, sim: SimController, m: _Motion) -> bool:
        """After the last move: True once the weld has ended (crater fill, burnback, post-flow)."""
        if self.execute.process != WeldProcess.ARC:
            return True
        if not self._steps:
            if not self.lit:
                return True
            self._plan_end(sim, m, len(m.moves) - 1)
        return self._run_steps(sim, m)

    def during_move(self, sim: SimController, m: _Motion) -> bool:
        """While a move runs: True when the arc went out (the robot stopped, the run ended with ERROR)."""
        if not self.lit or self.execute.process != WeldProcess.ARC:
            return False
        um = m.moves[m.index]
        pos = np.asarray(sim.tcp_pose[0], dtype=float)
        along = float(np.linalg.norm(pos - self._move_start))
        at = sim.faults.arc_lost_at
        if self._lose_now or (at is not None and at[0] == m.index and along >= at[1]):
            self._lose_now = False
            t = sim.t_sim
            self.io.set(t, "arc_ok", False)
            # RAPID SwTrapArcLost: StopMove, trigger and gas off, report where, leave the move (SwExit)
            self._outputs_off(t)
            self._fault(sim, m, ArcEvent.ARC_LOST, ErrorCode.ARC_LOST, um, along, pos, t)
            return True
        return False

    def lose_arc(self) -> None:
        """The power source loses the arc now (the input drops at the next servo tick)."""
        self._lose_now = True

    def stopped(self, t: float) -> None:
        """The motion was left (ABORT, the daemon's link lost): RAPID SwAfterExit switches the weld off."""
        self._steps.clear()
        self._outputs_off(t)

    # --------------------------------------------------------------------------------------- the sequences
    def _plan_start(self, sim: SimController, m: _Motion) -> None:
        """RAPID SwArcStart: weld data, gas, pre-flow, trigger, wait for the arc (at most the timeout)."""
        ex, um, t0 = self.execute, m.moves[m.index], m.t0
        io = self.io

        def data_and_gas() -> None:
            if um.job >= 0:
                io.set(t0, "job", um.job)
            else:
                io.set(t0, "wire_feed_m_min", um.wire_feed_m_min)
                io.set(t0, "voltage_v", um.voltage_v)
            io.set(t0, "gas", True)
            self._report(sim, ArcEvent.GAS_ON, um, 0.0, t0)

        t_trigger = t0 + ex.preflow_ms / 1000.0
        t_timeout = t_trigger + ex.arc_timeout_ms / 1000.0
        fails = sim.faults.arc_no_ignition_move == m.index
        t_arc = t_trigger + IGNITION_S
        steps = [_Step(t0, data_and_gas), _Step(t_trigger, lambda: io.set(t_trigger, "torch", True))]
        if not fails and t_arc <= t_timeout:
            def arc_on() -> None:
                io.set(t_arc, "arc_ok", True)
                self.lit = True
                self._report(sim, ArcEvent.ARC_ON, um, 0.0, t_arc)
                m.t0 = t_arc  # the torch starts moving as the arc is there
            steps.append(_Step(t_arc, arc_on))
        else:
            def no_arc() -> None:
                self._outputs_off(t_timeout)
                pos = np.asarray(sim.tcp_pose[0], dtype=float)
                self._fault(sim, m, ArcEvent.NO_IGNITION, ErrorCode.ARC_IGNITION, um, 0.0, pos, t_timeout)
            steps.append(_Step(t_timeout, no_arc))
        self._steps = steps

    def _plan_end(self, sim: SimController, m: _Motion, last: int) -> None:
        """RAPID SwArcEnd: crater fill at rest, trigger off, burnback, post-flow, gas off."""
        ex, um, t0 = self.execute, m.moves[last], m.t0
        t_off = t0 + ex.crater_fill_ms / 1000.0
        t_gas = t_off + (ex.burnback_ms + ex.postflow_ms) / 1000.0
        io = self.io

        def trigger_off() -> None:
            io.set(t_off, "torch", False)
            io.set(t_off, "arc_ok", False)  # the power source: no trigger, no arc
            self.lit = False
            self._report(sim, ArcEvent.ARC_OFF, um, self._along(sim, last), t_off)

        def gas_off() -> None:
            io.set(t_gas, "gas", False)
            self._report(sim, ArcEvent.GAS_OFF, um, self._along(sim, last), t_gas)
            m.t0 = t_gas

        self._steps = [_Step(t_off, trigger_off), _Step(t_gas, gas_off)]

    def _run_steps(self, sim: SimController, m: _Motion) -> bool:
        while self._steps and self._steps[0].t <= sim.t_sim + 1e-9:
            self._steps.pop(0).action()
            if self._failed:
                self._steps.clear()
                return False
        return not self._steps

    # ------------------------------------------------------------------------------------------- helpers
    def _along(self, sim: SimController, k: int) -> float:
        return float(np.linalg.norm(np.asarray(sim.tcp_pose[0], dtype=float) - self._move_start))

    def _outputs_off(self, t: float) -> None:
        self.io.set(t, "torch", False)
        self.io.set(t, "arc_ok", False)
        self.io.set(t, "gas", False)
        self.lit = False

    def _report(self, sim: SimController, event: ArcEvent, um: UploadMove, along: float, t: float,
                pos: np.ndarray | None = None) -> None:
        p = np.asarray(sim.tcp_pose[0], dtype=float) if pos is None else pos
        r = ArcReport(event, um.index, um.workpiece, along, (float(p[0]), float(p[1]), float(p[2])),
                      round(t * 1000) % (1 << 32))
        self.reports.append(r)
        sim._send(Channel.COMMAND, r)

    def _fault(self, sim: SimController, m: _Motion, event: ArcEvent, code: ErrorCode, um: UploadMove,
               along: float, pos: np.ndarray, t: float) -> None:
        """ARC(fault, where), ERROR(code, move, mm along), EXEC_DONE(ERROR): the frames of RAPID's fault path."""
        self._failed = True
        self._report(sim, event, um, along, t, pos)
        sim._error(ControllerError(code, um.index, 0, along))
        sim._finish_motion(ExecStatus.ERROR)
