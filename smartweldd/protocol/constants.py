"""The single source of truth for the smartweld wire protocol (docs/protocol.md is its prose spec).

Everything the two ends must agree on lives here: the magic, the version, the frame header, every message type
code with its direction, channel and payload layout, and every enumerated value (buttons, states, colours,
error codes). ``rapid/SmartWeldProtocol.sys`` is *generated* from this module and a test fails when the two
disagree, so never hand-edit the RAPID copy; change this file and regenerate.

Frames are built only from what RAPID ``PackRawBytes`` / ``UnpackRawBytes`` can do: little-endian (no
``\\Network``), integers as ``\\IntX`` (USINT, UINT, UDINT, SINT, INT, DINT) and reals as ``\\Float4`` (RAPID
``num`` is an IEEE float32, so 9E9 arrives as 8999999488). A frame is at most 1024 bytes (one ``rawbytes``).

Layouts are tables of ``(field_name, rapid_type)``; :func:`struct_format` and :func:`field_offsets` derive
the Python ``struct`` format and the byte offsets from them, so RAPID and Python cannot drift apart. Field
names are stable: the RAPID generator turns them into constant names.
"""

from __future__ import annotations

import binascii
from dataclasses import dataclass
from enum import IntEnum

#: ``UINT`` 0x5753: the bytes ``b"SW"`` on the wire (little-endian), first in every frame.
MAGIC = 0x5753
#: Bumped on any incompatible change of this file. Both peers send it in HELLO and in every header.
#: v2: a CRC-16 trailer on every frame and a CRC-16 upload checksum (v1 had neither, issue 9).
#: v3: the weld process (issue 14): MOVE carries the arc flag and the weld data, EXECUTE the process and its
#: schedule, ARC frames report the arc sequence, ERROR ARC_IGNITION / ARC_LOST say where the weld broke off.
PROTOCOL_VERSION = 3
#: RAPID ``rawbytes`` holds at most 1024 bytes; no frame is longer.
MAX_FRAME_BYTES = 1024
#: Move list capacity of the controller (size of the RAPID arrays in the motion task).
MAX_MOVES = 500
#: RAPID ``9E9`` (unused external axis) after the float32 round trip.
EXTAX_UNUSED = 8999999488.0
#: Sequence numbers are ``UINT`` and wrap at this value (``num`` holds them exactly).
SEQ_MODULO = 65536
#: The socket stream's sample period range (STREAM.period_ms is clamped to it by both controllers): 10 ms =
#: 100 Hz is what public RAPID state servers keep (10 to 100 ms); 250 Hz is EGM's (docs/protocol.md).
STREAM_PERIOD_MIN_MS = 10
STREAM_PERIOD_MAX_MS = 100
#: The TCP speed range a MOVE may ask for (mm/s); outside it the controller refuses the move as BAD_MOVE.
MOVE_SPEED_MIN_MM_S = 0.5
MOVE_SPEED_MAX_MM_S = 250.0

# ----------------------------------------------------------------------------------------- RAPID field types
#: RAPID PackRawBytes type name -> (python struct code, size in bytes). ``FLOAT4`` is ``\\Float4``, the rest
#: are ``\\IntX := <name>``.
RAPID_TYPES: dict[str, tuple[str, int]] = {
    "USINT": ("B", 1),
    "UINT": ("H", 2),
    "UDINT": ("I", 4),
    "SINT": ("b", 1),
    "INT": ("h", 2),
    "DINT": ("i", 4),
    "FLOAT4": ("f", 4),
}

Layout = tuple[tuple[str, str], ...]

#: The fixed header, 8 bytes, in front of every payload. ``length`` is the payload length (not counting the
#: header or the trailer); ``seq`` counts frames per direction per connection from 0 and wraps at 65536.
HEADER_LAYOUT: Layout = (
    ("magic", "UINT"),
    ("version", "USINT"),
    ("type", "USINT"),
    ("length", "UINT"),
    ("seq", "UINT"),
)


#: The trailer, 2 bytes, after every payload: CRC-16/CCITT-FALSE (:func:`crc16`) of the header and the
#: payload. One flipped bit anywhere in a frame (e.g. the type byte turning LEADTHROUGH into HOME) no longer
#: yields another valid frame: every error burst of up to 16 bits is detected.
TRAILER_LAYOUT: Layout = (
    ("crc", "UINT"),
)


