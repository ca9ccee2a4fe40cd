"""The robot commander: every command to the controller that the state machine asks for.

Lead-through, lights and the upload go through one ordered worker, so they reach the controller in the order
the machine returned them. Motion waits (execution, homing) run in their own background tasks, so an abort is
never queued behind them. An abort bumps the *motion generation*: a batch queued before it, and the result of a
wait started before it, are void.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Callable

from smartweldd.adapters.link import ControllerLink
from smartweldd.adapters.logging import get_logger
from smartweldd.cell import machine as m
from smartweldd.config import DaemonConfig
from smartweldd.daemon.demo import DemoState
from smartweldd.daemon.tasks import BackgroundTasks
from smartweldd.daemon.weldrun import WeldRun
from smartweldd.errors import LinkError
from smartweldd.protocol.codec import execute_message
from smartweldd.protocol.constants import Colour, ExecStatus
from smartweldd.protocol.messages import ExecDone

log = get_logger("smartweldd.daemon")

#: feeds one event to the state machine; False if the machine rejected it
TryDispatch = Callable[[m.Event], bool]


class RobotCommander:
    """``enqueue(actions)`` / ``abort()``; :meth:`run` is the worker, one per controller link."""

    def __init__(self, cfg: DaemonConfig, demo: DemoState, machine: m.CellMachine, tasks: BackgroundTasks,
                 dispatch: TryDispatch) -> None:
        self.cfg, self.demo, self.machine, self.tasks, self.dispatch = cfg, demo, machine, tasks, dispatch
        #: the controller link while the daemon runs (set by the daemon)
        self.link: ControllerLink | None = None
        #: the weld process of the executing program: its run log and where an arc fault stopped it (set by
        #: the daemon)
        self.weld: WeldRun | None = None
        self._motion_gen = 0
        self._queue: asyncio.Queue[tuple[int, list[m.Action]]] = asyncio.Queue()

    def enqueue(self, actions: list[m.Action]) -> None:
        self._queue.put_nowait((self._motion_gen, actions))

    def abort(self) -> None:
        """Stop motion now: anything queued or awaited for the robot before this is void."""
        self._motion_gen += 1
        self.tasks.spawn(self._send_abort(), "robot-abort")

    async def run(self, link: ControllerLink) -> None:
        """Carries out robot actions in order; a batch queued before an abort is dropped."""
        while True:
            gen, actions = await self._queue.get()
            for a in actions:
                if gen != self._motion_gen:
                    log.info("robot_actions_dropped_after_abort", actions=[type(x).__name__ for x in actions])
                    break
                try:
                    await self._do(link, a)
                except LinkError as exc:
                    log.warning("robot_command_failed", action=type(a).__name__, error=str(exc))
                    # any failed step of a batch, not only the motion itself: a refused lead-through-off
                    # before a Home left the cell in homing with no motion and no fault (issue 15); the
                    # machine takes MotionError only where motion is awaited (executing, homing)
                    if link.is_connected:
                        self.dispatch(m.MotionError(f"{type(a).__name__.lower()} failed: {exc}"))
                    break

    async def _do(self, link: ControllerLink, a: m.Action) -> None:
        match a:
            case m.SetLeadThrough(on=on):
                await link.set_lead_through(on)
            case m.SetLight(colour=colour, blink=blink):
                with contextlib.suppress(LinkError, KeyError):
                    await link.set_light(Colour[colour.upper()], blink)
            case m.Upload():
                if self.demo.movelist is None:
                    raise LinkError("no move list to upload")
                n = await link.upload(self.demo.movelist)
                log.info("movelist_uploaded", moves=n)
            case m.Execute():
                ml = self.demo.movelist
                if self.weld is not None and ml is not None:
                    self.weld.started(ml, self.demo.demo_id)
                # EXECUTE carries the move list's weld process (none, arc, dry run) and its schedule
                await link.execute(command=execute_message(ml))
                self.tasks.spawn(self._watch_execution(link, self._motion_gen), "robot-execution")
            case m.Home():
                self.tasks.spawn(self._home(link, self._motion_gen), "robot-home")
            case _:  # pragma: no cover - the daemon hands over robot actions only
                raise AssertionError(f"not a robot action: {a!r}")

    async def _watch_execution(self, link: ControllerLink, gen: int) -> None:
        try:
            done = await link.wait_exec_done(self.cfg.execute_timeout_s)
        except LinkError as exc:
            if gen == self._motion_gen and link.is_connected and self.machine.state is m.State.EXECUTING:
                self._motion_gen += 1
                with contextlib.suppress(LinkError):
                    await link.abort()
                self.dispatch(m.MotionError(str(exc)))
            return
        try:
            self._execution_ended(done, link, gen)
        finally:
            if self.weld is not None:  # after the transition, so the run log has the fault reason too
                self.weld.close(f"{done.status.name} after {done.n_done} moves")

    def _execution_ended(self, done: ExecDone, link: ControllerLink, gen: int) -> None:
        if gen != self._motion_gen or self.machine.state is not m.State.EXECUTING:
            return
        if done.status == ExecStatus.OK:
            log.info("execution_done", moves=done.n_done)
            self.dispatch(m.ExecutionDone())
        else:
            err = link.last_controller_error
            detail = err.describe() if err is not None else "no error detail"
            where = self.weld.fault_detail() if self.weld is not None else None
            if where is not None:
                detail += f" ({where})"  # an arc fault: where on the seam the robot stopped
            what = f"execution {done.status.name.lower()} after {done.n_done} moves"
            self.dispatch(m.MotionError(f"{what}: {detail}"))

    async def _home(self, link: ControllerLink, gen: int) -> None:
        ml = self.demo.movelist
        sign = 1 if ml is not None and ml.home_joints_deg[5] > 0 else -1
        try:
            await link.home(sign)
        except LinkError as exc:
            if gen == self._motion_gen and link.is_connected and self.machine.state is m.State.HOMING:
                self.dispatch(m.MotionError(f"homing failed: {exc}"))
            return
        if gen == self._motion_gen:
            self.dispatch(m.HomingDone())

    async def _send_abort(self) -> None:
        link = self.link
        if link is None or not link.is_connected:
            return
        try:
            await link.abort()
        except LinkError as exc:
            log.warning("abort_failed", error=str(exc))

    async def leave_safe(self) -> None:
        """At shutdown: abort motion, lead-through off, light off, stream stopped (errors ignored)."""
        link = self.link
        if link is None or not link.is_connected:
            return
        state = self.machine.state
        if state in (m.State.EXECUTING, m.State.HOMING):
            self._motion_gen += 1
            with contextlib.suppress(LinkError):
                await link.abort()
            log.warning("shutdown_aborted_motion", state=state.value)
        if self.machine.context.lead_through:
            with contextlib.suppress(LinkError):
                await link.set_lead_through(False)
        with contextlib.suppress(LinkError):
            await link.set_light(Colour.OFF)
        with contextlib.suppress(LinkError):
            await link.stop_stream()
