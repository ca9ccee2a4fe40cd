"""The link client against the simulated controller over real TCP on 127.0.0.1.

Handshake, the 100 Hz stream (one 60 s test, marked slow), reconnects after a drop, a stall and garbage, the
scripted operator's buttons (with duplicated and reordered edges), refusals, and abort during execution.
"""

from __future__ import annotations

import asyncio
import statistics
import time
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

import numpy as np
import pytest

from smartweldd.adapters.link import ControllerLink, LinkDown, LinkEvent, LinkUp
from smartweldd.config import Config, LinkConfig
from smartweldd.errors import IncompatibleControllerError, LinkError
from smartweldd.kinematics import fk_pose
from smartweldd.movelist import Move, MoveList, RobTarget
from smartweldd.pipeline.recording import Recording
from smartweldd.protocol.constants import MAX_MOVES, Button, Colour, ExecStatus, ProgressPhase
from smartweldd.protocol.messages import ButtonEdge, ControllerState, Joints, Progress
from smartweldd.sim.controller import SimController
from smartweldd.sim.faults import Faults
from smartweldd.sim.scenario import Scenario

FAST_LINK = {"heartbeat_s": 0.1, "peer_timeout_s": 0.6, "connect_timeout_s": 1.0, "backoff_initial_s": 0.05,
             "backoff_max_s": 0.2, "command_timeout_s": 2.0}


@asynccontextmanager
async def cell(faults: Faults | None = None, scenario: Scenario | None = None, speed_factor: float = 1.0,
               **link: object) -> AsyncIterator[tuple[SimController, ControllerLink]]:
    sim = SimController(Config(), scenario, faults=faults, ports=(0, 0), speed_factor=speed_factor)
    async with sim, ControllerLink(sim.link_config(**{**FAST_LINK, **link})) as lk:
        yield sim, lk


async def wait_for(link: ControllerLink, kind: type, timeout_s: float = 3.0,
                   seen: list[LinkEvent] | None = None) -> LinkEvent:
    """The next event of ``kind`` (others are collected into ``seen``)."""
    async with asyncio.timeout(timeout_s):
        while True:
            ev = await link.next_event(timeout_s)
            if seen is not None:
                seen.append(ev)
            if isinstance(ev, kind):
                return ev


async def test_handshake() -> None:
    async with cell() as (sim, link):
        await link.connected(3.0)
        up = await wait_for(link, LinkUp)
        assert isinstance(up, LinkUp) and up.session == 1
        assert up.command_hello.capacity == MAX_MOVES
        assert up.stream_hello.timeout_ms == 600  # the controller echoes the daemon's liveness timing
        state = await wait_for(link, ControllerState)
        assert isinstance(state, ControllerState) and state.motors_on and not state.executing
        assert sim.connected.is_set()


async def test_version_mismatch_is_fatal_and_clear() -> None:
    async with cell(Faults(hello_version=1)) as (_sim, link):
        with pytest.raises(IncompatibleControllerError, match="v1, this side speaks v3"):
            await link.connected(3.0)
        down = await wait_for(link, LinkDown)
        assert isinstance(down, LinkDown) and down.fatal
        with pytest.raises(LinkError, match="link is down"):
            await link.set_light(Colour.RED)


async def test_connect_to_nothing_times_out_with_the_endpoint() -> None:
    cfg = LinkConfig(host="127.0.0.1", command_port=1, stream_port=2, **FAST_LINK)  # type: ignore[arg-type]
    async with ControllerLink(cfg) as link:
        with pytest.raises(LinkError, match=r"127\.0\.0\.1:1/2 not connected within 0\.5 s"):
            await link.connected(0.5)