class MsgType(IntEnum):
    """Message type codes (header byte 3). 0x01-0x0F both ways, 0x10-0x3F daemon -> controller, 0x40- back."""

    HELLO = 0x01  #: version handshake, first frame each way on each channel
    HEARTBEAT = 0x02  #: liveness, every link.heartbeat_s each way
    # daemon -> controller
    LEADTHROUGH = 0x10  #: lead-through on/off (command channel, motion task)
    UPLOAD_BEGIN = 0x11  #: start of a move list upload: number of moves
    MOVE = 0x12  #: one move of the list being uploaded (one move per frame)
    UPLOAD_END = 0x13  #: end of the upload: count and checksum; answered by ACK
    EXECUTE = 0x14  #: run the uploaded list from a move index
    ABORT = 0x15  #: stop motion at once (stream channel: the background task reads it during motion)
    HOME = 0x16  #: move to the configured home joints with J6 = sign * 180
    LIGHT = 0x17  #: ASI light ring colour (stream channel)
    STREAM = 0x18  #: start/stop the joint stream (stream channel)
    # controller -> daemon
    ACK = 0x40  #: answer to a command: which one (type + seq), status, value
    JOINTS = 0x41  #: one joint sample (CJointT, optional CRobT pose)
    BUTTON = 0x42  #: an ASI button edge
    STATE = 0x43  #: controller state, on change and every second
    PROGRESS = 0x44  #: a move started / finished
    EXEC_DONE = 0x45  #: the move list ended (ok, aborted, error)
    ERROR = 0x46  #: a controller-side error with the move index (motion errors, refused commands)
    HOME_DONE = 0x47  #: homing ended
    ARC = 0x48  #: a step of the weld process (gas, arc on, arc off) or an arc fault, with where on the seam


class Role(IntEnum):
    DAEMON = 1  #: the PC side (TCP client)
    CONTROLLER = 2  #: the robot side (TCP server): RAPID, or smartweldd.sim


class Channel(IntEnum):
    COMMAND = 1  #: served by the motion task (T_ROB1); blocked while the robot moves
    STREAM = 2  #: served by the background task; read and written during motion


class Direction(IntEnum):
    BOTH = 0
    TO_CONTROLLER = 1  #: sent by the daemon
    TO_DAEMON = 2  #: sent by the controller


def _robtarget(prefix: str) -> Layout:
    """robtarget = [[x,y,z],[q1..q4 = w,x,y,z],[cf1,cf4,cf6,cfx],[eax_a..eax_f]]: 60 bytes."""
    return (
        (f"{prefix}_x", "FLOAT4"), (f"{prefix}_y", "FLOAT4"), (f"{prefix}_z", "FLOAT4"),
        (f"{prefix}_q1", "FLOAT4"), (f"{prefix}_q2", "FLOAT4"), (f"{prefix}_q3", "FLOAT4"),
        (f"{prefix}_q4", "FLOAT4"),
        (f"{prefix}_cf1", "INT"), (f"{prefix}_cf4", "INT"),
        (f"{prefix}_cf6", "INT"), (f"{prefix}_cfx", "INT"),
        (f"{prefix}_eax_a", "FLOAT4"), (f"{prefix}_eax_b", "FLOAT4"), (f"{prefix}_eax_c", "FLOAT4"),
        (f"{prefix}_eax_d", "FLOAT4"), (f"{prefix}_eax_e", "FLOAT4"), (f"{prefix}_eax_f", "FLOAT4"),
    )


@dataclass(frozen=True)
class MessageSpec:
    """What one message type is: its code, who sends it, on which channel(s), and its payload layout."""

    type: MsgType
    direction: Direction
    channels: tuple[Channel, ...]
    fields: Layout


_BOTH_CHANNELS = (Channel.COMMAND, Channel.STREAM)

