"""What the controller does with each message: the one source of the dispatch and the refusal rules.

Both controllers are built from this module, so they cannot disagree on it (issue 9):

- :data:`DISPATCH` names the handler of every message the daemon may send, per channel. The RAPID ``TEST``
  statements of ``SwDispatch`` (motion task) and ``SwStreamDispatch`` (background task) are generated from it
  into the marked blocks of ``rapid/SmartWeldMotion.mod`` and ``rapid/SmartWeldStream.mod``
  (``rapid_gen``), and the simulator looks its handlers up by the same names.
- :data:`REFUSALS` are the reasons a motion command is refused, in the order they are checked, each with its
  ERROR code, the condition in Python and in RAPID. ``SwRefusal`` in SmartWeldProtocol.sys is generated from
  it; the simulator calls :func:`refusal`.
- :func:`refusal_frames` is the exact answer to a refused command (ERROR, then ACK REFUSED), the same in
  RAPID (``SwRefuse``) and in the sim.

Pure: no I/O.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass

from smartweldd.protocol.constants import AckStatus, Channel, ErrorCode, MsgType
from smartweldd.protocol.messages import Ack, ControllerError

#: handler name per (channel, message the daemon sends). RAPID: ``Sw<Name>`` in the channel's task; sim:
#: ``SimController._on_<name>``. None: the frame is only a sign of life. A message not listed on a channel
#: is refused there with ERROR(BUSY) + ACK REFUSED (the codec already refuses it as the wrong channel, so a
#: correct daemon never sees that).
DISPATCH: dict[Channel, dict[MsgType, str | None]] = {
    Channel.COMMAND: {
        MsgType.HEARTBEAT: None,
        MsgType.LEADTHROUGH: "CmdLeadThrough",
        MsgType.UPLOAD_BEGIN: "CmdUploadBegin",
        MsgType.MOVE: "CmdMove",
        MsgType.UPLOAD_END: "CmdUploadEnd",
        MsgType.EXECUTE: "CmdExecute",
        MsgType.HOME: "CmdHome",
        MsgType.ABORT: "CmdAbortIdle",
    },
    Channel.STREAM: {
        MsgType.HEARTBEAT: None,
        MsgType.STREAM: "StmStream",
        MsgType.LIGHT: "StmLight",
        MsgType.ABORT: "StmAbort",
    },
}


def handler_name(name: str) -> str:
    """The simulator's method for a DISPATCH name: ``CmdLeadThrough`` -> ``_cmd_lead_through``."""
    return "_" + re.sub(r"(?<!^)([A-Z])", r"_\1", name).lower()


@dataclass(frozen=True)
class ControllerView:
    """What the refusal rules look at: the controller's state when a motion command arrives."""

    lead_through: bool
    motors_on: bool
    moves_loaded: int
    from_index: int = 0


@dataclass(frozen=True)
class Refusal:
    """One reason to refuse a motion command: which commands, the ERROR code, the test in Python and RAPID.

    The RAPID condition uses the parameters of the generated ``SwRefusal`` (``lead_through``, ``motors_on``,
    ``moves_loaded``, ``from_index``), named as :class:`ControllerView`'s fields.
    """

    code: ErrorCode
    commands: tuple[MsgType, ...]
    applies: Callable[[ControllerView], bool]
    rapid: str
    why: str


#: checked in this order; the first that applies is the answer
REFUSALS: tuple[Refusal, ...] = (
    Refusal(ErrorCode.LEADTHROUGH_ON, (MsgType.EXECUTE, MsgType.HOME), lambda v: v.lead_through,
            "lead_through", "the arm is free to be moved by hand: motion would fight the operator"),
    Refusal(ErrorCode.MOTORS_OFF, (MsgType.EXECUTE, MsgType.HOME), lambda v: not v.motors_on,
            "NOT motors_on", "a move instruction would wait for the motors without a word"),
    Refusal(ErrorCode.NO_PROGRAM, (MsgType.EXECUTE,),
            lambda v: v.moves_loaded == 0 or v.from_index >= v.moves_loaded,
            "moves_loaded = 0 OR from_index >= moves_loaded", "no complete upload, or from_index beyond it"),
)


def refusal(command: MsgType, view: ControllerView) -> ErrorCode | None:
    """The ERROR code a motion command is refused with, or None when it is accepted."""
    for r in REFUSALS:
        if command in r.commands and r.applies(view):
            return r.code
    return None


def refusal_frames(code: ErrorCode, command: MsgType, seq: int) -> tuple[ControllerError, Ack]:
    """The exact answer to a refused command: ERROR(code, errno 0, move -1, joint 0, value 0), then ACK
    REFUSED naming the command (RAPID ``SwRefuse``)."""
    return ControllerError(code, -1, 0, 0.0, 0), Ack(command, AckStatus.REFUSED, seq, 0)


def motion_error(code: ErrorCode, move_index: int) -> ControllerError:
    """The ERROR frame of a motion error the controller can catch (CalcJointT before the list moves): the
    code and the move only. RAPID cannot tell which joint, so neither does the sim (in v1 the sim sent a
    joint and an angle RAPID never could). ``errno`` stays 0: ``code`` already says what RAPID's ERRNO was
    (SwReportMotionError maps it); only INTERNAL carries the raw ERRNO."""
    return ControllerError(code, move_index, 0, 0.0, 0)
