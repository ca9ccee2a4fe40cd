"""A move list as a standalone RAPID module: text generation only, no I/O.

The module runs on an OmniCore controller without the daemon (issue 5): one ``CONST robtarget`` per target
and MoveC via point, one ``speeddata`` for welding (the move list's ``speed_mm_s``) and one for travel
(approach, depart; from config), the torch ``tooldata`` and a ``main`` PROC that homes with ``MoveAbsJ``, runs
exactly one RAPID move instruction per move, and homes again.

Zones: ``fine`` at every segment end (the last move before a MoveJ re-orientation, a role change, a new
workpiece, the end of the program, and every MoveJ itself), so the torch stops where the seam has a corner or
the weld starts/ends. Between two weld moves that continue the same segment (a line into a tangent arc, the
pieces of a split arc) the zone is ``z1``: a fine point there would stop the torch mid-seam and leave a
crater, and a 1 mm corner zone on a tangent junction deviates from the path far less than the 1 mm
tolerance.

The RAPID written here is deliberately plain so ``rapidchecker`` (the offline check in CI) parses it: no
``LOCAL PROC``, no ``ERROR (list)``, array indices that are names or numbers only.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass

from smartweldd.movelist import Move, MoveList, RobTarget

#: RAPID identifiers: a letter first, then letters, digits, underscores; at most 32 characters.
RAPID_NAME_MAX = 32
_RAPID_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_]{0,31}$")
#: external axes are not used: RAPID's "no value" marker (arrives as 8999999488 in float32, never compared)
EXTAX_NONE = "[9E9,9E9,9E9,9E9,9E9,9E9]"
#: zone between moves that continue one segment (see the module docstring)
SMOOTH_ZONE = "z1"
#: orientation, linear-external and rotational-external speeds of every speeddata (as ABB's v100 family):
#: 500 deg/s never throttles the torch turning along a small arc (8 mm/s on r = 8 mm is 57 deg/s)
V_ORI_DEG_S = 500.0
V_LEAX_MM_S = 5000.0
V_REAX_DEG_S = 1000.0


@dataclass(frozen=True)
class TorchTool:
    """The welding torch as RAPID tooldata: TCP offset from the flange (mm, no rotation), mass and centre of
    gravity. The offset is the thesis's (Table 2.1: 32.7 mm in x, 165.54 mm in z); the load is a typical
    MIG torch neck with cable stub (about 1.2 kg, centre of gravity half-way along the neck)."""

    tcp_mm: tuple[float, float, float] = (32.7, 0.0, 165.54)
    mass_kg: float = 1.2
    cog_mm: tuple[float, float, float] = (16.0, 0.0, 80.0)

    def rapid_value(self) -> str:
        x, y, z = (_num(v) for v in self.tcp_mm)
        cx, cy, cz = (_num(v) for v in self.cog_mm)
        return (f"[TRUE,[[{x},{y},{z}],[1,0,0,0]],"
                f"[{_num(self.mass_kg)},[{cx},{cy},{cz}],[1,0,0,0],0,0,0]]")


def _num(x: float, decimals: int = 3) -> str:
    """A RAPID num literal: fixed point, no exponent, trailing zeros trimmed, never ``-0``."""
    if not math.isfinite(x):
        raise ValueError(f"cannot write {x!r} as a RAPID num")
    s = f"{x:.{decimals}f}".rstrip("0").rstrip(".")
    return "0" if s in ("-0", "", "-") else s


def rapid_name(text: str, *, prefix: str = "M") -> str:
    """A valid RAPID identifier made from ``text`` (e.g. an output file stem): invalid characters become
    ``_``, a leading non-letter gets ``prefix`` + ``_``, and the result is cut to 32 characters."""
    s = re.sub(r"[^A-Za-z0-9_]", "_", text).strip("_") or prefix
    if not s[0].isalpha():
        s = f"{prefix}_{s}"
    return s[:RAPID_NAME_MAX]


def robtarget_value(t: RobTarget) -> str:
    """``[[x,y,z],[q1,q2,q3,q4],[cf1,cf4,cf6,cfx],[9E9 x6]]``: mm to 0.001, quaternion w-first to 1e-6."""
    pos = ",".join(_num(v, 3) for v in t.pos_mm)
    quat = ",".join(_num(v, 6) for v in t.quat_wxyz)
    conf = ",".join(str(int(c)) for c in t.conf)
    return f"[[{pos}],[{quat}],[{conf}],{EXTAX_NONE}]"


def speeddata_value(v_tcp_mm_s: float) -> str:
    return f"[{_num(v_tcp_mm_s)},{_num(V_ORI_DEG_S)},{_num(V_LEAX_MM_S)},{_num(V_REAX_DEG_S)}]"


def jointtarget_value(joints_deg: Sequence[float]) -> str:
    return f"[[{','.join(_num(v, 4) for v in joints_deg)}],{EXTAX_NONE}]"


def zone_names(moves: Sequence[Move]) -> list[str]:
    """The zone of each move: ``fine`` at segment ends, ``z1`` inside a segment (module docstring)."""
    zones = []
    for i, m in enumerate(moves):
        nxt = moves[i + 1] if i + 1 < len(moves) else None
        continues = (nxt is not None and m.kind != "MoveJ" and nxt.kind != "MoveJ" and m.role == "weld"
                     and nxt.role == "weld" and nxt.workpiece == m.workpiece)
        zones.append(SMOOTH_ZONE if continues else "fine")
    return zones


def weld_speeds(ml: MoveList) -> dict[float, str]:
    """speeddata names for the weld speeds: ``vWeld`` for the list's speed, ``vWeld2``... for moves that carry
    their own ``speed_mm_s`` in their extras (the codec uploads that per-move speed too)."""
    names = {float(ml.speed_mm_s): "vWeld"}
    for m in ml.moves:
        v = float(m.extras.get("speed_mm_s", ml.speed_mm_s))
        if m.role == "weld" and v not in names:
            names[v] = f"vWeld{len(names) + 1}"
    return names


def target_names(moves: Sequence[Move]) -> list[tuple[str, str | None]]:
    """RAPID names of each move's target and via: ``pW<workpiece>_<index>`` and the same with ``_via``.

    The index is the move's position in the list (0-based, as the daemon's progress and error reports), so a
    controller message "move 17" points at ``pW2_17`` without counting."""
    names = []
    for i, m in enumerate(moves):
        base = f"pW{m.workpiece}_{i}"
        names.append((base, f"{base}_via" if m.via is not None else None))
    return names


def export_module(ml: MoveList, *, module_name: str = "SmartWeldProgram", travel_speed_mm_s: float = 100.0,
                  tool: TorchTool | None = None, source: str | None = None) -> str:
    """The RAPID module text for ``ml`` (see the module docstring). Raises ValueError on a bad module name."""
    if not _RAPID_NAME.match(module_name):
        raise ValueError(f"module name {module_name!r} is not a RAPID identifier of at most 32 characters")
    if not (math.isfinite(travel_speed_mm_s) and travel_speed_mm_s > 0):
        raise ValueError(f"travel speed must be positive, got {travel_speed_mm_s}")
    tool = tool or TorchTool()
    moves = list(ml.moves)
    names = target_names(moves)
    zones = zone_names(moves)
    weld = ml.extras.get("weld") if isinstance(ml.extras.get("weld"), dict) else None
    if weld is not None:
        zones = weld_zones(moves, zones)
    speeds = weld_speeds(ml)
    kinds = {k: sum(1 for m in moves if m.kind == k) for k in ("MoveL", "MoveC", "MoveJ")}

    out: list[str] = [f"MODULE {module_name}"]
    out.append("  ! Written by smartweldd export-rapid: a standalone weld program, no daemon needed.")
    if source:
        out.append(f"  ! Source: {_comment_text(source)}")
    out.append(f"  ! {len(moves)} moves ({kinds['MoveL']} MoveL, {kinds['MoveC']} MoveC, {kinds['MoveJ']} "
               f"MoveJ) on workpieces {', '.join(str(w) for w in ml.workpieces)}; weld speed "
               f"{_num(ml.speed_mm_s)} mm/s; direction {ml.direction or 'n/a'}.")
    out.append("  ! Positions are mm in the robot base frame (wobj0), quaternions w-first; zones are fine at")
    out.append("  ! segment ends and z1 inside a segment. Names pW<workpiece>_<move index> (0-based).")
    out.append(f"  PERS tooldata tWeldTorch := {tool.rapid_value()};")
    for v, sname in speeds.items():
        out.append(f"  CONST speeddata {sname} := {speeddata_value(v)};")
    out.append(f"  CONST speeddata vTravel := {speeddata_value(travel_speed_mm_s)};")
    out.append(f"  CONST jointtarget jHome := {jointtarget_value(ml.home_joints_deg)};")
    if weld is not None:
        out.extend(weld_declarations(weld))
    for (tname, via_name), m in zip(names, moves, strict=True):
        if via_name is not None and m.via is not None:
            out.append(f"  CONST robtarget {via_name} :=")
            out.append(f"    {robtarget_value(m.via)};")
        out.append(f"  CONST robtarget {tname} :=")
        out.append(f"    {robtarget_value(m.target)};")
    out.append("")
    out.append("  PROC main()")
    out.append("    ! MoveJ honours each target's confdata: that is how the J6 branch planned by the")
    out.append("    ! feasibility check is chosen. Linear moves follow the closest configuration.")
    out.append("    ConfJ \\On;")
    out.append("    ConfL \\Off;")
    out.append("    MoveAbsJ jHome\\NoEOffs, vTravel, fine, tWeldTorch;")
    workpiece = None
    arc = False
    for i, ((tname, vname), m, zone) in enumerate(zip(names, moves, zones, strict=True)):
        if m.workpiece != workpiece:
            out.append(f"    ! workpiece {m.workpiece}")
            workpiece = m.workpiece
        if weld is not None:
            out.append(f"    nMove := {i};")
            want = bool(m.extras.get("arc", False))
            if want and not arc:
                out.append(f"    {arc_start_call(weld, m)}")
            elif arc and not want:
                out.append("    ArcEnd;")
            arc = want
        speed = speeds[float(m.extras.get("speed_mm_s", ml.speed_mm_s))] if m.role == "weld" else "vTravel"
        comment = f" ! {i} {m.role}"
        if m.kind == "MoveC":
            out.append(f"    MoveC {vname}, {tname}, {speed}, {zone}, tWeldTorch\\WObj:=wobj0;{comment}")
        else:
            out.append(f"    {m.kind} {tname}, {speed}, {zone}, tWeldTorch\\WObj:=wobj0;{comment}")
    if arc:
        out.append("    ArcEnd;")
    out.append("    MoveAbsJ jHome\\NoEOffs, vTravel, fine, tWeldTorch;")
    out.append("  ENDPROC")
    if weld is not None:
        out.extend(weld_procs(weld))
    out.append("ENDMODULE")
    return "\n".join(out) + "\n"


def _comment_text(s: str) -> str:
    """Text safe inside a RAPID comment line (one line, printable ASCII)."""
    s = "".join(ch if 32 <= ord(ch) < 127 else "?" for ch in s.replace("\n", " "))
    return s[:100]


# ------------------------------------------------------------------------------------------ the weld process
#: zone of generated weave points: ABB's z0 (0.3 mm) keeps the executed pattern within 0.5 mm of the request
WEAVE_ZONE = "z0"


def weld_zones(moves: Sequence[Move], zones: list[str]) -> list[str]:
    """Zones with a weld process: ``fine`` before every arc change (the arc starts and ends at rest), ``z0``
    on weave points."""
    out = list(zones)
    for i, m in enumerate(moves):
        nxt = moves[i + 1] if i + 1 < len(moves) else None
        if nxt is None or bool(m.extras.get("arc", False)) != bool(nxt.extras.get("arc", False)):
            out[i] = "fine"
        elif m.extras.get("weave") and out[i] != "fine":
            out[i] = WEAVE_ZONE
    return out


def _segment_data(weld: dict[str, object], segment: object) -> dict[str, object]:
    segments = weld.get("segments")
    for d in segments if isinstance(segments, list) else []:
        if isinstance(d, dict) and d.get("segment") == segment:
            return d
    return {}


def arc_start_call(weld: dict[str, object], m: Move) -> str:
    """``ArcStart job, wire feed, voltage;`` with the weld data of the move's segment (job -1: none)."""
    d = _segment_data(weld, m.extras.get("segment"))
    job = float(d.get("job", -1))  # type: ignore[arg-type]
    wire = float(d.get("wire_feed_m_min", 0.0))  # type: ignore[arg-type]
    volt = float(d.get("voltage_v", 0.0))  # type: ignore[arg-type]
    return f"ArcStart {_num(job)}, {_num(wire)}, {_num(volt)};"


