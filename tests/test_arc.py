"""The weld process on the controller, rows A1-A5 of docs/protocol.md's behaviour table, against the simulator
over real TCP with a bare codec client (as tests/test_controller_behaviour.py): the arc on and off around each
weld, an ignition failure, the arc lost mid-seam, a dry run, and resuming where the weld broke off.

The program is the pipeline's own for the L seam (tests/program_seams.open_l) with ``[weld] process = "arc"``:
moves 0-1 approach, move 2 the first weld (a line), move 3 the corner MoveJ (arc off), moves 4-5 the second
weld (a line and an arc), move 6 the depart.
"""

from __future__ import annotations

import asyncio
import math

import numpy as np
import pytest
from program_seams import open_l
from test_controller_behaviour import HB_MS, Peer, _upload

from smartweldd.config import Config, parse_config
from smartweldd.movelist import MoveList
from smartweldd.pipeline.pattern import Pattern
from smartweldd.pipeline.program import build_program
from smartweldd.pipeline.weld import weld_program, with_walked_conf
from smartweldd.protocol.codec import execute_message
from smartweldd.protocol.constants import ArcEvent, Channel, ErrorCode, ProgressPhase, WeldProcess
from smartweldd.protocol.messages import (
    ArcReport,
    ControllerError,
    ExecDone,
    Execute,
    Heartbeat,
    Joints,
    Message,
    Progress,
    StreamControl,
)
from smartweldd.sim.arc import IGNITION_S
from smartweldd.sim.controller import SimController
from smartweldd.sim.faults import Faults

PREFLOW, TIMEOUT, CRATER, BURNBACK, POSTFLOW = 0.3, 0.5, 0.4, 0.1, 0.2


def _program(process: str = "arc") -> MoveList:
    cfg = parse_config({"weld": {"process": process, "job": 12, "preflow_s": PREFLOW,
                                 "arc_start_timeout_s": TIMEOUT, "crater_fill_s": CRATER,
                                 "burnback_s": BURNBACK, "postflow_s": POSTFLOW}}, environ={})
    ml = weld_program(build_program(open_l(), Pattern.single(), cfg), cfg.weld)
    return with_walked_conf(ml, cfg, cfg.robot.model())


ML = _program()
ARC_FLAGS = [bool(m.extras["arc"]) for m in ML.moves]


def test_the_program_is_the_one_the_rows_describe() -> None:
    assert ARC_FLAGS == [False, False, True, False, True, True, False]


class _Cell:
    """A simulator with a bare daemon-side client on both channels."""

    def __init__(self, faults: Faults | None = None) -> None:
        self.sim = SimController(Config(), ports=(0, 0), speed_factor=20.0, faults=faults)

    async def __aenter__(self) -> _Cell:
        await self.sim.__aenter__()
        self.cmd = await Peer.open(self.sim.ports[0], Channel.COMMAND)
        self.st = await Peer.open(self.sim.ports[1], Channel.STREAM)
        self._beat = asyncio.create_task(self._heartbeats())
        return self

    async def _heartbeats(self) -> None:
        """A daemon beats on both channels (else the controller drops a silent daemon and stops the arm)."""
        while True:
            self.cmd.send(Heartbeat(0))
            self.st.send(Heartbeat(0))
            await asyncio.sleep(HB_MS / 1000)  # time passes: the heartbeat period

    async def __aexit__(self, *exc: object) -> None:
        self._beat.cancel()
        self.cmd.close()
        self.st.close()
        await self.sim.__aexit__(None, None, None)

    async def execute(self, msg: Execute, timeout_s: float = 30.0) -> list[Message]:
        """EXECUTE and every answer up to and including EXEC_DONE (heartbeats left out)."""
        self.cmd.send(msg)
        out: list[Message] = []
        while not out or not isinstance(out[-1], ExecDone):
            out += await self.cmd.answers(1, timeout_s=timeout_s)
        return out[1:]  # after the ACK


def _events(frames: list[Message]) -> list[tuple[str, int]]:
    """The frames as (what, move): PROGRESS phases, ARC events, ERROR codes, EXEC_DONE status."""
    out = []
    for f in frames:
        if isinstance(f, Progress):
            out.append(("P" + f.phase.name[0], f.move_index))
        elif isinstance(f, ArcReport):
            out.append((f.event.name, f.move_index))
        elif isinstance(f, ControllerError):
            out.append((f.code.name, f.move_index))
        elif isinstance(f, ExecDone):
            out.append((f"EXEC_DONE {f.status.name}", f.n_done))
    return out


def _arc(frames: list[Message], event: ArcEvent, move: int) -> ArcReport:
    return next(f for f in frames if isinstance(f, ArcReport) and f.event == event and f.move_index == move)


