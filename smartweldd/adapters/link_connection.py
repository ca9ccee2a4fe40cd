"""Keeping the controller link up: the reconnect loop, up/down, and the event queue (the base of
:class:`smartweldd.adapters.link.ControllerLink`, which adds the commands; its module docstring is the API).

One :class:`~smartweldd.adapters.link_session.LinkSession` runs at a time. When it ends, both sockets are
closed, every waiting command fails, :class:`LinkDown` is emitted, and the next session is tried after a
capped exponential backoff with jitter. A protocol version mismatch is fatal: retrying cannot help.
"""

from __future__ import annotations

import asyncio
import random
from collections.abc import AsyncIterator, Callable, Coroutine
from dataclasses import dataclass
from types import TracebackType
from typing import Any

from smartweldd.adapters.egm import EgmReceiver, EgmStats
from smartweldd.adapters.link_replies import Replies
from smartweldd.adapters.link_session import LinkChannel, LinkSession, open_session
from smartweldd.config import LinkConfig
from smartweldd.errors import (
    ConnectError,
    IncompatibleControllerError,
    LinkDownError,
    LinkError,
    VersionMismatchError,
)
from smartweldd.protocol.constants import Channel
from smartweldd.protocol.messages import ControllerState, Hello, Joints, Message

__all__ = ["LinkConnection", "LinkDown", "LinkEvent", "LinkStats", "LinkUp"]


@dataclass(frozen=True)
class LinkUp:
    """Both channels are connected, the controller answered HELLO on each, and ``state`` is its first STATE:
    read before anything else, so a daemon knows at once whether the robot is moving (issue 9)."""

    session: int
    command_hello: Hello
    stream_hello: Hello
    state: ControllerState | None = None


@dataclass(frozen=True)
class LinkDown:
    """The session ended (``reason`` says why). ``fatal``: the link will not try again."""

    session: int
    reason: str
    fatal: bool = False


LinkEvent = Message | LinkUp | LinkDown


@dataclass
class LinkStats:
    """Counters of the joint stream and the link; ``lost``/``reordered`` come from the JOINTS counter."""

    samples: int = 0
    lost: int = 0
    reordered: int = 0
    dropped: int = 0  #: joint samples dropped because the consumer fell behind
    sessions: int = 0
    last_sample: int | None = None
    t_ms_first: int | None = None
    t_ms_last: int | None = None

    def reset_stream(self) -> None:
        self.last_sample = None

    def on_sample(self, j: Joints) -> None:
        self.samples += 1
        if self.last_sample is not None:
            if j.sample > self.last_sample + 1:
                self.lost += j.sample - self.last_sample - 1
            elif j.sample <= self.last_sample:
                self.reordered += 1
        if self.t_ms_first is None:
            self.t_ms_first = j.t_ms
        self.t_ms_last = j.t_ms
        self.last_sample = j.sample