async def test_stream_100hz_no_loss_no_reorder() -> None:
    """The default socket stream: 100 Hz, as a 10 ms timed RAPID loop keeps (issue 9; v1 streamed 250 Hz).

    1000 samples: no loss, duplicate or reorder, and the wire clock steps at least one period per sample. How
    evenly they arrive in wall time is the scheduler's business on a shared machine, so it is printed, not
    asserted (``python -m smartweldd.bench.looplag`` measures it)."""
    n_want = 1000
    async with cell() as (_sim, link):
        await link.connected(3.0)
        await link.start_stream()
        arrivals: list[float] = []
        t_ms: list[int] = []
        counters: list[int] = []
        async with asyncio.timeout(60):  # 10 s of stream; the bound only ends a hung test
            while len(counters) < n_want:
                ev = await link.next_event(1.0)
                if isinstance(ev, Joints):
                    arrivals.append(time.monotonic())
                    t_ms.append(ev.t_ms)
                    counters.append(ev.sample)
                assert not isinstance(ev, LinkDown), ev
        await link.stop_stream()
    n = len(counters)
    gaps_ms = np.diff(arrivals) * 1000.0
    dts = np.diff(t_ms)
    print(f"\nstream: {n} samples in {arrivals[-1] - arrivals[0]:.2f} s; arrival interval median "
          f"{statistics.median(gaps_ms):.2f} ms, p99 {np.percentile(gaps_ms, 99):.2f} ms, "
          f"max {gaps_ms.max():.2f} ms; t_ms step min {dts.min()} max {dts.max()}; "
          f"lost {link.stats.lost}, reordered {link.stats.reordered}, dropped {link.stats.dropped}")
    assert counters == list(range(counters[0], counters[0] + n))  # no sample lost, duplicated or reordered
    assert link.stats.lost == 0 and link.stats.reordered == 0 and link.stats.dropped == 0
    assert dts.min() >= 10  # the wire clock steps one stream period per sample


async def test_reconnect_after_the_sim_drops_the_link() -> None:
    async with cell(Faults(drop_after_samples=100)) as (sim, link):
        await link.connected(3.0)
        await link.start_stream()
        seen: list[LinkEvent] = []
        down = await wait_for(link, LinkDown, 3.0, seen)
        assert isinstance(down, LinkDown) and not down.fatal
        assert "closed the" in down.reason or "reset" in down.reason, down.reason
        assert sum(isinstance(e, Joints) for e in seen) >= 90
        up = await wait_for(link, LinkUp, 3.0)
        assert isinstance(up, LinkUp) and up.session == 2
        # the link restarts the stream by itself, and the counter starts again from 0
        j = await wait_for(link, Joints, 3.0)
        assert isinstance(j, Joints) and j.sample < 10
        assert sim.log.connections == 4 and link.stats.sessions == 2


async def test_reconnect_after_drop_at_a_chosen_moment_and_commands_fail_fast_meanwhile() -> None:
    async with cell() as (sim, link):
        await link.connected(3.0)
        sim.drop_connections()
        await link.disconnected(2.0)
        with pytest.raises(LinkError, match="link is down"):
            await link.set_light(Colour.GREEN)
        await link.connected(3.0)
        await link.set_light(Colour.GREEN)
        assert sim.light == (int(Colour.GREEN), False)


async def test_a_stalled_controller_counts_as_lost() -> None:
    async with cell() as (sim, link):
        await link.connected(3.0)
        await link.start_stream()
        await wait_for(link, Joints)
        t0 = time.monotonic()
        sim.stall(1.5)
        down = await wait_for(link, LinkDown, 3.0)
        assert isinstance(down, LinkDown) and "silent for 0.6 s" in down.reason
        assert 0.5 < time.monotonic() - t0 < 1.5
        await wait_for(link, LinkUp, 5.0)  # once the stall is over, the link is back


async def test_garbage_ends_the_session_with_a_protocol_error_and_the_link_recovers() -> None:
    async with cell() as (sim, link):
        await link.connected(3.0)
        await wait_for(link, LinkUp)
        sim.send_garbage(200)
        down = await wait_for(link, LinkDown, 3.0)
        assert isinstance(down, LinkDown) and "bad magic" in down.reason
        await wait_for(link, LinkUp, 3.0)


