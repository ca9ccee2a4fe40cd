"""sd_notify(3) without libsystemd: one non-blocking AF_UNIX datagram to ``$NOTIFY_SOCKET``.

A leading ``@`` names an abstract socket. Non-blocking on purpose: a receiver that does not drain its queue
(about 10 datagrams) must never freeze the event loop; such a message is dropped and ``notify`` returns False.
Without ``NOTIFY_SOCKET`` (not started by systemd) every call is a no-op returning False.
"""

from __future__ import annotations

import asyncio
import os
import socket


class Notifier:
    """``Notifier().notify("READY=1", "STATUS=idle")``; ``watchdog_interval_s()`` is half of WATCHDOG_USEC."""

    def __init__(self, environ: dict[str, str] | None = None) -> None:
        env = os.environ if environ is None else environ
        addr = env.get("NOTIFY_SOCKET", "")
        self._addr = "\0" + addr[1:] if addr.startswith("@") else addr
        usec = env.get("WATCHDOG_USEC", "")
        pid = env.get("WATCHDOG_PID", "")
        mine = not pid or pid == str(os.getpid())
        self._watchdog_s = int(usec) / 2e6 if usec.isdigit() and int(usec) > 0 and mine else None
        self._sock: socket.socket | None = None
        if self._addr:
            self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
            self._sock.setblocking(False)

    @property
    def enabled(self) -> bool:
        return self._sock is not None

    def watchdog_interval_s(self) -> float | None:
        """How often to send WATCHDOG=1 (half the configured timeout), or None when no watchdog is set."""
        return self._watchdog_s

    async def watchdog(self) -> None:
        """Send WATCHDOG=1 every :meth:`watchdog_interval_s` from the event loop (a stalled loop stops the
        pings, which is the point); returns at once when no watchdog is set."""
        interval = self._watchdog_s
        if interval is None:
            return
        while True:
            self.notify("WATCHDOG=1")
            await asyncio.sleep(interval)  # the period between pings, not a wait for something

    def notify(self, *fields: str) -> bool:
        if self._sock is None:
            return False
        try:
            self._sock.sendto("\n".join(f.replace("\n", " ") for f in fields).encode(), self._addr)
            return True
        except (BlockingIOError, OSError):
            return False

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
