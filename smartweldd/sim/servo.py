"""The simulated controller's servo loop: the clock, the arm, the scripted operator and what the background
task reports every period (JOINTS, STATE, button edges); a mixin of
:class:`smartweldd.sim.controller.SimController`.

Each tick advances the simulated clock by the wall tick times ``speed_factor``, moves the arm (a running move
of :mod:`smartweldd.sim.motion_task`, or the operator of :class:`~smartweldd.sim.scenario.Scenario`) and sends
one JOINTS sample with the TCP pose (CRobT) while streaming.
"""

from __future__ import annotations

import asyncio
from typing import TYPE_CHECKING

from smartweldd.kinematics import fk_pose
from smartweldd.protocol.constants import Button, Channel, OpMode
from smartweldd.protocol.messages import ButtonEdge, ControllerState, Joints

if TYPE_CHECKING:
    from smartweldd.sim.controller import SimController

__all__ = ["SERVO_TICK_S", "STATE_PERIOD_S", "ServoLoop"]

#: STATE is sent on every change and at least this often (wall seconds)
STATE_PERIOD_S = 1.0
#: the shortest servo tick (wall seconds). A tick is one stream period of simulated time (as the RAPID loop's
#: 10 ms), but never shorter than this in wall time: a sped-up sim then sends one sample per tick, further
#: apart in its own clock, instead of a flood of frames
SERVO_TICK_S = 0.004


class ServoLoop:
    """The ``sim-servo`` task: the simulated clock, the arm's motion or the operator, and the periodic frames."""

    def start_scenario(self: SimController) -> None:
        """Start the scripted operator now (otherwise it starts when the daemon first starts the stream)."""
        if self.scenario is not None and self._scenario_t0 is None:
            self._scenario_t0 = self.t_sim
            self._q_rest = self.q_deg.copy()

    async def _servo_loop(self: SimController) -> None:
        loop = asyncio.get_running_loop()
        deadline = loop.time()
        while True:
            tick_s = max(SERVO_TICK_S, self._period_s / self.speed_factor)
            deadline += tick_s
            delay = deadline - loop.time()
            if delay > 0:
                await asyncio.sleep(delay)
            elif -delay > 0.1:
                # more than 100 ms behind (a blocked loop): resume the rhythm rather than burst; shorter
                # delays are caught up, so the mean rate stays the configured one
                deadline = loop.time()
            self._tick(tick_s * self.speed_factor)

    def _tick(self: SimController, dt_sim: float) -> None:
        self.t_sim += dt_sim
        if self._motion is not None:
            if self.program_running:
                self._advance_motion()  # else the robot stands where the stop caught it
        elif self._scenario_t0 is not None and self.scenario is not None:
            self._advance_scenario()
        if self._stream_on and Channel.STREAM in self._peers and not self._stalled:
            pos, quat = fk_pose(self.q_deg, self.model)
            self._send(Channel.STREAM, Joints(self._sample, self._wire_ms(),
                                              tuple(float(x) for x in self.q_deg),  # type: ignore[arg-type]
                                              tuple(float(x) for x in pos[0]),  # type: ignore[arg-type]
                                              tuple(float(x) for x in quat[0])))  # type: ignore[arg-type]
            self._sample += 1
            self.log.samples_sent += 1
            n = self.faults.drop_after_samples
            if n is not None and not self._dropped_once and self.log.samples_sent >= n:
                self._dropped_once = True
                self.drop_connections()
        if self.egm is not None:
            pos, quat = fk_pose(self.q_deg, self.model)
            self.egm.tick(self.t_sim, self._wire_ms(), self.q_deg, pos[0], quat[0], self.motors_on,
                          self.program_running)
        now = asyncio.get_running_loop().time()
        if now >= self._state_due:
            self._send_state()
        self._notify()

    def _send_state(self: SimController) -> None:
        self._state_due = asyncio.get_running_loop().time() + STATE_PERIOD_S
        self._send(Channel.STREAM, ControllerState(self.motors_on, self.lead_through, OpMode.AUTO,
                                                   self.program_running, self._motion is not None,
                                                   len(self._program),
                                                   self._wire_ms()))

    def _advance_scenario(self: SimController) -> None:
        sc = self.scenario
        assert sc is not None and self._scenario_t0 is not None
        ts = self.t_sim - self._scenario_t0
        self.q_deg = sc.joints_at(ts, self._q_rest)
        actions = sc.actions()
        while self._scenario_next < len(actions) and actions[self._scenario_next].t_s <= ts:
            a = actions[self._scenario_next]
            self._scenario_next += 1
            self._button(a.button, a.pressed)
        if self._scenario_next >= len(actions) and ts >= sc.duration_s:
            self._scenario_t0 = None
            self._scenario_next = 0
            self.scenario_done.set()

    def _button(self: SimController, button: Button, pressed: bool) -> None:
        edge = ButtonEdge(button, pressed, self._edge_no, self._wire_ms())
        self._edge_no = (self._edge_no + 1) % 65536
        # the controller only reports the edge: lead-through has one owner, the daemon (LEADTHROUGH)
        if self.faults.reorder_buttons:
            if pressed:
                self._held_press = edge
                return
            self._send(Channel.STREAM, edge)
            if self._held_press is not None:
                self._send(Channel.STREAM, self._held_press)
                self._held_press = None
        else:
            self._send(Channel.STREAM, edge)
            if self.faults.duplicate_buttons:
                self._send(Channel.STREAM, edge)
        self._send_state()

