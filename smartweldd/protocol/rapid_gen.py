"""Generate ``rapid/SmartWeldProtocol.sys`` from :mod:`smartweldd.protocol.constants`.

The RAPID side of the wire protocol is derived, never hand-written, so the two ends cannot drift apart
(issue 3, "one source of truth"). The generated system module holds:

- ``CONST num`` for the magic, version, sizes, every message type (``SW_MSG_*``), every payload length
  (``SW_LEN_*``) and every enumeration member (``SW_BTN_UP``, ``SW_ACK_OK``, ``SW_ERR_JOINT_LIMIT``, ...);
- one ``RECORD`` per message whose components are the payload fields in wire order (``num``, or ``dnum`` for
  ``UDINT`` because a float32 ``num`` is exact only up to 2^23 and millisecond clocks pass that in 2.3 h);
- ``SwPack<Msg>`` for every message the controller sends (header + payload into one rawbytes) and
  ``SwUnpack<Msg>`` for every message it receives (payload rawbytes, index 1 = first payload byte), with the
  byte indices computed here from the layouts, plus ``SwPackHeader``/``SwUnpackHeader`` and
  ``SwPayloadLen(type)``.

Run ``python -m smartweldd.protocol.rapid_gen --write`` after changing constants.py, ``--check`` in CI (exit 1
and a diff when the file is stale). :func:`generate` is pure; only :func:`main` touches files.
"""

from __future__ import annotations

import argparse
import difflib
import inspect
import sys
from enum import IntEnum
from pathlib import Path

from smartweldd.protocol import behaviour as B
from smartweldd.protocol import constants as C

#: the generated file, relative to the repository root
RAPID_DIR = Path(__file__).resolve().parents[2] / "rapid"
TARGET = RAPID_DIR / "SmartWeldProtocol.sys"
#: the hand-written task modules and the channel whose dispatch block is generated into each
TASK_MODULES: dict[C.Channel, Path] = {C.Channel.COMMAND: RAPID_DIR / "SmartWeldMotion.mod",
                                       C.Channel.STREAM: RAPID_DIR / "SmartWeldStream.mod"}
#: the dispatch routine's name per channel
DISPATCH_PROC: dict[C.Channel, str] = {C.Channel.COMMAND: "SwDispatch", C.Channel.STREAM: "SwStreamDispatch"}
BEGIN_MARK = "  ! BEGIN GENERATED dispatch"
END_MARK = "  ! END GENERATED dispatch"
MODULE_NAME = "SmartWeldProtocol"

#: RAPID constant prefix of every enumeration in constants.py. A new IntEnum there without an entry here makes
#: generation fail, so a code can never be missing on the controller.
ENUM_PREFIX: dict[str, str] = {
    "MsgType": "SW_MSG",
    "Role": "SW_ROLE",
    "Channel": "SW_CHAN",
    "Direction": "SW_DIR",
    "MoveCode": "SW_CODE",
    "MoveRole": "SW_MROLE",
    "AbortReason": "SW_ABORT",
    "Button": "SW_BTN",
    "OpMode": "SW_OPMODE",
    "Colour": "SW_COLOUR",
    "AckStatus": "SW_ACK",
    "ProgressPhase": "SW_PHASE",
    "ExecStatus": "SW_EXEC",
    "ErrorCode": "SW_ERR",
    "WeldProcess": "SW_PROC",
    "ArcEvent": "SW_ARC",
}

#: payload field names that would shadow a RAPID predefined name (ERRNO is the current error number).
FIELD_RENAME: dict[str, str] = {"errno": "rapid_errno"}

RAPID_NAME_MAX = 32


def record_name(t: C.MsgType) -> str:
    """``UPLOAD_BEGIN`` -> ``SwUploadBegin``."""
    return "Sw" + "".join(p.capitalize() for p in t.name.split("_"))


def component(field: str) -> str:
    return FIELD_RENAME.get(field, field)


def _rapid_type(t: str) -> str:
    return "dnum" if t == "UDINT" else "num"


def _pack_opt(t: str) -> str:
    return "\\Float4" if t == "FLOAT4" else f"\\IntX:={t}"


def _enums() -> list[type[IntEnum]]:
    found = [obj for _, obj in inspect.getmembers(C, inspect.isclass)
             if issubclass(obj, IntEnum) and obj is not IntEnum and obj.__module__ == C.__name__]
    missing = sorted(e.__name__ for e in found if e.__name__ not in ENUM_PREFIX)
    if missing:
        raise ValueError(f"constants.py enumerations without a prefix in rapid_gen.ENUM_PREFIX: {missing}")
    return sorted(found, key=lambda e: list(ENUM_PREFIX).index(e.__name__))


