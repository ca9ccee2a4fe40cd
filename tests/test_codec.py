"""The sans-IO codec: exact bytes for every message both ways, and the connection/upload state machines.

The expected bytes are written out here with literal struct formats (not taken from constants.py), so a change
of any layout in constants.py fails this file as well as the RAPID consistency test.
"""

from __future__ import annotations

import binascii
import random
import struct

import pytest

from smartweldd.errors import LocalProtocolError, ProtocolError, VersionMismatchError
from smartweldd.movelist import Move, MoveList, RobTarget
from smartweldd.protocol.codec import (
    UPLOAD_TRANSITIONS,
    Connection,
    ConnState,
    UploadState,
    upload_messages,
)
from smartweldd.protocol.constants import (
    HEADER_SIZE,
    MAX_FRAME_BYTES,
    MESSAGES,
    PAYLOAD_SIZE,
    TRAILER_SIZE,
    AbortReason,
    AckStatus,
    ArcEvent,
    Button,
    Channel,
    Colour,
    Direction,
    ErrorCode,
    ExecStatus,
    MoveCode,
    MoveRole,
    MsgType,
    OpMode,
    ProgressPhase,
    Role,
    WeldProcess,
    upload_checksum,
)
from smartweldd.protocol.messages import (
    MESSAGE_CLASSES,
    Abort,
    Ack,
    ArcReport,
    ButtonEdge,
    ConnectionClosed,
    ControllerError,
    ControllerState,
    ExecDone,
    Execute,
    Heartbeat,
    Hello,
    Home,
    HomeDone,
    Joints,
    LeadThrough,
    Light,
    Message,
    Progress,
    StreamControl,
    UploadBegin,
    UploadEnd,
    UploadMove,
)

E9 = 8999999488.0  # RAPID 9E9 after float32
T1 = RobTarget((500.0, -12.5, 100.25), (0.0, 1.0, 0.0, 0.0), (-1, 0, -2, 1))
T2 = RobTarget((510.0, 0.0, 100.0), (0.5, 0.5, -0.5, 0.5), (0, 0, 1, 0))


def _hdr(t: int, n: int, seq: int, version: int = 3) -> bytes:
    return struct.pack("<HBBHH", 0x5753, version, t, n, seq)


def _frame(t: int, payload: bytes, seq: int, version: int = 3) -> bytes:
    """A whole v3 frame written out by hand: header, payload, CRC-16/CCITT-FALSE trailer (little-endian)."""
    body = _hdr(t, len(payload), seq, version) + payload
    return body + struct.pack("<H", binascii.crc_hqx(body, 0xFFFF))


def _rt(t: RobTarget) -> tuple[float | int, ...]:
    return (*t.pos_mm, *t.quat_wxyz, *t.conf, *(E9,) * 6)


_ZERO_RT = (0.0,) * 7 + (0,) * 4 + (0.0,) * 6
_RT = "fffffffhhhhffffff"

