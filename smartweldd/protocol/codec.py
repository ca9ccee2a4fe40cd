"""Sans-IO codec of the smartweld protocol: bytes in, events out; messages in, bytes out (h11 style).

No sockets, no asyncio, no clocks, no logging: the asyncio client (smartweldd.adapters.link) and the simulated
controller (smartweldd.sim.controller) feed it whatever bytes TCP hands them and write what it returns::

    conn = Connection(Role.DAEMON, Channel.COMMAND)
    sock.send(conn.send(Hello(Role.DAEMON, Channel.COMMAND, heartbeat_ms=500, timeout_ms=2000)))
    conn.receive_data(sock.recv(4096))          # b"" at EOF
    while (event := conn.next_event()) is not None:   # None = NEED_DATA
        ...

Everything that affects what may be sent or received lives in this file: the connection states
(:class:`ConnState`) and the upload sub-protocol (:data:`UPLOAD_TRANSITIONS`). docs/protocol.md draws both.

Errors:
- bad bytes from the peer raise :class:`~smartweldd.errors.ProtocolError` (and only that) and the connection
  stays in ``ConnState.ERROR``: every later ``next_event``/``receive_data`` raises again, it never resyncs,
  because after a bad frame nothing after it can be trusted. The owner closes the socket.
- a message we may not send now raises :class:`~smartweldd.errors.LocalProtocolError` and changes nothing.
"""

from __future__ import annotations

import struct
from enum import Enum
from typing import Any

from smartweldd.errors import LocalProtocolError, ProtocolError, VersionMismatchError
from smartweldd.movelist import CODES, MoveList
from smartweldd.protocol.constants import (
    HEADER_FORMAT,
    HEADER_SIZE,
    MAGIC,
    MAX_FRAME_BYTES,
    MESSAGES,
    PAYLOAD_FORMAT,
    PAYLOAD_SIZE,
    PROTOCOL_VERSION,
    SEQ_MODULO,
    TRAILER_FORMAT,
    TRAILER_SIZE,
    Channel,
    Direction,
    MoveCode,
    MoveRole,
    MsgType,
    Role,
    WeldProcess,
    crc16,
    upload_checksum,
)
from smartweldd.protocol.messages import (
    MESSAGE_CLASSES,
    ConnectionClosed,
    Event,
    Execute,
    Hello,
    Message,
    UploadBegin,
    UploadEnd,
    UploadMove,
)

_HEADER = struct.Struct(HEADER_FORMAT)
_TRAILER = struct.Struct(TRAILER_FORMAT)
_PAYLOAD = {t: struct.Struct(f) for t, f in PAYLOAD_FORMAT.items()}
_VALID_TYPES = {int(t) for t in MsgType}


class ConnState(Enum):
    """Where one direction of a connection is. The same machine runs for what we send and what we receive."""

    #: nothing yet: only HELLO may pass
    AWAIT_HELLO = "await_hello"
    #: HELLO passed: every message of the right direction and channel may pass
    OPEN = "open"
    #: the peer closed cleanly (receive side only)
    CLOSED = "closed"
    #: the peer sent bad bytes (receive side only); terminal
    ERROR = "error"


class UploadState(Enum):
    #: no upload in progress
    IDLE = "idle"
    #: between UPLOAD_BEGIN and UPLOAD_END
    UPLOADING = "uploading"


#: The upload sub-protocol (daemon -> controller, command channel): (state, message type) -> next state.
#: A pair that is not listed is a protocol error. MOVE frames must also come in index order 0..n-1, and
#: UPLOAD_END must repeat the count and carry the checksum of the MOVE payloads (checked in _Upload.step).
#: HEARTBEAT, HELLO and ABORT do not touch the upload state; ABORT during an upload is allowed and leaves
#: it as it was (nothing runs yet).
UPLOAD_TRANSITIONS: dict[tuple[UploadState, MsgType], UploadState] = {
    (UploadState.IDLE, MsgType.UPLOAD_BEGIN): UploadState.UPLOADING,
    (UploadState.IDLE, MsgType.LEADTHROUGH): UploadState.IDLE,
    (UploadState.IDLE, MsgType.EXECUTE): UploadState.IDLE,
    (UploadState.IDLE, MsgType.HOME): UploadState.IDLE,
    (UploadState.IDLE, MsgType.LIGHT): UploadState.IDLE,
    (UploadState.IDLE, MsgType.STREAM): UploadState.IDLE,
    # a new UPLOAD_BEGIN discards a half-sent list (the daemon gave up on it), as documented
    (UploadState.UPLOADING, MsgType.UPLOAD_BEGIN): UploadState.UPLOADING,
    (UploadState.UPLOADING, MsgType.MOVE): UploadState.UPLOADING,
    (UploadState.UPLOADING, MsgType.UPLOAD_END): UploadState.IDLE,
    (UploadState.UPLOADING, MsgType.LIGHT): UploadState.UPLOADING,
    (UploadState.UPLOADING, MsgType.STREAM): UploadState.UPLOADING,
}
_UPLOAD_NEUTRAL = {MsgType.HELLO, MsgType.HEARTBEAT, MsgType.ABORT}


