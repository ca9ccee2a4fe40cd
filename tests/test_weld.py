"""The weld process: schedule and arc flags in the move list, stitch and weave as generated motion, the RAPID
export (rapidchecker), and the simulated controller executing a weave over real TCP."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from program_seams import open_l
from rapidchecker.cli import check_file

from smartweldd.adapters.link import ControllerLink
from smartweldd.adapters.rapid_export import export_module
from smartweldd.config import parse_config
from smartweldd.kinematics import fk
from smartweldd.movelist import MoveList
from smartweldd.pipeline.feasibility import check_program
from smartweldd.pipeline.pattern import Pattern
from smartweldd.pipeline.program import build_program
from smartweldd.pipeline.weld import weld_program, with_walked_conf
from smartweldd.protocol.constants import ExecStatus
from smartweldd.sim.controller import SimController


def _cfg(**weld: object):  # type: ignore[no-untyped-def]
    return parse_config({"weld": weld}, environ={})


def _program(cfg) -> MoveList:  # type: ignore[no-untyped-def]
    """As process.program_for_seam does it: build, add the weld process, confdata from the walk."""
    ml = build_program(open_l(), Pattern.single(), cfg)
    welded = weld_program(ml, cfg.weld)
    return welded if welded is ml else with_walked_conf(welded, cfg, cfg.robot.model())


def test_process_none_leaves_the_move_list_alone() -> None:
    cfg = _cfg()
    ml = build_program(open_l(), Pattern.single(), cfg)
    assert weld_program(ml, cfg.weld) is ml


def test_arc_flags_and_schedule() -> None:
    cfg = _cfg(process="arc", job=12, segments=[{"segment": 2, "speed_mm_s": 5.0, "job": 14}])
    ml = _program(cfg)
    flags = [(m.kind, m.role, m.extras["arc"]) for m in ml.moves]
    # approach and depart arc off; the corner MoveJ swings the TCP, so the arc is off there too
    assert flags == [("MoveJ", "approach", False), ("MoveL", "approach", False), ("MoveL", "weld", True),
                     ("MoveJ", "weld", False), ("MoveL", "weld", True), ("MoveC", "weld", True),
                     ("MoveL", "depart", False)]
    w = ml.extras["weld"]
    assert w["process"] == "arc" and w["preflow_s"] == 0.3 and w["arc_start_timeout_s"] == 2.0
    segs = {d["segment"]: d for d in w["segments"]}
    assert segs[0]["job"] == 12 and segs[2]["job"] == 14 and segs[2]["speed_mm_s"] == 5.0
    assert ml.moves[5].extras["speed_mm_s"] == 5.0 and "speed_mm_s" not in ml.moves[4].extras
    # the schedule survives the JSON round trip (extras are kept)
    back = MoveList.from_dict(ml.to_dict())
    assert back.extras["weld"] == w and [m.extras["arc"] for m in back.moves] == [f[2] for f in flags]


def test_stitch_beads_and_gaps_along_the_segment() -> None:
    cfg = _cfg(process="arc", stitch_bead_mm=12.0, stitch_gap_mm=8.0)
    ml = _program(cfg)
    seam = open_l()
    # segment 0 (a line): alternate beads and gaps of the requested lengths from its start
    moves = [m for m in ml.moves if m.extras.get("segment") == 0 and m.kind == "MoveL" and m.role == "weld"]
    pos = [np.asarray(seam.segments[0].start_mm)] + [np.asarray(m.target.pos_mm) for m in moves]
    lengths = [float(np.linalg.norm(b - a)) for a, b in itertools.pairwise(pos)]
    arcs = [m.extras["arc"] for m in moves]
    assert arcs[:4] == [True, False, True, False]
    for L, on in zip(lengths[:-1], arcs[:-1], strict=True):
        assert pytest.approx(12.0 if on else 8.0, abs=1e-6) == L
    assert sum(lengths) == pytest.approx(seam.segments[0].length_mm, abs=1e-6)
    # the arc (segment 2) is cut into MoveC pieces on the same circle
    arcs2 = [m for m in ml.moves if m.extras.get("segment") == 2 and m.role == "weld"]
    assert all(m.kind == "MoveC" for m in arcs2) and len(arcs2) >= 3
    c = np.asarray(seam.segments[2].center_mm)
    for m in arcs2:
        for t in (m.target, m.via):
            assert t is not None
            assert np.linalg.norm(np.asarray(t.pos_mm) - c) == pytest.approx(seam.segments[2].radius_mm, abs=1e-3)


def _triangle_wave(s: np.ndarray, wavelength: float, half: float) -> np.ndarray:
    """The requested zigzag, written independently of the generator: 0 at s = 0, +half at a quarter, 0 at a half,
    -half at three quarters (left is positive)."""
    ph = (s / wavelength) % 1.0
    return half * np.where(ph < 0.25, 4 * ph, np.where(ph < 0.75, 2 - 4 * ph, 4 * ph - 4))


def test_weave_points_follow_the_requested_zigzag() -> None:
    cfg = _cfg(process="arc", weave={"pattern": "zigzag", "width_mm": 4.0, "frequency_hz": 1.0})
    ml = _program(cfg)
    seam = open_l()
    a, b = np.asarray(seam.segments[0].start_mm), np.asarray(seam.segments[0].end_mm)
    t = (b - a) / np.linalg.norm(b - a)
    left = np.cross([0.0, 0.0, 1.0], t)
    pts = np.array([m.target.pos_mm for m in ml.moves if m.extras.get("segment") == 0 and m.extras.get("weave")])
    s, lat = (pts - a) @ t, (pts - a) @ left
    wavelength = seam.speed_mm_s / 1.0
    whole = s < s.max() - wavelength  # the last, partial cycle returns to the centre line
    np.testing.assert_allclose(lat[whole], _triangle_wave(s[whole], wavelength, 2.0), atol=1e-6)
    assert np.abs(lat).max() == pytest.approx(2.0, abs=1e-9)


def test_export_rapid_with_arc_stitch_and_weave_passes_rapidchecker() -> None:
    cfg = _cfg(process="arc", stitch_bead_mm=20.0, stitch_gap_mm=10.0,
               segments=[{"segment": 2, "weave": {"pattern": "triangular", "width_mm": 3.0, "frequency_hz": 2.0,
                                                  "dwell_left_s": 0.1, "dwell_right_s": 0.1}}])
    ml = _program(cfg)
    text = export_module(ml, module_name="WeldTest")
    runs = sum(1 for a, b in zip(ml.moves, ml.moves[1:], strict=False)
               if b.extras.get("arc") and not a.extras.get("arc"))
    assert text.count("    ArcStart ") == runs and text.count("    ArcEnd;") == runs
    assert "CONST bool bDryRun := FALSE;" in text and "WaitDI diArcEst, 1\\MaxTime:=nArcTimeout" in text
    assert " z0, " in text  # weave points: a 0.3 mm zone
    errors = check_file(text)
    assert not errors, "\n".join(str(e) for e in errors)
    dry = export_module(weld_program(build_program(open_l(), Pattern.single(), cfg), _cfg(process="dry_run").weld),
                        module_name="WeldDry")
    assert "CONST bool bDryRun := TRUE;" in dry


def test_weave_and_stitch_programs_pass_the_feasibility_check() -> None:
    cfg = _cfg(process="arc", stitch_bead_mm=15.0, stitch_gap_mm=5.0,
               weave={"pattern": "v", "width_mm": 3.0, "frequency_hz": 1.5, "dwell_centre_s": 0.1})
    ml = _program(cfg)
    report = check_program(ml, cfg, cfg.robot.model())
    assert report.ok, [str(p) for p in report.problems][:3]


async def test_sim_executes_the_weave_within_half_a_millimetre() -> None:
    cfg = _cfg(process="arc", weave={"pattern": "zigzag", "width_mm": 4.0, "frequency_hz": 1.0})
    ml = _program(cfg)
    model = cfg.robot.model()
    sim = SimController(cfg, ports=(0, 0), speed_factor=400.0, record_paths=True, q_start_deg=ml.home_joints_deg)
    async with sim:
        # generous link timeouts: the shared test machine runs at load 10+, and this test is about the path
        link_cfg = sim.link_config(heartbeat_s=0.2, peer_timeout_s=10.0, command_timeout_s=10.0,
                                   upload_timeout_s=30.0)
        async with ControllerLink(link_cfg) as link:
            await link.connected(10.0)
            assert await link.upload(ml) == len(ml.moves)
            await link.execute()
            done = await link.wait_exec_done(60.0)
    assert done.status == ExecStatus.OK, sim.log.errors_sent
    seam = open_l()
    a, b = np.asarray(seam.segments[0].start_mm), np.asarray(seam.segments[0].end_mm)
    t = (b - a) / np.linalg.norm(b - a)
    left = np.cross([0.0, 0.0, 1.0], t)
    wavelength = seam.speed_mm_s / 1.0
    # the requested pattern as a dense polyline, independent of the generator
    s_ref = np.arange(0.0, float(np.linalg.norm(b - a) - wavelength), 0.01)
    ref = a + s_ref[:, None] * t + _triangle_wave(s_ref, wavelength, 2.0)[:, None] * left
    worst = 0.0
    for i, m in enumerate(ml.moves):
        if m.extras.get("segment") != 0 or not m.extras.get("weave"):
            continue
        P = fk(sim.log.paths[i].q_deg, model)[:, :3, 3]
        P = P[(P - a) @ t < s_ref[-1]]
        if len(P):
            d = np.min(np.linalg.norm(P[:, None, :] - ref[None, :, :], axis=2), axis=1)
            worst = max(worst, float(d.max()))
    print(f"\nweave executed by the sim: worst distance from the requested zigzag {worst:.3f} mm")
    assert 0.0 < worst < 0.5
    assert not math.isnan(worst)


def test_plots_draw_a_welded_move_list(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from smartweldd.diagnostics.plots import plot_data_for_movelist, write_plots

    cfg = _cfg(process="arc", stitch_bead_mm=15.0, stitch_gap_mm=10.0, weave={"pattern": "v", "width_mm": 3.0})
    written = write_plots(plot_data_for_movelist(_program(cfg), cfg, "weld"), tmp_path, "w")
    assert (tmp_path / "w.trajectory.png") in written
    assert (tmp_path / "w.trajectory.png").stat().st_size > 10_000


def test_the_hmi_view_draws_beads_gaps_arc_starts_and_the_weave() -> None:
    """The HMI's program panel (smartweldd/hmi/view.py): each move says whether the arc burns (a stitch gap is
    a weld move with it off) and which moves are weave points; the panel names the process."""
    from smartweldd.hmi.view import program_view

    cfg = _cfg(process="dry_run", stitch_bead_mm=15.0, stitch_gap_mm=10.0,
               segments=[{"segment": 2, "weave": {"pattern": "zigzag", "width_mm": 4.0, "frequency_hz": 1.0}}])
    ml = _program(cfg)
    v = program_view(ml, cfg, "demo-1")
    assert v["weld_process"] == "dry_run" and v["weld"]["weave_segments"] == [2]
    assert 0 in v["weld"]["stitch_segments"]
    drawn = v["moves"]
    assert [d["arc"] for d in drawn] == [bool(m.extras.get("arc")) for m in ml.moves]
    gaps = [d for d in drawn if d["role"] == "weld" and d["kind"] != "MoveJ" and not d["arc"]]
    weave = [d for d in drawn if d["weave"]]
    assert gaps and weave and all(d["arc"] for d in weave)
    starts = sum(1 for a, b in itertools.pairwise([False] + [d["arc"] for d in drawn]) if b and not a)
    # every bead starts the arc: the first of each of the two welds, and one after each gap that is not the
    # segment's last piece
    assert 3 <= starts <= len(gaps) + 2
    plain = program_view(build_program(open_l(), Pattern.single(), _cfg()), _cfg(), None)
    assert plain["weld_process"] == "none" and "arc" not in plain["moves"][0]
