"""The payloads of the Zenoh HMI API. These pydantic models ARE the API reference (docs/api.md is generated
from them by ``python -m smartweldd.api.docgen``).

Every payload is one JSON object labelled ``application/json;<schema>`` where ``<schema>`` is the model's
``SCHEMA`` (``smartweld.Status/1``...); the ``/1`` is the major version, bumped on any incompatible change.
Unknown keys are errors, so a misspelt field in a command fails naming the field instead of being silently
ignored: an HMI that sends ``{"confrim": true}`` must not be told "ok".

This module is pure: no I/O, no logging, no Zenoh. Times are ISO 8601 UTC; lengths mm; angles deg.
"""

from __future__ import annotations

import json
from datetime import UTC, datetime
from typing import Annotated, Any, ClassVar, Literal

from pydantic import (
    AwareDatetime,
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    model_validator,
)

from smartweldd import __version__
from smartweldd.errors import (
    BadInputError,
    InfeasibleError,
    LinkError,
    SmartweldError,
    StateError,
)
from smartweldd.movelist import FORMAT as MOVELIST_FORMAT
from smartweldd.movelist import VERSION as MOVELIST_VERSION
from smartweldd.movelist import MoveList

#: the cell states (issue 4, thesis 3.1); the daemon's state machine uses exactly these names
CellState = Literal["idle", "lead_through", "recording", "processing", "ready", "executing", "homing",
                    "fault"]
CELL_STATES: tuple[str, ...] = CellState.__args__  # type: ignore[attr-defined]

#: machine-readable error codes of :class:`ErrorInfo`
ErrorCode = Literal["invalid_request", "rejected", "bad_input", "infeasible", "link", "timeout",
                    "shutting_down", "busy", "rate_limited", "failed", "internal"]
ERROR_CODES: dict[str, str] = {
    "invalid_request": "the payload is not JSON or does not match the command's model (`field` names it)",
    "rejected": "the command does not apply in the current state (`state` names it); nothing changed",
    "bad_input": "the request is well-formed but unusable (e.g. a pattern off the table)",
    "infeasible": "the program would leave the joint range, the workspace or the speed limits",
    "link": "the controller link is down or failed",
    "timeout": "the daemon did not finish handling the command within `zenoh.command_timeout_s`",
    "shutting_down": "the daemon is stopping and takes no more commands",
    "busy": "`zenoh.max_inflight` commands are being handled; nothing was done, try again",
    "rate_limited": "this client sent this command faster than `zenoh.rate_limit_per_s`; nothing was done",
    "failed": "any other deliberate smartweldd error",
    "internal": "a bug: an unexpected exception in the daemon (logged there)",
}

Finite = Annotated[float, Field(allow_inf_nan=False)]
Vec3 = tuple[Finite, Finite, Finite]
Quat = tuple[Finite, Finite, Finite, Finite]


def utc_now() -> datetime:
    return datetime.now(UTC)


