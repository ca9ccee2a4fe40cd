"""Pattern transforms (thesis 4.1), reversal (4.2), start rotation and the pattern file."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest
from program_seams import open_l, slot, square

from smartweldd.adapters.pattern_io import load_pattern
from smartweldd.errors import PatternError
from smartweldd.kinematics import angle_between_quats_deg, quat_from_matrix
from smartweldd.movelist import Move, RobTarget
from smartweldd.pipeline.pattern import Pattern, WorkpiecePose, reverse_seam, rotate_seam_start
from smartweldd.pipeline.seam import Seam, tool_matrix_from_heading


def _rt(p: tuple[float, float, float], h: float) -> RobTarget:
    q = quat_from_matrix(tool_matrix_from_heading(h))
    return RobTarget(p, tuple(float(x) for x in q))  # type: ignore[arg-type]


def test_point_and_heading_under_rz90_have_the_known_answer() -> None:
    # W1 origin (600, 0, 10); a point 10 mm along +x of it, torch heading 0 (tool x along base +x).
    # Rotating by +90 deg about the origin puts it 10 mm along +y; then the (5, 20) shift.
    pose = WorkpiecePose(x_mm=5.0, y_mm=20.0, rz_deg=90.0)
    t = pose.transform_robtarget(_rt((610.0, 0.0, 10.0), 0.0), (600.0, 0.0, 10.0))
    np.testing.assert_allclose(t.pos_mm, (605.0, 30.0, 10.0), atol=1e-9)
    # the heading turns by rz: tool x now along base +y, tool z still down
    want = quat_from_matrix(tool_matrix_from_heading(math.pi / 2))
    assert float(angle_between_quats_deg(np.asarray(t.quat_wxyz), want)) < 1e-6


def test_via_points_are_transformed_too() -> None:
    pose = WorkpiecePose(x_mm=0.0, y_mm=100.0, rz_deg=180.0)
    m = Move("MoveC", "weld", 1, _rt((620.0, 0.0, 5.0), 0.3), via=_rt((610.0, 10.0, 5.0), 0.1))
    out = pose.transform_move(m, (600.0, 0.0, 5.0))
    assert out.via is not None
    np.testing.assert_allclose(out.via.pos_mm, (590.0, 90.0, 5.0), atol=1e-9)
    np.testing.assert_allclose(out.target.pos_mm, (580.0, 100.0, 5.0), atol=1e-9)


def test_transform_seam_matches_transforming_its_points() -> None:
    s = slot()
    pose = WorkpiecePose(30.0, -40.0, -90.0)
    t = pose.transform_seam(s)
    for a, b in zip(s.segments, t.segments, strict=True):
        f = np.linspace(0, 1, 7)
        want = pose.transform_points(a.point_at(f), s.origin_mm)
        np.testing.assert_allclose(b.point_at(f), want, atol=1e-9)
        assert b.heading_start_rad == pytest.approx(a.heading_start_rad - math.pi / 2)
    assert t.origin_mm == pytest.approx(tuple(pose.transform_points(np.asarray(s.origin_mm), s.origin_mm)))


def _path(seam: Seam, n: int = 50) -> np.ndarray:
    return np.concatenate([g.point_at(np.linspace(0, 1, n)) for g in seam.segments])


def test_reversal_is_the_same_path_backwards() -> None:
    for s in (slot(), square(), open_l()):
        r = reverse_seam(s)
        np.testing.assert_allclose(_path(r), _path(s)[::-1], atol=1e-9)
        # the torch stands the same way at every point: headings read backwards
        hs = np.concatenate([g.heading_at(np.linspace(0, 1, 50)) for g in s.segments])
        hr = np.concatenate([g.heading_at(np.linspace(0, 1, 50)) for g in r.segments])
        np.testing.assert_allclose(hr, hs[::-1], atol=1e-12)
        for a, b in zip(s.segments, reversed(r.segments), strict=True):
            if a.kind == "arc":
                assert b.sweep_rad == pytest.approx(-a.sweep_rad)  # type: ignore[operator]
        assert reverse_seam(r).segments == s.segments
    assert reverse_seam(slot()).direction == "cw"


def test_reversal_keeps_corners_at_their_junctions() -> None:
    s = open_l()  # corner between line 0 and line 1 only
    r = reverse_seam(s)
    corner_pts = [s.segments[i].end_mm for i, c in enumerate(s.corner_after) if c]
    rev_pts = [r.segments[i].end_mm for i, c in enumerate(r.corner_after) if c]
    assert corner_pts == rev_pts
    # closed: a square with one corner flag cleared keeps that junction smooth when reversed
    q = square()
    q = Seam(q.segments, (True, False, True, True), q.closed, q.direction, q.z_mm, q.speed_mm_s,
             q.heading_rel_rad, q.origin_mm, q.q_start_deg)
    rq = reverse_seam(q)
    n = len(q.segments)
    flags = {q.segments[i].end_mm: q.corner_after[i] for i in range(n)}
    assert {rq.segments[i].end_mm: rq.corner_after[i] for i in range(n)} == flags


def test_rotating_the_start_keeps_path_and_continuous_headings() -> None:
    s = square()
    r = rotate_seam_start(s, 2)
    assert r.segments[0].start_mm == s.segments[2].start_mm
    assert r.corner_after == s.corner_after[2:] + s.corner_after[:2]
    # headings stay unwrapped: still one full turn from start to end, in the same sense
    total_s = s.segments[-1].heading_end_rad - s.segments[0].heading_start_rad
    total_r = r.segments[-1].heading_end_rad - r.segments[0].heading_start_rad
    assert total_r == pytest.approx(total_s)
    steps = [r.segments[i + 1].heading_start_rad - r.segments[i].heading_end_rad for i in range(3)]
    assert all(abs(d) <= math.pi for d in steps)
    with pytest.raises(ValueError):
        rotate_seam_start(open_l(), 1)


def test_default_pattern_is_one_workpiece_at_identity() -> None:
    p = load_pattern(None)
    assert p.workpieces == (WorkpiecePose(0.0, 0.0, 0.0),)
    assert Pattern.single() == p


def test_load_bench_pattern(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from program_seams import BENCH

    p = load_pattern(BENCH / "c001_slot" / "pattern.json")
    assert len(p.workpieces) == 3
    assert p.workpieces[1].rz_deg == -90.0
    path = tmp_path / "p.json"
    path.write_text(json.dumps(p.to_dict()))
    assert load_pattern(path) == p


@pytest.mark.parametrize(("text", "needle"), [
    ('{"workpieces": []}', "workpieces"),
    ('{"workpiece": [{"x_mm": 0}]}', "workpiece"),
    ('{"workpieces": [{"x_mm": 0}, {"x_mm": 1, "rz_deg": "ninety"}]}', "workpieces[1].rz_deg"),
    ('{"workpieces": [{"x_mm": 0}, {"x_mm": 1, "rz": 90}]}', "workpieces[1].rz"),
    ('{"workpieces": [3]}', "workpieces[0]"),
    ('{"workpieces": [{"x_mm": NaN}]}', "workpieces[0].x_mm"),
    ('{"workpieces": [\n{"x_mm": 0},\n}', ":3"),
])
def test_bad_pattern_files_name_the_file_and_key(tmp_path, text: str, needle: str) -> None:
    path = tmp_path / "bad.json"
    path.write_text(text)
    with pytest.raises(PatternError) as ei:
        load_pattern(path)
    assert str(path) in str(ei.value)
    assert needle in str(ei.value)
    assert ei.value.exit_code == 2


def test_missing_pattern_file(tmp_path) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(PatternError, match="cannot read pattern"):
        load_pattern(tmp_path / "nope.json")


def test_moving_the_start_joins_a_side_the_demonstration_split() -> None:
    # a closed square demonstrated from the middle of its first side: five segments, the last and the first
    # being collinear halves with a smooth closing junction
    s = square()
    a = s.segments[0]
    mid = tuple((np.asarray(a.start_mm) + np.asarray(a.end_mm)) / 2)
    first = replace(a, start_mm=mid)
    last = replace(a, end_mm=mid, heading_start_rad=a.heading_start_rad - 2 * math.pi,
                   heading_end_rad=a.heading_end_rad - 2 * math.pi)
    segs = (first, *s.segments[1:], last)
    # shift headings so they stay continuous from the new first segment on
    split = Seam(segs, (True, True, True, True, False), True, s.direction, s.z_mm, s.speed_mm_s,
                 s.heading_rel_rad, mid, s.q_start_deg)  # type: ignore[arg-type]
    r = rotate_seam_start(split, 2)
    assert len(r.segments) == 4  # one MoveL per side again
    assert r.segments[0].start_mm == s.segments[2].start_mm
    whole = [g for g in r.segments if np.allclose(g.start_mm, a.start_mm)]
    assert len(whole) == 1 and np.allclose(whole[0].end_mm, a.end_mm)
    assert r.corner_after == (True, True, True, True)
    # starting at the start of the last half is starting at the joined side's corner
    r4 = rotate_seam_start(split, 4)
    assert len(r4.segments) == 4 and np.allclose(r4.segments[0].start_mm, a.start_mm)
