"""Read demonstration recordings from files: CSV ``t,j1..j6[,v1..v6]`` and the daemon's MCAP logs.

Parsing only; every check of the numbers is in :func:`smartweldd.pipeline.recording.validate_recording`, so a
CSV and an MCAP recording are judged by the same rules. Errors are RecordingError (exit 2) naming the file
and, for CSV, the line.
"""

from __future__ import annotations

import io
from collections.abc import Iterable
from itertools import islice
from pathlib import Path

import numpy as np

from smartweldd.errors import RecordingError
from smartweldd.pipeline.recording import COLUMNS, Recording, validate_recording

#: the CSV's first data row is file line 2 (line 1 is the header)
_FIRST_DATA_LINE = 2
#: rows parsed per block: the file is never held as one string or one list of lines (a 1 h recording at
#: 250 Hz is 900 000 rows; as Python strings that was most of a 615 MB peak)
_BLOCK_ROWS = 32768


def _find_bad_cell(lines: list[str], cols: list[int], path: str, first_line: int) -> RecordingError:
    """Slow path, only after the fast parser failed: name the first line that is not all numbers."""
    for n, raw in enumerate(lines, start=first_line):
        cells = raw.split(",")
        for c in cols:
            try:
                float(cells[c])
            except ValueError:
                return RecordingError(f"not a number: {cells[c].strip()!r} in column {c + 1}",
                                      path=path, line=n)
    return RecordingError("cannot parse the data rows", path=path, line=first_line)


class _CsvBlocks:
    """Parse the data rows of an open CSV block by block into float64 arrays ``t`` (N,) and ``q`` (N, 6)."""

    def __init__(self, header: list[str], cols: list[int], path: str) -> None:
        self.n_commas = len(header) - 1
        self.n_fields = len(header)
        self.cols = cols
        self.path = path
        self.blocks: list[np.ndarray] = []
        self.blank_line: int | None = None  # a blank line seen so far; an error only if data follows it

    def feed(self, lines: list[str], first_line: int) -> None:
        rows: list[str] = []
        for n, raw in enumerate(lines, start=first_line):
            if raw.count(",") != self.n_commas:
                if not raw.strip():
                    self.blank_line = self.blank_line or n
                    continue
                got = raw.count(",") + 1
                raise RecordingError(f"line has {got} fields, the header has {self.n_fields}",
                                     path=self.path, line=n)
            if self.blank_line is not None:
                raise RecordingError("blank line inside the data rows", path=self.path, line=self.blank_line)
            rows.append(raw)
        if not rows:
            return
        try:
            block = np.loadtxt(rows, delimiter=",", usecols=self.cols, ndmin=2, dtype=np.float64)
        except ValueError:
            raise _find_bad_cell(rows, self.cols, self.path, first_line) from None
        self.blocks.append(block)

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        n = sum(len(b) for b in self.blocks)
        t = np.empty(n)
        q = np.empty((n, 6))
        i = 0
        for b in self.blocks:  # one block at a time: never the whole file twice
            t[i:i + len(b)] = b[:, 0]
            q[i:i + len(b)] = b[:, 1:7]
            i += len(b)
        self.blocks.clear()
        return t, q


def _header_columns(first: str, path: str) -> tuple[list[str], list[int]]:
    if not first.strip():
        raise RecordingError("empty file; expected a header line 't,j1,...,j6'", path=path, line=1)
    header = [h.strip().lower() for h in first.split(",")]
    cols = []
    for name in COLUMNS:
        if name not in header:
            raise RecordingError(f"missing column {name!r} in the header (got {','.join(header)})",
                                 path=path, line=1)
        cols.append(header.index(name))
    return header, cols


def _parse_lines(lines: Iterable[str], path: str) -> Recording:
    it = iter(lines)
    header, cols = _header_columns(next(it, ""), path)
    parser = _CsvBlocks(header, cols, path)
    first = _FIRST_DATA_LINE
    while block := list(islice(it, _BLOCK_ROWS)):
        parser.feed(block, first)
        first += len(block)
    t, q = parser.arrays()
    if len(t) == 0:
        raise RecordingError("no data rows after the header", path=path, line=1)
    return validate_recording(t, q, source=path, line_offset=_FIRST_DATA_LINE, copy=False)


def parse_csv(text: str, path: str = "<csv>") -> Recording:
    """Parse CSV text whose header names the columns ``t,j1..j6`` (found by name, others ignored).

    Every row must have as many fields as the header: a row with more or fewer is an error naming its line,
    never silently cut to the named columns.
    """
    return _parse_lines(io.StringIO(text), path)


def load_csv(path: str | Path) -> Recording:
    """Read a recording CSV ``t,j1..j6[,v1..v6]`` (s, deg, deg/s), streaming. Raises RecordingError."""
    p = Path(path)
    try:
        with p.open(encoding="utf-8", newline=None) as f:
            return _parse_lines(f, str(p))
    except OSError as exc:
        raise RecordingError(f"cannot read recording: {exc.strerror}", path=str(p)) from exc
    except UnicodeDecodeError as exc:
        raise RecordingError("not a text CSV file", path=str(p)) from exc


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
