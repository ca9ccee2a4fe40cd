"""EGM position feedback (ABB Externally Guided Motion, UDP + protobuf): the sans-IO part.

With ``link.stream = "egm"`` the controller's motion task runs ``EGMStreamStart \\SampleRate:=4`` (rapid/
SmartWeldEgm.mod) and the controller sends one ``EgmRobot`` protobuf message per UDP datagram every 4 ms to the
daemon (the "sensor"), without waiting for an answer: ABB's position stream, which is what EGM offers at 250 Hz
while ordinary RAPID moves run (Application manual *Externally Guided Motion*, RobotWare 7, 3HAC073318-001,
"EGMStreamStart"; the ``egm.proto`` it describes ships with RobotWare and RobotStudio). This module turns one
datagram into an :class:`EgmFeedback` (:func:`decode_robot`), builds one for the simulator
(:func:`encode_robot`), and classifies sequence numbers (:class:`SeqTracker`). No socket, no clock.

Why our own descriptor with the ``protobuf`` package and not ``abb-robot-client``: that package's ``EGM`` class
owns a blocking socket bound to every interface on a fixed port and polls it with ``select`` (no asyncio), it
lets a garbage datagram's ``DecodeError`` escape, it brings requests, websocket-client and numpy for its RWS
half, and its message classes live in a private module (``abb_robot_client._egm_protobuf``). What we need is
the wire format, so the part of ABB's ``egm.proto`` we read is declared below, field numbers and types as ABB
gives them, in a private descriptor pool (no ``protoc`` step, no generated code tied to a protobuf release).
``tests/test_egm.py`` decodes datagrams that abb-robot-client's generated ``egm_pb2`` (from ABB's full file)
serialised, so a wrong field number here fails a test.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

from smartweldd.errors import EgmDecodeError

__all__ = ["EGM_JOINTS", "EgmFeedback", "SeqTracker", "SeqVerdict", "decode_robot", "encode_robot"]

#: joints the GoFa reports in ``feedBack.joints`` (a 7-axis arm would send 7: refused, named)
EGM_JOINTS = 6
#: the largest datagram we read: a full EgmRobot is a few hundred bytes, and the OmniCore's UDP payload is
#: bounded by one Ethernet frame
MAX_DATAGRAM = 1400
#: EgmHeader.MessageType.MSGTYPE_DATA: what a robot sends (COMMAND and CORRECTION come from a sensor)
MSGTYPE_DATA = 2
#: EgmMotorState.MotorStateType and EgmRapidCtrlExecState.RapidCtrlExecStateType values
MOTORS_ON, MOTORS_OFF = 1, 2
RAPID_STOPPED, RAPID_RUNNING = 1, 2

# FieldDescriptorProto's label and type numbers (descriptor.proto): fixed by protobuf itself
_OPT, _REQ, _REP = 1, 2, 3
_DOUBLE, _UINT64, _UINT32, _MSG, _ENUM = 1, 4, 13, 11, 14

#: the subset of ABB's egm.proto (proto2, package abb.egm) that position feedback uses: message -> fields
#: (name, number, label, type, type name). Everything else in an EgmRobot (planned, mciState, testSignals,
#: measuredForce, ...) is kept as unknown fields and ignored.
_MESSAGES: dict[str, list[tuple[str, int, int, int, str]]] = {
    "EgmHeader": [("seqno", 1, _OPT, _UINT32, ""), ("tm", 2, _OPT, _UINT32, ""),
                  ("mtype", 3, _OPT, _ENUM, ".abb.egm.EgmHeader.MessageType")],
    "EgmCartesian": [("x", 1, _REQ, _DOUBLE, ""), ("y", 2, _REQ, _DOUBLE, ""), ("z", 3, _REQ, _DOUBLE, "")],
    "EgmQuaternion": [("u0", 1, _REQ, _DOUBLE, ""), ("u1", 2, _REQ, _DOUBLE, ""), ("u2", 3, _REQ, _DOUBLE, ""),
                      ("u3", 4, _REQ, _DOUBLE, "")],
    "EgmClock": [("sec", 1, _REQ, _UINT64, ""), ("usec", 2, _REQ, _UINT64, "")],
    "EgmPose": [("pos", 1, _OPT, _MSG, ".abb.egm.EgmCartesian"), ("orient", 2, _OPT, _MSG, ".abb.egm.EgmQuaternion")],
    "EgmJoints": [("joints", 1, _REP, _DOUBLE, "")],
    "EgmFeedBack": [("joints", 1, _OPT, _MSG, ".abb.egm.EgmJoints"), ("cartesian", 2, _OPT, _MSG, ".abb.egm.EgmPose"),
                    ("externalJoints", 3, _OPT, _MSG, ".abb.egm.EgmJoints"),
                    ("time", 4, _OPT, _MSG, ".abb.egm.EgmClock")],
    "EgmMotorState": [("state", 1, _REQ, _ENUM, ".abb.egm.EgmMotorState.MotorStateType")],
    "EgmRapidCtrlExecState": [("state", 1, _REQ, _ENUM, ".abb.egm.EgmRapidCtrlExecState.RapidCtrlExecStateType")],
    "EgmRobot": [("header", 1, _OPT, _MSG, ".abb.egm.EgmHeader"), ("feedBack", 2, _OPT, _MSG, ".abb.egm.EgmFeedBack"),
                 ("motorState", 4, _OPT, _MSG, ".abb.egm.EgmMotorState"),
                 ("rapidExecState", 8, _OPT, _MSG, ".abb.egm.EgmRapidCtrlExecState")],
}
_ENUMS: dict[str, tuple[str, list[tuple[str, int]]]] = {
    "EgmHeader": ("MessageType", [("MSGTYPE_UNDEFINED", 0), ("MSGTYPE_COMMAND", 1), ("MSGTYPE_DATA", 2),
                                  ("MSGTYPE_CORRECTION", 3), ("MSGTYPE_PATH_CORRECTION", 4)]),
    "EgmMotorState": ("MotorStateType", [("MOTORS_UNDEFINED", 0), ("MOTORS_ON", 1), ("MOTORS_OFF", 2)]),
    "EgmRapidCtrlExecState": ("RapidCtrlExecStateType", [("RAPID_UNDEFINED", 0), ("RAPID_STOPPED", 1),
                                                         ("RAPID_RUNNING", 2)]),
}


@functools.cache
def _robot_class() -> Any:
    """The EgmRobot message class, built on first use: protobuf is imported only when EGM is used."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    fd = descriptor_pb2.FileDescriptorProto(name="smartweldd/egm_subset.proto", package="abb.egm", syntax="proto2")
    for name, fields in _MESSAGES.items():
        msg = fd.message_type.add(name=name)
        for fname, number, label, ftype, tname in fields:
            f = msg.field.add(name=fname, number=number, label=label, type=ftype)
            if tname:
                f.type_name = tname
        if name in _ENUMS:
            ename, values = _ENUMS[name]
            e = msg.enum_type.add(name=ename)
            for vname, v in values:
                e.value.add(name=vname, number=v)
    pool = descriptor_pool.DescriptorPool()  # private: another egm_pb2 in the default pool cannot clash
    pool.Add(fd)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName("abb.egm.EgmRobot"))