# (message, type code, literal payload format, payload values) for every message type
TABLE: list[tuple[Message, int, str, tuple[float | int, ...]]] = [
    (Hello(Role.DAEMON, Channel.COMMAND, 0, 500, 2000), 0x01, "<HBBHHH", (3, 1, 1, 0, 500, 2000)),
    (Heartbeat(123456), 0x02, "<I", (123456,)),
    (LeadThrough(True), 0x10, "<B", (1,)),
    (UploadBegin(2), 0x11, "<H", (2,)),
    (UploadMove(0, MoveCode.MOVEL, 8.5, T1, None, MoveRole.WELD, 3, 0, True, 14), 0x12,
     "<HBBBHf" + _RT + _RT + "Bhff", (0, 1, 1, 0, 3, 8.5, *_rt(T1), *_ZERO_RT, 1, 14, 0.0, 0.0)),
    (UploadMove(1, MoveCode.MOVEC, 12.0, T2, T1, MoveRole.APPROACH, 1, 5, False, -1, 8.0, 21.5), 0x12,
     "<HBBBHf" + _RT + _RT + "Bhff", (1, 2, 0, 5, 1, 12.0, *_rt(T2), *_rt(T1), 0, -1, 8.0, 21.5)),
    (UploadEnd(2, 4321), 0x13, "<HH", (2, 4321)),
    (Execute(0), 0x14, "<HBHHHHH", (0, 0, 0, 0, 0, 0, 0)),
    (Execute(4, WeldProcess.ARC, 300, 2000, 400, 100, 500), 0x14, "<HBHHHHH", (4, 1, 300, 2000, 400, 100, 500)),
    (Abort(AbortReason.OPERATOR), 0x15, "<B", (1,)),
    (Home(-1), 0x16, "<b", (-1,)),
    (Light(Colour.YELLOW, True), 0x17, "<BB", (2, 1)),
    (StreamControl(True, 4), 0x18, "<BB", (1, 4)),
    (Hello(Role.CONTROLLER, Channel.STREAM, 500, 500, 2000), 0x01, "<HBBHHH", (3, 2, 2, 500, 500, 2000)),
    (Ack(MsgType.UPLOAD_END, AckStatus.OK, 7, 2), 0x40, "<BBHi", (0x13, 0, 7, 2)),
    (Joints(41, 99000, (1.0, -2.5, 30.0, 0.0, 60.0, -180.0)), 0x41, "<IIB" + "f" * 13,
     (41, 99000, 0, 1.0, -2.5, 30.0, 0.0, 60.0, -180.0, *(0.0,) * 7)),
    (Joints(42, 99004, (1.0, -2.5, 30.0, 0.0, 60.0, -180.0), (500.0, 1.5, 99.75), (0.0, 1.0, 0.0, 0.0)),
     0x41, "<IIB" + "f" * 13, (42, 99004, 1, 1.0, -2.5, 30.0, 0.0, 60.0, -180.0, 500.0, 1.5, 99.75,
                               0.0, 1.0, 0.0, 0.0)),
    (ButtonEdge(Button.DOWN, False, 9, 5000), 0x42, "<BBHI", (2, 0, 9, 5000)),
    (ControllerState(True, True, OpMode.AUTO, True, False, 17, 12), 0x43, "<BBBBBHI",
     (1, 1, 1, 1, 0, 17, 12)),
    (Progress(3, ProgressPhase.DONE, 777), 0x44, "<HBI", (3, 2, 777)),
    (ExecDone(ExecStatus.ABORTED, 4), 0x45, "<BH", (1, 4)),
    (ControllerError(ErrorCode.JOINT_LIMIT, 5, 6, 271.5, 50027), 0x46, "<Hihbf",
     (1, 50027, 5, 6, 271.5)),
    (HomeDone(ExecStatus.OK, 180.0), 0x47, "<Bf", (0, 180.0)),
    (ArcReport(ArcEvent.ARC_LOST, 7, 2, 12.5, (520.0, -3.25, 110.5), 4242), 0x48, "<BhHffffI",
     (6, 7, 2, 12.5, 520.0, -3.25, 110.5, 4242)),
]


#: UPLOAD_END must carry the checksum of the moves before it: test_upload_bytes_and_checksum covers its bytes
FRAMES = [row for row in TABLE if row[1] != 0x13]


def _direction_role(msg: Message) -> Role:
    d = MESSAGES[msg.TYPE].direction
    if d == Direction.BOTH:
        return msg.role if isinstance(msg, Hello) else Role.DAEMON
    return Role.DAEMON if d == Direction.TO_CONTROLLER else Role.CONTROLLER


def test_table_covers_every_message_type() -> None:
    assert {m.TYPE for m, *_ in TABLE} == set(MsgType) == set(MESSAGE_CLASSES)


@pytest.mark.parametrize(("msg", "code", "fmt", "values"), FRAMES, ids=lambda x: type(x).__name__)
def test_message_to_exact_bytes(msg: Message, code: int, fmt: str, values: tuple[float | int, ...]) -> None:
    sender = Connection(_direction_role(msg))
    if not isinstance(msg, Hello):
        sender.send(Hello(sender.our_role, Channel.COMMAND))
    payload = struct.pack(fmt, *values)
    seq = 0 if isinstance(msg, Hello) else 1
    if isinstance(msg, UploadMove):
        sender.send(UploadBegin(msg.index + 1))
        for i in range(msg.index):
            sender.send(UploadMove(i, msg.code, msg.speed_mm_s, msg.target, msg.via))
        seq += 1 + msg.index
    assert sender.send(msg) == _frame(code, payload, seq)
    assert len(payload) == PAYLOAD_SIZE[msg.TYPE]