async def test_the_sim_drops_a_silent_daemon() -> None:
    """Liveness the other way: a daemon that says HELLO and then nothing is dropped after its timeout_ms."""
    from smartweldd.protocol.codec import Connection
    from smartweldd.protocol.constants import Channel, Role
    from smartweldd.protocol.messages import ConnectionClosed, Hello

    async with SimController(Config(), ports=(0, 0)) as sim:
        reader, writer = await asyncio.open_connection("127.0.0.1", sim.ports[1])
        conn = Connection(Role.DAEMON, Channel.STREAM)
        writer.write(conn.send(Hello(Role.DAEMON, Channel.STREAM, 0, 100, 300)))
        t0 = time.monotonic()
        events: list[object] = []
        async with asyncio.timeout(3.0):
            while not any(isinstance(e, ConnectionClosed) for e in events):
                conn.receive_data(await reader.read(4096))
                while (ev := conn.next_event()) is not None:
                    events.append(ev)
        writer.close()
    assert 0.25 < time.monotonic() - t0 < 1.5
    assert isinstance(events[0], Hello) and events[0].timeout_ms == 300


async def test_a_slow_consumer_loses_joint_samples_but_no_other_event() -> None:
    async with cell(event_queue_size=16) as (sim, link):
        await link.connected(3.0)
        await link.start_stream()
        # not consuming: 60 samples arrive (0.6 s at 100 Hz; counted on arrival, a loaded machine streams
        # fewer in a fixed time), 16 fit in the queue
        await sim.wait_until(lambda: link.stats.samples >= 60, 10.0)
        await link.set_light(Colour.BLUE)
        sim.drop_connections()
        await link.disconnected(2.0)
        seen: list[LinkEvent] = []
        await wait_for(link, LinkDown, 2.0, seen)  # everything queued before the link went down
    assert link.stats.dropped > 30
    assert sum(isinstance(e, Joints) for e in seen) <= 16
    assert isinstance(seen[0], LinkUp) and any(isinstance(e, LinkDown) for e in seen)


def _short_demo() -> Recording:
    t = np.arange(0.0, 1.0, 0.01)
    q = np.array([0.0, 10.0, 20.0, 0.0, 60.0, -180.0]) + np.outer(t, [5.0, 0, 0, 0, 0, 0])
    return Recording(t, q, "synthetic")


def _scenario() -> Scenario:
    return Scenario(_short_demo(), start_delay_s=0.1, approach_s=0.3, settle_s=0.1, after_s=0.1, press_s=0.05)


async def _buttons(link: ControllerLink, n: int) -> tuple[list[ButtonEdge], list[LinkEvent]]:
    seen: list[LinkEvent] = []
    edges: list[ButtonEdge] = []
    while len(edges) < n:
        ev = await wait_for(link, ButtonEdge, 5.0, seen)
        assert isinstance(ev, ButtonEdge)
        edges.append(ev)
    return edges, seen


