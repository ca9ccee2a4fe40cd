"""The whole extraction on constructed demonstrations (Cartesian path -> IK -> joints) and on the fixtures."""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import numpy as np
import pytest

from smartweldd.adapters.recording_io import load_csv
from smartweldd.config import Config
from smartweldd.errors import ProcessingError
from smartweldd.kinematics import ik, ik_path
from smartweldd.pipeline.extract import extract_seam
from smartweldd.pipeline.recording import Recording, validate_recording
from smartweldd.pipeline.seam import Seam, tool_matrix_from_heading

CFG = Config()
MODEL = CFG.robot.model()
DATA = Path(__file__).parent / "data" / "bench"
PUBLIC = Path(__file__).parents[2] / "shared" / "bench-public"


# --------------------------------------------------------------------------------------- synthetic operator
def _dense(prims: list[tuple], step: float = 0.05) -> tuple[np.ndarray, np.ndarray, list[float], list[float]]:
    """Points (M, 2) and unwrapped tangent angles (M,) along the prims; arc length of each junction; turns."""
    pts, tans, ends, turns = [], [], [], []
    s_total, prev_end_tan = 0.0, None
    for p in prims:
        if p[0] == "line":
            a, b = np.asarray(p[1], float), np.asarray(p[2], float)
            L = float(np.linalg.norm(b - a))
            u = np.linspace(0, 1, max(2, int(L / step)))
            P = a + u[:, None] * (b - a)
            t0 = math.atan2(b[1] - a[1], b[0] - a[0])
            T = np.full(len(u), t0)
        else:
            _, c, r, a0, sw = p
            L = abs(r * sw)
            ang = a0 + np.linspace(0, sw, max(2, int(L / step)))
            P = np.stack([c[0] + r * np.cos(ang), c[1] + r * np.sin(ang)], axis=1)
            T = ang + math.copysign(math.pi / 2, sw)
        if prev_end_tan is not None:
            turn = math.remainder(T[0] - prev_end_tan, 2 * math.pi)
            turns.append(turn)
            T = T - T[0] + prev_end_tan + turn
        pts.append(P)
        tans.append(T)
        prev_end_tan = float(T[-1])
        s_total += L
        ends.append(s_total)
    return np.vstack(pts), np.concatenate(tans), ends, turns


def synth(prims: list[tuple], *, v: float = 8.0, rate: float = 100.0, rel: float = -math.pi / 2,
          z: float = 20.0, corner_dwell_s: float = 1.5, wander_mm: float = 0.0, seed: int = 0,
          dwell_offset_mm: float = 0.0) -> Recording:
    """A demonstration: 1 s still on the first point, travel at v, dwell + re-orient at corners >= 30 deg,
    1 s still at the end; heading = tangent + rel; optional slow wander; joints by IK."""
    P, T, ends, turns = _dense(prims)
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(P, axis=0).T))])
    corner_s = [e for e, tr in zip(ends[:-1], turns, strict=True) if abs(tr) >= math.radians(30)]
    # timeline: knots of (t, s) with dwells inserted; the heading turns during each corner dwell
    knots_t, knots_s, t = [0.0, 1.0], [0.0, 0.0], 1.0
    for cs in [*corner_s, s[-1]]:
        t += (cs - knots_s[-1]) / v
        knots_t.append(t)
        knots_s.append(cs)
        t += corner_dwell_s if cs != s[-1] else 1.0
        knots_t.append(t)
        knots_s.append(cs)
    ts = np.arange(0.0, knots_t[-1], 1.0 / rate)
    ss = np.interp(ts, knots_t, knots_s)
    xy = np.stack([np.interp(ss, s, P[:, 0]), np.interp(ss, s, P[:, 1])], axis=1)
    tan = np.interp(ss, s, T)
    for cs in corner_s:  # re-orientation inside the dwell: smoothstep from incoming to outgoing tangent
        k = int(np.searchsorted(s, cs))
        a_in, a_out = T[max(k - 1, 0)], T[min(k + 1, len(T) - 1)]
        still = np.flatnonzero(np.abs(ss - cs) < 1e-9)
        w = np.linspace(0, 1, len(still))
        tan[still] = a_in + (3 * w**2 - 2 * w**3) * (a_out - a_in)
        xy[still] += dwell_offset_mm * np.array([0.6, 0.8])
    if wander_mm:
        rng = np.random.default_rng(seed)
        ph = rng.uniform(0, 2 * np.pi, 4)
        xy = xy + wander_mm * np.stack([np.sin(0.9 * ts + ph[0]) * np.sin(0.37 * ts + ph[1]),
                                        np.sin(0.8 * ts + ph[2]) * np.sin(0.41 * ts + ph[3])], axis=1)
    Tm = np.zeros((len(ts), 4, 4))
    Tm[:, :3, :3] = tool_matrix_from_heading(tan + rel)
    Tm[:, :3, 3] = np.column_stack([xy, np.full(len(ts), z)])
    Tm[:, 3, 3] = 1.0
    q0 = ik(Tm[0], np.array([0.0, 20.0, 45.0, 0.0, 25.0, math.degrees(tan[0] + rel)]), MODEL)
    assert bool(q0.ok[0])
    sol = ik_path(Tm, q0.q_deg, MODEL)
    assert sol.ok.all()
    return validate_recording(ts, sol.q_deg)


