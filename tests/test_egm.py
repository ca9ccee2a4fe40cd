"""EGM position feedback (link.stream = "egm"): the pure decode, and the stream over real UDP on 127.0.0.1.

The datagrams in ABB_* were serialised by abb-robot-client 0.4.0's generated ``egm_pb2`` (compiled from ABB's
full egm.proto), so our own descriptor of the subset is checked against another implementation of the file.
"""

from __future__ import annotations

import asyncio
import math
import re
import socket
import struct
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from smartweldd.adapters.link import ControllerLink, LinkDown
from smartweldd.adapters.mcap_log import read_demo
from smartweldd.api.models import Status
from smartweldd.commands.demo_cycle import sim_cell
from smartweldd.config import Config, load_config, parse_config
from smartweldd.errors import ConfigError, ConnectError, EgmDecodeError
from smartweldd.protocol.constants import Button
from smartweldd.protocol.egm import EgmFeedback, SeqTracker, decode_robot, encode_robot
from smartweldd.protocol.messages import ButtonEdge, Joints
from smartweldd.sim.controller import SimController
from smartweldd.sim.egm import free_udp_port

REPO = Path(__file__).resolve().parents[1]

#: seqno 2**32 - 1, tm 123456, joints, cartesian pos + orient + euler, time, planned joints, motors on,
#: mciState, RAPID running, testSignals, utilizationRate, moveIndex: everything a full EgmRobot may hold
ABB_FULL = bytes.fromhex(
    "0a0c08ffffffff0f10c0c407180212a6010a360900000000000025400900000000004034c0090000000000003e40090000000000"
    "0044c00900000000001049400900000000007066c012600a1b0900000000000879401100000000008028c019000000000010834012"
    "2409000000000000e03f11000000000000e03f19000000000000e0bf21000000000000e03f1a1b09000000000000f03f1100000000"
    "00000040190000000000000840220a0880e2cfaa061090a10f1a380a3609000000000000f03f090000000000000040090000000000"
    "000840090000000000001040090000000000001440090000000000001840220208012a0208033a12099a9999999999b93f099a9999"
    "999999c93f420208025100000000000029405803")
#: seqno 8, tm 32, the home joints only, motors off, RAPID stopped
ABB_MINIMAL = bytes.fromhex(
    "0a0608081020180212380a36090000000000000000090000000000000000090000000000003e400900000000000000000900000000"
    "00004e400900000000008066c02202080242020801")
#: an EgmSensor (what a sensor sends to the robot: mtype CORRECTION), not position feedback
ABB_SENSOR = bytes.fromhex(
    "0a0608011002180312380a3609000000000000f03f090000000000000040090000000000000840090000000000001040090000000000"
    "001440090000000000001840")


# --------------------------------------------------------------------------------------------- pure decode
def test_decodes_what_abb_robot_clients_egm_pb2_wrote() -> None:
    fb = decode_robot(ABB_FULL)
    assert fb.seqno == 2**32 - 1 and fb.tm_ms == 123456
    assert fb.joints_deg == (10.5, -20.25, 30.0, -40.0, 50.125, -179.5)
    assert fb.tcp_pos_mm == (400.5, -12.25, 610.0) and fb.tcp_quat_wxyz == (0.5, 0.5, -0.5, 0.5)
    assert fb.clock_s == pytest.approx(1_700_000_000.25)
    assert fb.motors_on is True and fb.rapid_running is True
    fb = decode_robot(ABB_MINIMAL)
    assert (fb.seqno, fb.tm_ms, fb.joints_deg) == (8, 32, (0.0, 0.0, 30.0, 0.0, 60.0, -180.0))
    assert fb.tcp_pos_mm is None and fb.clock_s is None
    assert fb.motors_on is False and fb.rapid_running is False


def test_our_encoding_is_byte_for_byte_abbs() -> None:
    # protobuf writes fields in number order, so the same content gives the same bytes as ABB's egm_pb2
    fb = EgmFeedback(8, 32, (0.0, 0.0, 30.0, 0.0, 60.0, -180.0), motors_on=False, rapid_running=False)
    assert encode_robot(fb) == ABB_MINIMAL


