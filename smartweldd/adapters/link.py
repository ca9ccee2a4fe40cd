"""The daemon's asyncio client for the controller link (RAPID on the GoFa, or smartweldd.sim).

It owns two TCP connections to the controller, the *command* channel (``link.command_port``, served by the
RAPID motion task) and the *stream* channel (``link.stream_port``, served by the background task), each with
its own sans-IO :class:`smartweldd.protocol.codec.Connection`. docs/protocol.md is the wire spec.

API (everything here is bounded by a timeout from :class:`smartweldd.config.LinkConfig` and raises
:class:`smartweldd.errors.LinkError`, chained ``from`` its cause, when it runs out)::

    async with ControllerLink(cfg.link) as link:       # starts the named loops, returns at once
        await link.connected()                          # both channels up and HELLO exchanged
        await link.start_stream()                       # JOINTS at cfg.link.stream_rate_hz
        async for ev in link.events():                  # messages and link events, in arrival order
            match ev:
                case Joints(): ...                      # sample, t_ms (controller clock), joints, tcp pose
                case ButtonEdge(): ...                  # button, pressed, edge_no (repeat = duplicate)
                case ControllerState(): ...             # motors_on, lead_through, op_mode, executing, ...
                case Progress() | ExecDone() | HomeDone() | ControllerError(): ...
                case LinkUp() | LinkDown(): ...         # the link came up / went down (it reconnects itself)
        await link.set_lead_through(True)               # waits for the ACK
        n = await link.upload(movelist)                 # UPLOAD_BEGIN, MOVE x n, UPLOAD_END; waits for ACK
        await link.execute()                            # accepted; then
        done = await link.wait_exec_done(timeout_s)     # ExecDone(status OK | ABORTED | ERROR, n_done)
        await link.abort()                              # on the stream channel: works while a list runs
        await link.home(-1)                             # -> HomeDone; J6 = -180 (cw) / +180 (ccw)
        await link.set_light(Colour.GREEN)
        await link.stop_stream()
        link.stats                                      # LinkStats: samples, lost, reordered, reconnects

Behaviour:
- *Reconnect.* The ``link-connect`` loop connects both channels, exchanges HELLO and runs the session; when it
  ends (EOF, ProtocolError, a silent peer) it closes both sockets, emits :class:`LinkDown`, waits a capped
  exponential backoff with jitter (``backoff_initial_s`` doubling up to ``backoff_max_s``, times a random
  factor in [0.5, 1]) and tries again. A :class:`~smartweldd.errors.VersionMismatchError` is fatal: retrying
  cannot help, so it is emitted as ``LinkDown(fatal=True)`` and ``connected()`` raises it.
- *Liveness.* Both sides send HEARTBEAT every ``heartbeat_s``; a channel silent for ``peer_timeout_s`` ends
  the session. The command channel is exempt while EXECUTE or HOME runs, because the RAPID motion task is
  inside MoveL and cannot write; the stream channel (background task) keeps proving the controller alive.
- *Stream.* After a reconnect the stream is restarted if it was on. Lead-through is never re-sent (safety).
- *Events.* Joint samples beyond ``event_queue_size`` unconsumed events are dropped and counted; other events
  are never dropped. Use ``Joints.t_ms`` (controller clock) as the sample time, not the arrival time.
- Commands need the link up: while it is down they raise LinkError at once instead of queueing.

Parts, one job each: :mod:`~smartweldd.adapters.link_session` (one session: the two channels, their
handshake, receive loops and heartbeat), :mod:`~smartweldd.adapters.link_connection` (the reconnect loop,
up/down, the event queue), :mod:`~smartweldd.adapters.link_replies` (the futures waiting for ACKs, the
upload's end, EXEC_DONE and HOME_DONE) and :class:`ControllerLink` here (the commands).
"""

from __future__ import annotations

from smartweldd.adapters.link_connection import LinkConnection, LinkDown, LinkEvent, LinkStats, LinkUp
from smartweldd.errors import CommandRefusedError, LinkError
from smartweldd.movelist import MoveList
from smartweldd.protocol.codec import upload_messages
from smartweldd.protocol.constants import AbortReason, AckStatus, Channel, Colour
from smartweldd.protocol.messages import (
    Abort,
    ControllerError,
    ExecDone,
    Execute,
    HomeDone,
    LeadThrough,
    Light,
    StreamControl,
)