def _dist_to(prims: list[tuple], P: np.ndarray) -> np.ndarray:
    """Distance of points P (M, 2) to the nearest of the finite primitives."""
    out = np.full(len(P), np.inf)
    for p in prims:
        if p[0] == "line":
            a, b = np.asarray(p[1], float), np.asarray(p[2], float)
            ab = b - a
            u = np.clip((P - a) @ ab / (ab @ ab), 0, 1)
            d = np.hypot(*(P - a - u[:, None] * ab).T)
        else:
            _, c, r, a0, sw = p
            ang = np.arctan2(P[:, 1] - c[1], P[:, 0] - c[0])
            rel = np.mod((ang - a0) * np.sign(sw), 2 * np.pi)  # progress along the sweep
            inside = rel <= abs(sw)
            e0 = np.asarray(c) + r * np.array([math.cos(a0), math.sin(a0)])
            e1 = np.asarray(c) + r * np.array([math.cos(a0 + sw), math.sin(a0 + sw)])
            d_end = np.minimum(np.hypot(*(P - e0).T), np.hypot(*(P - e1).T))
            d = np.where(inside, np.abs(np.hypot(P[:, 0] - c[0], P[:, 1] - c[1]) - r), d_end)
        out = np.minimum(out, d)
    return out


def _as_prims(seam: Seam) -> list[tuple]:
    out: list[tuple] = []
    for sg in seam.segments:
        if sg.kind == "line":
            out.append(("line", np.asarray(sg.start_mm[:2]), np.asarray(sg.end_mm[:2])))
        else:
            assert sg.center_mm is not None and sg.sweep_rad is not None
            c = np.asarray(sg.center_mm[:2])
            a0 = math.atan2(sg.start_mm[1] - c[1], sg.start_mm[0] - c[0])
            out.append(("arc", c, sg.radius_mm, a0, sg.sweep_rad))
    return out


def max_dev(seam: Seam, prims: list[tuple]) -> float:
    """Largest distance of the extracted path from the true path and of the true path from ours (coverage)."""
    ours = np.vstack([sg.point_at(np.linspace(0, 1, max(20, int(sg.length_mm * 4))))[:, :2]
                      for sg in seam.segments])
    true = _dense(prims, 0.25)[0]
    return float(max(_dist_to(prims, ours).max(), _dist_to(_as_prims(seam), true).max()))


def kinds(seam: Seam) -> str:
    return "".join("L" if s.kind == "line" else "A" for s in seam.segments)


# ---------------------------------------------------------------------------------------------- synthetic
def _rounded_rect(cx: float, cy: float, w: float, h: float, r: float, rot: float) -> list[tuple]:
    """Closed ccw rounded rectangle rotated by rot, starting at the start of the bottom side."""
    R = np.array([[math.cos(rot), -math.sin(rot)], [math.sin(rot), math.cos(rot)]])
    c = np.array([cx, cy])

    def P(x: float, y: float) -> np.ndarray:
        return c + R @ np.array([x, y])

    hw, hh = w / 2, h / 2
    out: list[tuple] = []
    corners = [(hw - r, -hh + r), (hw - r, hh - r), (-hw + r, hh - r), (-hw + r, -hh + r)]
    sides = [((-hw + r, -hh), (hw - r, -hh)), ((hw, -hh + r), (hw, hh - r)), ((hw - r, hh), (-hw + r, hh)),
             ((-hw, hh - r), (-hw, -hh + r))]
    for k in range(4):
        out.append(("line", P(*sides[k][0]), P(*sides[k][1])))
        cc = P(*corners[k])
        out.append(("arc", cc, r, -math.pi / 2 + k * math.pi / 2 + rot, math.pi / 2))
    return out