class LinkConnection:
    """Async context manager owning the ``link-connect`` loop in a TaskGroup; sessions, events, up/down."""

    def __init__(self, cfg: LinkConfig, *, rng: random.Random | None = None) -> None:
        self.cfg = cfg
        self.stats = LinkStats()
        #: the EGM stream's counters (link.stream = "egm"; adapters/egm.py)
        self.egm_stats = EgmStats()
        self.endpoint = f"{cfg.host}:{cfg.command_port}"
        self.replies = Replies(self.endpoint)
        self._rng = rng or random.Random()
        self._tg: asyncio.TaskGroup | None = None
        self._events: asyncio.Queue[LinkEvent] = asyncio.Queue()
        self._up = asyncio.Event()
        self._down = asyncio.Event()
        self._down.set()
        self._fatal: LinkError | None = None
        self._fatal_event = asyncio.Event()
        self._session: LinkSession | None = None
        self._egm: EgmReceiver | None = None
        self._session_no = 0
        self._stream_wanted = False
        #: the controller's HELLO on the command channel of the current session
        self.controller_hello: Hello | None = None
        self.last_down_reason: str | None = None

    async def __aenter__(self) -> LinkConnection:
        self._tg = asyncio.TaskGroup()
        await self._tg.__aenter__()
        self._connect_task = self._tg.create_task(self._connect_loop(), name="link-connect")
        return self

    async def __aexit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                        tb: TracebackType | None) -> bool | None:
        self._connect_task.cancel()
        assert self._tg is not None
        await self._tg.__aexit__(exc_type, exc, tb)
        return None

    @property
    def is_connected(self) -> bool:
        return self._up.is_set()

    async def connected(self, timeout_s: float | None = None) -> None:
        """Wait until the link is up (default bound: ``connect_timeout_s`` + ``backoff_max_s``)."""
        timeout_s = self.cfg.connect_timeout_s + self.cfg.backoff_max_s if timeout_s is None else timeout_s
        if self._fatal is not None:
            raise self._fatal
        try:
            async with asyncio.timeout(timeout_s):
                while not self._up.is_set():
                    up = asyncio.ensure_future(self._up.wait())
                    fatal = asyncio.ensure_future(self._fatal_event.wait())
                    try:
                        await asyncio.wait({up, fatal}, return_when=asyncio.FIRST_COMPLETED)
                    finally:
                        up.cancel()
                        fatal.cancel()
                    if self._fatal is not None:
                        raise self._fatal
        except TimeoutError as exc:
            raise ConnectError(f"controller at {self.cfg.host}:{self.cfg.command_port}/{self.cfg.stream_port} "
                               f"not connected within {timeout_s:.1f} s (last: {self.last_down_reason})",
                               endpoint=self.endpoint) from exc

    async def disconnected(self, timeout_s: float) -> None:
        """Wait until the link is down."""
        try:
            async with asyncio.timeout(timeout_s):
                await self._down.wait()
        except TimeoutError as exc:
            raise LinkError(f"link still up after {timeout_s:.1f} s") from exc

    async def events(self) -> AsyncIterator[LinkEvent]:
        """Every event in arrival order, forever (end the loop with break or cancellation)."""
        while True:
            yield await self._events.get()

    async def next_event(self, timeout_s: float) -> LinkEvent:
        """The next event, or LinkError after ``timeout_s``."""
        try:
            async with asyncio.timeout(timeout_s):
                return await self._events.get()
        except TimeoutError as exc:
            raise LinkError(f"no event from the controller within {timeout_s:.1f} s") from exc

    def _emit(self, ev: LinkEvent) -> None:
        if isinstance(ev, Joints) and self._events.qsize() >= self.cfg.event_queue_size:
            self.stats.dropped += 1
            return
        self._events.put_nowait(ev)

    def _chan(self, channel: Channel) -> LinkChannel:
        """The channel of the current session; LinkDownError at once while the link is down (no queueing)."""
        s = self._session
        if s is None or not self._up.is_set():
            raise LinkDownError(f"controller link is down ({self.last_down_reason or 'not connected yet'})",
                                endpoint=self.endpoint)
        return s.chans[channel]

    def _dispatch(self, channel: Channel, msg: Message) -> None:
        if self._egm is not None and channel == Channel.STREAM and not isinstance(msg, Joints):
            self._egm.drain()  # the samples sent before this event come first (EgmReceiver.drain)
        if isinstance(msg, Joints):
            self.stats.on_sample(msg)
        if self.replies.on_message(channel, msg):
            self._emit(msg)

    async def _resume(self) -> None:
        """What a new session restarts by itself: the joint stream, if it was on (never lead-through)."""
        raise NotImplementedError

    async def _connect_loop(self) -> None:
        attempt = 0
        while True:
            try:
                await self._run_session()
                attempt = 0  # the session was up; start the backoff afresh
            except VersionMismatchError as exc:
                self._fatal = IncompatibleControllerError(f"controller link refused: {exc}", endpoint=self.endpoint)
                self._fatal.__cause__ = exc
                self.last_down_reason = str(exc)
                self._fatal_event.set()
                self._emit(LinkDown(self._session_no, str(exc), fatal=True))
                return
            except (OSError, LinkError) as exc:
                self.last_down_reason = f"connect failed: {exc}"
            delay = min(self.cfg.backoff_max_s, self.cfg.backoff_initial_s * (2.0 ** min(attempt, 30)))
            attempt += 1
            await asyncio.sleep(delay * self._rng.uniform(0.5, 1.0))

    async def _run_session(self) -> None:
        s = await open_session(self.cfg)
        # with link.stream = "egm" the samples come as UDP datagrams (adapters/egm.py); the port is bound before
        # the link is up, so a port in use is a failed connect, not a session that drops at once
        egm = (EgmReceiver(self.cfg, lambda j: self._dispatch(Channel.STREAM, j), self.egm_stats)
               if self.cfg.stream == "egm" else None)
        if egm is not None:
            try:
                await egm.__aenter__()
            except BaseException:
                await s.close()
                raise
        self._session_no += 1
        self.stats.sessions += 1
        self.stats.reset_stream()
        self._session = s
        self._egm = egm
        self.controller_hello = s.cmd_hello
        self.replies.controller_executing = s.state.executing
        self._up.set()
        self._down.clear()
        self._emit(LinkUp(self._session_no, s.cmd_hello, s.st_hello, s.state))
        for msg in s.early:
            self._dispatch(Channel.STREAM, msg)
        reason = "link closed"
        try:
            extra: list[tuple[str, Callable[[], Coroutine[Any, Any, None]]]] = []
            if self._stream_wanted:
                extra.append(("link-restart-stream", self._resume))
            if egm is not None:
                extra.append(("link-receive-egm", egm.watch))  # EGM silence ends the session
            await s.run(self._dispatch, self.replies.motion_busy, *extra)
        except* (LinkError, OSError) as eg:
            reason = str(eg.exceptions[0])
        finally:
            self._up.clear()
            self._session = None
            self._egm = None
            self.last_down_reason = reason
            if egm is not None:
                await egm.__aexit__(None, None, None)
            self.replies.fail_all(LinkError(f"controller link lost: {reason}"))
            await s.close()
            self._down.set()
            self._emit(LinkDown(self._session_no, reason))