#: Every message, its direction, the channels it may use, and its payload fields in wire order.
MESSAGES: dict[MsgType, MessageSpec] = {
    s.type: s
    for s in (
        MessageSpec(MsgType.HELLO, Direction.BOTH, _BOTH_CHANNELS, (
            ("version", "UINT"),  # PROTOCOL_VERSION of the sender
            ("role", "USINT"),  # Role of the sender
            ("channel", "USINT"),  # Channel this socket is
            ("capacity", "UINT"),  # controller: MAX_MOVES it can store; daemon: 0
            ("heartbeat_ms", "UINT"),  # daemon: how often both sides send HEARTBEAT; controller: echoes it
            ("timeout_ms", "UINT"),  # daemon: silence after which a peer counts as lost; controller: echoes
        )),
        MessageSpec(MsgType.HEARTBEAT, Direction.BOTH, _BOTH_CHANNELS, (
            ("t_ms", "UDINT"),  # sender's clock in ms (wraps); the controller's is the wire clock (t_ms)
        )),
        MessageSpec(MsgType.LEADTHROUGH, Direction.TO_CONTROLLER, (Channel.COMMAND,), (
            ("on", "USINT"),  # 0 off, 1 on
        )),
        MessageSpec(MsgType.UPLOAD_BEGIN, Direction.TO_CONTROLLER, (Channel.COMMAND,), (
            ("n_moves", "UINT"),  # 1..MAX_MOVES
        )),
        MessageSpec(MsgType.MOVE, Direction.TO_CONTROLLER, (Channel.COMMAND,), (
            ("index", "UINT"),  # 0-based, consecutive from 0
            ("code", "USINT"),  # MoveCode: 1 MoveL, 2 MoveC, 3 MoveJ (thesis 3.2)
            ("role", "USINT"),  # MoveRole
            ("zone_mm", "USINT"),  # 0 = fine, else zN
            ("workpiece", "UINT"),  # 1-based workpiece of the pattern
            ("speed_mm_s", "FLOAT4"),  # TCP speed v_tcp; RAPID builds speeddata [v, 500, 5000, 1000]
            *_robtarget("t"),  # the target (ToPoint)
            *_robtarget("c"),  # the circle point of a MoveC; all zero (and ignored) for MoveL/MoveJ
            ("arc", "USINT"),  # 1: the arc burns while the torch moves to this target (EXECUTE process ARC)
            ("job", "INT"),  # synergic job number for the group output, -1: none (wire feed and voltage)
            ("wire_feed_m_min", "FLOAT4"),  # wire feed for the analogue output (m/min), with job -1
            ("voltage_v", "FLOAT4"),  # arc voltage for the analogue output (V), with job -1
        )),
        MessageSpec(MsgType.UPLOAD_END, Direction.TO_CONTROLLER, (Channel.COMMAND,), (
            ("n_moves", "UINT"),  # must equal UPLOAD_BEGIN.n_moves and the MOVE frames received
            ("checksum", "UINT"),  # CRC-16 over all MOVE payloads of the list, in order (upload_checksum)
        )),
        MessageSpec(MsgType.EXECUTE, Direction.TO_CONTROLLER, (Channel.COMMAND,), (
            ("from_index", "UINT"),  # first move to run (0 = the whole list)
            ("process", "USINT"),  # WeldProcess: NONE (no weld output), ARC, DRY_RUN (the arc off)
            ("preflow_ms", "UINT"),  # gas on this long before the torch trigger
            ("arc_timeout_ms", "UINT"),  # the arc-established input must come this soon after the trigger
            ("crater_fill_ms", "UINT"),  # at rest with the arc on at the end of a weld
            ("burnback_ms", "UINT"),  # after the trigger drops, before the post-flow
            ("postflow_ms", "UINT"),  # gas on after the burnback
        )),
        MessageSpec(MsgType.ABORT, Direction.TO_CONTROLLER, _BOTH_CHANNELS, (
            ("reason", "USINT"),  # AbortReason
        )),
        MessageSpec(MsgType.HOME, Direction.TO_CONTROLLER, (Channel.COMMAND,), (
            ("j6_sign", "SINT"),  # -1: J6 = -180 (cw demonstrations), +1: J6 = +180 (ccw), thesis 3.1
        )),
        MessageSpec(MsgType.LIGHT, Direction.TO_CONTROLLER, (Channel.STREAM,), (
            ("colour", "USINT"),  # Colour
            ("blink", "USINT"),  # 0 steady, 1 blinking
        )),
        MessageSpec(MsgType.STREAM, Direction.TO_CONTROLLER, (Channel.STREAM,), (
            ("on", "USINT"),  # 0 stop, 1 start
            ("period_ms", "USINT"),  # requested sample period, clamped to STREAM_PERIOD_MIN_MS..MAX_MS
        )),
        MessageSpec(MsgType.ACK, Direction.TO_DAEMON, _BOTH_CHANNELS, (
            ("acked_type", "USINT"),  # MsgType of the command answered
            ("status", "USINT"),  # AckStatus
            ("acked_seq", "UINT"),  # header seq of the command answered
            ("value", "DINT"),  # UPLOAD_END: moves stored; MOVE refused: its index; else 0
        )),
        MessageSpec(MsgType.JOINTS, Direction.TO_DAEMON, (Channel.STREAM,), (
            ("sample", "UDINT"),  # sample counter from 0 since STREAM on; a gap = a lost sample
            ("t_ms", "UDINT"),  # controller clock (ClkRead \HighRes) in ms
            ("flags", "USINT"),  # bit 0 (JOINTS_HAS_POSE): the pose fields hold CRobT
            ("j1", "FLOAT4"), ("j2", "FLOAT4"), ("j3", "FLOAT4"),  # CJointT, deg
            ("j4", "FLOAT4"), ("j5", "FLOAT4"), ("j6", "FLOAT4"),
            ("x", "FLOAT4"), ("y", "FLOAT4"), ("z", "FLOAT4"),  # CRobT(\Tool:=torch) pos, mm
            ("q1", "FLOAT4"), ("q2", "FLOAT4"), ("q3", "FLOAT4"), ("q4", "FLOAT4"),  # orient, w,x,y,z
        )),
        MessageSpec(MsgType.BUTTON, Direction.TO_DAEMON, (Channel.STREAM,), (
            ("button", "USINT"),  # Button
            ("pressed", "USINT"),  # 1 pressed (rising edge), 0 released
            ("edge_no", "UINT"),  # counts every edge sent (all buttons), wraps; repeats = duplicates
            ("t_ms", "UDINT"),  # controller clock at the edge
        )),
        MessageSpec(MsgType.STATE, Direction.TO_DAEMON, (Channel.STREAM,), (
            ("motors_on", "USINT"),  # 0/1
            ("lead_through", "USINT"),  # 0/1, IsLeadThrough()
            ("op_mode", "USINT"),  # OpMode (RAPID OpMode())
            ("program_running", "USINT"),  # 0/1: the motion task is running our program
            ("executing", "USINT"),  # 0/1: a move list or homing is in progress
            ("moves_loaded", "UINT"),  # moves stored by the last complete upload, 0 if none
            ("t_ms", "UDINT"),
        )),
        MessageSpec(MsgType.PROGRESS, Direction.TO_DAEMON, (Channel.COMMAND,), (
            ("move_index", "UINT"),
            ("phase", "USINT"),  # ProgressPhase
            ("t_ms", "UDINT"),
        )),
        MessageSpec(MsgType.EXEC_DONE, Direction.TO_DAEMON, (Channel.COMMAND,), (
            ("status", "USINT"),  # ExecStatus
            ("n_done", "UINT"),  # moves completed
        )),
        MessageSpec(MsgType.ERROR, Direction.TO_DAEMON, _BOTH_CHANNELS, (
            ("code", "UINT"),  # ErrorCode
            ("errno", "DINT"),  # RAPID ERRNO (or event log number) seen by the handler, 0 if none
            ("move_index", "INT"),  # move being executed, -1 if none
            ("joint", "SINT"),  # 1..6 for joint limit errors, 0 if none
            ("value", "FLOAT4"),  # joint angle (deg) that would leave its range, else 0
        )),
        MessageSpec(MsgType.HOME_DONE, Direction.TO_DAEMON, (Channel.COMMAND,), (
            ("status", "USINT"),  # ExecStatus
            ("j6_deg", "FLOAT4"),  # J6 reached
        )),
        MessageSpec(MsgType.ARC, Direction.TO_DAEMON, (Channel.COMMAND,), (
            ("event", "USINT"),  # ArcEvent
            ("move_index", "INT"),  # the arc move it happened on (the first of the weld for GAS_ON, ARC_ON)
            ("workpiece", "UINT"),  # that move's workpiece
            ("along_mm", "FLOAT4"),  # straight distance from the move's start point to the TCP (CRobT)
            ("x", "FLOAT4"), ("y", "FLOAT4"), ("z", "FLOAT4"),  # CRobT(\Tool:=torch) pos when it happened, mm
            ("t_ms", "UDINT"),  # wire clock
        )),
    )
}