def test_closed_rounded_rectangle_heading_crosses_pi() -> None:
    # rotated so the travel direction (and the heading, tangent - 90 deg) sweeps through +-pi several times
    prims = _rounded_rect(560.0, 20.0, 110.0, 70.0, 15.0, rot=2.6)
    rec = synth(prims, v=9.0, rate=100.0)
    seam = extract_seam(rec, CFG.pipeline, MODEL)
    assert kinds(seam) == "LALALALA"
    assert seam.closed and seam.direction == "ccw"
    assert not any(seam.corner_after)  # every junction is tangent
    assert max_dev(seam, prims) < 0.15
    for sg in seam.segments:
        if sg.kind == "arc":
            assert sg.radius_mm == pytest.approx(15.0, abs=0.1)
            assert sg.sweep_rad == pytest.approx(math.pi / 2, abs=0.02)
    assert math.degrees(seam.heading_rel_rad) == pytest.approx(-90.0, abs=0.5)
    assert seam.speed_mm_s == pytest.approx(9.0, rel=0.02)
    assert seam.z_mm == pytest.approx(20.0, abs=0.05)
    # unwrapped headings: continuous across every (smooth) junction, one full turn in total, no 180 flip
    hs = [(s.heading_start_rad, s.heading_end_rad) for s in seam.segments]
    for (_, e), (b, _) in itertools.pairwise(hs):
        assert abs(e - b) < math.radians(2)
    assert hs[-1][1] - hs[0][0] == pytest.approx(2 * math.pi, abs=math.radians(2))
    # closure: the last segment ends exactly where the first starts
    assert np.allclose(seam.segments[-1].end_mm, seam.segments[0].start_mm, atol=1e-9)
    d = seam.diagnostics
    assert d["tcp_raw_mm"].shape == (len(rec.t_s), 3) and d["moving_mask"].dtype == bool
    assert len(d["circles"]) == 4 and d["corners"] == []


def _hesitant(rec: Recording, at_frac: tuple[float, ...], floor: float = 0.06, dur_s: float = 0.08) -> Recording:
    """``rec`` with hesitations: around each fraction of its moving time the operator slows to ``floor`` of
    the speed for ``dur_s`` of the demonstration's own time (about 1.3 s), without a full stop and without
    turning the torch more than it was turning anyway (a time warp of the same joint path)."""
    from smartweldd.kinematics import fk

    t, dt = rec.t_s, float(np.median(np.diff(rec.t_s)))
    P = fk(rec.q_deg, MODEL)[:, :3, 3]
    moving = np.flatnonzero(np.linalg.norm(np.gradient(P, t, axis=0), axis=1) > 3.0)
    f = np.ones_like(t)
    for q in at_frac:
        x = np.abs(t - t[moving[int(q * len(moving))]]) / (dur_s / 2)
        f = np.minimum(f, np.where(x < 1, floor, np.where(x < 1.5, floor + (1 - floor) * 2 * (x - 1), 1.0)))
    tau = t[0] + np.concatenate([[0.0], np.cumsum(dt / f[:-1])])
    tn = np.arange(tau[0], tau[-1], dt)
    return validate_recording(tn, np.stack([np.interp(tn, tau, rec.q_deg[:, j]) for j in range(6)], axis=1))


