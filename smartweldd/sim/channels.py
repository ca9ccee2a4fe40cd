"""The simulated controller's two sockets, served as RAPID's two tasks serve theirs (a mixin of
:class:`smartweldd.sim.controller.SimController`).

RAPID ``SwLinkAccept`` / ``SwCommandSession`` / ``SwStreamSession``: one session per channel at a time, HELLO
first, HEARTBEAT from the background task always and from the motion task only between commands, and a
command that arrives while the motion task is busy waits until the move is over. What a frame *means* is
:mod:`smartweldd.sim.dispatch`'s job; what leaving a session does to a running motion is in
:mod:`smartweldd.sim.faults`.
"""

from __future__ import annotations

import asyncio
import struct
from typing import TYPE_CHECKING

from smartweldd.adapters.link_session import READ_CHUNK, already_received
from smartweldd.errors import ProtocolError, VersionMismatchError
from smartweldd.protocol.codec import Connection
from smartweldd.protocol.constants import MAGIC, MAX_MOVES, Channel, Colour, MsgType, Role
from smartweldd.protocol.messages import (
    ArcReport,
    ConnectionClosed,
    ControllerError,
    ExecDone,
    Heartbeat,
    Hello,
    HomeDone,
    Message,
    Progress,
)

if TYPE_CHECKING:
    from smartweldd.sim.controller import SimController

__all__ = ["ChannelServer", "Peer"]


class Peer:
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



class _PeerGone(Exception):
    """The daemon closed or went silent: end this connection's tasks."""


class ChannelServer:
    """RAPID's socket sessions on the command and the stream channel, and the one clock on the wire."""

    def _wire_ms(self: SimController) -> int:
        """THE clock on the wire (every t_ms, both channels): the simulated controller clock, as RAPID's
        background-task clock is the only one it puts on the wire."""
        return round(self.t_sim * 1000) % (1 << 32)

    @property
    def _stalled(self: SimController) -> bool:
        return asyncio.get_running_loop().time() < self._stalled_until

    def _send(self: SimController, channel: Channel, msg: Message) -> None:
        p = self._peers.get(channel)
        if p is None or self._stalled:
            return
        if channel == Channel.COMMAND:
            if not self.program_running:
                return  # the motion task is stopped: it writes nothing
            if self._motion is not None and not isinstance(msg, Progress | ExecDone | HomeDone | ControllerError
                                                            | ArcReport):
                return  # inside a move RAPID writes only from its trigger TRAPs (PROGRESS), then the end
        p.write(msg)

    async def _serve(self: SimController, channel: Channel, reader: asyncio.StreamReader,
                     writer: asyncio.StreamWriter) -> None:
        # RAPID accepts the next connection only when the current session has ended (SocketAccept is called
        # again from main): until then a new client is connected by the OS but gets no HELLO
        async with self._sessions[channel]:
            if channel == Channel.COMMAND:
                await self._running.wait()  # a stopped motion task accepts nothing
            await self._session(channel, Peer(channel, reader, writer))

    async def _session(self: SimController, channel: Channel, peer: Peer) -> None:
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
            self._notify()

    async def _handshake(self: SimController, peer: Peer) -> bool:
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
                    peer.conn.receive_data(await peer.reader.read(READ_CHUNK))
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

    async def _heartbeat_loop(self: SimController, peer: Peer) -> None:
        assert peer.hello is not None
        period = max(peer.hello.heartbeat_ms, 50) / 1000.0
        while peer.open:
            if peer.channel == Channel.STREAM or (self._motion is None and self.program_running
                                                  and not self._prechecking):
                # (the motion task beats only between commands: not inside a move, not when stopped)
                self._send_to(peer, Heartbeat(self._wire_ms()))  # one time base: the controller clock
            await asyncio.sleep(period)

    def _send_to(self: SimController, peer: Peer, msg: Message) -> None:
        if self._peers.get(peer.channel) is peer:
            self._send(peer.channel, msg)

    async def _receive_loop(self: SimController, peer: Peer) -> None:
        assert peer.hello is not None
        timeout = max(peer.hello.timeout_ms, 100) / 1000.0
        loop = asyncio.get_running_loop()
        # as RAPID's SwTryRecv: only a whole valid frame is a sign of life, bytes are not
        deadline = loop.time() + timeout
        while True:
            try:
                async with asyncio.timeout_at(deadline):
                    data = await peer.reader.read(READ_CHUNK)
            except TimeoutError:
                late = await already_received(peer.reader)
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

