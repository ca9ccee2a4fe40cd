"""The daemon's asyncio client for the controller link (RAPID on the GoFa, or smartweldd.sim).

It owns two TCP connections to the controller, the *command* channel (``link.command_port``, served by the
RAPID motion task) and the *stream* channel (``link.stream_port``, served by the background task), each with
its own sans-IO :class:`smartweldd.protocol.codec.Connection`. docs/protocol.md is the wire spec.

API (everything here is bounded by a timeout from :class:`smartweldd.config.LinkConfig` and raises
:class:`smartweldd.errors.LinkError`, chained ``from`` its cause, when it runs out)::

    async with ControllerLink(cfg.link) as link:       # starts the named loops, returns at once
        await link.connected()                          # both channels up and HELLO exchanged
        await link.start_stream()                       # JOINTS at cfg.link.stream_rate_hz
        async for ev in link.events():                  # messages and link events, in arrival order
            match ev:
                case Joints(): ...                      # sample, t_ms (controller clock), joints, tcp pose
                case ButtonEdge(): ...                  # button, pressed, edge_no (repeat = duplicate)
                case ControllerState(): ...             # motors_on, lead_through, op_mode, executing, ...
                case Progress() | ExecDone() | HomeDone() | ControllerError(): ...
                case LinkUp() | LinkDown(): ...         # the link came up / went down (it reconnects itself)
        await link.set_lead_through(True)               # waits for the ACK
        n = await link.upload(movelist)                 # UPLOAD_BEGIN, MOVE x n, UPLOAD_END; waits for ACK
        await link.execute()                            # accepted; then
        done = await link.wait_exec_done(timeout_s)     # ExecDone(status OK | ABORTED | ERROR, n_done)
        await link.abort()                              # on the stream channel: works while a list runs
        await link.home(-1)                             # -> HomeDone; J6 = -180 (cw) / +180 (ccw)
        await link.set_light(Colour.GREEN)
        await link.stop_stream()
        link.stats                                      # LinkStats: samples, lost, reordered, reconnects

Behaviour:
- *Reconnect.* The ``link-connect`` loop connects both channels, exchanges HELLO and runs the session; when it
  ends (EOF, ProtocolError, a silent peer) it closes both sockets, emits :class:`LinkDown`, waits a capped
  exponential backoff with jitter (``backoff_initial_s`` doubling up to ``backoff_max_s``, times a random
  factor in [0.5, 1]) and tries again. A :class:`~smartweldd.errors.VersionMismatchError` is fatal: retrying
  cannot help, so it is emitted as ``LinkDown(fatal=True)`` and ``connected()`` raises it.
- *Liveness.* Both sides send HEARTBEAT every ``heartbeat_s``; a channel silent for ``peer_timeout_s`` ends
  the session. The command channel is exempt while EXECUTE or HOME runs, because the RAPID motion task is
  inside MoveL and cannot write; the stream channel (background task) keeps proving the controller alive.
- *Stream.* After a reconnect the stream is restarted if it was on. Lead-through is never re-sent (safety).
- *Events.* Joint samples beyond ``event_queue_size`` unconsumed events are dropped and counted; other events
  are never dropped. Use ``Joints.t_ms`` (controller clock) as the sample time, not the arrival time.
- Commands need the link up: while it is down they raise LinkError at once instead of queueing.
"""

from __future__ import annotations

import asyncio
import contextlib
import random
from collections.abc import AsyncIterator
from dataclasses import dataclass, field
from types import TracebackType
from typing import Any

from smartweldd.adapters.egm import EgmReceiver, EgmStats
from smartweldd.config import LinkConfig
from smartweldd.errors import (
    CommandRefusedError,
    CommandTimeoutError,
    ConnectError,
    IncompatibleControllerError,
    LinkDownError,
    LinkError,
    MotionStoppedError,
    PeerSilentError,
    VersionMismatchError,
)
from smartweldd.movelist import MoveList
from smartweldd.protocol.codec import Connection, upload_messages
from smartweldd.protocol.constants import (
    AbortReason,
    AckStatus,
    Channel,
    Colour,
    ExecStatus,
    MsgType,
    Role,
)
from smartweldd.protocol.messages import (
    Abort,
    Ack,
    ConnectionClosed,
    ControllerError,
    ControllerState,
    ExecDone,
    Execute,
    Heartbeat,
    Hello,
    Home,
    HomeDone,
    Joints,
    LeadThrough,
    Light,
    Message,
    StreamControl,
)

