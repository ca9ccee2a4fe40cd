"""The HMI's web side: an aiohttp application serving one page, its WebSocket and the history's files.

aiohttp because it is an asyncio server with WebSocket support built in, one dependency with no ASGI server
beside it, and it shares the event loop with the Zenoh bridge (Starlette would need uvicorn too).

Routes::

    GET /                          the page (static/index.html)
    GET /static/<file>             its CSS and JavaScript
    GET /ws                        WebSocket: the bridge's messages out; {"id", "command", "payload"} in,
                                   answered by {"type": "reply", "id", "reply": <the daemon's answer>}
    GET /api/history               the recent demonstrations (JSON)
    GET /api/history/<name>        the inspect summary of one (text)
    GET /files/<name>              an MCAP (download) or a plot (PNG) from daemon.data_dir
"""

from __future__ import annotations

import asyncio
import contextlib
import json
from collections.abc import AsyncIterator
from importlib import resources
from pathlib import Path
from typing import Any

import structlog
from aiohttp import WSMsgType, web

from smartweldd.api.models import COMMANDS
from smartweldd.config import Config
from smartweldd.errors import SmartweldError
from smartweldd.hmi import history
from smartweldd.hmi.bridge import CellBridge

log = structlog.get_logger("smartweldd.hmi")

STATIC = Path(str(resources.files("smartweldd.hmi") / "static"))
BRIDGE = web.AppKey("bridge", CellBridge)
CONFIG = web.AppKey("config", Config)
#: commands a page may send (the read-only ones are the bridge's business)
PAGE_COMMANDS = frozenset(COMMANDS) - {"get_status", "get_movelist"}


async def index(request: web.Request) -> web.FileResponse:
    return web.FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-cache"})


async def socket(request: web.Request) -> web.WebSocketResponse:
    bridge = request.app[BRIDGE]
    ws = web.WebSocketResponse(heartbeat=5.0)
    await ws.prepare(request)
    queue = bridge.subscribe()

    async def pump() -> None:
        while True:
            msg = await queue.get()
            if msg.get("type") == "overflow":
                await ws.close(message=b"too slow: reconnect for a fresh snapshot")
                return
            await ws.send_str(json.dumps(msg, separators=(",", ":")))

    sender = asyncio.create_task(pump(), name="hmi-page-pump")
    commands: set[asyncio.Task[None]] = set()
    try:
        async for raw in ws:
            if raw.type != WSMsgType.TEXT:
                continue
            task = asyncio.create_task(_answer(ws, bridge, raw.data), name="hmi-page-command")
            commands.add(task)
            task.add_done_callback(commands.discard)
    finally:
        bridge.unsubscribe(queue)
        sender.cancel()
        for t in commands:
            t.cancel()
        await asyncio.wait([sender, *commands])
    return ws


async def _answer(ws: web.WebSocketResponse, bridge: CellBridge, data: str) -> None:
    """One command from the page, answered on the same socket with the id it came with."""
    try:
        req = json.loads(data)
        cid, name, payload = req.get("id"), req.get("command"), req.get("payload")
    except (ValueError, AttributeError):
        return  # not our page
    if name not in PAGE_COMMANDS:
        reply: dict[str, Any] = {"ok": False, "command": str(name), "error": {
            "code": "invalid_request", "reason": f"unknown command {name!r}", "field": None, "state": None}}
    else:
        reply = await bridge.command(name, payload)
    with contextlib.suppress(ConnectionError, RuntimeError):
        await ws.send_str(json.dumps({"type": "reply", "id": cid, "reply": reply}, separators=(",", ":")))


async def history_list(request: web.Request) -> web.Response:
    cfg = request.app[CONFIG]
    demos = await asyncio.to_thread(history.recent, cfg.daemon.data_dir, cfg.hmi.history_size)
    return web.json_response({"demos": [d.to_dict() for d in demos]})


async def history_summary(request: web.Request) -> web.Response:
    from smartweldd.commands.inspect import summary_text

    cfg = request.app[CONFIG]
    path = history.resolve(cfg.daemon.data_dir, request.match_info["name"])
    if path is None or path.suffix != ".mcap":
        raise web.HTTPNotFound(text="no such demonstration")
    try:
        text = await asyncio.to_thread(summary_text, str(path))
    except SmartweldError as exc:
        text = f"cannot read {path.name}: {exc}"
    return web.Response(text=text, content_type="text/plain")


async def files(request: web.Request) -> web.FileResponse:
    cfg = request.app[CONFIG]
    name = request.match_info["name"]
    path = history.resolve(cfg.daemon.data_dir, name)
    if path is None:
        raise web.HTTPNotFound(text="no such file")
    headers = {"Content-Disposition": f'attachment; filename="{name}"'} if name.endswith(".mcap") else {}
    return web.FileResponse(path, headers=headers)


def make_app(cfg: Config, bridge: CellBridge | None = None) -> web.Application:
    app = web.Application()
    app[CONFIG] = cfg
    app[BRIDGE] = bridge if bridge is not None else CellBridge(cfg)

    async def bridge_task(app: web.Application) -> AsyncIterator[None]:
        task = asyncio.create_task(app[BRIDGE].run(), name="hmi-bridge")
        yield
        task.cancel()
        await asyncio.wait([task])

    app.cleanup_ctx.append(bridge_task)
    app.router.add_get("/", index)
    app.router.add_get("/ws", socket)
    app.router.add_get("/api/history", history_list)
    app.router.add_get("/api/history/{name}", history_summary)
    app.router.add_get("/files/{name}", files)
    app.router.add_static("/static/", STATIC, append_version=False)
    return app


async def serve(cfg: Config, *, host: str | None = None, port: int | None = None,
                stop: asyncio.Event | None = None) -> None:
    """Run the HMI until ``stop`` is set (or forever); logs the address the operator opens."""
    app = make_app(cfg)
    runner = web.AppRunner(app, handle_signals=False, access_log=None)
    await runner.setup()
    h, p = host or cfg.hmi.host, cfg.hmi.port if port is None else port
    site = web.TCPSite(runner, h, p, reuse_address=True)
    try:
        await site.start()
    except OSError as exc:
        await runner.cleanup()
        from smartweldd.errors import ConfigError

        raise ConfigError(f"cannot listen on {h}:{p}: {exc.strerror}", key="hmi.port") from exc
    log.info("hmi_listening", url=f"http://{h}:{p}/", cell=cfg.daemon.cell_id)
    print(f"smartweldd hmi: open http://{h}:{p}/ (cell {cfg.daemon.cell_id})", flush=True)
    try:
        await (stop.wait() if stop is not None else asyncio.Event().wait())
    finally:
        await runner.cleanup()