@pytest.mark.parametrize(("msg", "code", "fmt", "values"), FRAMES, ids=lambda x: type(x).__name__)
def test_exact_bytes_to_message(msg: Message, code: int, fmt: str, values: tuple[float | int, ...]) -> None:
    sender_role = _direction_role(msg)
    receiver = Connection(Role.CONTROLLER if sender_role == Role.DAEMON else Role.DAEMON)
    frames = b""
    seq = 0
    if not isinstance(msg, Hello):
        frames += _frame(0x01, struct.pack("<HBBHHH", 3, int(sender_role), 1, 0, 0, 0), 0)
        seq = 1
    if isinstance(msg, UploadMove):
        frames += _frame(0x11, struct.pack("<H", msg.index + 1), seq)
        for i in range(msg.index):  # earlier moves of the upload, so the index is in order
            frames += _frame(0x12, struct.pack(fmt, i, *values[1:]), seq + 1 + i)
        seq += 1 + msg.index
    payload = struct.pack(fmt, *values)
    receiver.receive_data(frames + _frame(code, payload, seq))
    events = []
    while (ev := receiver.next_event()) is not None:
        events.append(ev)
    assert events[-1] == msg
    assert receiver.last_received_seq == seq


def _movelist() -> MoveList:
    return MoveList(8.5, "cw", (0.0, 0.0, 30.0, 0.0, 60.0, -180.0), (
        Move("MoveJ", "approach", 1, T1),
        Move("MoveL", "weld", 1, T2),
        Move("MoveC", "weld", 1, T1, T2),
    ))


def test_upload_bytes_and_checksum() -> None:
    msgs = upload_messages(_movelist())
    assert [type(m) for m in msgs] == [UploadBegin, UploadMove, UploadMove, UploadMove, UploadEnd]
    d = Connection(Role.DAEMON, Channel.COMMAND)
    c = Connection(Role.CONTROLLER, Channel.COMMAND)
    stream = d.send(Hello(Role.DAEMON, Channel.COMMAND)) + b"".join(d.send(m) for m in msgs)
    f = HEADER_SIZE + TRAILER_SIZE
    first = f + 10 + f + 2  # after HELLO and UPLOAD_BEGIN
    n = PAYLOAD_SIZE[MsgType.MOVE]
    offsets = [first + k * (f + n) for k in range(3)]
    move_payloads = [stream[o + HEADER_SIZE:o + HEADER_SIZE + n] for o in offsets]
    assert all(p[2] == code for p, code in zip(move_payloads, (3, 1, 2), strict=True))
    expected = binascii.crc_hqx(b"".join(move_payloads), 0xFFFF)  # one CRC over the whole list, in order
    end = msgs[-1]
    assert isinstance(end, UploadEnd) and end.n_moves == 3 and end.checksum == expected
    assert stream[-6:-2] == struct.pack("<HH", 3, expected)
    c.receive_data(stream)
    got = []
    while (ev := c.next_event()) is not None:
        got.append(ev)
    assert got[1:] == msgs
    moved = got[2:5]
    assert all(isinstance(m, UploadMove) for m in moved)
    assert moved[0].code == MoveCode.MOVEJ and moved[0].role == MoveRole.APPROACH  # type: ignore[union-attr]
    assert moved[2].via == T2  # type: ignore[union-attr]


def test_float32_rounding_on_the_wire() -> None:
    d = Connection(Role.CONTROLLER)
    c = Connection(Role.DAEMON)
    c.receive_data(d.send(Hello(Role.CONTROLLER, Channel.STREAM)) + d.send(Joints(0, 0, (0.1,) * 6)))
    c.next_event()
    j = c.next_event()
    assert isinstance(j, Joints)
    assert j.joints_deg[0] == struct.unpack("<f", struct.pack("<f", 0.1))[0] != 0.1


def test_merged_and_split_frames() -> None:
    d = Connection(Role.DAEMON)
    data = d.send(Hello(Role.DAEMON, Channel.STREAM)) + b"".join(d.send(Heartbeat(i)) for i in range(50))
    for chunk in (1, 3, 7, 64, len(data)):
        c = Connection(Role.CONTROLLER)
        out: list[object] = []
        for k in range(0, len(data), chunk):
            c.receive_data(data[k:k + chunk])
            while (ev := c.next_event()) is not None:
                out.append(ev)
        assert out[1:] == [Heartbeat(i) for i in range(50)]
        assert c.pending_bytes == 0


def _open_pair(channel: Channel | None = None) -> tuple[Connection, Connection]:
    d, c = Connection(Role.DAEMON, channel), Connection(Role.CONTROLLER, channel)
    c.receive_data(d.send(Hello(Role.DAEMON, channel or Channel.COMMAND)))
    assert isinstance(c.next_event(), Hello)
    d.receive_data(c.send(Hello(Role.CONTROLLER, channel or Channel.COMMAND)))
    assert isinstance(d.next_event(), Hello)
    return d, c