def test_round_trip() -> None:
    fb = EgmFeedback(41, 2**32 - 4, (1.0, -2.0, 3.5, -4.0, 5.0, 270.0), (1.0, 2.0, 3.0), (1.0, 0.0, 0.0, 0.0),
                     clock_s=12.5, motors_on=True, rapid_running=True)
    assert decode_robot(encode_robot(fb)) == fb


@pytest.mark.parametrize(("data", "why"), [
    (ABB_SENSOR, "mtype 3 is not MSGTYPE_DATA"),
    (b"", "without header"),
    (b"\xff\xff\xff", "not an EgmRobot"),
    (encode_robot(EgmFeedback(1, 2, (1.0,) * 7)), "7 values, the GoFa has 6"),
    (encode_robot(EgmFeedback(1, 2, (1.0, 2.0, math.nan, 4.0, 5.0, 6.0))), "feedBack.joints[2] is nan"),
    (bytes(2000), "2000 bytes is over 1400"),
    (ABB_MINIMAL[:-3], "not an EgmRobot"),  # cut inside the last field
], ids=["sensor", "empty", "junk", "seven_joints", "nan", "oversize", "truncated"])
def test_unusable_datagrams_are_refused_saying_why(data: bytes, why: str) -> None:
    with pytest.raises(EgmDecodeError, match=re.escape(why)):
        decode_robot(data)


@settings(max_examples=400, deadline=None)
@given(st.binary(max_size=300) | st.builds(lambda b, i: ABB_FULL[:i] + b + ABB_FULL[i:],
                                             st.binary(max_size=8), st.integers(0, len(ABB_FULL))))
def test_garbage_decodes_or_raises_egm_decode_error_only(data: bytes) -> None:
    try:
        fb = decode_robot(data)
    except EgmDecodeError:
        return
    assert len(fb.joints_deg) == 6 and all(math.isfinite(v) for v in fb.joints_deg)


def test_seqno_classification_wraps_and_catches_loss_duplicates_and_reordering() -> None:
    t = SeqTracker()
    seq = [2**32 - 2, 2**32 - 1, 0, 0, 3, 1, 4, 10_000, 0, 1]
    kinds = [(v.kind, v.lost) for v in map(t.classify, seq)]
    assert kinds == [("fresh", 0), ("fresh", 0), ("fresh", 0), ("duplicate", 0), ("fresh", 2), ("late", 0),
                     ("fresh", 0), ("restart", 0), ("restart", 0), ("fresh", 0)]


def test_config_refuses_crossed_egm_keys() -> None:
    cases = [({"link": {"egm_period_ms": 6}}, ["link.egm_period_ms"]),
             ({"link": {"egm_bind": "cell-pc"}}, ["link.egm_bind"]),
             ({"link": {"stream": "egm", "host": "127.0.0.1", "egm_bind": "192.168.125.5"}},
              ["link.host", "link.egm_bind"]),
             ({"link": {"stream": "egm", "egm_port": 7447}, "zenoh": {"listen": ["udp/127.0.0.1:7447"],
                                                                        "allow_insecure": True}},
              ["link.egm_port", "zenoh.listen[0]"]),
             ({"link": {"stream": "egm", "peer_timeout_s": 0.006, "heartbeat_s": 0.003}},
              ["link.peer_timeout_s", "link.egm_period_ms"]),
             ({"link": {"stream": "udp"}}, ["link.stream"])]
    for data, keys in cases:
        with pytest.raises(ConfigError) as ei:
            parse_config(data, source="cell.toml", environ={})
        assert ei.value.exit_code == 2
        for k in keys:
            assert k in str(ei.value), (data, str(ei.value))
    # the same keys, sane: a socket stream ignores the EGM pair check; egm on loopback binds loopback or any
    parse_config({"link": {"stream": "egm", "host": "127.0.0.1", "egm_bind": "0.0.0.0"}}, environ={})


# ------------------------------------------------------------------------------------------- over real UDP
def _egm_cfg(speed: float = 1.0, **link: object) -> Config:
    cfg = load_config(REPO / "config" / "sim.toml", environ={})
    return cfg.model_copy(update={
        "link": cfg.link.model_copy(update={"stream": "egm", "egm_port": free_udp_port(), "egm_bind": "127.0.0.1",
                                            **link}),
        "sim": cfg.sim.model_copy(update={"speed_factor": speed}),
    })


