"""Seam + pattern -> move list: structure, arcs, corners, reversal, home, conf (issue 2 items 3-4)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from program_seams import bench_seam, open_l, seam_from_prims, slot, square

from smartweldd.config import Config, parse_config
from smartweldd.kinematics import angle_between_quats_deg, confdata, quat_from_matrix
from smartweldd.movelist import MoveList
from smartweldd.pipeline.feasibility import check_program
from smartweldd.pipeline.interpolate import conf_matches, move_poses, pose_from_robtarget
from smartweldd.pipeline.pattern import Pattern, WorkpiecePose
from smartweldd.pipeline.planning import planned_movelist
from smartweldd.pipeline.program import WorkpiecePlan, build_program
from smartweldd.pipeline.seam import tool_matrix_from_heading

CFG = Config()
MODEL = CFG.robot.model()


def _quat(h: float) -> np.ndarray:
    return quat_from_matrix(tool_matrix_from_heading(h))


def _same_orientation(quat_wxyz: tuple[float, ...], heading: float) -> bool:
    return float(angle_between_quats_deg(np.asarray(quat_wxyz), _quat(heading))) < 1e-6


def test_open_seam_structure() -> None:
    s = open_l()
    ml = build_program(s, Pattern.single(), CFG, MODEL)
    kinds = [(m.kind, m.role) for m in ml.moves]
    assert kinds == [("MoveJ", "approach"), ("MoveL", "approach"),
                     ("MoveL", "weld"), ("MoveJ", "weld"), ("MoveL", "weld"), ("MoveC", "weld"),
                     ("MoveL", "depart")]
    a, b, c = s.segments
    # approach: 50 mm above the first weld point, then down onto it (welding starts there)
    np.testing.assert_allclose(ml.moves[0].target.pos_mm, np.add(a.start_mm, (0, 0, 50)), atol=1e-9)
    np.testing.assert_allclose(ml.moves[1].target.pos_mm, a.start_mm, atol=1e-9)
    # one MoveL per line, target its end; the corner MoveJ sits at the corner with the NEXT heading
    np.testing.assert_allclose(ml.moves[2].target.pos_mm, a.end_mm, atol=1e-9)
    assert _same_orientation(ml.moves[2].target.quat_wxyz, a.heading_end_rad)
    np.testing.assert_allclose(ml.moves[3].target.pos_mm, a.end_mm, atol=1e-9)
    assert _same_orientation(ml.moves[3].target.quat_wxyz, b.heading_start_rad)
    np.testing.assert_allclose(ml.moves[4].target.pos_mm, b.end_mm, atol=1e-9)
    # the 90 deg arc is one MoveC ending at the arc's end; depart straight up by the same offset
    np.testing.assert_allclose(ml.moves[5].target.pos_mm, c.end_mm, atol=1e-9)
    np.testing.assert_allclose(ml.moves[6].target.pos_mm, np.add(c.end_mm, (0, 0, 50)), atol=1e-9)
    assert ml.direction is None and ml.speed_mm_s == s.speed_mm_s
    assert ml.home_joints_deg == CFG.robot.home_deg


@pytest.mark.parametrize("sweep_deg", [45.0, 90.0, 120.0, 180.0, 270.0, 359.0])
def test_arc_is_split_into_ceil_sweep_over_90_movec_with_via_on_the_fitted_circle(sweep_deg: float) -> None:
    c, r = (600.0, 0.0), 40.0
    prims = [{"type": "arc", "center": list(c), "radius": r, "a0": -1.0, "sweep": math.radians(sweep_deg)}]
    s = seam_from_prims(prims, 10.0, False)
    ml = build_program(s, Pattern.single(), CFG, MODEL)
    mc = [m for m in ml.moves if m.kind == "MoveC"]
    n = math.ceil(sweep_deg / 90.0 - 1e-9)
    assert len(mc) == n
    if sweep_deg >= 180.0:
        assert len(mc) >= 2
    start = np.asarray(s.segments[0].start_mm)
    for j, m in enumerate(mc):
        assert m.via is not None
        for p in (m.via.pos_mm, m.target.pos_mm):
            assert math.hypot(p[0] - c[0], p[1] - c[1]) == pytest.approx(r, abs=1e-9)
        # via at mid-piece on the side the seam went, target at the piece's end
        ang_via = math.atan2(m.via.pos_mm[1] - c[1], m.via.pos_mm[0] - c[0])
        want = -1.0 + math.radians(sweep_deg) * (j + 0.5) / n
        assert math.remainder(ang_via - want, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
    # the controller's circle through (start, via, end) is the fitted one, traversed the right way
    T = pose_from_robtarget(ml.moves[1].target)
    assert np.allclose(T[:3, 3], start)
    P = np.concatenate([move_poses(pose_from_robtarget(a.target) if i else T, m)
                        for i, (a, m) in enumerate(zip(ml.moves[1:], mc, strict=False))])
    d = np.hypot(P[:, 0, 3] - c[0], P[:, 1, 3] - c[1])
    assert np.max(np.abs(d - r)) < 1e-6


def test_slot_is_two_movel_and_two_movec_per_half_circle_without_corner_movej() -> None:
    ml = build_program(slot(), Pattern.single(), CFG, MODEL)
    weld = [m.kind for m in ml.moves if m.role == "weld"]
    assert weld == ["MoveL", "MoveC", "MoveC", "MoveL", "MoveC", "MoveC"]


def test_closed_square_has_a_movej_at_each_inner_corner_none_at_the_start() -> None:
    s = square()
    ml = build_program(s, Pattern.single(), CFG, MODEL)
    corners = [m for m in ml.moves if m.kind == "MoveJ" and m.role == "weld"]
    assert len(corners) == 3  # four corners, the one where the weld starts and ends needs none
    for m, seg in zip(corners, s.segments[:3], strict=True):
        np.testing.assert_allclose(m.target.pos_mm, seg.end_mm, atol=1e-9)
    assert ml.direction == "cw" and ml.home_joints_deg[5] == -180.0


def test_home_j6_follows_the_demonstrated_direction() -> None:
    ml = build_program(slot(), Pattern.single(), CFG, MODEL)  # ccw
    assert ml.direction == "ccw" and ml.home_joints_deg[5] == 180.0
    assert ml.home_joints_deg[:5] == CFG.robot.home_deg[:5]


def _weld_path(ml: MoveList, wp: int) -> np.ndarray:
    """TCP positions the controller passes through while welding workpiece wp (1 mm steps)."""
    moves = [m for m in ml.moves if m.workpiece == wp]
    pts = []
    prev = pose_from_robtarget(moves[1].target)  # welding starts at the approach MoveL's target
    pts.append(prev[None])
    for m in moves[2:]:
        if m.role != "weld":
            break
        if m.kind != "MoveJ":
            pts.append(move_poses(prev, m, 0.5, 1.0))
        prev = pose_from_robtarget(m.target)
    return np.concatenate(pts)[:, :3, 3]


def test_even_workpieces_are_welded_backwards_along_the_same_path() -> None:
    # two workpieces at the same place: workpiece 2 must run the same geometric path in reverse
    s = bench_seam("c001_slot")  # lines and half-circle arcs
    pat = Pattern((WorkpiecePose(), WorkpiecePose()))
    ml = build_program(s, pat, CFG, MODEL)
    fwd, bwd = _weld_path(ml, 1), _weld_path(ml, 2)
    np.testing.assert_allclose(fwd[0], bwd[-1], atol=1e-9)
    np.testing.assert_allclose(fwd[-1], bwd[0], atol=1e-9)
    # every point of one lies on the other (sampled at 0.5 mm: within 0.05 mm of the chords)
    d = np.min(np.linalg.norm(bwd[:, None, :] - fwd[None, :, :], axis=2), axis=1)
    assert d.max() < 0.3
    # MoveC via and end points reassigned: each backward via is on the same circle as a forward via
    fwd_c = [m for m in ml.moves if m.workpiece == 1 and m.kind == "MoveC"]
    bwd_c = [m for m in ml.moves if m.workpiece == 2 and m.kind == "MoveC"]
    assert len(fwd_c) == len(bwd_c)
    vb = np.array([m.via.pos_mm for m in bwd_c if m.via is not None])
    vf = np.array([m.via.pos_mm for m in reversed(fwd_c) if m.via is not None])
    np.testing.assert_allclose(vb, vf, atol=1e-9)
    assert ml.extras["plan"][1]["reversed"] is True and ml.extras["plan"][0]["reversed"] is False


def test_reversed_square_keeps_corner_movej_at_the_corners() -> None:
    s = square()
    pat = Pattern((WorkpiecePose(), WorkpiecePose(0.0, 150.0, 0.0)))
    ml = build_program(s, pat, CFG, MODEL)
    c1 = {tuple(np.round(m.target.pos_mm, 6)) for m in ml.moves if m.workpiece == 1 and m.kind == "MoveJ"
          and m.role == "weld"}
    c2 = {tuple(np.round(np.subtract(m.target.pos_mm, (0, 150, 0)), 6)) for m in ml.moves
          if m.workpiece == 2 and m.kind == "MoveJ" and m.role == "weld"}
    assert len(c1) == len(c2) == 3
    corners = {tuple(np.round(g.start_mm, 6)) for g in s.segments}
    assert c1 <= corners and c2 <= corners


def test_pattern_copies_are_placed_by_the_pattern() -> None:
    s = open_l()
    pose = WorkpiecePose(10.0, 120.0, 90.0)
    ml = build_program(s, Pattern((WorkpiecePose(), pose)), CFG, MODEL,
                       plans=[WorkpiecePlan(), WorkpiecePlan()])  # both forward
    m1 = [m for m in ml.moves if m.workpiece == 1]
    m2 = [m for m in ml.moves if m.workpiece == 2]
    for a, b in zip(m1, m2, strict=True):
        np.testing.assert_allclose(b.target.pos_mm, pose.transform_points(np.asarray(a.target.pos_mm),
                                                                          s.origin_mm), atol=1e-9)


def test_conf_of_every_target_is_the_one_the_simulation_reaches() -> None:
    s = square()
    pat = Pattern((WorkpiecePose(), WorkpiecePose(0.0, 160.0, 90.0)))
    ml = planned_movelist(s, pat, CFG, MODEL)
    rep = check_program(ml, CFG, MODEL)
    assert rep.ok, [str(p) for p in rep.problems]
    reached = confdata(rep.target_q_deg, MODEL)
    for k, m in enumerate(ml.moves):
        assert conf_matches(rep.target_q_deg[k], m.target.conf), (k, m.target.conf, rep.target_q_deg[k])
        assert m.target.conf[3] == reached[k, 3]  # the arm configuration (cfx) too
        if m.via is not None:
            assert conf_matches(rep.via_q_deg[k], m.via.conf)
    # the approach MoveJ's conf carries the J6 branch recorded in the plan
    for p in ml.extras["plan"]:
        first = next(m for m in ml.moves if m.workpiece == p["workpiece"])
        assert first.target.conf[2] == p["j6_branch"]


def test_speed_outside_the_limits_is_an_error_not_clamped() -> None:
    s = open_l()
    slow = type(s)(**{**s.__dict__, "speed_mm_s": 0.1})
    ml = build_program(slow, Pattern.single(), CFG, MODEL)
    assert ml.speed_mm_s == 0.1  # not silently clamped
    rep = check_program(ml, CFG, MODEL)
    assert [p.kind for p in rep.problems] == ["speed"]


def test_approach_offset_comes_from_config() -> None:
    cfg = parse_config({"pipeline": {"approach_offset_mm": 80.0}}, environ={})
    s = open_l()
    ml = build_program(s, Pattern.single(), cfg, MODEL)
    assert ml.moves[0].target.pos_mm[2] == pytest.approx(s.segments[0].start_mm[2] + 80.0)
    assert ml.moves[-1].target.pos_mm[2] == pytest.approx(s.segments[-1].end_mm[2] + 80.0)


def test_json_round_trip_keeps_moves_and_plan() -> None:
    ml = build_program(slot(), Pattern((WorkpiecePose(), WorkpiecePose(0, 150, 0))), CFG, MODEL)
    back = MoveList.from_dict(ml.to_dict())
    assert back.moves == ml.moves
    assert back.extras["plan"] == ml.extras["plan"]
    assert back.to_dict()["moves"][0]["code"] == 3
