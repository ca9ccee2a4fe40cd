"""`smartweldd export-rapid`: the standalone RAPID module passes the syntax check, holds one move instruction
per move in order, and its CONSTs give back the move list's numbers."""

from __future__ import annotations

import importlib.util
import json
import re
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from rapidchecker.cli import check_file

from smartweldd.adapters.rapid_export import export_module, rapid_name, zone_names
from smartweldd.cli import main
from smartweldd.movelist import Move, MoveList, RobTarget

DATA = Path(__file__).parent / "data"
Q_DOWN = (0.0, 0.7071068, 0.7071068, 0.0)  # tool z along base -z, heading +90 deg
Q_DOWN2 = (0.0, 1.0, 0.0, 0.0)

_ROBTARGET = re.compile(
    r"CONST robtarget (\w+) :=\s*\[\[([^\]]*)\],\[([^\]]*)\],\[([^\]]*)\],\[([^\]]*)\]\];", re.S)
_MOVE_LINE = re.compile(r"^\s*(MoveJ|MoveL|MoveC)\s+(\w+)(?:,\s*(\w+))?,\s*(\w+),\s*(\w+),", re.M)


def rt(x: float, y: float, z: float, q: tuple[float, float, float, float] = Q_DOWN,
       conf: tuple[int, int, int, int] = (0, 0, -1, 0)) -> RobTarget:
    return RobTarget((x, y, z), q, conf)


def two_workpieces() -> MoveList:
    """Approach, a line, a 90 deg arc in two MoveC, a corner MoveJ, a line, depart; then workpiece 2."""
    one = [
        Move("MoveJ", "approach", 1, rt(500.0, 0.0, 250.0)),
        Move("MoveL", "approach", 1, rt(500.0, 0.0, 200.0)),
        Move("MoveL", "weld", 1, rt(550.25, 0.0, 200.0)),
        Move("MoveC", "weld", 1, rt(585.6087, 14.6447, 200.0), via=rt(569.3839, 3.806, 200.0)),
        Move("MoveC", "weld", 1, rt(600.25, 50.0, 200.0), via=rt(596.4437, 30.8658, 200.0)),
        Move("MoveJ", "weld", 1, rt(600.25, 50.0, 200.0, Q_DOWN2, (0, 0, 0, 0))),
        Move("MoveL", "weld", 1, rt(600.25, 100.125, 200.0, Q_DOWN2, (0, 0, 0, 0))),
        Move("MoveL", "depart", 1, rt(600.25, 100.125, 250.0, Q_DOWN2, (0, 0, 0, 0))),
    ]
    def shifted(t: RobTarget | None) -> RobTarget | None:
        if t is None:
            return None
        return RobTarget((t.pos_mm[0], t.pos_mm[1] - 300.0, t.pos_mm[2]), t.quat_wxyz, t.conf)

    two = [Move(m.kind, m.role, 2, shifted(m.target), shifted(m.via)) for m in one]  # type: ignore[arg-type]
    return MoveList(8.2, "cw", (0.0, 0.0, 30.0, 0.0, 60.0, -180.0), tuple(one + two))


def parse_robtargets(text: str) -> dict[str, tuple[list[float], list[float], list[int], list[str]]]:
    out = {}
    for name, pos, quat, conf, extax in _ROBTARGET.findall(text):
        out[name] = ([float(v) for v in pos.split(",")], [float(v) for v in quat.split(",")],
                     [int(v) for v in conf.split(",")], extax.split(","))
    return out


def main_moves(text: str) -> list[tuple[str, ...]]:
    body = text.split("PROC main()")[1].split("ENDPROC")[0]
    return _MOVE_LINE.findall(body)


def assert_rapid_ok(text: str) -> None:
    errors = check_file(text)
    assert not errors, "\n".join(str(e) for e in errors)


def assert_round_trip(ml: MoveList, text: str) -> None:
    targets = parse_robtargets(text)
    moves = main_moves(text)
    assert len(moves) == len(ml.moves), "one RAPID move instruction per move"
    for i, (m, (kind, first, second, _speed, _zone)) in enumerate(zip(ml.moves, moves, strict=True)):
        assert kind == m.kind, f"move {i}"
        pairs = [(second, m.target), (first, m.via)] if kind == "MoveC" else [(first, m.target)]
        for name, want in pairs:
            assert want is not None
            pos, quat, conf, extax = targets[name]
            assert max(abs(a - b) for a, b in zip(pos, want.pos_mm, strict=True)) < 1e-3, (i, name)
            assert max(abs(a - b) for a, b in zip(quat, want.quat_wxyz, strict=True)) < 1e-3, (i, name)
            assert conf == list(want.conf), (i, name)
            assert extax == ["9E9"] * 6


def test_module_passes_checker_and_round_trips() -> None:
    ml = two_workpieces()
    text = export_module(ml, module_name="WELD", travel_speed_mm_s=120.0)
    assert_rapid_ok(text)
    assert_round_trip(ml, text)
    assert "CONST speeddata vWeld := [8.2,500,5000,1000];" in text
    assert "CONST speeddata vTravel := [120,500,5000,1000];" in text
    assert "[[32.7,0,165.54],[1,0,0,0]]" in text  # torch TCP (thesis Table 2.1)
    assert "CONST jointtarget jHome := [[0,0,30,0,60,-180],[9E9,9E9,9E9,9E9,9E9,9E9]];" in text
    body = text.split("PROC main()")[1]
    assert body.count("MoveAbsJ jHome") == 2  # home first and last
    assert body.index("MoveAbsJ jHome") < body.index("    MoveJ pW")
    assert body.rindex("MoveAbsJ jHome") > body.rindex("    MoveL pW")
    assert max(len(line) for line in text.splitlines()) <= 110
    names = re.findall(r"CONST \w+ (\w+) :=", text)
    assert names and all(len(n) <= 32 for n in names)
    assert len(names) == len(set(names))


