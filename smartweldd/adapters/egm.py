"""The daemon's EGM receiver: the controller's EgmRobot datagrams in, joint samples out (``link.stream = "egm"``).

EGM's position stream is one-way UDP: the controller sends to the address and port of its UdpUc device
(rapid/README.md) and never waits for an answer, so there is no connection to open or lose. This adapter binds
``link.egm_bind:link.egm_port``, decodes each datagram (:func:`smartweldd.protocol.egm.decode_robot`, pure) and
hands the caller the same :class:`~smartweldd.protocol.messages.Joints` the socket stream produces:

- ``sample`` is the EgmHeader seqno, ``t_ms`` the controller's send time (EgmHeader.tm), ``joints_deg`` and the
  TCP pose from ``feedBack``.
- Only *fresh* datagrams become samples (:class:`~smartweldd.protocol.egm.SeqTracker`): a duplicate or a late
  (reordered) one is counted and dropped, a gap is counted as lost, so the samples keep the controller's order;
  a stream started again (seqno far off) is counted as a restart and followed.
- Datagrams from any address but the controller's (``link.host``) are counted as foreign and ignored; so is
  garbage (counted, the last reason kept): one bad datagram never ends the stream.
- Liveness as on the socket stream: :meth:`EgmReceiver.watch` raises :class:`~smartweldd.errors.PeerSilentError`
  when no usable datagram came for ``link.peer_timeout_s``, which ends the link's session (a link fault).
"""

from __future__ import annotations

import asyncio
import socket
from collections.abc import Callable
from dataclasses import dataclass
from types import TracebackType
from typing import NoReturn

from smartweldd.config import LinkConfig
from smartweldd.errors import ConnectError, EgmDecodeError, PeerSilentError
from smartweldd.protocol.egm import MAX_DATAGRAM, EgmFeedback, SeqTracker, decode_robot
from smartweldd.protocol.messages import Joints

__all__ = ["EgmReceiver", "EgmStats", "joints_from_feedback"]

#: the EGM socket's receive buffer asked for: about 8 s of datagrams (the kernel caps it at rmem_max)
RCVBUF_BYTES = 4 << 20


@dataclass
class EgmStats:
    """Counters of the EGM stream (they survive reconnects)."""

    datagrams: int = 0  #: every datagram received, good or bad
    samples: int = 0  #: fresh datagrams handed on as samples
    lost: int = 0  #: seqno gaps
    late: int = 0  #: older than the last sample (reordered by the network): dropped
    duplicates: int = 0
    restarts: int = 0  #: the controller started its stream again (a seqno far from the last)
    garbage: int = 0  #: not usable EgmRobot feedback (EgmDecodeError)
    foreign: int = 0  #: from another address than the controller's
    last_garbage: str | None = None


def joints_from_feedback(fb: EgmFeedback) -> Joints:
    """The socket stream's sample for one EGM datagram (EGM's joints and pose are in degrees, mm, wxyz)."""
    j1, j2, j3, j4, j5, j6 = fb.joints_deg
    if fb.tcp_pos_mm is not None and fb.tcp_quat_wxyz is not None:
        return Joints(fb.seqno, fb.tm_ms, (j1, j2, j3, j4, j5, j6), fb.tcp_pos_mm, fb.tcp_quat_wxyz)
    return Joints(fb.seqno, fb.tm_ms, (j1, j2, j3, j4, j5, j6))


class _Protocol(asyncio.DatagramProtocol):
    def __init__(self, receiver: EgmReceiver) -> None:
        self.r = receiver

    def datagram_received(self, data: bytes, addr: tuple[str | int, ...]) -> None:
        self.r.on_datagram(data, str(addr[0]))

    def error_received(self, exc: Exception) -> None:
        # ICMP errors for a socket that never sends; nothing to do but not to die of it
        self.r.stats.last_garbage = f"socket error: {exc!r}"