__all__ = ["ControllerLink", "LinkDown", "LinkEvent", "LinkStats", "LinkUp"]


class ControllerLink(LinkConnection):
    """The commands to the controller, over the link :class:`LinkConnection` keeps up. See the module
    docstring."""

    async def __aenter__(self) -> ControllerLink:
        await super().__aenter__()
        return self

    @property
    def last_controller_error(self) -> ControllerError | None:
        """The controller's last ERROR frame (it precedes the refusal or EXEC_DONE(ERROR) it explains)."""
        return self.replies.last_controller_error

    async def set_lead_through(self, on: bool) -> None:
        await self.replies.request(self._chan(Channel.COMMAND), LeadThrough(on), self.cfg.command_timeout_s)

    async def start_stream(self) -> None:
        period_ms = max(1, round(1000.0 / self.cfg.stream_rate_hz))
        self.stats.reset_stream()
        self._stream_wanted = True
        if self.cfg.stream == "egm":
            return  # the controller's EGM position stream runs from its program's start (rapid/SmartWeldEgm.mod)
        await self.replies.request(self._chan(Channel.STREAM), StreamControl(True, period_ms),
                                   self.cfg.command_timeout_s)

    async def stop_stream(self) -> None:
        self._stream_wanted = False
        if self.cfg.stream == "egm":
            return
        await self.replies.request(self._chan(Channel.STREAM), StreamControl(False, 0), self.cfg.command_timeout_s)

    async def set_light(self, colour: Colour, blink: bool = False) -> None:
        await self.replies.request(self._chan(Channel.STREAM), Light(Colour(colour), blink),
                                   self.cfg.command_timeout_s)

    async def upload(self, movelist: MoveList, timeout_s: float | None = None) -> int:
        """Upload a move list; returns the number of moves the controller stored. LinkError if refused."""
        timeout_s = self.cfg.upload_timeout_s if timeout_s is None else timeout_s
        msgs = upload_messages(movelist)
        n = len(msgs) - 2
        hello = self.controller_hello
        if hello is not None and hello.capacity and n > hello.capacity:
            raise CommandRefusedError(f"move list has {n} moves, the controller stores at most {hello.capacity}",
                                      command="UPLOAD_BEGIN", status=AckStatus.TOO_MANY.name)
        return await self.replies.upload(lambda: self._chan(Channel.COMMAND), msgs, timeout_s,
                                         self.cfg.command_timeout_s)

    async def execute(self, from_index: int = 0, *, command: Execute | None = None) -> None:
        """Start the uploaded list; returns once the controller accepted. Then ``wait_exec_done``.
        ``command`` is the whole EXECUTE with the weld process (``codec.execute_message``)."""
        await self.replies.execute(self._chan(Channel.COMMAND), command if command is not None else
                                   Execute(from_index), self.cfg.command_timeout_s)

    async def wait_exec_done(self, timeout_s: float) -> ExecDone:
        """The EXEC_DONE of the list started by ``execute`` (status OK, ABORTED or ERROR)."""
        return await self.replies.wait_exec_done(timeout_s)

    async def abort(self, reason: AbortReason = AbortReason.OPERATOR) -> None:
        """Stop motion now. Sent on the stream channel (read during motion), else on the command channel."""
        s = self._session
        channel = Channel.STREAM if s is not None and Channel.STREAM in s.chans else Channel.COMMAND
        await self.replies.request(self._chan(channel), Abort(reason), self.cfg.command_timeout_s)

    async def home(self, j6_sign: int, timeout_s: float | None = None) -> HomeDone:
        """Go home with J6 = j6_sign * 180 deg; returns HOME_DONE, LinkError if homing failed."""
        timeout_s = self.cfg.home_timeout_s if timeout_s is None else timeout_s
        return await self.replies.home(self._chan(Channel.COMMAND), j6_sign, self.cfg.command_timeout_s, timeout_s)

    async def _resume(self) -> None:
        try:
            await self.start_stream()
        except LinkError as exc:
            raise LinkError(f"could not restart the joint stream after reconnecting: {exc}") from exc