def _signal(weld: dict[str, object], key: str, default: str) -> str:
    sig = weld.get("signals", {})
    name = str(sig.get(key, default)) if isinstance(sig, dict) else default
    if not _RAPID_NAME.match(name):
        raise ValueError(f"weld signal {key} = {name!r} is not a RAPID identifier")
    return name


def weld_declarations(weld: dict[str, object]) -> list[str]:
    dry = weld.get("process") == "dry_run"
    return [
        "  ! Weld process (docs/welding.md). Dry run: the same program, no weld output is driven.",
        f"  CONST bool bDryRun := {'TRUE' if dry else 'FALSE'};",
        f"  CONST num nPreflow := {_num(float(weld.get('preflow_s', 0.0)))};",  # type: ignore[arg-type]
        f"  CONST num nArcTimeout := {_num(float(weld.get('arc_start_timeout_s', 2.0)))};",  # type: ignore[arg-type]
        f"  CONST num nCraterFill := {_num(float(weld.get('crater_fill_s', 0.0)))};",  # type: ignore[arg-type]
        f"  CONST num nBurnback := {_num(float(weld.get('burnback_s', 0.0)))};",  # type: ignore[arg-type]
        f"  CONST num nPostflow := {_num(float(weld.get('postflow_s', 0.0)))};",  # type: ignore[arg-type]
        "  ! the move being executed, for the fault messages (same 0-based index as the move list)",
        "  VAR num nMove := 0;",
        "  VAR bool bArcTimeout := FALSE;",
        "  VAR intnum irArcLost;",
    ]


