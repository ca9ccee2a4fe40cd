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
import struct
from collections.abc import Sequence
from dataclasses import dataclass, field
from types import TracebackType

import numpy as np
from numpy.typing import NDArray

from smartweldd.config import Config, LinkConfig
from smartweldd.errors import ProtocolError, VersionMismatchError
from smartweldd.kinematics import fk_pose
from smartweldd.protocol.behaviour import (
    DISPATCH,
    handler_name,
    refusal_frames,
)
from smartweldd.protocol.codec import Connection
from smartweldd.protocol.constants import (
    MAGIC,
    MAX_MOVES,
    STREAM_PERIOD_MAX_MS,
    STREAM_PERIOD_MIN_MS,
    AbortReason,
    AckStatus,
    Button,
    Channel,
    Colour,
    ErrorCode,
    MsgType,
    OpMode,
    Role,
)
from smartweldd.protocol.messages import (
    Abort,
    Ack,
    ButtonEdge,
    ConnectionClosed,
    ControllerError,
    ControllerState,
    ExecDone,
    Heartbeat,
    Hello,
    HomeDone,
    Joints,
    Light,
    Message,
    Progress,
    StreamControl,
    UploadMove,
)
from smartweldd.sim.egm import SimEgmStream
from smartweldd.sim.faults import FaultInjection, Faults
from smartweldd.sim.motion import Trajectory
from smartweldd.sim.motion_task import MotionHandlers, UploadHandlers, _Motion, _Upload
from smartweldd.sim.scenario import Scenario

Array = NDArray[np.float64]
_READ_CHUNK = 65536
#: STATE is sent on every change and at least this often (wall seconds)
STATE_PERIOD_S = 1.0
#: the shortest servo tick (wall seconds). A tick is one stream period of simulated time (as the RAPID loop's
#: 10 ms), but never shorter than this in wall time: a sped-up sim then sends one sample per tick, further
#: apart in its own clock, instead of a flood of frames
SERVO_TICK_S = 0.004