class ApiModel(BaseModel):
    """Base of every payload: frozen, unknown keys are errors, NaN/inf rejected."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    #: the Zenoh encoding schema of this payload, ``smartweld.<Name>/<major>``
    SCHEMA: ClassVar[str] = ""
    #: an example payload, validated by the tests and shown in docs/api.md
    EXAMPLE: ClassVar[dict[str, Any]] = {}

    def to_json_bytes(self) -> bytes:
        """The wire form: compact JSON, ``None`` fields kept (HMIs can rely on every key being present)."""
        return self.model_dump_json().encode("utf-8")

    @classmethod
    def from_json_bytes(cls, data: bytes | str) -> ApiModel:
        return cls.model_validate_json(data)


# --------------------------------------------------------------------------------------------------- errors

class ErrorInfo(ApiModel):
    """Why something failed: a code for programs, a reason for people."""

    code: ErrorCode = Field(description="machine-readable kind of failure, see the error code table")
    reason: str = Field(description="one sentence a person can act on")
    field: str | None = Field(default=None, description="invalid_request: the offending field, dotted "
                              "(`workpieces.1.x_mm`); null when the whole payload is wrong")
    state: str | None = Field(default=None, description="rejected: the state the cell was (and still is) in")


# ------------------------------------------------------------------------------------------------ telemetry

class Progress(ApiModel):
    """Execution progress: move ``move`` of ``moves`` (1-based, over the whole program), on workpiece
    ``workpiece`` of ``workpieces``. Published on ``<prefix>/<cell>/progress`` as each move starts."""

    SCHEMA: ClassVar[str] = "smartweld.Progress/1"
    EXAMPLE: ClassVar[dict[str, Any]] = {
        "demo_id": "20261214T050351Z", "move": 7, "moves": 24, "workpiece": 1, "workpieces": 3,
        "kind": "MoveC", "role": "weld"}

    demo_id: str | None = Field(description="the demonstration whose move list runs")
    move: int = Field(ge=1, description="the move now running, 1-based over the whole program")
    moves: int = Field(ge=1, description="number of moves in the program (all workpieces)")
    workpiece: int = Field(ge=1, description="the workpiece now welded, 1-based")
    workpieces: int = Field(ge=1, description="number of workpieces in the pattern")
    kind: Literal["MoveL", "MoveC", "MoveJ"] = Field(description="the ABB instruction of the current move")
    role: Literal["approach", "weld", "depart"] = Field(default="weld", description="what the move is for")

    @model_validator(mode="after")
    def _in_range(self) -> Progress:
        if self.move > self.moves:
            raise ValueError(f"move {self.move} is beyond moves = {self.moves}")
        if self.workpiece > self.workpieces:
            raise ValueError(f"workpiece {self.workpiece} is beyond workpieces = {self.workpieces}")
        return self

    @property
    def fraction(self) -> float:
        """Share of the program started so far, 0..1 (move ``move`` counts as begun)."""
        return self.move / self.moves


class SeamStop(ApiModel):
    """Where on the seam an arc fault stopped the robot, enough to resume there: ``move_index`` is the move
    list's (0-based, EXECUTE's ``from_index``), ``along_mm`` the straight distance from that move's start."""

    event: Literal["no_ignition", "arc_lost"] = Field(
        description="no_ignition: the arc never came at the start of a weld; arc_lost: it went out mid-seam")
    move_index: int = Field(ge=0, description="the move (0-based index into the move list's moves)")
    workpiece: int = Field(ge=0, description="that move's workpiece, as in the move list")
    along_mm: Finite = Field(ge=0, description="straight distance from the move's start point to the TCP (mm)")
    pos_mm: Vec3 = Field(description="TCP position [x, y, z] where the robot stopped (mm, robot base frame)")


class Status(ApiModel):
    """The cell's state. Published on ``<prefix>/<cell>/status`` on every change and every
    ``zenoh.status_heartbeat_s`` (the heartbeat refreshes ``stamp`` and ``age_s``; an HMI that sees no
    status for a few heartbeats should show the cell as stale; the liveliness token tells it the daemon is
    gone)."""

    SCHEMA: ClassVar[str] = "smartweld.Status/1"
    EXAMPLE: ClassVar[dict[str, Any]] = {
        "cell_id": "cell1", "version": __version__, "state": "executing",
        "since": "2026-12-14T05:03:51.120000Z", "age_s": 12.5, "stamp": "2026-12-14T05:04:03.620000Z",
        "demo_id": "20261214T050351Z", "controller_link": "up",
        "progress": Progress.EXAMPLE, "last_error": None, "has_movelist": True, "alerts": []}

    cell_id: str = Field(pattern=r"^[A-Za-z0-9_\-]+$", description="the cell, as in the key")
    version: str = Field(default=__version__, description="smartweldd version of the daemon")
    state: CellState = Field(description="the cell state (docs/state-machine.md)")
    since: AwareDatetime = Field(description="wall-clock time (UTC) the cell entered `state`, for display")
    age_s: float = Field(default=0.0, ge=0, allow_inf_nan=False,
                         description="seconds spent in `state` at `stamp`, "
                         "from the daemon's monotonic clock (immune to wall-clock steps)")
    stamp: AwareDatetime = Field(default_factory=utc_now, description="when this message was published (UTC)")
    demo_id: str | None = Field(default=None, description="the demonstration the cell works on, else null")
    controller_link: Literal["up", "down"] = Field(description="the link to the robot controller")
    progress: Progress | None = Field(default=None, description="set while executing")
    last_error: ErrorInfo | None = Field(default=None,
                                         description="the last failure (why the cell is in fault), "
                                         "kept until the next cycle starts")
    has_movelist: bool = Field(default=False, description="a move list exists (`get_movelist` returns it)")
    weld_process: Literal["none", "arc", "dry_run"] | None = Field(
        default=None, description="the weld process of the move list, which is what runs (or ran): none = "
        "the torch mock-up, arc = welding, dry_run = the same motion with the arc off; null without a move list")
    stopped_at: SeamStop | None = Field(
        default=None, description="where on the seam the last arc fault stopped the robot (null otherwise), "
        "kept until the next execution starts")
    alerts: list[str] = Field(default_factory=list, max_length=16,
                              description="what is wrong on the cell's keys, for people: another session "
                              "holding its liveliness token, a foreign publisher or queryable (docs/security.md)")