async def _samples(link: ControllerLink, n: int) -> list[Joints]:
    out: list[Joints] = []
    async with asyncio.timeout(20.0):
        while len(out) < n:
            ev = await link.next_event(5.0)
            if isinstance(ev, Joints):
                out.append(ev)
    return out


async def test_link_samples_come_every_4_ms_of_the_controller_clock_without_a_stream_command() -> None:
    """[E1] EgmRobot datagrams every 4 ms of the controller clock, seqno +1, with the pose; no JOINTS on TCP."""
    async with SimController(_egm_cfg(), None, ports=(0, 0)) as sim, ControllerLink(sim.link_config()) as link:
        await link.connected()
        await link.start_stream()  # sends no STREAM: the EGM position stream runs from the program's start
        got = await _samples(link, 250)
    d = np.diff([j.t_ms for j in got])
    assert np.all(d == 4), d[d != 4]
    assert [j.sample for j in got] == list(range(got[0].sample, got[0].sample + len(got)))
    assert link.egm_stats.lost == link.egm_stats.garbage == 0
    assert got[-1].tcp_pos_mm is not None  # the pose comes along, as CRobT with the socket stream
    assert sim.log.samples_sent == 0  # no JOINTS frame went over TCP


async def test_egm_silence_is_a_link_fault_within_the_peer_timeout() -> None:
    """[E4] EGM stops while TCP runs: the link faults within peer_timeout_s, and is up again with datagrams."""
    async with SimController(_egm_cfg(peer_timeout_s=1.0), None, ports=(0, 0)) as sim, \
            ControllerLink(sim.link_config()) as link:
        await link.connected()
        await _samples(link, 10)
        assert sim.egm is not None
        loop = asyncio.get_running_loop()
        sim.egm.silence()
        t_cut = loop.time()
        async with asyncio.timeout(5.0):
            while not isinstance(ev := await link.next_event(5.0), LinkDown):
                pass
        took = loop.time() - t_cut
        assert "no EGM datagram" in ev.reason and "1.0 s" in ev.reason
        # the bound of the socket stream's liveness: the timeout, plus a loaded machine's late timer
        assert 0.9 <= took <= 1.0 + 0.5, took
        # the TCP channels were fine: the link reconnects at once, and with EGM speaking again it stays up
        sim.egm.resume()
        await link.connected(timeout_s=5.0)
        assert len(await _samples(link, 10)) == 10


async def test_the_stream_runs_without_a_daemon() -> None:
    """[E2] No TCP session at all: the controller's datagrams go to the UdpUc address regardless."""
    cfg = _egm_cfg()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as rx:
        rx.bind(("127.0.0.1", cfg.link.egm_port))
        rx.setblocking(False)
        async with SimController(cfg, None, ports=(0, 0)) as sim:
            loop = asyncio.get_running_loop()
            got = [decode_robot(await asyncio.wait_for(loop.sock_recv(rx, 2048), 2.0)) for _ in range(20)]
            assert sim.log.connections == 0
    assert [f.seqno for f in got] == list(range(got[0].seqno, got[0].seqno + 20))
    assert np.all(np.diff([f.tm_ms for f in got]) == 4)
    assert all(f.motors_on and f.rapid_running for f in got)


async def test_a_stopped_program_stops_the_stream_and_a_restart_resumes_it() -> None:
    """[E3] A protective stop: the STOP event routine ends the stream, the daemon faults the link within
    peer_timeout_s; the restarted program streams again from seqno 0, which the daemon follows."""
    async with SimController(_egm_cfg(peer_timeout_s=1.0), None, ports=(0, 0)) as sim, \
            ControllerLink(sim.link_config()) as link:
        await link.connected()
        await _samples(link, 300)  # past the restart window, so seqno 0 is a restart, not a reordering
        loop = asyncio.get_running_loop()
        assert sim.egm is not None
        sim.protective_stop()
        t_stop, sent = loop.time(), sim.egm.sent
        async with asyncio.timeout(5.0):
            while not isinstance(ev := await link.next_event(5.0), LinkDown):
                pass
        # the stopped motion task also leaves the command channel silent: whichever the daemon notices first
        assert "no EGM datagram" in ev.reason or "command channel" in ev.reason, ev.reason
        assert loop.time() - t_stop <= 1.5
        assert sim.egm.sent == sent  # not one datagram since the stop
        sim.restart_program()
        await link.connected(timeout_s=5.0)
        again = await _samples(link, 10)
    assert again[0].sample < 50  # counted from 0 again
    assert [j.sample for j in again] == list(range(again[0].sample, again[0].sample + 10))


