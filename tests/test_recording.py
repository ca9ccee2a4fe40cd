"""Recording input: validation rules and the CSV/MCAP loaders (issue 2, item 2)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from smartweldd.adapters.recording_io import load_csv, load_recording, parse_csv
from smartweldd.errors import EXIT_BAD_INPUT, RecordingError
from smartweldd.pipeline.recording import Recording, validate_recording

FIXTURE = Path(__file__).parent / "data" / "bench" / "c006_open" / "demo.csv"


def _good(n: int = 300, rate: float = 100.0) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(n) / rate
    q = np.tile([10.0, 30.0, 35.0, 0.0, 25.0, -120.0], (n, 1)) + np.linspace(0, 5, n)[:, None]
    return t, q


def _csv(t: np.ndarray, q: np.ndarray, header: str = "t,j1,j2,j3,j4,j5,j6") -> str:
    rows = [",".join(f"{v:.5f}" for v in [ti, *qi]) for ti, qi in zip(t, q, strict=True)]
    return header + "\n" + "\n".join(rows) + "\n"


def test_valid_recording_is_copied_as_float() -> None:
    t, q = _good()
    rec = validate_recording(t, q, source="x.csv")
    assert isinstance(rec, Recording)
    assert rec.q_deg.shape == (300, 6) and rec.source == "x.csv"
    assert rec.rate_hz == pytest.approx(100.0)
    q[0, 0] = 99.0
    assert rec.q_deg[0, 0] != 99.0


def test_nan_names_line_and_column() -> None:
    t, q = _good()
    q[41, 2] = np.nan
    with pytest.raises(RecordingError) as e:
        validate_recording(t, q, source="demo.csv", line_offset=2)
    msg = str(e.value)
    assert "NaN" in msg and "'j3'" in msg and "line 43" in msg and "demo.csv" in msg
    assert e.value.exit_code == EXIT_BAD_INPUT and e.value.line == 43


def test_time_not_increasing_names_line() -> None:
    t, q = _good()
    t[100] = t[99]
    with pytest.raises(RecordingError, match=r"not strictly increasing at line 102"):
        validate_recording(t, q, line_offset=2)
    t, q = _good()
    t[10] = t[9] - 0.5
    with pytest.raises(RecordingError, match=r"not strictly increasing at sample 10"):
        validate_recording(t, q)


def test_short_recording_rejected() -> None:
    t, q = _good(n=150)  # 1.49 s at 100 Hz
    with pytest.raises(RecordingError, match=r"1\.490 s; need at least 2 s"):
        validate_recording(t, q)


def test_radians_rejected_degrees_accepted() -> None:
    t, q = _good()
    with pytest.raises(RecordingError, match="radians"):
        validate_recording(t, np.radians(q))
    # a J6 winding beyond one turn in radians is the only radian recording that passes, and it is absurd;
    # any real welding pose in degrees has some joint well beyond 6.3 deg
    validate_recording(t, q)


@pytest.mark.parametrize(("t_shape", "q_shape", "what"), [
    ((10, 2), (10, 6), "1-D"), ((10,), (10, 5), r"\(N, 6\)"), ((10,), (11, 6), "10 time stamps but 11"),
    ((1,), (1, 6), "at least 2"),
])
def test_wrong_shape_rejected(t_shape: tuple[int, ...], q_shape: tuple[int, ...], what: str) -> None:
    with pytest.raises(RecordingError, match=what):
        validate_recording(np.zeros(t_shape), np.ones(q_shape) * 30)


def test_csv_columns_by_name_and_velocity_columns_ignored(tmp_path: Path) -> None:
    t, q = _good()
    cols = ["j3", "t", "j1", "v1", "j2", "j6", "j5", "j4"]
    data = {"t": t, "j1": q[:, 0], "j2": q[:, 1], "j3": q[:, 2], "j4": q[:, 3], "j5": q[:, 4], "j6": q[:, 5],
            "v1": np.zeros_like(t)}
    text = ",".join(cols) + "\n" + "\n".join(",".join(f"{data[c][i]:.6f}" for c in cols)
                                             for i in range(len(t))) + "\n"
    p = tmp_path / "demo.csv"
    p.write_text(text)
    rec = load_recording(p)
    assert np.allclose(rec.q_deg, q, atol=1e-6) and np.allclose(rec.t_s, t)


def test_csv_missing_column_named() -> None:
    t, q = _good()
    with pytest.raises(RecordingError, match=r"missing column 'j4'") as e:
        parse_csv(_csv(t, q[:, [0, 1, 2, 4, 5, 5]], header="t,j1,j2,j3,j5,j6,x"), "d.csv")
    assert e.value.line == 1


def test_csv_non_number_names_line() -> None:
    t, q = _good()
    lines = _csv(t, q).splitlines()
    lines[7] = lines[7].replace(lines[7].split(",")[3], "abc", 1)
    with pytest.raises(RecordingError, match=r"d\.csv:8: not a number: 'abc'"):
        parse_csv("\n".join(lines), "d.csv")


def test_csv_nan_cell_names_line_and_column() -> None:
    t, q = _good()
    lines = _csv(t, q).splitlines()
    cells = lines[20].split(",")
    cells[5] = "nan"
    lines[20] = ",".join(cells)
    with pytest.raises(RecordingError, match=r"NaN in column 'j5' at line 21"):
        parse_csv("\n".join(lines), "d.csv")


def test_csv_short_row_and_empty_file() -> None:
    t, q = _good()
    lines = _csv(t, q).splitlines()
    lines[5] = "0.5,1,2"
    with pytest.raises(RecordingError, match=r":6: line has 3 fields"):
        parse_csv("\n".join(lines), "d.csv")
    with pytest.raises(RecordingError, match="empty file"):
        parse_csv("", "d.csv")
    with pytest.raises(RecordingError, match="no data rows"):
        parse_csv("t,j1,j2,j3,j4,j5,j6\n", "d.csv")


def test_unknown_suffix_and_missing_file(tmp_path: Path) -> None:
    with pytest.raises(RecordingError, match=r"unknown recording type '\.txt'"):
        load_recording(tmp_path / "demo.txt")
    with pytest.raises(RecordingError, match="cannot read recording"):
        load_csv(tmp_path / "absent.csv")


def test_fixture_loads() -> None:
    rec = load_recording(FIXTURE)
    assert rec.q_deg.shape[1] == 6 and rec.duration_s > 20
    assert rec.rate_hz == pytest.approx(50.0, rel=1e-3)


def test_mcap_recording_round_trip(tmp_path: Path) -> None:
    from smartweldd.adapters.mcap_log import DemoWriter

    src = load_csv(FIXTURE)
    w = DemoWriter(tmp_path, "demo1")
    for ti, qi in zip(src.t_s[:400], src.q_deg[:400], strict=True):
        w.add_joints(float(ti), [float(x) for x in qi])
    path = w.finish()
    rec = load_recording(path)
    assert rec.q_deg.shape == (400, 6)
    assert np.allclose(rec.q_deg, src.q_deg[:400], atol=1e-6)
    assert np.allclose(rec.t_s - rec.t_s[0], src.t_s[:400] - src.t_s[0], atol=1e-6)
