"""The protocol's messages as frozen dataclasses: what the codec turns bytes into, and back.

One class per :class:`~smartweldd.protocol.constants.MsgType`. Each class knows how to flatten itself into the
field tuple of its layout (``constants.MESSAGES[TYPE].fields``) and how to rebuild itself from one, validating
enumerations, booleans and finiteness; :mod:`smartweldd.protocol.codec` does the framing around that.

Units are the protocol's: mm, deg, mm/s, ms; quaternions scalar-first ``[w, x, y, z]`` (ABB orient). Reals go
over the wire as float32, so a decoded value is the float32 nearest to what was sent.

Field validation raises ``ValueError`` naming the field; the codec converts that into ``ProtocolError`` for
received frames and ``LocalProtocolError`` for frames we were asked to send.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

from smartweldd.movelist import RobTarget
from smartweldd.protocol.constants import (
    EXTAX_UNUSED,
    JOINTS_HAS_POSE,
    PROTOCOL_VERSION,
    AbortReason,
    AckStatus,
    Button,
    Channel,
    Colour,
    ErrorCode,
    ExecStatus,
    MoveCode,
    MoveRole,
    MsgType,
    OpMode,
    ProgressPhase,
    Role,
)

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
Joints6 = tuple[float, float, float, float, float, float]


def _enum(cls: Any, value: Any, name: str) -> Any:
    try:
        return cls(int(value))
    except (ValueError, TypeError) as exc:
        raise ValueError(f"{name}: {value!r} is not a valid {cls.__name__}") from exc


def _bool(value: Any, name: str) -> bool:
    if value in (0, 1):
        return bool(value)
    raise ValueError(f"{name}: {value!r} is not 0 or 1")


def _real(value: Any, name: str) -> float:
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name}: {v!r} is not finite")
    return v


def _reals(values: Any, n: int, name: str) -> tuple[float, ...]:
    vals = tuple(values)
    if len(vals) != n:
        raise ValueError(f"{name}: needs {n} numbers, got {len(vals)}")
    return tuple(_real(v, f"{name}[{i}]") for i, v in enumerate(vals))


class Message:
    """Base of every protocol message. ``TYPE`` is its code; ``to_fields``/``from_fields`` map the layout."""

    TYPE: ClassVar[MsgType]

    def to_fields(self) -> tuple[Any, ...]:
        raise NotImplementedError

    @classmethod
    def from_fields(cls, values: tuple[Any, ...]) -> Message:
        raise NotImplementedError


@dataclass(frozen=True)
class ConnectionClosed:
    """Not a message: the peer closed its end cleanly (``receive_data(b"")`` between frames)."""


Event = Message | ConnectionClosed


# ------------------------------------------------------------------------------------------------ both ways
@dataclass(frozen=True)
class Hello(Message):
    """First frame each way on each channel. The daemon's HELLO tells the controller the liveness timing."""

    TYPE: ClassVar[MsgType] = MsgType.HELLO
    role: Role
    channel: Channel
    capacity: int = 0
    heartbeat_ms: int = 0
    timeout_ms: int = 0
    version: int = PROTOCOL_VERSION

    def to_fields(self) -> tuple[Any, ...]:
        return (self.version, int(self.role), int(self.channel), self.capacity, self.heartbeat_ms,
                self.timeout_ms)

    @classmethod
    def from_fields(cls, v: tuple[Any, ...]) -> Hello:
        # the version is checked by the codec (with a clear message) before the enums here
        return cls(_enum(Role, v[1], "role"), _enum(Channel, v[2], "channel"), v[3], v[4], v[5], v[0])


@dataclass(frozen=True)
class Heartbeat(Message):
    TYPE: ClassVar[MsgType] = MsgType.HEARTBEAT
    t_ms: int = 0

    def to_fields(self) -> tuple[Any, ...]:
        return (self.t_ms,)

    @classmethod
    def from_fields(cls, v: tuple[Any, ...]) -> Heartbeat:
        return cls(v[0])


# ------------------------------------------------------------------------------------- daemon -> controller
@dataclass(frozen=True)
class LeadThrough(Message):
    TYPE: ClassVar[MsgType] = MsgType.LEADTHROUGH
    on: bool

    def to_fields(self) -> tuple[Any, ...]:
        return (int(bool(self.on)),)

    @classmethod
    def from_fields(cls, v: tuple[Any, ...]) -> LeadThrough:
        return cls(_bool(v[0], "on"))


