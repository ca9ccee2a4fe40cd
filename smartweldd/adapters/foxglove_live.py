"""The live Foxglove view: the channels of the demonstration's MCAP file, served over the Foxglove WebSocket
protocol while the cell runs (``[foxglove] live = true``; docs/diagnostics.md).

The server is the ``foxglove-sdk`` package's (its Rust WebSocket server, subprotocol ``foxglove.sdk.v1``), on
its own :class:`foxglove.Context`, so two daemons in one process serve two views. It offers no capability
(no services, no client publishing, no parameters): a viewer can watch, never act.

What it sends:

- **While recording and processing**, every message the demonstration's
  :class:`~smartweldd.adapters.mcap.DemoWriter` writes, from the writer thread's ``tap``: the same topics,
  schemas and bytes as the file, so what validates in the file validates live.
- **Outside a recording** (executing, homing, idle), the joint samples and state transitions the daemon sees,
  encoded as the file encodes them (``/demo/joints``, ``/tf``, ``/cell/transitions``, ``/log``), so the
  engineer watches the execution too.
- The last message of each once-per-demonstration topic (the program scene, the move list, ...) again to a
  viewer that subscribes later, so a viewer opened during execution still sees the program.

A failure here never reaches the recording: a message that cannot be sent is dropped and logged once.
"""

from __future__ import annotations

import asyncio
import threading
import time
from types import TracebackType
from typing import TYPE_CHECKING

import numpy as np

from smartweldd.adapters.logging import get_logger
from smartweldd.adapters.mcap.schemas import SCHEMAS, TOPICS, dumps, frame_transform, log_record
from smartweldd.config import FoxgloveConfig, is_loopback_host
from smartweldd.errors import ConfigError, MissingDependencyError
from smartweldd.kinematics import DEFAULT_MODEL, RobotModel, fk_pose
from smartweldd.protocol.messages import Joints

if TYPE_CHECKING:
    from foxglove import Channel, Context
    from foxglove.websocket import ChannelView, Client, ServerListener, WebSocketServer

log = get_logger("smartweldd.foxglove")

#: topics written once per demonstration: a viewer that subscribes later gets the last one again
LATCHED = ("/demo/meta", "/demo/processing", "/demo/movelist", "/scene/program", "/demo/diagnostics",
           "/scene/diagnostics")


def _require_foxglove() -> None:
    """MissingDependencyError (exit 2) naming the package when foxglove-sdk is not installed."""
    try:
        import foxglove  # noqa: F401
    except ModuleNotFoundError as exc:
        if exc.name != "foxglove":
            raise  # a dependency of foxglove-sdk itself is missing: not ours to hide
        raise MissingDependencyError("foxglove.live = true needs the foxglove-sdk package: "
                                     "pip install 'smartweldd[live]'") from exc