def test_a_hesitation_is_no_corner_and_cuts_nothing() -> None:
    # a novice's slot (operator model A, bench case b033 of run seed 1) with three pauses, one of them in the
    # last quarter of an end arc: a pause is no corner (the operator stops and turns the torch at corners),
    # so the seam is the same as without the pauses - before, the arc's end went to the line with a MoveJ
    # corner at the pause, 1.7 mm off the seam
    from smartweldd.bench.cases import build_case, case_specs
    from smartweldd.bench.scoring import dist_matrix, sample_truth

    case = build_case(case_specs(34, 1, "A")[33])
    calm = extract_seam(case.recording, CFG.pipeline, MODEL)
    seam = extract_seam(_hesitant(case.recording, (0.3, 0.55, 0.8)), CFG.pipeline, MODEL)
    assert not seam.diagnostics["moving_mask"][np.argmax(seam.diagnostics["moving_mask"]):
                                               -len(seam.diagnostics["t_s"]) // 10].all()  # they are stops
    assert kinds(seam) == kinds(calm) and seam.corner_after == calm.corner_after
    ours = np.vstack([sg.point_at(np.linspace(0, 1, 200))[:, :2] for sg in seam.segments])
    D, _ = dist_matrix(ours, case.truth["prims"])
    assert D.min(0).max() < 1.0
    D, _ = dist_matrix(sample_truth(case.truth["prims"]), _truth_like(seam))
    assert D.min(0).max() < 1.0


def test_going_back_along_the_seam_is_no_hesitation() -> None:
    # an open seam (the simulator's 30 s novice demonstration, 250 Hz) played forwards, backwards, forwards:
    # the operator stops at each end and goes back without turning the torch. Those stops are reversals, not
    # hesitations, so each pass is a stretch of its own; joined (before), the recording was one stretch of
    # hairpins whose tangency tests made a 5 min recording 4x dearer to process (issue 10)
    from smartweldd.bench.perf import ping_pong
    from smartweldd.pipeline.extract import moving_runs, track_tool
    from smartweldd.pipeline.tuning import tuning_from_config
    from smartweldd.sim.demo import make_case

    one = make_case("open", 5, "novice", 250.0).recording
    rec = ping_pong(one, 3 * one.duration_s)
    tun = tuning_from_config(CFG.pipeline)
    single = moving_runs(track_tool(one, tun, MODEL), tun)
    runs = moving_runs(track_tool(rec, tun, MODEL), tun)
    assert len(runs) == 3 * len(single)


@pytest.mark.parametrize(("seed", "index", "want", "sharp"), [
    # b119 (run seed 1): two 26 mm lines meeting at a 14 deg kink between two corner dwells, which a shaky
    # operator's hand bowed into an r 145 mm "arc" sweeping 20 deg (it fitted the points better than the two
    # lines); before: a MoveC there, 1.05 mm off and the heading 16 deg off
    (1, 119, "LLLLLLLAL", 4),
    # b017 (run seed 1): a slot's 70 mm line bowed by 1 mm of wander into two lines turning 6 deg, where the
    # torch did not turn (0.4 deg); before: two MoveL, 1.02 mm off
    (1, 17, "ALAL", 0),
    # b064 (run seed 2): a line run 8 mm into a r 16 mm fillet while the torch turned, no dwell: the free fits
    # met at 41 deg; before: a MoveJ inside the rounded corner, 1.62 mm off
    (2, 64, "LALLAL", 2),
    # b047 (run seed 9): a 44 mm line the operator wandered 1.2 mm off, cut into two lines turning 11 deg while
    # the torch turned 2 deg the other way; before: two MoveL, 1.27 mm off
    (9, 47, "LLLLLLLL", 4),
    # b119 (run seed 8): a 10 deg kink the DP took for an r 206 mm arc, demoted to one line fitting 4 times
    # worse than the wander (it cut the kink); before: the kink and the line after it gone, 1.39 mm off
    (8, 119, "LLLLALLLLL", 4),
])
def test_shaky_operator_symptoms_of_issue_8(seed: int, index: int, want: str, sharp: int) -> None:
    # model A cases of the tuning seeds (docs/accuracy.md: seeds 1-4, and 7-10 in session 6), one per symptom
    # the issue lists; ``sharp``: the corners (MoveJ, the closing junction included) the seam must have;
    # ``want``: its primitives in travel order
    from smartweldd.bench.cases import build_case, case_specs
    from smartweldd.bench.scoring import dist_matrix, sample_truth

    case = build_case(case_specs(index + 1, seed, "A")[index])
    seam = extract_seam(case.recording, CFG.pipeline, MODEL)
    assert kinds(seam) == want
    assert sum(seam.corner_after) == sharp
    ours = np.vstack([sg.point_at(np.linspace(0, 1, 200))[:, :2] for sg in seam.segments])
    D, _ = dist_matrix(ours, case.truth["prims"])
    assert D.min(0).max() < 1.0
    D, _ = dist_matrix(sample_truth(case.truth["prims"]), _truth_like(seam))
    assert D.min(0).max() < 1.0


@pytest.mark.parametrize(("seed", "index"), [
    # b041 (run seed 15), a slot at 50 Hz: bumps of 2.8 and 3.7 mm on its two lines; before: a line welded by
    # two MoveL that followed one bump, 2.2 mm off
    (15, 41),
    # b070 (run seed 16), an open seam at 50 Hz: a 3.5 mm bump mid-line; before: the travel speed 12 % high
    # (the bump's sideways speed counted as travel)
    (16, 70),
])
def test_bumps_off_the_seam_are_left_out(seed: int, index: int) -> None:
    # model A cases of tuning seeds with issue 8's "short bumps of a few millimetres off the seam and back"
    # laid on (smartweldd.sim.perturb; model A has none): the bumps are found and left out, the program is
    # correct by every criterion of the benchmark; the same case without bumps has no excursion at all
    from smartweldd.bench.cases import case_specs
    from smartweldd.bench.runner import run_ours
    from smartweldd.pipeline.extract import cut_stretches, segment_stretches, track_tool
    from smartweldd.pipeline.tuning import tuning_from_config
    from smartweldd.sim.demo import make_case

    spec = case_specs(index + 1, seed, "A")[index]
    tun = tuning_from_config(CFG.pipeline)
    found = []
    for kinds in ((), ("bump",)):
        case = make_case(spec.family, spec.seed, spec.skill, spec.rate_hz, pattern=spec.pattern, perturb=kinds)
        tr = track_tool(case.recording, tun, MODEL)
        found.append(segment_stretches(tr, cut_stretches(tr, tun, "case"), tun).excursions)
    assert found[0] == [] and len(found[1]) >= 1
    res = run_ours(case.recording, case.truth, CFG)
    assert res.correct, res.reasons


def test_excursion_needs_the_path_to_come_back() -> None:
    # a 60 mm line with a 3 mm raised-cosine bump over 3 mm of its length is one excursion; the same points
    # bent into an r 10 mm arc at that place (a fillet the first pass misfitted) are none
    from smartweldd.pipeline.excursions import find_excursions
    from smartweldd.pipeline.fitting import fit_primitive
    from smartweldd.pipeline.pieces import Piece, Stretch
    from smartweldd.pipeline.tuning import DEFAULT

    x = np.arange(0.0, 60.0, DEFAULT.step_mm)
    y = np.where(np.abs(x - 30.0) < 1.5, 3.0 * np.cos(np.pi * (x - 30.0) / 3.0) ** 2, 0.0)
    t_s = x / 8.0
    st = [Stretch(P=np.column_stack([x, y]), idx=np.arange(len(x), dtype=float), sample_range=(0, len(x)))]
    pc = Piece("line", [(0, 0, len(x) - 1)], fit_primitive("line", st[0].P))
    (hit,) = find_excursions(st, [pc], 0.1, t_s, DEFAULT)
    off = np.flatnonzero(y > 0.2)  # every point more than two wanders off the line, and little else
    assert hit[0] == 0 and hit[1] <= off[0] and hit[2] >= off[-1] and x[hit[2]] - x[hit[1]] < 4.0
    # the path turns 90 deg round a fillet (r 10) and goes on: nothing leaves its own course
    ang = np.linspace(-np.pi / 2, 0.0, 32)
    P = np.vstack([np.column_stack([np.linspace(-30.0, 0.0, 61)[:-1], np.full(60, -10.0)]),
                   np.column_stack([10.0 * np.cos(ang), 10.0 * np.sin(ang)]),
                   np.column_stack([np.full(60, 10.0), np.linspace(0.0, 30.0, 61)[1:]])])
    st = [Stretch(P=P, idx=np.arange(len(P), dtype=float), sample_range=(0, len(P)))]
    pc = Piece("line", [(0, 0, len(P) - 1)], fit_primitive("line", P))
    assert find_excursions(st, [pc], 0.1, np.arange(len(P)) / 16.0, DEFAULT) == []


def _truth_like(seam: Seam) -> list[dict[str, object]]:
    """The seam's segments as the benchmark's truth primitives (for its distance functions)."""
    out: list[dict[str, object]] = []
    for sg in seam.segments:
        if sg.kind == "line":
            out.append({"type": "line", "p0": list(sg.start_mm[:2]), "p1": list(sg.end_mm[:2])})
        else:
            assert sg.center_mm is not None and sg.sweep_rad is not None
            c = sg.center_mm
            out.append({"type": "arc", "center": [c[0], c[1]], "radius": sg.radius_mm,
                        "a0": math.atan2(sg.start_mm[1] - c[1], sg.start_mm[0] - c[0]), "sweep": sg.sweep_rad})
    return out


def test_polygon_corners_at_line_intersections_not_at_dwell_samples() -> None:
    # a cw triangle with sharp corners; during each corner dwell the TCP sits 0.5 mm off the corner
    A, B, C = np.array([520.0, -40.0]), np.array([600.0, -60.0]), np.array([560.0, 30.0])
    prims = [("line", A, C), ("line", C, B), ("line", B, A)]
    rec = synth(prims, v=7.0, rate=50.0, rel=math.pi / 2, dwell_offset_mm=0.5)
    seam = extract_seam(rec, CFG.pipeline, MODEL)
    assert kinds(seam) == "LLL" and seam.closed and seam.direction == "cw"
    assert seam.corner_after == (True, True, True)
    corners = np.array(seam.diagnostics["corners"])[:, :2]
    for true in (C, B):
        err = np.min(np.hypot(*(corners - true).T))
        assert err < 0.3  # the dwell samples are 0.5 mm away
    assert np.hypot(*(np.array(seam.origin_mm[:2]) - A)) < 0.05
    # at a corner the next segment's heading is the re-oriented one, on the branch the operator turned to
    hs = [s.heading_start_rad for s in seam.segments]
    tangents = [math.atan2(*(q - p)[::-1]) for p, q in ((A, C), (C, B), (B, A))]
    for h, tg in zip(hs, tangents, strict=True):
        assert math.remainder(h - tg - math.pi / 2, 2 * math.pi) == pytest.approx(0.0, abs=math.radians(1.5))
    assert hs[1] < hs[0] and hs[2] < hs[1]  # a cw seam winds the heading down, never by a flip


def test_open_seam_small_arc_short_line_and_wander() -> None:
    # line, 10 mm line after a 90 deg corner, r = 8 mm arc (tangent), line; slow 0.15 mm wander
    p0 = np.array([500.0, 60.0])
    p1 = p0 + np.array([50.0, 0.0])
    p2 = p1 + np.array([0.0, -10.0])
    c = p2 + np.array([-8.0, 0.0])
    p3 = c + np.array([0.0, -8.0])
    p4 = p3 + np.array([-40.0, 0.0])
    prims = [("line", p0, p1), ("line", p1, p2), ("arc", c, 8.0, 0.0, -math.pi / 2), ("line", p3, p4)]
    rec = synth(prims, v=6.0, rate=250.0, wander_mm=0.15, seed=4)
    seam = extract_seam(rec, CFG.pipeline, MODEL)
    assert kinds(seam) == "LLAL"
    assert not seam.closed and seam.direction is None
    assert seam.corner_after == (True, False, False)
    assert seam.segments[1].length_mm == pytest.approx(10.0, abs=1.0)
    arc = seam.segments[2]
    assert arc.radius_mm == pytest.approx(8.0, abs=0.5) and arc.sweep_rad is not None and arc.sweep_rad < 0
    assert max_dev(seam, prims) < 0.5


def test_s_curve_is_two_arcs_bending_opposite_ways() -> None:
    c1 = np.array([540.0, 30.0])
    a1 = -math.pi / 2
    sw = math.radians(70)
    j = c1 + 30 * np.array([math.cos(a1 + sw), math.sin(a1 + sw)])
    c2 = 2 * j - c1
    a2 = math.atan2(j[1] - c2[1], j[0] - c2[0])
    start = c1 + 30 * np.array([math.cos(a1), math.sin(a1)])
    prims = [("line", start - [30.0, 0.0], start), ("arc", c1, 30.0, a1, sw), ("arc", c2, 30.0, a2, -sw)]
    seam = extract_seam(synth(prims, v=8.0, rate=100.0), CFG.pipeline, MODEL)
    assert kinds(seam) == "LAA"
    sweeps = [s.sweep_rad for s in seam.segments[1:]]
    assert sweeps[0] > 0 > sweeps[1]  # type: ignore[operator]
    assert max_dev(seam, prims) < 0.2


def test_no_movement_is_a_processing_error() -> None:
    t = np.arange(0, 5, 0.01)
    q = np.tile([0.0, 20.0, 45.0, 0.0, 25.0, 30.0], (len(t), 1))
    with pytest.raises(ProcessingError, match="never moves"):
        extract_seam(validate_recording(t, q), CFG.pipeline, MODEL)


def test_rate_independent() -> None:
    prims = [("line", np.array([520.0, 0.0]), np.array([600.0, 0.0])),
             ("line", np.array([600.0, 0.0]), np.array([600.0, 50.0]))]
    outs = [extract_seam(synth(prims, rate=r), CFG.pipeline, MODEL) for r in (50.0, 100.0, 250.0)]
    for s in outs:
        assert kinds(s) == "LL" and s.corner_after == (True,)
        assert max_dev(s, prims) < 0.1
        assert s.speed_mm_s == pytest.approx(8.0, rel=0.05)  # instant starts: the filter ramps cost ~3 %


# ------------------------------------------------------------------------------------------------ fixtures
def _truth_dev(seam: Seam, truth: dict) -> tuple[float, float]:
    prims = []
    for p in truth["prims"]:
        if p["type"] == "line":
            prims.append(("line", np.asarray(p["p0"]), np.asarray(p["p1"])))
        else:
            prims.append(("arc", np.asarray(p["center"]), p["radius"], p["a0"], p["sweep"]))
    ours = np.vstack([sg.point_at(np.linspace(0, 1, max(20, int(sg.length_mm * 4))))[:, :2]
                      for sg in seam.segments])
    return max_dev(seam, prims), float(len(ours))


def _turns_deg(truth: dict) -> list[float]:
    turns = _dense([("line", np.asarray(p["p0"]), np.asarray(p["p1"])) if p["type"] == "line"
                    else ("arc", np.asarray(p["center"]), p["radius"], p["a0"], p["sweep"])
                    for p in truth["prims"]])[3]
    return [math.degrees(t) for t in turns]


def check_against_truth(folder: Path) -> dict[str, float]:
    truth = json.loads((folder / "truth.json").read_text())
    seam = extract_seam(load_csv(folder / "demo.csv"), CFG.pipeline, MODEL)
    dev, _ = _truth_dev(seam, truth)
    assert dev <= 1.0, f"{folder.name}: path {dev:.2f} mm from the truth"
    assert abs(seam.z_mm - truth["z"]) <= 1.0
    assert abs(seam.speed_mm_s / truth["v_nominal"] - 1) < 0.10
    assert seam.closed == truth["closed"] and seam.direction == truth["direction"]
    # the operator's heading: tool x at side * 90 deg + phi from the travel direction
    expect = math.radians(truth["side"] * 90.0 + truth["phi_deg"])
    assert abs(math.remainder(seam.heading_rel_rad - expect, 2 * math.pi)) < math.radians(3)
    # lines and arcs: one line per true line (two where a closed seam starts inside a side), no stray arcs
    n_lines = sum(p["type"] == "line" for p in truth["prims"])
    n_arcs = sum(p["type"] == "arc" for p in truth["prims"])
    assert sum(s.kind == "line" for s in seam.segments) in (n_lines, n_lines + 1)
    assert sum(s.kind == "arc" for s in seam.segments) == n_arcs
    # a MoveJ corner within 1.5 mm of every true corner >= 30 deg, none elsewhere
    turns = _turns_deg(truth) + ([0.0] if not truth["closed"] else [])
    ends = [np.asarray(p["p1"] if p["type"] == "line" else
                       np.asarray(p["center"]) + p["radius"] * np.array([math.cos(p["a0"] + p["sweep"]),
                                                                          math.sin(p["a0"] + p["sweep"])]))
            for p in truth["prims"]]
    if truth["closed"]:  # the closing junction: last prim -> first prim
        P0 = truth["prims"][0]
        t_last = _dense([("line", np.asarray(p["p0"]), np.asarray(p["p1"])) if p["type"] == "line" else
                         ("arc", np.asarray(p["center"]), p["radius"], p["a0"], p["sweep"])
                         for p in [*truth["prims"], P0]])[3][-1]
        turns = [*_turns_deg(truth), math.degrees(t_last)]
    true_corners = [e for e, tr in zip(ends, turns, strict=True) if abs(tr) >= 30]
    ours = np.array(seam.diagnostics["corners"]).reshape(-1, 3)[:, :2]
    errs = [float(np.min(np.hypot(*(ours - c).T))) for c in true_corners]
    assert all(e <= 1.5 for e in errs), errs
    assert len(ours) == len(true_corners)
    return {"dev_mm": dev, "corner_err_mm": max(errs, default=0.0),
            "speed_err_pct": 100 * (seam.speed_mm_s / truth["v_nominal"] - 1)}


@pytest.mark.parametrize("case", ["c001_slot", "c004_polygon", "c006_open"])
def test_fixture_matches_truth(case: str) -> None:
    check_against_truth(DATA / case)


@pytest.mark.skipif(not PUBLIC.is_dir(), reason="../shared/bench-public is not present")
@pytest.mark.parametrize("case", ["c000_rounded_rect", "c002_wp2", "c003_wp3", "c005_lshape"])
def test_bench_public_matches_truth(case: str) -> None:
    check_against_truth(PUBLIC / case)


def _kinked_stretch(r: float, sweep_deg: float):  # type: ignore[no-untyped-def]
    """One resampled stretch (0.5 mm) along the two chords of a circular arc; sample index = point index."""
    from smartweldd.pipeline.pieces import Stretch

    n = round(r * math.radians(sweep_deg) / 0.5) + 1
    a = -math.pi / 2 + np.array([0.0, 0.5, 1.0]) * math.radians(sweep_deg)
    V = np.stack([r * np.cos(a), r + r * np.sin(a)], axis=1)
    u = np.linspace(0.0, 2.0, n)
    P = np.where((u < 1)[:, None], V[0] + u[:, None] * (V[1] - V[0]), V[1] + (u[:, None] - 1) * (V[2] - V[1]))
    return Stretch(P=P, idx=np.arange(n, dtype=float), sample_range=(0, n)), n


def test_kink_in_arc_follows_the_torch_heading() -> None:
    # a 10 deg kink in 52 mm is within 0.6 mm of a circle (r = 150), what a shaky operator's wander can
    # make of it: the torch heading decides, a step in the middle is a kink, a steady turn an arc
    from smartweldd.pipeline.pieces import Piece, fit_piece, kink_in_arc
    from smartweldd.pipeline.tuning import tuning_from_config

    cfg = tuning_from_config(Config().pipeline)
    st, n = _kinked_stretch(150.0, 20.0)
    pc = Piece("arc", [(0, 0, n - 1)])
    fit_piece(pc, [st])
    assert pc.kind == "arc"
    step = np.where(np.arange(n) < n // 2, math.radians(5.0), math.radians(15.0))
    rng = np.random.default_rng(3)
    wobble = np.convolve(rng.normal(0, math.radians(2.0), n + 20), np.ones(21) / math.sqrt(21), "valid")
    mk = kink_in_arc(pc, [st], 0.35, cfg, step + wobble)
    assert mk is not None and abs(mk - n // 2) * 0.5 < 3.0
    ramp = np.linspace(0.0, math.radians(20.0), n)
    assert kink_in_arc(pc, [st], 0.35, cfg, ramp + wobble) is None


def test_a_piece_shorter_than_a_sliver_between_its_junctions_is_folded_into_its_neighbour() -> None:
    # an operator overshooting a corner and coming back: the excursion's points fit a line of their own, which
    # the refined junctions leave 0.4 mm long; it must not become a move of its own at the corner
    from smartweldd.pipeline.extract import SeamModel, absorb_degenerate
    from smartweldd.pipeline.pieces import Piece, Stretch, fit_piece
    from smartweldd.pipeline.tuning import DEFAULT

    a = np.column_stack([np.arange(0.0, 40.0, 0.5), np.zeros(80)])
    over = np.column_stack([40.0 + np.arange(0.0, 2.0, 0.5), np.zeros(4)])
    b = np.column_stack([np.full(80, 40.0), np.arange(0.0, 40.0, 0.5)])
    P = np.vstack([a, over, b])
    st = [Stretch(P=P, idx=np.arange(len(P), dtype=float), sample_range=(0, len(P)))]
    pieces = [Piece("line", [(0, 0, 79)]), Piece("line", [(0, 79, 83)]), Piece("line", [(0, 83, len(P) - 1)])]
    for pc in pieces:
        fit_piece(pc, st)
    joints = [P[0], np.array([40.0, 0.0]), np.array([40.4, 0.0]), P[-1]]
    mdl = SeamModel(pieces, [True, False, False], False, False, joints, [False] * 4, [0.0] * 4, set())
    assert absorb_degenerate(mdl, st, DEFAULT)
    assert len(mdl.pieces) == 2 and len(mdl.dwell_before) == 2
    assert sum(i1 - i0 for _, i0, i1 in mdl.pieces[0].chunks + mdl.pieces[1].chunks) == len(P) - 1
    mdl2 = SeamModel(mdl.pieces, mdl.dwell_before, False, False, [P[0], np.array([40.0, 0.0]), P[-1]],
                     [False] * 3, [0.0] * 3, set())
    assert not absorb_degenerate(mdl2, st, DEFAULT)  # two real sides: nothing to fold


def test_a_seam_without_finite_geometry_is_a_processing_error_naming_the_segment() -> None:
    import dataclasses

    from program_seams import square

    from smartweldd.errors import ProcessingError
    from smartweldd.pipeline.extract import check_seam_finite

    s = square()
    assert check_seam_finite(s, "demo.csv") is s
    bad = dataclasses.replace(s, segments=(s.segments[0], dataclasses.replace(
        s.segments[1], end_mm=(math.nan, 0.0, 10.0)), *s.segments[2:]))
    with pytest.raises(ProcessingError, match="segment 1"):
        check_seam_finite(bad, "demo.csv")
