"""Interpolation as the controller does it, the feasibility check's typed errors, and J6 planning."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from program_seams import open_l, slot, square

from smartweldd.config import Config, parse_config
from smartweldd.errors import EXIT_INFEASIBLE, InfeasibleError
from smartweldd.kinematics import angle_between_quats_deg, confdata, fk, quat_from_matrix
from smartweldd.movelist import Move, MoveList, RobTarget
from smartweldd.pipeline.feasibility import check_program, require_feasible
from smartweldd.pipeline.interpolate import (
    conf_matches,
    move_poses,
    movej_joints,
    pose_from_robtarget,
    solve_target,
)
from smartweldd.pipeline.pattern import Pattern, WorkpiecePose
from smartweldd.pipeline.planning import plan_program, planned_movelist
from smartweldd.pipeline.program import assemble, build_program
from smartweldd.pipeline.seam import tool_matrix_from_heading

CFG = Config()
MODEL = CFG.robot.model()
Q0 = np.array([-18.96, 18.16, 47.85, -12.46, 25.27, -124.95])


def _rt(p: tuple[float, float, float], h: float, conf: tuple[int, int, int, int] = (0, 0, 0, 0)) -> RobTarget:
    q = quat_from_matrix(tool_matrix_from_heading(h))
    return RobTarget(p, (float(q[0]), float(q[1]), float(q[2]), float(q[3])), conf)


def _start(p: tuple[float, float, float], h: float) -> np.ndarray:
    return pose_from_robtarget(_rt(p, h))


# ---------------------------------------------------------------------------------------------- interpolate
def test_movel_steps_at_most_1mm_and_1deg_and_ends_on_target() -> None:
    m = Move("MoveL", "weld", 1, _rt((650.0, 30.0, 10.0), 0.7))
    P = move_poses(_start((600.0, 0.0, 10.0), 0.0), m)
    pos = np.concatenate([[[600.0, 0.0, 10.0]], P[:, :3, 3]])
    assert np.max(np.linalg.norm(np.diff(pos, axis=0), axis=1)) <= 1.0 + 1e-9
    q = quat_from_matrix(P[:, :3, :3])
    assert np.max(angle_between_quats_deg(q[1:], q[:-1])) <= 1.0 + 1e-9
    np.testing.assert_allclose(P[-1, :3, 3], (650.0, 30.0, 10.0), atol=1e-12)
    # a pure re-orientation still takes 1 deg steps
    r = move_poses(_start((600.0, 0.0, 10.0), 0.0), Move("MoveL", "weld", 1, _rt((600.0, 0.0, 10.0), 0.5)))
    assert len(r) == math.ceil(math.degrees(0.5))


def test_movec_runs_on_the_circle_through_via_and_turns_the_torch_with_the_arc() -> None:
    c, r = np.array([600.0, 0.0, 10.0]), 30.0

    def on(a: float) -> tuple[float, float, float]:
        return (c[0] + r * math.cos(a), c[1] + r * math.sin(a), 10.0)

    # a 160 deg cw piece whose torch turns with it: start heading 0, via -80, end -160 deg
    m = Move("MoveC", "weld", 1, _rt(on(-math.radians(160)), -math.radians(160)),
             via=_rt(on(-math.radians(80)), -math.radians(80)))
    P = move_poses(_start(on(0.0), 0.0), m)
    d = np.linalg.norm(P[:, :2, 3] - c[:2], axis=1)
    assert np.max(np.abs(d - r)) < 1e-9
    ang = np.unwrap(np.arctan2(P[:, 1, 3] - c[1], P[:, 0, 3] - c[0]))
    assert np.all(np.diff(ang) < 0)  # the short way through the via, clockwise
    heading = np.unwrap(np.arctan2(P[:, 1, 0], P[:, 0, 0]))
    assert heading[-1] == pytest.approx(-math.radians(160), abs=1e-9)
    assert np.all(np.diff(heading) < 0)
    assert np.min(np.linalg.norm(P[:, :3, 3] - np.asarray(on(-math.radians(80))), axis=1)) < 1e-9
    with pytest.raises(ValueError, match="collinear"):
        move_poses(_start((600, 0, 10), 0.0), Move("MoveC", "weld", 1, _rt((620, 0, 10), 0.0),
                                                   via=_rt((610, 0, 10), 0.0)))


def test_movej_is_linear_in_joints_with_1deg_steps() -> None:
    q = movej_joints(Q0, Q0 + np.array([10, 0, 0, 0, 0, -35.5]))
    assert len(q) == 36
    np.testing.assert_allclose(q[-1], Q0 + np.array([10, 0, 0, 0, 0, -35.5]))
    assert np.max(np.abs(np.diff(np.vstack([Q0, q]), axis=0))) <= 1.0 + 1e-12


def test_solve_target_honours_cf6_and_whole_turns() -> None:
    T = fk(Q0)
    q = quat_from_matrix(T[:3, :3])
    for shift in (0.0, 360.0):
        want = Q0 + np.array([0, 0, 0, 0, 0, shift])
        conf = tuple(int(c) for c in confdata(want))
        t = RobTarget(tuple(T[:3, 3]), tuple(q), conf)  # type: ignore[arg-type]
        got = solve_target(t, Q0, MODEL)
        np.testing.assert_allclose(got, want, atol=1e-3)
        assert conf_matches(got, conf)
    far = RobTarget((2000.0, 0.0, 10.0), tuple(q), (0, 0, 0, 0))  # type: ignore[arg-type]
    with pytest.raises(InfeasibleError) as ei:
        solve_target(far, Q0, MODEL, move_index=7)
    assert ei.value.problems[0].kind == "unreachable" and ei.value.problems[0].move_index == 7


# ---------------------------------------------------------------------------------------- typed problems
def _program() -> MoveList:
    return planned_movelist(square(), Pattern((WorkpiecePose(), WorkpiecePose(0.0, 150.0, 0.0))), CFG, MODEL)


def test_feasible_program_reports_its_trajectory() -> None:
    ml = _program()
    rep = require_feasible(check_program(ml, CFG, MODEL))
    assert rep.ok and not rep.problems
    assert rep.joint_trajectory_deg.shape == (len(rep.move_index), 6)
    assert set(rep.move_index.tolist()) == {-1, *range(len(ml.moves))}
    np.testing.assert_allclose(rep.joint_trajectory_deg[0], ml.home_joints_deg)
    assert -270 <= rep.j6_range_deg[0] < rep.j6_range_deg[1] <= 270
    assert set(rep.j6_range_by_workpiece) == {1, 2}
    # the samples are dense: no joint steps more than a few degrees anywhere
    assert np.max(np.abs(np.diff(rep.joint_trajectory_deg, axis=0))) <= 5.0


def test_a_tight_j6_limit_is_reported_naming_move_workpiece_and_joint() -> None:
    ml = _program()
    cfg = parse_config({"robot": {"joint_min_deg": [-180, -180, -225, -180, -180, -270],
                                  "joint_max_deg": [180, 180, 85, 180, 180, 60]}}, environ={})
    rep = check_program(ml, cfg)
    assert not rep.ok
    j6 = [p for p in rep.problems if p.kind == "joint_limit"]
    assert j6 and all(p.joint == 6 and p.limit_deg == (-270.0, 60.0) and p.value_deg > 60 for p in j6)
    assert all(p.workpiece in (1, 2) and 0 <= p.move_index < len(ml.moves) for p in j6)
    with pytest.raises(InfeasibleError) as ei:
        require_feasible(rep)
    assert ei.value.exit_code == EXIT_INFEASIBLE
    assert "on J6" in str(ei.value) and f"move {j6[0].move_index}" in str(ei.value)


def test_an_unreachable_target_is_reported_with_its_move() -> None:
    ml = _program()
    moves = list(ml.moves)
    k = next(i for i, m in enumerate(moves) if m.kind == "MoveL" and m.role == "weld")
    moves[k] = replace(moves[k], target=replace(moves[k].target, pos_mm=(1300.0, 0.0, 10.0)))
    cfg = parse_config({"workspace": {"x_mm": [0, 2000]}}, environ={})
    rep = check_program(replace(ml, moves=tuple(moves)), cfg)
    kinds = {(p.kind, p.move_index) for p in rep.problems}
    assert ("unreachable", k) in kinds
    assert "IK did not converge" in " ".join(str(p) for p in rep.problems)


def test_a_target_outside_the_workspace_box_is_reported() -> None:
    ml = _program()
    cfg = parse_config({"workspace": {"y_mm": [-800, 120]}}, environ={})  # workpiece 2 lies at y ~ 150
    rep = check_program(ml, cfg)
    ws = [p for p in rep.problems if p.kind == "workspace"]
    assert ws and all(p.workpiece == 2 for p in ws)
    assert "y =" in str(ws[0]) and "outside [-800, 120]" in str(ws[0])


def test_a_conf_that_leaves_the_range_or_disagrees_with_the_path_is_reported() -> None:
    # the approach MoveJ asks for J6 one turn further round: the controller would wind J6 past its limit
    ml = _program()
    m0 = ml.moves[0]
    c = m0.target.conf
    j6 = float(ml.extras["plan"][0]["j6_approach_deg"])
    turn = -4 if j6 < 0 else 4
    bumped = replace(m0, target=replace(m0.target, conf=(c[0], c[1], c[2] + turn, c[3])))
    rep = check_program(replace(ml, moves=(bumped, *ml.moves[1:])), CFG)
    lim = [p for p in rep.problems if p.kind == "joint_limit" and p.move_index == 0]
    assert lim and lim[0].joint == 6 and lim[0].value_deg == pytest.approx(j6 + 90 * turn, abs=1.0)
    # a MoveL whose conf names another J6 quadrant than the path reaches: ConfL would stop the robot
    k = next(i for i, m in enumerate(ml.moves) if m.kind == "MoveL" and m.role == "weld")
    mk = ml.moves[k]
    wrong = replace(mk, target=replace(mk.target, conf=(mk.target.conf[0], mk.target.conf[1],
                                                         mk.target.conf[2] + 2, mk.target.conf[3])))
    moves = list(ml.moves)
    moves[k] = wrong
    rep = check_program(replace(ml, moves=tuple(moves)), CFG)
    assert [(p.kind, p.move_index) for p in rep.problems] == [("conf", k)]


# --------------------------------------------------------------------------------------------- J6 planning
def _j6_ok(seam_fn, rz_list) -> None:  # type: ignore[no-untyped-def]
    s = seam_fn()
    pat = Pattern(tuple(WorkpiecePose(0.0, 140.0 * i - 140.0, rz) for i, rz in enumerate(rz_list)))
    out = plan_program(s, pat, CFG, MODEL)
    ml = assemble(s, out.parts, CFG)
    rep = check_program(ml, CFG, MODEL)
    assert rep.ok, [str(p) for p in rep.problems]
    assert rep.j6_range_deg[0] >= -270 and rep.j6_range_deg[1] <= 270
    # analytic rating first: rarely more than one full simulation per workpiece
    assert out.full_simulations <= 3 * len(rz_list)


@pytest.mark.parametrize("seam_fn", [square, slot])
def test_planning_keeps_j6_inside_for_copies_rotated_0_90_minus90_180(seam_fn) -> None:  # type: ignore[no-untyped-def]
    _j6_ok(seam_fn, [0.0, 90.0, -90.0])
    _j6_ok(seam_fn, [0.0, 180.0, 0.0])


def test_even_backwards_rule_is_kept_when_it_fits() -> None:
    # an open seam barely winds J6: the thesis rule (even workpieces backwards) always fits
    s = open_l()
    ml = planned_movelist(s, Pattern((WorkpiecePose(), WorkpiecePose(0, 120, 0), WorkpiecePose(0, -120, 0))),
                          CFG, MODEL)
    assert [p["reversed"] for p in ml.extras["plan"]] == [False, True, False]
    assert all(p["torch_turn_deg"] == 0.0 and p["start_segment"] == 0 for p in ml.extras["plan"])


def test_the_default_rule_alone_can_leave_the_range_and_planning_fixes_it() -> None:
    s = slot()
    pat = Pattern((WorkpiecePose(), WorkpiecePose(0.0, 150.0, 90.0), WorkpiecePose(0.0, -150.0, -90.0),
                   WorkpiecePose(0.0, 300.0, 180.0)))
    naive = check_program(build_program(s, pat, CFG, MODEL), CFG, MODEL)
    planned = check_program(planned_movelist(s, pat, CFG, MODEL), CFG, MODEL)
    assert planned.ok
    # the thesis rule plus the best J6 branch is not always enough for a full 360 deg winding
    assert naive.ok or any(p.joint == 6 for p in naive.problems)


@settings(max_examples=12, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(rz=st.floats(-180.0, 180.0), dx=st.floats(-40.0, 40.0), family=st.sampled_from(["square", "slot"]))
def test_planning_keeps_j6_inside_for_any_rotation(rz: float, dx: float, family: str) -> None:
    s = square() if family == "square" else slot()
    pat = Pattern((WorkpiecePose(), WorkpiecePose(dx, 150.0, rz)))
    rep = check_program(planned_movelist(s, pat, CFG, MODEL), CFG, MODEL)
    assert rep.ok, [str(p) for p in rep.problems]


@pytest.mark.parametrize("case", ["c001_slot", "c004_polygon", "c006_open"])
def test_analytic_j6_estimate_matches_the_simulation(case: str) -> None:
    # the planner rates plans by J6 ~ const - heading + J1 before simulating: it must be close to the truth
    from program_seams import bench_seam

    from smartweldd.pipeline.program import WorkpiecePlan, build_workpiece, home_joints

    s = bench_seam(case)
    for pose, plan in ((WorkpiecePose(), WorkpiecePlan()), (WorkpiecePose(0, 150, -90), WorkpiecePlan(True))):
        part = build_workpiece(s, pose, 1, plan, CFG, MODEL, home_joints(s, CFG))
        j6 = part.sim.q_deg[part.sim.move_index >= 1, 5]
        assert part.j6_est_range_deg[0] == pytest.approx(float(j6.min()), abs=8.0)
        assert part.j6_est_range_deg[1] == pytest.approx(float(j6.max()), abs=8.0)


def test_a_degenerate_movec_is_reported_not_raised() -> None:
    ml = _program()
    k = next(i for i, m in enumerate(ml.moves) if m.kind == "MoveL" and m.role == "weld")
    prev, m = ml.moves[k - 1], ml.moves[k]
    # via on the straight line from the previous target to this one: no circle through the three
    mid = tuple((a + b) / 2 for a, b in zip(prev.target.pos_mm, m.target.pos_mm, strict=True))
    bad = replace(m, kind="MoveC", via=replace(m.target, pos_mm=mid))
    rep = check_program(replace(ml, moves=(*ml.moves[:k], bad, *ml.moves[k + 1:])), CFG)
    assert [(p.kind, p.move_index) for p in rep.problems if p.kind == "unreachable"] == [("unreachable", k)]
    assert "collinear" in str(rep.problems[0])