def _check_rapid_limits() -> None:
    """Everything RAPID cannot do is refused here, at generation time, naming the field."""
    for t, spec in C.MESSAGES.items():
        for name, ftype in spec.fields:
            if ftype not in C.RAPID_TYPES:
                raise ValueError(f"{t.name}.{name}: {ftype} is not a PackRawBytes type")
        if C.HEADER_SIZE + C.PAYLOAD_SIZE[t] > C.MAX_FRAME_BYTES:
            n = C.HEADER_SIZE + C.PAYLOAD_SIZE[t]
            raise ValueError(f"{t.name}: a frame of {n} bytes does not fit one rawbytes")
        if len(f"SwUnpack{record_name(t)[2:]}") > RAPID_NAME_MAX:
            raise ValueError(f"{t.name}: RAPID routine name too long")


def _consts() -> list[str]:
    out = [
        "  ! -- framing",
        f"  CONST num SW_MAGIC := {C.MAGIC};",
        f"  CONST num SW_VERSION := {C.PROTOCOL_VERSION};",
        f"  CONST num SW_HDR_LEN := {C.HEADER_SIZE};",
        f"  CONST num SW_CRC_LEN := {C.TRAILER_SIZE};",
        f"  CONST num SW_CRC_INIT := {C.CRC_INIT};",
        f"  CONST num SW_MAX_FRAME := {C.MAX_FRAME_BYTES};",
        f"  CONST num SW_MAX_PAYLOAD := {C.MAX_PAYLOAD_BYTES};",
        f"  CONST num SW_MAX_MOVES := {C.MAX_MOVES};",
        f"  CONST num SW_SEQ_MODULO := {C.SEQ_MODULO};",
        f"  CONST num SW_JOINTS_HAS_POSE := {C.JOINTS_HAS_POSE};",
        f"  CONST num SW_STREAM_PERIOD_MIN_MS := {C.STREAM_PERIOD_MIN_MS};",
        f"  CONST num SW_STREAM_PERIOD_MAX_MS := {C.STREAM_PERIOD_MAX_MS};",
        f"  CONST num SW_SPEED_MIN_MM_S := {C.MOVE_SPEED_MIN_MM_S:g};",
        f"  CONST num SW_SPEED_MAX_MM_S := {C.MOVE_SPEED_MAX_MM_S:g};",
    ]
    for enum in _enums():
        out.append(f"  ! -- {enum.__name__}")
        for m in enum:
            name = f"{ENUM_PREFIX[enum.__name__]}_{m.name}"
            if len(name) > RAPID_NAME_MAX:
                raise ValueError(f"RAPID name {name} is longer than {RAPID_NAME_MAX} characters")
            out.append(f"  CONST num {name} := {int(m)};")
    out.append("  ! -- payload length in bytes of each message type")
    for t in C.MsgType:
        out.append(f"  CONST num SW_LEN_{t.name} := {C.PAYLOAD_SIZE[t]};")
    return out


def _records() -> list[str]:
    out = ["  RECORD SwHeader"]
    out += [f"    num {name};" for name, _ in C.HEADER_LAYOUT]
    out.append("  ENDRECORD")
    for t, spec in C.MESSAGES.items():
        out.append("")
        out.append(f"  RECORD {record_name(t)}")
        out += [f"    {_rapid_type(ft)} {component(name)};" for name, ft in spec.fields]
        out.append("  ENDRECORD")
    return out


def _sends(spec: C.MessageSpec) -> bool:
    return spec.direction in (C.Direction.TO_DAEMON, C.Direction.BOTH)


def _receives(spec: C.MessageSpec) -> bool:
    return spec.direction in (C.Direction.TO_CONTROLLER, C.Direction.BOTH)


def _byte_table(name: str, values: tuple[int, ...]) -> list[str]:
    rows = [", ".join(str(v) for v in values[i:i + 16]) for i in range(0, len(values), 16)]
    out = [f"  CONST byte {name}{{{len(values)}}} := ["]
    out += [f"    {r}," for r in rows[:-1]] + [f"    {rows[-1]}];"]
    return out


def _crc() -> list[str]:
    """The CRC-16/CCITT-FALSE tables (constants.CRC_TABLE_HI/LO) and the byte-wise step of constants.crc16."""
    out = ["  ! -- CRC-16/CCITT-FALSE (constants.crc16): the table split into high and low bytes, so that the only",
           "  ! bit operation needed is BitXOr on two bytes (RAPID num is a float: no shifts on it)."]
    out += _byte_table("SW_CRC_HI", C.CRC_TABLE_HI) + _byte_table("SW_CRC_LO", C.CRC_TABLE_LO)
    return out