class EgmReceiver:
    """Async context manager: the bound UDP socket. ``on_sample`` is called on the event loop, in order."""

    def __init__(self, cfg: LinkConfig, on_sample: Callable[[Joints], None], stats: EgmStats | None = None) -> None:
        self.cfg = cfg
        self.on_sample = on_sample
        self.stats = stats if stats is not None else EgmStats()
        self.seq = SeqTracker()
        self._last_alive = 0.0
        self._peer_ips: frozenset[str] = frozenset()
        self._transport: asyncio.DatagramTransport | None = None
        self._sock: socket.socket | None = None
        self.endpoint = f"{cfg.egm_bind}:{cfg.egm_port}"

    async def __aenter__(self) -> EgmReceiver:
        loop = asyncio.get_running_loop()
        try:
            infos = await loop.getaddrinfo(self.cfg.host, None, family=socket.AF_INET, type=socket.SOCK_DGRAM)
            self._peer_ips = frozenset(str(i[4][0]) for i in infos)
            # our own socket, so that drain() can read it directly
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                # 250 datagrams a second: a default receive buffer (212 KB, about 0.8 s of them on Linux)
                # overflows when the event loop stalls for longer, and the samples are lost; ask for more (the
                # kernel caps it at net.core.rmem_max)
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
                sock.setblocking(False)
                sock.bind((self.cfg.egm_bind, self.cfg.egm_port))
            except OSError:
                sock.close()
                raise
            self._sock = sock
            self._transport, _ = await loop.create_datagram_endpoint(lambda: _Protocol(self), sock=sock)
        except OSError as exc:
            raise ConnectError(f"cannot bind the EGM UDP port {self.endpoint} (link.egm_bind, link.egm_port): "
                               f"{exc.strerror or exc}", endpoint=self.endpoint, channel="egm") from exc
        return self

    async def __aexit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                        tb: TracebackType | None) -> None:
        if self._transport is not None:
            self._transport.close()  # closes the socket too
            self._transport = None
            self._sock = None

    def drain(self) -> None:
        """Handle every datagram already waiting in the socket, now.

        The event loop reads a UDP socket one datagram per turn but a TCP socket a buffer at a time, so after a
        stalled loop a BUTTON frame would be handled before hundreds of samples the controller sent before it,
        and a recording would start that much early (seen: 1.3 s of the approach in a demonstration). The link
        calls this before each event of the stream channel, so samples and events keep the controller's order,
        as JOINTS and BUTTON on one TCP channel do."""
        sock = self._sock
        while sock is not None:
            try:
                data, addr = sock.recvfrom(MAX_DATAGRAM + 1)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:  # an ICMP error queued on the socket; the next read goes on
                self.stats.last_garbage = f"socket error: {exc!r}"
                continue
            self.on_datagram(data, str(addr[0]))

    @property
    def port(self) -> int:
        """The bound port (useful with ``egm_port = 0``)."""
        assert self._transport is not None
        return int(self._transport.get_extra_info("sockname")[1])

    def on_datagram(self, data: bytes, src_ip: str) -> None:
        s = self.stats
        s.datagrams += 1
        if src_ip not in self._peer_ips:
            s.foreign += 1
            return
        try:
            fb = decode_robot(data)
        except EgmDecodeError as exc:
            s.garbage += 1
            s.last_garbage = str(exc)
            return
        # a whole usable datagram from the controller is a sign of life, as a whole frame is on the socket
        self._last_alive = asyncio.get_running_loop().time()
        verdict = self.seq.classify(fb.seqno)
        if verdict.kind == "duplicate":
            s.duplicates += 1
            return
        if verdict.kind == "late":
            s.late += 1
            return
        if verdict.kind == "restart":
            s.restarts += 1
        s.lost += verdict.lost
        s.samples += 1
        self.on_sample(joints_from_feedback(fb))

    async def watch(self) -> NoReturn:
        """Raise PeerSilentError once no usable datagram came for ``peer_timeout_s``; never returns otherwise.

        It sleeps until the deadline of the last datagram instead of waking for each one (250 a second). After
        a blocked loop the datagrams read in the same turn are handled before this task resumes, so a
        controller that did speak in time is not declared silent."""
        loop = asyncio.get_running_loop()
        timeout_s = self.cfg.peer_timeout_s
        self._last_alive = loop.time()
        while True:
            await asyncio.sleep(max(0.0, self._last_alive + timeout_s - loop.time()))
            if loop.time() >= self._last_alive + timeout_s:
                raise PeerSilentError(f"no EGM datagram from the controller for {timeout_s:.1f} s on "
                                      f"{self.endpoint}", timeout_s=timeout_s, endpoint=self.endpoint,
                                      channel="egm")

    async def run(self) -> NoReturn:
        """Bind, then :meth:`watch` until the stream falls silent (the link's ``link-receive-egm`` task)."""
        async with self:
            await self.watch()
        raise AssertionError("unreachable")  # pragma: no cover

