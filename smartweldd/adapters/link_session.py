"""One session of the controller link: both TCP channels, their handshake, their receive loops and the
heartbeat (part of :class:`smartweldd.adapters.link.ControllerLink`; docs/protocol.md is the wire spec).

A :class:`LinkSession` lives from the two HELLOs to the first failure (EOF, a ProtocolError, a silent peer);
:class:`~smartweldd.adapters.link_connection.LinkConnection` then opens the next one. What the frames mean is
not decided here: every frame goes to the ``dispatch`` callback in arrival order.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Callable, Coroutine
from typing import Any

from smartweldd.config import LinkConfig
from smartweldd.errors import ConnectError, LinkError, PeerSilentError
from smartweldd.protocol.codec import Connection
from smartweldd.protocol.constants import Channel, Role
from smartweldd.protocol.messages import ConnectionClosed, ControllerState, Heartbeat, Hello, Message

__all__ = ["READ_CHUNK", "LinkChannel", "LinkSession", "already_received", "open_session"]

READ_CHUNK = 65536


async def already_received(reader: asyncio.StreamReader) -> bytes | None:
    """Bytes that reached us before a timeout fired: after the event loop was blocked, its timers run before
    the reads that completed meanwhile, so a peer that did speak in time would be declared silent."""
    try:
        async with asyncio.timeout(0.1):  # a few loop turns: the peer's task and a proxy may be just as late
            return await reader.read(READ_CHUNK)
    except TimeoutError:
        return None


class LinkChannel:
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


async def _open_channel(cfg: LinkConfig, channel: Channel, port: int) -> tuple[LinkChannel, Hello]:
    """Connect one channel and exchange HELLO, bounded by ``connect_timeout_s``."""
    endpoint = f"{cfg.host}:{port}"
    try:
        async with asyncio.timeout(cfg.connect_timeout_s):
            reader, writer = await asyncio.open_connection(cfg.host, port)
    except (TimeoutError, OSError) as exc:
        raise ConnectError(f"cannot connect the {channel.name.lower()} channel to {endpoint}: {exc!r}",
                           endpoint=endpoint, channel=channel.name.lower()) from exc
    ch = LinkChannel(channel, reader, writer, Connection(Role.DAEMON, channel), endpoint)
    try:
        ch.write(Hello(Role.DAEMON, channel, 0, round(cfg.heartbeat_s * 1000), round(cfg.peer_timeout_s * 1000)))
        await ch.drain(cfg.connect_timeout_s)
        async with asyncio.timeout(cfg.connect_timeout_s):
            while True:
                ev = ch.conn.next_event()
                if isinstance(ev, Hello):
                    return ch, ev
                if isinstance(ev, ConnectionClosed):
                    raise ConnectError(f"{endpoint} closed the {ch.name} channel during the handshake",
                                       endpoint=endpoint, channel=ch.name)
                if ev is None:
                    ch.conn.receive_data(await reader.read(READ_CHUNK))
    except TimeoutError as exc:
        await ch.close()
        raise ConnectError(f"no HELLO from {endpoint} ({ch.name} channel) within {cfg.connect_timeout_s:.1f} s",
                           endpoint=endpoint, channel=ch.name) from exc
    except BaseException:
        await ch.close()
        raise


async def _first_state(st: LinkChannel, timeout_s: float) -> tuple[ControllerState, list[Message]]:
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
                st.conn.receive_data(await st.reader.read(READ_CHUNK))
    except TimeoutError as exc:
        raise ConnectError(f"no STATE from {st.endpoint} within {timeout_s:.1f} s", endpoint=st.endpoint,
                           channel=st.name) from exc


class LinkSession:
    """Both channels of one session, from the HELLOs on. ``dispatch(channel, frame)`` gets every frame but
    HEARTBEAT; ``motion_busy()`` says the command channel may be silent (the RAPID motion task is inside a
    move and cannot write, so only the stream channel proves the controller alive)."""

    def __init__(self, cfg: LinkConfig, cmd: LinkChannel, st: LinkChannel, cmd_hello: Hello, st_hello: Hello,
                 state: ControllerState, early: list[Message]) -> None:
        self.cfg = cfg
        self.chans = {Channel.COMMAND: cmd, Channel.STREAM: st}
        self.cmd_hello = cmd_hello
        self.st_hello = st_hello
        #: the controller's first STATE, and the frames that came before it (handed on after LinkUp)
        self.state = state
        self.early = early

    async def run(self, dispatch: Callable[[Channel, Message], None], motion_busy: Callable[[], bool],
                  *extra: tuple[str, Callable[[], Coroutine[Any, Any, None]]]) -> None:
        """The receive loops and the heartbeat, and each named ``extra`` task, until the first one fails."""
        async with asyncio.TaskGroup() as tg:
            for ch in self.chans.values():
                tg.create_task(self._receive_loop(ch, dispatch, motion_busy), name=f"link-receive-{ch.name}")
            tg.create_task(self._heartbeat_loop(), name="link-heartbeat")
            for name, task in extra:
                tg.create_task(task(), name=name)

    async def close(self) -> None:
        for ch in self.chans.values():
            await ch.close()

    async def _heartbeat_loop(self) -> None:
        loop = asyncio.get_running_loop()
        while True:
            t_ms = int(loop.time() * 1000) % (1 << 32)
            for ch in list(self.chans.values()):
                ch.write(Heartbeat(t_ms))
                await ch.drain(self.cfg.peer_timeout_s)
            await asyncio.sleep(self.cfg.heartbeat_s)

    async def _receive_loop(self, ch: LinkChannel, dispatch: Callable[[Channel, Message], None],
                            motion_busy: Callable[[], bool]) -> None:
        # Liveness counts whole valid frames, never bytes: the deadline moves only when the codec returns a
        # frame, so a peer dripping one byte a second is as silent as one sending nothing (issue 9).
        loop = asyncio.get_running_loop()
        timeout_s = self.cfg.peer_timeout_s
        deadline = loop.time() + timeout_s
        while True:
            try:
                async with asyncio.timeout_at(deadline):
                    data = await ch.reader.read(READ_CHUNK)
            except TimeoutError as exc:
                late = await already_received(ch.reader)
                if late is not None:
                    data = late  # it came in time; our own loop was late (a blocked event loop wakes timers first)
                elif ch.channel == Channel.COMMAND and motion_busy():
                    deadline = loop.time() + timeout_s
                    continue  # the motion task is inside a move and cannot write (class docstring)
                else:
                    raise PeerSilentError(
                        f"controller silent for {timeout_s:.1f} s on the {ch.name} channel ({ch.endpoint}): "
                        "no whole frame", timeout_s=timeout_s, endpoint=ch.endpoint, channel=ch.name) from exc
            ch.conn.receive_data(data)
            while (ev := ch.conn.next_event()) is not None:
                if isinstance(ev, ConnectionClosed):
                    raise LinkError(f"controller closed the {ch.name} channel ({ch.endpoint})",
                                    endpoint=ch.endpoint, channel=ch.name)
                deadline = loop.time() + timeout_s
                if not isinstance(ev, Heartbeat):
                    dispatch(ch.channel, ev)


async def open_session(cfg: LinkConfig) -> LinkSession:
    """Connect both channels, exchange HELLO on each and read the controller's first STATE; nothing is left
    open when any step fails."""
    cmd, cmd_hello = await _open_channel(cfg, Channel.COMMAND, cfg.command_port)
    try:
        st, st_hello = await _open_channel(cfg, Channel.STREAM, cfg.stream_port)
    except BaseException:
        await cmd.close()
        raise
    try:
        state, early = await _first_state(st, cfg.connect_timeout_s)
    except BaseException:
        await cmd.close()
        await st.close()
        raise
    return LinkSession(cfg, cmd, st, cmd_hello, st_hello, state, early)
