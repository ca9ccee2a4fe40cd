"""The scorer on hand-made move lists with known verdicts, the noise floor, and a tiny bench run."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from smartweldd.adapters.recording_io import load_csv
from smartweldd.bench.reference import ideal_movelist
from smartweldd.bench.scoring import CRITERIA, chains, circular_span_deg, noise_floor_case, score
from smartweldd.cli import main
from smartweldd.kinematics import quat_from_matrix
from smartweldd.movelist import Move, MoveList, RobTarget
from smartweldd.pipeline.seam import tool_matrix_from_heading
from smartweldd.sim.demo import make_case

DATA = Path(__file__).parent / "data" / "bench"


def _truth(name: str) -> dict:  # type: ignore[type-arg]
    return json.loads((DATA / name / "truth.json").read_text())


def _failed(ml: MoveList, truth: dict, feasible: bool = True) -> list[str]:  # type: ignore[type-arg]
    return score(ml, truth, feasible).failed()


@pytest.mark.parametrize("name", ["c001_slot", "c004_polygon", "c006_open"])
def test_a_perfect_program_passes_every_criterion(name: str) -> None:
    truth = _truth(name)
    s = score(ideal_movelist(truth), truth, True)
    assert s.correct, s.reasons
    assert set(s.ok) == set(CRITERIA)
    assert s.max_dev_mm < 0.01 and s.max_gap_mm < 0.2 and s.heading_err_deg < 0.01


def test_copies_welded_backwards_or_with_the_torch_turned_pass() -> None:
    truth = _truth("c001_slot")  # three workpieces, rotated by -90 deg
    assert len(truth["pattern"]) == 3
    assert score(ideal_movelist(truth, reverse_even=True), truth, True).correct
    assert score(ideal_movelist(truth, turn_deg=180.0), truth, True).correct


def test_a_torch_turned_on_the_demonstrated_workpiece_fails_heading() -> None:
    truth = _truth("c004_polygon")
    ml = ideal_movelist(truth)
    turned = []
    for m in ml.moves:
        R = tool_matrix_from_heading(np.arctan2(*_heading_xy(m.target)) + np.radians(30))
        q = tuple(float(x) for x in quat_from_matrix(R))
        turned.append(replace(m, target=RobTarget(m.target.pos_mm, q)))  # type: ignore[arg-type]
    assert _failed(replace(ml, moves=tuple(turned)), truth) == ["heading"]


def _heading_xy(t: RobTarget) -> tuple[float, float]:
    from smartweldd.kinematics import matrix_from_quat

    R = matrix_from_quat(np.asarray(t.quat_wxyz))
    return float(R[1, 0]), float(R[0, 0])


def test_a_1p5_mm_offset_fails_the_path() -> None:
    truth = _truth("c006_open")
    failed = _failed(ideal_movelist(truth, offset_mm=(1.5, 0.0)), truth)
    assert "path" in failed and "coverage" in failed
    assert "speed" not in failed and "height" not in failed
    # half a millimetre is fine
    assert score(ideal_movelist(truth, offset_mm=(0.0, 0.5)), truth, True).correct


def test_a_missing_corner_movej_fails_corners() -> None:
    truth = _truth("c004_polygon")
    assert _failed(ideal_movelist(truth, skip_corners=True), truth) == ["corners"]


def test_an_extra_movej_mid_line_fails_corners() -> None:
    truth = _truth("c004_polygon")
    ml = ideal_movelist(truth)
    moves = list(ml.moves)
    i = next(i for i, m in enumerate(moves) if m.role == "weld" and m.kind == "MoveL")
    a = np.asarray(moves[i - 1].target.pos_mm)
    b = np.asarray(moves[i].target.pos_mm)
    mid = RobTarget(tuple(float(x) for x in (a + b) / 2), moves[i].target.quat_wxyz)  # type: ignore[arg-type]
    moves[i:i] = [Move("MoveL", "weld", 1, mid), Move("MoveJ", "weld", 1, mid)]
    failed = _failed(replace(ml, moves=tuple(moves)), truth)
    assert "corners" in failed and "lines" in failed  # and that side now has two MoveL


def test_a_wrong_speed_fails_speed_and_an_infeasible_program_fails_feasible() -> None:
    truth = _truth("c006_open")
    assert _failed(ideal_movelist(truth, speed_mm_s=truth["v_nominal"] * 1.15), truth) == ["speed"]
    assert score(ideal_movelist(truth, speed_mm_s=truth["v_nominal"] * 0.95), truth, True).correct
    assert _failed(ideal_movelist(truth), truth, feasible=False) == ["feasible"]


def test_lines_instead_of_an_arc_fail_arcs() -> None:
    truth = _truth("c006_open")  # line, 103 deg arc, line
    ml = ideal_movelist(truth)
    moves = [x for m in ml.moves for x in ([Move("MoveL", m.role, m.workpiece, m.via),
                                             Move("MoveL", m.role, m.workpiece, m.target)]
                                            if m.kind == "MoveC" and m.via else [m])]
    failed = _failed(replace(ml, moves=tuple(moves)), truth)
    assert "arcs" in failed


def test_a_tilted_torch_fails_vertical() -> None:
    truth = _truth("c006_open")
    ml = ideal_movelist(truth)
    c, s = np.cos(np.radians(3)), np.sin(np.radians(3))
    tilt = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    moves = []
    for m in ml.moves:
        from smartweldd.kinematics import matrix_from_quat

        q = quat_from_matrix(tilt @ matrix_from_quat(np.asarray(m.target.quat_wxyz)))
        moves.append(replace(m, target=RobTarget(m.target.pos_mm, tuple(float(x) for x in q))))  # type: ignore[arg-type]
    assert "vertical" in _failed(replace(ml, moves=tuple(moves)), truth)


def test_a_missing_workpiece_fails() -> None:
    truth = _truth("c006_open")  # two workpieces
    ml = ideal_movelist(truth)
    only1 = replace(ml, moves=tuple(m for m in ml.moves if m.workpiece == 1))
    s = score(only1, truth, True)
    assert not s.correct and "path" in s.failed()


def test_chains_merge_a_side_split_by_the_start() -> None:
    truth = _truth("c004_polygon")  # starts inside a side: the first and last prims are collinear
    ids = chains(truth["prims"], True)
    assert ids[0] == ids[-1] and len(set(ids)) == len(ids) - 1


def test_circular_span() -> None:
    assert circular_span_deg(np.array([179.0, -179.0])) == pytest.approx(2.0)
    assert circular_span_deg(np.array([0.0, 90.0, 180.0])) == pytest.approx(180.0)


def test_noise_floor_on_a_fixture_and_on_a_clean_demonstration() -> None:
    truth = _truth("c004_polygon")
    rec = load_csv(DATA / "c004_polygon" / "demo.csv")
    ok, worst = noise_floor_case(rec.q_deg, rec.t_s, truth)
    assert ok and 0.05 < worst < 1.0
    case = make_case("slot", 2, "expert", 50.0)
    ok, worst = noise_floor_case(case.recording.q_deg, case.recording.t_s, case.truth)
    assert ok and worst < 0.6


def test_tiny_bench_run_writes_the_table(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "accuracy.md"
    rc = main(["bench", "--cases", "3", "--jobs", "1", "--out", str(out), "--public", str(DATA), "--quiet"])
    assert rc == 0
    md = out.read_text()
    assert md.strip() in capsys.readouterr().out  # the same table goes to stdout
    for row in ("| correct |", "| expert cases correct |", "| programs leaving the joint range |",
                "| path deviation p50 / p90 / p99 / max (mm) |", "| runtime per case mean / max (s) |",
                "noise floor", "## Per family", "## Per skill", "## Failures by criterion"):
        assert row in md, row
    for c in CRITERIA:
        assert f"| {c} |" in md
    assert "smartweldd bench --cases 3 --seed 1" in md
    fam_rows = md.split("## Per family")[1].split("##")[0]
    assert "| rounded_rect | 1 |" in fam_rows and "| slot | 1 |" in fam_rows and "| wp2 | 1 |" in fam_rows
    public = md.split("## bench-public samples")[1].split("##")[0]
    assert all(f"| {c} |" in public for c in ("c001_slot", "c004_polygon", "c006_open"))


def test_bench_rejects_zero_cases() -> None:
    assert main(["bench", "--cases", "0", "--out", "-", "--public", ""]) == 2


def test_bench_exports_a_case_that_process_reads(tmp_path: Path) -> None:
    rc = main(["bench", "--cases", "3", "--only", "b001", "--export", str(tmp_path)])
    assert rc == 0
    (folder,) = list(tmp_path.iterdir())
    assert folder.name.startswith("b001_slot")
    truth = json.loads((folder / "truth.json").read_text())
    rec = load_csv(folder / "demo.csv")
    assert rec.q_deg.shape[0] == pytest.approx(truth["duration_s"] * truth["rate_hz"] + 1, abs=1)
    assert json.loads((folder / "pattern.json").read_text())["workpieces"] == truth["pattern"]
    assert main(["bench", "--cases", "3", "--only", "zzz", "--out", "-"]) == 2
    # --skills keeps the cases of those skills only: of the first 17, case 16 is the one shaky case
    assert main(["bench", "--cases", "17", "--models", "A", "--skills", "shaky", "--export",
                 str(tmp_path / "s")]) == 0
    assert [p.name.split("_")[0] for p in (tmp_path / "s").iterdir()] == ["b016"]


def test_a_demonstration_the_pipeline_rejects_is_a_failed_case_not_a_crash() -> None:
    from smartweldd.bench.runner import run_one
    from smartweldd.config import Config
    from smartweldd.pipeline.recording import Recording

    case = make_case("open", 4, "expert", 50.0)
    short = Recording(case.recording.t_s[:50], case.recording.q_deg[:50], "short")  # 1 s: bad input
    r = run_one(short, case.truth, Config(), name="short", pattern="single", seed=4)
    assert not r.ours.correct and r.ours.error is not None
    assert not r.baseline.correct
    assert set(r.ours.failed) == set(CRITERIA)