async def test_scenario_presses_up_down_down_up_and_streams_the_demo() -> None:
    async with cell(scenario=_scenario()) as (sim, link):
        await link.connected(3.0)
        await link.start_stream()  # the scripted operator starts with the stream
        edges, seen = await _buttons(link, 8)
        assert [(e.button, e.pressed) for e in edges] == [
            (Button.UP, True), (Button.UP, False), (Button.DOWN, True), (Button.DOWN, False),
            (Button.DOWN, True), (Button.DOWN, False), (Button.UP, True), (Button.UP, False)]
        assert [e.edge_no for e in edges] == list(range(8))
        lt = [e.lead_through for e in seen if isinstance(e, ControllerState)]
        # the controller only reports the presses: lead-through has one owner, the daemon (issue 9: v1
        # toggled it here too, while the daemon sent LEADTHROUGH on the same press)
        assert True not in lt and not sim.lead_through
        # between the Down presses, the stream follows the demonstration
        i0 = next(i for i, e in enumerate(seen) if e is edges[2])
        i1 = next(i for i, e in enumerate(seen) if e is edges[4])
        j = [e for e in seen[i0:i1] if isinstance(e, Joints)]
        assert len(j) >= 80  # 1 s of demo at 100 Hz
        rec = _short_demo()
        assert abs(j[len(j) // 2].joints_deg[0] - 2.5) < 0.3  # J1 ramps 0 -> 5 deg over the demo
        assert np.allclose(sim.q_deg, rec.q_deg[-1], atol=1e-6)
        # CRobT matches the joints
        p, _ = fk_pose(np.asarray(j[-1].joints_deg))
        assert j[-1].tcp_pos_mm is not None and np.allclose(j[-1].tcp_pos_mm, p[0], atol=0.01)
        await asyncio.wait_for(sim.scenario_done.wait(), 2.0)


@pytest.mark.parametrize(("faults", "expect"), [
    (Faults(duplicate_buttons=True), [(0, True), (0, True), (1, False), (1, False)]),
    (Faults(reorder_buttons=True), [(1, False), (0, True), (3, False), (2, True)]),
])
async def test_duplicated_and_reordered_button_edges(faults: Faults, expect: list[tuple[int, bool]]) -> None:
    async with cell(faults, scenario=_scenario()) as (_sim, link):
        await link.connected(3.0)
        await link.start_stream()
        edges, _ = await _buttons(link, 4)
        assert [(e.edge_no, e.pressed) for e in edges] == expect


def _line_list(length_mm: float = 150.0, speed: float = 20.0) -> MoveList:
    home = (0.0, 0.0, 30.0, 0.0, 60.0, -180.0)
    p, q = fk_pose(np.asarray(home))
    a = RobTarget(tuple(p[0]), tuple(q[0]), (0, 0, -2, 0))
    b = RobTarget((p[0][0], p[0][1] + length_mm, p[0][2]), tuple(q[0]), (0, 0, -2, 0))
    return MoveList(speed, None, home, (Move("MoveL", "weld", 1, b), Move("MoveL", "weld", 1, a)))


async def test_abort_during_execution_stops_at_once() -> None:
    async with cell() as (sim, link):
        await link.connected(3.0)
        assert await link.upload(_line_list()) == 2
        await link.execute()
        seen: list[LinkEvent] = []
        started = await wait_for(link, Progress, 3.0, seen)
        assert isinstance(started, Progress) and started.phase == ProgressPhase.STARTED
        await asyncio.sleep(0.5)  # 0.5 s into a 7.5 s move
        t0 = time.monotonic()
        await link.abort()
        done = await link.wait_exec_done(2.0)
        latency = time.monotonic() - t0
        assert done.status == ExecStatus.ABORTED and done.n_done == 0
        assert latency < 0.1, latency
        q_stop = sim.q_deg.copy()
        tcp_y = sim.tcp_pose[0][1]
        assert 5.0 < tcp_y < 20.0  # it had moved ~10 mm at 20 mm/s, and no further
        await asyncio.sleep(0.2)  # simulated time passing: an arm still moving would have moved on
        assert np.array_equal(sim.q_deg, q_stop)  # the arm stays where it stopped
        # the command channel works again after the list ended
        await link.set_lead_through(True)
        assert sim.lead_through


async def test_command_channel_is_quiet_during_motion_without_losing_the_link() -> None:
    """RAPID's motion task sends no heartbeats inside a move; the link must not call that a loss."""
    async with cell(speed_factor=1.0) as (_sim, link):
        await link.connected(3.0)
        await link.upload(_line_list(length_mm=30.0, speed=30.0))  # 1 s + 1 s, longer than peer_timeout_s
        await link.execute()
        seen: list[LinkEvent] = []
        done = await link.wait_exec_done(10.0)
        while True:
            try:
                seen.append(await link.next_event(0.01))
            except LinkError:
                break
        assert done.status == ExecStatus.OK and done.n_done == 2
        assert not any(isinstance(e, LinkDown) for e in seen)
        s, d = ProgressPhase.STARTED, ProgressPhase.DONE
        phases = [(e.move_index, e.phase) for e in seen if isinstance(e, Progress)]
        assert phases == [(0, s), (0, d), (1, s), (1, d)]


async def test_link_lost_mid_list_stops_the_motion() -> None:
    """Guards issue 9 "a lost link does not stop the robot": in v1 the list ran on unsupervised after the
    link dropped (the old version of this test asserted so). Now the controller stops where it is, sends no
    EXEC_DONE (nobody to send it to), and the next session sees a controller that is not executing."""
    async with cell() as (sim, link):
        await link.connected(3.0)
        await link.upload(_line_list(length_mm=30.0, speed=30.0))  # 1 s + 1 s
        await link.execute()
        await wait_for(link, Progress)
        sim.drop_connections()
        with pytest.raises(LinkError, match="link lost"):
            await link.wait_exec_done(2.0)
        await wait_for(link, LinkUp, 3.0)
        st = await wait_for(link, ControllerState, 3.0)
        assert isinstance(st, ControllerState) and not st.executing and not sim.executing
        assert sim.log.link_stops == 1 and sim.log.exec_done == [] and sim.log.moves_done == []
        assert not sim.lead_through and sim.light == (int(Colour.RED), True)


async def test_a_command_sent_during_motion_is_answered_when_the_list_ends() -> None:
    """Like the RAPID motion task, the command channel reads the next command only after EXEC_DONE."""
    async with cell() as (sim, link):
        await link.connected(3.0)
        await link.upload(_line_list(length_mm=15.0, speed=30.0))  # 0.5 s + 0.5 s
        await link.execute()
        await wait_for(link, Progress)
        t0 = time.monotonic()
        await link.set_lead_through(True)
        assert not sim.executing and sim.lead_through
        assert 0.5 < time.monotonic() - t0 < 1.5
        assert sim.log.exec_done[-1].status == ExecStatus.OK


async def test_an_upload_beyond_the_controller_capacity_is_refused_before_sending() -> None:
    ml = _line_list()
    big = MoveList(ml.speed_mm_s, None, ml.home_joints_deg, ml.moves * (MAX_MOVES // 2 + 1))
    async with cell() as (sim, link):
        await link.connected(3.0)
        with pytest.raises(LinkError, match=f"{len(big.moves)} moves, the controller stores at most "
                                            f"{MAX_MOVES}"):
            await link.upload(big)
        assert await link.upload(ml) == 2  # the link is fine afterwards
        assert sim.log.protocol_errors == []


async def test_refusals_name_the_move_and_the_reason() -> None:
    async with cell(Faults(refuse_move=1)) as (_sim, link):
        await link.connected(3.0)
        with pytest.raises(LinkError, match=r"NO_PROGRAM"):
            await link.execute()
        with pytest.raises(LinkError, match=r"refused the upload at move 1: BAD_MOVE"):
            await link.upload(_line_list())
        with pytest.raises(LinkError, match="NO_PROGRAM"):  # the refused upload left nothing to run
            await link.execute()


async def test_home_sets_j6_to_the_requested_sign() -> None:
    async with cell(speed_factor=50.0) as (sim, link):
        await link.connected(3.0)
        done = await link.home(+1, timeout_s=10.0)
        assert done.status == ExecStatus.OK and done.j6_deg == 180.0
        assert np.allclose(sim.q_deg, (0.0, 0.0, 30.0, 0.0, 60.0, 180.0))
        done = await link.home(-1, timeout_s=10.0)
        assert done.j6_deg == -180.0


def test_sim_command_serves_and_stops(capsys: pytest.CaptureFixture[str]) -> None:
    from smartweldd.cli import main

    rc = main(["sim", "--command-port", "0", "--stream-port", "0", "--duration", "0.3", "--no-scenario"])
    out = capsys.readouterr().out
    assert rc == 0
    assert "listening on 127.0.0.1 command port" in out and "scenario off" in out and "stopped after 0" in out


def test_sim_command_reports_a_busy_port(capsys: pytest.CaptureFixture[str]) -> None:
    import socket

    from smartweldd.cli import main

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        rc = main(["sim", "--command-port", str(port), "--stream-port", "0", "--duration", "0.1",
                   "--no-scenario"])
    assert rc == 4
    assert f"cannot listen on 127.0.0.1 ports ({port}, 0)" in capsys.readouterr().err
