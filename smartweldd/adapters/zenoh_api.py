"""The Zenoh HMI API: the daemon side (:class:`ZenohApi`) and a client (:class:`ZenohClient`).

zenoh-python 1.x is synchronous and calls our callbacks on its own threads. The bridge to asyncio is the
same everywhere in this module: a callback does nothing but copy the bytes it needs and hand them to the
event loop with ``loop.call_soon_threadsafe``; all parsing, handling and replying happens on the loop. A
queryable hands its ``Query`` to a task that replies and then ``drop()`` s it - dropping is what ends the
querier's ``get`` (a query left to the garbage collector can keep an HMI waiting for its whole timeout).

The daemon only needs::

    async with ZenohApi(cfg.zenoh, cfg.daemon.cell_id, handler) as api:   # handler(cmd) -> Reply | ErrorReply
        api.publish_status(status)            # on every change (a heartbeat repeats it)
        api.publish_path(t_s, pos_mm)         # every TCP sample while recording; decimated here
        api.publish_movelist(movelist, demo_id)
        api.publish_progress(progress)

``put`` is a non-blocking enqueue in Zenoh (about 0.1 ms on loopback, congestion control DROP), so the
publish methods are plain synchronous calls, safe on the event loop.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import time
from collections.abc import Awaitable, Callable, Sequence
from dataclasses import dataclass
from typing import Any, Self

import structlog
import zenoh

from smartweldd.api.keys import ALIVE, TOPICS, CellKeys, cell_id_of, topic_of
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
from smartweldd.errors import BadInputError, LinkError
from smartweldd.movelist import MoveList

log = structlog.get_logger("smartweldd.zenoh")

CommandHandler = Callable[[Command], Awaitable[Reply | ErrorReply]]

#: the payload model of each data topic
TOPIC_MODELS: dict[str, type[ApiModel]] = {
    "status": Status, "movelist": MoveListMsg, "path": LivePath, "progress": Progress}
_MODEL_TOPICS: dict[type[ApiModel], str] = {v: k for k, v in TOPIC_MODELS.items()}


class ApiError(LinkError):
    """A Zenoh API call failed: the session could not open, or a command got no (usable) answer."""


def encoding(model: type[ApiModel]) -> zenoh.Encoding:
    """``application/json;smartweld.Status/1`` and the like: lets any Zenoh tool tell the payloads apart."""
    return zenoh.Encoding.APPLICATION_JSON.with_schema(model.SCHEMA)


# --------------------------------------------------------------------------------------------- config

def session_config(mode: str, *, listen: Sequence[str] = (), connect: Sequence[str] = (),
                   multicast_scouting: bool = False) -> zenoh.Config:
    """A zenoh.Config that sets the network explicitly (Zenoh's defaults listen on every interface and
    scout by multicast, which on a plant network would join whatever else is there)."""
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    # a client never listens; a router/peer listens only where told (possibly nowhere)
    conf.insert_json5("listen/endpoints", json.dumps([] if mode == "client" else list(listen)))
    conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    if mode != "client" and connect:
        # a daemon must come up even while the plant router is down; Zenoh keeps retrying in the background.
        # (A client cannot: its open fails at once if no router answers, which ApiError reports.)
        conf.insert_json5("connect/exit_on_failure", "false")
    conf.insert_json5("scouting/multicast/enabled", json.dumps(bool(multicast_scouting)))
    if mode == "router" or not multicast_scouting:
        # the open otherwise waits ~0.5 s for scouting answers that cannot come (or do not matter to a router)
        conf.insert_json5("scouting/delay", "0")
    return conf


def daemon_session_config(cfg: ZenohConfig) -> zenoh.Config:
    return session_config(cfg.mode, listen=cfg.listen, connect=cfg.connect,
                          multicast_scouting=cfg.multicast_scouting)


async def open_session(conf: zenoh.Config, what: str) -> zenoh.Session:
    """Open a session off the event loop; failures become ApiError naming the endpoints."""
    try:
        return await asyncio.to_thread(zenoh.open, conf)
    except zenoh.ZError as exc:
        raise ApiError(f"cannot open the Zenoh session ({what}): {str(exc).split(' at ')[0]}") from exc


async def close_session(session: zenoh.Session) -> None:
    with contextlib.suppress(zenoh.ZError):
        await asyncio.to_thread(session.close)


# ------------------------------------------------------------------------------------------ decimation

class PathDecimator:
    """Keeps at most ``rate_hz`` TCP points per second of *sample* time (not wall time, so a replayed or
    sped-up recording decimates the same). A time that goes backwards means a new recording: start over."""

    def __init__(self, rate_hz: float) -> None:
        if not (rate_hz > 0 and math.isfinite(rate_hz)):
            raise ValueError(f"rate_hz must be positive, got {rate_hz}")
        self.period_s = 1.0 / rate_hz
        self._next_t: float | None = None

    def reset(self) -> None:
        self._next_t = None

    def keep(self, t_s: float) -> bool:
        """True if the sample at ``t_s`` is to be published."""
        if self._next_t is not None and t_s < self._next_t - self.period_s:
            self._next_t = None  # time went back past the last kept point: a new recording
        if self._next_t is not None and t_s < self._next_t:
            return False
        # advance on a fixed grid, so jitter in the sample times does not slow the rate; after a gap, restart
        nxt = t_s + self.period_s if self._next_t is None else self._next_t + self.period_s
        self._next_t = nxt if nxt > t_s else t_s + self.period_s
        return True


# ---------------------------------------------------------------------------------------- daemon side

class ZenohApi:
    """The daemon's Zenoh API: publishers, a liveliness token, one queryable per command, a status heartbeat.

    ``handler`` is awaited on the event loop with the validated request model of the command (e.g.
    :class:`~smartweldd.api.models.ExecuteRequest`) and returns the Reply/ErrorReply to send. A handler may
    also raise: StateError becomes an ``rejected`` error reply with its reason, other errors map through
    :func:`~smartweldd.api.models.error_reply`. It is bounded by ``cfg.command_timeout_s``.
    """

    def __init__(self, cfg: ZenohConfig, cell_id: str, handler: CommandHandler) -> None:
        self.cfg = cfg
        self.keys = CellKeys(cfg.prefix, cell_id)
        self.cell_id = cell_id
        self._handler = handler
        self._session: zenoh.Session | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._pubs: dict[str, zenoh.Publisher] = {}
        self._queryables: list[zenoh.Queryable[Any]] = []
        self._token: zenoh.LivelinessToken | None = None
        self._tasks: set[asyncio.Task[None]] = set()
        self._heartbeat: asyncio.Task[None] | None = None
        self._closing = False
        self._status: Status | None = None
        self._status_since_mono = 0.0
        self._decimator = PathDecimator(cfg.path_decimation_hz)
        self._path_demo: str | None = None
        self._path_seq = 0
        #: counters for tests and the daemon's diagnostics
        self.commands_handled = 0

    # ---- lifecycle
    async def __aenter__(self) -> ZenohApi:
        await self.open()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    async def open(self) -> None:
        self._loop = asyncio.get_running_loop()
        what = (f"mode {self.cfg.mode}, listen {self.cfg.listen if self.cfg.mode != 'client' else []}, "
                f"connect {self.cfg.connect}")
        self._session = await open_session(daemon_session_config(self.cfg), what)
        try:
            s = self._session
            await self._check_cell_is_free(s)
            for topic in TOPICS:
                self._pubs[topic] = s.declare_publisher(self.keys.topic(topic),
                                                        encoding=encoding(TOPIC_MODELS[topic]))
            for name in COMMANDS:
                self._queryables.append(s.declare_queryable(
                    self.keys.cmd(name),
                    zenoh.handlers.Callback(self._query_callback(name), indirect=False)))
            self._token = s.liveliness().declare_token(self.keys.alive)
        except BaseException:
            await close_session(self._session)
            self._session = None
            raise
        self._heartbeat = asyncio.create_task(self._heartbeat_loop(), name=f"zenoh-heartbeat-{self.cell_id}")
        log.info("zenoh_api_open", key=self.keys.base, mode=self.cfg.mode, listen=self.cfg.listen,
                 connect=self.cfg.connect)

    async def _check_cell_is_free(self, s: zenoh.Session) -> None:
        """Refuse to start when another daemon already holds this cell's liveliness token: two daemons
        answering ``execute`` for one cell id would move two robots on one click."""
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
        replies = await asyncio.to_thread(lambda: list(s.liveliness().get(self.keys.alive, timeout=0.5)))
        if any(r.ok is not None for r in replies):
            raise ApiError(f"another daemon already serves cell {self.cell_id!r} on this Zenoh network "
                           f"({self.keys.alive} is alive); give each cell its own daemon.cell_id")

    async def close(self) -> None:
        """Stop taking commands, let in-flight ones answer (bounded), withdraw the token, close."""
        if self._session is None or self._closing:
            return
        self._closing = True
        if self._heartbeat is not None:
            self._heartbeat.cancel()
            await asyncio.wait([self._heartbeat])  # (unlike awaiting it, never swallows our own cancellation)
        for q in self._queryables:
            with contextlib.suppress(zenoh.ZError):
                q.undeclare()
        if self._tasks:
            _, pending = await asyncio.wait(set(self._tasks), timeout=1.0)
            for t in pending:
                t.cancel()
            if pending:
                await asyncio.wait(pending, timeout=1.0)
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

    def publish_status(self, status: Status) -> None:
        """Publish a status now and make it the one the heartbeat repeats."""
        if status.cell_id != self.cell_id:
            raise ValueError(f"status of cell {status.cell_id!r} given to the API of cell {self.cell_id!r}")
        self._status = status
        self._status_since_mono = time.monotonic() - status.age_s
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
        """Offer TCP samples (one point, or arrays ``t_s[N]``, ``pos_mm[N][3]``); the ones the decimator keeps
        go out in one LivePath message. A new ``demo_id`` restarts decimation and ``seq``. Returns the
        number of points published."""
        if demo_id != self._path_demo:
            self._path_demo, self._path_seq = demo_id, 0
            self._decimator.reset()
        times: list[float]
        positions: list[Any]
        if isinstance(t_s, int | float):
            times, positions = [float(t_s)], [pos_mm]
        else:
            times, positions = [float(t) for t in t_s], list(pos_mm)
        kept = [PathPoint(t_s=t, pos_mm=(float(p[0]), float(p[1]), float(p[2])))
                for t, p in zip(times, positions, strict=True) if self._decimator.keep(t)]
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
                st = self._status.model_copy(update={
                    "stamp": utc_now(),
                    "age_s": max(0.0, time.monotonic() - self._status_since_mono)})
                self._put("status", st.to_json_bytes())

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

    def _spawn(self, name: str, query: zenoh.Query) -> None:
        if self._closing:
            self._answer(name, query, ErrorReply(command=name, error=ErrorInfo(
                code="shutting_down", reason="the daemon is shutting down")))
            with contextlib.suppress(zenoh.ZError):
                query.drop()
            return
        task = asyncio.get_running_loop().create_task(self._serve(name, query), name=f"zenoh-cmd-{name}")
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def _serve(self, name: str, query: zenoh.Query) -> None:
        result: Reply | ErrorReply
        try:
            payload = query.payload.to_bytes() if query.payload is not None else b""
            try:
                request = parse_command(name, payload)
            except BadInputError as exc:
                result = ErrorReply(command=name, error=ErrorInfo(
                    code="invalid_request", reason=exc.message, field=exc.key))
            else:
                result = await self._handle(name, request)
            self._answer(name, query, result)
        except asyncio.CancelledError:
            self._answer(name, query, ErrorReply(command=name, error=ErrorInfo(
                code="shutting_down", reason="the daemon stopped while handling the command")))
            raise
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


# ----------------------------------------------------------------------------------------- client side

@dataclass(frozen=True)
class ClientEvent:
    """Something a client saw: a payload on a topic of a cell, or the cell's daemon coming/going."""

    #: status | movelist | path | progress | alive
    topic: str
    cell_id: str
    payload: ApiModel | None = None
    #: for topic ``alive``: True when the daemon's token appeared, False when it went away
    alive: bool | None = None


