"""The command side of the daemon's Zenoh API: :class:`CommandServer` (a part of
:class:`~smartweldd.adapters.zenoh_server.ZenohApi`) and its :class:`RateLimiter`."""

from __future__ import annotations

import asyncio
import collections
import contextlib
import time
from collections.abc import Awaitable, Callable
from typing import TYPE_CHECKING

import structlog
import zenoh

from smartweldd.adapters.zenoh_session import encoding
from smartweldd.api.models import (
    Command,
    CommandRequest,
    ErrorInfo,
    ErrorReply,
    Reply,
    error_reply,
    parse_command,
)
from smartweldd.errors import BadInputError

if TYPE_CHECKING:
    from smartweldd.adapters.zenoh_server import ZenohApi

log = structlog.get_logger("smartweldd.zenoh")

CommandHandler = Callable[[Command], Awaitable[Reply | ErrorReply]]
#: commands no limit may refuse: stopping must always get through
UNLIMITED_COMMANDS = frozenset({"abort"})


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


class CommandServer:
    """One queryable per command and the guards in front of the handler (see the module docstring of
    :mod:`.zenoh_server`); each command is served by a task in the API's TaskGroup."""

    def __init__(self, api: ZenohApi, handler: CommandHandler, limiter: RateLimiter) -> None:
        self.api = api
        self._handler = handler
        self._limiter = limiter
        self.tasks: set[asyncio.Task[None]] = set()
        #: counters for tests and the daemon's diagnostics
        self.handled = 0
        self.refused = 0

    def callback(self, name: str) -> Callable[[zenoh.Query], None]:
        def on_query(query: zenoh.Query) -> None:  # Zenoh thread: hand over, nothing else
            loop = self.api._loop
            try:
                assert loop is not None
                loop.call_soon_threadsafe(self._spawn, name, query)
            except (RuntimeError, AssertionError):  # the loop is gone: end the get now instead of at timeout
                query.drop()
        return on_query

    def _refuse(self, name: str, query: zenoh.Query, code: str, reason: str) -> None:
        self.refused += 1
        self._answer(name, query, ErrorReply(command=name, error=ErrorInfo(code=code, reason=reason)))  # type: ignore[arg-type]
        with contextlib.suppress(zenoh.ZError):
            query.drop()

    def _spawn(self, name: str, query: zenoh.Query) -> None:
        """On the loop: the cheap checks that need no task (so a flood costs no memory), then one task."""
        if self.api._closing or self.api._tg is None:
            self._refuse(name, query, "shutting_down", "the daemon is shutting down")
            return
        if name not in UNLIMITED_COMMANDS:
            if len(self.tasks) >= self.api.cfg.max_inflight:
                self._refuse(name, query, "busy", f"{len(self.tasks)} commands are being handled; try again")
                return
            client = _client_of(query)
            if not self._limiter.allow(client, name):
                if self.refused % 100 == 0:  # a flood logs one line per 100 refusals
                    log.warning("zenoh_rate_limited", command=name, client=client,
                                refused=self.refused + 1)
                self._refuse(name, query, "rate_limited",
                             f"more than {self.api.cfg.rate_limit_per_s:g} {name} per second from this client")
                return
        task = self.api._tg.create_task(self._serve(name, query), name=f"zenoh-cmd-{name}")
        self.tasks.add(task)
        task.add_done_callback(self.tasks.discard)

    async def _serve(self, name: str, query: zenoh.Query) -> None:
        result: Reply | ErrorReply
        try:
            try:
                size = len(query.payload) if query.payload is not None else 0
                if size > self.api.cfg.max_payload_bytes:
                    raise BadInputError(f"{name}: payload of {size} bytes is over the limit of "
                                        f"{self.api.cfg.max_payload_bytes} (zenoh.max_payload_bytes)")
                payload = query.payload.to_bytes() if query.payload is not None else b""
                request = parse_command(name, payload, max_depth=self.api.cfg.max_json_depth)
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
            async with asyncio.timeout(self.api.cfg.command_timeout_s):
                result = await self._handler(request)  # type: ignore[arg-type]
            if not isinstance(result, Reply | ErrorReply):
                raise TypeError(f"command handler returned {type(result).__name__}, not Reply/ErrorReply")
        except TimeoutError:
            result = ErrorReply(command=name, error=ErrorInfo(
                code="timeout", reason=f"{name} was not handled within {self.api.cfg.command_timeout_s} s"))
        except Exception as exc:
            result = error_reply(name, exc)
            if result.error.code == "internal":
                log.exception("zenoh_command_crashed", command=name)
        self.handled += 1
        self.api.commands_handled = self.handled
        log.info("zenoh_command", command=name, ok=result.ok,
                 error=result.error.code if isinstance(result, ErrorReply) else None,
                 ms=round((time.perf_counter() - t0) * 1e3, 2))
        return result

    def _answer(self, name: str, query: zenoh.Query, result: Reply | ErrorReply) -> None:
        try:
            if isinstance(result, Reply):
                query.reply(self.api.keys.cmd(name), result.to_json_bytes(), encoding=encoding(Reply))
            else:
                query.reply_err(result.to_json_bytes(), encoding=encoding(ErrorReply))
        except zenoh.ZError as exc:  # the querier gave up (timeout) or the session is closing
            log.warning("zenoh_reply_failed", command=name, error=str(exc))

    # ---- who is connected (for the log: every session's identity and role)
