"""The CLI under bad input and a hostile environment (issue 15): extra CSV fields, joints outside the
limits (degrees taken for radians, J1 at +500 deg), output file modes and fsync, stdout on a full disk or a
closed pipe."""

from __future__ import annotations

import os
import stat
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from smartweldd.adapters.recording_io import load_csv, parse_csv
from smartweldd.cli import main
from smartweldd.errors import EXIT_BAD_INPUT, RecordingError

BENCH = Path(__file__).parent / "data" / "bench"
DEMO = BENCH / "c004_polygon" / "demo.csv"


def _rewrite(tmp_path: Path, fn, name: str = "demo.csv") -> Path:  # type: ignore[no-untyped-def]
    lines = DEMO.read_text().splitlines()
    out = tmp_path / name
    out.write_text("\n".join(fn(lines)) + "\n")
    return out


def test_a_row_with_extra_fields_is_an_error_naming_the_line(tmp_path: Path,
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    def extra(lines: list[str]) -> list[str]:
        lines[99] += ",1,2,3"  # file line 100
        return lines

    demo = _rewrite(tmp_path, extra)
    with pytest.raises(RecordingError, match=r"demo\.csv:100: line has 16 fields, the header has 13"):
        load_csv(demo)
    assert main(["process", str(demo)]) == EXIT_BAD_INPUT
    assert "demo.csv:100:" in capsys.readouterr().err


def test_blank_lines_at_the_end_are_fine_inside_they_are_named() -> None:
    text = DEMO.read_text()
    assert len(parse_csv(text + "\n\n  \n", "d.csv").t_s) == len(text.splitlines()) - 1
    lines = text.splitlines()
    lines.insert(50, "")
    with pytest.raises(RecordingError, match=r"d\.csv:51: blank line"):
        parse_csv("\n".join(lines), "d.csv")


def _scale_joints(factor: float):  # type: ignore[no-untyped-def]
    def fn(lines: list[str]) -> list[str]:
        out = [lines[0]]
        for ln in lines[1:]:
            c = ln.split(",")
            out.append(",".join([c[0], *(f"{float(x) * factor:.5f}" for x in c[1:7]), *c[7:]]))
        return out
    return fn


def test_degrees_passed_off_as_radians_is_refused_naming_joint_and_line(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # degrees run through a rad->deg conversion once more (x 57.3): every joint far outside its limits
    demo = _rewrite(tmp_path, _scale_joints(np.degrees(1.0)))
    out = tmp_path / "ml.json"
    assert main(["process", str(demo), "-o", str(out)]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert "demo.csv:2: J" in err and "outside the joint limits" in err and "degrees" in err, err
    assert "moves for" not in err  # refused before the pipeline ran: no summary
    assert not out.exists()


def test_j1_at_500_deg_is_refused_naming_j1_and_the_sample(tmp_path: Path,
                                                           capsys: pytest.CaptureFixture[str]) -> None:
    def j1(lines: list[str]) -> list[str]:
        c = lines[300].split(",")  # file line 301
        c[1] = "500.0"
        lines[300] = ",".join(c)
        return lines

    demo = _rewrite(tmp_path, j1)
    assert main(["process", str(demo)]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert "demo.csv:301: J1 = 500.0 deg at line 301" in err and "[-180, 180]" in err, err
    assert "1 of" in err and "infeasible" not in err


@pytest.mark.parametrize("mode", [0o644, 0o640, 0o600])
def test_a_replaced_output_keeps_its_mode_and_is_fsynced(tmp_path: Path, mode: int,
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "ml.json"
    out.write_text("old")
    out.chmod(mode)
    synced: list[str] = []
    real_fsync = os.fsync

    def spy(fd: int) -> None:  # records what was synced; the real fsync still runs
        synced.append(os.readlink(f"/proc/self/fd/{fd}"))
        real_fsync(fd)

    monkeypatch.setattr(os, "fsync", spy)
    assert main(["process", str(DEMO), "-o", str(out)]) == 0
    assert stat.S_IMODE(out.stat().st_mode) == mode
    assert out.read_text().startswith("{")
    assert any(Path(p).name.startswith(".ml.json.") for p in synced), synced  # the file, before the rename
    assert str(tmp_path) in synced  # and the folder, after it


def test_a_new_output_gets_the_umask_mode(tmp_path: Path) -> None:
    old = os.umask(0o027)
    try:
        out = tmp_path / "ml.json"
        assert main(["process", str(DEMO), "-o", str(out)]) == 0
    finally:
        os.umask(old)
    assert stat.S_IMODE(out.stat().st_mode) == 0o640


def _cli(stdout, tmp_path: Path) -> subprocess.CompletedProcess[str]:  # type: ignore[no-untyped-def]
    return subprocess.run([sys.executable, "-m", "smartweldd", "process", str(DEMO)], stdout=stdout,
                          stderr=subprocess.PIPE, text=True, timeout=120, cwd=tmp_path)


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full")
def test_stdout_on_a_full_disk_is_exit_1_with_one_line(tmp_path: Path) -> None:
    with open("/dev/full", "w") as full:
        r = _cli(full, tmp_path)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 1, r.stderr
    assert lines == ["smartweldd process: error: cannot write to stdout: No space left on device"], r.stderr


def test_stdout_into_a_closed_pipe_is_exit_1_with_one_line(tmp_path: Path) -> None:
    rfd, wfd = os.pipe()
    os.close(rfd)  # nobody reads: the first write gets EPIPE (SIGPIPE is ignored by Python)
    with os.fdopen(wfd, "w") as w:
        r = _cli(w, tmp_path)
    assert r.returncode == 1, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "cannot write to stdout: Broken pipe" in lines[0], r.stderr
