"""``smartweldd process``: fixtures in, checked move lists out; bad input exit 2, infeasible exit 3."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from smartweldd.cli import main
from smartweldd.config import Config
from smartweldd.movelist import MoveList
from smartweldd.pipeline.feasibility import check_program

HERE = Path(__file__).parent
BENCH = HERE / "data" / "bench"
SHARED = Path(__file__).parents[2] / "shared" / "bench-public"
CASES = ["c001_slot", "c004_polygon", "c006_open"]


def _run(tmp_path: Path, case_dir: Path) -> tuple[int, Path]:
    out = tmp_path / f"{case_dir.name}.json"
    rc = main(["process", str(case_dir / "demo.csv"), "--pattern", str(case_dir / "pattern.json"),
               "-o", str(out)])
    return rc, out


@pytest.mark.parametrize("case", CASES)
def test_fixture_gives_a_feasible_move_list_for_every_workpiece(tmp_path: Path, case: str, capsys) -> None:  # type: ignore[no-untyped-def]
    rc, out = _run(tmp_path, BENCH / case)
    err = capsys.readouterr().err
    assert rc == 0, err
    ml = MoveList.load(out)
    pattern = json.loads((BENCH / case / "pattern.json").read_text())["workpieces"]
    assert ml.workpieces == list(range(1, len(pattern) + 1))
    truth = json.loads((BENCH / case / "truth.json").read_text())
    assert ml.direction == truth["direction"]
    rep = check_program(ml, Config())
    assert rep.ok, [str(p) for p in rep.problems]
    assert set(rep.j6_range_by_workpiece) == set(ml.workpieces)
    # every workpiece: approach MoveJ + MoveL, welds, depart
    for w in ml.workpieces:
        mv = [m for m in ml.moves if m.workpiece == w]
        assert [m.kind for m in mv[:2]] == ["MoveJ", "MoveL"] and mv[-1].role == "depart"
    # the summary: moves by kind, speed, direction, each workpiece with its plan, feasibility with J6
    assert "MoveL" in err and "mm/s" in err and "feasible; J6" in err
    assert all(f"workpiece {w}:" in err for w in ml.workpieces)
    assert not list(tmp_path.glob(".*.part"))


def test_stdout_when_no_output_file(capsys) -> None:  # type: ignore[no-untyped-def]
    case = BENCH / "c004_polygon"
    assert main(["process", str(case / "demo.csv")]) == 0
    cap = capsys.readouterr()
    ml = MoveList.from_dict(json.loads(cap.out))
    assert ml.workpieces == [1]
    assert "process:" in cap.err and "process:" not in cap.out


@pytest.mark.parametrize("what", ["missing", "bad_csv", "bad_pattern", "bad_config", "no_folder",
                                  "out_is_dir"])
def test_bad_input_exits_2_and_writes_nothing(tmp_path: Path, what: str, capsys) -> None:  # type: ignore[no-untyped-def]
    case = BENCH / "c004_polygon"
    demo, pattern = case / "demo.csv", case / "pattern.json"
    out = tmp_path / "ml.json"
    extra: list[str] = []
    needle = ""
    if what == "missing":
        demo = tmp_path / "nope.csv"
        needle = "nope.csv"
    elif what == "bad_csv":
        demo = tmp_path / "bad.csv"
        lines = (case / "demo.csv").read_text().splitlines()
        lines[40] = lines[40].replace(lines[40].split(",")[3], "nan", 1)
        demo.write_text("\n".join(lines) + "\n")
        needle = "bad.csv"
    elif what == "bad_pattern":
        pattern = tmp_path / "pattern.json"
        pattern.write_text('{"workpieces": [{"x_mm": 0, "y_mm": 0, "rz_deg": "x"}]}')
        needle = "workpieces[0].rz_deg"
    elif what == "bad_config":
        cfg = tmp_path / "c.toml"
        cfg.write_text("[pipeline]\napproach_ofset_mm = 40\n")
        extra = ["--config", str(cfg)]
        needle = "approach_ofset_mm"
    elif what == "no_folder":
        out = tmp_path / "no" / "such" / "ml.json"
        needle = "output folder"
    else:
        out = tmp_path / "already_a_folder"
        out.mkdir()
        needle = "cannot write the move list"
    rc = main(["process", str(demo), "--pattern", str(pattern), "-o", str(out), *extra])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert needle in err
    assert not out.is_file()
    assert not list(tmp_path.rglob("*.part"))


def test_infeasible_program_exits_3_naming_move_and_joint(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    case = BENCH / "c001_slot"
    cfg = tmp_path / "tight.toml"
    cfg.write_text("[robot]\njoint_min_deg = [-180, -180, -225, -180, -180, -150]\n"
                   "joint_max_deg = [180, 180, 85, 180, 180, 150]\n")
    out = tmp_path / "ml.json"
    rc = main(["process", str(case / "demo.csv"), "--pattern", str(case / "pattern.json"), "-o", str(out),
               "--config", str(cfg)])
    err = capsys.readouterr().err
    assert rc == 3, err
    assert "INFEASIBLE" in err and "joint_limit on J6" in err and "move " in err
    assert not out.exists()


def test_subprocess_run(tmp_path: Path) -> None:
    case = BENCH / "c006_open"
    out = tmp_path / "ml.json"
    argv = [sys.executable, "-m", "smartweldd", "process", str(case / "demo.csv"), "--pattern",
            str(case / "pattern.json"), "-o", str(out)]
    r = subprocess.run(argv, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout == ""
    assert MoveList.load(out).workpieces == [1, 2]


@pytest.mark.skipif(not SHARED.is_dir(), reason="../shared/bench-public is not here")
def test_all_seven_public_cases_are_processed(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    cases = sorted(p for p in SHARED.iterdir() if (p / "demo.csv").is_file())
    assert len(cases) == 7
    for case in cases:
        rc, out = _run(tmp_path, case)
        err = capsys.readouterr().err
        assert rc == 0, f"{case.name}: {err}"
        ml = MoveList.load(out)
        assert check_program(ml, Config()).ok, case.name


def test_mcap_recording_written_by_the_daemon_logger_is_processed(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    from smartweldd.adapters.mcap_log import DemoWriter
    from smartweldd.adapters.recording_io import load_csv

    case = BENCH / "c004_polygon"
    rec = load_csv(case / "demo.csv")
    w = DemoWriter(tmp_path, "demo1")
    for t, q in zip(rec.t_s, rec.q_deg, strict=True):
        w.add_joints(float(t - rec.t_s[0]), q.tolist())
    path = w.finish()
    out_mcap, out_csv = tmp_path / "from_mcap.json", tmp_path / "from_csv.json"
    assert main(["process", str(path), "-o", str(out_mcap)]) == 0
    assert main(["process", str(case / "demo.csv"), "-o", str(out_csv)]) == 0
    capsys.readouterr()
    a, b = MoveList.load(out_mcap), MoveList.load(out_csv)
    assert [m.kind for m in a.moves] == [m.kind for m in b.moves]
    assert a.speed_mm_s == pytest.approx(b.speed_mm_s, rel=1e-6)


def test_process_api_raises_an_infeasible_error_that_carries_the_result() -> None:
    import pickle

    from smartweldd.adapters.pattern_io import load_pattern
    from smartweldd.adapters.recording_io import load_csv
    from smartweldd.config import parse_config
    from smartweldd.pipeline.process import ProcessInfeasibleError, process

    case = BENCH / "c004_polygon"
    rec, pat = load_csv(case / "demo.csv"), load_pattern(case / "pattern.json")
    ok = process(rec, pat, Config())
    assert ok.report.ok and set(ok.timings) >= {"extract_s", "plan_s", "check_s", "total_s"}
    tight = parse_config({"robot": {"joint_min_deg": [-180, -180, -225, -180, -180, -90],
                                    "joint_max_deg": [180, 180, 85, 180, 180, 90]}}, environ={})
    with pytest.raises(ProcessInfeasibleError) as ei:
        process(rec, pat, tight)
    assert ei.value.exit_code == 3 and ei.value.result.movelist.moves
    again = pickle.loads(pickle.dumps(ei.value))
    assert str(again) == str(ei.value)
