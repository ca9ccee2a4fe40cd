"""The "controller behaviour" table of docs/protocol.md, row by row, against the simulator over real TCP.

Each test is one row (its id is in the docstring, ``[Cn]``): the situation, and the frames the RAPID program
answers with (the file:line is in the table). The daemon side here is a bare codec client, so every frame the
controller sends can be checked exactly; tests/test_cable_pull.py runs the real daemon through a proxy.
Rows marked "v1" failed on the simulator before issue 9.
"""

from __future__ import annotations

import asyncio
import contextlib
import re
import struct
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path

import numpy as np
import pytest

from smartweldd.config import Config
from smartweldd.kinematics import fk_pose
from smartweldd.movelist import Move, MoveList, RobTarget
from smartweldd.protocol import behaviour
from smartweldd.protocol.codec import Connection, upload_messages
from smartweldd.protocol.constants import (
    MAX_MOVES,
    STREAM_PERIOD_MIN_MS,
    AbortReason,
    AckStatus,
    Button,
    Channel,
    Colour,
    ErrorCode,
    ExecStatus,
    MoveCode,
    MsgType,
    ProgressPhase,
    Role,
)
from smartweldd.protocol.messages import (
    Abort,
    Ack,
    ButtonEdge,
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
    Progress,
    StreamControl,
    UploadBegin,
    UploadEnd,
    UploadMove,
)
from smartweldd.sim.controller import SimController

HB_MS, TIMEOUT_MS = 100, 600


