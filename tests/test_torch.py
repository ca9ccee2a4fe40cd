"""Torch angles in the seam frame: the frame maths, the per-primitive fit, and the program with a tipped torch."""

from __future__ import annotations

import math

import numpy as np
import pytest
from program_seams import open_l, slot, square

from smartweldd.config import parse_config
from smartweldd.kinematics import matrix_from_quat, rot_z
from smartweldd.pipeline.feasibility import check_program
from smartweldd.pipeline.pattern import Pattern, WorkpiecePose
from smartweldd.pipeline.program import WorkpiecePlan, build_program
from smartweldd.pipeline.seam import Seam, tool_matrix_from_heading
from smartweldd.pipeline.torch import angles_from_tool, fit_angles, tool_matrix, torch_axis, with_angles
from smartweldd.sim.operator import smooth_noise

RNG = np.random.default_rng(20261218)


def test_zero_angles_are_the_vertical_torch_bit_for_bit() -> None:
    h = RNG.uniform(-10, 10, 50)
    t = RNG.uniform(-4, 4, 50)
    assert np.array_equal(tool_matrix(h, t, 0.0, 0.0), tool_matrix_from_heading(h))


def test_angles_round_trip_and_the_heading_is_kept() -> None:
    n = 400
    h, t = RNG.uniform(-7, 7, n), RNG.uniform(-7, 7, n)
    w, p = np.radians(RNG.uniform(-70, 70, n)), np.radians(RNG.uniform(-40, 40, n))
    R = tool_matrix(h, t, w, p)
    # a proper rotation whose z is minus the torch axis
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    np.testing.assert_allclose(-R[:, :, 2], torch_axis(t, w, p), atol=1e-12)
    w2, p2 = angles_from_tool(R, t)
    np.testing.assert_allclose(w2, w, atol=1e-10)
    np.testing.assert_allclose(p2, p, atol=1e-10)
    # tool x projected on the table is the heading, as filtering.tool_path measures it
    dh = np.arctan2(R[:, 1, 0], R[:, 0, 0]) - h
    np.testing.assert_allclose(np.angle(np.exp(1j * dh)), 0.0, atol=1e-10)


def test_push_tips_the_body_behind_the_tip_and_positive_work_to_the_left() -> None:
    a = torch_axis(0.0, 0.0, math.radians(10))  # travel along +x, push 10 deg
    assert a[0] < 0 and abs(a[1]) < 1e-12
    a = torch_axis(0.0, math.radians(45), 0.0)  # work 45 deg: body towards +y (left of +x travel)
    assert a[1] > 0 and a[2] == pytest.approx(math.cos(math.radians(45)))


def test_a_copy_rotated_about_z_has_the_same_angles_in_its_seam_frame() -> None:
    n = 100
    h, t = RNG.uniform(-3, 3, n), RNG.uniform(-3, 3, n)
    w, p = np.radians(RNG.uniform(30, 60, n)), np.radians(RNG.uniform(-15, 15, n))
    rz = 1.234
    R = rot_z(rz) @ tool_matrix(h, t, w, p)  # what pattern.transform_robtarget does to the orientation
    w2, p2 = angles_from_tool(R, t + rz)
    np.testing.assert_allclose(w2, w, atol=1e-10)
    np.testing.assert_allclose(p2, p, atol=1e-10)