class _Peer:
    """One daemon connection on one channel."""

    def __init__(self, channel: Channel, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self.channel = channel
        self.reader = reader
        self.writer = writer
        self.conn = Connection(Role.CONTROLLER, channel)
        self.hello: Hello | None = None

    @property
    def open(self) -> bool:
        return not self.writer.is_closing()

    def write(self, msg: Message) -> None:
        if self.open:
            self.writer.write(self.conn.send(msg))

    def abort(self) -> None:
        self.writer.transport.abort()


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


class SimController(FaultInjection, UploadHandlers, MotionHandlers):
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
        self._peers: dict[Channel, _Peer] = {}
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

    # ------------------------------------------------------------------------------------- fault injection
    def start_scenario(self) -> None:
        """Start the scripted operator now (otherwise it starts when the daemon first starts the stream)."""
        if self.scenario is not None and self._scenario_t0 is None:
            self._scenario_t0 = self.t_sim
            self._q_rest = self.q_deg.copy()

    def _wire_ms(self) -> int:
        """THE clock on the wire (every t_ms, both channels): the simulated controller clock, as RAPID's
        background-task clock is the only one it puts on the wire."""
        return round(self.t_sim * 1000) % (1 << 32)

    @property
    def _stalled(self) -> bool:
        return asyncio.get_running_loop().time() < self._stalled_until

    def _send(self, channel: Channel, msg: Message) -> None:
        p = self._peers.get(channel)
        if p is None or self._stalled:
            return
        if channel == Channel.COMMAND:
            if not self.program_running:
                return  # the motion task is stopped: it writes nothing
            if self._motion is not None and not isinstance(msg, Progress | ExecDone | HomeDone | ControllerError):
                return  # inside a move RAPID writes only from its trigger TRAPs (PROGRESS), then the end
        p.write(msg)

    # ------------------------------------------------------------------------------------- fault injection
    # --------------------------------------------------------------------------------------- connections
    async def _serve(self, channel: Channel, reader: asyncio.StreamReader,
                     writer: asyncio.StreamWriter) -> None:
        # RAPID accepts the next connection only when the current session has ended (SocketAccept is called
        # again from main): until then a new client is connected by the OS but gets no HELLO
        async with self._sessions[channel]:
            if channel == Channel.COMMAND:
                await self._running.wait()  # a stopped motion task accepts nothing
            await self._session(channel, _Peer(channel, reader, writer))

    async def _session(self, channel: Channel, peer: _Peer) -> None:
        self.log.connections += 1
        try:
            if not await self._handshake(peer):
                return
            self._peers[channel] = peer
            if channel == Channel.STREAM:
                self._stream_on = False
                self._sample = 0
            if len(self._peers) == 2:
                self.connected.set()
                self._send_state()
                if self.egm is not None and self.autostart_scenario:
                    self.start_scenario()  # no STREAM comes with EGM: the operator starts with the session
            async with asyncio.TaskGroup() as tg:
                tg.create_task(self._heartbeat_loop(peer), name=f"sim-{channel.name.lower()}-heartbeat")
                await self._receive_loop(peer)
                raise _PeerGone
        except* _PeerGone:
            pass
        except* ProtocolError as eg:
            self.log.protocol_errors.append(str(eg.exceptions[0]))
        except* (OSError, TimeoutError):
            pass
        finally:
            peer.abort()
            if self._peers.get(channel) is peer:
                del self._peers[channel]
                self.connected.clear()
                if channel == Channel.STREAM:
                    self._stream_on = False
                    # RAPID SwStreamSession's handler: stop a running motion, the ring blinks red
                    self._stop_for_link_loss()
                    self.light = (int(Colour.RED), True)
                elif self._motion is None and self.program_running:
                    self._link_lost_duties()  # RAPID SwCommandSession's handler: SwLinkLost

    async def _handshake(self, peer: _Peer) -> bool:
        async with asyncio.timeout(self.cfg.link.connect_timeout_s):
            while True:
                try:
                    ev = peer.conn.next_event()
                except VersionMismatchError:
                    # RAPID SwLinkAccept answers even a wrong version, so the daemon can say which differ
                    peer.write(Hello(Role.CONTROLLER, peer.channel, MAX_MOVES, 0, 0))
                    await peer.writer.drain()
                    raise
                if ev is None:
                    peer.conn.receive_data(await peer.reader.read(_READ_CHUNK))
                    continue
                if isinstance(ev, ConnectionClosed):
                    return False
                assert isinstance(ev, Hello)  # the codec lets nothing else through first
                peer.hello = ev
                break
        if self.faults.hello_version is not None:
            v = self.faults.hello_version
            peer.writer.write(struct.pack("<HBBHH", MAGIC, v, int(MsgType.HELLO), 10, 0)
                              + struct.pack("<HBBHHH", v, int(Role.CONTROLLER), int(peer.channel), 0, 0, 0))
            await peer.writer.drain()
            return False
        peer.write(Hello(Role.CONTROLLER, peer.channel, MAX_MOVES, ev.heartbeat_ms, ev.timeout_ms))
        return True

    async def _heartbeat_loop(self, peer: _Peer) -> None:
        assert peer.hello is not None
        period = max(peer.hello.heartbeat_ms, 50) / 1000.0
        while peer.open:
            if peer.channel == Channel.STREAM or (self._motion is None and self.program_running
                                                  and not self._prechecking):
                # (the motion task beats only between commands: not inside a move, not when stopped)
                self._send_to(peer, Heartbeat(self._wire_ms()))  # one time base: the controller clock
            await asyncio.sleep(period)

    def _send_to(self, peer: _Peer, msg: Message) -> None:
        if self._peers.get(peer.channel) is peer:
            self._send(peer.channel, msg)

    async def _receive_loop(self, peer: _Peer) -> None:
        assert peer.hello is not None
        timeout = max(peer.hello.timeout_ms, 100) / 1000.0
        loop = asyncio.get_running_loop()
        # as RAPID's SwTryRecv: only a whole valid frame is a sign of life, bytes are not
        deadline = loop.time() + timeout
        while True:
            try:
                async with asyncio.timeout_at(deadline):
                    data = await peer.reader.read(_READ_CHUNK)
            except TimeoutError:
                late = await _already_received(peer.reader)
                if late is not None:
                    data = late  # it came in time; this loop was late (timers run first after a stall)
                elif peer.channel == Channel.COMMAND and (self._motion is not None or self._prechecking
                                                          or not self.program_running):
                    deadline = loop.time() + timeout
                    continue  # RAPID's motion task is not reading either
                else:
                    return  # the daemon is silent: drop it and wait for the next connection
            peer.conn.receive_data(data)
            while (ev := peer.conn.next_event()) is not None:
                if isinstance(ev, ConnectionClosed):
                    return
                deadline = loop.time() + timeout
                seq = peer.conn.last_received_seq
                assert seq is not None
                if peer.channel == Channel.COMMAND and (self._motion is not None or self._prechecking
                                                        or not self.program_running):
                    if not isinstance(ev, Heartbeat):
                        self._deferred.append((ev, seq))  # read by RAPID once the move is over
                else:
                    self._dispatch(peer.channel, ev, seq)

    # ------------------------------------------------------------------------------------------ commands
    def _ack(self, channel: Channel, t: MsgType, seq: int, status: AckStatus = AckStatus.OK,
             value: int = 0) -> None:
        self._send(channel, Ack(t, status, seq, value))

    def _error(self, err: ControllerError, channel: Channel = Channel.COMMAND) -> None:
        self.log.errors_sent.append(err)
        self._send(channel, err)

    def _refuse(self, channel: Channel, code: ErrorCode, t: MsgType, seq: int) -> None:
        """ERROR + ACK REFUSED, the frames RAPID's SwRefuse sends (behaviour.refusal_frames)."""
        err, ack = refusal_frames(code, t, seq)
        self._error(err, channel)
        self._send(channel, ack)

    def _dispatch(self, channel: Channel, msg: Message, seq: int) -> None:
        """The generated RAPID dispatch, in Python: the handler behaviour.DISPATCH names for this channel."""
        table = DISPATCH[channel]
        if msg.TYPE not in table:
            self._refuse(channel, ErrorCode.BUSY, msg.TYPE, seq)
            return
        name = table[msg.TYPE]
        if name is not None:
            getattr(self, handler_name(name))(msg, seq)

    # stream channel (the background task)
    def _stm_stream(self, msg: StreamControl, seq: int) -> None:
        self._stream_on = msg.on
        if msg.on:
            self._sample = 0
            self._period_s = min(max(msg.period_ms, STREAM_PERIOD_MIN_MS), STREAM_PERIOD_MAX_MS) / 1000.0
            if self.autostart_scenario:
                self.start_scenario()
        self._ack(Channel.STREAM, msg.TYPE, seq)

    def _stm_light(self, msg: Light, seq: int) -> None:
        self.light = (int(msg.colour), msg.blink)
        self._ack(Channel.STREAM, msg.TYPE, seq)

    def _stm_abort(self, msg: Abort, seq: int) -> None:
        self._ack(Channel.STREAM, msg.TYPE, seq)
        if (self._motion is not None or self._prechecking) and self.program_running:
            self._abort = AbortReason(msg.reason)  # RAPID: swAbortCount + 1, the motion task's IPers TRAP

    # command channel (the motion task)
    # ----------------------------------------------------------------------------------------- servo loop
    async def _servo_loop(self) -> None:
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

    def _tick(self, dt_sim: float) -> None:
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

    def _send_state(self) -> None:
        self._state_due = asyncio.get_running_loop().time() + STATE_PERIOD_S
        self._send(Channel.STREAM, ControllerState(self.motors_on, self.lead_through, OpMode.AUTO,
                                                   self.program_running, self._motion is not None,
                                                   len(self._program),
                                                   self._wire_ms()))

    def _advance_scenario(self) -> None:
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

    def _button(self, button: Button, pressed: bool) -> None:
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


async def _already_received(reader: asyncio.StreamReader) -> bytes | None:
    """Bytes that arrived before a timeout fired (see adapters.link._already_received)."""
    try:
        async with asyncio.timeout(0.1):  # a few loop turns: the peer's task and a proxy may be just as late
            return await reader.read(_READ_CHUNK)
    except TimeoutError:
        return None


class _PeerGone(Exception):
    """The daemon closed or went silent: end this connection's tasks."""

