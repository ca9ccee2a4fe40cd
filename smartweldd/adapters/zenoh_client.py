"""The HMI side of the Zenoh API (:class:`ZenohClient`): an async context manager that subscribes to one cell
(or every cell) and sends commands. ``smartweldd watch``, ``smartweldd hmi``, ``replay --publish`` and the
tests use it; any other HMI can do the same with the keys and models of smartweldd/api.

Logging in (docs/security.md): pass a client profile's ``[zenoh]`` section - ``ZenohClient.from_config(
load_config("config/operator.toml").zenoh, cell_id=...)`` - or ``tls=`` / ``auth=`` directly. With access
control on, a command the identity may not call gets no answer at all (Zenoh drops it before it reaches the
daemon); :meth:`ZenohClient.command` then raises ApiError saying so.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Self

import structlog
import zenoh

from smartweldd.adapters.zenoh_server import TOPIC_MODELS
from smartweldd.adapters.zenoh_session import (
    ApiError,
    client_session_config,
    close_session,
    encoding,
    open_session,
    session_config,
)
from smartweldd.api.keys import ALIVE, TOPICS, CellKeys, cell_id_of, topic_of
from smartweldd.api.models import COMMANDS, ApiModel, CommandRequest
from smartweldd.config import ZenohAuthConfig, ZenohConfig, ZenohTlsConfig
from smartweldd.errors import BadInputError

log = structlog.get_logger("smartweldd.zenoh")

_MODEL_TOPICS: dict[type[ApiModel], str] = {v: k for k, v in TOPIC_MODELS.items()}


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
                 max_queue: int = 10_000, tls: ZenohTlsConfig | None = None,
                 auth: ZenohAuthConfig | None = None) -> None:
        self.keys = CellKeys(prefix, cell_id)
        self.prefix = prefix
        self.connect = list(connect)
        self.timeout_s = timeout_s
        self.identity = auth.user if auth is not None and auth.user else None
        self._conf = session_config(mode, listen=listen, connect=connect,
                                    multicast_scouting=multicast_scouting, tls=tls, auth=auth)
        self._subscribe = subscribe
        self.events: asyncio.Queue[ClientEvent] = asyncio.Queue(maxsize=max_queue)
        self._session: zenoh.Session | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._subs: list[Any] = []
        #: samples that did not parse (another API version, a foreign publisher); events lost to a full queue
        self.invalid = 0
        self.dropped = 0

    @classmethod
    def from_config(cls, cfg: ZenohConfig, *, cell_id: str = "cell1", connect: Sequence[str] | None = None,
                    **kw: Any) -> ZenohClient:
        """A client from a profile's ``[zenoh]`` section (config/operator.toml, config/viewer.toml): its
        ``connect``, ``prefix``, ``tls`` (CA, certificate, key) and ``auth`` (user, password_file)."""
        endpoints = list(cfg.connect if connect is None else connect) or ["tcp/127.0.0.1:7447"]
        client = cls(endpoints, prefix=cfg.prefix, cell_id=cell_id, tls=cfg.tls, auth=cfg.auth, **kw)
        client._conf = client_session_config(cfg, connect=endpoints)
        return client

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
                       f"running and reachable via {self.connect}, and may this identity "
                       f"({self.identity or 'certificate or anonymous'}) call {name}? (access control drops "
                       "a command it denies without an answer)")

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
