"""The simulated controller executing real move lists over TCP, checked against the demonstrations' truth.

Each bench-public demonstration is processed into a move list (smartweldd.pipeline.process), uploaded through
the link to the simulator and executed at a high speed factor. Every weld move must run on the true seam
(bench-public truth.json, placed on its workpiece by the pattern), at the true height, and end on it. The
three fixtures in tests/data/bench always run; the other four need ../shared (skipped without it).

Two bounds, because two things are checked. The simulator must execute exactly what was commanded: every
MoveL on its straight line and every MoveC on its circle to 0.05 mm, every move ending at its robtarget. And
the executed weld path must lie on the true seam to ``SEAM_TOL_MM``: that bound covers what the extraction
pipeline adds (its own accuracy, judged against 1.0 mm by the benchmark in docs/accuracy.md, not here).
MoveJ corner re-orientations are joint-space moves (the TCP swings by several mm while the torch turns), so
only MoveL and MoveC weld moves are held to the seam.

A hand-built infeasible list (bypassing the feasibility check) must stop with a joint-limit error naming the
move and the joint, the way the real controller stops.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np
import pytest

from smartweldd.adapters.link import ControllerLink
from smartweldd.adapters.pattern_io import load_pattern
from smartweldd.adapters.recording_io import load_csv
from smartweldd.config import Config
from smartweldd.errors import LinkError, MotionStoppedError
from smartweldd.kinematics import fk, fk_pose, ik, quat_from_matrix, rot_z
from smartweldd.movelist import Move, MoveList, RobTarget
from smartweldd.pipeline.interpolate import circle_through
from smartweldd.pipeline.process import process
from smartweldd.protocol.constants import ErrorCode, ExecStatus
from smartweldd.protocol.messages import Joints
from smartweldd.sim.controller import SimController
from smartweldd.sim.demo import transform_truth_prims
from smartweldd.sim.seams import sample_prims

FIXTURES = Path(__file__).parent / "data" / "bench"
SHARED = Path(__file__).parents[2] / "shared" / "bench-public"
ALWAYS = ["c001_slot", "c004_polygon", "c006_open"]
SHARED_ONLY = ["c000_rounded_rect", "c002_wp2", "c003_wp3", "c005_lshape"]
SPEED_FACTOR = 400.0
#: executed vs commanded geometry (the simulator's own error: IK residuals and sampling)
EXEC_TOL_MM = 0.05
#: executed weld path vs the true seam: the pipeline's error is included (see the module docstring)
SEAM_TOL_MM = 1.0
HEIGHT_TOL_MM = 1.0


def _case_dir(name: str) -> Path:
    if name in ALWAYS:
        return FIXTURES / name
    if not SHARED.is_dir():
        pytest.skip("../shared/bench-public is not available")
    return SHARED / name


def _truth_prims(truth: dict, workpiece: int) -> list[dict]:
    return transform_truth_prims(truth["prims"], np.asarray(truth["origin"]), truth["pattern"][workpiece - 1])


def _seam_points(truth: dict, workpiece: int) -> np.ndarray:
    return sample_prims(_truth_prims(truth, workpiece), 0.1)


def _dist_to_seam(p_xy: np.ndarray, seam_xy: np.ndarray) -> np.ndarray:
    d = np.linalg.norm(p_xy[:, None, :] - seam_xy[None, :, :], axis=2)
    return d.min(axis=1)


def _dist_to_commanded(P: np.ndarray, start: np.ndarray, m: Move) -> np.ndarray:
    """Distance (mm) of executed points P (K, 3) from the commanded line segment or circle."""
    end = np.asarray(m.target.pos_mm)
    if m.kind == "MoveL":
        u = end - start
        s = np.clip((P - start) @ u / max(float(u @ u), 1e-12), 0.0, 1.0)
        return np.linalg.norm(P - (start + s[:, None] * u), axis=1)
    assert m.via is not None
    c, r, u, v, _, _ = circle_through(start, np.asarray(m.via.pos_mm), end)
    n = np.cross(u, v)
    off_plane = (P - c) @ n
    in_plane = P - c - off_plane[:, None] * n
    return np.hypot(np.linalg.norm(in_plane, axis=1) - r, off_plane)


@pytest.mark.parametrize("case", ALWAYS + SHARED_ONLY)
async def test_sim_executes_the_bench_move_list_on_the_true_seam(case: str) -> None:
    d = _case_dir(case)
    truth = json.loads((d / "truth.json").read_text())
    cfg = Config()
    ml = process(load_csv(d / "demo.csv"), load_pattern(d / "pattern.json"), cfg).movelist
    model = cfg.robot.model()
    t0 = time.perf_counter()
    sim = SimController(cfg, ports=(0, 0), speed_factor=SPEED_FACTOR, record_paths=True,
                        q_start_deg=ml.home_joints_deg)
    async with sim, ControllerLink(sim.link_config(heartbeat_s=0.2)) as link:
        await link.connected(3.0)
        await link.start_stream()
        assert await link.upload(ml) == len(ml.moves)
        await link.execute()
        done = await link.wait_exec_done(60.0)
        while True:  # the stream reports where the arm ended
            ev = await link.next_event(2.0)
            if isinstance(ev, Joints) and ev.t_ms / 1000.0 >= sim.t_sim - 0.01:
                last = ev
                break
    wall = time.perf_counter() - t0
    assert done.status == ExecStatus.OK, sim.log.errors_sent
    assert done.n_done == len(ml.moves) and sim.log.moves_done == list(range(len(ml.moves)))
    assert np.allclose(last.joints_deg, sim.q_deg, atol=1e-3)
    worst_seam = worst_exec = 0.0
    for i, m in enumerate(ml.moves):
        q_end = sim.log.move_end_q[i]
        p_end = fk(q_end, model)[:3, 3]
        # every move ends where it was programmed: the controller reached the robtarget
        assert np.allclose(p_end, m.target.pos_mm, atol=EXEC_TOL_MM), (i, p_end, m.target.pos_mm)
        if m.kind == "MoveJ":
            continue
        P = fk(sim.log.paths[i].q_deg, model)[:, :3, 3]
        start = fk(sim.log.move_end_q[i - 1], model)[:3, 3]
        dev_exec = _dist_to_commanded(P, start, m)
        worst_exec = max(worst_exec, float(dev_exec.max()))
        assert dev_exec.max() < EXEC_TOL_MM, (case, i, m.kind, float(dev_exec.max()))
        if m.role != "weld":
            continue
        dev = _dist_to_seam(P[:, :2], _seam_points(truth, m.workpiece))
        worst_seam = max(worst_seam, float(dev.max()))
        assert dev.max() < SEAM_TOL_MM, (case, i, float(dev.max()))
        assert np.all(np.abs(P[:, 2] - truth["z"]) < HEIGHT_TOL_MM), (case, i)
    # and every workpiece's weld ends on its seam: a closed seam back where its weld started (the planner may
    # start it anywhere, thesis 4.2), an open one at one of its ends (it may run reversed)
    ends_mm = []
    for wp in ml.workpieces:
        welds = [i for i, m in enumerate(ml.moves) if m.role == "weld" and m.workpiece == wp]
        first_xy = fk(sim.log.move_end_q[welds[0] - 1], model)[:2, 3]
        end_xy = fk(sim.log.move_end_q[welds[-1]], model)[:2, 3]
        assert _dist_to_seam(end_xy[None], _seam_points(truth, wp))[0] < SEAM_TOL_MM
        if truth["closed"]:
            ends_mm.append(float(np.linalg.norm(end_xy - first_xy)))
        else:
            pts = sample_prims(_truth_prims(truth, wp), 0.5)
            ends_mm.append(float(min(np.linalg.norm(end_xy - pts[0]), np.linalg.norm(end_xy - pts[-1]))))
    print(f"\n{case}: {len(ml.moves)} moves, sim time {sim.t_sim:.1f} s in {wall:.2f} s wall; executed vs "
          f"commanded {worst_exec:.4f} mm; weld path vs true seam {worst_seam:.2f} mm; weld end "
          f"{max(ends_mm):.2f} mm from {'its start' if truth['closed'] else 'the seam end'}")
    # closing gap / open-end trim are the pipeline's (its fit of the seam ends), hence the loose bounds
    assert max(ends_mm) < (2.0 if truth["closed"] else 5.0)


def _rotating_list(step_deg: float, n: int) -> tuple[MoveList, np.ndarray]:
    """MoveLs turning the torch about the vertical by ``step_deg`` each, in place: J6 winds past its limit."""
    home = np.array([0.0, 0.0, 30.0, 0.0, 60.0, -180.0])
    T0 = fk(home)
    moves = []
    for k in range(1, n + 1):
        R = T0[:3, :3] @ rot_z(math.radians(step_deg * k))
        quat = tuple(float(x) for x in quat_from_matrix(R))
        moves.append(Move("MoveL", "weld", 1, RobTarget(tuple(T0[:3, 3]), quat)))  # type: ignore[arg-type]
    return MoveList(10.0, None, tuple(home), tuple(moves)), home


async def test_a_joint_limit_on_the_path_stops_the_program_and_the_link_says_so() -> None:
    """Issue 9, "stops RAPID cannot catch": every target passes CalcJointT (its confdata picks a J6 in
    range), but the linear path winds J6 past -270. The real controller stops the program with an event log
    message, no ERRNO, no EXEC_DONE; v1's sim sent an ERROR naming the joint RAPID never could. The daemon's
    link learns it from STATE.program_running and fails the wait at once (not after execute_timeout_s)."""
    cfg = Config()
    home = np.array([0.0, 0.0, 30.0, 0.0, 60.0, -180.0])
    T = fk(home)
    T[:3, :3] = T[:3, :3] @ rot_z(math.radians(10.0))
    sign = -1.0 if ik(T, home).q_deg[5] > -180.0 else 1.0
    ml, _ = _rotating_list(40.0 * sign, 5)  # J6 on the path: -220, -260, -300 (out of range), ...
    sim = SimController(cfg, ports=(0, 0), speed_factor=200.0)
    async with sim, ControllerLink(sim.link_config()) as link:
        await link.connected(3.0)
        await link.upload(ml)
        await link.execute()
        with pytest.raises(MotionStoppedError) as ei:
            await link.wait_exec_done(20.0)
        assert ei.value.reason == "program_stopped"
    assert not sim.program_running and sim.executing and sim.log.exec_done == []
    assert len(sim.log.program_stops) == 1 and "JOINT_LIMIT" in sim.log.program_stops[0]
    assert sim.log.moves_done == [0, 1] and -270.0 < sim.q_deg[5] < -250.0  # stopped where it was


async def test_sim_reports_an_unreachable_target_before_moving() -> None:
    """RAPID checks every target with CalcJointT before the list moves (SwRunList): an unreachable one is
    ERROR(OUT_OF_REACH, its index, joint 0) and EXEC_DONE(ERROR, 0), and nothing has moved."""
    cfg = Config()
    home = np.array(cfg.robot.home_deg)
    p, q = fk_pose(home)
    near = RobTarget(tuple(p[0] + [20.0, 0.0, 0.0]), tuple(q[0]))
    far = RobTarget((1500.0, 0.0, 300.0), tuple(q[0]))
    ml = MoveList(10.0, None, tuple(home), (Move("MoveL", "weld", 1, near), Move("MoveL", "weld", 1, far)))
    sim = SimController(cfg, ports=(0, 0), speed_factor=100.0)
    async with sim, ControllerLink(sim.link_config()) as link:
        await link.connected(3.0)
        await link.upload(ml)
        await link.execute()
        done = await link.wait_exec_done(20.0)
        err = link.last_controller_error
        with pytest.raises(LinkError, match="controller refused EXECUTE"):
            await link.execute(from_index=7)  # beyond the list: refused, the link stays up
    assert done.status == ExecStatus.ERROR and done.n_done == 0
    assert err is not None and err.code == ErrorCode.OUT_OF_REACH and err.move_index == 1
    assert sim.log.errors_sent[-1].code == ErrorCode.NO_PROGRAM  # the refusal's ERROR
    first = sim.log.errors_sent[0]
    assert (first.code, first.move_index, first.joint, first.value) == (ErrorCode.OUT_OF_REACH, 1, 0, 0.0)
    assert sim.log.moves_done == [] and np.allclose(sim.q_deg, home)


async def test_wait_until_wakes_on_the_sims_own_changes_and_is_bounded() -> None:
    """The event tests wait on instead of polling: it returns once the condition holds (here: the clock has
    run 50 ms of simulated time) and raises TimeoutError when it never does."""
    async with SimController(Config(), ports=(0, 0)) as sim:
        await sim.wait_until(lambda: sim.t_sim > 0.05, timeout_s=10.0)
        assert sim.t_sim > 0.05
        with pytest.raises(TimeoutError):
            await sim.wait_until(lambda: False, timeout_s=0.05)
