"""The recent demonstrations in ``daemon.data_dir``: the MCAP files the daemon wrote, with their plots.

The page lists them newest first; the summary is ``smartweldd inspect``'s, computed on request (it reads the
whole file). Only plain names of files directly in ``data_dir`` are ever served: :func:`resolve` is the one
gate between a URL and the disk.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

#: what the daemon writes: ``<demo>.mcap`` (``.mcap.part`` while recording) and ``<demo>.<picture>.png``
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]*\.(mcap|png)$")


@dataclass(frozen=True)
class Demo:
    name: str
    size_bytes: int
    mtime_s: float
    plots: tuple[str, ...]

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "demo_id": self.name.removesuffix(".mcap"), "size_bytes": self.size_bytes,
                "mtime_s": self.mtime_s, "plots": list(self.plots)}


def recent(data_dir: str | Path, limit: int) -> list[Demo]:
    """The ``limit`` newest finished demonstrations (an unfinished ``.part`` is not offered for download)."""
    d = Path(data_dir)
    if not d.is_dir():
        return []
    files = [p for p in d.iterdir() if p.is_file() and p.name.endswith(".mcap")]
    files.sort(key=lambda p: (p.stat().st_mtime, p.name), reverse=True)
    out = []
    for p in files[:limit]:
        stem = p.name.removesuffix(".mcap")
        plots = tuple(sorted(q.name for q in d.glob(f"{glob_escape(stem)}.*.png")))
        st = p.stat()
        out.append(Demo(p.name, st.st_size, st.st_mtime, plots))
    return out


def glob_escape(text: str) -> str:
    return re.sub(r"([*?\[])", r"[\1]", text)


def resolve(data_dir: str | Path, name: str) -> Path | None:
    """The file ``name`` directly in ``data_dir``, or None when the name is not one the daemon writes."""
    if not _NAME.match(name) or ".." in name:
        return None
    p = Path(data_dir) / name
    return p if p.is_file() else None