JOINTS_HAS_POSE = 0x01


class MoveCode(IntEnum):
    MOVEL = 1
    MOVEC = 2
    MOVEJ = 3


class MoveRole(IntEnum):
    APPROACH = 0
    WELD = 1
    DEPART = 2


class AbortReason(IntEnum):
    OPERATOR = 1  #: HMI / operator abort
    DAEMON = 2  #: the daemon lost something it needs (e.g. shutting down)
    LINK_LOST = 3  #: never on the wire: the controller's own reason when the daemon's link drops in motion


class Button(IntEnum):
    UP = 1  #: ASI "up" button: lead-through on/off (thesis 3.1)
    DOWN = 2  #: ASI "down" button: start/stop recording


class OpMode(IntEnum):
    """RAPID OpMode() values."""

    UNDEF = 0  #: OP_UNDEF
    AUTO = 1  #: OP_AUTO
    MAN_PROG = 2  #: OP_MAN_PROG (manual reduced speed)
    MAN_TEST = 3  #: OP_MAN_TEST (manual full speed)


class Colour(IntEnum):
    """ASI light ring colours."""

    OFF = 0
    GREEN = 1
    YELLOW = 2
    RED = 3
    BLUE = 4
    WHITE = 5


#: Each Colour as the ASI light ring's red, green and blue channels (0 off, 1 full), RAPID SwColourRgb.
COLOUR_RGB: dict[Colour, tuple[int, int, int]] = {
    Colour.OFF: (0, 0, 0),
    Colour.GREEN: (0, 1, 0),
    Colour.YELLOW: (1, 1, 0),
    Colour.RED: (1, 0, 0),
    Colour.BLUE: (0, 0, 1),
    Colour.WHITE: (1, 1, 1),
}