def test_clean_close_and_close_mid_frame() -> None:
    _d, c = _open_pair()
    c.receive_data(b"")
    assert isinstance(c.next_event(), ConnectionClosed)
    assert c.next_event() is None
    d2, c2 = _open_pair()
    c2.receive_data(d2.send(Heartbeat(1))[:5])
    c2.receive_data(b"")
    with pytest.raises(ProtocolError, match="middle of a frame"):
        c2.next_event()


@pytest.mark.parametrize(("mutate", "match"), [
    (lambda b: b"XX" + b[2:], "bad magic"),
    (lambda b: b[:3] + bytes([0x7F]) + b[4:], "unknown message type"),
    (lambda b: b[:4] + struct.pack("<H", 5) + b[6:], "payload length"),
    (lambda b: _frame(b[3], b[8:-2], 9), "seq 9, expected 1"),
    (lambda b: b[:6] + struct.pack("<H", 9) + b[8:], "CRC"),
    (lambda b: b[:-1] + bytes([b[-1] ^ 0x01]), "CRC"),
])
def test_bad_header_is_a_protocol_error_and_sticks(mutate, match) -> None:
    d, c = _open_pair()
    c.receive_data(mutate(d.send(Heartbeat(1))))
    with pytest.raises(ProtocolError, match=match):
        c.next_event()
    assert c.their_state == ConnState.ERROR
    with pytest.raises(ProtocolError, match=match):  # stays broken: no resync after a bad frame
        c.receive_data(d.send(Heartbeat(2)))


def test_version_mismatch_is_clear() -> None:
    c = Connection(Role.CONTROLLER)
    c.receive_data(struct.pack("<HBBHH", 0x5753, 1, 1, 10, 0) + struct.pack("<HBBHHH", 1, 1, 1, 0, 0, 0))
    with pytest.raises(VersionMismatchError, match="v1, this side speaks v3"):
        c.next_event()


@pytest.mark.parametrize(("frames", "match"), [
    ([Heartbeat(1)], "expected HELLO first"),
    ([Hello(Role.DAEMON, Channel.STREAM)], "ports swapped"),
    ([Hello(Role.CONTROLLER, Channel.COMMAND)], "HELLO from a controller"),
    ([Hello(Role.DAEMON, Channel.COMMAND), Hello(Role.DAEMON, Channel.COMMAND)], "second HELLO"),
    ([Hello(Role.DAEMON, Channel.COMMAND), Light(Colour.RED)], "does not belong on the command channel"),
])
def test_handshake_and_channel_rules(frames: list[Message], match: str) -> None:
    c = Connection(Role.CONTROLLER, Channel.COMMAND)
    raw = b""
    for seq, m in enumerate(frames):
        p = struct.pack("<" + "".join({"UINT": "H", "USINT": "B", "UDINT": "I", "SINT": "b", "INT": "h",
                                       "DINT": "i", "FLOAT4": "f"}[t] for _, t in MESSAGES[m.TYPE].fields),
                        *m.to_fields())
        raw += _frame(int(m.TYPE), p, seq)
    c.receive_data(raw)
    with pytest.raises(ProtocolError, match=match):
        while c.next_event() is not None:
            pass


def test_wrong_direction_is_rejected_both_ways() -> None:
    d, c = _open_pair()
    with pytest.raises(LocalProtocolError, match="may not send JOINTS"):
        d.send(Joints(0, 0, (0.0,) * 6))
    # the controller receiving a controller-only message (a buggy peer)
    raw = _frame(0x45, struct.pack("<BH", 0, 0), 1)
    c.receive_data(raw)
    with pytest.raises(ProtocolError, match="may not be sent by the daemon"):
        c.next_event()


def test_bad_enum_and_nan_payloads() -> None:
    for payload, code, match in [
        (struct.pack("<BBHI", 9, 1, 0, 0), 0x42, "not a valid Button"),
        (struct.pack("<BBHI", 1, 2, 0, 0), 0x42, "not 0 or 1"),
        (struct.pack("<IIB", 0, 0, 0) + struct.pack("<f", float("nan")) + b"\0" * 48, 0x41, "not finite"),
    ]:
        d = Connection(Role.DAEMON)
        d.receive_data(_frame(1, struct.pack("<HBBHHH", 3, 2, 2, 0, 0, 0), 0) + _frame(code, payload, 1))
        assert isinstance(d.next_event(), Hello)
        with pytest.raises(ProtocolError, match=match):
            d.next_event()