__all__ = ["ControllerLink", "LinkDown", "LinkEvent", "LinkStats", "LinkUp"]

_READ_CHUNK = 65536
_UPLOAD_TYPES = (MsgType.UPLOAD_BEGIN, MsgType.MOVE, MsgType.UPLOAD_END)


@dataclass(frozen=True)
class LinkUp:
    """Both channels are connected, the controller answered HELLO on each, and ``state`` is its first STATE:
    read before anything else, so a daemon knows at once whether the robot is moving (issue 9)."""

    session: int
    command_hello: Hello
    stream_hello: Hello
    state: ControllerState | None = None


@dataclass(frozen=True)
class LinkDown:
    """The session ended (``reason`` says why). ``fatal``: the link will not try again."""

    session: int
    reason: str
    fatal: bool = False


LinkEvent = Message | LinkUp | LinkDown


@dataclass
class LinkStats:
    """Counters of the joint stream and the link; ``lost``/``reordered`` come from the JOINTS counter."""

    samples: int = 0
    lost: int = 0
    reordered: int = 0
    dropped: int = 0  #: joint samples dropped because the consumer fell behind
    sessions: int = 0
    last_sample: int | None = None
    t_ms_first: int | None = None
    t_ms_last: int | None = None
    t_ms_intervals: list[int] = field(default_factory=list, repr=False)

    def reset_stream(self) -> None:
        self.last_sample = None

    def on_sample(self, j: Joints) -> None:
        self.samples += 1
        if self.last_sample is not None:
            if j.sample > self.last_sample + 1:
                self.lost += j.sample - self.last_sample - 1
            elif j.sample <= self.last_sample:
                self.reordered += 1
        if self.t_ms_last is not None and len(self.t_ms_intervals) < 1_000_000:
            self.t_ms_intervals.append(j.t_ms - self.t_ms_last)
        if self.t_ms_first is None:
            self.t_ms_first = j.t_ms
        self.t_ms_last = j.t_ms
        self.last_sample = j.sample


async def _already_received(reader: asyncio.StreamReader) -> bytes | None:
    """Bytes that reached us before a timeout fired: after the event loop was blocked, its timers run before
    the reads that completed meanwhile, so a peer that did speak in time would be declared silent."""
    try:
        async with asyncio.timeout(0.1):  # a few loop turns: the peer's task and a proxy may be just as late
            return await reader.read(_READ_CHUNK)
    except TimeoutError:
        return None


class _Chan:
    """One connected socket with its codec."""

    def __init__(self, channel: Channel, reader: asyncio.StreamReader, writer: asyncio.StreamWriter,
                 conn: Connection, endpoint: str) -> None:
        self.channel = channel
        self.reader = reader
        self.writer = writer
        self.conn = conn
        self.endpoint = endpoint
        self.name = channel.name.lower()

    def write(self, msg: Message) -> int:
        """Encode and queue one frame; returns its seq. The caller drains."""
        seq = self.conn.next_send_seq
        self.writer.write(self.conn.send(msg))
        return seq

    async def drain(self, timeout_s: float) -> None:
        try:
            async with asyncio.timeout(timeout_s):
                await self.writer.drain()
        except (TimeoutError, OSError) as exc:
            raise LinkError(f"cannot write to the {self.name} channel at {self.endpoint}: {exc!r}",
                            endpoint=self.endpoint, channel=self.name) from exc

    async def close(self) -> None:
        self.writer.close()
        with contextlib.suppress(OSError, TimeoutError):
            async with asyncio.timeout(1.0):
                await self.writer.wait_closed()


def _refused(what: str, ack: Ack, e: ControllerError | None,
             chans: dict[Channel, _Chan]) -> CommandRefusedError:
    """The typed refusal of one ACK, with the ERROR frame that preceded it (the controller sends it first)."""
    ch = chans.get(Channel.COMMAND)
    detail = f" ({e.describe()})" if e is not None else ""
    return CommandRefusedError(f"{what}: {ack.status.name}{detail}", command=ack.acked_type.name,
                               status=ack.status.name, code=e.code.name if e is not None else None,
                               move_index=e.move_index if e is not None and e.move_index >= 0 else None,
                               endpoint=ch.endpoint if ch is not None else None)