async def test_garbage_datagrams_are_counted_and_ignored() -> None:
    cfg = _egm_cfg()
    async with SimController(cfg, None, ports=(0, 0)) as sim, ControllerLink(sim.link_config()) as link:
        await link.connected()
        await _samples(link, 5)
        assert sim.egm is not None
        junk = [b"\x00" * 50, ABB_SENSOR, b"\x0a\xff", struct.pack("<6d", *range(6)), bytes(1500)]
        for j in junk:
            sim.egm.send_raw(j)  # from the controller's own address
        # a replay of an old datagram: fresh seqno check drops it as late; a duplicate of the newest too
        old = encode_robot(EgmFeedback(0, 0, (0.0,) * 6))
        sim.egm.send_raw(old)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:  # from 127.0.0.1 = link.host: judged
            s.sendto(b"\x01\x02", ("127.0.0.1", cfg.link.egm_port))
        after = await _samples(link, 100)
        assert link.is_connected
    st = link.egm_stats
    assert st.garbage >= len(junk) + 1  # the test socket's datagram comes from 127.0.0.1 too: garbage
    assert st.late >= 1
    assert st.last_garbage is not None and st.foreign == 0
    assert np.all(np.diff([j.t_ms for j in after]) > 0)


async def test_foreign_sender_is_ignored() -> None:
    # datagrams from an address that is not link.host never become samples nor keep the link alive
    cfg = _egm_cfg(peer_timeout_s=1.0)
    async with SimController(cfg, None, ports=(0, 0)) as sim:
        lc = sim.link_config(host="127.0.0.1")
        async with ControllerLink(lc) as link:
            await link.connected()
            await _samples(link, 5)
            assert sim.egm is not None
            sim.egm.silence()
            good = encode_robot(EgmFeedback(10**6, 10**6, (1.0,) * 6))
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                s.bind(("127.0.0.2", 0))  # on loopback, but another address than the controller's
                async with asyncio.timeout(5.0):
                    while link.is_connected:
                        s.sendto(good, ("127.0.0.1", cfg.link.egm_port))
                        await asyncio.sleep(0.02)  # time passes: a foreign sender at 50 Hz
    assert link.egm_stats.foreign > 10
    assert link.last_down_reason is not None and "no EGM datagram" in link.last_down_reason


