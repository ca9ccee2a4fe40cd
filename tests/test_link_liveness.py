"""Liveness and typed errors of the daemon's controller link, against peers on 127.0.0.1 over real TCP.

The dripping peer below is a stream fake (it speaks the real codec for the handshake, then writes single
bytes); everything else is the simulated controller.
"""

from __future__ import annotations

import asyncio

import pytest

from smartweldd.adapters.link import ControllerLink, LinkDown, LinkUp
from smartweldd.config import Config, LinkConfig
from smartweldd.errors import (
    CommandRefusedError,
    ConnectError,
    IncompatibleControllerError,
    LinkDownError,
    LinkError,
    PeerSilentError,
)
from smartweldd.protocol.codec import Connection
from smartweldd.protocol.constants import AckStatus, Channel, Colour, ErrorCode, OpMode, Role
from smartweldd.protocol.messages import ControllerState, Heartbeat, Hello
from smartweldd.sim.controller import SimController
from smartweldd.sim.faults import Faults

FAST = {"heartbeat_s": 0.1, "peer_timeout_s": 0.6, "connect_timeout_s": 1.0, "backoff_initial_s": 0.05,
        "backoff_max_s": 0.2, "command_timeout_s": 2.0}


async def _dripping_controller(reader: asyncio.StreamReader, writer: asyncio.StreamWriter,
                               channel: Channel, stop: asyncio.Event) -> None:
    """A controller that answers HELLO, then sends the bytes of heartbeats one byte every 0.2 s."""
    conn = Connection(Role.CONTROLLER, channel)
    while (ev := conn.next_event()) is None:
        conn.receive_data(await reader.read(4096))
    assert isinstance(ev, Hello)
    writer.write(conn.send(Hello(Role.CONTROLLER, channel, 500, ev.heartbeat_ms, ev.timeout_ms)))
    if channel == Channel.STREAM:  # the first STATE, which the daemon reads before anything else
        writer.write(conn.send(ControllerState(True, False, OpMode.AUTO, True, False)))
    frames = b"".join(conn.send(Heartbeat(i)) for i in range(100))
    try:
        for b in frames:
            if stop.is_set():
                break
            writer.write(bytes([b]))
            await writer.drain()
            await asyncio.sleep(0.2)  # simulated time passing: the drip rate
    except OSError:
        pass
    finally:
        writer.close()


async def test_a_peer_dripping_bytes_is_silent() -> None:
    """Guards issue 9 "liveness counts bytes, not frames": a controller dripping one byte every 0.2 s (a
    heartbeat frame, 14 bytes, takes 2.8 s) kept the v1 link up for 12 s with zero frames. Now the session
    ends as silent once no whole frame came for peer_timeout_s (0.6 s), and the error is typed."""
    stop = asyncio.Event()
    servers = [await asyncio.start_server(lambda r, w, c=c: _dripping_controller(r, w, c, stop), "127.0.0.1", 0)
               for c in (Channel.COMMAND, Channel.STREAM)]
    ports = [s.sockets[0].getsockname()[1] for s in servers]
    cfg = LinkConfig(host="127.0.0.1", command_port=ports[0], stream_port=ports[1], **FAST)  # type: ignore[arg-type]
    try:
        async with ControllerLink(cfg) as link:
            await link.connected(3.0)
            evs = []
            async with asyncio.timeout(3.0):  # bound: 0.6 s of frame silence, not 12 s
                while not isinstance(ev := await link.next_event(3.0), LinkDown):
                    evs.append(ev)
            assert isinstance(evs[0], LinkUp) and evs[0].state is not None and not evs[0].state.executing
            assert "no whole frame" in ev.reason and not ev.fatal
    finally:
        stop.set()
        for s in servers:
            s.close()


async def test_link_errors_carry_their_data() -> None:
    """Issue 13: the daemon decides on an error's type and fields, not its text."""
    cfg = LinkConfig(host="127.0.0.1", command_port=1, stream_port=2, **FAST)  # type: ignore[arg-type]
    async with ControllerLink(cfg) as link:
        with pytest.raises(ConnectError) as ei:
            await link.connected(0.3)
        assert ei.value.endpoint == "127.0.0.1:1" and not ei.value.fatal
        with pytest.raises(LinkDownError):
            await link.set_light(Colour.RED)
    sim = SimController(Config(), ports=(0, 0), faults=Faults(hello_version=1))
    async with sim, ControllerLink(sim.link_config(**FAST)) as link:
        with pytest.raises(IncompatibleControllerError) as fe:
            await link.connected(3.0)
        assert fe.value.fatal and isinstance(fe.value, LinkError)
    sim = SimController(Config(), ports=(0, 0))
    async with sim, ControllerLink(sim.link_config(**FAST)) as link:
        await link.connected(3.0)
        with pytest.raises(CommandRefusedError) as re_:
            await link.execute()  # nothing uploaded
        assert (re_.value.command, re_.value.status, re_.value.code) == (
            "EXECUTE", AckStatus.REFUSED.name, ErrorCode.NO_PROGRAM.name)
    assert issubclass(PeerSilentError, LinkError)
