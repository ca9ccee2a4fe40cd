"""Read demonstration recordings from files: CSV ``t,j1..j6[,v1..v6]`` and the daemon's MCAP logs.

Parsing only; every check of the numbers is in :func:`smartweldd.pipeline.recording.validate_recording`, so a
CSV and an MCAP recording are judged by the same rules. Errors are RecordingError (exit 2) naming the file
and, for CSV, the line.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from smartweldd.errors import RecordingError
from smartweldd.pipeline.recording import COLUMNS, Recording, validate_recording

#: the CSV's first data row is file line 2 (line 1 is the header)
_FIRST_DATA_LINE = 2


def _find_bad_cell(lines: list[str], cols: list[int], path: str) -> RecordingError:
    """Slow path, only after the fast parser failed: name the first line that is not all numbers."""
    for n, raw in enumerate(lines, start=_FIRST_DATA_LINE):
        if not raw.strip():
            continue
        cells = raw.split(",")
        for c in cols:
            if c >= len(cells):
                return RecordingError(f"line has {len(cells)} fields, expected at least {max(cols) + 1}",
                                      path=path, line=n)
            try:
                float(cells[c])
            except ValueError:
                return RecordingError(f"not a number: {cells[c].strip()!r} in column {c + 1}",
                                      path=path, line=n)
    return RecordingError("cannot parse the data rows", path=path)


def parse_csv(text: str, path: str = "<csv>") -> Recording:
    """Parse CSV text with a header naming the columns; columns are found by name, extra columns ignored."""
    lines = text.splitlines()
    if not lines or not lines[0].strip():
        raise RecordingError("empty file; expected a header line 't,j1,...,j6'", path=path, line=1)
    header = [h.strip().lower() for h in lines[0].split(",")]
    cols = []
    for name in COLUMNS:
        if name not in header:
            raise RecordingError(f"missing column {name!r} in the header (got {','.join(header)})",
                                 path=path, line=1)
        cols.append(header.index(name))
    body = lines[1:]
    while body and not body[-1].strip():
        body.pop()
    if not body:
        raise RecordingError("no data rows after the header", path=path, line=1)
    try:
        data = np.loadtxt(io.StringIO("\n".join(body)), delimiter=",", usecols=cols, ndmin=2, dtype=float)
    except ValueError:
        raise _find_bad_cell(body, cols, path) from None
    if data.shape[0] != len(body):  # loadtxt skips blank lines; line numbers would shift
        raise RecordingError("blank line inside the data rows", path=path)
    return validate_recording(data[:, 0], data[:, 1:7], source=path, line_offset=_FIRST_DATA_LINE)


def load_csv(path: str | Path) -> Recording:
    """Read a recording CSV ``t,j1..j6[,v1..v6]`` (s, deg, deg/s). Raises RecordingError."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise RecordingError(f"cannot read recording: {exc.strerror}", path=str(p)) from exc
    except UnicodeDecodeError as exc:
        raise RecordingError("not a text CSV file", path=str(p)) from exc
    return parse_csv(text, str(p))


def load_recording(path: str | Path) -> Recording:
    """Read a recording by suffix: ``.csv`` or ``.mcap`` (the daemon's own logs)."""
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix == ".csv":
        return load_csv(p)
    if suffix == ".mcap":
        # imported here: adapters.mcap pulls in the mcap package, which CSV users need not load
        from smartweldd.adapters.mcap import read_recording

        rec: Recording = read_recording(p)
        return rec
    raise RecordingError(f"unknown recording type {suffix or '(no suffix)'!r}; expected .csv or .mcap",
                         path=str(p))