async def test_a_recording_through_egm_is_sampled_every_4_ms_in_the_mcap(tmp_path: Path) -> None:
    """The daemon over real TCP + UDP at 250 Hz: the MCAP read back holds the 4 ms spacing of the stream."""
    cfg = _egm_cfg(speed=1.0)
    cfg = cfg.model_copy(update={
        "sim": cfg.sim.model_copy(update={"family": "open", "seed": 1, "speed_factor": 1.0}),
        "daemon": cfg.daemon.model_copy(update={"data_dir": str(tmp_path), "pattern_file": None,
                                                "write_plots": False, "auto_confirm": False}),
    })
    async with sim_cell(cfg, data_dir=str(tmp_path)) as (_sim, daemon):
        demos = await daemon.recorder.wait_written(1, timeout_s=50.0)
        assert daemon.status().state != "fault", daemon.status().last_error
        assert daemon.link is not None
        stats = daemon.link.egm_stats
    log = await asyncio.to_thread(read_demo, demos[0])
    d_ms = np.round(np.diff(log.t_s) * 1000).astype(int)
    assert len(log.t_s) > 1500  # about 10 s of demonstration at 250 Hz
    assert np.median(d_ms) == 4
    # every interval is one EGM period, or a multiple when UDP lost datagrams, which the link counted
    assert np.all(d_ms % 4 == 0) and np.all(d_ms > 0)
    assert int(np.sum(d_ms // 4 - 1)) <= stats.lost
    assert isinstance(daemon.status(), Status)


def test_the_descriptor_numbers_are_protobufs_own() -> None:
    # protocol/egm.py spells FieldDescriptorProto's label and type numbers out, so that importing it (every
    # daemon does) needs no protobuf until EGM is used
    from google.protobuf import descriptor_pb2

    from smartweldd.protocol import egm

    f = descriptor_pb2.FieldDescriptorProto
    assert (egm._OPT, egm._REQ, egm._REP) == (f.LABEL_OPTIONAL, f.LABEL_REQUIRED, f.LABEL_REPEATED)
    assert (egm._DOUBLE, egm._UINT64, egm._UINT32, egm._MSG, egm._ENUM) == (
        f.TYPE_DOUBLE, f.TYPE_UINT64, f.TYPE_UINT32, f.TYPE_MESSAGE, f.TYPE_ENUM)


async def test_a_port_in_use_is_a_failed_connect_naming_the_keys() -> None:
    # bound before the link is reported up: the cell never sees a session that drops at once
    cfg = _egm_cfg()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as squatter:
        squatter.bind(("127.0.0.1", cfg.link.egm_port))
        async with SimController(cfg, None, ports=(0, 0)) as sim, ControllerLink(sim.link_config()) as link:
            with pytest.raises(ConnectError):
                await link.connected(timeout_s=1.5)
            assert link.stats.sessions == 0
    reason = link.last_down_reason or ""
    assert "cannot bind the EGM UDP port" in reason and "link.egm_port" in reason, reason


def test_the_transport_section_survives_a_bench_rewrite() -> None:
    from smartweldd.bench.transport import SECTION, carry_section, put_section

    doc = "# Accuracy\n\n## Per rate\n\n| r |\n\n## Per family\n\nx\n"
    sec = f"{SECTION}\n\nfigures 1\n"
    once = put_section(doc, sec)
    assert once.index("## Per rate") < once.index(SECTION) < once.index("## Per family")
    assert put_section(once, f"{SECTION}\n\nfigures 2\n").count(SECTION) == 1
    fresh = "# Accuracy\n\n## Per rate\n\n| r2 |\n\n## Per family\n\ny\n"
    kept = carry_section(once, fresh)
    assert "figures 1" in kept and "| r2 |" in kept and "| r |" not in kept


async def test_samples_sent_before_a_button_come_before_it_after_a_stalled_loop() -> None:
    """The loop reads UDP a datagram per turn but TCP a buffer at a time: after a stall, the samples sent
    before a press must still come before it (bench.transport once started a demonstration 1.3 s early)."""
    async with SimController(_egm_cfg(peer_timeout_s=5.0, heartbeat_s=0.5), None, ports=(0, 0)) as sim, \
            ControllerLink(sim.link_config()) as link:
        await link.connected()
        await _samples(link, 5)
        assert sim.egm is not None
        sim.egm.silence()
        await asyncio.sleep(0.05)  # simulated time passing: the silenced sim's last datagrams are through
        while not link._events.empty():
            link._events.get_nowait()
        first = sim.egm.seqno + 10
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
            # the loop is blocked from here to the await below: 200 samples, then a press, as a controller
            # sends them while the daemon's loop is stalled
            for i in range(200):
                tx.sendto(encode_robot(EgmFeedback(first + i, i * 4, (float(i),) * 6)),
                          ("127.0.0.1", sim.cfg.link.egm_port))
            sim._button(Button.DOWN, True)
            await asyncio.sleep(0)  # one loop turn: the blocked loop runs again
            order: list[str] = []
            async with asyncio.timeout(5.0):
                while "button" not in order:
                    ev = await link.next_event(5.0)
                    if isinstance(ev, Joints):
                        order.append("sample")
                    elif isinstance(ev, ButtonEdge):
                        order.append("button")
    assert order.count("sample") == 200, order.count("sample")
