"""smartweldd plot and write_demo_plots: the PNGs exist and show data (checked pixel by pixel)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from smartweldd.adapters.pattern_io import load_pattern
from smartweldd.adapters.recording_io import load_csv
from smartweldd.cli import main
from smartweldd.config import Config
from smartweldd.diagnostics import plots
from smartweldd.diagnostics.demofile import record_demo
from smartweldd.movelist import Move, MoveList, RobTarget
from smartweldd.pipeline.interpolate import move_paths

mpimg = pytest.importorskip("matplotlib.image")

BENCH = Path(__file__).parent / "data" / "bench"
DOWN = (0.0, 1.0, 0.0, 0.0)


def _colour_counts(png: Path) -> dict[str, int]:
    """Pixels of each move colour (thesis Fig. 3.6: MoveL blue, MoveJ red, MoveC green) and non-white ones."""
    img = mpimg.imread(str(png))[..., :3]
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return {
        "blue": int(np.sum((b > 0.7) & (r < 0.3) & (g < 0.45))),
        "red": int(np.sum((r > 0.7) & (g < 0.3) & (b < 0.3))),
        "green": int(np.sum((g > 0.45) & (r < 0.3) & (b < 0.3))),
        "grey": int(np.sum((np.abs(r - g) < 0.03) & (np.abs(g - b) < 0.03) & (r > 0.45) & (r < 0.75))),
        "ink": int(np.sum(img.sum(axis=-1) < 2.7)),
        "total": int(r.size),
    }


def _synthetic_movelist() -> MoveList:
    def rt(x: float, y: float, z: float = 20.0) -> RobTarget:
        return RobTarget((x, y, z), DOWN, (0, 0, 0, 0))

    moves = []
    for wp, dx in ((1, 0.0), (2, 250.0)):
        moves += [Move("MoveJ", "approach", wp, rt(500 + dx, 0, 70)),
                  Move("MoveL", "approach", wp, rt(500 + dx, 0)),
                  Move("MoveL", "weld", wp, rt(600 + dx, 0)),
                  Move("MoveC", "weld", wp, rt(600 + dx, 100), rt(650 + dx, 50)),
                  Move("MoveJ", "weld", wp, rt(600 + dx, 100)), Move("MoveL", "weld", wp, rt(500 + dx, 100)),
                  Move("MoveL", "depart", wp, rt(500 + dx, 100, 70))]
    return MoveList(8.0, "cw", (0.0, 0.0, 30.0, 0.0, 60.0, -180.0), tuple(moves))


def test_geometry_draws_movec_as_the_circle_through_its_points() -> None:
    ml = _synthetic_movelist()
    paths = move_paths(ml)
    arc = paths[3]
    assert arc.kind == "MoveC" and len(arc.points_mm) > 50
    # every drawn point lies on the circle through start (600,0), via (650,50), end (600,100): centre (600,50)
    r = np.linalg.norm(arc.points_mm[:, :2] - [600.0, 50.0], axis=1)
    np.testing.assert_allclose(r, 50.0, atol=1e-6)
    assert arc.points_mm[:, 0].max() == pytest.approx(650.0, abs=0.5)  # bulges through the via side
    assert [p.kind for p in paths] == [m.kind for m in ml.moves]


def test_plot_movelist_json_draws_moves_in_thesis_colours(tmp_path: Path) -> None:
    src = tmp_path / "ml.json"
    src.write_text(_synthetic_movelist().to_json())
    assert main(["plot", str(src)]) == 0
    traj, wps, j6 = (tmp_path / f"ml.{n}.png" for n in ("trajectory", "workpieces", "j6"))
    assert not (tmp_path / "ml.path.png").exists()  # no recording, so no recorded path picture
    c = _colour_counts(traj)
    assert c["blue"] > 1500 and c["green"] > 800 and c["red"] > 60, c
    w = _colour_counts(wps)
    assert w["blue"] > 1500 and w["green"] > 800 and w["red"] > 100, w
    j = _colour_counts(j6)
    assert j["blue"] > 300 and j["red"] > 300, j  # the J6 line and its two limit lines


def test_blank_data_is_caught_by_the_colour_check(tmp_path: Path) -> None:
    """The checks above would fail on an empty plot: a move list far off to one side draws no MoveC."""
    ml = _synthetic_movelist()
    only_lines = MoveList(ml.speed_mm_s, ml.direction, ml.home_joints_deg,
                          tuple(m for m in ml.moves if m.kind == "MoveL"))
    (written,) = plots.write_plots(plots.PlotData("lines only", movelist=only_lines), tmp_path, "x")[:1]
    c = _colour_counts(written)
    assert c["green"] < 20 and c["blue"] > 1500


def test_plot_sheet_with_output_option(tmp_path: Path) -> None:
    src = tmp_path / "ml.json"
    src.write_text(_synthetic_movelist().to_json())
    out = tmp_path / "sheet.png"
    assert main(["plot", str(src), "-o", str(out)]) == 0
    c = _colour_counts(out)
    assert c["blue"] > 2000 and c["green"] > 1000 and c["red"] > 200
    assert c["ink"] > 0.02 * c["total"]


@pytest.fixture(scope="module")
def slot_demo(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = BENCH / "c001_slot"
    cfg = Config()
    return record_demo(tmp_path_factory.mktemp("demos"), "slot", load_csv(d / "demo.csv"),
                       load_pattern(d / "pattern.json"), cfg)


def test_write_demo_plots_writes_every_picture_next_to_the_mcap(slot_demo: Path) -> None:
    written = plots.write_demo_plots(slot_demo)
    names = [p.name for p in written]
    assert names == [f"slot.{n}.png" for n in ("path", "trajectory", "workpieces", "speed", "j6")]
    assert all(p.parent == slot_demo.parent for p in written)
    counts = {p.name.split(".")[1]: _colour_counts(p) for p in written}
    # recorded (grey, wide) under filtered (black): both drawn
    assert counts["path"]["grey"] > 500 and counts["path"]["ink"] > 0.02 * counts["path"]["total"]
    # the slot: two lines (MoveL, blue) and two half circles (MoveC, green) on three workpieces
    for pic in ("trajectory", "workpieces"):
        assert counts[pic]["blue"] > 800 and counts[pic]["green"] > 800, (pic, counts[pic])
    # three copies, not one: the green (arcs) of the workpieces picture spans about three slot lengths in y
    img = mpimg.imread(str(slot_demo.parent / "slot.workpieces.png"))[..., :3]
    rows = np.flatnonzero(((img[..., 1] > 0.45) & (img[..., 0] < 0.3) & (img[..., 2] < 0.3)).any(axis=1))
    assert rows.size > 0
    assert np.ptp(rows) > 0.5 * img.shape[0]
    # speed trace (blue) and the dwell shading (amber) at the start and end
    img = mpimg.imread(str(slot_demo.parent / "slot.speed.png"))[..., :3]
    amber = np.sum((img[..., 0] > 0.9) & (img[..., 1] > 0.75) & (img[..., 1] < 0.92) & (img[..., 2] < 0.75))
    assert counts["speed"]["blue"] > 500 and amber > 500
    assert counts["j6"]["blue"] > 300 and counts["j6"]["red"] > 300


def test_plot_command_on_mcap_and_csv(slot_demo: Path, tmp_path: Path) -> None:
    out = tmp_path / "demo.png"
    assert main(["plot", str(slot_demo), "-o", str(out)]) == 0
    c = _colour_counts(out)
    assert c["blue"] > 2000 and c["green"] > 1200 and c["red"] > 100
    out_csv = tmp_path / "csv.png"
    d = BENCH / "c004_polygon"
    assert main(["plot", str(d / "demo.csv"), "--pattern", str(d / "pattern.json"), "-o", str(out_csv)]) == 0
    c = _colour_counts(out_csv)
    assert c["blue"] > 2000 and c["red"] > 100  # a polygon: lines and corner MoveJs


def test_bad_input_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["plot", str(tmp_path / "missing.json")]) == 2
    assert "no such file" in capsys.readouterr().err
    bad = tmp_path / "notes.txt"
    bad.write_text("hello")
    assert main(["plot", str(bad)]) == 2
    assert "expected .mcap" in capsys.readouterr().err
    fake = tmp_path / "fake.mcap"
    fake.write_text("t,j1\n")
    assert main(["plot", str(fake)]) == 2
    assert "not an MCAP file" in capsys.readouterr().err
    broken = tmp_path / "ml.json"
    broken.write_text('{"format": "smartweld.movelist", "version": 1}')
    assert main(["plot", str(broken)]) == 2
    assert "ml.json" in capsys.readouterr().err


def test_missing_matplotlib_is_a_clear_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    src = tmp_path / "ml.json"
    src.write_text(_synthetic_movelist().to_json())
    # an import of a module set to None in sys.modules raises ImportError, as if it were not installed
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    assert main(["plot", str(src)]) == 2
    err = capsys.readouterr().err
    assert "matplotlib" in err and "smartweldd[plot]" in err
    assert not list(tmp_path.glob("*.png"))
