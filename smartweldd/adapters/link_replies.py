"""The controller's answers the link waits for: the ACK of each command, the upload's last ACK, EXEC_DONE and
HOME_DONE (part of :class:`smartweldd.adapters.link.ControllerLink`).

:class:`Replies` sends a command on a :class:`~smartweldd.adapters.link_session.LinkChannel` and resolves
the future waiting for its answer when :meth:`Replies.on_message` sees it; a lost session fails every waiter
at once (:meth:`Replies.fail_all`). It also knows whether a motion runs, which decides whether the command
channel may be silent (the RAPID motion task cannot write inside a move).
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from typing import Any

from smartweldd.adapters.link_session import LinkChannel
from smartweldd.errors import CommandRefusedError, CommandTimeoutError, LinkError, MotionStoppedError
from smartweldd.protocol.constants import AckStatus, Channel, ExecStatus, MsgType
from smartweldd.protocol.messages import (
    Ack,
    ControllerError,
    ControllerState,
    ExecDone,
    Execute,
    Home,
    HomeDone,
    Message,
)

__all__ = ["Replies"]

_UPLOAD_TYPES = (MsgType.UPLOAD_BEGIN, MsgType.MOVE, MsgType.UPLOAD_END)


def _refused(what: str, ack: Ack, e: ControllerError | None, endpoint: str) -> CommandRefusedError:
    """The typed refusal of one ACK, with the ERROR frame that preceded it (the controller sends it first)."""
    detail = f" ({e.describe()})" if e is not None else ""
    return CommandRefusedError(f"{what}: {ack.status.name}{detail}", command=ack.acked_type.name,
                               status=ack.status.name, code=e.code.name if e is not None else None,
                               move_index=e.move_index if e is not None and e.move_index >= 0 else None,
                               endpoint=endpoint)


def _motion_stopped(st: ControllerState, endpoint: str) -> MotionStoppedError | None:
    """A stop RAPID cannot catch (protective stop, collision, singularity) raises no ERRNO: the motion task
    just stops, and the command channel goes silent. The controller's STATE says so (program_running 0, or
    motors_on 0) within its report period; the waiting EXECUTE or HOME fails at once instead of waiting
    execute_timeout_s (issue 9). None while the program runs with the motors on."""
    if st.program_running and st.motors_on:
        return None
    reason = "motors_off" if not st.motors_on else "program_stopped"  # motors off stops the program too
    text = ("the controller's motion program stopped during motion (protective stop, collision or an "
            "error it cannot report)" if reason == "program_stopped" else "the motors went off during motion")
    return MotionStoppedError(text, reason=reason, endpoint=endpoint)


def _fail(fut: asyncio.Future[Any] | None, err: LinkError) -> None:
    if fut is not None and not fut.done():
        fut.set_exception(err)
        fut.exception()  # mark retrieved: nobody may be awaiting it any more


class Replies:
    """Futures for the controller's answers, keyed by what they answer. ``endpoint`` names the controller
    in errors."""

    def __init__(self, endpoint: str) -> None:
        self.endpoint = endpoint
        self._pending: dict[tuple[Channel, int], asyncio.Future[Ack]] = {}
        self._upload_fut: asyncio.Future[Ack] | None = None
        self._exec_fut: asyncio.Future[ExecDone] | None = None
        self._home_fut: asyncio.Future[HomeDone] | None = None
        self._upload_lock = asyncio.Lock()
        self._motion_busy = False
        #: the controller's own word (STATE.executing): covers motion started before a reconnect
        self.controller_executing = False
        self.last_controller_error: ControllerError | None = None

    def motion_busy(self) -> bool:
        """An EXECUTE or HOME of ours runs, or the controller says it executes: the command channel is mute."""
        return self._motion_busy or self.controller_executing

    async def request(self, ch: LinkChannel, msg: Message, timeout_s: float) -> Ack:
        """Send ``msg`` and wait for its ACK; CommandRefusedError unless it is OK."""
        fut: asyncio.Future[Ack] = asyncio.get_running_loop().create_future()
        seq = ch.conn.next_send_seq
        key = (ch.channel, seq)
        self._pending[key] = fut
        try:
            ch.write(msg)
            await ch.drain(timeout_s)
            async with asyncio.timeout(timeout_s):
                ack = await fut
        except TimeoutError as exc:
            raise CommandTimeoutError(f"no ACK for {msg.TYPE.name} (seq {seq}) on the {ch.name} channel within "
                                      f"{timeout_s:.1f} s", command=msg.TYPE.name, timeout_s=timeout_s,
                                      endpoint=ch.endpoint, channel=ch.name) from exc
        finally:
            self._pending.pop(key, None)
        if ack.status != AckStatus.OK:
            raise _refused(f"controller refused {msg.TYPE.name}", ack, self.last_controller_error, self.endpoint)
        return ack

    async def upload(self, chan: Callable[[], LinkChannel], msgs: list[Message], timeout_s: float,
                     drain_s: float) -> int:
        """Send UPLOAD_BEGIN, the MOVEs and UPLOAD_END on ``chan()`` (looked up once the upload before has
        ended: the link may have gone down meanwhile); the number of moves stored, or the typed refusal (the
        controller ACKs only a refusal and the end)."""
        n = len(msgs) - 2
        async with self._upload_lock:
            ch = chan()
            fut: asyncio.Future[Ack] = asyncio.get_running_loop().create_future()
            self._upload_fut = fut
            try:
                for i, m in enumerate(msgs):
                    ch.write(m)
                    if i % 32 == 31:
                        await ch.drain(drain_s)
                await ch.drain(drain_s)
                try:
                    async with asyncio.timeout(timeout_s):
                        ack = await fut
                except TimeoutError as exc:
                    raise CommandTimeoutError(f"controller did not acknowledge the upload of {n} moves within "
                                              f"{timeout_s:.1f} s", command="UPLOAD_END", timeout_s=timeout_s,
                                              endpoint=ch.endpoint, channel=ch.name) from exc
            finally:
                self._upload_fut = None
        if ack.status != AckStatus.OK or ack.acked_type != MsgType.UPLOAD_END:
            what = f"move {ack.value}" if ack.acked_type == MsgType.MOVE else ack.acked_type.name
            raise _refused(f"controller refused the upload at {what}", ack, self.last_controller_error,
                           self.endpoint)
        return ack.value

    async def execute(self, ch: LinkChannel, command: Execute, timeout_s: float) -> None:
        """EXECUTE (with its weld process), accepted; its EXEC_DONE comes to :meth:`wait_exec_done`."""
        self._exec_fut = asyncio.get_running_loop().create_future()
        self._motion_busy = True
        try:
            await self.request(ch, command, timeout_s)
        except BaseException:
            self._motion_busy = False
            self._exec_fut = None
            raise

    async def wait_exec_done(self, timeout_s: float) -> ExecDone:
        fut = self._exec_fut
        if fut is None:
            raise LinkError("wait_exec_done without execute")
        try:
            async with asyncio.timeout(timeout_s):
                return await asyncio.shield(fut)
        except TimeoutError as exc:
            raise CommandTimeoutError(f"move list still running after {timeout_s:.1f} s", command="EXECUTE",
                                      timeout_s=timeout_s) from exc

    async def home(self, ch: LinkChannel, j6_sign: int, ack_timeout_s: float, timeout_s: float) -> HomeDone:
        """HOME, then its HOME_DONE; CommandRefusedError unless it ended OK."""
        fut: asyncio.Future[HomeDone] = asyncio.get_running_loop().create_future()
        self._home_fut = fut
        self._motion_busy = True
        try:
            await self.request(ch, Home(j6_sign), ack_timeout_s)
            try:
                async with asyncio.timeout(timeout_s):
                    done = await fut
            except TimeoutError as exc:
                raise CommandTimeoutError(f"homing not done within {timeout_s:.1f} s", command="HOME",
                                          timeout_s=timeout_s) from exc
        finally:
            self._home_fut = None
            self._motion_busy = self._exec_fut is not None and not self._exec_fut.done()
        if done.status != ExecStatus.OK:
            e = self.last_controller_error
            detail = f" ({e.describe()})" if e is not None else ""
            raise CommandRefusedError(f"homing ended with {done.status.name}{detail}", command="HOME",
                                      status=done.status.name, code=e.code.name if e is not None else None)
        return done

    def fail_all(self, err: LinkError) -> None:
        """The session is gone: every waiter fails with ``err``."""
        for f in [*self._pending.values(), self._upload_fut, self._exec_fut, self._home_fut]:
            _fail(f, err)
        self._motion_busy = False
        self.controller_executing = False

    def on_message(self, channel: Channel, msg: Message) -> bool:
        """Resolve what ``msg`` answers. False for an ACK: it is consumed here and is no link event."""
        match msg:
            case Ack():
                self._on_ack(channel, msg)
                return False
            case ControllerState():
                self.controller_executing = msg.executing
                err = _motion_stopped(msg, self.endpoint) if self._motion_busy else None
                if err is not None:
                    _fail(self._exec_fut, err)
                    _fail(self._home_fut, err)
                    self._motion_busy = False
            case ControllerError():
                self.last_controller_error = msg
            case ExecDone():
                if self._exec_fut is not None and not self._exec_fut.done():
                    self._exec_fut.set_result(msg)
                self._motion_busy = False
            case HomeDone():
                if self._home_fut is not None and not self._home_fut.done():
                    self._home_fut.set_result(msg)
                self._motion_busy = self._exec_fut is not None and not self._exec_fut.done()
        return True

    def _on_ack(self, channel: Channel, ack: Ack) -> None:
        if ack.acked_type in _UPLOAD_TYPES and self._upload_fut is not None:
            # the controller ACKs an upload only at its end or at the first refusal
            if not self._upload_fut.done() and (ack.status != AckStatus.OK or ack.acked_type == MsgType.UPLOAD_END):
                self._upload_fut.set_result(ack)
            return
        fut = self._pending.get((channel, ack.acked_seq))
        if fut is not None and not fut.done():
            fut.set_result(ack)
