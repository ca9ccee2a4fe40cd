"""The simulated controller's dispatch: which handler takes a frame (``protocol/behaviour.py`` DISPATCH, the
same table the RAPID dispatch is generated from), the ACK / ERROR / refusal frames, and the background task's
own handlers on the stream channel (a mixin of :class:`smartweldd.sim.controller.SimController`).

The command channel's handlers, the motion task's, are in :mod:`smartweldd.sim.motion_task`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from smartweldd.protocol.behaviour import DISPATCH, handler_name, refusal_frames
from smartweldd.protocol.constants import (
    STREAM_PERIOD_MAX_MS,
    STREAM_PERIOD_MIN_MS,
    AbortReason,
    AckStatus,
    Channel,
    ErrorCode,
    MsgType,
)
from smartweldd.protocol.messages import Abort, Ack, ControllerError, Light, Message, StreamControl

if TYPE_CHECKING:
    from smartweldd.sim.controller import SimController

__all__ = ["Dispatch"]


class Dispatch:
    """RAPID's generated dispatch (SwDispatchCommand / SwDispatchStream), its reply frames, and the stream
    channel's handlers (SmartWeldStream.mod)."""

    def _ack(self: SimController, channel: Channel, t: MsgType, seq: int, status: AckStatus = AckStatus.OK,
             value: int = 0) -> None:
        self._send(channel, Ack(t, status, seq, value))

    def _error(self: SimController, err: ControllerError, channel: Channel = Channel.COMMAND) -> None:
        self.log.errors_sent.append(err)
        self._send(channel, err)

    def _refuse(self: SimController, channel: Channel, code: ErrorCode, t: MsgType, seq: int) -> None:
        """ERROR + ACK REFUSED, the frames RAPID's SwRefuse sends (behaviour.refusal_frames)."""
        err, ack = refusal_frames(code, t, seq)
        self._error(err, channel)
        self._send(channel, ack)

    def _dispatch(self: SimController, channel: Channel, msg: Message, seq: int) -> None:
        """The generated RAPID dispatch, in Python: the handler behaviour.DISPATCH names for this channel."""
        table = DISPATCH[channel]
        if msg.TYPE not in table:
            self._refuse(channel, ErrorCode.BUSY, msg.TYPE, seq)
            return
        name = table[msg.TYPE]
        if name is not None:
            getattr(self, handler_name(name))(msg, seq)
            self._notify()

    def _stm_stream(self: SimController, msg: StreamControl, seq: int) -> None:
        self._stream_on = msg.on
        if msg.on:
            self._sample = 0
            self._period_s = min(max(msg.period_ms, STREAM_PERIOD_MIN_MS), STREAM_PERIOD_MAX_MS) / 1000.0
            if self.autostart_scenario:
                self.start_scenario()
        self._ack(Channel.STREAM, msg.TYPE, seq)

    def _stm_light(self: SimController, msg: Light, seq: int) -> None:
        self.light = (int(msg.colour), msg.blink)
        self._ack(Channel.STREAM, msg.TYPE, seq)

    def _stm_abort(self: SimController, msg: Abort, seq: int) -> None:
        self._ack(Channel.STREAM, msg.TYPE, seq)
        if (self._motion is not None or self._prechecking) and self.program_running:
            self._abort = AbortReason(msg.reason)  # RAPID: swAbortCount + 1, the motion task's IPers TRAP