class AckStatus(IntEnum):
    OK = 0
    REFUSED = 1  #: not possible now (busy, motors off, no list loaded): an ERROR frame says why
    BAD_UPLOAD = 2  #: count or checksum mismatch, or a move out of order: the upload is discarded
    TOO_MANY = 3  #: more moves than the controller's capacity
    BAD_MOVE = 4  #: a MOVE the controller refuses (bad code, unit quaternion, speed): value = its index


class ProgressPhase(IntEnum):
    STARTED = 1
    DONE = 2


class ExecStatus(IntEnum):
    OK = 0
    ABORTED = 1
    ERROR = 2  #: an ERROR frame with the move index came first


class WeldProcess(IntEnum):
    """EXECUTE.process: what the controller does with the MOVE arc flags."""

    NONE = 0  #: no weld process: the thesis's torch mock-up (arc flags ignored)
    ARC = 1  #: strike the arc on every run of arc moves (pre-flow, trigger, wait for the arc, crater, burnback)
    DRY_RUN = 2  #: the same motion with every weld output left off (a first test on a new part)


class ArcEvent(IntEnum):
    """ARC.event: the steps of one weld, then the two faults (each followed by ERROR and EXEC_DONE(ERROR))."""

    GAS_ON = 1  #: weld data set, gas on: the pre-flow starts (at rest on the first weld point)
    ARC_ON = 2  #: trigger on and the arc-established input came: the torch starts moving
    ARC_OFF = 3  #: crater fill done at rest, trigger off: the burnback starts
    GAS_OFF = 4  #: burnback and post-flow done, gas off
    NO_IGNITION = 5  #: the arc-established input did not come within arc_timeout_ms: trigger and gas off
    ARC_LOST = 6  #: the arc-established input dropped during a weld move: the robot stopped there


class ErrorCode(IntEnum):
    """Controller-side error codes in ERROR frames (RAPID maps its ERRNO to one of these)."""

    JOINT_LIMIT = 1  #: a joint would leave its range (ERR_ROBLIMIT / 50027 Joint Out of Range)
    OUT_OF_REACH = 2  #: the target is outside the work area (50050 Position outside reach)
    SINGULARITY = 3  #: close to a singular point
    MOTORS_OFF = 4  #: a motion command while the motors are off
    BUSY = 5  #: a command that does not belong on this channel (RAPID: a stream message on the command one)
    NO_PROGRAM = 6  #: EXECUTE without a complete upload
    BAD_MOVE = 7  #: the controller refuses a move (bad data)
    UPLOAD = 8  #: the upload was inconsistent (count, checksum, order)
    COLLISION = 9  #: motion supervision / collision detection tripped
    LEADTHROUGH = 10  #: the lead-through switch failed
    LEADTHROUGH_ON = 11  #: EXECUTE or HOME while the arm is in lead-through (it must be switched off first)
    ARC_IGNITION = 12  #: no arc-established input within arc_timeout_ms of the trigger; value = mm along
    ARC_LOST = 13  #: the arc-established input dropped during a weld move; value = mm along the move
    INTERNAL = 99  #: anything else; errno holds the RAPID ERRNO


