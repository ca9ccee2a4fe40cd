"""What /proc says about a process, for the tests that kill daemons and look for orphans (Linux only)."""

from __future__ import annotations

import contextlib
from pathlib import Path


def children(pid: int) -> set[int]:
    """The direct children of ``pid``, over all its threads (empty once it is gone)."""
    out: set[int] = set()
    with contextlib.suppress(OSError):
        for task in Path(f"/proc/{pid}/task").iterdir():
            out |= {int(x) for x in (task / "children").read_text().split()}
    return out


def gone(pid: int) -> bool:
    """The process has ended (a zombie counts: it holds no memory and runs no code)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z"
    except FileNotFoundError:
        return True