def _crc_routine() -> list[str]:
    """The byte-wise step of constants.crc16 (RAPID declares data before routines: the tables are in _crc)."""
    out = [
        "  ! The CRC of n bytes of raw from index first, continuing from crc (SW_CRC_INIT to start): the",
        "  ! frame trailer over header and payload, and the upload checksum chained over the MOVE payloads.",
        "  FUNC num SwCrc(num crc, VAR rawbytes raw, num first, num n)",
        "    VAR byte hi;",
        "    VAR byte lo;",
        "    VAR byte b;",
        "    VAR num v;",
        "    VAR num idx;",
        "    hi := crc DIV 256;",
        "    lo := crc MOD 256;",
        "    FOR i FROM first TO first + n - 1 DO",
        "      UnpackRawBytes raw, i, v \\IntX:=USINT;".replace("\\\\", "\\"),
        "      b := v;",
        "      idx := BitXOr(hi, b) + 1;",
        "      hi := BitXOr(lo, SW_CRC_HI{idx});",
        "      lo := SW_CRC_LO{idx};",
        "    ENDFOR",
        "    RETURN hi * 256 + lo;",
        "  ENDFUNC",
    ]
    return out


def _routines() -> list[str]:
    hdr = C.field_offsets(C.HEADER_LAYOUT)
    types = dict(C.HEADER_LAYOUT)
    out = [
        "  ! Start a frame: clear raw and write the header. Payload bytes follow at SW_HDR_LEN + 1.",
        "  PROC SwPackHeader(VAR rawbytes raw, num msgtype, num len, num seq)",
        "    ClearRawBytes raw;",
    ]
    values = {"magic": "SW_MAGIC", "version": "SW_VERSION", "type": "msgtype", "length": "len", "seq": "seq"}
    for name, _ in C.HEADER_LAYOUT:
        out.append(f"    PackRawBytes {values[name]}, raw, {hdr[name] + 1} {_pack_opt(types[name])};")
    out += ["  ENDPROC", "", "  PROC SwUnpackHeader(VAR rawbytes raw, INOUT SwHeader h)"]
    for name, _ in C.HEADER_LAYOUT:
        out.append(f"    UnpackRawBytes raw, {hdr[name] + 1}, h.{name} {_pack_opt(types[name])};")
    out += ["  ENDPROC", "", "  ! Payload length of a message type, -1 for a type unknown to this version.",
            "  FUNC num SwPayloadLen(num msgtype)", "    TEST msgtype"]
    for t in C.MsgType:
        out += [f"    CASE SW_MSG_{t.name}:", f"      RETURN SW_LEN_{t.name};"]
    out += ["    DEFAULT:", "      RETURN -1;", "    ENDTEST", "  ENDFUNC"]
    for t, spec in C.MESSAGES.items():
        offs = C.field_offsets(spec.fields)
        rec = record_name(t)
        if _sends(spec):
            out += ["", f"  PROC SwPack{rec[2:]}(VAR rawbytes raw, num seq, {rec} m)",
                    f"    SwPackHeader raw, SW_MSG_{t.name}, SW_LEN_{t.name}, seq;"]
            for name, ft in spec.fields:
                idx = C.HEADER_SIZE + offs[name] + 1
                out.append(f"    PackRawBytes m.{component(name)}, raw, {idx} {_pack_opt(ft)};")
            out.append("  ENDPROC")
        if _receives(spec):
            out += ["", f"  PROC SwUnpack{rec[2:]}(VAR rawbytes raw, INOUT {rec} m)"]
            for name, ft in spec.fields:
                out.append(f"    UnpackRawBytes raw, {offs[name] + 1}, m.{component(name)} {_pack_opt(ft)};")
            out.append("  ENDPROC")
    return out


def _refusal_routine() -> list[str]:
    out = ["", "  ! The ERROR code a motion command is refused with, 0 if it is accepted (protocol/behaviour.py",
           "  ! REFUSALS, checked in this order). The sim calls behaviour.refusal with the same rules.",
           "  FUNC num SwRefusal(num msgtype, bool lead_through, bool motors_on, num moves_loaded, "
           "num from_index)"]
    for r in B.REFUSALS:
        which = " OR ".join(f"msgtype = SW_MSG_{t.name}" for t in r.commands)
        out.append(f"    ! {r.why}")
        out.append(f"    IF ({which}) AND ({r.rapid}) RETURN SW_ERR_{r.code.name};")
    out += ["    RETURN 0;", "  ENDFUNC"]
    return out


def _colour_routine() -> list[str]:
    out = ["", "  ! The light ring's red, green and blue channel (0 off, 1 full) of a Colour (constants.COLOUR_RGB).",
           "  PROC SwColourRgb(num colour, INOUT num r, INOUT num g, INOUT num b)", "    r := 0;", "    g := 0;",
           "    b := 0;", "    TEST colour"]
    for colour, (r, g, b) in C.COLOUR_RGB.items():
        out.append(f"    CASE SW_COLOUR_{colour.name}:")
        out += [f"      {n} := {v};" for n, v in (("r", r), ("g", g), ("b", b)) if v]
        if not (r or g or b):
            out.append("      ! all off")
    out += ["    ENDTEST", "  ENDPROC"]
    return out


