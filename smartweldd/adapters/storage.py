"""The daemon's ``data_dir``: is there room for a new recording, and the retention policy (issue 15).

Retention: after every finished file (and at start-up) the oldest demonstrations go first until the folder is
under ``daemon.retention_max_mb`` and nothing is older than ``daemon.retention_max_age_days`` (0 = no limit).
A demonstration is its ``<id>.mcap`` with everything named ``<id>*`` beside it (reprocesses, plots), removed
together so no half of one is left. Files being written (``.part``) are never touched.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from collections.abc import Set as AbstractSet
from dataclasses import dataclass
from pathlib import Path


def room_problem(data_dir: Path, min_free_mb: float) -> str | None:
    """Why a new recording cannot start in ``data_dir`` (full disk, not writable), or None.

    Opens (and removes) a probe file, so a folder that lost its permissions or its mount is caught too, not
    only a full one.
    """
    try:
        free_mb = shutil.disk_usage(data_dir).free / 1e6
    except OSError as exc:
        return f"data_dir {data_dir} cannot be used: {exc.strerror}"
    if free_mb < min_free_mb:
        return (f"disk full: {free_mb:.0f} MB free in data_dir {data_dir}, a recording needs "
                f"daemon.min_free_mb = {min_free_mb:g} MB; free space or lower the retention caps")
    try:
        fd, probe = tempfile.mkstemp(prefix=".room-check.", dir=data_dir)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        return f"cannot create a file in data_dir {data_dir}: {exc.strerror}"
    return None


@dataclass(frozen=True)
class Demo:
    demo_id: str
    files: tuple[Path, ...]
    bytes: int
    mtime: float


def demos(data_dir: Path) -> list[Demo]:
    """The finished demonstrations in ``data_dir``, oldest first."""
    out: list[Demo] = []
    try:
        names = sorted(p for p in data_dir.iterdir() if p.is_file())
    except OSError:
        return out
    ids = sorted({p.name[: -len(".mcap")] for p in names if p.name.endswith(".mcap")}, key=len, reverse=True)
    groups: dict[str, list[Path]] = {i: [] for i in ids}
    for p in names:
        if p.name.endswith(".part") or p.name.startswith("."):
            continue
        # the longest id that prefixes the name owns it ("x-r1.mcap" is its own demonstration, not part of "x")
        owner = next((i for i in ids if p.name.startswith(i) and p.name[len(i):len(i) + 1] in (".", "-", "_")),
                     None)
        if owner is not None:
            groups[owner].append(p)
    for i, files in groups.items():
        stats = [f.stat() for f in files]
        out.append(Demo(i, tuple(files), sum(s.st_size for s in stats), max(s.st_mtime for s in stats)))
    out.sort(key=lambda d: d.mtime)
    return out


def apply_retention(data_dir: Path, max_mb: float, max_age_days: float, *, keep: AbstractSet[str] = frozenset(),
                    now: float | None = None) -> list[str]:
    """Delete the oldest demonstrations past the caps (0 = no cap); returns the ids removed, oldest first.

    ``keep`` names demonstrations that must stay (the one on the HMI right now)."""
    now = time.time() if now is None else now
    ds = demos(data_dir)
    total = sum(d.bytes for d in ds)
    removed: list[str] = []
    for d in ds:
        too_old = max_age_days > 0 and now - d.mtime > max_age_days * 86400.0
        too_big = max_mb > 0 and total > max_mb * 1e6
        if not (too_old or too_big) or d.demo_id in keep:
            continue
        for f in d.files:
            f.unlink(missing_ok=True)
        total -= d.bytes
        removed.append(d.demo_id)
    return removed