@dataclass(frozen=True)
class EgmFeedback:
    """One EgmRobot datagram: what the robot is at. Units as EGM's: degrees, millimetres, quaternion
    [u0, u1, u2, u3] = [w, x, y, z].

    ``seqno`` counts datagrams (uint32, wraps), ``tm_ms`` is the controller's send time in ms (uint32,
    EgmHeader.tm), ``clock_s`` the feedback time (EgmClock sec + usec) when sent. ``motors_on`` and
    ``rapid_running`` are None when the datagram did not say."""

    seqno: int
    tm_ms: int
    joints_deg: tuple[float, ...]
    tcp_pos_mm: tuple[float, float, float] | None = None
    tcp_quat_wxyz: tuple[float, float, float, float] | None = None
    clock_s: float | None = None
    motors_on: bool | None = None
    rapid_running: bool | None = None


def _finite(values: tuple[float, ...], what: str) -> tuple[float, ...]:
    for i, v in enumerate(values):
        if not math.isfinite(v):
            raise EgmDecodeError(f"EGM {what}[{i}] is {v!r}, not a finite number")
    return values


def decode_robot(data: bytes) -> EgmFeedback:
    """One EgmRobot datagram -> :class:`EgmFeedback`; :class:`~smartweldd.errors.EgmDecodeError` (and
    nothing else) for anything that is not position feedback we can use."""
    if len(data) > MAX_DATAGRAM:
        raise EgmDecodeError(f"EGM datagram of {len(data)} bytes is over {MAX_DATAGRAM}")
    from google.protobuf.message import DecodeError

    msg = _robot_class()()
    try:
        msg.ParseFromString(data)
    except (DecodeError, RuntimeWarning, ValueError) as exc:  # proto2 required fields missing -> DecodeError
        raise EgmDecodeError(f"not an EgmRobot message: {exc}") from exc
    if not msg.HasField("header") or not msg.header.HasField("seqno") or not msg.header.HasField("tm"):
        raise EgmDecodeError("EGM datagram without header seqno and tm")
    if msg.header.mtype != MSGTYPE_DATA:
        raise EgmDecodeError(f"EGM header mtype {msg.header.mtype} is not MSGTYPE_DATA ({MSGTYPE_DATA})")
    if not msg.HasField("feedBack") or not msg.feedBack.HasField("joints"):
        raise EgmDecodeError("EGM datagram without feedBack.joints")
    fb = msg.feedBack
    joints = _finite(tuple(fb.joints.joints), "feedBack.joints")
    if len(joints) != EGM_JOINTS:
        raise EgmDecodeError(f"EGM feedBack.joints has {len(joints)} values, the GoFa has {EGM_JOINTS}")
    pos = quat = None
    if fb.HasField("cartesian") and fb.cartesian.HasField("pos") and fb.cartesian.HasField("orient"):
        p, o = fb.cartesian.pos, fb.cartesian.orient
        pos = _finite((p.x, p.y, p.z), "feedBack.cartesian.pos")
        quat = _finite((o.u0, o.u1, o.u2, o.u3), "feedBack.cartesian.orient")
    clock_s = fb.time.sec + fb.time.usec * 1e-6 if fb.HasField("time") else None
    motors = msg.motorState.state == MOTORS_ON if msg.HasField("motorState") else None
    running = msg.rapidExecState.state == RAPID_RUNNING if msg.HasField("rapidExecState") else None
    return EgmFeedback(msg.header.seqno, msg.header.tm, joints, pos, quat,  # type: ignore[arg-type]
                       clock_s, motors, running)