@dataclass(frozen=True)
class UploadBegin(Message):
    TYPE: ClassVar[MsgType] = MsgType.UPLOAD_BEGIN
    n_moves: int

    def to_fields(self) -> tuple[Any, ...]:
        return (self.n_moves,)

    @classmethod
    def from_fields(cls, v: tuple[Any, ...]) -> UploadBegin:
        return cls(v[0])


def _target_fields(t: RobTarget | None) -> tuple[Any, ...]:
    if t is None:
        return (0.0,) * 7 + (0, 0, 0, 0) + (0.0,) * 6
    return (*_reals(t.pos_mm, 3, "pos_mm"), *_reals(t.quat_wxyz, 4, "quat_wxyz"),
            *(int(c) for c in t.conf), *(EXTAX_UNUSED,) * 6)


def _target_from(v: tuple[Any, ...], name: str) -> RobTarget:
    pos = _reals(v[0:3], 3, f"{name} pos")
    quat = _reals(v[3:7], 4, f"{name} quat")
    _reals(v[11:17], 6, f"{name} extax")  # external axes: must be numbers, values unused (no track, no axes)
    return RobTarget(pos, quat, (int(v[7]), int(v[8]), int(v[9]), int(v[10])))  # type: ignore[arg-type]


@dataclass(frozen=True)
class UploadMove(Message):
    """One move of an upload. ``via`` is the circle point of a MoveC (None for MoveL/MoveJ)."""

    TYPE: ClassVar[MsgType] = MsgType.MOVE
    index: int
    code: MoveCode
    speed_mm_s: float
    target: RobTarget
    via: RobTarget | None = None
    role: MoveRole = MoveRole.WELD
    workpiece: int = 1
    zone_mm: int = 0

    def to_fields(self) -> tuple[Any, ...]:
        code = _enum(MoveCode, self.code, "code")
        if (code == MoveCode.MOVEC) != (self.via is not None):
            raise ValueError(f"move {self.index}: a MoveC needs a via point, other moves must not have one")
        return (self.index, int(code), int(self.role), self.zone_mm, self.workpiece,
                _real(self.speed_mm_s, "speed_mm_s"), *_target_fields(self.target), *_target_fields(self.via))

    @classmethod
    def from_fields(cls, v: tuple[Any, ...]) -> UploadMove:
        code = _enum(MoveCode, v[1], "code")
        target = _target_from(v[6:23], "target")
        via = _target_from(v[23:40], "via") if code == MoveCode.MOVEC else None
        return cls(v[0], code, _real(v[5], "speed_mm_s"), target, via, _enum(MoveRole, v[2], "role"),
                   v[4], v[3])


@dataclass(frozen=True)
class UploadEnd(Message):
    TYPE: ClassVar[MsgType] = MsgType.UPLOAD_END
    n_moves: int
    checksum: int

    def to_fields(self) -> tuple[Any, ...]:
        return (self.n_moves, self.checksum)

    @classmethod
    def from_fields(cls, v: tuple[Any, ...]) -> UploadEnd:
        return cls(v[0], v[1])


@dataclass(frozen=True)
class Execute(Message):
    TYPE: ClassVar[MsgType] = MsgType.EXECUTE
    from_index: int = 0

    def to_fields(self) -> tuple[Any, ...]:
        return (self.from_index,)

    @classmethod
    def from_fields(cls, v: tuple[Any, ...]) -> Execute:
        return cls(v[0])


@dataclass(frozen=True)
class Abort(Message):
    TYPE: ClassVar[MsgType] = MsgType.ABORT
    reason: AbortReason = AbortReason.OPERATOR

    def to_fields(self) -> tuple[Any, ...]:
        return (int(self.reason),)

    @classmethod
    def from_fields(cls, v: tuple[Any, ...]) -> Abort:
        return cls(_enum(AbortReason, v[0], "reason"))


