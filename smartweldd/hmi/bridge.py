"""The HMI's Zenoh side: one client of the cell, kept connected by itself, fanned out to every open page.

:class:`CellBridge` owns a :class:`~smartweldd.adapters.zenoh_api.ZenohClient` and reopens it whenever the
daemon goes away (its liveliness token is withdrawn, or no status came for ``stale_after_s``) or cannot be
reached, with a capped, jittered backoff. It keeps the latest of everything a page draws (status, program,
live path, progress) so a page that connects late, or again, gets the whole picture at once, and it pushes
each new message to every page's queue. The daemon's health is one of:

- ``connecting``: never heard from it yet;
- ``up``: its token is present and its status heartbeat arrives;
- ``stale``: no status for ``stale_after_s`` (the daemon hangs, or the network does);
- ``lost``: its token went away, or no session to it can be opened.

Messages to the page are JSON objects with a ``type``: ``hello``, ``daemon``, ``status``, ``program``,
``path``, ``progress``, ``reply``.
"""

from __future__ import annotations

import asyncio
import contextlib
import random
import time
from collections.abc import Callable
from typing import Any

import structlog

from smartweldd.adapters.pattern_io import load_pattern
from smartweldd.adapters.zenoh_api import ApiError, ClientEvent, ZenohClient
from smartweldd.api.models import LivePath, MoveListMsg, Progress, Status
from smartweldd.config import Config
from smartweldd.errors import SmartweldError
from smartweldd.hmi.buttons import button_states
from smartweldd.hmi.view import program_view, table_view

log = structlog.get_logger("smartweldd.hmi")

Message = dict[str, Any]
#: a page that falls this far behind is dropped (it reconnects and gets a fresh snapshot)
PAGE_QUEUE = 2000
#: the live path kept for late pages (10 Hz decimation: 10 minutes of recording)
MAX_PATH_POINTS = 6000
BACKOFF_INITIAL_S = 0.1
BACKOFF_MAX_S = 2.0


def daemon_endpoints(cfg: Config) -> list[str]:
    """Where the HMI finds the daemon: ``hmi.connect``, else the daemon's own listen endpoints (a wildcard
    listen address is reached on loopback)."""
    if cfg.hmi.connect:
        return list(cfg.hmi.connect)
    return [e.replace("0.0.0.0", "127.0.0.1").replace("[::]", "[::1]") for e in cfg.zenoh.listen]


class Pages:
    """The open pages: one bounded queue each; a page that falls behind is dropped (it reconnects)."""

    def __init__(self) -> None:
        self._queues: set[asyncio.Queue[Message]] = set()

    def add(self, first: list[Message]) -> asyncio.Queue[Message]:
        q: asyncio.Queue[Message] = asyncio.Queue(maxsize=PAGE_QUEUE)
        for msg in first:
            q.put_nowait(msg)
        self._queues.add(q)
        return q

    def discard(self, q: asyncio.Queue[Message]) -> None:
        self._queues.discard(q)

    def broadcast(self, msg: Message) -> None:
        for q in list(self._queues):
            try:
                q.put_nowait(msg)
            except asyncio.QueueFull:
                self._queues.discard(q)
                with contextlib.suppress(asyncio.QueueFull):
                    q.get_nowait()
                    q.put_nowait({"type": "overflow"})  # the page's socket handler closes it


def hello_message(cfg: Config) -> Message:
    """What a page needs once: the cell, the table, the reprocess parameters (value and bounds), the pattern."""
    pipe = cfg.pipeline
    params = {}
    for name, field in type(pipe).model_fields.items():
        bounds = {}
        for meta in field.metadata:
            for attr in ("gt", "ge", "lt", "le"):
                if getattr(meta, attr, None) is not None:
                    bounds[attr] = getattr(meta, attr)
        params[name] = {"value": getattr(pipe, name), "bounds": bounds}
    try:
        pattern = load_pattern(cfg.daemon.pattern_file).to_dict()["workpieces"]
    except SmartweldError:
        pattern = [{"x_mm": 0.0, "y_mm": 0.0, "rz_deg": 0.0}]
    return {"type": "hello", "cell_id": cfg.daemon.cell_id, "table": table_view(cfg), "params": params,
            "pattern": pattern, "stale_after_s": cfg.hmi.stale_after_s}


