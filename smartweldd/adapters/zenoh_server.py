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
import collections
import contextlib
import time
from collections.abc import Awaitable, Callable, Sequence
from typing import Any

import structlog
import zenoh

from smartweldd.adapters.zenoh_session import (
    ApiError,
    close_session,
    daemon_session_config,
    encoding,
    open_session,
    role_members,
)
from smartweldd.api.access import role_of
from smartweldd.api.keys import TOPICS, CellKeys
from smartweldd.api.models import (
    COMMANDS,
    ApiModel,
    Command,
    CommandRequest,
    ErrorInfo,
    ErrorReply,
    LivePath,
    MoveListMsg,
    PathPoint,
    Progress,
    Reply,
    Status,
    error_reply,
    parse_command,
    utc_now,
)
from smartweldd.config import ZenohConfig
from smartweldd.errors import BadInputError
from smartweldd.movelist import MoveList

log = structlog.get_logger("smartweldd.zenoh")

CommandHandler = Callable[[Command], Awaitable[Reply | ErrorReply]]

#: the payload model of each data topic
TOPIC_MODELS: dict[str, type[ApiModel]] = {
    "status": Status, "movelist": MoveListMsg, "path": LivePath, "progress": Progress}
#: commands no limit may refuse: stopping must always get through
UNLIMITED_COMMANDS = frozenset({"abort"})
#: distinct alerts kept (a flood of foreign keys must not grow memory or the status message)
MAX_ALERTS = 8


# ---------------------------------------------------------------------------------------- rate limit