@dataclass(frozen=True)
class Home(Message):
    """Go to the configured home joints with J6 = j6_sign * 180 deg (thesis 3.1)."""

    TYPE: ClassVar[MsgType] = MsgType.HOME
    j6_sign: int

    def to_fields(self) -> tuple[Any, ...]:
        if self.j6_sign not in (-1, 1):
            raise ValueError(f"j6_sign: {self.j6_sign!r} is not -1 or +1")
        return (self.j6_sign,)

    @classmethod
    def from_fields(cls, v: tuple[Any, ...]) -> Home:
        if v[0] not in (-1, 1):
            raise ValueError(f"j6_sign: {v[0]!r} is not -1 or +1")
        return cls(v[0])


@dataclass(frozen=True)
class Light(Message):
    TYPE: ClassVar[MsgType] = MsgType.LIGHT
    colour: Colour
    blink: bool = False

    def to_fields(self) -> tuple[Any, ...]:
        return (int(self.colour), int(bool(self.blink)))

    @classmethod
    def from_fields(cls, v: tuple[Any, ...]) -> Light:
        return cls(_enum(Colour, v[0], "colour"), _bool(v[1], "blink"))


@dataclass(frozen=True)
class StreamControl(Message):
    """Start (on) or stop the joint stream; ``period_ms`` 4 is 250 Hz, 10 is 100 Hz."""

    TYPE: ClassVar[MsgType] = MsgType.STREAM
    on: bool
    period_ms: int = 4

    def to_fields(self) -> tuple[Any, ...]:
        return (int(bool(self.on)), self.period_ms)

    @classmethod
    def from_fields(cls, v: tuple[Any, ...]) -> StreamControl:
        return cls(_bool(v[0], "on"), v[1])


# ------------------------------------------------------------------------------------- controller -> daemon
@dataclass(frozen=True)
class Ack(Message):
    """Answer to the command with header seq ``acked_seq``; ``value`` as documented per command."""

    TYPE: ClassVar[MsgType] = MsgType.ACK
    acked_type: MsgType
    status: AckStatus
    acked_seq: int
    value: int = 0

    def to_fields(self) -> tuple[Any, ...]:
        return (int(self.acked_type), int(self.status), self.acked_seq, self.value)

    @classmethod
    def from_fields(cls, v: tuple[Any, ...]) -> Ack:
        return cls(_enum(MsgType, v[0], "acked_type"), _enum(AckStatus, v[1], "status"), v[2], v[3])


@dataclass(frozen=True)
class Joints(Message):
    """One sample: ``sample`` counts from 0 since the stream started, ``t_ms`` is the controller clock."""

    TYPE: ClassVar[MsgType] = MsgType.JOINTS
    sample: int
    t_ms: int
    joints_deg: Joints6
    tcp_pos_mm: Vec3 | None = None
    tcp_quat_wxyz: Quat | None = None

    def to_fields(self) -> tuple[Any, ...]:
        has_pose = self.tcp_pos_mm is not None
        if has_pose != (self.tcp_quat_wxyz is not None):
            raise ValueError("tcp_pos_mm and tcp_quat_wxyz go together")
        pos = _reals(self.tcp_pos_mm, 3, "tcp_pos_mm") if self.tcp_pos_mm is not None else (0.0,) * 3
        quat = (_reals(self.tcp_quat_wxyz, 4, "tcp_quat_wxyz") if self.tcp_quat_wxyz is not None
                else (0.0,) * 4)
        return (self.sample, self.t_ms, JOINTS_HAS_POSE if has_pose else 0,
                *_reals(self.joints_deg, 6, "joints_deg"), *pos, *quat)

    @classmethod
    def from_fields(cls, v: tuple[Any, ...]) -> Joints:
        flags = v[2]
        if flags & ~JOINTS_HAS_POSE:
            raise ValueError(f"flags: unknown bits in {flags:#04x}")
        joints = _reals(v[3:9], 6, "joints")
        pos = _reals(v[9:12], 3, "tcp pos")
        quat = _reals(v[12:16], 4, "tcp quat")
        if flags & JOINTS_HAS_POSE:
            return cls(v[0], v[1], joints, pos, quat)  # type: ignore[arg-type]
        return cls(v[0], v[1], joints)  # type: ignore[arg-type]


@dataclass(frozen=True)
class ButtonEdge(Message):
    """An ASI button edge. ``edge_no`` counts every edge the controller sent, so a repeat is a duplicate."""

    TYPE: ClassVar[MsgType] = MsgType.BUTTON
    button: Button
    pressed: bool
    edge_no: int
    t_ms: int = 0

    def to_fields(self) -> tuple[Any, ...]:
        return (int(self.button), int(bool(self.pressed)), self.edge_no, self.t_ms)

    @classmethod
    def from_fields(cls, v: tuple[Any, ...]) -> ButtonEdge:
        return cls(_enum(Button, v[0], "button"), _bool(v[1], "pressed"), v[2], v[3])


