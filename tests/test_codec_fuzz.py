"""Fuzz the codec: random, garbled and truncated bytes, fed whole and byte by byte.

The invariant (as h11's fuzzer): the codec returns events or raises ProtocolError, nothing else, and it
always returns (a byte-by-byte feed of N bytes ends after at most N + 1 calls to next_event per byte).
"""

from __future__ import annotations

import os
import struct

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from smartweldd.errors import ProtocolError
from smartweldd.movelist import RobTarget
from smartweldd.protocol.codec import Connection, encode_payload
from smartweldd.protocol.constants import (
    Button,
    Channel,
    Colour,
    ErrorCode,
    MoveCode,
    OpMode,
    ProgressPhase,
    Role,
    upload_checksum,
)
from smartweldd.protocol.messages import (
    ButtonEdge,
    ConnectionClosed,
    ControllerError,
    ControllerState,
    Heartbeat,
    Hello,
    Joints,
    Light,
    Message,
    Progress,
    StreamControl,
    UploadBegin,
    UploadEnd,
    UploadMove,
)

#: SMARTWELD_FUZZ_EXAMPLES=20000 for a deep run; the default keeps this file at a few seconds
FUZZ = settings(max_examples=int(os.environ.get("SMARTWELD_FUZZ_EXAMPLES", "600")), deadline=None,
                suppress_health_check=[HealthCheck.too_slow])


def _drain(conn: Connection) -> list[object]:
    out: list[object] = []
    for _ in range(10_000):  # a bound, so a hang fails the test instead of freezing it
        ev = conn.next_event()
        if ev is None or isinstance(ev, ConnectionClosed):
            if ev is not None:
                out.append(ev)
            return out
        out.append(ev)
    raise AssertionError("next_event kept returning events: no progress")


def _feed_whole(role: Role, data: bytes, eof: bool) -> list[object] | ProtocolError:
    conn = Connection(role)
    try:
        if data:  # b"" would mean end of stream
            conn.receive_data(data)
        if eof:
            conn.receive_data(b"")
        return _drain(conn)
    except ProtocolError as exc:
        return exc


def _feed_bytewise(role: Role, data: bytes, eof: bool) -> list[object] | ProtocolError:
    conn = Connection(role)
    out: list[object] = []
    try:
        for i in range(len(data)):
            conn.receive_data(data[i:i + 1])
            out += _drain(conn)
        if eof:
            conn.receive_data(b"")
            out += _drain(conn)
        return out
    except ProtocolError as exc:
        return exc


def _same_outcome(role: Role, data: bytes, eof: bool) -> None:
    whole = _feed_whole(role, data, eof)
    bytewise = _feed_bytewise(role, data, eof)
    if isinstance(whole, ProtocolError):
        assert isinstance(bytewise, ProtocolError), (whole, bytewise)
    else:
        assert whole == bytewise


def _controller_stream() -> bytes:
    c = Connection(Role.CONTROLLER)  # no channel: a mix of both channels' messages
    msgs: list[Message] = [
        Hello(Role.CONTROLLER, Channel.STREAM, 500, 500, 2000),
        Joints(0, 10, (1.0, 2.0, 3.0, 4.0, 5.0, 6.0), (500.0, 0.0, 100.0), (0.0, 1.0, 0.0, 0.0)),
        ButtonEdge(Button.UP, True, 0, 11),
        ControllerState(True, True, OpMode.AUTO, True, False, 0, 12),
        Heartbeat(13),
        Joints(1, 14, (1.5, 2.0, 3.0, 4.0, 5.0, 6.0)),
        ControllerError(ErrorCode.JOINT_LIMIT, 3, 6, 275.0),
        Progress(3, ProgressPhase.STARTED, 15),
    ]
    return b"".join(c.send(m) for m in msgs)


def _daemon_command_stream() -> bytes:
    d = Connection(Role.DAEMON, Channel.COMMAND)
    t = RobTarget((500.0, 0.0, 100.0), (0.0, 1.0, 0.0, 0.0), (0, 0, -2, 0))
    out = d.send(Hello(Role.DAEMON, Channel.COMMAND, 0, 500, 2000)) + d.send(UploadBegin(2))
    m0 = UploadMove(0, MoveCode.MOVEL, 8.0, t)
    m1 = UploadMove(1, MoveCode.MOVEC, 8.0, t, t)
    out += d.send(m0) + d.send(m1)
    out += d.send(UploadEnd(2, upload_checksum([encode_payload(m0), encode_payload(m1)])))
    return out


VALID_TO_DAEMON = _controller_stream()
VALID_TO_CONTROLLER = _daemon_command_stream()