class LiveView:
    """An async context manager serving the MCAP channels on ``ws://<host>:<port>``. ``tap`` is the DemoWriter's tap
    (any thread); ``publish_joints`` and ``publish_transition`` cover the time no file is being written."""

    def __init__(self, cfg: FoxgloveConfig, *, model: RobotModel = DEFAULT_MODEL, name: str = "smartweldd") -> None:
        self.cfg = cfg
        self.model = model
        self.name = name
        self._server: WebSocketServer | None = None
        self._ctx: Context | None = None
        self._channels: dict[str, Channel] = {}
        self._latched: dict[str, tuple[int, bytes]] = {}
        self._lock = threading.Lock()
        self._failed = False

    async def __aenter__(self) -> LiveView:
        await asyncio.to_thread(self.start)
        return self

    async def __aexit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                        tb: TracebackType | None) -> None:
        await asyncio.to_thread(self.stop)  # the SDK joins its server threads

    def start(self) -> None:
        """Bind the server and advertise every channel (MissingDependencyError without foxglove-sdk)."""
        _require_foxglove()
        import foxglove

        ctx = self._ctx = foxglove.Context()  # kept: channels and server live only as long as their context
        for topic, schema_name in TOPICS.items():
            schema = foxglove.Schema(name=schema_name, encoding="jsonschema", data=dumps(SCHEMAS[schema_name]))
            self._channels[topic] = foxglove.Channel(topic, schema=schema, message_encoding="json", context=ctx)
        try:
            self._server = foxglove.start_server(name=self.name, host=self.cfg.host, port=self.cfg.port,
                                                 context=ctx, capabilities=[], server_listener=_listener(self),
                                                 message_backlog_size=self.cfg.backlog)
        except RuntimeError as exc:  # the SDK's FoxgloveError: a port in use, a host that does not resolve
            self.stop()
            raise ConfigError(f"cannot serve the live Foxglove view on {self.cfg.host}:{self.cfg.port} (keys "
                              f"foxglove.host, foxglove.port): {exc}") from exc
        if not is_loopback_host(self.cfg.host):
            log.warning("foxglove_live_off_loopback", host=self.cfg.host,
                        note="anyone on this network can watch the cell (read-only)")
        log.info("foxglove_live", url=self.url)

    def stop(self) -> None:
        if self._server is not None:
            self._server.stop()
            self._server = None
        for ch in self._channels.values():
            ch.close()
        self._channels.clear()
        self._ctx = None

    @property
    def port(self) -> int:
        """The bound port (the configured one, or the one the OS chose for port 0)."""
        return int(self._server.port) if self._server is not None else self.cfg.port

    @property
    def url(self) -> str:
        return f"ws://{self.cfg.host}:{self.port}"

    def tap(self, topic: str, ns: int, data: bytes) -> None:
        """One message as the MCAP file has it (topic, log time in ns, JSON bytes); called from any thread."""
        ch = self._channels.get(topic)
        if ch is None:
            return  # a topic the file has but TOPICS does not name (none today): nothing to serve it on
        if topic in LATCHED:
            with self._lock:
                self._latched[topic] = (ns, data)
        try:
            ch.log(data, log_time=ns)
        except Exception as exc:  # the view is a convenience; the recording must never fail over it
            if not self._failed:
                self._failed = True
                log.warning("foxglove_live_send_failed", topic=topic, error=str(exc))

    def publish_joints(self, j: Joints) -> None:
        """A joint sample outside a recording (``t_s`` is the controller clock, s) and its torch frame: the
        controller's own TCP pose when it sends one, else FK, as the file's ``/tf``."""
        ns = time.time_ns()
        if j.tcp_pos_mm is not None and j.tcp_quat_wxyz is not None:
            pos, quat = list(j.tcp_pos_mm), list(j.tcp_quat_wxyz)
        else:
            p, q = fk_pose(np.asarray(j.joints_deg, dtype=float)[None], self.model)
            pos, quat = p[0].tolist(), q[0].tolist()
        self.tap("/demo/joints", ns, dumps({"t_s": j.t_ms / 1000.0, "q_deg": [float(x) for x in j.joints_deg],
                                            "ctrl_ms": j.t_ms}))
        self.tap("/tf", ns, dumps(frame_transform(ns, pos, quat)))

    def publish_transition(self, from_state: str, to_state: str, event: str, reason: str | None) -> None:
        """A state change outside a recording, as DemoWriter.add_transition writes it (``t_s``: host clock)."""
        ns = time.time_ns()
        self.tap("/cell/transitions", ns, dumps({"t_s": ns / 1e9, "from": from_state, "to": to_state,
                                                 "event": event, "reason": reason}))
        msg = f"state {from_state} -> {to_state} on {event}" + (f": {reason}" if reason else "")
        self.tap("/log", ns, dumps(log_record(ns, 4 if to_state == "fault" else 2, msg)))

    def _resend_latched(self, topic: str) -> None:
        with self._lock:
            last = self._latched.get(topic)
        ch = self._channels.get(topic)
        if last is not None and ch is not None:
            ch.log(last[1], log_time=last[0])


def _listener(view: LiveView) -> ServerListener:
    """The server's callbacks (they run on its threads): a new subscriber to a latched topic gets its last
    message. Subclassing the SDK's ServerListener gives every other callback its do-nothing default."""
    from foxglove.websocket import ServerListener

    class _Latch(ServerListener):
        def on_subscribe(self, client: Client, channel: ChannelView) -> None:
            if channel.topic in LATCHED:
                view._resend_latched(channel.topic)

    return _Latch()
