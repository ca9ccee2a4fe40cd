"""The daemon's log of what Zenoh's access control denied (``zenoh_access_denied``).

A denied message is dropped inside Zenoh, before any of our code sees it; Zenoh says so only in its own
(Rust) log, at trace level, on file descriptor 1, together with a line for every *allowed* message. So
``smartweldd run`` (when ``zenoh.access.enabled``) turns that log on for the access-control module only,
points fd 1 at a pipe, and a reader thread keeps the denials - re-logged through structlog with the session's
zid, the message kind and the key - and drops the rest. Python's own ``sys.stdout`` is moved to a copy of
the original fd 1 first, so nothing else changes. Each distinct (zid, action, key) is logged the first time
and then every ``every``-th time, so a flood of denied puts cannot flood the journal.

Only for the daemon process: Zenoh's log can be set up once per process, and a test runner owns fd 1.
"""

from __future__ import annotations

import contextlib
import os
import re
import sys
import threading
from collections.abc import Callable
from typing import Any

import structlog

log = structlog.get_logger("smartweldd.zenoh")

#: Zenoh's log filter: warnings from everything, every decision of the access-control interceptor
LOG_FILTER = "warn,zenoh::net::routing::interceptor::access_control=trace"
_ANSI = re.compile(r"\x1b\[[0-9;]*m")
_DENIED = re.compile(r"(?P<zid>[0-9a-f]{6,32})(?: on (?P<subject>\S+))? is unauthorized to (?P<action>.+?) on "
                     r"(?P<key>\S+)")
_NO_SUBJECT = re.compile(r"(?P<zid>[0-9a-f]{6,32}) did not match any configured ACL subject")


def parse_line(line: str) -> dict[str, Any] | None:
    """A denial in one of Zenoh's log lines as ``{zid, action, key[, subject]}``; None for anything else
    (allowed messages, other modules)."""
    text = _ANSI.sub("", line)
    m = _DENIED.search(text)
    if m is not None:
        out = {k: v for k, v in m.groupdict().items() if v is not None}
        out["action"] = out["action"].strip()
        return out
    m = _NO_SUBJECT.search(text)
    if m is not None:
        return {"zid": m["zid"], "action": "connect", "key": "*", "subject": None}
    return None


class DenialLog:
    """Counts and logs denials; ``feed(line)`` is the whole interface (tested without Zenoh)."""

    def __init__(self, *, every: int = 100, emit: Callable[..., Any] | None = None,
                 max_keys: int = 4096) -> None:
        self.every = every
        self.max_keys = max_keys
        self.counts: dict[tuple[str, str, str], int] = {}
        self._emit = emit or (lambda **kw: log.warning("zenoh_access_denied", **kw))

    def feed(self, line: str) -> bool:
        d = parse_line(line)
        if d is None:
            if " WARN " in line or " ERROR " in line:
                log.warning("zenoh_log", line=_ANSI.sub("", line).strip()[:500])
            return False
        key = (d["zid"], d["action"], d["key"])
        if key not in self.counts and len(self.counts) >= self.max_keys:
            self.counts.clear()  # bounded memory; the next occurrences are logged again
        n = self.counts.get(key, 0) + 1
        self.counts[key] = n
        if n == 1 or n % self.every == 0:
            self._emit(session_zid=d["zid"], action=d["action"], key=d["key"], subject=d.get("subject"),
                       times=n)
        return True


def start_denial_log() -> DenialLog:
    """Capture Zenoh's fd-1 log in this process and keep the denials (see the module docstring)."""
    import zenoh

    denials = DenialLog()
    read_fd, write_fd = os.pipe()
    real_stdout = os.dup(1)
    sys.stdout.flush()
    os.dup2(write_fd, 1)
    os.close(write_fd)
    sys.stdout = os.fdopen(real_stdout, "w", buffering=1, encoding="utf-8", errors="replace")

    def pump() -> None:
        with os.fdopen(read_fd, "r", encoding="utf-8", errors="replace") as lines:
            for line in lines:
                with contextlib.suppress(Exception):  # the log must never take the daemon down
                    denials.feed(line)

    threading.Thread(target=pump, name="zenoh-denial-log", daemon=True).start()
    os.environ["RUST_LOG"] = LOG_FILTER  # init_log_from_env_or prefers RUST_LOG: ours must win
    zenoh.init_log_from_env_or(LOG_FILTER)
    log.info("zenoh_denial_log_on", filter=LOG_FILTER)
    return denials
