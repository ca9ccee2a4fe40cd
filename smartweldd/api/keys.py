"""Zenoh key expressions of the HMI API: all a cell says or answers lives under ``<prefix>/<cell-id>/``.

One cell, ``smartweld/cell1``::

    smartweld/cell1/status          Status, on every change and as a heartbeat
    smartweld/cell1/movelist        MoveListMsg, when a move list is produced
    smartweld/cell1/path            LivePath, the decimated TCP path while recording
    smartweld/cell1/progress        Progress, move i of n / workpiece k of m while executing
    smartweld/cell1/cmd/<name>      queryables: execute, abort, home, discard, reprocess, set_pattern, ...
    smartweld/cell1/alive           liveliness token, present while the daemon runs

Because the cell id is one whole chunk of every key, several cells share a Zenoh network without seeing each
other's traffic; an HMI that wants all of them subscribes to ``smartweld/*/status`` and reads the cell id back
with :func:`cell_id_of`. Zenoh itself rejects a leading or trailing ``/``, ``//`` and ``$`` in a key; we are
stricter (plain ASCII words, no wildcards) so that a typo in the config fails at start-up with the key's name
instead of silently publishing on a key no HMI listens to.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from smartweldd.errors import BadInputError

DEFAULT_PREFIX = "smartweld"
#: the data topics a cell publishes (each is ``<prefix>/<cell-id>/<topic>``)
TOPICS: tuple[str, ...] = ("status", "movelist", "path", "progress")
ALIVE = "alive"
CMD = "cmd"

#: one key chunk: no '/', no wildcards ('*'), no '$' (Zenoh's reserved sigil), no '?'/'#' (selector syntax)
_CHUNK = re.compile(r"^[A-Za-z0-9_\-.]+$")
#: a cell id is one chunk of the safe alphabet; same rule as DaemonConfig.cell_id
_CELL_ID = re.compile(r"^[A-Za-z0-9_\-]+$")
_CMD_NAME = re.compile(r"^[a-z][a-z0-9_]*$")


def check_prefix(prefix: str) -> str:
    """Return ``prefix`` if it is a usable concrete key prefix such as ``smartweld`` or ``plant/hall2``."""
    if not isinstance(prefix, str) or not prefix:
        raise BadInputError("the Zenoh prefix must be a non-empty string", key="zenoh.prefix")
    if prefix.startswith("/") or prefix.endswith("/"):
        raise BadInputError(f"the Zenoh prefix {prefix!r} must not start or end with '/'", key="zenoh.prefix")
    if "//" in prefix:
        raise BadInputError(f"the Zenoh prefix {prefix!r} must not contain '//'", key="zenoh.prefix")
    for chunk in prefix.split("/"):
        if not _CHUNK.match(chunk) or chunk in (".", ".."):
            raise BadInputError(
                f"the Zenoh prefix {prefix!r} has an invalid chunk {chunk!r}: use letters, digits, '_', '-',"
                " '.' (no '*', '$', '?', '#')", key="zenoh.prefix")
    return prefix


def check_cell_id(cell_id: str) -> str:
    """Return ``cell_id`` if it is one key chunk of letters, digits, '_' and '-'."""
    if not isinstance(cell_id, str) or not _CELL_ID.match(cell_id):
        raise BadInputError(f"the cell id {cell_id!r} must be letters, digits, '_' or '-' (one key chunk)",
                            key="daemon.cell_id")
    return cell_id


def check_command_name(name: str) -> str:
    if not isinstance(name, str) or not _CMD_NAME.match(name):
        raise BadInputError(f"command name {name!r} must be lower_snake_case")
    return name


@dataclass(frozen=True)
class CellKeys:
    """The key expressions of one cell (or, from :meth:`any_cell`, of every cell under a prefix)."""

    prefix: str
    cell_id: str

    def __post_init__(self) -> None:
        check_prefix(self.prefix)
        if self.cell_id != "*":
            check_cell_id(self.cell_id)

    @classmethod
    def any_cell(cls, prefix: str = DEFAULT_PREFIX) -> CellKeys:
        """Wildcard keys (``<prefix>/*/...``) for subscribing to every cell; not usable for commands."""
        return cls(prefix, "*")

    @property
    def is_wildcard(self) -> bool:
        return self.cell_id == "*"

    @property
    def base(self) -> str:
        return f"{self.prefix}/{self.cell_id}"

    def topic(self, name: str) -> str:
        if name not in TOPICS:
            raise BadInputError(f"unknown topic {name!r}; topics are {', '.join(TOPICS)}")
        return f"{self.base}/{name}"

    @property
    def status(self) -> str:
        return self.topic("status")

    @property
    def movelist(self) -> str:
        return self.topic("movelist")

    @property
    def path(self) -> str:
        return self.topic("path")

    @property
    def progress(self) -> str:
        return self.topic("progress")

    @property
    def alive(self) -> str:
        return f"{self.base}/{ALIVE}"

    def cmd(self, name: str) -> str:
        """The queryable key of command ``name``; a command always targets exactly one cell."""
        if self.is_wildcard:
            raise BadInputError("a command must name one cell, not '*'")
        return f"{self.base}/{CMD}/{check_command_name(name)}"


def cell_id_of(prefix: str, key: str) -> str | None:
    """The cell id in ``<prefix>/<cell-id>/...``, or None when ``key`` is not under ``prefix``."""
    head = prefix + "/"
    if not key.startswith(head):
        return None
    rest = key[len(head):]
    cell, sep, _ = rest.partition("/")
    return cell if sep and _CELL_ID.match(cell) else None


def topic_of(prefix: str, key: str) -> str | None:
    """The topic (``status``, ``movelist``, ..., ``alive`` or ``cmd/<name>``) of a key under ``prefix``."""
    cell = cell_id_of(prefix, key)
    if cell is None:
        return None
    return key[len(prefix) + 1 + len(cell) + 1:]