def status_message(st: Status) -> Message:
    """A status and the buttons that apply in it (from the state machine's table)."""
    return {"type": "status", "status": st.model_dump(mode="json"),
            "buttons": button_states(st.state, link_up=st.controller_link == "up", has_movelist=st.has_movelist),
            # when the HMI had it (wall clock, ms): splits the page's latency into daemon -> HMI -> screen
            "hmi_rx_ms": round(time.time() * 1e3, 1)}


async def ask(client: ZenohClient, name: str) -> dict[str, Any] | None:
    """A read-only command's answer, or None when it failed (the events will catch the page up anyway)."""
    try:
        reply = await client.command(name)
    except ApiError as exc:
        log.debug("hmi_catch_up_failed", command=name, error=str(exc))
        return None
    return reply if reply.get("ok") else None


class CellBridge:
    """The latest picture of one cell and a queue per open page. Run :meth:`run` as a task."""

    def __init__(self, cfg: Config, *, connect: list[str] | None = None,
                 view: Callable[..., dict[str, Any]] = program_view) -> None:
        self.cfg = cfg
        self.cell_id = cfg.daemon.cell_id
        self.connect = connect if connect is not None else daemon_endpoints(cfg)
        self._view = view
        self._client: ZenohClient | None = None
        self.pages = Pages()
        self.daemon = "connecting"
        self.daemon_detail = ""
        self.status: Status | None = None
        self.program: dict[str, Any] | None = None
        self.program_error: str | None = None
        self._program_key: str | None = None
        self.path_demo: str | None = None
        self.path_points: list[list[float]] = []
        self.progress: Progress | None = None
        self._last_status_mono = 0.0
        self.connected = asyncio.Event()
        self._tasks: set[asyncio.Task[None]] = set()

    # ---------------------------------------------------------------------------------------------- pages
    def subscribe(self) -> asyncio.Queue[Message]:
        """A queue for a new page, holding the whole picture first."""
        return self.pages.add(self.snapshot())

    def unsubscribe(self, q: asyncio.Queue[Message]) -> None:
        self.pages.discard(q)

    def snapshot(self) -> list[Message]:
        out: list[Message] = [hello_message(self.cfg), self._daemon_msg()]
        if self.status is not None:
            out.append(status_message(self.status))
        out.append(self._program_msg())
        out.append({"type": "path", "demo_id": self.path_demo, "reset": True, "points": list(self.path_points)})
        if self.progress is not None:
            out.append({"type": "progress", "progress": self.progress.model_dump(mode="json")})
        return out

    def _daemon_msg(self) -> Message:
        return {"type": "daemon", "state": self.daemon, "detail": self.daemon_detail}

    def _program_msg(self) -> Message:
        return {"type": "program", "program": self.program, "error": self.program_error}

    def _set_daemon(self, state: str, detail: str = "") -> None:
        if (state, detail) != (self.daemon, self.daemon_detail):
            self.daemon, self.daemon_detail = state, detail
            log.info("hmi_daemon", state=state, detail=detail)
            self.pages.broadcast(self._daemon_msg())

    # ----------------------------------------------------------------------------------------- commands
    async def command(self, name: str, payload: Any) -> dict[str, Any]:
        """Send a page's command; the daemon's answer, or an error answer of our own when it cannot be
        asked (the same shape, so the page shows either beside the button)."""
        client = self._client
        if client is None:
            return {"ok": False, "command": name, "error": {
                "code": "link", "reason": f"no connection to the daemon of cell {self.cell_id} ({self.daemon})",
                "field": None, "state": None}}
        try:
            reply = await client.command(name, payload if payload is not None else {})
        except (ApiError, SmartweldError) as exc:
            return {"ok": False, "command": name, "error": {"code": "link", "reason": str(exc), "field": None,
                                                            "state": None}}
        st = reply.get("status")
        if st:
            with contextlib.suppress(ValueError):
                self._on_status(Status.model_validate(st))
        return reply

    # ----------------------------------------------------------------------------------------- the loop
    async def run(self) -> None:
        """Connect, follow the cell, reconnect; forever (cancel to stop)."""
        backoff = BACKOFF_INITIAL_S
        while True:
            try:
                # logged in with the config's [zenoh.tls] / [zenoh.auth]: give the HMI an operator profile
                # (config/operator.toml), not the daemon's own certificate (docs/security.md)
                async with ZenohClient(self.connect, prefix=self.cfg.zenoh.prefix, cell_id=self.cell_id,
                                       timeout_s=self.cfg.zenoh.command_timeout_s + 1.0,
                                       tls=self.cfg.zenoh.tls, auth=self.cfg.zenoh.auth) as client:
                    backoff = BACKOFF_INITIAL_S
                    await self._follow(client)
            except ApiError as exc:
                self._set_daemon("lost", f"cannot reach the daemon at {', '.join(self.connect)}")
                log.debug("hmi_connect_failed", error=str(exc))
            finally:
                self._client = None
                self.connected.clear()
            await asyncio.sleep(backoff * (0.5 + random.random()))  # jitter: many panels, one restart
            backoff = min(backoff * 2, BACKOFF_MAX_S)

    async def _follow(self, client: ZenohClient) -> None:
        """One session: catch up with get_status/get_movelist, then follow events until the daemon is gone."""
        self._client = client
        self.connected.set()
        reply = await ask(client, "get_movelist")
        if reply is not None:
            if reply.get("status"):
                self._on_status(Status.model_validate(reply["status"]))
            if reply.get("movelist"):
                await self._on_movelist(MoveListMsg.model_validate(reply["movelist"]))
        stale_s = self.cfg.hmi.stale_after_s
        while True:
            try:
                ev = await client.next_event(timeout_s=stale_s)
            except TimeoutError:
                since = time.monotonic() - self._last_status_mono
                if since >= stale_s:
                    self._set_daemon("stale", f"no status for {since:.1f} s")
                if since >= 2 * stale_s:
                    return  # reopen: a session to a restarted router is not worth keeping
                continue
            if ev.topic == "alive" and ev.alive is False:
                self._set_daemon("lost", "the daemon withdrew its liveliness token (stopped or restarting)")
                return
            await self._on_event(ev)

    async def _on_event(self, ev: ClientEvent) -> None:
        p = ev.payload
        if isinstance(p, Status):
            self._on_status(p)
        elif isinstance(p, MoveListMsg):
            # drawn in a task of its own: the J6 simulation takes ~0.5 s, and the status that follows the move
            # list (homing, ready) must reach the pages at once, not after it
            task = asyncio.create_task(self._on_movelist(p), name="hmi-program-view")
            self._tasks.add(task)
            task.add_done_callback(self._tasks.discard)
        elif isinstance(p, LivePath):
            self._on_path(p)
        elif isinstance(p, Progress):
            self.progress = p
            self.pages.broadcast({"type": "progress", "progress": p.model_dump(mode="json")})

    def _on_status(self, st: Status) -> None:
        self._last_status_mono = time.monotonic()
        self._set_daemon("up")
        prev = self.status
        self.status = st
        if prev is not None and prev.state != "executing" and st.state == "executing":
            self.progress = None
        if st.state == "recording" and st.demo_id != self.path_demo:
            self._reset_path(st.demo_id)
        if not st.has_movelist and self.program is not None and st.state not in ("processing",):
            self.program, self._program_key = None, None  # discarded, or a new demonstration began
            self.pages.broadcast(self._program_msg())
        self.pages.broadcast(status_message(st))

    def _reset_path(self, demo_id: str | None) -> None:
        self.path_demo, self.path_points = demo_id, []
        self.pages.broadcast({"type": "path", "demo_id": demo_id, "reset": True, "points": []})

    def _on_path(self, p: LivePath) -> None:
        if p.demo_id != self.path_demo:
            self._reset_path(p.demo_id)
        pts = [[round(q.pos_mm[0], 2), round(q.pos_mm[1], 2)] for q in p.points]
        self.path_points.extend(pts)
        del self.path_points[:-MAX_PATH_POINTS]
        self.pages.broadcast({"type": "path", "demo_id": p.demo_id, "reset": False, "points": pts})

    async def _on_movelist(self, msg: MoveListMsg) -> None:
        key = msg.demo_id or ""
        if key == self._program_key and self.program is not None:
            return
        self._program_key = key
        try:
            ml = msg.to_movelist()
            self.program = await asyncio.to_thread(self._view, ml, self.cfg, msg.demo_id)
            self.program_error = None
        except (SmartweldError, ValueError) as exc:
            self.program, self.program_error = None, f"cannot draw the move list: {exc}"
        if self._program_key == key:
            self.pages.broadcast(self._program_msg())