def _progress(frames: list[Message], move: int, phase: ProgressPhase) -> Progress:
    return next(f for f in frames if isinstance(f, Progress) and f.move_index == move and f.phase == phase)


def _target(k: int) -> np.ndarray:
    return np.asarray(ML.moves[k].target.pos_mm)


async def test_a1_arc_on_and_off_around_each_weld() -> None:
    """[A1] EXECUTE with process ARC: at rest on the first weld point, GAS_ON, then after the pre-flow the
    trigger and ARC_ON once the arc-established input comes, and the torch moves; at rest after the last
    arc move, crater fill, ARC_OFF, burnback and post-flow, GAS_OFF. Arc-off moves in between (the corner
    MoveJ) move with everything off."""
    async with _Cell() as c:
        await _upload(c.cmd, ML)
        frames = await c.execute(execute_message(ML))
        io = c.sim.arc.io
    assert _events(frames) == [
        ("PS", 0), ("PD", 0), ("PS", 1), ("PD", 1),
        ("GAS_ON", 2), ("ARC_ON", 2), ("PS", 2), ("PD", 2), ("ARC_OFF", 2), ("GAS_OFF", 2),
        ("PS", 3), ("PD", 3),
        ("GAS_ON", 4), ("ARC_ON", 4), ("PS", 4), ("PD", 4), ("PS", 5), ("PD", 5), ("ARC_OFF", 5), ("GAS_OFF", 5),
        ("PS", 6), ("PD", 6), ("EXEC_DONE OK", 7)]
    # the schedule, on the wire clock (ms)
    for first, last in ((2, 2), (4, 5)):
        gas_on, arc_on = _arc(frames, ArcEvent.GAS_ON, first), _arc(frames, ArcEvent.ARC_ON, first)
        assert abs(arc_on.t_ms - gas_on.t_ms - 1000 * (PREFLOW + IGNITION_S)) <= 1
        assert abs(_progress(frames, first, ProgressPhase.STARTED).t_ms - arc_on.t_ms) <= 1  # moves on the arc
        assert gas_on.t_ms >= _progress(frames, first - 1, ProgressPhase.DONE).t_ms - 1  # at rest
        arc_off, gas_off = _arc(frames, ArcEvent.ARC_OFF, last), _arc(frames, ArcEvent.GAS_OFF, last)
        assert abs(arc_off.t_ms - _progress(frames, last, ProgressPhase.DONE).t_ms - 1000 * CRATER) <= 1
        assert abs(gas_off.t_ms - arc_off.t_ms - 1000 * (BURNBACK + POSTFLOW)) <= 1
        assert _progress(frames, last + 1, ProgressPhase.STARTED).t_ms >= gas_off.t_ms - 1  # (ms rounding)
        # where: the arc starts on the weld's start point and ends on its end point
        assert np.allclose(gas_on.pos_mm, _target(first - 1), atol=0.01) and gas_on.workpiece == 1
        assert np.allclose(arc_off.pos_mm, _target(last), atol=0.01)
    # the signals: job 12 set before the gas, trigger, arc, trigger off, gas off; twice
    assert [(name, v) for _t, name, v in io.trace] == [("job", 12.0)] + 2 * [
        ("gas", 1.0), ("torch", 1.0), ("arc_ok", 1.0), ("torch", 0.0), ("arc_ok", 0.0), ("gas", 0.0)]
    assert io.job == 12 and not (io.torch or io.gas or io.arc_ok)


async def test_a2_no_ignition_stops_the_program_and_says_where() -> None:
    """[A2] The arc-established input does not come within arc_timeout_ms: trigger and gas off, ARC
    NO_IGNITION with the move and the position (the weld's start point), ERROR(ARC_IGNITION, move, 0),
    EXEC_DONE(ERROR, moves done); the robot does not start the weld."""
    async with _Cell(Faults(arc_no_ignition_move=4)) as c:
        await _upload(c.cmd, ML)
        frames = await c.execute(execute_message(ML))
        pos_after = c.sim.tcp_pose[0].copy()
        io = c.sim.arc.io
    assert _events(frames)[-5:] == [("PD", 3), ("GAS_ON", 4), ("NO_IGNITION", 4), ("ARC_IGNITION", 4),
                                    ("EXEC_DONE ERROR", 4)]
    fault = _arc(frames, ArcEvent.NO_IGNITION, 4)
    gas_on = _arc(frames, ArcEvent.GAS_ON, 4)
    assert abs(fault.t_ms - gas_on.t_ms - 1000 * (PREFLOW + TIMEOUT)) <= 1
    assert fault.along_mm == 0.0 and fault.workpiece == 1
    assert np.allclose(fault.pos_mm, _target(3), atol=0.01) and np.allclose(pos_after, _target(3), atol=0.01)
    err = next(f for f in frames if isinstance(f, ControllerError))
    assert err == ControllerError(ErrorCode.ARC_IGNITION, 4, 0, 0.0)
    assert not (io.torch or io.gas)