class PathPoint(ApiModel):
    """One TCP sample: seconds since the recording started, and the position (mm, robot base frame)."""

    t_s: Finite = Field(description="seconds since the recording started")
    pos_mm: Vec3 = Field(description="TCP position [x, y, z] in mm, robot base frame")


class LivePath(ApiModel):
    """The TCP path while recording, decimated to ``zenoh.path_decimation_hz``. Published on
    ``<prefix>/<cell>/path``; each message carries the points kept since the previous one, so an HMI draws the
    path by appending ``points`` while ``demo_id`` stays the same (``seq`` restarts at 0 for a new demo and
    exposes lost messages)."""

    SCHEMA: ClassVar[str] = "smartweld.LivePath/1"
    EXAMPLE: ClassVar[dict[str, Any]] = {
        "demo_id": "20261214T050351Z", "seq": 41,
        "points": [{"t_s": 4.1, "pos_mm": [512.3, -20.4, 180.2]}]}

    demo_id: str | None = Field(description="the demonstration being recorded")
    seq: int = Field(ge=0, description="message number within the demonstration, from 0")
    points: list[PathPoint] = Field(min_length=1, description="the points kept since the previous message")


# ---------------------------------------------------------------------------------------------- move list
# The move list is the documented file format of smartweldd/movelist.py, which explicitly allows (and keeps)
# extra keys; these mirror models therefore allow extras, and validation defers to MoveList.from_dict so the
# file format has exactly one parser.

class _MoveListPart(BaseModel):
    model_config = ConfigDict(extra="allow", frozen=True, allow_inf_nan=False)


class RobTargetModel(_MoveListPart):
    """A robtarget without external axes: pos (mm, base frame), orientation quaternion [w, x, y, z], confdata
    [cf1, cf4, cf6, cfx]."""

    pos_mm: Vec3
    quat_wxyz: Quat
    conf: tuple[int, int, int, int] = (0, 0, 0, 0)


class MoveModel(_MoveListPart):
    """One ABB move instruction; ``code`` is 1 MoveL, 2 MoveC, 3 MoveJ (thesis 3.2); ``via`` is MoveC only."""

    kind: Literal["MoveL", "MoveC", "MoveJ"]
    code: Literal[1, 2, 3]
    role: Literal["approach", "weld", "depart"]
    workpiece: int = Field(ge=1)
    target: RobTargetModel
    via: RobTargetModel | None = None


class ReviewEntryModel(_MoveListPart):
    """One reason to check the program before confirming it: ``move`` indexes ``moves``."""

    workpiece: int = Field(ge=1)
    move: int = Field(ge=0)
    reason: str = Field(min_length=1)


class MoveListBody(_MoveListPart):
    """The move list exactly as ``smartweldd process`` writes it (``MoveList.to_dict``)."""

    format: Literal["smartweld.movelist"]
    version: Literal[1]
    speed_mm_s: float = Field(gt=0, allow_inf_nan=False)
    direction: Literal["cw", "ccw"] | None
    home_joints_deg: tuple[Finite, Finite, Finite, Finite, Finite, Finite]
    review: list[ReviewEntryModel] = Field(
        default_factory=list, description="the confidence verdict: empty when the engine is confident, "
        "else what the operator should check before confirming (an HMI shows it with the confirm button)")
    moves: list[MoveModel] = Field(min_length=1)

    @model_validator(mode="after")
    def _valid_movelist(self) -> MoveListBody:
        try:
            MoveList.from_dict(self.model_dump(mode="json", exclude_unset=True), source="movelist")
        except BadInputError as exc:
            raise ValueError(str(exc)) from None
        return self


