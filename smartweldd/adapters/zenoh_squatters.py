"""Squatters on a cell's keys, found and reported (issue 12): :class:`SquatterWatch`, a part of
:class:`~smartweldd.adapters.zenoh_server.ZenohApi`. With access control on, Zenoh refuses them before
they get here; without it (the sim on loopback, an insecure plant network) this is how people learn of them.
"""

from __future__ import annotations

import asyncio
import contextlib
from typing import TYPE_CHECKING, Any

import structlog
import zenoh

from smartweldd.api.models import COMMANDS

if TYPE_CHECKING:
    from smartweldd.adapters.zenoh_server import ZenohApi

log = structlog.get_logger("smartweldd.zenoh")
#: distinct alerts kept (a flood of foreign keys must not grow memory or the status message)
MAX_ALERTS = 8


class SquatterWatch:
    """Finds other sessions on this cell's keys: a liveliness token held before ours (or beside it), a remote
    publisher on our topics, a remote queryable on our commands. Each is logged once and reported in
    ``api.alerts`` (and so in every Status the API publishes); none stops the daemon."""

    def __init__(self, api: ZenohApi) -> None:
        self.api = api
        self.alerts: list[str] = []
        self._alerted = asyncio.Event()
        self._own_token = False
        self._tokens_seen = 0

    def alert(self, what: str, **kw: Any) -> None:
        """Log and report something wrong on this cell's keys (a squatter); never raises."""
        if what not in self.alerts:
            log.error("zenoh_squatter", key=self.api.keys.base, alert=what, **kw)
            if len(self.alerts) >= MAX_ALERTS:
                self.alerts.pop(0)
            self.alerts.append(what)
            self._alerted.set()
            st = self.api.status_now()
            if st is not None:  # tell the HMIs now, not at the next heartbeat
                self.api.publish_status(st)

    def token_declared(self) -> None:
        """Our own token is out: from now on one token on the key is ours, two mean a squatter."""
        self._own_token = True

    async def wait_for_alert(self, *fragments: str, timeout_s: float = 5.0) -> str:
        """The first alert containing one of ``fragments`` (now or later); TimeoutError after ``timeout_s``."""
        async with asyncio.timeout(timeout_s):
            while True:
                for a in self.alerts:
                    if any(f in a for f in fragments):
                        return a
                self._alerted.clear()
                await self._alerted.wait()

    async def check_cell_is_free(self, s: zenoh.Session) -> None:
        """Report when another session already holds this cell's liveliness token (another daemon, or a
        squatter): two daemons answering ``execute`` for one cell id would move two robots on one click, but
        a squatter must not be able to keep the real daemon from starting either."""
        if self.api.cfg.connect and self.api.cfg.mode != "client":
            # a router/peer connects in the background (a client connects inside open): wait (bounded) for
            # the first transport, so the check can see the other daemon; a plant router that is down costs
            # 1 s of start-up, no more
            loop = asyncio.get_running_loop()
            connected = asyncio.Event()

            def on_transport(event: zenoh.TransportEvent) -> None:  # Zenoh thread
                if event.kind == zenoh.SampleKind.PUT:
                    with contextlib.suppress(RuntimeError):
                        loop.call_soon_threadsafe(connected.set)

            listener = s.info.declare_transport_events_listener(
                zenoh.handlers.Callback(on_transport, indirect=False), history=True)
            try:
                async with asyncio.timeout(1.0):
                    await connected.wait()
            except TimeoutError:
                log.warning("zenoh_not_connected_yet", connect=self.api.cfg.connect)
            finally:
                with contextlib.suppress(zenoh.ZError):
                    listener.undeclare()
        try:
            replies = await asyncio.to_thread(lambda: list(s.liveliness().get(self.api.keys.alive, timeout=0.5)))
        except zenoh.ZError as exc:
            log.warning("zenoh_liveliness_check_failed", error=str(exc))
            return
        if any(r.ok is not None for r in replies):
            self.alert(f"another session holds {self.api.keys.alive}: a second daemon with daemon.cell_id "
                       f"{self.api.cell_id!r}, or a squatter; HMIs may get two answers")

    def watch_tokens(self, s: zenoh.Session) -> None:
        """Count the liveliness tokens on our key (declared before ours, with history): one before ours, or
        two at once, means someone else holds it - found even when the start-up get raced the network."""
        loop = asyncio.get_running_loop()

        def on_token(put: bool) -> None:  # on the loop
            self._tokens_seen += 1 if put else -1
            if put and (not self._own_token or self._tokens_seen > 1):
                self.alert(f"another session holds {self.api.keys.alive}: a second daemon with daemon.cell_id "
                           f"{self.api.cell_id!r}, or a squatter; HMIs may get two answers")

        def on_sample(sample: zenoh.Sample) -> None:  # Zenoh thread
            put = sample.kind == zenoh.SampleKind.PUT
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(on_token, put)

        with contextlib.suppress(zenoh.ZError):
            self.api._declared.append(s.liveliness().declare_subscriber(
                self.api.keys.alive, zenoh.handlers.Callback(on_sample, indirect=False), history=True))

    def watch_keys(self, s: zenoh.Session) -> None:
        """Keep watching: a remote publisher on our topics or a remote queryable on our commands is someone
        pretending to be this cell."""
        loop = asyncio.get_running_loop()

        def on_foreign_sample(sample: zenoh.Sample) -> None:  # Zenoh thread
            key = str(sample.key_expr)
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(self.alert, f"a foreign session publishes on {key}")

        with contextlib.suppress(zenoh.ZError, TypeError):
            self.api._declared.append(s.declare_subscriber(
                f"{self.api.keys.base}/**", zenoh.handlers.Callback(on_foreign_sample, indirect=False),
                allowed_origin=zenoh.Locality.REMOTE))
        for name in COMMANDS:
            key = self.api.keys.cmd(name)
            with contextlib.suppress(zenoh.ZError, TypeError, AttributeError):
                querier = s.declare_querier(key, allowed_destination=zenoh.Locality.REMOTE)

                def on_match(status: Any, key: str = key) -> None:  # Zenoh thread
                    if getattr(status, "matching", status):
                        with contextlib.suppress(RuntimeError):
                            loop.call_soon_threadsafe(self.alert, f"a foreign session answers {key}")

                self.api._declared.append(querier.declare_matching_listener(
                    zenoh.handlers.Callback(on_match, indirect=False)))
                self.api._declared.append(querier)