def weld_procs(weld: dict[str, object]) -> list[str]:
    """ArcStart (pre-flow, trigger, wait for the arc within the timeout, else stop and report), ArcEnd
    (crater fill at rest, trigger off, burnback, post-flow) and the arc-lost TRAP (stop, report the move)."""
    torch, gas = _signal(weld, "do_torch", "doWeldTorch"), _signal(weld, "do_gas", "doWeldGas")
    job, wire = _signal(weld, "go_job", "goWeldJob"), _signal(weld, "ao_wire_feed", "aoWireFeed")
    volt, arc_ok = _signal(weld, "ao_voltage", "aoWeldVoltage"), _signal(weld, "di_arc_ok", "diArcEst")
    return [
        "",
        "  PROC ArcStart(num job, num wire, num volt)",
        "    IF bDryRun RETURN;",
        "    IF job >= 0 THEN",
        f"      SetGO {job}, job;",
        "    ELSE",
        f"      SetAO {wire}, wire;",
        f"      SetAO {volt}, volt;",
        "    ENDIF",
        f"    SetDO {gas}, 1;",
        "    WaitTime nPreflow;",
        f"    SetDO {torch}, 1;",
        f"    WaitDI {arc_ok}, 1\\MaxTime:=nArcTimeout\\TimeFlag:=bArcTimeout;",
        "    IF bArcTimeout THEN",
        f"      SetDO {torch}, 0;",
        f"      SetDO {gas}, 0;",
        "      ErrWrite \"smartweld: no arc\", \"no arc-established signal in time at move \" + NumToStr(nMove, 0);",
        "      EXIT;",
        "    ENDIF",
        "    CONNECT irArcLost WITH ArcLost;",
        f"    ISignalDI {arc_ok}, 0, irArcLost;",
        "  ENDPROC",
        "",
        "  PROC ArcEnd()",
        "    IF bDryRun RETURN;",
        "    IDelete irArcLost;",
        "    WaitTime nCraterFill;",
        f"    SetDO {torch}, 0;",
        "    WaitTime nBurnback;",
        "    WaitTime nPostflow;",
        f"    SetDO {gas}, 0;",
        "  ENDPROC",
        "",
        "  TRAP ArcLost",
        "    StopMove;",
        f"    SetDO {torch}, 0;",
        f"    SetDO {gas}, 0;",
        "    ErrWrite \"smartweld: arc lost\", \"the arc went out during move \" + NumToStr(nMove, 0);",
        "    EXIT;",
        "  ENDTRAP",
    ]