class MoveListMsg(ApiModel):
    """A move list, published on ``<prefix>/<cell>/movelist`` when processing produces one and returned by
    ``get_movelist``. ``movelist`` is byte-for-byte the file format, so an HMI can save it and
    ``smartweldd export-rapid`` reads it."""

    SCHEMA: ClassVar[str] = "smartweld.MoveList/1"
    EXAMPLE: ClassVar[dict[str, Any]] = {
        "demo_id": "20261214T050351Z",
        "movelist": {
            "format": MOVELIST_FORMAT, "version": MOVELIST_VERSION, "speed_mm_s": 8.2, "direction": "cw",
            "home_joints_deg": [0.0, 0.0, 30.0, 0.0, 60.0, -180.0],
            "review": [],
            "moves": [
                {"kind": "MoveJ", "code": 3, "role": "approach", "workpiece": 1,
                 "target": {"pos_mm": [520.0, 0.0, 250.0], "quat_wxyz": [0.0, 0.0, 1.0, 0.0],
                            "conf": [0, 0, -1, 0]}},
                {"kind": "MoveL", "code": 1, "role": "weld", "workpiece": 1,
                 "target": {"pos_mm": [520.0, 0.0, 200.0], "quat_wxyz": [0.0, 0.0, 1.0, 0.0],
                            "conf": [0, 0, -1, 0]}},
                {"kind": "MoveC", "code": 2, "role": "weld", "workpiece": 1,
                 "via": {"pos_mm": [534.6, 35.4, 200.0], "quat_wxyz": [0.0, 0.0, 1.0, 0.0],
                         "conf": [0, 0, -1, 0]},
                 "target": {"pos_mm": [570.0, 50.0, 200.0], "quat_wxyz": [0.0, 0.0, 1.0, 0.0],
                            "conf": [0, 0, -1, 0]}},
            ]}}

    demo_id: str | None = Field(description="the demonstration the move list was made from")
    movelist: MoveListBody = Field(description="the move list file format (smartweldd/movelist.py)")

    @classmethod
    def from_movelist(cls, movelist: MoveList | dict[str, Any], demo_id: str | None) -> MoveListMsg:
        body = movelist.to_dict() if isinstance(movelist, MoveList) else movelist
        return cls.model_validate({"demo_id": demo_id, "movelist": body})

    def movelist_dict(self) -> dict[str, Any]:
        """The move list as ``MoveList.to_dict`` gives it (extras included, nothing added)."""
        return self.movelist.model_dump(mode="json", exclude_unset=True)

    def to_movelist(self) -> MoveList:
        return MoveList.from_dict(self.movelist_dict(), source="movelist message")

    def to_json_bytes(self) -> bytes:
        # exclude_unset inside the body keeps the file format exact (no "via": null on MoveL)
        return json.dumps({"demo_id": self.demo_id, "movelist": self.movelist_dict()},
                          separators=(",", ":")).encode("utf-8")


# ----------------------------------------------------------------------------------------------- commands

class CommandRequest(ApiModel):
    """Base of the command requests; each is the payload of a get on ``<prefix>/<cell>/cmd/<NAME>``.
    An empty payload is the same as ``{}``."""

    NAME: ClassVar[str] = ""


class ExecuteRequest(CommandRequest):
    """Run the move list waiting in state ``ready`` on every workpiece of the pattern. ``confirm`` must be
    literally ``true``: the operator has looked at the move list (issue 2: nothing runs unconfirmed)."""

    NAME: ClassVar[str] = "execute"
    SCHEMA: ClassVar[str] = "smartweld.cmd.Execute/1"
    EXAMPLE: ClassVar[dict[str, Any]] = {"confirm": True}

    confirm: Literal[True] = Field(description="must be true: the operator confirmed the move list")


class AbortRequest(CommandRequest):
    """Stop the motion now (executing or homing) and go to fault with reason "aborted"."""

    NAME: ClassVar[str] = "abort"
    SCHEMA: ClassVar[str] = "smartweld.cmd.Abort/1"


class HomeRequest(CommandRequest):
    """Drive the robot to the home joints (MoveJ), e.g. to leave fault."""

    NAME: ClassVar[str] = "home"
    SCHEMA: ClassVar[str] = "smartweld.cmd.Home/1"


class DiscardRequest(CommandRequest):
    """Throw away the move list waiting in ``ready`` and go back to idle."""

    NAME: ClassVar[str] = "discard"
    SCHEMA: ClassVar[str] = "smartweld.cmd.Discard/1"


class ReprocessRequest(CommandRequest):
    """Process the last demonstration again with some pipeline parameters overridden (keys of the
    ``[pipeline]`` config section, e.g. ``fit_tol_mm``); the new move list is published when ready."""

    NAME: ClassVar[str] = "reprocess"
    SCHEMA: ClassVar[str] = "smartweld.cmd.Reprocess/1"
    EXAMPLE: ClassVar[dict[str, Any]] = {"params": {"fit_tol_mm": 0.5, "corner_min_deg": 25.0}}

    params: dict[str, Finite] = Field(default_factory=dict, description="`[pipeline]` keys to override")