class ZenohClient:
    """An HMI's view of one cell (or of every cell, ``cell_id="*"``) as an async context manager.

    Events arrive on :attr:`events` (an asyncio.Queue of :class:`ClientEvent`); :meth:`command` sends a
    command and returns the daemon's JSON answer as a dict (``{"ok": true, ...}`` or
    ``{"ok": false, "error": ...}``).
    """

    def __init__(self, connect: Sequence[str] = ("tcp/127.0.0.1:7447",), *, prefix: str = "smartweld",
                 cell_id: str = "cell1", timeout_s: float = 2.0, mode: str = "client",
                 listen: Sequence[str] = (), multicast_scouting: bool = False, subscribe: bool = True,
                 max_queue: int = 10_000) -> None:
        self.keys = CellKeys(prefix, cell_id)
        self.prefix = prefix
        self.connect = list(connect)
        self.timeout_s = timeout_s
        self._conf = session_config(mode, listen=listen, connect=connect,
                                    multicast_scouting=multicast_scouting)
        self._subscribe = subscribe
        self.events: asyncio.Queue[ClientEvent] = asyncio.Queue(maxsize=max_queue)
        self._session: zenoh.Session | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._subs: list[Any] = []
        #: samples that did not parse (another API version, a foreign publisher); events lost to a full queue
        self.invalid = 0
        self.dropped = 0

    async def __aenter__(self) -> Self:
        self._loop = asyncio.get_running_loop()
        self._session = await open_session(self._conf, f"client of {self.keys.base}, connect {self.connect}")
        try:
            if self._subscribe:
                for topic in TOPICS:
                    self._subs.append(self._session.declare_subscriber(
                        self.keys.topic(topic), zenoh.handlers.Callback(self._on_sample, indirect=False)))
                self._subs.append(self._session.liveliness().declare_subscriber(
                    self.keys.alive, zenoh.handlers.Callback(self._on_sample, indirect=False), history=True))
        except BaseException:
            await close_session(self._session)
            self._session = None
            raise
        return self

    async def __aexit__(self, *exc: object) -> None:
        if self._session is not None:
            for sub in self._subs:
                with contextlib.suppress(zenoh.ZError):
                    sub.undeclare()
            await close_session(self._session)
            self._session = None

    # ---- subscriptions
    def _on_sample(self, sample: zenoh.Sample) -> None:  # Zenoh thread: copy out, hand over
        item = (str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT, sample.payload.to_bytes())
        with contextlib.suppress(RuntimeError):  # loop closed: the client is gone
            self._loop.call_soon_threadsafe(self._deliver, *item)  # type: ignore[union-attr]

    def _deliver(self, key: str, put: bool, data: bytes) -> None:
        cell, topic = cell_id_of(self.prefix, key), topic_of(self.prefix, key)
        if cell is None or topic is None:
            self.invalid += 1
            return
        if topic == ALIVE:
            event = ClientEvent("alive", cell, alive=put)
        elif topic in TOPIC_MODELS and put:
            try:
                event = ClientEvent(topic, cell, payload=TOPIC_MODELS[topic].model_validate_json(data))
            except ValueError as exc:
                self.invalid += 1
                log.warning("zenoh_invalid_sample", key=key, error=str(exc).splitlines()[0])
                return
        else:
            return
        try:
            self.events.put_nowait(event)
        except asyncio.QueueFull:
            self.dropped += 1

    async def next_event(self, *, topics: Sequence[str] | None = None,
                         timeout_s: float | None = None) -> ClientEvent:
        """The next event (on one of ``topics``, others are skipped); TimeoutError after ``timeout_s``."""
        async with asyncio.timeout(self.timeout_s if timeout_s is None else timeout_s):
            while True:
                ev = await self.events.get()
                if topics is None or ev.topic in topics:
                    return ev

    async def wait_for(self, predicate: Callable[[ClientEvent], bool], *,
                       timeout_s: float | None = None) -> ClientEvent:
        """The first event for which ``predicate`` holds; TimeoutError after ``timeout_s``."""
        async with asyncio.timeout(self.timeout_s if timeout_s is None else timeout_s):
            while True:
                ev = await self.events.get()
                if predicate(ev):
                    return ev

    # ---- commands
    async def command(self, name: str,
                      payload: dict[str, Any] | CommandRequest | str | bytes | None = None, *,
                      cell_id: str | None = None, timeout_s: float | None = None) -> dict[str, Any]:
        """Send command ``name`` and return the daemon's answer (``ok`` true or false) as a dict.

        The payload is sent as given (a dict as JSON), so a client can also send an invalid one and read the
        daemon's ``invalid_request`` error. Raises ApiError when no answer comes within ``timeout_s``.
        """
        if self._session is None or self._loop is None:
            raise ApiError("the Zenoh client is not open")
        if name not in COMMANDS:
            raise BadInputError(f"unknown command {name!r}; commands are {', '.join(COMMANDS)}")
        keys = self.keys if cell_id is None else CellKeys(self.prefix, cell_id)
        key = keys.cmd(name)
        timeout = self.timeout_s if timeout_s is None else timeout_s
        if isinstance(payload, CommandRequest):
            body = payload.to_json_bytes()
        elif isinstance(payload, str | bytes):
            body = payload.encode() if isinstance(payload, str) else payload
        else:
            body = json.dumps(payload or {}).encode()
        loop = self._loop
        done: asyncio.Future[list[tuple[bool, bytes]]] = loop.create_future()
        replies: list[tuple[bool, bytes]] = []

        def on_reply(reply: zenoh.Reply) -> None:  # Zenoh thread
            if reply.ok is not None:
                item = (True, reply.ok.payload.to_bytes())
            else:
                item = (False, reply.err.payload.to_bytes() if reply.err is not None else b"")
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(replies.append, item)

        def on_done() -> None:  # Zenoh thread: the get is finished (all replies in, or timed out)
            def finish() -> None:
                if not done.done():
                    done.set_result(replies)
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(finish)

        try:
            self._session.get(key, zenoh.handlers.Callback(on_reply, on_done, indirect=False), payload=body,
                              encoding=zenoh.Encoding.APPLICATION_JSON.with_schema(COMMANDS[name].SCHEMA),
                              timeout=timeout)
            async with asyncio.timeout(timeout + 1.0):  # Zenoh ends the get at ``timeout``; a backstop
                got = await done
        except (zenoh.ZError, TimeoutError) as exc:
            raise ApiError(f"{key}: the query failed: {exc}") from exc
        answers = []
        for _ok, data in got:
            try:
                answer = json.loads(data)
            except (UnicodeDecodeError, json.JSONDecodeError):
                continue  # Zenoh's own error replies ("Timeout") are not JSON
            if isinstance(answer, dict) and "ok" in answer:
                answers.append(answer)
        if len(answers) > 1:  # two daemons claim this cell id (ZenohApi refuses that at start-up)
            log.warning("zenoh_several_answers", key=key, answers=len(answers))
        if answers:
            return answers[0]
        raise ApiError(f"no answer from {key} within {timeout} s: is the daemon of cell {keys.cell_id!r} "
                       f"running and reachable via {self.connect}?")

    # ---- publishing (for tools such as ``replay --publish``)
    def publish(self, model: ApiModel, *, cell_id: str | None = None) -> str:
        """Put a Status/MoveListMsg/LivePath/Progress on the matching key of a cell; returns the key."""
        if self._session is None:
            raise ApiError("the Zenoh client is not open")
        topic = _MODEL_TOPICS.get(type(model))
        if topic is None:
            raise BadInputError(f"{type(model).__name__} is not published on a topic")
        keys = self.keys if cell_id is None else CellKeys(self.prefix, cell_id)
        if keys.is_wildcard:
            raise BadInputError("publish needs one cell id, not '*'")
        key = keys.topic(topic)
        self._session.put(key, model.to_json_bytes(), encoding=encoding(type(model)))
        return key