class _Upload:
    """Tracks one upload; ``step`` returns an error text instead of raising so both sides can wrap it."""

    def __init__(self) -> None:
        self.state = UploadState.IDLE
        self.expected = 0
        self.next_index = 0
        self.checksum = 0

    def step(self, msg: Message, payload: bytes) -> str | None:
        t = msg.TYPE
        if t in _UPLOAD_NEUTRAL or MESSAGES[t].direction == Direction.TO_DAEMON:
            return None
        nxt = UPLOAD_TRANSITIONS.get((self.state, t))
        if nxt is None:
            return f"{t.name} is not allowed while the upload state is {self.state.value}"
        if isinstance(msg, UploadBegin):
            if msg.n_moves < 1:
                return "UPLOAD_BEGIN with 0 moves"
            self.expected, self.next_index, self.checksum = msg.n_moves, 0, upload_checksum([])
        elif isinstance(msg, UploadMove):
            if msg.index != self.next_index or msg.index >= self.expected:
                return (f"MOVE index {msg.index} out of order (expected {self.next_index} of "
                        f"{self.expected})")
            self.next_index += 1
            self.checksum = crc16(payload, self.checksum)
        elif isinstance(msg, UploadEnd):
            if msg.n_moves != self.expected or self.next_index != self.expected:
                return (f"UPLOAD_END says {msg.n_moves} moves, UPLOAD_BEGIN said {self.expected}, "
                        f"{self.next_index} MOVE frames came")
            if msg.checksum != self.checksum:
                return f"UPLOAD_END checksum {msg.checksum} != {self.checksum} computed over the MOVE frames"
        self.state = nxt
        return None

    def copy(self) -> _Upload:
        c = _Upload()
        c.state, c.expected = self.state, self.expected
        c.next_index, c.checksum = self.next_index, self.checksum
        return c


def encode_payload(msg: Message) -> bytes:
    """The payload bytes of one message (no header). Raises ValueError/struct.error on bad field values."""
    return _PAYLOAD[msg.TYPE].pack(*msg.to_fields())


def decode_payload(msg_type: MsgType, payload: bytes) -> Message:
    """The message of one payload. Raises ValueError/struct.error on bad bytes (the codec wraps them)."""
    return MESSAGE_CLASSES[msg_type].from_fields(_PAYLOAD[msg_type].unpack(payload))