@dataclass(frozen=True)
class ControllerState(Message):
    TYPE: ClassVar[MsgType] = MsgType.STATE
    motors_on: bool
    lead_through: bool
    op_mode: OpMode
    program_running: bool
    executing: bool
    moves_loaded: int = 0
    t_ms: int = 0

    def to_fields(self) -> tuple[Any, ...]:
        return (int(bool(self.motors_on)), int(bool(self.lead_through)), int(self.op_mode),
                int(bool(self.program_running)), int(bool(self.executing)), self.moves_loaded, self.t_ms)

    @classmethod
    def from_fields(cls, v: tuple[Any, ...]) -> ControllerState:
        return cls(_bool(v[0], "motors_on"), _bool(v[1], "lead_through"), _enum(OpMode, v[2], "op_mode"),
                   _bool(v[3], "program_running"), _bool(v[4], "executing"), v[5], v[6])


@dataclass(frozen=True)
class Progress(Message):
    TYPE: ClassVar[MsgType] = MsgType.PROGRESS
    move_index: int
    phase: ProgressPhase
    t_ms: int = 0

    def to_fields(self) -> tuple[Any, ...]:
        return (self.move_index, int(self.phase), self.t_ms)

    @classmethod
    def from_fields(cls, v: tuple[Any, ...]) -> Progress:
        return cls(v[0], _enum(ProgressPhase, v[1], "phase"), v[2])


@dataclass(frozen=True)
class ExecDone(Message):
    TYPE: ClassVar[MsgType] = MsgType.EXEC_DONE
    status: ExecStatus
    n_done: int

    def to_fields(self) -> tuple[Any, ...]:
        return (int(self.status), self.n_done)

    @classmethod
    def from_fields(cls, v: tuple[Any, ...]) -> ExecDone:
        return cls(_enum(ExecStatus, v[0], "status"), v[1])


@dataclass(frozen=True)
class ControllerError(Message):
    """A controller-side error. ``joint`` is 1..6 (0 = none), ``move_index`` -1 = none, ``value`` deg."""

    TYPE: ClassVar[MsgType] = MsgType.ERROR
    code: ErrorCode
    move_index: int = -1
    joint: int = 0
    value: float = 0.0
    errno: int = 0

    def to_fields(self) -> tuple[Any, ...]:
        return (int(self.code), self.errno, self.move_index, self.joint, _real(self.value, "value"))

    @classmethod
    def from_fields(cls, v: tuple[Any, ...]) -> ControllerError:
        if not 0 <= v[3] <= 6:
            raise ValueError(f"joint: {v[3]} is not 0..6")
        return cls(_enum(ErrorCode, v[0], "code"), v[2], v[3], _real(v[4], "value"), v[1])

    def describe(self) -> str:
        s = f"controller error {self.code.name}"
        if self.move_index >= 0:
            s += f" at move {self.move_index}"
        if self.joint:
            s += f" on J{self.joint} ({self.value:.1f} deg)"
        if self.errno:
            s += f" [errno {self.errno}]"
        return s


@dataclass(frozen=True)
class HomeDone(Message):
    TYPE: ClassVar[MsgType] = MsgType.HOME_DONE
    status: ExecStatus
    j6_deg: float

    def to_fields(self) -> tuple[Any, ...]:
        return (int(self.status), _real(self.j6_deg, "j6_deg"))

    @classmethod
    def from_fields(cls, v: tuple[Any, ...]) -> HomeDone:
        return cls(_enum(ExecStatus, v[0], "status"), _real(v[1], "j6_deg"))


#: message class per type code; the codec dispatches on it
MESSAGE_CLASSES: dict[MsgType, type[Message]] = {
    c.TYPE: c for c in (Hello, Heartbeat, LeadThrough, UploadBegin, UploadMove, UploadEnd, Execute, Abort,
                        Home, Light, StreamControl, Ack, Joints, ButtonEdge, ControllerState, Progress,
                        ExecDone, ControllerError, HomeDone)
}