class Workpiece(ApiModel):
    """Where one copy of the demonstrated seam goes, relative to the demonstrated workpiece: a shift in the
    table plane (mm, base frame) and a rotation about the vertical axis (deg)."""

    x_mm: Finite = Field(description="shift along the base x axis (mm)")
    y_mm: Finite = Field(description="shift along the base y axis (mm)")
    rz_deg: Finite = Field(description="rotation about the vertical axis (deg)")


class SetPatternRequest(CommandRequest):
    """Replace the workpiece pattern (the same shape as a ``pattern.json`` file); the first entry is usually
    the demonstrated workpiece itself, ``{x_mm: 0, y_mm: 0, rz_deg: 0}``."""

    NAME: ClassVar[str] = "set_pattern"
    SCHEMA: ClassVar[str] = "smartweld.cmd.SetPattern/1"
    EXAMPLE: ClassVar[dict[str, Any]] = {"workpieces": [
        {"x_mm": 0.0, "y_mm": 0.0, "rz_deg": 0.0}, {"x_mm": 0.0, "y_mm": 194.0, "rz_deg": -90.0}]}

    workpieces: list[Workpiece] = Field(min_length=1, max_length=100, description="one entry per workpiece")


class GetStatusRequest(CommandRequest):
    """Ask for the current Status (a late-joining HMI does not have to wait for the heartbeat)."""

    NAME: ClassVar[str] = "get_status"
    SCHEMA: ClassVar[str] = "smartweld.cmd.GetStatus/1"


class GetMovelistRequest(CommandRequest):
    """Ask for the last move list (``movelist`` is null in the reply when there is none)."""

    NAME: ClassVar[str] = "get_movelist"
    SCHEMA: ClassVar[str] = "smartweld.cmd.GetMovelist/1"


Command = (ExecuteRequest | AbortRequest | HomeRequest | DiscardRequest | ReprocessRequest | SetPatternRequest
           | GetStatusRequest | GetMovelistRequest)

#: command name -> request model, in the order docs and HMIs list them
COMMANDS: dict[str, type[CommandRequest]] = {
    m.NAME: m for m in (ExecuteRequest, AbortRequest, HomeRequest, DiscardRequest, ReprocessRequest,
                        SetPatternRequest, GetStatusRequest, GetMovelistRequest)}


# ------------------------------------------------------------------------------------------------ replies

class Reply(ApiModel):
    """The answer to a command that was accepted. ``status`` is the cell's status after the command (always
    filled by the daemon for state-changing commands and ``get_status``); ``movelist`` answers
    ``get_movelist``."""

    SCHEMA: ClassVar[str] = "smartweld.Reply/1"
    EXAMPLE: ClassVar[dict[str, Any]] = {
        "ok": True, "command": "discard", "message": "move list discarded", "status": None, "movelist": None}

    ok: Literal[True] = True
    command: str = Field(description="the command answered")
    message: str = Field(default="", description="what was done, for people")
    status: Status | None = Field(default=None, description="the status after the command")
    movelist: MoveListMsg | None = Field(default=None,
                                         description="get_movelist: the move list, or null if none")

    def to_json_bytes(self) -> bytes:
        data = json.loads(self.model_dump_json(exclude={"movelist"}))
        data["movelist"] = None if self.movelist is None else json.loads(self.movelist.to_json_bytes())
        return json.dumps(data, separators=(",", ":")).encode("utf-8")


class ErrorReply(ApiModel):
    """The answer to a command that was refused or failed; sent as a Zenoh *error* reply (``reply_err``)
    with this JSON as payload, so generic Zenoh tools see the failure too."""

    SCHEMA: ClassVar[str] = "smartweld.ErrorReply/1"
    EXAMPLE: ClassVar[dict[str, Any]] = {
        "ok": False, "command": "execute",
        "error": {"code": "rejected", "reason": "'execute' rejected in state 'idle': no move list to execute",
                  "field": None, "state": "idle"}}

    ok: Literal[False] = False
    command: str = Field(description="the command refused")
    error: ErrorInfo = Field(description="why")


#: every payload model, in the order docs/api.md lists them
PAYLOADS: tuple[type[ApiModel], ...] = (Status, Progress, LivePath, MoveListMsg, *COMMANDS.values(), Reply,
                                        ErrorReply)