class Connection:
    """One end of one channel. ``role`` is who *we* are; ``channel`` (optional) which socket this is.

    With a channel given, messages that belong to the other channel are protocol errors both ways, which
    catches a RAPID task writing to the wrong socket.
    """

    def __init__(self, role: Role, channel: Channel | None = None) -> None:
        self.our_role = Role(role)
        self.their_role = Role.CONTROLLER if self.our_role == Role.DAEMON else Role.DAEMON
        self.channel = channel
        self.our_state = ConnState.AWAIT_HELLO
        self.their_state = ConnState.AWAIT_HELLO
        #: the peer's HELLO once received
        self.their_hello: Hello | None = None
        self._buf = bytearray()
        self._eof = False
        self._error: ProtocolError | None = None
        self._send_seq = 0
        self._recv_seq = 0
        #: header seq of the last frame returned by next_event / produced by send
        self.last_received_seq: int | None = None
        #: payload bytes of the last frame returned by next_event (the controller's upload CRC runs over them)
        self.last_received_payload = b""
        self.last_sent_seq: int | None = None
        self.bytes_received = 0
        #: whole valid frames received (liveness counts these, never bytes)
        self.frames_received = 0
        # the upload sub-protocol runs in the daemon -> controller direction only
        self._upload_out = _Upload()

    # ----------------------------------------------------------------------------------------------- receive
    def receive_data(self, data: bytes) -> None:
        """Feed bytes from the socket; ``b""`` means the peer closed its end."""
        if self._error is not None:
            raise self._error
        if self._eof:
            if data:
                self._fail("data after end of stream")
            return
        if not data:
            self._eof = True
            return
        self._buf += data

    def next_event(self) -> Event | None:
        """The next complete event, or None when more bytes are needed (NEED_DATA)."""
        if self._error is not None:
            raise self._error
        if self.their_state == ConnState.CLOSED:
            return None
        if len(self._buf) < HEADER_SIZE:
            if self._eof:
                if self._buf:
                    self._fail(f"connection closed in the middle of a frame header ({len(self._buf)} bytes)")
                self.their_state = ConnState.CLOSED
                return ConnectionClosed()
            return None
        magic, version, type_code, length, seq = _HEADER.unpack_from(self._buf)
        at = f"frame at stream offset {self.bytes_received}"
        if magic != MAGIC:
            self._fail(f"{at}: bad magic {magic:#06x} (expected {MAGIC:#06x}): not a smartweld peer, "
                       f"or the stream lost sync")
        if version != PROTOCOL_VERSION:
            self._fail(f"peer speaks smartweld protocol v{version}, this side speaks v{PROTOCOL_VERSION}: "
                       f"install rapid/ and smartweldd from the same release", VersionMismatchError)
        if type_code not in _VALID_TYPES:
            self._fail(f"{at}: unknown message type {type_code:#04x}")
        mtype = MsgType(type_code)
        spec = MESSAGES[mtype]
        if HEADER_SIZE + length + TRAILER_SIZE > MAX_FRAME_BYTES or length != PAYLOAD_SIZE[mtype]:
            self._fail(f"{at}: {mtype.name} payload length {length}, expected {PAYLOAD_SIZE[mtype]}")
        end = HEADER_SIZE + length
        if len(self._buf) < end + TRAILER_SIZE:
            if self._eof:
                self._fail(f"connection closed in the middle of a {mtype.name} frame")
            return None
        (crc,) = _TRAILER.unpack_from(self._buf, end)
        if crc != crc16(bytes(self._buf[:end])):
            # checked before anything the header says is acted on: a flipped bit must not change a command
            self._fail(f"{at}: {mtype.name} frame CRC {crc:#06x} does not match its bytes "
                       f"({crc16(bytes(self._buf[:end])):#06x}): the frame was corrupted")
        if seq != self._recv_seq:
            self._fail(f"{at}: {mtype.name} has seq {seq}, expected {self._recv_seq}: a frame was lost, "
                       f"duplicated or reordered by the sender")
        if spec.direction not in (Direction.BOTH, self._inbound):
            self._fail(f"{at}: {mtype.name} may not be sent by the {self.their_role.name.lower()}")
        if self.channel is not None and self.channel not in spec.channels:
            self._fail(f"{at}: {mtype.name} does not belong on the {self.channel.name.lower()} channel")
        if self.their_state == ConnState.AWAIT_HELLO and mtype != MsgType.HELLO:
            self._fail(f"{at}: expected HELLO first, got {mtype.name}")
        if self.their_state == ConnState.OPEN and mtype == MsgType.HELLO:
            self._fail(f"{at}: a second HELLO")
        payload = bytes(self._buf[HEADER_SIZE:end])
        try:
            msg = decode_payload(mtype, payload)
        except (ValueError, TypeError, OverflowError, struct.error) as exc:
            self._fail(f"{at}: bad {mtype.name} payload: {exc}")
        if isinstance(msg, Hello):
            self._check_hello(msg, at)
            self.their_hello = msg
            self.their_state = ConnState.OPEN
        # the controller side does not police the upload: RAPID answers a bad upload (ERROR + ACK BAD_UPLOAD)
        # and keeps serving, so the controller (sim or RAPID) checks order, count and checksum itself
        del self._buf[:end + TRAILER_SIZE]
        self.bytes_received += end + TRAILER_SIZE
        self.frames_received += 1
        self.last_received_seq = seq
        self.last_received_payload = payload
        self._recv_seq = (seq + 1) % SEQ_MODULO
        return msg

    @property
    def _inbound(self) -> Direction:
        return Direction.TO_DAEMON if self.our_role == Role.DAEMON else Direction.TO_CONTROLLER

    def _check_hello(self, msg: Hello, at: str) -> None:
        if msg.version != PROTOCOL_VERSION:
            self._fail(f"peer HELLO says protocol v{msg.version}, this side speaks v{PROTOCOL_VERSION}",
                       VersionMismatchError)
        if msg.role != self.their_role:
            self._fail(f"{at}: HELLO from a {msg.role.name.lower()}, "
                       f"expected a {self.their_role.name.lower()}")
        if self.channel is not None and msg.channel != self.channel:
            self._fail(f"{at}: HELLO for the {msg.channel.name.lower()} channel on the "
                       f"{self.channel.name.lower()} socket (ports swapped?)")

    def _fail(self, text: str, cls: type[ProtocolError] = ProtocolError) -> Any:
        self._error = cls(text)
        self.their_state = ConnState.ERROR
        raise self._error

    @property
    def pending_bytes(self) -> int:
        """Bytes received but not yet turned into events."""
        return len(self._buf)

    # -------------------------------------------------------------------------------------------------- send
    def send(self, msg: Message) -> bytes:
        """The frame bytes for one message. Raises LocalProtocolError (state unchanged) if it may not go."""
        mtype = msg.TYPE
        spec = MESSAGES[mtype]
        outbound = Direction.TO_CONTROLLER if self.our_role == Role.DAEMON else Direction.TO_DAEMON
        if spec.direction not in (Direction.BOTH, outbound):
            raise LocalProtocolError(f"a {self.our_role.name.lower()} may not send {mtype.name}")
        if self.channel is not None and self.channel not in spec.channels:
            raise LocalProtocolError(f"{mtype.name} does not belong on the "
                                     f"{self.channel.name.lower()} channel")
        if self.our_state == ConnState.AWAIT_HELLO and mtype != MsgType.HELLO:
            raise LocalProtocolError(f"send HELLO before {mtype.name}")
        if self.our_state == ConnState.OPEN and mtype == MsgType.HELLO:
            raise LocalProtocolError("HELLO was already sent")
        try:
            payload = encode_payload(msg)
        except (ValueError, TypeError, struct.error) as exc:
            raise LocalProtocolError(f"cannot encode {mtype.name}: {exc}") from exc
        if self.our_role == Role.DAEMON:
            upload = self._upload_out.copy()
            problem = upload.step(msg, payload)
            if problem is not None:
                raise LocalProtocolError(problem)
            self._upload_out = upload
        seq = self._send_seq
        frame = _HEADER.pack(MAGIC, PROTOCOL_VERSION, int(mtype), len(payload), seq) + payload
        frame += _TRAILER.pack(crc16(frame))
        self._send_seq = (seq + 1) % SEQ_MODULO
        self.last_sent_seq = seq
        if mtype == MsgType.HELLO:
            self.our_state = ConnState.OPEN
        return frame

    @property
    def next_send_seq(self) -> int:
        """The header seq the next frame from ``send`` will carry (to match the ACK that answers it)."""
        return self._send_seq


