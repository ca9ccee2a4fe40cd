"""smartweldd inspect: the one-screen summary of a demonstration MCAP, finished, unfinished or recovered."""

from __future__ import annotations

import re
import shutil
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from smartweldd.adapters.mcap_log import DemoWriter, read_demo, recover
from smartweldd.adapters.pattern_io import load_pattern
from smartweldd.adapters.recording_io import load_csv
from smartweldd.cli import main
from smartweldd.config import Config
from smartweldd.diagnostics.demofile import record_demo
from smartweldd.diagnostics.summary import timing
from smartweldd.movelist import MoveList

BENCH = Path(__file__).parent / "data" / "bench"


@pytest.fixture(scope="module")
def slot(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = BENCH / "c001_slot"
    return record_demo(tmp_path_factory.mktemp("demos"), "slot", load_csv(d / "demo.csv"),
                       load_pattern(d / "pattern.json"), Config())


def _field(out: str, name: str) -> str:
    m = re.search(rf"^{name}\s+(.*)$", out, re.MULTILINE)
    assert m, f"no {name!r} line in:\n{out}"
    return m.group(1)


def test_inspect_summarises_a_daemon_recording(slot: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["inspect", str(slot)]) == 0
    out = capsys.readouterr().out
    rows = len((BENCH / "c001_slot" / "demo.csv").read_text().splitlines()) - 1
    assert _field(out, "samples") == str(rows) == "1923"
    assert _field(out, "rate") == "50.0 Hz"
    assert _field(out, "duration") == "38.44 s"
    assert _field(out, "gaps").startswith("0 (dt > 2x nominal); largest dt 20.0 ms")
    assert "PARTIAL" not in out
    # the thesis cycle (3.1): up = lead-through, down = start, down = stop
    assert _field(out, "buttons") == "6"
    presses = re.findall(r"^\s+(-?[\d.]+) s\s+(up|down) (pressed|released)$", out, re.MULTILINE)
    pressed = [b for _, b, p in presses if p == "pressed"]
    assert pressed == ["up", "down", "down"]
    assert "lead_through -> recording (button_down)" in out and "processing -> ready (processed)" in out
    # the moves line and one line per workpiece agree with the move list in the file
    ml = MoveList.from_dict(read_demo(slot).movelist)
    kinds = Counter(m.kind for m in ml.moves)
    moves = _field(out, "moves")
    assert moves.startswith(f"{len(ml.moves)}: ") and f"{kinds['MoveC']} MoveC" in moves
    assert "direction cw" in moves  # truth.json: the slot was demonstrated clockwise
    assert ml.workpieces == [1, 2, 3]
    for wp in ml.workpieces:
        n = sum(1 for m in ml.moves if m.workpiece == wp)
        assert f"  workpiece {wp}: {n} moves" in out
    assert len(out.splitlines()) <= 40  # one screen


def test_timing_counts_gaps() -> None:
    t = np.arange(0, 10, 0.004)  # 250 Hz
    t = np.concatenate([t[:1000], t[1100:]])  # the link stalled for 0.4 s
    tm = timing(t)
    assert tm.rate_hz == pytest.approx(250.0)
    assert tm.gaps == 1 and tm.largest_dt_s == pytest.approx(0.404)
    assert tm.samples == len(t)


def _writer_with_gap(tmp: Path, demo_id: str, flush_s: float = 0.05) -> DemoWriter:
    rec = load_csv(BENCH / "c006_open" / "demo.csv")
    w = DemoWriter(tmp, demo_id, meta={"cell_id": "cell9"}, flush_interval_s=flush_s)
    w.add_button("down", True, t_s=0.0)
    for i, (t, q) in enumerate(zip(rec.t_s, rec.q_deg, strict=True)):
        if 300 <= i < 310 or 700 <= i < 703:  # two stalls of the controller stream
            continue
        w.add_joints(float(t), q)
    return w


def test_inspect_reports_gaps(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    w = _writer_with_gap(tmp_path, "gappy")
    path = w.finish()
    assert main(["inspect", str(path)]) == 0
    out = capsys.readouterr().out
    assert _field(out, "samples") == str(1363 - 13)
    assert _field(out, "gaps").startswith("2 (dt > 2x nominal); largest dt 220.0 ms")
    assert _field(out, "moves") == "none recorded"
    assert "cell9" in out


def test_inspect_an_unfinished_part_file_and_its_recovery(tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    w = _writer_with_gap(tmp_path / "live", "crash")
    deadline = time.monotonic() + 5.0
    while w.part_path.stat().st_size < 20_000 and time.monotonic() < deadline:
        time.sleep(0.05)  # the writer thread flushes every 50 ms
    time.sleep(0.2)  # time passes: the writer thread keeps writing after the size was seen
    # what a crash leaves behind: the .part file as it is on disk now, the writer never finished
    crashed = tmp_path / "crash.mcap.part"
    shutil.copy(w.part_path, crashed)
    w.finish()
    assert main(["inspect", str(crashed)]) == 0
    out = capsys.readouterr().out
    assert "[PARTIAL" in out.splitlines()[0]
    n = int(_field(out, "samples"))
    assert 0 < n <= 1350
    (fixed,) = recover(tmp_path)
    assert main(["inspect", str(fixed)]) == 0
    out = capsys.readouterr().out
    assert "[PARTIAL" in out and "recovered at start-up" in out
    assert int(_field(out, "samples")) == n


def test_inspect_bad_input_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["inspect", str(tmp_path / "gone.mcap")]) == 2
    assert "gone.mcap: no such file" in capsys.readouterr().err
    assert main(["inspect", str(BENCH / "c001_slot" / "demo.csv")]) == 2
    err = capsys.readouterr().err
    assert "demo.csv: not an MCAP demonstration file" in err
    fake = tmp_path / "fake.mcap"
    fake.write_bytes(b"PK\x03\x04 not an mcap at all")
    assert main(["inspect", str(fake)]) == 2
    assert "fake.mcap: not an MCAP file" in capsys.readouterr().err
    assert main(["inspect", str(tmp_path)]) == 2
    assert "not a file" in capsys.readouterr().err