def test_local_misuse_leaves_the_state_unchanged() -> None:
    d = Connection(Role.DAEMON, Channel.COMMAND)
    with pytest.raises(LocalProtocolError, match="send HELLO before"):
        d.send(Execute())
    assert d.our_state == ConnState.AWAIT_HELLO and d.next_send_seq == 0
    d.send(Hello(Role.DAEMON, Channel.COMMAND))
    with pytest.raises(LocalProtocolError, match="not allowed while the upload state is idle"):
        d.send(UploadMove(0, MoveCode.MOVEL, 5.0, T1))
    assert d.next_send_seq == 1
    d.send(UploadBegin(2))
    with pytest.raises(LocalProtocolError, match="out of order"):
        d.send(UploadMove(1, MoveCode.MOVEL, 5.0, T1))
    with pytest.raises(LocalProtocolError, match="EXECUTE is not allowed while the upload state is upl"):
        d.send(Execute())
    with pytest.raises(LocalProtocolError, match="needs a via point"):
        d.send(UploadMove(0, MoveCode.MOVEC, 5.0, T1))
    with pytest.raises(LocalProtocolError, match="j6_sign"):
        d.send(Home(0))
    assert d.next_send_seq == 2
    d.send(UploadMove(0, MoveCode.MOVEL, 5.0, T1))  # still accepted: nothing above changed the state
    assert d.next_send_seq == 3


def test_upload_transition_table_every_pair() -> None:
    """Every (upload state, daemon command) pair: listed ones pass, the rest raise and change nothing."""
    samples: dict[MsgType, Message] = {m.TYPE: m for m, *_ in TABLE}
    samples[MsgType.UPLOAD_BEGIN] = UploadBegin(1)
    samples[MsgType.MOVE] = UploadMove(0, MoveCode.MOVEL, 5.0, T1)
    commands = [t for t, s in MESSAGES.items() if s.direction == Direction.TO_CONTROLLER]
    for state in UploadState:
        for t in commands:
            d = Connection(Role.DAEMON)
            d.send(Hello(Role.DAEMON, Channel.COMMAND))
            if state == UploadState.UPLOADING:
                d.send(UploadBegin(1))
            msg = samples[t]
            if t == MsgType.UPLOAD_END:
                payload = struct.pack("<HBBBHf" + _RT + _RT + "Bhff", 0, 1, 1, 0, 1, 5.0, *_rt(T1), *_ZERO_RT,
                                      0, -1, 0.0, 0.0)
                if state == UploadState.UPLOADING:
                    d.send(samples[MsgType.MOVE])
                msg = UploadEnd(1, upload_checksum([payload]))
            seq = d.next_send_seq
            if (state, t) in UPLOAD_TRANSITIONS or t == MsgType.ABORT:
                d.send(msg)
                assert d.next_send_seq == seq + 1
            else:
                with pytest.raises(LocalProtocolError):
                    d.send(msg)
                assert d.next_send_seq == seq


def test_controller_codec_passes_a_bad_upload_to_the_controller() -> None:
    """A bad count or checksum is the daemon's data, not a broken link: RAPID answers it with ERROR + ACK
    BAD_UPLOAD and keeps serving, so the controller's codec delivers the frames (the sim refuses them,
    tests/test_controller_behaviour.py). The daemon's own codec still refuses to send such an upload."""
    for end in (UploadEnd(2, 0), UploadEnd(1, 1)):
        d, c = _open_pair(Channel.COMMAND)
        raw = d.send(UploadBegin(1)) + d.send(UploadMove(0, MoveCode.MOVEL, 5.0, T1))
        c.receive_data(raw + _frame(0x13, struct.pack("<HH", end.n_moves, end.checksum), d.next_send_seq))
        got = []
        while (ev := c.next_event()) is not None:
            got.append(ev)
        assert got[-1] == end and c.last_received_payload == struct.pack("<HH", end.n_moves, end.checksum)
        with pytest.raises(LocalProtocolError):
            d.send(end)


def test_every_payload_fits_a_rapid_rawbytes() -> None:
    assert max(PAYLOAD_SIZE.values()) + HEADER_SIZE + TRAILER_SIZE <= MAX_FRAME_BYTES
    assert HEADER_SIZE == 8


