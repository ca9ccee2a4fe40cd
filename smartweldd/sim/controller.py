"""The simulated GoFa controller: the controller side of the smartweld protocol as an asyncio server.

It behaves like the RAPID program of ``rapid/`` (docs/protocol.md), so the daemon can be built, tested and
shown without a robot::

    async with SimController(cfg, scenario, ports=(0, 0)) as sim:     # 127.0.0.1, ephemeral ports
        async with ControllerLink(sim.link_config()) as link: ...

- **Two channels**, as the two RAPID tasks: the *command* socket of the motion task and the *stream* socket of
  the background task. Each serves one daemon at a time; a new connection replaces the old one (RAPID closes
  and listens again in its ERROR handler).
- **Like the motion task**, the command channel does not read or write while a move list or homing runs
  (RAPID is inside MoveL): commands sent meanwhile wait until EXEC_DONE, and no HEARTBEAT goes out. ABORT goes
  to the stream channel, which the background task reads during motion; it stops the motion at the next servo
  tick (an ``IPers`` interrupt + ``StopMove``/``ClearPath`` in RAPID).
- **The servo loop** (``sim-servo``) ticks at the stream period (4 ms = 250 Hz of wall time). Each tick
  advances the simulated clock by the period times ``speed_factor``, moves the arm (a running move, or the
  scripted operator of :class:`~smartweldd.sim.scenario.Scenario`) and sends one JOINTS sample with the TCP
  pose (CRobT) while streaming. JOINTS ``t_ms`` is the simulated clock, so a sped-up run looks real.
- **Execution** (:mod:`smartweldd.sim.motion`): MoveL/MoveC in Cartesian space with orientation
  interpolation, MoveJ in joint space, IK along the path, joint limits and reach enforced. An error stops the
  list with ERROR (code, move index, joint, value) then EXEC_DONE(ERROR); PROGRESS frames mark every move.
- **Faults** (:mod:`smartweldd.sim.faults`): declarative ones in ``Faults``; at a chosen moment
  :meth:`SimController.drop_connections`, :meth:`SimController.stall`, :meth:`SimController.send_garbage`.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from types import TracebackType

import numpy as np
from numpy.typing import NDArray

from smartweldd.config import Config, LinkConfig
from smartweldd.kinematics import fk_pose
from smartweldd.protocol.constants import STREAM_PERIOD_MIN_MS, AbortReason, Channel, Colour
from smartweldd.protocol.messages import ButtonEdge, ControllerError, ExecDone, Message, UploadMove
from smartweldd.sim.arc import SimArc
from smartweldd.sim.channels import ChannelServer, Peer
from smartweldd.sim.dispatch import Dispatch
from smartweldd.sim.egm import SimEgmStream
from smartweldd.sim.faults import FaultInjection, Faults
from smartweldd.sim.motion import Trajectory
from smartweldd.sim.motion_task import MotionHandlers, UploadHandlers, _Motion, _Upload
from smartweldd.sim.scenario import Scenario
from smartweldd.sim.servo import SERVO_TICK_S, STATE_PERIOD_S, ServoLoop

__all__ = ["SERVO_TICK_S", "STATE_PERIOD_S", "SimController", "SimLog"]

Array = NDArray[np.float64]


@dataclass
class SimLog:
    """What the simulator did, for tests and the CLI."""

    protocol_errors: list[str] = field(default_factory=list)
    errors_sent: list[ControllerError] = field(default_factory=list)
    exec_done: list[ExecDone] = field(default_factory=list)
    moves_done: list[int] = field(default_factory=list)
    #: joints (6,) at the end of each executed move, by move index (the last run)
    move_end_q: dict[int, Array] = field(default_factory=dict)
    #: the joint trajectory of each executed move (only with ``record_paths=True``)
    paths: dict[int, Trajectory] = field(default_factory=dict)
    connections: int = 0
    samples_sent: int = 0
    #: motions stopped because the daemon's link was lost (RAPID: abort with reason LINK_LOST)
    link_stops: int = 0
    #: stops the controller cannot report (the program stopped): why
    program_stops: list[str] = field(default_factory=list)


class SimController(ChannelServer, Dispatch, UploadHandlers, MotionHandlers, ServoLoop, FaultInjection):
    """The simulated controller; an async context manager. See the module docstring."""

    def __init__(self, cfg: Config, scenario: Scenario | None = None, *, faults: Faults | None = None,
                 host: str = "127.0.0.1", ports: tuple[int, int] | None = None,
                 speed_factor: float | None = None, q_start_deg: Sequence[float] | None = None,
                 autostart_scenario: bool = True, record_paths: bool = False) -> None:
        self.cfg = cfg
        self.model = cfg.robot.model()
        self.scenario = scenario
        self.faults = faults or Faults()
        self.host = host
        self._want_ports = ports if ports is not None else (cfg.link.command_port, cfg.link.stream_port)
        self.speed_factor = float(speed_factor if speed_factor is not None else cfg.sim.speed_factor)
        self.q_deg = np.asarray(q_start_deg if q_start_deg is not None else cfg.robot.home_deg, dtype=float)
        self.autostart_scenario = autostart_scenario
        self.record_paths = record_paths
        self.log = SimLog()
        #: the weld process and its signals (sim/arc.py)
        self.arc = SimArc()
        self.lead_through = False
        #: the ring blinks red until a daemon says otherwise (RAPID main: SwSetLight SW_COLOUR_RED, 1)
        self.light: tuple[int, bool] = (int(Colour.RED), True)
        #: the controller's motors (FlexPendant / safety); set_motors() switches them in tests
        self.motors_on = True
        #: the motion task runs (False after a stop it cannot catch: protective_stop(), an error on the path)
        self.program_running = True
        #: the active tool whose load the controller compensates ("tool0" until a move or lead-through)
        self.active_tool = "tool0"
        self.t_sim = 0.0
        self._peers: dict[Channel, Peer] = {}
        self._servers: list[asyncio.Server] = []
        self._tg: asyncio.TaskGroup | None = None
        self._period_s = STREAM_PERIOD_MIN_MS / 1000.0
        self._stream_on = False
        self._sample = 0
        self._edge_no = 0
        self._stalled_until = 0.0
        self._program: list[UploadMove] = []
        self._upload: _Upload | None = None
        self._motion: _Motion | None = None
        self._abort: AbortReason | None = None
        #: the motion task is in RAPID's CalcJointT loop before a list (busy, not yet executing)
        self._prechecking = False
        #: RAPID serves one session per channel at a time: a second connection waits in the listen backlog
        self._sessions = {Channel.COMMAND: asyncio.Lock(), Channel.STREAM: asyncio.Lock()}
        self._running = asyncio.Event()
        self._running.set()
        self._deferred: list[tuple[Message, int]] = []
        self._scenario_t0: float | None = None
        self._scenario_next = 0
        self._held_press: ButtonEdge | None = None
        self._state_due = 0.0
        self._dropped_once = False
        self.scenario_done = asyncio.Event()
        self.connected = asyncio.Event()
        #: the EGM position stream to the daemon (link.stream = "egm"): RAPID's SmartWeldEgm.mod
        self.egm = (SimEgmStream("127.0.0.1", cfg.link.egm_port, cfg.link.egm_period_ms)
                    if cfg.link.stream == "egm" else None)
        if self.egm is not None:
            self._period_s = self.egm.period_s  # the servo ticks at EGM's rate
        #: set (and replaced) whenever the sim's state may have changed: what wait_until waits on
        self._changed = asyncio.Event()

    # ------------------------------------------------------------------------------------------ lifecycle
    async def __aenter__(self) -> SimController:
        for channel, port in zip((Channel.COMMAND, Channel.STREAM), self._want_ports, strict=True):
            srv = await asyncio.start_server(functools.partial(self._serve, channel), self.host, port)
            self._servers.append(srv)
        if self.egm is not None:
            await self.egm.open()  # EGMStreamStart in the motion task's start-up, before any daemon connects
        self._tg = asyncio.TaskGroup()
        await self._tg.__aenter__()
        self._servo_task = self._tg.create_task(self._servo_loop(), name="sim-servo")
        return self

    async def __aexit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                        tb: TracebackType | None) -> bool | None:
        self._servo_task.cancel()
        for srv in self._servers:
            srv.close()
        for p in list(self._peers.values()):
            p.abort()
        if self.egm is not None:
            self.egm.close()
        assert self._tg is not None
        await self._tg.__aexit__(exc_type, exc, tb)
        for srv in self._servers:
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout(1.0):
                    await srv.wait_closed()
        return None

    @property
    def ports(self) -> tuple[int, int]:
        """The bound (command, stream) ports (useful with port 0)."""
        cmd, st = (int(s.sockets[0].getsockname()[1]) for s in self._servers)
        return cmd, st

    def link_config(self, **overrides: object) -> LinkConfig:
        """The daemon's link config pointing at this simulator."""
        cmd, st = self.ports
        return self.cfg.link.model_copy(update={"host": self.host, "command_port": cmd, "stream_port": st,
                                                **overrides})

    @property
    def tcp_pose(self) -> tuple[Array, Array]:
        """Current TCP position (3,) mm and quaternion (4,) [w, x, y, z]."""
        p, q = fk_pose(self.q_deg, self.model)
        return p[0], q[0]

    @property
    def executing(self) -> bool:
        return self._motion is not None

    async def wait_until(self, pred: Callable[[], bool], timeout_s: float) -> None:
        """Return once ``pred()`` holds; TimeoutError after ``timeout_s``. It is checked after every servo tick,
        every dispatched frame and every ended session: the only moments the sim's state changes on its own
        (what a test does to it directly, it sees at once)."""
        async with asyncio.timeout(timeout_s):
            while not pred():
                await self._changed.wait()

    def _notify(self) -> None:
        """Wake every wait_until (each waits on the event it saw; the next waits on a fresh one)."""
        changed, self._changed = self._changed, asyncio.Event()
        changed.set()