def _weld_data(movelist: MoveList) -> tuple[dict[str, Any], dict[int, dict[str, Any]]]:
    """The move list's ``weld`` entry and its per-segment weld data by segment index ({} without a process)."""
    weld = movelist.extras.get("weld")
    if not isinstance(weld, dict):
        return {}, {}
    segs = weld.get("segments")
    by_seg = {int(d["segment"]): d for d in (segs if isinstance(segs, list) else [])
              if isinstance(d, dict) and "segment" in d}
    return weld, by_seg


def upload_messages(movelist: MoveList, *, zone_mm: int = 0) -> list[Message]:
    """The UPLOAD_BEGIN, MOVE... and UPLOAD_END messages that upload ``movelist`` (checksum included).

    Every move goes with zone ``fine`` unless it carries ``zone_mm`` in its extras (thesis 3.2: fine at
    segment ends so the torch stops on each corner). With a weld process each move carries its ``arc`` flag
    and the weld data of its segment (a synergic job, or wire feed and voltage), as ``export-rapid``'s
    ``ArcStart`` does.
    """
    _weld, by_seg = _weld_data(movelist)
    moves: list[Message] = []
    payloads: list[bytes] = []
    for i, m in enumerate(movelist.moves):
        speed = float(m.extras.get("speed_mm_s", movelist.speed_mm_s))
        seg = by_seg.get(int(m.extras["segment"])) if m.extras.get("segment") is not None else None
        d = seg or {}
        um = UploadMove(i, MoveCode(CODES[m.kind]), speed, m.target, m.via if m.kind == "MoveC" else None,
                        MoveRole[m.role.upper()], int(m.workpiece), int(m.extras.get("zone_mm", zone_mm)),
                        bool(m.extras.get("arc", False)), int(d.get("job", -1)),
                        float(d.get("wire_feed_m_min", 0.0)), float(d.get("voltage_v", 0.0)))
        moves.append(um)
        payloads.append(encode_payload(um))
    return [UploadBegin(len(moves)), *moves, UploadEnd(len(moves), upload_checksum(payloads))]


def _ms(weld: dict[str, Any], key: str) -> int:
    return min(65535, max(0, round(float(weld.get(key, 0.0)) * 1000)))


def execute_message(movelist: MoveList | None, from_index: int = 0) -> Execute:
    """EXECUTE for ``movelist``: its weld process (none, arc or dry run) and schedule in ms."""
    weld, _ = _weld_data(movelist) if movelist is not None else ({}, {})
    process = {"arc": WeldProcess.ARC, "dry_run": WeldProcess.DRY_RUN}.get(str(weld.get("process")),
                                                                         WeldProcess.NONE)
    if process == WeldProcess.NONE:
        return Execute(from_index)
    return Execute(from_index, process, _ms(weld, "preflow_s"), max(1, _ms(weld, "arc_start_timeout_s")),
                   _ms(weld, "crater_fill_s"), _ms(weld, "burnback_s"), _ms(weld, "postflow_s"))