def dispatch_block(channel: C.Channel) -> str:
    """The generated dispatch routine of one channel's task, from behaviour.DISPATCH (markers included)."""
    out = [BEGIN_MARK + " (rapid_gen, from protocol/behaviour.py DISPATCH): do not edit by hand",
           f"  PROC {DISPATCH_PROC[channel]}()", "    TEST swHdr.type"]
    for t, name in B.DISPATCH[channel].items():
        out.append(f"    CASE SW_MSG_{t.name}:")
        out.append(f"      Sw{name};" if name else "      ! a sign of life only: SwTryRecv noted the time")
    out += ["    CASE SW_MSG_HELLO:", '      SwLinkFail "a second HELLO";', "    DEFAULT:",
            "      ! a message of the other channel (the daemon's codec never sends one)",
            "      SwRefuse SW_ERR_BUSY;", "    ENDTEST", "  ENDPROC", END_MARK]
    return "\n".join(out)


def splice_dispatch(text: str, channel: C.Channel) -> str:
    """``text`` (a task module) with its generated dispatch block replaced by the current one."""
    a = text.find(BEGIN_MARK)
    b = text.find(END_MARK)
    if a < 0 or b < a:
        raise ValueError(f"{TASK_MODULES[channel].name}: no '{BEGIN_MARK.strip()}' ... '{END_MARK.strip()}' block")
    return text[:a] + dispatch_block(channel) + text[b + len(END_MARK):]


def generate_all() -> dict[Path, str]:
    """Every generated text: SmartWeldProtocol.sys, and each task module with its dispatch block spliced."""
    out = {TARGET: generate()}
    for ch, path in TASK_MODULES.items():
        out[path] = splice_dispatch(path.read_text(encoding="ascii"), ch)
    return out


def generate() -> str:
    """The text of SmartWeldProtocol.sys for the current constants.py (deterministic)."""
    _check_rapid_limits()
    lines = [
        f"MODULE {MODULE_NAME}(SYSMODULE, NOSTEPIN)",
        "  ! GENERATED by `python -m smartweldd.protocol.rapid_gen --write`",
        "  ! from smartweldd/protocol/constants.py. Do not edit: change constants.py and regenerate;",
        "  ! tests/test_rapid.py fails when this file is stale.",
        f"  ! Protocol v{C.PROTOCOL_VERSION}: little-endian frames, an {C.HEADER_SIZE}-byte header "
        "(magic UINT, version USINT, type USINT,",
        "  ! length UINT, seq UINT), then a fixed-size payload, then a CRC-16 trailer (UINT) over both.",
        "  ! RAPID byte indices are 1-based.",
        "  ! Load this module in both tasks (motion and background); each task gets its own copy.",
        "",
    ]
    lines += _records()
    lines.append("")
    lines += _consts()
    lines.append("")
    lines += _crc()
    lines.append("")
    lines += _routines()
    lines += _crc_routine()
    lines += _refusal_routine()
    lines += _colour_routine()
    lines.append("ENDMODULE")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m smartweldd.protocol.rapid_gen",
                                     description=__doc__.splitlines()[0])
    mode = parser.add_mutually_exclusive_group(required=True)
    mode.add_argument("--check", action="store_true", help="exit 1 (with a diff) if a file is stale")
    mode.add_argument("--write", action="store_true", help="regenerate the files")
    mode.add_argument("--stdout", action="store_true", help="print the generated SmartWeldProtocol.sys")
    parser.add_argument("--path", type=Path, default=None,
                        help=f"only this SmartWeldProtocol.sys (default {TARGET} and the task modules' "
                             "dispatch blocks)")
    args = parser.parse_args(argv)
    if args.stdout:
        sys.stdout.write(generate())
        return 0
    texts = {args.path: generate()} if args.path is not None else generate_all()
    if args.write:
        for path, text in texts.items():
            path.write_text(text, encoding="ascii", newline="\n")
            print(f"wrote {path}", file=sys.stderr)
        return 0
    stale = 0
    for path, text in texts.items():
        current = path.read_text(encoding="ascii") if path.exists() else ""
        if current == text:
            continue
        stale += 1
        diff = difflib.unified_diff(current.splitlines(True), text.splitlines(True), str(path), "generated")
        sys.stdout.writelines(list(diff)[:200])
        print(f"{path} is stale: run python -m smartweldd.protocol.rapid_gen --write", file=sys.stderr)
    return 1 if stale else 0


if __name__ == "__main__":
    sys.exit(main())