async def test_a3_arc_lost_mid_seam_stops_the_robot_there_and_says_where() -> None:
    """[A3] The input drops while an arc move runs: the robot stops where it is, trigger and gas off, ARC
    ARC_LOST with the move, the distance from its start and the TCP position, ERROR(ARC_LOST, move,
    distance), EXEC_DONE(ERROR, moves done); nothing moves after."""
    async with _Cell(Faults(arc_lost_at=(4, 20.0))) as c:
        await _upload(c.cmd, ML)
        frames = await c.execute(execute_message(ML))
        stop = c.sim.tcp_pose[0].copy()
        io = c.sim.arc.io
        # stopped: the 20th joint sample after the stop still has the TCP there
        c.st.send(StreamControl(True, 10))
        later = await c.st.expect(Joints, where=lambda j: j.sample >= 20)
        assert np.allclose(later.tcp_pos_mm, stop, atol=1e-3)
    assert _events(frames)[-6:] == [("GAS_ON", 4), ("ARC_ON", 4), ("PS", 4), ("ARC_LOST", 4), ("ARC_LOST", 4),
                                    ("EXEC_DONE ERROR", 4)]
    lost = _arc(frames, ArcEvent.ARC_LOST, 4)
    step = ML.speed_mm_s * 0.004 * 20.0 * 1.5  # at most one servo tick of travel past the loss point
    assert 20.0 <= lost.along_mm <= 20.0 + step
    a, b = _target(3), _target(4)
    expect = a + (b - a) / np.linalg.norm(b - a) * lost.along_mm  # on the line of move 4, that far along
    assert np.allclose(lost.pos_mm, expect, atol=0.05) and np.allclose(lost.pos_mm, stop, atol=0.01)
    err = next(f for f in frames if isinstance(f, ControllerError))
    assert err.code == ErrorCode.ARC_LOST and err.move_index == 4 and math.isclose(err.value, lost.along_mm,
                                                                                   rel_tol=1e-6)
    assert not (io.torch or io.gas or io.arc_ok)


async def test_a4_dry_run_moves_the_same_with_every_weld_output_off() -> None:
    """[A4] EXECUTE with process DRY_RUN: the same PROGRESS as a weld, no ARC frame, no output touched."""
    dry = _program("dry_run")
    assert execute_message(dry).process == WeldProcess.DRY_RUN
    async with _Cell(Faults(arc_no_ignition_move=2)) as c:  # a dry run never waits for an arc
        await _upload(c.cmd, dry)
        frames = await c.execute(execute_message(dry))
        assert c.sim.arc.io.trace == []
    assert _events(frames) == [(f"P{p}", k) for k in range(7) for p in "SD"] + [("EXEC_DONE OK", 7)]


async def test_a5_resume_from_the_move_where_the_arc_was_lost() -> None:
    """[A5] After an arc fault, EXECUTE(from_index = the reported move) strikes the arc again where the robot
    stands and welds on to that move's target, then the rest of the list."""
    async with _Cell(Faults(arc_lost_at=(4, 20.0))) as c:
        await _upload(c.cmd, ML)
        first = await c.execute(execute_message(ML))
        lost = _arc(first, ArcEvent.ARC_LOST, 4)
        c.sim.faults = Faults()  # the operator fixed the wire feed
        frames = await c.execute(execute_message(ML, from_index=lost.move_index))
    assert _events(frames) == [("GAS_ON", 4), ("ARC_ON", 4), ("PS", 4), ("PD", 4), ("PS", 5), ("PD", 5),
                               ("ARC_OFF", 5), ("GAS_OFF", 5), ("PS", 6), ("PD", 6), ("EXEC_DONE OK", 3)]
    assert np.allclose(_arc(frames, ArcEvent.GAS_ON, 4).pos_mm, lost.pos_mm, atol=0.01)


@pytest.mark.parametrize("bad", [Execute(0, WeldProcess.ARC, 300, 0)])
def test_execute_with_an_arc_needs_a_timeout(bad: Execute) -> None:
    from smartweldd.protocol.codec import Connection
    from smartweldd.protocol.constants import Role
    from smartweldd.protocol.messages import Hello

    d = Connection(Role.DAEMON)
    d.send(Hello(Role.DAEMON, Channel.COMMAND))
    with pytest.raises(Exception, match="arc_timeout_ms"):
        d.send(bad)