# ------------------------------------------------------------------------------------------- derived tables
def struct_format(layout: Layout) -> str:
    """The little-endian python struct format for a layout: ``'<' + one code per field``."""
    return "<" + "".join(RAPID_TYPES[t][0] for _, t in layout)


def layout_size(layout: Layout) -> int:
    return sum(RAPID_TYPES[t][1] for _, t in layout)


def field_offsets(layout: Layout) -> dict[str, int]:
    """Byte offset (0-based) of each field inside its layout. RAPID UnpackRawBytes indices are offset + 1."""
    out: dict[str, int] = {}
    pos = 0
    for name, t in layout:
        out[name] = pos
        pos += RAPID_TYPES[t][1]
    return out


HEADER_FORMAT = struct_format(HEADER_LAYOUT)
HEADER_SIZE = layout_size(HEADER_LAYOUT)  # 8
#: payload struct format per message type, e.g. ``PAYLOAD_FORMAT[MsgType.ACK] == "<BBHi"``
PAYLOAD_FORMAT: dict[MsgType, str] = {t: struct_format(s.fields) for t, s in MESSAGES.items()}
#: payload size in bytes per message type (every payload has a fixed size)
PAYLOAD_SIZE: dict[MsgType, int] = {t: layout_size(s.fields) for t, s in MESSAGES.items()}
TRAILER_FORMAT = struct_format(TRAILER_LAYOUT)
TRAILER_SIZE = layout_size(TRAILER_LAYOUT)  # 2
MAX_PAYLOAD_BYTES = MAX_FRAME_BYTES - HEADER_SIZE - TRAILER_SIZE

assert all(HEADER_SIZE + n + TRAILER_SIZE <= MAX_FRAME_BYTES for n in PAYLOAD_SIZE.values())


# ------------------------------------------------------------------------------------------------- CRC-16
#: CRC-16/CCITT-FALSE: polynomial 0x1021, initial value 0xFFFF, not reflected, no final XOR; check value
#: crc16(b"123456789") == 0x29B1. Chosen over CRC-32 because RAPID computes it table-driven with nothing but
#: ``BitXOr`` on two ``byte`` values (the table is split into a high and a low byte, CRC_TABLE_HI/LO, and
#: generated into SmartWeldProtocol.sys), where a CRC-32 needs four byte lanes or the dnum bit functions.
CRC_POLY = 0x1021
CRC_INIT = 0xFFFF


def _crc_table() -> tuple[int, ...]:
    out = []
    for i in range(256):
        c = i << 8
        for _ in range(8):
            c = ((c << 1) ^ CRC_POLY) if c & 0x8000 else (c << 1)
        out.append(c & 0xFFFF)
    return tuple(out)


#: the 256-entry table of the byte-wise CRC-16 (entry = the CRC register after shifting one byte i through)
CRC_TABLE: tuple[int, ...] = _crc_table()
CRC_TABLE_HI: tuple[int, ...] = tuple(t >> 8 for t in CRC_TABLE)
CRC_TABLE_LO: tuple[int, ...] = tuple(t & 0xFF for t in CRC_TABLE)


def crc16(data: bytes, crc: int = CRC_INIT) -> int:
    """CRC-16/CCITT-FALSE of ``data``, continuing from ``crc`` (pass a previous result to chain buffers).

    The same byte-wise table step as the RAPID ``SwCrc`` (high byte XOR data byte indexes the table, the
    low byte moves up), so the two cannot differ in anything but a typo that tests/test_rapid.py catches.
    """
    # binascii.crc_hqx is this CRC in C (poly 0x1021, not reflected, initial value given); the table above
    # is what RAPID uses, and tests check the table step against it
    return binascii.crc_hqx(data, crc)


def upload_checksum(move_payloads: list[bytes]) -> int:
    """UPLOAD_END checksum: the CRC-16 of every MOVE payload of the list, chained in index order.

    Each MOVE frame already carries its own CRC; this one covers the list as a whole, so a frame lost,
    repeated or swapped in a buggy sender or receiver (which the per-frame CRC cannot see) fails the upload.
    (v1 used a byte sum mod 65536, which let 51 of 300 000 mutated uploads through, issue 9.)
    """
    crc = CRC_INIT
    for p in move_payloads:
        crc = crc16(p, crc)
    return crc
