"""The daemon side of the Zenoh HMI API (:class:`ZenohApi`): publishers, a liveliness token, one queryable per
command, a status heartbeat - and the guards in front of the command handler.

zenoh-python 1.x is synchronous and calls our callbacks on its own threads. The bridge to asyncio: a callback
does nothing but hand the Query to the event loop with ``loop.call_soon_threadsafe``; all checking, parsing,
handling and replying happens on the loop. Each command is served by a task in the API's TaskGroup (as is the
heartbeat), so a bug that escapes a task is not lost in a task nobody awaits: it ends the group and the
daemon sees it. The task replies and then ``drop()`` s the query - dropping is what ends the querier's
``get``.

The daemon only needs::

    async with ZenohApi(cfg.zenoh, cfg.daemon.cell_id, handler) as api:   # handler(cmd) -> Reply | ErrorReply
        api.publish_status(status)            # on every change (a heartbeat repeats it)
        api.publish_path(t_s, pos_mm)         # the points the recorder's decimator kept
        api.publish_movelist(movelist, demo_id)
        api.publish_progress(progress)

Guards, in the order a query meets them (issue 12; docs/security.md):

1. Zenoh itself: TLS / mutual TLS, user/password and ``access_control`` (built from ``zenoh.access``) decide
   who may reach a queryable at all; a denied query never gets here.
2. Bounded work: past ``zenoh.max_inflight`` commands being handled, or past a client's rate
   (``zenoh.rate_limit_per_s`` and ``rate_burst`` per client and command), the query is answered
   ``busy`` / ``rate_limited`` at once, without a task. ``abort`` is never limited.
3. The payload: larger than ``zenoh.max_payload_bytes`` or JSON nested deeper than ``zenoh.max_json_depth``
   is refused before it is parsed (:func:`~smartweldd.api.models.parse_command`).
4. The handler: any exception becomes an error reply; a handler slower than ``command_timeout_s`` gets a
   ``timeout`` reply.

A foreign liveliness token, publisher or queryable on this cell's keys (possible only without access
control) is logged and reported in :attr:`ZenohApi.alerts` and every published Status; it never stops the
daemon.

``put`` is a non-blocking enqueue in Zenoh (about 0.1 ms on loopback, congestion control DROP), so the
publish methods are plain synchronous calls, safe on the event loop.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import Callable, Sequence
from typing import Any

import structlog
import zenoh

from smartweldd.adapters.zenoh_commands import CommandHandler, CommandServer, RateLimiter
from smartweldd.adapters.zenoh_session import (
    ApiError,
    close_session,
    daemon_session_config,
    encoding,
    open_session,
    role_members,
)
from smartweldd.adapters.zenoh_squatters import SquatterWatch
from smartweldd.api.access import role_of
from smartweldd.api.keys import TOPICS, CellKeys
from smartweldd.api.models import (
    COMMANDS,
    ApiModel,
    LivePath,
    MoveListMsg,
    PathPoint,
    Progress,
    Status,
    utc_now,
)
from smartweldd.config import ZenohConfig
from smartweldd.movelist import MoveList

log = structlog.get_logger("smartweldd.zenoh")

#: the payload model of each data topic
TOPIC_MODELS: dict[str, type[ApiModel]] = {
    "status": Status, "movelist": MoveListMsg, "path": LivePath, "progress": Progress}


# ---------------------------------------------------------------------------------------- daemon side

class ZenohApi:
    """The daemon's Zenoh API: publishers, a liveliness token, one queryable per command, a status heartbeat.

    ``handler`` is awaited on the event loop with the validated request model of the command (e.g.
    :class:`~smartweldd.api.models.ExecuteRequest`) and returns the Reply/ErrorReply to send. A handler may
    also raise: StateError becomes an ``rejected`` error reply with its reason, other errors map through
    :func:`~smartweldd.api.models.error_reply`. It is bounded by ``cfg.command_timeout_s``.
    """

    def __init__(self, cfg: ZenohConfig, cell_id: str, handler: CommandHandler, *,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.cfg = cfg
        self.keys = CellKeys(cfg.prefix, cell_id)
        self.cell_id = cell_id
        self._session: zenoh.Session | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._tg: asyncio.TaskGroup | None = None
        self._pubs: dict[str, zenoh.Publisher] = {}
        self._declared: list[Any] = []  # queryables, watchers: undeclared on close
        self._token: zenoh.LivelinessToken | None = None
        self._heartbeat: asyncio.Task[None] | None = None
        self._closing = False
        self._status: Status | None = None
        self._status_since_mono = 0.0
        self._path_demo: str | None = None
        self._path_seq = 0
        self.commands = CommandServer(self, handler, RateLimiter(cfg.rate_limit_per_s, cfg.rate_burst,
                                                                 clock=clock))
        self.squatters = SquatterWatch(self)
        #: what is wrong on this cell's keys (squatted token, foreign publisher or queryable), for people
        self.alerts = self.squatters.alerts
        #: commands answered by the handler so far (for tests and diagnostics)
        self.commands_handled = 0

    # ---- lifecycle
    async def __aenter__(self) -> ZenohApi:
        await self.open()
        return self

    async def __aexit__(self, *exc: Any) -> None:
        await self.close(*exc)

    async def open(self) -> None:
        self._loop = asyncio.get_running_loop()
        what = (f"mode {self.cfg.mode}, listen {self.cfg.listen if self.cfg.mode != 'client' else []}, "
                f"connect {self.cfg.connect}")
        self._session = await open_session(daemon_session_config(self.cfg, self.cell_id), what)
        try:
            s = self._session
            await self.squatters.check_cell_is_free(s)
            for topic in TOPICS:
                # REMOTE: HMIs are other sessions; our own squatter watch (a local subscriber) must neither
                # receive our samples nor count as an HMI for wait_for_subscriber
                self._pubs[topic] = s.declare_publisher(self.keys.topic(topic),
                                                        encoding=encoding(TOPIC_MODELS[topic]),
                                                        allowed_destination=zenoh.Locality.REMOTE)
            for name in COMMANDS:
                self._declared.append(s.declare_queryable(
                    self.keys.cmd(name),
                    zenoh.handlers.Callback(self.commands.callback(name), indirect=False)))
            self.squatters.watch_tokens(s)
            self._token = s.liveliness().declare_token(self.keys.alive)
            self.squatters.token_declared()
            self.squatters.watch_keys(s)
        except BaseException:
            await close_session(self._session)
            self._session = None
            raise
        self._tg = asyncio.TaskGroup()
        await self._tg.__aenter__()
        self._heartbeat = self._tg.create_task(self._heartbeat_loop(), name=f"zenoh-heartbeat-{self.cell_id}")
        if self.cfg.insecure_listeners():
            # allowed only by zenoh.allow_insecure (config.py refuses it otherwise); said at every start
            log.warning("zenoh_insecure_listener", listen=self.cfg.insecure_listeners(),
                        reason="anyone who can reach these endpoints can command the cell "
                               "(zenoh.allow_insecure = true)")
        log.info("zenoh_api_open", key=self.keys.base, mode=self.cfg.mode, listen=self.cfg.listen,
                 connect=self.cfg.connect, tls=self.cfg.tls.certificate is not None,
                 mtls=self.cfg.tls.enable_mtls, usrpwd=self.cfg.auth.dictionary_file is not None,
                 access_control=self.cfg.access.enabled)

    async def close(self, *exc: Any) -> None:
        """Stop taking commands, let in-flight ones answer (bounded), withdraw the token, close."""
        if self._session is None or self._closing:
            return
        self._closing = True
        if self._heartbeat is not None:
            self._heartbeat.cancel()
        for q in self._declared:
            with contextlib.suppress(zenoh.ZError):
                q.undeclare()
        if self.commands.tasks:
            _, pending = await asyncio.wait(set(self.commands.tasks), timeout=1.0)
            for t in pending:
                t.cancel()
        # only a cancellation is handed to the group (it may be the group's own, after a task failed); any
        # other exception of the body propagates as it is
        cancelled = bool(exc) and exc[0] is not None and issubclass(exc[0], asyncio.CancelledError)
        try:
            if self._tg is not None:
                # a task that failed (a bug) surfaces here as an ExceptionGroup, after the cleanup below
                await self._tg.__aexit__(*(exc if cancelled else (None, None, None)))
        finally:
            self._tg = None
            if self._token is not None:
                with contextlib.suppress(zenoh.ZError):
                    self._token.undeclare()  # HMIs see the DELETE within ms instead of after the lease
            await close_session(self._session)
            self._session = None
            log.info("zenoh_api_closed", key=self.keys.base)

    # ---- publishing (synchronous: put is a non-blocking enqueue)
    def _put(self, topic: str, payload: bytes) -> None:
        pub = self._pubs.get(topic)
        if pub is None or self._session is None:
            return  # not open (yet/any more): telemetry is best-effort, the daemon must not fail over it
        try:
            pub.put(payload)
        except zenoh.ZError as exc:
            log.warning("zenoh_put_failed", topic=topic, error=str(exc))

    def status_now(self) -> Status | None:
        """The last published status, refreshed (stamp, age, alerts): what the heartbeat sends."""
        if self._status is None:
            return None
        return self._status.model_copy(update={
            "stamp": utc_now(), "age_s": max(0.0, time.monotonic() - self._status_since_mono),
            "alerts": list(self.alerts)})

    def publish_status(self, status: Status) -> None:
        """Publish a status now and make it the one the heartbeat repeats."""
        if status.cell_id != self.cell_id:
            raise ValueError(f"status of cell {status.cell_id!r} given to the API of cell {self.cell_id!r}")
        self._status = status
        self._status_since_mono = time.monotonic() - status.age_s
        if self.alerts:
            status = status.model_copy(update={"alerts": list(self.alerts)})
        self._put("status", status.to_json_bytes())

    def publish_movelist(self, movelist: MoveList | MoveListMsg | dict[str, Any],
                         demo_id: str | None = None) -> MoveListMsg:
        msg = movelist if isinstance(movelist, MoveListMsg) else MoveListMsg.from_movelist(movelist, demo_id)
        self._put("movelist", msg.to_json_bytes())
        return msg

    def publish_progress(self, progress: Progress) -> None:
        self._put("progress", progress.to_json_bytes())

    def publish_path(self, t_s: float | Sequence[float], pos_mm: Sequence[float] | Sequence[Sequence[float]],
                     demo_id: str | None = None) -> int:
        """Publish TCP samples (one point, or arrays ``t_s[N]``, ``pos_mm[N][3]``) in one LivePath message, as
        given: the caller decimates (the daemon's recorder owns the one PathDecimator). A new ``demo_id``
        restarts ``seq``. Returns the number of points published."""
        if demo_id != self._path_demo:
            self._path_demo, self._path_seq = demo_id, 0
        times: list[float]
        positions: list[Any]
        if isinstance(t_s, int | float):
            times, positions = [float(t_s)], [pos_mm]
        else:
            times, positions = [float(t) for t in t_s], list(pos_mm)
        kept = [PathPoint(t_s=t, pos_mm=(float(p[0]), float(p[1]), float(p[2])))
                for t, p in zip(times, positions, strict=True)]
        if not kept:
            return 0
        msg = LivePath(demo_id=demo_id, seq=self._path_seq, points=kept)
        self._path_seq += 1
        self._put("path", msg.to_json_bytes())
        return len(kept)

    async def wait_for_subscriber(self, topic: str = "status", timeout_s: float = 5.0) -> bool:
        """True once some HMI subscribes to ``topic`` of this cell, False after ``timeout_s`` (e.g. a replay
        that should not publish into the void). Event-driven through Zenoh's matching listener."""
        pub = self._pubs.get(topic)
        if pub is None:
            raise ApiError("the Zenoh API is not open")
        loop = asyncio.get_running_loop()
        matched = asyncio.Event()

        def on_status(status: zenoh.MatchingStatus) -> None:  # Zenoh thread
            if status.matching:
                with contextlib.suppress(RuntimeError):
                    loop.call_soon_threadsafe(matched.set)

        listener = pub.declare_matching_listener(zenoh.handlers.Callback(on_status, indirect=False))
        try:
            # checked after declaring, so a match in between is not lost (the 1.10 stub says bool; at run
            # time it is a MatchingStatus)
            if bool(getattr(pub.matching_status, "matching", pub.matching_status)):
                return True
            async with asyncio.timeout(timeout_s):
                await matched.wait()
            return True
        except TimeoutError:
            return False
        finally:
            with contextlib.suppress(zenoh.ZError):
                listener.undeclare()

    async def _heartbeat_loop(self) -> None:
        while True:
            await asyncio.sleep(self.cfg.status_heartbeat_s)
            st = self.status_now()
            if st is not None:
                self._put("status", st.to_json_bytes())

    async def wait_for_alert(self, *fragments: str, timeout_s: float = 5.0) -> str:
        """The first alert containing one of ``fragments`` (now or later); TimeoutError after ``timeout_s``."""
        return await self.squatters.wait_for_alert(*fragments, timeout_s=timeout_s)


def connected_sessions(api: ZenohApi) -> list[dict[str, Any]]:
    """The remote sessions connected now: zid, identity (certificate CN; None under user/password, which
    Zenoh 1.10 does not expose) and the role that identity has."""
    if api._session is None:
        return []
    members = role_members(api.cfg)
    out = []
    for link in api._session.info.links():
        ident = link.auth_identifier
        out.append({"zid": str(link.zid), "identity": ident, "role": role_of(members, ident),
                    "src": link.dst})
    return out
