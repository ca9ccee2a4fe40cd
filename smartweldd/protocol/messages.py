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

import functools
import math
import typing
from dataclasses import dataclass
from enum import IntEnum
from typing import Any, ClassVar

from smartweldd.movelist import RobTarget
from smartweldd.protocol.constants import (
    EXTAX_UNUSED,
    JOINTS_HAS_POSE,
    MESSAGES,
    PROTOCOL_VERSION,
    AbortReason,
    AckStatus,
    ArcEvent,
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
    WeldProcess,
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
    """Base of every protocol message. ``TYPE`` is its code.

    The wire order of the fields is stated once, in ``constants.MESSAGES[TYPE].fields``; ``to_fields`` and
    ``from_fields`` are derived from it. A message whose dataclass fields carry the layout's names needs no
    code of its own: each value is converted by its annotation (an ``IntEnum`` is checked and sent as its
    code, a ``bool`` as 0/1, a ``float`` must be finite). Only messages that group several wire fields into
    one value (a robtarget, the six joints) override ``wire_values``/``from_wire``; ``check`` holds a rule the
    types cannot say (HOME's sign, ERROR's joint range) and runs for both directions.
    """

    TYPE: ClassVar[MsgType]

    def check(self) -> None:
        """Raise ValueError naming the field when a value is out of its range (both directions)."""

    def wire_values(self) -> dict[str, Any]:
        """Field name -> wire value, for every field of the layout."""
        hints = _hints(type(self))
        return {name: _to_wire(hints[name], getattr(self, name), name) for name in _wire_names(self.TYPE)}

    @classmethod
    def from_wire(cls, values: dict[str, Any]) -> Message:
        hints = _hints(cls)
        return cls(**{name: _from_wire(hints[name], v, name) for name, v in values.items()})

    def to_fields(self) -> tuple[Any, ...]:
        self.check()
        values = self.wire_values()
        return tuple(values[name] for name in _wire_names(self.TYPE))

    @classmethod
    def from_fields(cls, values: tuple[Any, ...]) -> Message:
        msg = cls.from_wire(dict(zip(_wire_names(cls.TYPE), values, strict=True)))
        msg.check()
        return msg


@functools.cache
def _wire_names(t: MsgType) -> tuple[str, ...]:
    return tuple(name for name, _ in MESSAGES[t].fields)


_HINTS: dict[type, dict[str, Any]] = {}


def _hints(cls: type) -> dict[str, Any]:
    """The resolved field types of a message class, once per class (a dict, not functools.cache: mypy takes
    a frozen dataclass's class object for unhashable, because its instances define ``__hash__``)."""
    hints = _HINTS.get(cls)
    if hints is None:
        hints = _HINTS[cls] = typing.get_type_hints(cls)
    return hints


def _to_wire(hint: Any, value: Any, name: str) -> Any:
    if isinstance(hint, type) and issubclass(hint, IntEnum):
        return int(_enum(hint, value, name))
    if hint is bool:
        return int(bool(value))
    if hint is float:
        return _real(value, name)
    return value


def _from_wire(hint: Any, value: Any, name: str) -> Any:
    if isinstance(hint, type) and issubclass(hint, IntEnum):
        return _enum(hint, value, name)
    if hint is bool:
        return _bool(value, name)
    if hint is float:
        return _real(value, name)
    return value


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



@dataclass(frozen=True)
class Heartbeat(Message):
    TYPE: ClassVar[MsgType] = MsgType.HEARTBEAT
    t_ms: int = 0



# ------------------------------------------------------------------------------------- daemon -> controller
@dataclass(frozen=True)
class LeadThrough(Message):
    TYPE: ClassVar[MsgType] = MsgType.LEADTHROUGH
    on: bool



@dataclass(frozen=True)
class UploadBegin(Message):
    TYPE: ClassVar[MsgType] = MsgType.UPLOAD_BEGIN
    n_moves: int



_RT_PARTS = ("x", "y", "z", "q1", "q2", "q3", "q4", "cf1", "cf4", "cf6", "cfx",
             "eax_a", "eax_b", "eax_c", "eax_d", "eax_e", "eax_f")


def _target_values(prefix: str, t: RobTarget | None) -> dict[str, Any]:
    """The robtarget as the wire's ``<prefix>_x ... <prefix>_eax_f`` fields (all zero for None)."""
    if t is None:
        vals: tuple[Any, ...] = (0.0,) * 7 + (0, 0, 0, 0) + (0.0,) * 6
    else:
        vals = (*_reals(t.pos_mm, 3, f"{prefix} pos_mm"), *_reals(t.quat_wxyz, 4, f"{prefix} quat_wxyz"),
                *(int(c) for c in t.conf), *(EXTAX_UNUSED,) * 6)
    return {f"{prefix}_{k}": v for k, v in zip(_RT_PARTS, vals, strict=True)}


def _target_from(prefix: str, values: dict[str, Any]) -> RobTarget:
    v = [values[f"{prefix}_{k}"] for k in _RT_PARTS]
    pos = _reals(v[0:3], 3, f"{prefix} pos")
    quat = _reals(v[3:7], 4, f"{prefix} quat")
    _reals(v[11:17], 6, f"{prefix} extax")  # external axes: must be numbers, values unused (no track, no axes)
    return RobTarget(pos, quat, (int(v[7]), int(v[8]), int(v[9]), int(v[10])))  # type: ignore[arg-type]


@dataclass(frozen=True)
class UploadMove(Message):
    """One move of an upload. ``via`` is the circle point of a MoveC (None for MoveL/MoveJ).

    ``arc``: the arc burns while the torch moves to this target (with EXECUTE process ARC); ``job`` (-1 =
    none) or ``wire_feed_m_min`` and ``voltage_v`` are the weld data the controller sets when a weld starts
    on this move."""

    TYPE: ClassVar[MsgType] = MsgType.MOVE
    index: int
    code: MoveCode
    speed_mm_s: float
    target: RobTarget
    via: RobTarget | None = None
    role: MoveRole = MoveRole.WELD
    workpiece: int = 1
    zone_mm: int = 0
    arc: bool = False
    job: int = -1
    wire_feed_m_min: float = 0.0
    voltage_v: float = 0.0

    def check(self) -> None:
        code = _enum(MoveCode, self.code, "code")
        if (code == MoveCode.MOVEC) != (self.via is not None):
            raise ValueError(f"move {self.index}: a MoveC needs a via point, other moves must not have one")
        if not -1 <= self.job <= 255:
            raise ValueError(f"move {self.index}: job {self.job} is not -1 (none) or 0..255")

    def wire_values(self) -> dict[str, Any]:
        return {"index": self.index, "code": int(self.code), "role": int(_enum(MoveRole, self.role, "role")),
                "zone_mm": self.zone_mm, "workpiece": self.workpiece,
                "speed_mm_s": _real(self.speed_mm_s, "speed_mm_s"),
                **_target_values("t", self.target), **_target_values("c", self.via),
                "arc": int(bool(self.arc)), "job": int(self.job),
                "wire_feed_m_min": _real(self.wire_feed_m_min, "wire_feed_m_min"),
                "voltage_v": _real(self.voltage_v, "voltage_v")}

    @classmethod
    def from_wire(cls, v: dict[str, Any]) -> UploadMove:
        code = _enum(MoveCode, v["code"], "code")
        via = _target_from("c", v) if code == MoveCode.MOVEC else None
        return cls(v["index"], code, _real(v["speed_mm_s"], "speed_mm_s"), _target_from("t", v), via,
                   _enum(MoveRole, v["role"], "role"), v["workpiece"], v["zone_mm"], _bool(v["arc"], "arc"),
                   v["job"], _real(v["wire_feed_m_min"], "wire_feed_m_min"), _real(v["voltage_v"], "voltage_v"))


@dataclass(frozen=True)
class UploadEnd(Message):
    TYPE: ClassVar[MsgType] = MsgType.UPLOAD_END
    n_moves: int
    checksum: int



@dataclass(frozen=True)
class Execute(Message):
    """Run the uploaded list from ``from_index``, with the weld process and its schedule (ms)."""

    TYPE: ClassVar[MsgType] = MsgType.EXECUTE
    from_index: int = 0
    process: WeldProcess = WeldProcess.NONE
    preflow_ms: int = 0
    arc_timeout_ms: int = 0
    crater_fill_ms: int = 0
    burnback_ms: int = 0
    postflow_ms: int = 0

    def check(self) -> None:
        if self.process == WeldProcess.ARC and self.arc_timeout_ms <= 0:
            raise ValueError("arc_timeout_ms: must be > 0 with process ARC (the wait for the arc needs a bound)")



@dataclass(frozen=True)
class Abort(Message):
    TYPE: ClassVar[MsgType] = MsgType.ABORT
    reason: AbortReason = AbortReason.OPERATOR



@dataclass(frozen=True)
class Home(Message):
    """Go to the configured home joints with J6 = j6_sign * 180 deg (thesis 3.1)."""

    TYPE: ClassVar[MsgType] = MsgType.HOME
    j6_sign: int

    def check(self) -> None:
        if self.j6_sign not in (-1, 1):
            raise ValueError(f"j6_sign: {self.j6_sign!r} is not -1 or +1")


@dataclass(frozen=True)
class Light(Message):
    TYPE: ClassVar[MsgType] = MsgType.LIGHT
    colour: Colour
    blink: bool = False



@dataclass(frozen=True)
class StreamControl(Message):
    """Start (on) or stop the joint stream; ``period_ms`` 4 is 250 Hz, 10 is 100 Hz."""

    TYPE: ClassVar[MsgType] = MsgType.STREAM
    on: bool
    period_ms: int = 4



# ------------------------------------------------------------------------------------- controller -> daemon
@dataclass(frozen=True)
class Ack(Message):
    """Answer to the command with header seq ``acked_seq``; ``value`` as documented per command."""

    TYPE: ClassVar[MsgType] = MsgType.ACK
    acked_type: MsgType
    status: AckStatus
    acked_seq: int
    value: int = 0



@dataclass(frozen=True)
class Joints(Message):
    """One sample: ``sample`` counts from 0 since the stream started, ``t_ms`` is the controller clock."""

    TYPE: ClassVar[MsgType] = MsgType.JOINTS
    sample: int
    t_ms: int
    joints_deg: Joints6
    tcp_pos_mm: Vec3 | None = None
    tcp_quat_wxyz: Quat | None = None

    def check(self) -> None:
        if (self.tcp_pos_mm is None) != (self.tcp_quat_wxyz is None):
            raise ValueError("tcp_pos_mm and tcp_quat_wxyz go together")

    def wire_values(self) -> dict[str, Any]:
        joints = _reals(self.joints_deg, 6, "joints_deg")
        pos = _reals(self.tcp_pos_mm, 3, "tcp_pos_mm") if self.tcp_pos_mm is not None else (0.0,) * 3
        quat = (_reals(self.tcp_quat_wxyz, 4, "tcp_quat_wxyz") if self.tcp_quat_wxyz is not None
                else (0.0,) * 4)
        return {"sample": self.sample, "t_ms": self.t_ms,
                "flags": JOINTS_HAS_POSE if self.tcp_pos_mm is not None else 0,
                **dict(zip(_JOINT_NAMES, joints, strict=True)), **dict(zip(_POS_NAMES, pos, strict=True)),
                **dict(zip(_QUAT_NAMES, quat, strict=True))}

    @classmethod
    def from_wire(cls, v: dict[str, Any]) -> Joints:
        flags = v["flags"]
        if flags & ~JOINTS_HAS_POSE:
            raise ValueError(f"flags: unknown bits in {flags:#04x}")
        joints = _reals([v[n] for n in _JOINT_NAMES], 6, "joints")
        pos = _reals([v[n] for n in _POS_NAMES], 3, "tcp pos")
        quat = _reals([v[n] for n in _QUAT_NAMES], 4, "tcp quat")
        if flags & JOINTS_HAS_POSE:
            return cls(v["sample"], v["t_ms"], joints, pos, quat)  # type: ignore[arg-type]
        return cls(v["sample"], v["t_ms"], joints)  # type: ignore[arg-type]


_JOINT_NAMES = ("j1", "j2", "j3", "j4", "j5", "j6")
_POS_NAMES = ("x", "y", "z")
_QUAT_NAMES = ("q1", "q2", "q3", "q4")


@dataclass(frozen=True)
class ButtonEdge(Message):
    """An ASI button edge. ``edge_no`` counts every edge the controller sent, so a repeat is a duplicate."""

    TYPE: ClassVar[MsgType] = MsgType.BUTTON
    button: Button
    pressed: bool
    edge_no: int
    t_ms: int = 0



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



@dataclass(frozen=True)
class Progress(Message):
    TYPE: ClassVar[MsgType] = MsgType.PROGRESS
    move_index: int
    phase: ProgressPhase
    t_ms: int = 0



@dataclass(frozen=True)
class ExecDone(Message):
    TYPE: ClassVar[MsgType] = MsgType.EXEC_DONE
    status: ExecStatus
    n_done: int



@dataclass(frozen=True)
class ControllerError(Message):
    """A controller-side error. ``joint`` is 1..6 (0 = none), ``move_index`` -1 = none, ``value`` deg."""

    TYPE: ClassVar[MsgType] = MsgType.ERROR
    code: ErrorCode
    move_index: int = -1
    joint: int = 0
    value: float = 0.0
    errno: int = 0

    def check(self) -> None:
        if not 0 <= self.joint <= 6:
            raise ValueError(f"joint: {self.joint} is not 0..6")

    def describe(self) -> str:
        s = f"controller error {self.code.name}"
        if self.move_index >= 0:
            s += f" at move {self.move_index}"
        if self.code in (ErrorCode.ARC_IGNITION, ErrorCode.ARC_LOST):
            s += f", {self.value:.1f} mm along it"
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



@dataclass(frozen=True)
class ArcReport(Message):
    """A step of the weld process, or an arc fault, with where on the seam it happened: the move and its
    workpiece, the straight distance from the move's start point, and the TCP position (CRobT, mm)."""

    TYPE: ClassVar[MsgType] = MsgType.ARC
    event: ArcEvent
    move_index: int
    workpiece: int = 0
    along_mm: float = 0.0
    pos_mm: Vec3 = (0.0, 0.0, 0.0)
    t_ms: int = 0

    def wire_values(self) -> dict[str, Any]:
        x, y, z = _reals(self.pos_mm, 3, "pos_mm")
        return {"event": int(_enum(ArcEvent, self.event, "event")), "move_index": self.move_index,
                "workpiece": self.workpiece, "along_mm": _real(self.along_mm, "along_mm"),
                "x": x, "y": y, "z": z, "t_ms": self.t_ms}

    @classmethod
    def from_wire(cls, v: dict[str, Any]) -> ArcReport:
        pos = _reals((v["x"], v["y"], v["z"]), 3, "pos")
        return cls(_enum(ArcEvent, v["event"], "event"), v["move_index"], v["workpiece"],
                   _real(v["along_mm"], "along_mm"), pos, v["t_ms"])  # type: ignore[arg-type]

    @property
    def is_fault(self) -> bool:
        return self.event in (ArcEvent.NO_IGNITION, ArcEvent.ARC_LOST)

    def describe(self) -> str:
        x, y, z = self.pos_mm
        return (f"{self.event.name.lower().replace('_', ' ')} at move {self.move_index} (workpiece "
                f"{self.workpiece}), {self.along_mm:.1f} mm along it, TCP at ({x:.1f}, {y:.1f}, {z:.1f}) mm")


#: message class per type code; the codec dispatches on it
MESSAGE_CLASSES: dict[MsgType, type[Message]] = {
    c.TYPE: c for c in (Hello, Heartbeat, LeadThrough, UploadBegin, UploadMove, UploadEnd, Execute, Abort,
                        Home, Light, StreamControl, Ack, Joints, ButtonEdge, ControllerState, Progress,
                        ExecDone, ControllerError, HomeDone, ArcReport)
}