def test_speeds_and_zones() -> None:
    ml = two_workpieces()
    moves = main_moves(export_module(ml))
    speeds = [m[3] for m in moves]
    assert speeds[:8] == ["vTravel", "vTravel", "vWeld", "vWeld", "vWeld", "vWeld", "vWeld", "vTravel"]
    zones = [m[4] for m in moves]
    assert zones == zone_names(ml.moves)
    # z1 only between moves that continue a segment: line -> arc -> arc; fine before the corner MoveJ,
    # at the MoveJ, at the end of the weld and everywhere in approach/depart
    assert zones[:8] == ["fine", "fine", "z1", "z1", "fine", "fine", "fine", "fine"]


def test_per_move_speed_gets_its_own_speeddata() -> None:
    ml = two_workpieces()
    moves = list(ml.moves)
    m = moves[2]
    moves[2] = Move(m.kind, m.role, m.workpiece, m.target, m.via, {"speed_mm_s": 5.5})
    text = export_module(MoveList(ml.speed_mm_s, ml.direction, ml.home_joints_deg, tuple(moves)))
    assert "CONST speeddata vWeld2 := [5.5,500,5000,1000];" in text
    speeds = [mv[3] for mv in main_moves(text)]
    assert speeds[2] == "vWeld2" and speeds[3] == "vWeld"
    assert_rapid_ok(text)


def test_rapid_name() -> None:
    assert rapid_name("WELD") == "WELD"
    assert rapid_name("1st-weld program") == "M_1st_weld_program"
    assert len(rapid_name("x" * 80)) == 32
    with pytest.raises(ValueError, match="RAPID identifier"):
        export_module(two_workpieces(), module_name="9bad")


def test_cli_writes_module(tmp_path: Path) -> None:
    ml = two_workpieces()
    src = tmp_path / "ml.json"
    src.write_text(ml.to_json())
    out = tmp_path / "WELD.mod"
    assert main(["export-rapid", str(src), "-o", str(out), "--travel-speed", "150"]) == 0
    text = out.read_text()
    assert text.startswith("MODULE WELD\n")
    assert "vTravel := [150," in text
    assert_round_trip(ml, text)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["WELD.mod", "ml.json"]  # no temp file left
    # the syntax checker's own CLI on the written file (exit 1 on any error)
    r = subprocess.run([sys.executable, "-m", "rapidchecker", str(out)], capture_output=True, text=True,
                       timeout=60, cwd=tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr


@pytest.mark.parametrize(("mutate", "expect"), [
    (lambda d: {"moves": []}, "format"),
    (lambda d: {**d, "moves": []}, "moves"),
    (lambda d: {**d, "moves": [{**d["moves"][0], "target": {"quat_wxyz": [1, 0, 0, 0]}}]}, "pos_mm"),
    (lambda d: {**d, "moves": [{k: v for k, v in d["moves"][3].items() if k != "via"}]}, "via"),
    (lambda d: [1, 2, 3], "JSON object"),
])
def test_bad_input_exits_2_and_writes_nothing(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                              mutate: Callable[[dict[str, Any]], Any], expect: str) -> None:
    src = tmp_path / "bad.json"
    src.write_text(json.dumps(mutate(two_workpieces().to_dict())))
    out = tmp_path / "WELD.mod"
    assert main(["export-rapid", str(src), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "bad.json" in err and expect in err
    assert list(tmp_path.iterdir()) == [src]


def test_not_json_and_missing_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    src = tmp_path / "x.json"
    src.write_text("{not json")
    out = tmp_path / "WELD.mod"
    assert main(["export-rapid", str(src), "-o", str(out)]) == 2
    assert main(["export-rapid", str(tmp_path / "missing.json"), "-o", str(out)]) == 2
    assert not out.exists()
    assert "x.json:1" in capsys.readouterr().err


def test_existing_output_untouched_on_bad_input(tmp_path: Path) -> None:
    out = tmp_path / "WELD.mod"
    out.write_text("old\n")
    src = tmp_path / "bad.json"
    src.write_text('{"format": "other"}')
    assert main(["export-rapid", str(src), "-o", str(out)]) == 2
    assert out.read_text() == "old\n"


@pytest.mark.skipif(importlib.util.find_spec("smartweldd.commands.process") is None,
                    reason="smartweldd process not available yet")
def test_export_of_processed_demo(tmp_path: Path) -> None:
    ml_path = tmp_path / "c006.json"
    rc = main(["process", str(DATA / "bench" / "c006_open" / "demo.csv"), "-o", str(ml_path)])
    assert rc == 0
    ml = MoveList.load(ml_path)
    out = tmp_path / "C006.mod"
    assert main(["export-rapid", str(ml_path), "-o", str(out)]) == 0
    text = out.read_text()
    assert_rapid_ok(text)
    assert_round_trip(ml, text)
