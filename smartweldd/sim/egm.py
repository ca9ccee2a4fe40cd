"""The simulated controller's EGM position stream (``link.stream = "egm"``), as rapid/SmartWeldEgm.mod runs it.

``EGMStreamStart egmId \\SampleRate:=4`` makes a real controller send one EgmRobot datagram every 4 ms to its
UdpUc device's remote address, from the moment the motion task starts it until ``EGMStreamStop``, whether or
not anyone listens and whatever the TCP channels do: UDP has no session. This class does the same from the
sim's servo tick: the joints and the TCP pose of the same motion state the socket stream reports, the seqno
counting every datagram, ``tm`` the controller clock (the sim's one wire clock), and the motors and RAPID
execution state. While the program is stopped (a protective stop) nothing is sent, as the STOP event routine
stops the stream; a restarted program streams again from seqno 0. Datagrams to a port nobody has bound are
lost, as on the wire (the ICMP error is ignored).

Faults for tests: :meth:`silence` (the stream stops, the TCP channels do not: EGM stopped by the controller, a
UdpUc device pointed elsewhere, a firewall), :meth:`resume`, :meth:`send_raw` (any bytes from the controller's
address).
"""

from __future__ import annotations

import asyncio
import socket
from collections.abc import Iterable

from smartweldd.protocol.egm import EgmFeedback, encode_robot

__all__ = ["SimEgmStream"]


class _Quiet(asyncio.DatagramProtocol):
    def error_received(self, exc: Exception) -> None:
        pass  # ICMP port unreachable while no daemon listens: EGM keeps sending regardless


class SimEgmStream:
    """One-way EGM sender to ``(host, port)``; ``tick`` sends one datagram when one is due."""

    def __init__(self, host: str, port: int, period_ms: int) -> None:
        self.remote = (host, port)
        self.period_s = period_ms / 1000.0
        self.seqno = 0
        self.sent = 0
        self.silenced = False
        self._stopped = False
        self._transport: asyncio.DatagramTransport | None = None
        self._next_t = 0.0

    async def open(self) -> None:
        loop = asyncio.get_running_loop()
        self._transport, _ = await loop.create_datagram_endpoint(_Quiet, remote_addr=self.remote,
                                                                 family=socket.AF_INET)

    def close(self) -> None:
        if self._transport is not None:
            self._transport.close()
            self._transport = None

    def silence(self) -> None:
        """Stop sending (the TCP channels go on)."""
        self.silenced = True

    def resume(self) -> None:
        self.silenced = False

    def send_raw(self, data: bytes) -> None:
        """Any bytes as one datagram from the controller's address (garbage, a foreign message)."""
        if self._transport is not None:
            self._transport.sendto(data)

    def tick(self, t_sim: float, t_ms: int, q_deg: Iterable[float], pos_mm: Iterable[float],
             quat_wxyz: Iterable[float], motors_on: bool, rapid_running: bool) -> None:
        """One servo tick at simulated time ``t_sim``: send a datagram if one sample period has passed."""
        if not rapid_running:
            # the STOP event routine stops the stream (SwEgmStop); the restarted program sets it up anew and
            # a new EGM identity counts from 0 (SwEgmStart from SwMotionInit)
            self._stopped = True
            return
        if self._stopped:
            self._stopped = False
            self.seqno = 0
        if t_sim + 1e-9 < self._next_t or self._transport is None:
            return
        # never more than one per tick: a sped-up sim spaces them further apart on its clock, as JOINTS
        self._next_t = max(self._next_t + self.period_s, t_sim)
        if self.silenced:
            return
        x, y, z = (float(v) for v in pos_mm)
        w, qx, qy, qz = (float(v) for v in quat_wxyz)
        fb = EgmFeedback(self.seqno, t_ms, tuple(float(v) for v in q_deg), (x, y, z), (w, qx, qy, qz),
                         clock_s=t_sim, motors_on=motors_on, rapid_running=rapid_running)
        self.seqno = (self.seqno + 1) % (1 << 32)
        self._transport.sendto(encode_robot(fb))
        self.sent += 1


def free_udp_port(host: str = "127.0.0.1") -> int:
    """A UDP port free on ``host`` now, for a sim and a daemon that must agree on egm_port before either binds
    (EGM's remote port is configured on the controller, not negotiated)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])