def test_protocol_doc_lists_every_message_with_its_layout() -> None:
    """docs/protocol.md is the spec: every message, its size and every field, as constants.py has them."""
    from pathlib import Path

    from smartweldd.protocol.constants import field_offsets

    doc = (Path(__file__).parents[1] / "docs" / "protocol.md").read_text(encoding="utf-8")
    sections = doc.split("\n### ")
    by_title = {s.split("\n", 1)[0]: s for s in sections[1:]}
    for t, spec in MESSAGES.items():
        title = f"`0x{int(t):02X}` {t.name}"
        assert title in by_title, f"docs/protocol.md has no section {title!r}"
        body = by_title[title]
        size = PAYLOAD_SIZE[t]
        assert f"payload {size} byte" in body and f"frame {size + HEADER_SIZE + TRAILER_SIZE} bytes" in body, title
        for name, off in field_offsets(spec.fields).items():
            if "_eax_" in name and not name.endswith("_eax_a"):
                continue  # the six external axes share one row
            assert f"| {off} | `{name}`" in body, f"{title}: field {name} at offset {off} missing or moved"


def test_every_single_bit_flip_of_a_command_frame_is_refused() -> None:
    """Guards issue 9 "one flipped bit changes a command": in v1 a flipped type byte turned a LEADTHROUGH
    frame into a valid HOME frame. With the CRC trailer every one of the frame's 8 * 11 single-bit flips (and
    every 2-bit flip in the type byte) is a ProtocolError, never another valid message."""
    d = Connection(Role.DAEMON, Channel.COMMAND)
    hello = d.send(Hello(Role.DAEMON, Channel.COMMAND))
    frame = d.send(LeadThrough(True))
    flips = [(i, 1 << b) for i in range(len(frame)) for b in range(8)]
    flips += [(3, (1 << a) | (1 << b)) for a in range(8) for b in range(a + 1, 8)]
    for i, mask in flips:
        bad = bytearray(frame)
        bad[i] ^= mask
        c = Connection(Role.CONTROLLER, Channel.COMMAND)
        c.receive_data(hello + bytes(bad))
        assert isinstance(c.next_event(), Hello)
        with pytest.raises(ProtocolError):
            ev = c.next_event()
            if ev is None:  # a flipped length bit can make the frame look longer: the rest never comes
                c.receive_data(b"")
                c.next_event()


def test_crc_is_ccitt_false_and_the_rapid_table_step_matches() -> None:
    """The table that rapid_gen writes into SmartWeldProtocol.sys, stepped the way RAPID's SwCrc steps it
    (high byte XOR data byte indexes CRC_TABLE_HI/LO, new high = old low XOR HI[idx], new low = LO[idx]),
    gives the same CRC as binascii, and the standard check value."""
    from smartweldd.protocol.constants import CRC_TABLE_HI, CRC_TABLE_LO, crc16

    assert crc16(b"123456789") == 0x29B1
    rng = random.Random(9)
    for n in (0, 1, 7, 131, 1000):
        data = bytes(rng.randrange(256) for _ in range(n))
        hi, lo = 0xFF, 0xFF
        for b in data:
            idx = hi ^ b
            hi, lo = lo ^ CRC_TABLE_HI[idx], CRC_TABLE_LO[idx]
        assert (hi << 8) | lo == crc16(data) == binascii.crc_hqx(data, 0xFFFF)


def test_mutated_uploads_never_pass() -> None:
    """Guards issue 9: the v1 byte-sum checksum let 51 of 300 000 mutated uploads through. Here 3 000 uploads
    with 1-4 random bit flips anywhere in the MOVE frames: none is accepted by the controller's codec."""
    d = Connection(Role.DAEMON, Channel.COMMAND)
    stream = d.send(Hello(Role.DAEMON, Channel.COMMAND)) + b"".join(d.send(m) for m in upload_messages(_movelist()))
    start = len(Connection(Role.DAEMON, Channel.COMMAND).send(Hello(Role.DAEMON, Channel.COMMAND)))
    rng = random.Random(1)
    accepted = 0
    for _ in range(3000):
        bad = bytearray(stream)
        for _ in range(rng.randint(1, 4)):
            bad[rng.randrange(start, len(bad))] ^= 1 << rng.randrange(8)
        c = Connection(Role.CONTROLLER, Channel.COMMAND)
        c.receive_data(bytes(bad))
        c.receive_data(b"")
        try:
            while not isinstance(c.next_event(), ConnectionClosed):
                pass
            accepted += 1
        except ProtocolError:
            pass
    assert accepted == 0