def encode_robot(fb: EgmFeedback) -> bytes:
    """The EgmRobot datagram a controller sends for ``fb`` (the simulator's side of :func:`decode_robot`)."""
    from google.protobuf.message import EncodeError

    msg = _robot_class()()
    msg.header.seqno = fb.seqno % (1 << 32)
    msg.header.tm = fb.tm_ms % (1 << 32)
    msg.header.mtype = MSGTYPE_DATA
    msg.feedBack.joints.joints.extend(fb.joints_deg)
    if fb.tcp_pos_mm is not None and fb.tcp_quat_wxyz is not None:
        p, o = msg.feedBack.cartesian.pos, msg.feedBack.cartesian.orient
        p.x, p.y, p.z = fb.tcp_pos_mm
        o.u0, o.u1, o.u2, o.u3 = fb.tcp_quat_wxyz
    if fb.clock_s is not None:
        sec = math.floor(fb.clock_s)
        msg.feedBack.time.sec = sec
        msg.feedBack.time.usec = min(999_999, round((fb.clock_s - sec) * 1e6))
    if fb.motors_on is not None:
        msg.motorState.state = MOTORS_ON if fb.motors_on else MOTORS_OFF
    if fb.rapid_running is not None:
        msg.rapidExecState.state = RAPID_RUNNING if fb.rapid_running else RAPID_STOPPED
    try:
        return bytes(msg.SerializeToString())
    except EncodeError as exc:  # pragma: no cover - every required field is set above
        raise ValueError(f"cannot encode EGM feedback: {exc}") from exc


#: a datagram further behind than this is not UDP reordering (which displaces a few datagrams) but a stream
#: started again with a new seqno (EGMReset + EGMStreamStart after ExitCycle or a program restart): 1 s at 4 ms
RESTART_WINDOW = 250


@dataclass(frozen=True)
class SeqVerdict:
    """What one sequence number means: ``fresh`` (use it; ``lost`` datagrams were skipped before it),
    ``restart`` (use it: the stream started again, far from the last seqno), ``duplicate`` (the last one
    again) or ``late`` (a little older than the last one used: UDP reordered it)."""

    kind: str
    lost: int = 0


class SeqTracker:
    """Wrap-aware classification of EgmHeader.seqno (uint32). UDP may lose, duplicate and reorder; only fresh
    datagrams become samples, so the samples keep the controller's order. A jump of more than
    :data:`RESTART_WINDOW` either way is a restarted stream, not a loss or a reordering: without this a stream
    restarted at seqno 0 would be "late" for as long as the old one had run."""

    _MOD = 1 << 32

    def __init__(self) -> None:
        self.last: int | None = None

    def reset(self) -> None:
        self.last = None

    def classify(self, seqno: int) -> SeqVerdict:
        if self.last is None:
            self.last = seqno
            return SeqVerdict("fresh")
        ahead = (seqno - self.last) % self._MOD
        if ahead == 0:
            return SeqVerdict("duplicate")
        if self._MOD - ahead <= RESTART_WINDOW:
            return SeqVerdict("late")
        self.last = seqno
        if ahead > RESTART_WINDOW:
            return SeqVerdict("restart")
        return SeqVerdict("fresh", lost=ahead - 1)