class Peer:
    """One daemon-side channel: the real codec over a real socket; collects every frame it receives."""

    def __init__(self, channel: Channel, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self.channel, self.reader, self.writer = channel, reader, writer
        self.conn = Connection(Role.DAEMON, channel)
        self.got: list[Message] = []
        self.closed = False

    @classmethod
    async def open(cls, port: int, channel: Channel, *, hello: bool = True) -> Peer:
        r, w = await asyncio.open_connection("127.0.0.1", port)
        p = cls(channel, r, w)
        p.send(Hello(Role.DAEMON, channel, 0, HB_MS, TIMEOUT_MS))
        if hello:
            await p.expect(Hello)
        return p

    def send(self, msg: Message) -> int:
        seq = self.conn.next_send_seq
        self.writer.write(self.conn.send(msg))
        return seq

    async def _pump(self) -> None:
        data = await self.reader.read(65536)
        if not data:
            self.closed = True
        self.conn.receive_data(data)
        while (ev := self.conn.next_event()) is not None:
            if isinstance(ev, Message):
                self.got.append(ev)

    async def expect(self, kind: type, timeout_s: float = 3.0, where=lambda m: True) -> Message:
        """The first unconsumed frame of ``kind`` matching ``where``; frames before it are consumed too."""
        async with asyncio.timeout(timeout_s):
            while True:
                for i, m in enumerate(self.got):
                    if isinstance(m, kind) and where(m):
                        del self.got[:i + 1]
                        return m
                if self.closed:
                    raise ConnectionError(f"closed before a {kind.__name__}")
                await self._pump()

    async def answers(self, n: int, timeout_s: float = 3.0) -> list[Message]:
        """The next ``n`` frames that are not HEARTBEAT/STATE/JOINTS (the answers)."""
        out: list[Message] = []
        async with asyncio.timeout(timeout_s):
            while len(out) < n:
                while self.got and len(out) < n:
                    m = self.got.pop(0)
                    if not isinstance(m, Heartbeat | ControllerState | Joints):
                        out.append(m)
                if len(out) < n:
                    await self._pump()
        return out

    async def beat_until_closed(self, timeout_s: float) -> bool:
        """Keep the channel alive while waiting for the controller to close it; True if it did."""
        try:
            async with asyncio.timeout(timeout_s):
                while not self.closed:
                    self.send(Heartbeat(0))
                    await asyncio.wait_for(self._pump(), HB_MS / 1000)
        except TimeoutError:
            return self.closed
        except (ConnectionError, OSError):
            return True
        return True

    def close(self) -> None:
        self.writer.transport.abort()


@asynccontextmanager
async def session(speed: float = 20.0, **kw: object) -> AsyncIterator[tuple[SimController, Peer, Peer]]:
    sim = SimController(Config(), ports=(0, 0), speed_factor=speed, **kw)  # type: ignore[arg-type]
    async with sim:
        cmd = await Peer.open(sim.ports[0], Channel.COMMAND)
        st = await Peer.open(sim.ports[1], Channel.STREAM)
        try:
            yield sim, cmd, st
        finally:
            cmd.close()
            st.close()


def _line(length_mm: float = 30.0, speed: float = 30.0) -> MoveList:
    home = (0.0, 0.0, 30.0, 0.0, 60.0, -180.0)
    p, q = fk_pose(np.asarray(home))
    a = RobTarget(tuple(p[0]), tuple(q[0]), (0, 0, -2, 0))
    b = RobTarget((p[0][0], p[0][1] + length_mm, p[0][2]), tuple(q[0]), (0, 0, -2, 0))
    return MoveList(speed, None, home, (Move("MoveL", "weld", 1, b), Move("MoveL", "weld", 1, a)))


async def _upload(cmd: Peer, ml: MoveList) -> Ack:
    for m in upload_messages(ml):
        cmd.send(m)
    ack = await cmd.expect(Ack)
    assert isinstance(ack, Ack)
    return ack


def _refused(frames: list[Message], code: ErrorCode, t: MsgType, seq: int) -> bool:
    return tuple(frames) == behaviour.refusal_frames(code, t, seq)


# --------------------------------------------------------------------------------------- command, idle
async def test_c1_execute_without_a_program_is_refused() -> None:
    """[C1] EXECUTE with no complete upload: ERROR(NO_PROGRAM) + ACK REFUSED."""
    async with session() as (_sim, cmd, _st):
        seq = cmd.send(Execute(0))
        assert _refused(await cmd.answers(2), ErrorCode.NO_PROGRAM, MsgType.EXECUTE, seq)


@pytest.mark.parametrize("command", [Execute(0), Home(-1)], ids=["execute", "home"])
async def test_c2_motion_refused_in_lead_through(command: Message) -> None:
    """[C2] v1: EXECUTE / HOME during lead-through executed in the sim; RAPID refuses with ERROR
    (LEADTHROUGH_ON) + ACK REFUSED, and the arm does not move."""
    async with session() as (sim, cmd, _st):
        assert (await _upload(cmd, _line())).status == AckStatus.OK
        cmd.send(LeadThrough(True))
        assert (await cmd.expect(Ack)).status == AckStatus.OK  # type: ignore[attr-defined]
        q0 = sim.q_deg.copy()
        seq = cmd.send(command)
        assert _refused(await cmd.answers(2), ErrorCode.LEADTHROUGH_ON, command.TYPE, seq)
        assert not sim.executing and np.array_equal(sim.q_deg, q0)


@pytest.mark.parametrize("command", [Execute(0), Home(1)], ids=["execute", "home"])
async def test_c3_motion_refused_with_the_motors_off(command: Message) -> None:
    """[C3] v1: the sim had no motors. Motors off: ERROR(MOTORS_OFF) + ACK REFUSED; STATE says motors 0."""
    async with session() as (sim, cmd, st):
        assert (await _upload(cmd, _line())).status == AckStatus.OK
        sim.set_motors(False)
        await st.expect(ControllerState, where=lambda s: not s.motors_on)
        seq = cmd.send(command)
        assert _refused(await cmd.answers(2), ErrorCode.MOTORS_OFF, command.TYPE, seq)
        assert not sim.executing


async def test_c4_lead_through_makes_the_torch_active_and_has_one_owner() -> None:
    """[C4] v1: the active tool at SetLeadThrough \\On was tool0, and an Up press toggled lead-through in
    the controller too. LEADTHROUGH(on): the torch is active first, ACK OK, STATE lead_through 1. An ASI
    press is only reported (BUTTON): it changes nothing on the controller."""
    async with session() as (sim, cmd, st):
        assert sim.active_tool == "tool0"
        cmd.send(LeadThrough(True))
        assert (await cmd.expect(Ack)).status == AckStatus.OK  # type: ignore[attr-defined]
        assert sim.active_tool == "torch" and sim.lead_through
        await st.expect(ControllerState, where=lambda s: s.lead_through)
        sim._button(Button.UP, True)  # the operator presses the arm's Up button
        edge = await st.expect(ButtonEdge)
        assert isinstance(edge, ButtonEdge) and edge.button == Button.UP and edge.pressed
        assert sim.lead_through  # still on: only the daemon switches it


async def test_c5_a_good_upload_is_stored() -> None:
    """[C5] UPLOAD_BEGIN, MOVE x n, UPLOAD_END (CRC over the list): ACK(UPLOAD_END, OK, n)."""
    async with session() as (_sim, cmd, st):
        ack = await _upload(cmd, _line())
        assert (ack.acked_type, ack.status, ack.value) == (MsgType.UPLOAD_END, AckStatus.OK, 2)
        await st.expect(ControllerState, where=lambda s: s.moves_loaded == 2)


async def test_c6_a_bad_checksum_is_answered_and_the_session_goes_on() -> None:
    """[C6] v1: the sim closed the connection on a bad upload. RAPID answers ERROR(UPLOAD) + ACK
    BAD_UPLOAD, stores nothing, and keeps serving the same session."""
    async with session() as (sim, cmd, _st):
        msgs = upload_messages(_line())
        end = msgs[-1]
        assert isinstance(end, UploadEnd)
        for m in msgs[:-1]:
            cmd.send(m)
        cmd.conn._upload_out.checksum ^= 0x0101  # the daemon's codec would never send it: a buggy sender
        seq = cmd.send(UploadEnd(end.n_moves, end.checksum ^ 0x0101))
        err, ack = await cmd.answers(2)
        assert isinstance(err, ControllerError) and err.code == ErrorCode.UPLOAD
        assert ack == Ack(MsgType.UPLOAD_END, AckStatus.BAD_UPLOAD, seq, 0)
        assert sim._program == [] and sim.log.protocol_errors == []
        seq = cmd.send(Execute(0))  # the same session still answers
        assert _refused(await cmd.answers(2), ErrorCode.NO_PROGRAM, MsgType.EXECUTE, seq)


async def test_c7_too_many_moves_and_a_bad_move_are_refused() -> None:
    """[C7] UPLOAD_BEGIN(n > capacity): ERROR(UPLOAD) + ACK TOO_MANY(capacity). A MOVE the controller cannot
    run (speed out of range): ERROR(BAD_MOVE, i) + ACK BAD_MOVE(i), the rest of that upload ignored."""
    async with session() as (_sim, cmd, _st):
        seq = cmd.send(UploadBegin(MAX_MOVES + 1))
        err, ack = await cmd.answers(2)
        assert isinstance(err, ControllerError) and err.code == ErrorCode.UPLOAD
        assert ack == Ack(MsgType.UPLOAD_BEGIN, AckStatus.TOO_MANY, seq, MAX_MOVES)
        t = _line().moves[0].target
        cmd.send(UploadBegin(2))
        cmd.send(UploadMove(0, MoveCode.MOVEL, 5.0, t))
        seq = cmd.send(UploadMove(1, MoveCode.MOVEL, 900.0, t))
        err, ack = await cmd.answers(2)
        assert err == ControllerError(ErrorCode.BAD_MOVE, 1) and ack == Ack(MsgType.MOVE, AckStatus.BAD_MOVE, seq, 1)


async def test_c8_abort_while_idle_is_acknowledged_on_either_channel() -> None:
    """[C8] ABORT with nothing running: ACK OK, nothing else."""
    async with session() as (sim, cmd, st):
        seq = cmd.send(Abort(AbortReason.OPERATOR))
        assert await cmd.answers(1) == [Ack(MsgType.ABORT, AckStatus.OK, seq, 0)]
        seq = st.send(Abort(AbortReason.OPERATOR))
        assert await st.answers(1) == [Ack(MsgType.ABORT, AckStatus.OK, seq, 0)]
        assert not sim.executing


# ------------------------------------------------------------------------------------------- stream
async def test_s1_stream_at_most_100_hz_on_the_wire_clock() -> None:
    """[S1] STREAM(on, 4 ms) over the socket is clamped to STREAM_PERIOD_MIN_MS (10 ms, 100 Hz): JOINTS
    t_ms steps by 10 ms of the controller clock, and HEARTBEAT t_ms is the same clock (v1: the sim's
    heartbeats carried another clock, one time base now)."""
    async with session(speed=1.0) as (_sim, _cmd, st):
        seq = st.send(StreamControl(True, 4))
        await st.expect(Ack, where=lambda a: a.acked_seq == seq)
        js = [await st.expect(Joints) for _ in range(20)]
        steps = np.diff([j.t_ms for j in js])  # type: ignore[attr-defined]
        assert np.all(steps >= STREAM_PERIOD_MIN_MS) and np.median(steps) == pytest.approx(10, abs=2)
        hb = await st.expect(Heartbeat)
        j = await st.expect(Joints)
        assert 0 <= j.t_ms - hb.t_ms <= 200  # type: ignore[attr-defined]


async def test_s2_light_is_set_and_the_ring_blinks_red_without_a_daemon() -> None:
    """[S2] LIGHT: ACK OK and the ring shows it; when the daemon's link goes, the ring blinks red."""
    async with session() as (sim, cmd, st):
        seq = st.send(Light(Colour.GREEN, False))
        assert await st.answers(1) == [Ack(MsgType.LIGHT, AckStatus.OK, seq, 0)]
        assert sim.light == (int(Colour.GREEN), False)
        st.close()
        cmd.close()
        await sim.wait_until(lambda: sim.light == (int(Colour.RED), True), timeout_s=3.0)


# ---------------------------------------------------------------------------------------- in motion
async def test_m1_progress_per_move_then_exec_done() -> None:
    """[M1] EXECUTE: ACK OK, then PROGRESS(i, STARTED), PROGRESS(i, DONE) per move as the robot gets there,
    then EXEC_DONE(OK, n); PROGRESS t_ms is on the wire clock."""
    async with session() as (_sim, cmd, _st):
        await _upload(cmd, _line(15.0))
        seq = cmd.send(Execute(0))
        frames = await cmd.answers(6, timeout_s=10.0)
        assert frames[0] == Ack(MsgType.EXECUTE, AckStatus.OK, seq, 0)
        prog = [(p.move_index, p.phase) for p in frames[1:5]]  # type: ignore[attr-defined]
        assert prog == [(0, ProgressPhase.STARTED), (0, ProgressPhase.DONE), (1, ProgressPhase.STARTED),
                        (1, ProgressPhase.DONE)]
        assert frames[5] == ExecDone(ExecStatus.OK, 2)
        ts = [p.t_ms for p in frames[1:5]]  # type: ignore[attr-defined]
        assert ts == sorted(ts) and ts[-1] > ts[0]


async def test_m2_abort_leaves_the_move_and_reports_it() -> None:
    """[M2] ABORT on the stream channel during a list: ACK at once, the robot stops where it is and does
    not resume the interrupted move, EXEC_DONE(ABORTED, moves done)."""
    async with session(speed=5.0) as (sim, cmd, st):
        await _upload(cmd, _line(60.0, 20.0))
        cmd.send(Execute(0))
        await cmd.expect(Progress)
        await asyncio.sleep(0.1)  # simulated time passing: the robot is inside move 0
        seq = st.send(Abort(AbortReason.OPERATOR))
        assert (await st.expect(Ack, where=lambda a: a.acked_seq == seq)).status == AckStatus.OK  # type: ignore[attr-defined]
        done = await cmd.expect(ExecDone)
        assert done == ExecDone(ExecStatus.ABORTED, 0)
        q = sim.q_deg.copy()
        await asyncio.sleep(0.2)  # simulated time passing: nothing may move any more
        assert np.array_equal(sim.q_deg, q) and not sim.executing


async def test_m3_abort_during_homing() -> None:
    """[M3] ABORT while homing: HOME_DONE(ABORTED, J6 where it stopped)."""
    async with session(speed=2.0, q_start_deg=[30.0, 0.0, 30.0, 0.0, 60.0, -180.0]) as (sim, cmd, st):
        cmd.send(Home(-1))
        await cmd.expect(Ack)
        await asyncio.sleep(0.1)  # simulated time passing: homing under way
        st.send(Abort(AbortReason.OPERATOR))
        done = await cmd.expect(HomeDone)
        assert isinstance(done, HomeDone) and done.status == ExecStatus.ABORTED and not sim.executing
        assert sim.q_deg[0] > 0.5  # it stopped on the way, not at home


async def test_m4_stream_link_lost_in_motion_stops_it() -> None:
    """[M4] v1: the list ran on unsupervised. The stream socket closes (RST) during a list: the motion
    stops, no EXEC_DONE, the controller closes the command socket."""
    async with session(speed=5.0) as (sim, cmd, st):
        await _upload(cmd, _line(60.0, 20.0))
        cmd.send(Execute(0))
        await cmd.expect(Progress)
        st.close()
        with pytest.raises(ConnectionError):
            await cmd.expect(ExecDone, timeout_s=3.0)
        assert not sim.executing and sim.log.link_stops == 1 and sim.log.exec_done == []


async def test_m5_protective_stop_is_told_by_state_only() -> None:
    """[M5] A stop RAPID cannot catch (protective stop, collision, singularity on the path): no ERROR, no
    EXEC_DONE; STATE says program_running 0 while executing stays 1; the command channel is silent."""
    async with session(speed=5.0) as (sim, cmd, st):
        await _upload(cmd, _line(60.0, 20.0))
        cmd.send(Execute(0))
        await cmd.expect(Progress)
        sim.protective_stop()
        s = await st.expect(ControllerState, where=lambda s: not s.program_running)
        assert isinstance(s, ControllerState) and s.executing
        await asyncio.sleep(0.05)  # simulated time passing: frames already on their way arrive
        cmd.got.clear()
        with pytest.raises(TimeoutError):  # nothing at all, not even a heartbeat, for 3 x heartbeat_ms
            await cmd.expect(Message, timeout_s=0.3)


async def test_m6_motors_off_in_motion_stops_the_program() -> None:
    """[M6] The motors go off during a list (an emergency stop): STATE motors_on 0, program_running 0."""
    async with session(speed=5.0) as (sim, cmd, st):
        await _upload(cmd, _line(60.0, 20.0))
        cmd.send(Execute(0))
        await cmd.expect(Progress)
        sim.set_motors(False)
        s = await st.expect(ControllerState, where=lambda s: not s.motors_on)
        assert isinstance(s, ControllerState) and not s.program_running


# -------------------------------------------------------------------------------------- connections
async def test_k1_one_session_at_a_time() -> None:
    """[K1] v1: a second connection replaced the session. RAPID accepts the next client only after the
    session ends: the newcomer gets no HELLO until the first daemon goes (then it is served)."""
    async with session() as (_sim, cmd, _st):
        port = cmd.writer.get_extra_info("peername")[1]
        second = await Peer.open(port, Channel.COMMAND, hello=False)
        with pytest.raises(TimeoutError):
            await second.expect(Hello, timeout_s=0.5)
        cmd.close()
        assert isinstance(await second.expect(Hello, timeout_s=3.0), Hello)
        seq = second.send(Execute(0))
        assert _refused(await second.answers(2), ErrorCode.NO_PROGRAM, MsgType.EXECUTE, seq)
        second.close()


async def test_k2_a_silent_daemon_is_dropped_and_lead_through_switched_off() -> None:
    """[K2] No whole frame from the daemon for timeout_ms on the command channel while idle: the controller
    closes the socket, and lead-through (whose owner is gone) goes off."""
    async with session() as (sim, cmd, st):
        cmd.send(LeadThrough(True))
        await cmd.expect(Ack)
        assert sim.lead_through
        async with asyncio.timeout(3.0):
            while not cmd.closed:  # we send nothing more; the stream channel keeps beating
                st.send(Heartbeat(0))
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(cmd._pump(), 0.1)
        assert not sim.lead_through


async def test_k3_a_corrupted_frame_drops_the_link() -> None:
    """[K3] A frame whose CRC does not match: the controller drops the connection (nothing in it is used)."""
    async with session() as (sim, cmd, _st):
        frame = bytearray(cmd.conn.send(LeadThrough(True)))
        frame[3] = int(MsgType.HOME)  # v1: a valid HOME
        cmd.writer.write(bytes(frame))
        assert await cmd.beat_until_closed(3.0)
        assert not sim.executing and not sim.lead_through and "CRC" in sim.log.protocol_errors[-1]


async def test_k4_hello_of_another_version_is_answered_then_closed() -> None:
    """[K4] A HELLO of another protocol version: the controller answers with its own HELLO (so the daemon can
    say which versions differ) and closes."""
    sim = SimController(Config(), ports=(0, 0))
    async with sim:
        r, w = await asyncio.open_connection("127.0.0.1", sim.ports[0])
        body = struct.pack("<HBBHH", 0x5753, 1, 1, 10, 0) + struct.pack("<HBBHHH", 1, 1, 1, 0, HB_MS, TIMEOUT_MS)
        w.write(body)
        data = await asyncio.wait_for(r.read(4096), 3.0)
        assert data[:4] == struct.pack("<HBB", 0x5753, 3, 1)  # a v3 HELLO
        assert await asyncio.wait_for(r.read(4096), 3.0) == b""
        w.close()


# ----------------------------------------------------------------------------------------- the table
DOC = Path(__file__).resolve().parents[1] / "docs" / "protocol.md"
RAPID_DIR = Path(__file__).resolve().parents[1] / "rapid"
#: rows tested elsewhere: M7 through the proxy, M8 in test_link_sim, the weld process (A) in test_arc
ELSEWHERE = {"M7": "tests/test_cable_pull.py", "M8": "tests/test_link_sim.py",
             # the EGM position stream over real UDP
             "E1": "tests/test_egm.py", "E2": "tests/test_egm.py", "E3": "tests/test_egm.py", "E4": "tests/test_egm.py",
             **{f"A{i}": "tests/test_arc.py" for i in range(1, 6)}}


def _rows() -> list[str]:
    table = DOC.read_text(encoding="utf-8").split("### Controller behaviour", 1)[1]
    return [line for line in table.splitlines() if re.match(r"\| [CSMKEA]\d+ \|", line)]


def test_the_table_points_at_the_routines() -> None:
    """Every `file:line (Routine)` in the behaviour table names the line where that routine starts."""
    refs = 0
    for row in _rows():
        for f, line, name in re.findall(r"`(Smart\w+\.(?:mod|sys)):(\d+)` \((\w+)\)", row):
            src = (RAPID_DIR / f).read_text(encoding="ascii").splitlines()
            assert re.match(rf"\s*(PROC|FUNC \w+|TRAP) {name}\b", src[int(line) - 1]), f"{f}:{line} is not {name}"
            refs += 1
    assert refs >= 30


def test_every_row_has_its_test() -> None:
    tests = Path(__file__).read_text(encoding="utf-8")
    ids = [row.split("|")[1].strip() for row in _rows()]
    assert len(ids) == len(set(ids)) >= 20
    for rid in ids:
        if rid in ELSEWHERE:
            other = DOC.parents[1] / ELSEWHERE[rid]
            assert other.is_file() and (rid[0] not in "EA" or f"[{rid}]" in other.read_text("utf-8")), rid
        else:
            assert f"[{rid}]" in tests, f"row {rid} has no test"