def test_valid_streams_decode_completely() -> None:
    out = _feed_whole(Role.DAEMON, VALID_TO_DAEMON, eof=True)
    assert isinstance(out, list) and len(out) == 9 and isinstance(out[-1], ConnectionClosed)
    out = _feed_bytewise(Role.CONTROLLER, VALID_TO_CONTROLLER, eof=True)
    assert isinstance(out, list) and len(out) == 6


@FUZZ
@given(st.binary(max_size=2048), st.booleans(), st.sampled_from(list(Role)))
def test_random_bytes(data: bytes, eof: bool, role: Role) -> None:
    _same_outcome(role, data, eof)


@FUZZ
@given(st.sampled_from([(Role.DAEMON, VALID_TO_DAEMON), (Role.CONTROLLER, VALID_TO_CONTROLLER)]),
       st.lists(st.tuples(st.integers(0, 10_000), st.integers(0, 255)), min_size=1, max_size=8),
       st.booleans())
def test_garbled_bytes(case: tuple[Role, bytes], flips: list[tuple[int, int]], eof: bool) -> None:
    role, valid = case
    data = bytearray(valid)
    for pos, val in flips:
        data[pos % len(data)] = val
    _same_outcome(role, bytes(data), eof)


@FUZZ
@given(st.sampled_from([(Role.DAEMON, VALID_TO_DAEMON), (Role.CONTROLLER, VALID_TO_CONTROLLER)]),
       st.integers(0, 10_000), st.booleans())
def test_truncated_streams(case: tuple[Role, bytes], cut: int, eof: bool) -> None:
    role, valid = case
    data = valid[:cut % (len(valid) + 1)]
    _same_outcome(role, data, eof)
    out = _feed_whole(role, data, eof)
    if not eof:  # a prefix of a valid stream is never an error: it just needs more data
        assert isinstance(out, list)


@FUZZ
@given(st.sampled_from([(Role.DAEMON, VALID_TO_DAEMON), (Role.CONTROLLER, VALID_TO_CONTROLLER)]),
       st.integers(0, 10_000), st.binary(min_size=1, max_size=64))
def test_inserted_and_deleted_bytes(case: tuple[Role, bytes], at: int, junk: bytes) -> None:
    role, valid = case
    k = at % len(valid)
    _same_outcome(role, valid[:k] + junk + valid[k:], True)
    _same_outcome(role, valid[:k] + valid[k + len(junk):], True)


@FUZZ
@given(st.integers(1, 0x47), st.binary(max_size=200), st.integers(0, 65535), st.integers(0, 3))
def test_wellformed_header_random_payload(type_code: int, payload: bytes, seq: int, version: int) -> None:
    """Frames whose header looks right but whose payload (and type, seq, version) are random."""
    ctrl = Connection(Role.CONTROLLER)  # a valid HELLO first, so the frame under test is what gets judged
    data = ctrl.send(Hello(Role.CONTROLLER, Channel.STREAM))
    data += struct.pack("<HBBHH", 0x5753, version, type_code, len(payload), seq) + payload
    for role in Role:
        _same_outcome(role, data, False)


@FUZZ
@given(st.lists(st.sampled_from(["joints", "button", "light", "stream", "hb"]), max_size=40))
def test_sequences_of_valid_messages_roundtrip(kinds: list[str]) -> None:
    """Any sequence of valid messages decodes to itself, whole and byte by byte."""
    ctrl = Connection(Role.CONTROLLER)
    daemon = Connection(Role.DAEMON)
    up = [daemon.send(Hello(Role.DAEMON, Channel.STREAM))]
    down = [ctrl.send(Hello(Role.CONTROLLER, Channel.STREAM))]
    sent_up: list[Message] = []
    sent_down: list[Message] = []
    for i, k in enumerate(kinds):
        if k == "joints":
            m: Message = Joints(i, i * 4, (float(i),) * 6)
            down.append(ctrl.send(m))
            sent_down.append(m)
        elif k == "button":
            m = ButtonEdge(Button.DOWN, bool(i % 2), i)
            down.append(ctrl.send(m))
            sent_down.append(m)
        elif k == "light":
            m = Light(Colour.BLUE)
            up.append(daemon.send(m))
            sent_up.append(m)
        elif k == "stream":
            m = StreamControl(bool(i % 2), 4)
            up.append(daemon.send(m))
            sent_up.append(m)
        else:
            m = Heartbeat(i)
            down.append(ctrl.send(m))
            sent_down.append(m)
    for role, frames, sent in [(Role.DAEMON, down, sent_down), (Role.CONTROLLER, up, sent_up)]:
        whole = _feed_whole(role, b"".join(frames), False)
        assert isinstance(whole, list) and whole[1:] == sent
        assert _feed_bytewise(role, b"".join(frames), False) == whole