class RateLimiter:
    """Token buckets per (client, command), on an injectable monotonic clock; at most ``max_clients``
    buckets are kept (least recently used dropped), so a flood of made-up client ids costs bounded memory.

    Zenoh does not tell a queryable who sent a query; the client is the query's ``source_info`` zid when the
    querier stamps one, else one shared "unidentified" client. Combined with ``max_inflight`` and the
    exemption of abort, a flooding client can delay only other unidentified clients' commands of the same
    name, never status publishing or abort."""

    def __init__(self, rate_per_s: float, burst: int, *, max_clients: int = 1024,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.rate_per_s = rate_per_s
        self.burst = float(burst)
        self.max_clients = max_clients
        self._clock = clock
        self._buckets: collections.OrderedDict[tuple[str, str], tuple[float, float]] = collections.OrderedDict()

    def allow(self, client: str, command: str) -> bool:
        now = self._clock()
        key = (client, command)
        tokens, last = self._buckets.pop(key, (self.burst, now))
        tokens = min(self.burst, tokens + (now - last) * self.rate_per_s)
        ok = tokens >= 1.0
        self._buckets[key] = (tokens - 1.0 if ok else tokens, now)
        while len(self._buckets) > self.max_clients:
            self._buckets.popitem(last=False)
        return ok

    def __len__(self) -> int:
        return len(self._buckets)


def _client_of(query: zenoh.Query) -> str:
    try:
        info = query.source_info
    except Exception:  # unstable API: absent in some builds
        return "unidentified"
    return str(info.source_id.zid) if info is not None else "unidentified"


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
        self._handler = handler
        self._session: zenoh.Session | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._tg: asyncio.TaskGroup | None = None
        self._pubs: dict[str, zenoh.Publisher] = {}
        self._declared: list[Any] = []  # queryables, watchers: undeclared on close
        self._token: zenoh.LivelinessToken | None = None
        self._own_token = False
        self._tokens_seen = 0
        self._tasks: set[asyncio.Task[None]] = set()
        self._heartbeat: asyncio.Task[None] | None = None
        self._closing = False
        self._status: Status | None = None
        self._status_since_mono = 0.0
        self._path_demo: str | None = None
        self._path_seq = 0
        self._limiter = RateLimiter(cfg.rate_limit_per_s, cfg.rate_burst, clock=clock)
        #: what is wrong on this cell's keys (squatted token, foreign publisher or queryable), for people
        self.alerts: list[str] = []
        self._alerted = asyncio.Event()
        #: counters for tests and the daemon's diagnostics
        self.commands_handled = 0
        self.commands_refused = 0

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
            await self._check_cell_is_free(s)
            for topic in TOPICS:
                # REMOTE: HMIs are other sessions; our own squatter watch (a local subscriber) must neither
                # receive our samples nor count as an HMI for wait_for_subscriber
                self._pubs[topic] = s.declare_publisher(self.keys.topic(topic),
                                                        encoding=encoding(TOPIC_MODELS[topic]),
                                                        allowed_destination=zenoh.Locality.REMOTE)
            for name in COMMANDS:
                self._declared.append(s.declare_queryable(
                    self.keys.cmd(name),
                    zenoh.handlers.Callback(self._query_callback(name), indirect=False)))
            self._watch_tokens(s)
            self._token = s.liveliness().declare_token(self.keys.alive)
            self._own_token = True
            self._watch_for_squatters(s)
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

    def alert(self, what: str, **kw: Any) -> None:
        """Log and report something wrong on this cell's keys (a squatter); never raises."""
        if what not in self.alerts:
            log.error("zenoh_squatter", key=self.keys.base, alert=what, **kw)
            if len(self.alerts) >= MAX_ALERTS:
                self.alerts.pop(0)
            self.alerts.append(what)
            self._alerted.set()
            if self._status is not None:
                self._put("status", self._current_status().to_json_bytes())

    async def wait_for_alert(self, *fragments: str, timeout_s: float = 5.0) -> str:
        """The first alert containing one of ``fragments`` (now or later); TimeoutError after ``timeout_s``."""
        async with asyncio.timeout(timeout_s):
            while True:
                for a in self.alerts:
                    if any(f in a for f in fragments):
                        return a
                self._alerted.clear()
                await self._alerted.wait()

    async def _check_cell_is_free(self, s: zenoh.Session) -> None:
        """Report when another session already holds this cell's liveliness token (another daemon, or a
        squatter): two daemons answering ``execute`` for one cell id would move two robots on one click, but
        a squatter must not be able to keep the real daemon from starting either."""
        if self.cfg.connect and self.cfg.mode != "client":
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
                log.warning("zenoh_not_connected_yet", connect=self.cfg.connect)
            finally:
                with contextlib.suppress(zenoh.ZError):
                    listener.undeclare()
        try:
            replies = await asyncio.to_thread(lambda: list(s.liveliness().get(self.keys.alive, timeout=0.5)))
        except zenoh.ZError as exc:
            log.warning("zenoh_liveliness_check_failed", error=str(exc))
            return
        if any(r.ok is not None for r in replies):
            self.alert(f"another session holds {self.keys.alive}: a second daemon with daemon.cell_id "
                       f"{self.cell_id!r}, or a squatter; HMIs may get two answers")

    def _watch_tokens(self, s: zenoh.Session) -> None:
        """Count the liveliness tokens on our key (declared before ours, with history): one before ours, or
        two at once, means someone else holds it - found even when the start-up get raced the network."""
        loop = asyncio.get_running_loop()

        def on_token(put: bool) -> None:  # on the loop
            self._tokens_seen += 1 if put else -1
            if put and (not self._own_token or self._tokens_seen > 1):
                self.alert(f"another session holds {self.keys.alive}: a second daemon with daemon.cell_id "
                           f"{self.cell_id!r}, or a squatter; HMIs may get two answers")

        def on_sample(sample: zenoh.Sample) -> None:  # Zenoh thread
            put = sample.kind == zenoh.SampleKind.PUT
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(on_token, put)

        with contextlib.suppress(zenoh.ZError):
            self._declared.append(s.liveliness().declare_subscriber(
                self.keys.alive, zenoh.handlers.Callback(on_sample, indirect=False), history=True))

    def _watch_for_squatters(self, s: zenoh.Session) -> None:
        """Keep watching: a remote publisher on our topics or a remote queryable on our commands is someone
        pretending to be this cell."""
        loop = asyncio.get_running_loop()

        def on_foreign_sample(sample: zenoh.Sample) -> None:  # Zenoh thread
            key = str(sample.key_expr)
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(self.alert, f"a foreign session publishes on {key}")

        with contextlib.suppress(zenoh.ZError, TypeError):
            self._declared.append(s.declare_subscriber(
                f"{self.keys.base}/**", zenoh.handlers.Callback(on_foreign_sample, indirect=False),
                allowed_origin=zenoh.Locality.REMOTE))
        for name in COMMANDS:
            key = self.keys.cmd(name)
            with contextlib.suppress(zenoh.ZError, TypeError, AttributeError):
                querier = s.declare_querier(key, allowed_destination=zenoh.Locality.REMOTE)

                def on_match(status: Any, key: str = key) -> None:  # Zenoh thread
                    if getattr(status, "matching", status):
                        with contextlib.suppress(RuntimeError):
                            loop.call_soon_threadsafe(self.alert, f"a foreign session answers {key}")

                self._declared.append(querier.declare_matching_listener(
                    zenoh.handlers.Callback(on_match, indirect=False)))
                self._declared.append(querier)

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
        if self._tasks:
            _, pending = await asyncio.wait(set(self._tasks), timeout=1.0)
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

    def _current_status(self) -> Status:
        assert self._status is not None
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

    @property
    def last_status(self) -> Status | None:
        return self._status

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
            if self._status is not None:
                self._put("status", self._current_status().to_json_bytes())

    # ---- commands
    def _query_callback(self, name: str) -> Callable[[zenoh.Query], None]:
        def on_query(query: zenoh.Query) -> None:  # Zenoh thread: hand over, nothing else
            loop = self._loop
            try:
                assert loop is not None
                loop.call_soon_threadsafe(self._spawn, name, query)
            except (RuntimeError, AssertionError):  # the loop is gone: end the get now instead of at timeout
                query.drop()
        return on_query

    def _refuse(self, name: str, query: zenoh.Query, code: str, reason: str) -> None:
        self.commands_refused += 1
        self._answer(name, query, ErrorReply(command=name, error=ErrorInfo(code=code, reason=reason)))  # type: ignore[arg-type]
        with contextlib.suppress(zenoh.ZError):
            query.drop()

    def _spawn(self, name: str, query: zenoh.Query) -> None:
        """On the loop: the cheap checks that need no task (so a flood costs no memory), then one task."""
        if self._closing or self._tg is None:
            self._refuse(name, query, "shutting_down", "the daemon is shutting down")
            return
        if name not in UNLIMITED_COMMANDS:
            if len(self._tasks) >= self.cfg.max_inflight:
                self._refuse(name, query, "busy", f"{len(self._tasks)} commands are being handled; try again")
                return
            client = _client_of(query)
            if not self._limiter.allow(client, name):
                if self.commands_refused % 100 == 0:  # a flood logs one line per 100 refusals
                    log.warning("zenoh_rate_limited", command=name, client=client,
                                refused=self.commands_refused + 1)
                self._refuse(name, query, "rate_limited",
                             f"more than {self.cfg.rate_limit_per_s:g} {name} per second from this client")
                return
        task = self._tg.create_task(self._serve(name, query), name=f"zenoh-cmd-{name}")
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def _serve(self, name: str, query: zenoh.Query) -> None:
        result: Reply | ErrorReply
        try:
            try:
                size = len(query.payload) if query.payload is not None else 0
                if size > self.cfg.max_payload_bytes:
                    raise BadInputError(f"{name}: payload of {size} bytes is over the limit of "
                                        f"{self.cfg.max_payload_bytes} (zenoh.max_payload_bytes)")
                payload = query.payload.to_bytes() if query.payload is not None else b""
                request = parse_command(name, payload, max_depth=self.cfg.max_json_depth)
            except BadInputError as exc:
                result = ErrorReply(command=name, error=ErrorInfo(
                    code="invalid_request", reason=exc.message, field=exc.key))
            else:
                result = await self._handle(name, request)
        except asyncio.CancelledError:
            self._answer(name, query, ErrorReply(command=name, error=ErrorInfo(
                code="shutting_down", reason="the daemon stopped while handling the command")))
            with contextlib.suppress(zenoh.ZError):
                query.drop()
            raise
        except Exception as exc:  # every exception becomes an answer; the daemon logs the bug
            log.exception("zenoh_command_crashed", command=name)
            result = error_reply(name, exc)
        try:
            self._answer(name, query, result)
        finally:
            with contextlib.suppress(zenoh.ZError):
                query.drop()

    async def _handle(self, name: str, request: CommandRequest) -> Reply | ErrorReply:
        t0 = time.perf_counter()
        try:
            async with asyncio.timeout(self.cfg.command_timeout_s):
                result = await self._handler(request)  # type: ignore[arg-type]
            if not isinstance(result, Reply | ErrorReply):
                raise TypeError(f"command handler returned {type(result).__name__}, not Reply/ErrorReply")
        except TimeoutError:
            result = ErrorReply(command=name, error=ErrorInfo(
                code="timeout", reason=f"{name} was not handled within {self.cfg.command_timeout_s} s"))
        except Exception as exc:
            result = error_reply(name, exc)
            if result.error.code == "internal":
                log.exception("zenoh_command_crashed", command=name)
        self.commands_handled += 1
        log.info("zenoh_command", command=name, ok=result.ok,
                 error=result.error.code if isinstance(result, ErrorReply) else None,
                 ms=round((time.perf_counter() - t0) * 1e3, 2))
        return result

    def _answer(self, name: str, query: zenoh.Query, result: Reply | ErrorReply) -> None:
        try:
            if isinstance(result, Reply):
                query.reply(self.keys.cmd(name), result.to_json_bytes(), encoding=encoding(Reply))
            else:
                query.reply_err(result.to_json_bytes(), encoding=encoding(ErrorReply))
        except zenoh.ZError as exc:  # the querier gave up (timeout) or the session is closing
            log.warning("zenoh_reply_failed", command=name, error=str(exc))

    # ---- who is connected (for the log: every session's identity and role)
    def sessions(self) -> list[dict[str, Any]]:
        """The remote sessions connected now: zid, identity (certificate CN; None under user/password, which
        Zenoh 1.10 does not expose) and the role that identity has."""
        if self._session is None:
            return []
        members = role_members(self.cfg)
        out = []
        for link in self._session.info.links():
            ident = link.auth_identifier
            out.append({"zid": str(link.zid), "identity": ident, "role": role_of(members, ident),
                        "src": link.dst})
        return out
