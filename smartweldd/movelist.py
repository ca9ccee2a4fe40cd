"""The move list: the program smartweldd produces, sends to the controller and writes as JSON.

Types are named like their RAPID counterparts (robtarget, confdata). Positions are mm in the robot base frame,
quaternions scalar-first ``[w, x, y, z]`` as in ABB. The JSON shape is fixed because other tools parse it::

    {"format": "smartweld.movelist", "version": 1, "speed_mm_s": 8.2, "direction": "cw" | "ccw" | null,
     "home_joints_deg": [6 floats],
     "review": [{"workpiece": 1, "move": 5, "reason": "..."}, ...],
     "moves": [{"kind": "MoveJ" | "MoveL" | "MoveC", "code": 3 | 1 | 2, "role": "approach" | "weld" | "depart",
                "workpiece": 1, "target": {"pos_mm": [x, y, z], "quat_wxyz": [w, x, y, z],
                "conf": [cf1, cf4, cf6, cfx]}, "via": {...same, MoveC only}}, ...]}

Codes 1, 2, 3 are MoveL, MoveC, MoveJ (thesis 3.2). Extra keys are allowed and preserved in ``extras``.
``review`` is the confidence verdict: empty when the engine is confident, otherwise the moves (indices into
``moves``) an operator should check before confirming, and why. A file without it reads as an empty review.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from smartweldd.errors import BadInputError

FORMAT = "smartweld.movelist"
VERSION = 1
Kind = Literal["MoveL", "MoveC", "MoveJ"]
Role = Literal["approach", "weld", "depart"]
CODES: dict[str, int] = {"MoveL": 1, "MoveC": 2, "MoveJ": 3}
KINDS: dict[int, str] = {v: k for k, v in CODES.items()}


@dataclass(frozen=True)
class RobTarget:
    """RAPID robtarget without external axes (sent as 9E9): pos (mm), orient [w,x,y,z], confdata."""

    pos_mm: tuple[float, float, float]
    quat_wxyz: tuple[float, float, float, float]
    conf: tuple[int, int, int, int] = (0, 0, 0, 0)

    def to_dict(self) -> dict[str, Any]:
        return {"pos_mm": [float(x) for x in self.pos_mm], "quat_wxyz": [float(x) for x in self.quat_wxyz],
                "conf": [int(c) for c in self.conf]}

    @staticmethod
    def from_dict(d: Any, where: str) -> RobTarget:
        if not isinstance(d, dict):
            raise BadInputError(f"{where} must be an object")
        try:
            pos = tuple(float(x) for x in d["pos_mm"])
            quat = tuple(float(x) for x in d["quat_wxyz"])
            conf = tuple(int(c) for c in d.get("conf", (0, 0, 0, 0)))
        except KeyError as exc:
            raise BadInputError(f"{where} is missing {exc.args[0]!r}") from exc
        except (TypeError, ValueError) as exc:
            raise BadInputError(f"{where} holds a non-number: {exc}") from exc
        if len(pos) != 3 or len(quat) != 4 or len(conf) != 4:
            raise BadInputError(f"{where}: pos_mm needs 3 numbers, quat_wxyz 4, conf 4")
        if not all(math.isfinite(x) for x in (*pos, *quat)):
            raise BadInputError(f"{where} holds NaN or infinity")
        nq = math.sqrt(sum(x * x for x in quat))
        if abs(nq - 1.0) > 1e-3:
            raise BadInputError(f"{where}: quat_wxyz is not a unit quaternion (norm {nq:.4f})")
        return RobTarget(pos, quat, conf)


@dataclass(frozen=True)
class Move:
    kind: Kind
    role: Role
    workpiece: int
    target: RobTarget
    via: RobTarget | None = None
    extras: dict[str, Any] = field(default_factory=dict, compare=False, hash=False)

    @property
    def code(self) -> int:
        return CODES[self.kind]

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = dict(self.extras)
        d.update({"kind": self.kind, "code": self.code, "role": self.role, "workpiece": int(self.workpiece),
                  "target": self.target.to_dict()})
        if self.via is not None:
            d["via"] = self.via.to_dict()
        return d


@dataclass(frozen=True)
class ReviewEntry:
    """One reason for the operator to check the program before confirming it (the confidence verdict).

    ``move`` indexes ``MoveList.moves`` (the first weld move drawing the doubtful segment) on ``workpiece``.
    """

    workpiece: int
    move: int
    reason: str

    def to_dict(self) -> dict[str, Any]:
        return {"workpiece": int(self.workpiece), "move": int(self.move), "reason": self.reason}

    def line(self) -> str:
        """The one-line form ``smartweldd process`` prints and ``smartweldd watch`` shows."""
        return f"review: workpiece {self.workpiece} move {self.move}: {self.reason}"


@dataclass(frozen=True)
class MoveList:
    speed_mm_s: float
    direction: Literal["cw", "ccw"] | None
    home_joints_deg: tuple[float, ...]
    moves: tuple[Move, ...]
    extras: dict[str, Any] = field(default_factory=dict, compare=False, hash=False)
    #: the confidence verdict: empty when the engine is confident (issue 8); never blocks execution by itself
    review: tuple[ReviewEntry, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = dict(self.extras)
        d.update({"format": FORMAT, "version": VERSION, "speed_mm_s": float(self.speed_mm_s),
                  "direction": self.direction, "home_joints_deg": [float(x) for x in self.home_joints_deg],
                  "review": [r.to_dict() for r in self.review],
                  "moves": [m.to_dict() for m in self.moves]})
        return d

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=1)

    @property
    def workpieces(self) -> list[int]:
        seen: list[int] = []
        for m in self.moves:
            if m.workpiece not in seen:
                seen.append(m.workpiece)
        return seen

    @staticmethod
    def from_dict(d: Any, *, source: str = "<movelist>") -> MoveList:
        """Parse and validate; raises BadInputError naming the file and the move."""
        try:
            return _parse(d)
        except BadInputError as exc:
            raise BadInputError(exc.message, path=source) from exc

    @staticmethod
    def load(path: str | Path) -> MoveList:
        p = Path(path)
        try:
            data = json.loads(p.read_text(encoding="utf-8"))
        except OSError as exc:
            raise BadInputError(f"cannot read move list: {exc.strerror}", path=str(p)) from exc
        except json.JSONDecodeError as exc:
            raise BadInputError(f"not valid JSON: {exc.msg}", path=str(p), line=exc.lineno) from exc
        return MoveList.from_dict(data, source=str(p))


def _parse(d: Any) -> MoveList:
    if not isinstance(d, dict):
        raise BadInputError("a move list must be a JSON object")
    if d.get("format") != FORMAT:
        raise BadInputError(f"format must be {FORMAT!r}", key="format")
    if d.get("version") != VERSION:
        raise BadInputError(f"unsupported version {d.get('version')!r}, expected {VERSION}", key="version")
    try:
        speed = float(d["speed_mm_s"])
    except (KeyError, TypeError, ValueError) as exc:
        raise BadInputError("speed_mm_s must be a number", key="speed_mm_s") from exc
    if not (math.isfinite(speed) and speed > 0):
        raise BadInputError(f"speed_mm_s must be positive, got {speed}", key="speed_mm_s")
    direction = d.get("direction")
    if direction not in ("cw", "ccw", None):
        raise BadInputError("direction must be 'cw', 'ccw' or null", key="direction")
    home = d.get("home_joints_deg")
    if not (isinstance(home, list) and len(home) == 6):
        raise BadInputError("home_joints_deg must hold 6 numbers", key="home_joints_deg")
    raw_moves = d.get("moves")
    if not isinstance(raw_moves, list) or not raw_moves:
        raise BadInputError("moves must be a non-empty list", key="moves")
    moves = []
    known = {"kind", "code", "role", "workpiece", "target", "via"}
    for i, m in enumerate(raw_moves):
        where = f"move {i}"
        if not isinstance(m, dict):
            raise BadInputError(f"{where} must be an object")
        kind = m.get("kind")
        if kind not in CODES:
            raise BadInputError(f"{where}: kind must be MoveL, MoveC or MoveJ, got {kind!r}")
        if "code" in m and m["code"] != CODES[kind]:
            raise BadInputError(f"{where}: code {m['code']!r} does not match kind {kind} ({CODES[kind]})")
        role = m.get("role", "weld")
        if role not in ("approach", "weld", "depart"):
            raise BadInputError(f"{where}: role must be approach, weld or depart, got {role!r}")
        target = RobTarget.from_dict(m.get("target"), f"{where} target")
        via = None
        if kind == "MoveC":
            via = RobTarget.from_dict(m.get("via"), f"{where} via")
        wp = m.get("workpiece", 1)
        if not isinstance(wp, int) or wp < 1:
            raise BadInputError(f"{where}: workpiece must be a positive integer")
        moves.append(Move(kind, role, wp, target, via, {k: v for k, v in m.items() if k not in known}))
    review = _parse_review(d.get("review", []), len(moves))
    extras = {k: v for k, v in d.items()
              if k not in {"format", "version", "speed_mm_s", "direction", "home_joints_deg", "moves", "review"}}
    return MoveList(speed, direction, tuple(float(x) for x in home), tuple(moves), extras, review)


def _parse_review(raw: Any, n_moves: int) -> tuple[ReviewEntry, ...]:
    if not isinstance(raw, list):
        raise BadInputError("review must be a list", key="review")
    out = []
    for i, r in enumerate(raw):
        where = f"review entry {i}"
        if not isinstance(r, dict) or set(r) != {"workpiece", "move", "reason"}:
            raise BadInputError(f"{where} must be an object with workpiece, move and reason", key="review")
        wp, mv, why = r["workpiece"], r["move"], r["reason"]
        if not (isinstance(wp, int) and wp >= 1 and isinstance(mv, int) and 0 <= mv < n_moves
                and isinstance(why, str) and why):
            raise BadInputError(f"{where}: workpiece >= 1, move an index into moves, reason a text",
                                key="review")
        out.append(ReviewEntry(wp, mv, why))
    return tuple(out)