def _samples(seam: Seam, angles: list[tuple[float, float]], wobble_deg: float,
             rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """An operator's poses along the seam: 0.08 mm steps (8 mm/s at 100 Hz), 0.3 mm wander, the angles
    blended over 3 mm at each junction, a slow wobble on both."""
    pos, tan, s_all, head = [], [], [], []
    s0 = 0.0
    for sg in seam.segments:
        f = np.linspace(0.0, 1.0, max(3, int(sg.length_mm / 0.08)))
        pos.append(sg.point_at(f))
        tan.append(sg.tangent_at(f))
        head.append(sg.heading_at(f))
        s_all.append(s0 + f * sg.length_mm)
        s0 += sg.length_mm
    P, T, S, H = (np.concatenate(x) for x in (pos, tan, s_all, head))
    ends = np.cumsum([sg.length_mm for sg in seam.segments])
    w = np.full(len(S), angles[0][0])
    p = np.full(len(S), angles[0][1])
    for i in range(1, len(angles)):
        x = np.clip((S - ends[i - 1] + 3.0) / 6.0, 0.0, 1.0)
        w += x * (angles[i][0] - angles[i - 1][0])
        p += x * (angles[i][1] - angles[i - 1][1])
    n = len(S)
    wob = math.radians(wobble_deg) * smooth_noise(rng, n, 0.01, 0.2, 2)
    P = P + 0.3 * smooth_noise(rng, n, 0.01, 0.25, 3) * np.array([1.0, 1.0, 0.5])
    return P, tool_matrix(H, T, w + wob[:, 0], p + wob[:, 1])


def test_fitted_angles_are_within_3_deg_on_95_percent_of_primitives() -> None:
    cfg = parse_config({"torch": {"mode": "demonstrated"}}, environ={})
    errors = []
    for k in range(30):
        rng = np.random.default_rng(k)
        seam = (open_l, square, slot)[k % 3]()
        side = rng.choice([-1.0, 1.0])
        angles = [(side * math.radians(rng.uniform(30, 60)), math.radians(rng.uniform(-15, 15)))
                  for _ in seam.segments]
        P, R = _samples(seam, angles, wobble_deg=(0.8, 1.2, 1.8)[k % 3], rng=rng)
        fits = fit_angles(seam, P, R, cfg.torch)
        for f, (w, p) in zip(fits, angles, strict=True):
            # travel angles within snap_deg (2.5) of 0 snap to vertical: their error is at most that
            errors.append(max(abs(math.degrees(f.work_rad - w)), abs(math.degrees(f.push_rad - p))))
    errors_a = np.asarray(errors)
    within = float(np.mean(errors_a <= 3.0))
    assert within >= 0.95, f"{within:.1%} of {len(errors)} primitives within 3 deg"


def test_wobble_about_the_nominal_snaps_to_it_and_deliberate_angles_are_kept() -> None:
    cfg = parse_config({"torch": {"mode": "demonstrated", "work_angle_deg": 45.0,
                                  "travel_angle_deg": 10.0, "travel": "drag"}}, environ={})
    seam = open_l()
    nominal = (math.radians(45.0), math.radians(-10.0))
    deliberate = (math.radians(60.0), math.radians(-10.0))
    angles = [nominal, deliberate, (nominal[0] + math.radians(1.5), nominal[1] - math.radians(1.0))]
    P, R = _samples(seam, angles, 1.2, np.random.default_rng(3))
    fits = fit_angles(seam, P, R, cfg.torch)
    assert (fits[0].work_rad, fits[0].push_rad) == nominal
    assert abs(math.degrees(fits[1].work_rad) - 60.0) < 2.0 and not fits[1].snapped_work
    assert fits[1].push_rad == nominal[1]
    assert (fits[2].work_rad, fits[2].push_rad) == nominal


def _seam_angles(ml, wp: int) -> list[tuple[float, float]]:
    """(work, push) deg of every weld target of workpiece ``wp``, in the frame of its travel direction."""
    moves = [m for m in ml.moves if m.workpiece == wp and m.role == "weld" and m.kind == "MoveL"]
    out = []
    prev = None
    for m in moves:
        p = np.asarray(m.target.pos_mm)
        if prev is not None and np.linalg.norm(p - prev) > 1.0:
            t = math.atan2(p[1] - prev[1], p[0] - prev[0])
            R = matrix_from_quat(np.asarray(m.target.quat_wxyz))
            w, pu = angles_from_tool(R[None], np.array([t]))
            out.append((math.degrees(w[0]), math.degrees(pu[0])))
        prev = p
    return out


def test_fixed_angles_replicate_on_rotated_and_reversed_copies() -> None:
    cfg = parse_config({"torch": {"mode": "fixed", "work_angle_deg": 40.0, "travel_angle_deg": 10.0}},
                       environ={})
    seam = with_angles(square(), [(math.radians(40.0), math.radians(10.0))] * len(square().segments))
    pattern = Pattern((WorkpiecePose(), WorkpiecePose(0.0, 0.0, 90.0)))
    ml = build_program(seam, pattern, cfg, plans=[WorkpiecePlan(), WorkpiecePlan(reversed=True)])
    a1, a2 = _seam_angles(ml, 1), _seam_angles(ml, 2)
    assert a1 and a2
    for w, p in a1:
        assert w == pytest.approx(40.0, abs=1e-6) and p == pytest.approx(10.0, abs=1e-6)
    # welded backwards on the rotated copy: the body leans to the same side of the joint (the left of the
    # travel becomes the right), and a push is still a push
    for w, p in a2:
        assert w == pytest.approx(-40.0, abs=1e-6) and p == pytest.approx(10.0, abs=1e-6)


def test_the_check_covers_the_tipped_torch_and_names_move_and_joint() -> None:
    cfg = parse_config({"torch": {"mode": "fixed", "work_angle_deg": 45.0}}, environ={})
    base = open_l()
    ml = build_program(with_angles(base, [(math.radians(45.0), 0.0)] * 3), Pattern.single(), cfg)
    report = check_program(ml, cfg, cfg.robot.model())
    if not report.ok:
        assert all(p.move_index >= 0 for p in report.problems)
    # a torch tipped towards the table past the robot's reach is refused with the move and joint named
    steep = build_program(with_angles(base, [(math.radians(70.0), math.radians(30.0))] * 3), Pattern.single(),
                          cfg)
    bad = check_program(steep, cfg, cfg.robot.model())
    assert not bad.ok
    assert all(p.move_index >= 0 for p in bad.problems)
    assert all(p.joint is not None for p in bad.problems if p.kind == "joint_limit")
    print([str(p) for p in bad.problems][:3])


def test_the_tipped_operator_holds_the_planned_angles_and_keeps_the_heading() -> None:
    from smartweldd.sim.seams import prim_tangent, sample_prims
    from smartweldd.sim.torch_demo import TorchDemo, tipped_poses

    prims = [{"type": "line", "p0": [560.0, -40.0], "p1": [620.0, -40.0]},
             {"type": "line", "p0": [620.0, -40.0], "p1": [620.0, 30.0]}]
    xy = sample_prims(prims, 0.1)
    n = len(xy)
    tang = np.where(xy[:, 1] > -39.99, math.pi / 2, 0.0)
    T = np.zeros((n, 4, 4))
    T[:, :3, :3] = tool_matrix_from_heading(tang - math.pi / 2)
    T[:, :2, 3] = xy
    T[:, 2, 3] = 10.0
    T[:, 3, 3] = 1.0
    plan = TorchDemo((45.0, -35.0), (10.0, -5.0), 0.0)
    Tt = tipped_poses(T, 0.01, prims, plan, np.random.default_rng(0))
    np.testing.assert_allclose(Tt[:, :3, 3], T[:, :3, 3])
    h0 = np.arctan2(T[:, 1, 0], T[:, 0, 0])
    h1 = np.arctan2(Tt[:, 1, 0], Tt[:, 0, 0])
    np.testing.assert_allclose(np.angle(np.exp(1j * (h1 - h0))), 0.0, atol=1e-9)
    # away from the corner (the operator turns the torch over +-3 mm there) the angles are the plan's
    for k, (lo, hi) in enumerate(((0.0, 50.0), (70.0, 130.0))):
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])
        sel = (s > lo) & (s < hi)
        t = prim_tangent(prims[k], np.zeros(int(sel.sum())))
        w, p = angles_from_tool(Tt[sel, :3, :3], t)
        np.testing.assert_allclose(np.degrees(w), plan.work_deg[k], atol=1e-6)
        np.testing.assert_allclose(np.degrees(p), plan.push_deg[k], atol=1e-6)


def test_the_whole_chain_keeps_a_demonstrated_angle_on_the_program_and_its_rotated_copy() -> None:
    """One simulated tipped lead-through through process(): the program's robtargets hold the operator's
    angles within 3 deg on the demonstrated workpiece and on the copy turned by 90 deg (docs/welding.md has
    the 76-program table from ``python -m smartweldd.sim.torch_accuracy``)."""
    from smartweldd.sim.torch_accuracy import run_case

    r = run_case("open", 2, "expert", "B", "rot90")
    assert r.infeasible is None
    assert {wp for wp, _seg in r.errors} == {1, 2}
    assert max(r.errors.values()) <= 3.0, r.errors