# ---------------------------------------------------------------------------------------------- functions

def _loc(err: Any) -> str | None:
    parts = [str(p) for p in err.get("loc", ()) if not str(p).startswith("function-")]
    return ".".join(parts) or None


def validation_reason(exc: ValidationError) -> tuple[str, str | None]:
    """(reason, field) of the first problem in a pydantic error; ``field`` is dotted (``workpieces.0.x``)."""
    err = exc.errors(include_url=False)[0]
    field = _loc(err)
    if err["type"] == "extra_forbidden":
        return "unknown field", field
    if err["type"] == "missing":
        return "required field missing", field
    return err["msg"].removeprefix("Value error, "), field


#: nesting allowed in a command payload (the deepest model, set_pattern, needs 3)
MAX_JSON_DEPTH = 16


def json_depth(raw: str, limit: int) -> int:
    """The nesting depth of the JSON text ``raw`` (strings skipped), counted only up to ``limit + 1``: a
    linear scan that never recurses, so a 100 000-deep payload costs one pass and no RecursionError."""
    depth = deepest = 0
    in_string = escaped = False
    for ch in raw:
        if in_string:
            if escaped:
                escaped = False
            elif ch == "\\":
                escaped = True
            elif ch == '"':
                in_string = False
        elif ch == '"':
            in_string = True
        elif ch in "[{":
            depth += 1
            if depth > deepest:
                deepest = depth
                if deepest > limit:
                    return deepest
        elif ch in "]}":
            depth -= 1
    return deepest


def parse_command(name: str, payload: bytes | str | None, *, max_depth: int = MAX_JSON_DEPTH) -> CommandRequest:
    """Validate a command request. Raises BadInputError naming the field (``key``) on any problem.
    JSON nested deeper than ``max_depth`` is refused before it is parsed."""
    model = COMMANDS.get(name)
    if model is None:
        raise BadInputError(f"unknown command {name!r}; commands are {', '.join(COMMANDS)}")
    raw = payload.decode("utf-8", "replace") if isinstance(payload, bytes) else (payload or "")
    if not raw.strip():
        raw = "{}"
    if json_depth(raw, max_depth) > max_depth:
        raise BadInputError(f"{name}: payload is nested deeper than {max_depth} levels (zenoh.max_json_depth)")
    def no_constants(word: str) -> Any:  # Python's json takes NaN/Infinity; JSON (and other HMIs) do not
        raise BadInputError(f"{name}: payload is not valid JSON ({word} is not a JSON value)")

    try:
        data = json.loads(raw, parse_constant=no_constants)
    except json.JSONDecodeError as exc:
        raise BadInputError(f"{name}: payload is not valid JSON ({exc.msg} at line {exc.lineno} column "
                            f"{exc.colno})") from exc
    if not isinstance(data, dict):
        raise BadInputError(f"{name}: payload must be a JSON object, got {type(data).__name__}")
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        reason, field = validation_reason(exc)
        if name == "execute" and field == "confirm":
            reason += ' - execute needs {"confirm": true} once the operator has checked the move list'
        raise BadInputError(f"{name}: {reason}", key=field) from exc


def error_reply(command: str, exc: BaseException) -> ErrorReply:
    """Turn an exception raised while handling ``command`` into the ErrorReply an HMI gets."""
    info: ErrorInfo
    if isinstance(exc, StateError):
        info = ErrorInfo(code="rejected", reason=str(exc), state=exc.state)
    elif isinstance(exc, InfeasibleError):
        info = ErrorInfo(code="infeasible", reason=str(exc))
    elif isinstance(exc, BadInputError):
        info = ErrorInfo(code="bad_input", reason=str(exc), field=exc.key)
    elif isinstance(exc, LinkError):
        info = ErrorInfo(code="link", reason=str(exc))
    elif isinstance(exc, SmartweldError):
        info = ErrorInfo(code="failed", reason=str(exc))
    elif isinstance(exc, TimeoutError):
        info = ErrorInfo(code="timeout", reason=f"{command} did not complete in time")
    else:
        info = ErrorInfo(code="internal", reason=f"{type(exc).__name__}: {exc}")
    return ErrorReply(command=command, error=info)


def parse_reply(data: bytes | str) -> Reply | ErrorReply:
    """Parse a command's answer (either kind, told apart by ``ok``)."""
    obj = json.loads(data)
    if isinstance(obj, dict) and obj.get("ok") is False:
        return ErrorReply.model_validate(obj)
    return Reply.model_validate(obj)