def _motion_stopped(st: ControllerState, endpoint: str) -> MotionStoppedError | None:
    """A stop RAPID cannot catch (protective stop, collision, singularity) raises no ERRNO: the motion task
    just stops, and the command channel goes silent. The controller's STATE says so (program_running 0, or
    motors_on 0) within its report period; the waiting EXECUTE or HOME fails at once instead of waiting
    execute_timeout_s (issue 9). None while the program runs with the motors on."""
    if st.program_running and st.motors_on:
        return None
    reason = "motors_off" if not st.motors_on else "program_stopped"  # motors off stops the program too
    text = ("the controller's motion program stopped during motion (protective stop, collision or an "
            "error it cannot report)" if reason == "program_stopped" else "the motors went off during motion")
    return MotionStoppedError(text, reason=reason, endpoint=endpoint)


async def _first_state(st: _Chan, timeout_s: float) -> tuple[ControllerState, list[Message]]:
    """The controller's first STATE on a new session (both controllers send one at once), and what came
    before it, bounded by ``timeout_s``."""
    early: list[Message] = []
    try:
        async with asyncio.timeout(timeout_s):
            while True:
                while (ev := st.conn.next_event()) is not None:
                    if isinstance(ev, ConnectionClosed):
                        raise ConnectError(f"{st.endpoint} closed the stream channel before its STATE",
                                           endpoint=st.endpoint, channel=st.name)
                    if isinstance(ev, ControllerState):
                        return ev, early
                    if not isinstance(ev, Heartbeat):
                        early.append(ev)
                st.conn.receive_data(await st.reader.read(_READ_CHUNK))
    except TimeoutError as exc:
        raise ConnectError(f"no STATE from {st.endpoint} within {timeout_s:.1f} s", endpoint=st.endpoint,
                           channel=st.name) from exc


class ControllerLink:
    """Async context manager owning the link's loops in a TaskGroup. See the module docstring."""

    def __init__(self, cfg: LinkConfig, *, rng: random.Random | None = None) -> None:
        self.cfg = cfg
        self.stats = LinkStats()
        #: the EGM stream's counters (link.stream = "egm"; adapters/egm.py)
        self.egm_stats = EgmStats()
        self._rng = rng or random.Random()
        self._tg: asyncio.TaskGroup | None = None
        self._events: asyncio.Queue[LinkEvent] = asyncio.Queue()
        self._up = asyncio.Event()
        self._down = asyncio.Event()
        self._down.set()
        self._fatal: LinkError | None = None
        self._fatal_event = asyncio.Event()
        self._chans: dict[Channel, _Chan] = {}
        self._pending: dict[tuple[Channel, int], asyncio.Future[Ack]] = {}
        self._upload_fut: asyncio.Future[Ack] | None = None
        self._exec_fut: asyncio.Future[ExecDone] | None = None
        self._home_fut: asyncio.Future[HomeDone] | None = None
        self._upload_lock = asyncio.Lock()
        self._motion_busy = False
        #: the controller's own word (STATE.executing): covers motion started before a reconnect
        self._controller_executing = False
        self._stream_wanted = False
        self._session = 0
        self.last_controller_error: ControllerError | None = None
        #: the controller's HELLO on the command channel of the current session
        self.controller_hello: Hello | None = None
        self.last_down_reason: str | None = None

    # ----------------------------------------------------------------------------------------- lifecycle
    async def __aenter__(self) -> ControllerLink:
        self._tg = asyncio.TaskGroup()
        await self._tg.__aenter__()
        self._connect_task = self._tg.create_task(self._connect_loop(), name="link-connect")
        return self

    async def __aexit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                        tb: TracebackType | None) -> bool | None:
        self._connect_task.cancel()
        assert self._tg is not None
        await self._tg.__aexit__(exc_type, exc, tb)
        return None

    @property
    def is_connected(self) -> bool:
        return self._up.is_set()

    async def connected(self, timeout_s: float | None = None) -> None:
        """Wait until the link is up (default bound: ``connect_timeout_s`` + ``backoff_max_s``)."""
        timeout_s = self.cfg.connect_timeout_s + self.cfg.backoff_max_s if timeout_s is None else timeout_s
        if self._fatal is not None:
            raise self._fatal
        try:
            async with asyncio.timeout(timeout_s):
                while not self._up.is_set():
                    up = asyncio.ensure_future(self._up.wait())
                    fatal = asyncio.ensure_future(self._fatal_event.wait())
                    try:
                        await asyncio.wait({up, fatal}, return_when=asyncio.FIRST_COMPLETED)
                    finally:
                        up.cancel()
                        fatal.cancel()
                    if self._fatal is not None:
                        raise self._fatal
        except TimeoutError as exc:
            raise ConnectError(f"controller at {self.cfg.host}:{self.cfg.command_port}/{self.cfg.stream_port} "
                               f"not connected within {timeout_s:.1f} s (last: {self.last_down_reason})",
                               endpoint=f"{self.cfg.host}:{self.cfg.command_port}") from exc

    async def disconnected(self, timeout_s: float) -> None:
        """Wait until the link is down."""
        try:
            async with asyncio.timeout(timeout_s):
                await self._down.wait()
        except TimeoutError as exc:
            raise LinkError(f"link still up after {timeout_s:.1f} s") from exc

    # ------------------------------------------------------------------------------------------- events
    async def events(self) -> AsyncIterator[LinkEvent]:
        """Every event in arrival order, forever (end the loop with break or cancellation)."""
        while True:
            yield await self._events.get()

    async def next_event(self, timeout_s: float) -> LinkEvent:
        """The next event, or LinkError after ``timeout_s``."""
        try:
            async with asyncio.timeout(timeout_s):
                return await self._events.get()
        except TimeoutError as exc:
            raise LinkError(f"no event from the controller within {timeout_s:.1f} s") from exc

    def _emit(self, ev: LinkEvent) -> None:
        if isinstance(ev, Joints) and self._events.qsize() >= self.cfg.event_queue_size:
            self.stats.dropped += 1
            return
        self._events.put_nowait(ev)

    # ----------------------------------------------------------------------------------------- commands
    async def set_lead_through(self, on: bool) -> None:
        await self._command(Channel.COMMAND, LeadThrough(on))

    async def start_stream(self) -> None:
        period_ms = max(1, round(1000.0 / self.cfg.stream_rate_hz))
        self.stats.reset_stream()
        self._stream_wanted = True
        if self.cfg.stream == "egm":
            return  # the controller's EGM position stream runs from its program's start (rapid/SmartWeldEgm.mod)
        await self._command(Channel.STREAM, StreamControl(True, period_ms))

    async def stop_stream(self) -> None:
        self._stream_wanted = False
        if self.cfg.stream == "egm":
            return
        await self._command(Channel.STREAM, StreamControl(False, 0))

    async def set_light(self, colour: Colour, blink: bool = False) -> None:
        await self._command(Channel.STREAM, Light(Colour(colour), blink))

    async def upload(self, movelist: MoveList, timeout_s: float | None = None) -> int:
        """Upload a move list; returns the number of moves the controller stored. LinkError if refused."""
        timeout_s = self.cfg.upload_timeout_s if timeout_s is None else timeout_s
        msgs = upload_messages(movelist)
        n = len(msgs) - 2
        hello = self.controller_hello
        if hello is not None and hello.capacity and n > hello.capacity:
            raise CommandRefusedError(f"move list has {n} moves, the controller stores at most {hello.capacity}",
                                      command="UPLOAD_BEGIN", status=AckStatus.TOO_MANY.name)
        async with self._upload_lock:
            ch = self._chan(Channel.COMMAND)
            fut: asyncio.Future[Ack] = asyncio.get_running_loop().create_future()
            self._upload_fut = fut
            try:
                for i, m in enumerate(msgs):
                    ch.write(m)
                    if i % 32 == 31:
                        await ch.drain(self.cfg.command_timeout_s)
                await ch.drain(self.cfg.command_timeout_s)
                try:
                    async with asyncio.timeout(timeout_s):
                        ack = await fut
                except TimeoutError as exc:
                    raise CommandTimeoutError(f"controller did not acknowledge the upload of {n} moves within "
                                              f"{timeout_s:.1f} s", command="UPLOAD_END", timeout_s=timeout_s,
                                              endpoint=ch.endpoint, channel=ch.name) from exc
            finally:
                self._upload_fut = None
        if ack.status != AckStatus.OK or ack.acked_type != MsgType.UPLOAD_END:
            what = f"move {ack.value}" if ack.acked_type == MsgType.MOVE else ack.acked_type.name
            raise _refused(f"controller refused the upload at {what}", ack, self.last_controller_error, self._chans)
        return ack.value

    async def execute(self, from_index: int = 0) -> None:
        """Start the uploaded list; returns once the controller accepted. Then ``wait_exec_done``."""
        self._exec_fut = asyncio.get_running_loop().create_future()
        self._motion_busy = True
        try:
            await self._command(Channel.COMMAND, Execute(from_index))
        except BaseException:
            self._motion_busy = False
            self._exec_fut = None
            raise

    async def wait_exec_done(self, timeout_s: float) -> ExecDone:
        """The EXEC_DONE of the list started by ``execute`` (status OK, ABORTED or ERROR)."""
        fut = self._exec_fut
        if fut is None:
            raise LinkError("wait_exec_done without execute")
        try:
            async with asyncio.timeout(timeout_s):
                return await asyncio.shield(fut)
        except TimeoutError as exc:
            raise CommandTimeoutError(f"move list still running after {timeout_s:.1f} s", command="EXECUTE",
                                      timeout_s=timeout_s) from exc

    async def abort(self, reason: AbortReason = AbortReason.OPERATOR) -> None:
        """Stop motion now. Sent on the stream channel (read during motion), else on the command channel."""
        channel = Channel.STREAM if Channel.STREAM in self._chans else Channel.COMMAND
        await self._command(channel, Abort(reason))

    async def home(self, j6_sign: int, timeout_s: float | None = None) -> HomeDone:
        """Go home with J6 = j6_sign * 180 deg; returns HOME_DONE, LinkError if homing failed."""
        timeout_s = self.cfg.home_timeout_s if timeout_s is None else timeout_s
        fut: asyncio.Future[HomeDone] = asyncio.get_running_loop().create_future()
        self._home_fut = fut
        self._motion_busy = True
        try:
            await self._command(Channel.COMMAND, Home(j6_sign))
            try:
                async with asyncio.timeout(timeout_s):
                    done = await fut
            except TimeoutError as exc:
                raise CommandTimeoutError(f"homing not done within {timeout_s:.1f} s", command="HOME",
                                          timeout_s=timeout_s) from exc
        finally:
            self._home_fut = None
            self._motion_busy = self._exec_fut is not None and not self._exec_fut.done()
        if done.status != ExecStatus.OK:
            e = self.last_controller_error
            raise CommandRefusedError(f"homing ended with {done.status.name}{self._err_detail()}",
                                      command="HOME", status=done.status.name,
                                      code=e.code.name if e is not None else None)
        return done

    def _err_detail(self) -> str:
        e = self.last_controller_error
        return f" ({e.describe()})" if e is not None else ""


    def _chan(self, channel: Channel) -> _Chan:
        ch = self._chans.get(channel)
        if ch is None or not self._up.is_set():
            raise LinkDownError(f"controller link is down ({self.last_down_reason or 'not connected yet'})",
                                endpoint=f"{self.cfg.host}:{self.cfg.command_port}")
        return ch

    async def _command(self, channel: Channel, msg: Message, timeout_s: float | None = None) -> Ack:
        timeout_s = self.cfg.command_timeout_s if timeout_s is None else timeout_s
        ch = self._chan(channel)
        fut: asyncio.Future[Ack] = asyncio.get_running_loop().create_future()
        seq = ch.conn.next_send_seq
        key = (channel, seq)
        self._pending[key] = fut
        try:
            ch.write(msg)
            await ch.drain(timeout_s)
            async with asyncio.timeout(timeout_s):
                ack = await fut
        except TimeoutError as exc:
            raise CommandTimeoutError(f"no ACK for {msg.TYPE.name} (seq {seq}) on the {ch.name} channel within "
                                      f"{timeout_s:.1f} s", command=msg.TYPE.name, timeout_s=timeout_s,
                                      endpoint=ch.endpoint, channel=ch.name) from exc
        finally:
            self._pending.pop(key, None)
        if ack.status != AckStatus.OK:
            raise _refused(f"controller refused {msg.TYPE.name}", ack, self.last_controller_error, self._chans)
        return ack

    # ------------------------------------------------------------------------------------- the loops
    async def _connect_loop(self) -> None:
        attempt = 0
        while True:
            try:
                await self._run_session()
                attempt = 0  # the session was up; start the backoff afresh
            except VersionMismatchError as exc:
                self._fatal = IncompatibleControllerError(f"controller link refused: {exc}",
                                                          endpoint=f"{self.cfg.host}:{self.cfg.command_port}")
                self._fatal.__cause__ = exc
                self.last_down_reason = str(exc)
                self._fatal_event.set()
                self._emit(LinkDown(self._session, str(exc), fatal=True))
                return
            except (OSError, LinkError) as exc:
                self.last_down_reason = f"connect failed: {exc}"
            delay = min(self.cfg.backoff_max_s, self.cfg.backoff_initial_s * (2.0 ** min(attempt, 30)))
            attempt += 1
            await asyncio.sleep(delay * self._rng.uniform(0.5, 1.0))

    async def _open(self, channel: Channel, port: int) -> tuple[_Chan, Hello]:
        endpoint = f"{self.cfg.host}:{port}"
        try:
            async with asyncio.timeout(self.cfg.connect_timeout_s):
                reader, writer = await asyncio.open_connection(self.cfg.host, port)
        except (TimeoutError, OSError) as exc:
            raise ConnectError(f"cannot connect the {channel.name.lower()} channel to {endpoint}: {exc!r}",
                               endpoint=endpoint, channel=channel.name.lower()) from exc
        ch = _Chan(channel, reader, writer, Connection(Role.DAEMON, channel), endpoint)
        try:
            ch.write(Hello(Role.DAEMON, channel, 0, round(self.cfg.heartbeat_s * 1000),
                           round(self.cfg.peer_timeout_s * 1000)))
            await ch.drain(self.cfg.connect_timeout_s)
            async with asyncio.timeout(self.cfg.connect_timeout_s):
                while True:
                    ev = ch.conn.next_event()
                    if isinstance(ev, Hello):
                        return ch, ev
                    if isinstance(ev, ConnectionClosed):
                        raise ConnectError(f"{endpoint} closed the {ch.name} channel during the handshake",
                                           endpoint=endpoint, channel=ch.name)
                    if ev is None:
                        ch.conn.receive_data(await reader.read(_READ_CHUNK))
        except TimeoutError as exc:
            await ch.close()
            raise ConnectError(f"no HELLO from {endpoint} ({ch.name} channel) within "
                               f"{self.cfg.connect_timeout_s:.1f} s", endpoint=endpoint, channel=ch.name) from exc
        except BaseException:
            await ch.close()
            raise

    async def _run_session(self) -> None:
        cmd, cmd_hello = await self._open(Channel.COMMAND, self.cfg.command_port)
        try:
            st, st_hello = await self._open(Channel.STREAM, self.cfg.stream_port)
        except BaseException:
            await cmd.close()
            raise
        # with link.stream = "egm" the samples come as UDP datagrams (adapters/egm.py); the port is bound before
        # the link is up, so a port in use is a failed connect, not a session that drops at once
        egm = (EgmReceiver(self.cfg, lambda j: self._dispatch(Channel.STREAM, j), self.egm_stats)
               if self.cfg.stream == "egm" else None)
        try:
            state, early = await _first_state(st, self.cfg.connect_timeout_s)
            if egm is not None:
                await egm.__aenter__()
        except BaseException:
            await cmd.close()
            await st.close()
            raise
        self._session += 1
        self.stats.sessions += 1
        self.stats.reset_stream()
        self._chans = {Channel.COMMAND: cmd, Channel.STREAM: st}
        self.controller_hello = cmd_hello
        self._controller_executing = state.executing
        self._up.set()
        self._down.clear()
        self._emit(LinkUp(self._session, cmd_hello, st_hello, state))
        for msg in early:
            self._dispatch(Channel.STREAM, msg)
        reason = "link closed"
        try:
            async with asyncio.TaskGroup() as tg:
                tg.create_task(self._receive_loop(cmd), name="link-receive-command")
                tg.create_task(self._receive_loop(st), name="link-receive-stream")
                tg.create_task(self._heartbeat_loop(), name="link-heartbeat")
                if self._stream_wanted:
                    tg.create_task(self._restart_stream(), name="link-restart-stream")
                if egm is not None:
                    tg.create_task(egm.watch(), name="link-receive-egm")  # EGM silence ends the session
        except* (LinkError, OSError) as eg:
            reason = str(eg.exceptions[0])
        finally:
            self._up.clear()
            self._chans = {}
            self._controller_executing = False
            self.last_down_reason = reason
            if egm is not None:
                await egm.__aexit__(None, None, None)
            self._fail_waiters(LinkError(f"controller link lost: {reason}"))
            await cmd.close()
            await st.close()
            self._down.set()
            self._emit(LinkDown(self._session, reason))

    async def _restart_stream(self) -> None:
        try:
            await self.start_stream()
        except LinkError as exc:
            raise LinkError(f"could not restart the joint stream after reconnecting: {exc}") from exc

    def _fail_waiters(self, err: LinkError) -> None:
        futs: list[asyncio.Future[Any]] = [*self._pending.values()]
        futs += [f for f in (self._upload_fut, self._exec_fut, self._home_fut) if f is not None]
        for f in futs:
            if not f.done():
                f.set_exception(err)
                f.exception()  # mark retrieved: nobody may be awaiting it any more
        self._motion_busy = False

    async def _heartbeat_loop(self) -> None:
        loop = asyncio.get_running_loop()
        while True:
            t_ms = int(loop.time() * 1000) % (1 << 32)
            for ch in list(self._chans.values()):
                ch.write(Heartbeat(t_ms))
                await ch.drain(self.cfg.peer_timeout_s)
            await asyncio.sleep(self.cfg.heartbeat_s)

    async def _receive_loop(self, ch: _Chan) -> None:
        # Liveness counts whole valid frames, never bytes: the deadline moves only when the codec returns a
        # frame, so a peer dripping one byte a second is as silent as one sending nothing (issue 9).
        loop = asyncio.get_running_loop()
        deadline = loop.time() + self.cfg.peer_timeout_s
        while True:
            try:
                async with asyncio.timeout_at(deadline):
                    data = await ch.reader.read(_READ_CHUNK)
            except TimeoutError as exc:
                late = await _already_received(ch.reader)
                if late is not None:
                    data = late  # it came in time; our own loop was late (a blocked event loop wakes timers first)
                elif ch.channel == Channel.COMMAND and (self._motion_busy or self._controller_executing):
                    deadline = loop.time() + self.cfg.peer_timeout_s
                    continue  # the motion task is inside a move and cannot write (module docstring)
                else:
                    raise PeerSilentError(
                        f"controller silent for {self.cfg.peer_timeout_s:.1f} s on the {ch.name} channel "
                        f"({ch.endpoint}): no whole frame", timeout_s=self.cfg.peer_timeout_s,
                        endpoint=ch.endpoint, channel=ch.name) from exc
            ch.conn.receive_data(data)
            while (ev := ch.conn.next_event()) is not None:
                if isinstance(ev, ConnectionClosed):
                    raise LinkError(f"controller closed the {ch.name} channel ({ch.endpoint})",
                                    endpoint=ch.endpoint, channel=ch.name)
                deadline = loop.time() + self.cfg.peer_timeout_s
                self._dispatch(ch.channel, ev)

    def _dispatch(self, channel: Channel, msg: Message) -> None:
        if isinstance(msg, Heartbeat):
            return
        if isinstance(msg, Ack):
            if msg.acked_type in _UPLOAD_TYPES and self._upload_fut is not None:
                if not self._upload_fut.done() and (msg.status != AckStatus.OK
                                                    or msg.acked_type == MsgType.UPLOAD_END):
                    self._upload_fut.set_result(msg)
                return
            fut = self._pending.get((channel, msg.acked_seq))
            if fut is not None and not fut.done():
                fut.set_result(msg)
            return
        if isinstance(msg, Joints):
            self.stats.on_sample(msg)
        elif isinstance(msg, ControllerState):
            self._controller_executing = msg.executing
            err = _motion_stopped(msg, f"{self.cfg.host}:{self.cfg.command_port}") if self._motion_busy else None
            if err is not None:
                for f in (self._exec_fut, self._home_fut):
                    if f is not None and not f.done():
                        f.set_exception(err)
                        f.exception()
                self._motion_busy = False
        elif isinstance(msg, ControllerError):
            self.last_controller_error = msg
        elif isinstance(msg, ExecDone):
            if self._exec_fut is not None and not self._exec_fut.done():
                self._exec_fut.set_result(msg)
            self._motion_busy = False
        elif isinstance(msg, HomeDone):
            if self._home_fut is not None and not self._home_fut.done():
                self._home_fut.set_result(msg)
            self._motion_busy = self._exec_fut is not None and not self._exec_fut.done()
        self._emit(msg)
