"""The cell state machine: everything that decides a transition lives in this file.

Pure and table-driven (the h11/wsproto design): ``CellMachine.handle(event) -> list[Action]``. No I/O, no
asyncio, no logging, no clock. The daemon feeds it events (ASI buttons and controller state from the
link, HMI commands from Zenoh, results of processing/execution/homing, faults) and carries out the
actions it returns.

``TABLE`` maps every (State, Event type) pair to either a rejection reason (a plain ``str``) or a tuple
of :class:`Branch` es tried in order; the first branch whose guard holds wins. A branch either *rejects*
(``reject`` set) or transitions to ``target`` (``None`` = stay), updates the context flags in ``sets``
and returns its actions. A rejected event raises :class:`~smartweldd.errors.StateError` with the reason
and changes nothing - not the state, not a flag. ``docs/state-machine.md`` is drawn from this table by
:mod:`smartweldd.cell.diagram`.

The operator's flow is thesis 3.1: the ASI up button turns lead-through on; the down button starts
recording and stops it; the up button turns lead-through off and the robot goes home. Unlike the thesis
GUI, processing starts at the stop-recording press (so the move list is on the HMI about 0.1 s later),
and a lead-through-off press that arrives while the pipeline is still running is remembered
(``home_pending``) and the robot homes as soon as the move list exists, so the robot never moves while
the pipeline's result is unknown.

Context flags besides the state:
- ``link_up``: the controller link is connected; nothing is sent to the robot while it is down.
- ``lead_through``: the robot is (as far as we commanded) free to be moved by hand; execution needs it
  off.
- ``has_recording`` / ``has_movelist``: a demonstration / its move list exists (reprocess / ready after
  homing).
- ``home_pending``: lead-through was turned off during processing; home when processing finishes.
- ``fault_reason``: why the cell is in ``fault`` (cleared on leaving it).

Abort is accepted in every state: it stops motion where something moves or may move (execution, homing,
fault), cancels a running recording, and is a safe no-op elsewhere. Execute is accepted only in
``ready``, with link up, lead-through off and an explicit confirmation (the daemon auto-confirms only
when ``daemon.auto_confirm`` is set: the sim config).
"""

from __future__ import annotations

import enum
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields, replace
from types import MappingProxyType
from typing import Any

from smartweldd.errors import StateError


class State(enum.Enum):
    IDLE = "idle"  #: robot at rest, no demonstration in progress
    LEAD_THROUGH = "lead_through"  #: lead-through on: the operator guides the robot, nothing recorded yet
    RECORDING = "recording"  #: lead-through on and joint samples are being written to the demo's MCAP
    PROCESSING = "processing"  #: the pipeline turns the recording into a move list (off the event loop)
    READY = "ready"  #: a checked move list waits for the operator's confirmation to execute
    EXECUTING = "executing"  #: the controller runs the uploaded move list on the workpieces
    HOMING = "homing"  #: the robot moves to its home joints
    FAULT = "fault"  #: something failed (link lost, motion/processing error); see ``fault_reason``


# ---------------------------------------------------------------------------------------------------- events
@dataclass(frozen=True)
class Event:
    """Base of all events. ``name`` is the wire/log name (snake case)."""

    name = "event"


@dataclass(frozen=True)
class UpButton(Event):
    """ASI up (convex) button pressed: toggles lead-through (thesis 3.1)."""

    name = "up_button"


@dataclass(frozen=True)
class DownButton(Event):
    """ASI down (concave) button pressed: starts/stops recording while in lead-through (thesis 3.1)."""

    name = "down_button"


@dataclass(frozen=True)
class ExecuteCmd(Event):
    """HMI: run the waiting move list. ``confirmed`` must be True (an operator said so, or auto_confirm)."""

    confirmed: bool = False
    name = "execute"


@dataclass(frozen=True)
class AbortCmd(Event):
    """HMI (or shutdown): stop whatever moves, now."""

    name = "abort"


@dataclass(frozen=True)
class HomeCmd(Event):
    """HMI: move the robot home; also how a fault is cleared once the link is up."""

    name = "home"


@dataclass(frozen=True)
class DiscardCmd(Event):
    """HMI: drop the waiting move list and its recording; also clears a fault."""

    name = "discard"


@dataclass(frozen=True)
class ReprocessCmd(Event):
    """HMI: run the pipeline again on the last recording, with parameter overrides."""

    params: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}))
    name = "reprocess"


@dataclass(frozen=True)
class ProcessingDone(Event):
    """The pipeline produced a checked move list."""

    name = "processing_done"


@dataclass(frozen=True)
class ProcessingFailed(Event):
    """The pipeline rejected the recording or found the program infeasible."""

    reason: str = "processing failed"
    name = "processing_failed"


@dataclass(frozen=True)
class ExecutionDone(Event):
    """The controller finished every move of the list."""

    name = "execution_done"


@dataclass(frozen=True)
class MotionError(Event):
    """The controller stopped with an error (RAPID error number, move index in ``reason``)."""

    reason: str = "motion error"
    name = "motion_error"


@dataclass(frozen=True)
class HomingDone(Event):
    """The controller reached home."""

    name = "homing_done"


@dataclass(frozen=True)
class ControllerLost(Event):
    """The controller link dropped or the peer went silent."""

    reason: str = "controller lost"
    name = "controller_lost"


@dataclass(frozen=True)
class ControllerConnected(Event):
    """The controller link is (re)connected and the handshake passed."""

    name = "controller_connected"


EVENTS: tuple[type[Event], ...] = (
    UpButton, DownButton, ExecuteCmd, AbortCmd, HomeCmd, DiscardCmd, ReprocessCmd, ProcessingDone,
    ProcessingFailed, ExecutionDone, MotionError, HomingDone, ControllerLost, ControllerConnected,
)
# --------------------------------------------------------------------------------------------------- actions
@dataclass(frozen=True)
class Action:
    """Base of all actions: what the daemon must do after an accepted event."""

    @classmethod
    def make(cls, event: Event) -> Action:
        return cls()

    def label(self) -> str:
        return type(self).__name__


#: in the table an action is a class (built per event with ``make``) or a fixed instance
ActionSpec = type[Action] | Action


def action_label(spec: ActionSpec) -> str:
    return spec.__name__ if isinstance(spec, type) else spec.label()


@dataclass(frozen=True)
class SetLeadThrough(Action):
    """Turn lead-through on or off (RAPID SetLeadThrough \\On / \\Off)."""

    on: bool = False

    def label(self) -> str:
        return f"LeadThrough {'on' if self.on else 'off'}"


LeadThroughOn = SetLeadThrough(on=True)
LeadThroughOff = SetLeadThrough(on=False)


@dataclass(frozen=True)
class StartRecording(Action):
    """Open a new demonstration (new demo id, new MCAP file) and keep the joint stream in it."""


@dataclass(frozen=True)
class StopRecording(Action):
    """Close the demonstration's sample stream (the MCAP stays open for the move list and diagnostics)."""


@dataclass(frozen=True)
class CancelRecording(Action):
    """Abort pressed while recording: close the demonstration, keep the file, do not process it."""


@dataclass(frozen=True)
class Process(Action):
    """Run the pipeline on the last recording; ``params`` override config.pipeline keys (reprocess)."""

    params: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}))

    @classmethod
    def make(cls, event: Event) -> Action:
        return cls(params=getattr(event, "params", MappingProxyType({})))


@dataclass(frozen=True)
class Upload(Action):
    """Send the waiting move list to the controller."""


@dataclass(frozen=True)
class Execute(Action):
    """Start the uploaded move list."""


@dataclass(frozen=True)
class Abort(Action):
    """Stop the controller's motion (execution or homing) now."""


@dataclass(frozen=True)
class Home(Action):
    """Move the robot home (J6 sign from the move list's direction, thesis 3.1)."""


@dataclass(frozen=True)
class DiscardMoveList(Action):
    """Forget the waiting move list and its recording."""


@dataclass(frozen=True)
class SetLight(Action):
    """Set the ASI light ring (a protocol Colour name, lower case); appended whenever the state changes."""

    colour: str = "white"
    blink: bool = False


@dataclass(frozen=True)
class PublishStatus(Action):
    """Publish the status; appended to every accepted event."""


#: light-ring colour (and blink) per state, so the operator at the robot sees what the cell expects;
#: blinking = waiting for something (the pipeline, the operator's confirmation, the robot to reach home)
LIGHT: Mapping[State, tuple[str, bool]] = MappingProxyType({
    State.IDLE: ("white", False), State.LEAD_THROUGH: ("blue", False), State.RECORDING: ("green", False),
    State.PROCESSING: ("blue", True), State.READY: ("green", True), State.EXECUTING: ("yellow", False),
    State.HOMING: ("yellow", True), State.FAULT: ("red", False),
})


# ---------------------------------------------------------------------------------------------------- context
@dataclass(frozen=True)
class Context:
    link_up: bool = False
    lead_through: bool = False
    has_recording: bool = False
    has_movelist: bool = False
    home_pending: bool = False
    fault_reason: str | None = None


@dataclass(frozen=True)
class Guard:
    """A named predicate over (context, event); the name is what the diagram prints."""

    label: str
    test: Callable[[Context, Event], bool]

    def __call__(self, ctx: Context, ev: Event) -> bool:
        return self.test(ctx, ev)


LINK_DOWN = Guard("link down", lambda c, e: not c.link_up)
LINK_UP = Guard("link up", lambda c, e: c.link_up)
LEAD_ON = Guard("lead-through on", lambda c, e: c.lead_through)
LEAD_OFF = Guard("lead-through off", lambda c, e: not c.lead_through)
HOME_PENDING = Guard("home pending", lambda c, e: c.home_pending)
HAS_MOVELIST = Guard("move list", lambda c, e: c.has_movelist)
NO_RECORDING = Guard("no recording", lambda c, e: not c.has_recording)
UNCONFIRMED = Guard("unconfirmed", lambda c, e: not getattr(e, "confirmed", False))


#: a branch's ``reason`` for a fault: taken from the event (``reason`` attribute) when it has one
FROM_EVENT = "<event reason>"


@dataclass(frozen=True)
class Branch:
    target: State | None = None
    actions: tuple[ActionSpec, ...] = ()
    sets: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}))
    when: Guard | None = None
    reject: str | None = None
    #: entering fault: the reason to record (FROM_EVENT = the event's own reason)
    fault: str | None = None


def _go(target: State | None, *actions: ActionSpec, when: Guard | None = None,
        fault: str | None = None, **sets: Any) -> Branch:
    return Branch(target, tuple(actions), MappingProxyType(sets), when, None, fault)


def _no(reason: str, when: Guard) -> Branch:
    return Branch(when=when, reject=reason)


S = State
_LINK = "the controller link is down"
_WAIT_PROC = "processing is running; wait for the move list"
_BUSY_EXEC = "the robot is executing; abort first"
_BUSY_HOME = "the robot is homing; wait or abort"
_FAULT_CLEAR = "the cell is in fault; clear it with home or discard from the HMI"
_NOT_EXEC = "no execution is running"
_NOT_HOME = "the robot is not homing"
_NOT_PROC = "no processing is running"
_NO_LIST = "no move list is waiting for confirmation"
_ALREADY_UP = "the controller link is already up"
_ALREADY_DOWN = "the controller link is already down"

Rule = str | tuple[Branch, ...]

#: every (state, event type) pair; a str is the reason the event is rejected in that state
TABLE: Mapping[tuple[State, type[Event]], Rule] = MappingProxyType({
    # ---- idle: robot at rest
    (S.IDLE, UpButton): (_no(_LINK, LINK_DOWN), _go(S.LEAD_THROUGH, LeadThroughOn, lead_through=True)),
    (S.IDLE, DownButton): "not in lead-through: press the up button first",
    (S.IDLE, ExecuteCmd): _NO_LIST,
    (S.IDLE, AbortCmd): (_go(None),),
    (S.IDLE, HomeCmd): (_no(_LINK, LINK_DOWN), _go(S.HOMING, LeadThroughOff, Home)),
    (S.IDLE, DiscardCmd): "nothing to discard",
    (S.IDLE, ReprocessCmd): "no recording to reprocess",
    (S.IDLE, ProcessingDone): _NOT_PROC,
    (S.IDLE, ProcessingFailed): _NOT_PROC,
    (S.IDLE, ExecutionDone): _NOT_EXEC,
    (S.IDLE, MotionError): _NOT_EXEC,
    (S.IDLE, HomingDone): _NOT_HOME,
    # nothing is in progress, so losing the link is not a fault; commands are refused until it is back
    (S.IDLE, ControllerLost): (_no(_ALREADY_DOWN, LINK_DOWN), _go(None, link_up=False)),
    (S.IDLE, ControllerConnected): (_no(_ALREADY_UP, LINK_UP), _go(None, link_up=True)),
    # ---- lead_through: the operator moves the robot by hand
    (S.LEAD_THROUGH, UpButton): (_go(S.HOMING, LeadThroughOff, Home, lead_through=False),),
    (S.LEAD_THROUGH, DownButton): (_go(S.RECORDING, StartRecording, has_recording=True, has_movelist=False),),
    (S.LEAD_THROUGH, ExecuteCmd): _NO_LIST,
    (S.LEAD_THROUGH, AbortCmd): (_go(None),),
    (S.LEAD_THROUGH, HomeCmd): "the robot is in lead-through: press the up button to end it",
    (S.LEAD_THROUGH, DiscardCmd): "nothing to discard",
    (S.LEAD_THROUGH, ReprocessCmd): "no recording to reprocess",
    (S.LEAD_THROUGH, ProcessingDone): _NOT_PROC,
    (S.LEAD_THROUGH, ProcessingFailed): _NOT_PROC,
    (S.LEAD_THROUGH, ExecutionDone): _NOT_EXEC,
    (S.LEAD_THROUGH, MotionError): _NOT_EXEC,
    (S.LEAD_THROUGH, HomingDone): _NOT_HOME,
    (S.LEAD_THROUGH, ControllerLost): (_go(S.FAULT, fault=FROM_EVENT, link_up=False, lead_through=False),),
    (S.LEAD_THROUGH, ControllerConnected): _ALREADY_UP,
    # ---- recording
    (S.RECORDING, UpButton): (  # lead-through ended without a stop press: that ends the demonstration too
        _go(S.PROCESSING, StopRecording, LeadThroughOff, Process, lead_through=False, home_pending=True),),
    (S.RECORDING, DownButton): (_go(S.PROCESSING, StopRecording, Process),),
    (S.RECORDING, ExecuteCmd): _NO_LIST,
    (S.RECORDING, AbortCmd): (_go(S.LEAD_THROUGH, CancelRecording, has_recording=False),),
    (S.RECORDING, HomeCmd): "recording in lead-through: stop with the down button, end with the up button",
    (S.RECORDING, DiscardCmd): "recording: stop it first (down button) or abort it",
    (S.RECORDING, ReprocessCmd): "recording: stop it first (down button)",
    (S.RECORDING, ProcessingDone): _NOT_PROC,
    (S.RECORDING, ProcessingFailed): _NOT_PROC,
    (S.RECORDING, ExecutionDone): _NOT_EXEC,
    (S.RECORDING, MotionError): _NOT_EXEC,
    (S.RECORDING, HomingDone): _NOT_HOME,
    (S.RECORDING, ControllerLost): (
        _go(S.FAULT, StopRecording, fault=FROM_EVENT, link_up=False, lead_through=False),),
    (S.RECORDING, ControllerConnected): _ALREADY_UP,
    # ---- processing: the pipeline runs off the event loop
    (S.PROCESSING, UpButton): (
        _no("processing after a reprocess: wait for the move list", LEAD_OFF),
        _go(None, LeadThroughOff, lead_through=False, home_pending=True),),
    (S.PROCESSING, DownButton): _WAIT_PROC,
    (S.PROCESSING, ExecuteCmd): _WAIT_PROC,
    (S.PROCESSING, AbortCmd): (_go(None),),  # nothing moves; the result still arrives and can be discarded
    (S.PROCESSING, HomeCmd): _WAIT_PROC,
    (S.PROCESSING, DiscardCmd): _WAIT_PROC,
    (S.PROCESSING, ReprocessCmd): _WAIT_PROC,
    (S.PROCESSING, ProcessingDone): (
        _go(S.HOMING, Home, when=HOME_PENDING, has_movelist=True, home_pending=False),
        _go(S.READY, has_movelist=True),),
    (S.PROCESSING, ProcessingFailed): (
        _go(S.FAULT, fault=FROM_EVENT, has_movelist=False, home_pending=False),),
    (S.PROCESSING, ExecutionDone): _NOT_EXEC,
    (S.PROCESSING, MotionError): _NOT_EXEC,
    (S.PROCESSING, HomingDone): _NOT_HOME,
    (S.PROCESSING, ControllerLost): (
        _go(S.FAULT, fault=FROM_EVENT, link_up=False, lead_through=False, home_pending=False),),
    (S.PROCESSING, ControllerConnected): _ALREADY_UP,
    # ---- ready: a move list waits for confirmation
    (S.READY, UpButton): (
        _no(_LINK, LINK_DOWN),
        _go(S.HOMING, LeadThroughOff, Home, when=LEAD_ON, lead_through=False),
        _go(S.LEAD_THROUGH, LeadThroughOn, lead_through=True),),
    (S.READY, DownButton): (  # re-demonstrate: a new recording replaces the waiting move list
        _no("not in lead-through: press the up button first", LEAD_OFF),
        _go(S.RECORDING, StartRecording, has_recording=True, has_movelist=False),),
    (S.READY, ExecuteCmd): (
        _no(_LINK, LINK_DOWN),
        _no("lead-through is on: end it with the up button first", LEAD_ON),
        _no("execution needs explicit confirmation (confirm=true)", UNCONFIRMED),
        _go(S.EXECUTING, Upload, Execute),),
    (S.READY, AbortCmd): (_go(None),),
    (S.READY, HomeCmd): (
        _no(_LINK, LINK_DOWN),
        _no("the robot is in lead-through: press the up button to end it", LEAD_ON),
        _go(S.HOMING, LeadThroughOff, Home),),
    (S.READY, DiscardCmd): (
        _go(S.LEAD_THROUGH, DiscardMoveList, when=LEAD_ON, has_movelist=False, has_recording=False),
        _go(S.IDLE, DiscardMoveList, has_movelist=False, has_recording=False),),
    (S.READY, ReprocessCmd): (_go(S.PROCESSING, Process),),
    (S.READY, ProcessingDone): _NOT_PROC,
    (S.READY, ProcessingFailed): _NOT_PROC,
    (S.READY, ExecutionDone): _NOT_EXEC,
    (S.READY, MotionError): _NOT_EXEC,
    (S.READY, HomingDone): _NOT_HOME,
    (S.READY, ControllerLost): (
        _no(_ALREADY_DOWN, LINK_DOWN),
        _go(S.FAULT, when=LEAD_ON, fault=FROM_EVENT, link_up=False, lead_through=False),
        _go(None, link_up=False),),  # the move list keeps waiting; execute is refused until the link is back
    (S.READY, ControllerConnected): (_no(_ALREADY_UP, LINK_UP), _go(None, link_up=True)),
    # ---- executing
    (S.EXECUTING, UpButton): _BUSY_EXEC,
    (S.EXECUTING, DownButton): _BUSY_EXEC,
    (S.EXECUTING, ExecuteCmd): "already executing",
    (S.EXECUTING, AbortCmd): (_go(S.READY, Abort),),  # stopped where it is; the move list stays
    (S.EXECUTING, HomeCmd): _BUSY_EXEC,
    (S.EXECUTING, DiscardCmd): _BUSY_EXEC,
    (S.EXECUTING, ReprocessCmd): _BUSY_EXEC,
    (S.EXECUTING, ProcessingDone): _NOT_PROC,
    (S.EXECUTING, ProcessingFailed): _NOT_PROC,
    (S.EXECUTING, ExecutionDone): (_go(S.HOMING, Home),),
    (S.EXECUTING, MotionError): (_go(S.FAULT, Abort, fault=FROM_EVENT),),
    (S.EXECUTING, HomingDone): _NOT_HOME,
    (S.EXECUTING, ControllerLost): (_go(S.FAULT, fault=FROM_EVENT, link_up=False),),
    (S.EXECUTING, ControllerConnected): _ALREADY_UP,
    # ---- homing
    (S.HOMING, UpButton): _BUSY_HOME,
    (S.HOMING, DownButton): _BUSY_HOME,
    (S.HOMING, ExecuteCmd): _BUSY_HOME,
    (S.HOMING, AbortCmd): (_go(S.READY, Abort, when=HAS_MOVELIST), _go(S.IDLE, Abort)),
    (S.HOMING, HomeCmd): "already homing",
    (S.HOMING, DiscardCmd): _BUSY_HOME,
    (S.HOMING, ReprocessCmd): _BUSY_HOME,
    (S.HOMING, ProcessingDone): _NOT_PROC,
    (S.HOMING, ProcessingFailed): _NOT_PROC,
    (S.HOMING, ExecutionDone): _NOT_EXEC,
    (S.HOMING, MotionError): (_go(S.FAULT, Abort, fault=FROM_EVENT),),
    (S.HOMING, HomingDone): (_go(S.READY, when=HAS_MOVELIST), _go(S.IDLE)),
    (S.HOMING, ControllerLost): (_go(S.FAULT, fault=FROM_EVENT, link_up=False),),
    (S.HOMING, ControllerConnected): _ALREADY_UP,
    # ---- fault: sticky until the operator clears it (home or discard) with the link up
    (S.FAULT, UpButton): _FAULT_CLEAR,
    (S.FAULT, DownButton): _FAULT_CLEAR,
    (S.FAULT, ExecuteCmd): _FAULT_CLEAR,
    # after a fault nobody knows whether the controller still moves (a list keeps running when only the link
    # dropped): abort is sent, never assumed, and reconnecting sends one before anything else
    (S.FAULT, AbortCmd): (_go(None, Abort),),
    (S.FAULT, HomeCmd): (_no(_LINK, LINK_DOWN), _go(S.HOMING, LeadThroughOff, Home, fault_reason=None)),
    (S.FAULT, DiscardCmd): (
        _no(_LINK, LINK_DOWN),
        _go(S.IDLE, LeadThroughOff, DiscardMoveList, fault_reason=None, has_movelist=False,
            has_recording=False),),
    (S.FAULT, ReprocessCmd): (
        _no(_LINK, LINK_DOWN), _no("no recording to reprocess", NO_RECORDING),
        _go(S.PROCESSING, Process, fault_reason=None),),
    # a result that was still running when the fault came: keep it, the fault stays
    (S.FAULT, ProcessingDone): (_go(None, has_movelist=True),),
    (S.FAULT, ProcessingFailed): (_go(None, has_movelist=False),),
    (S.FAULT, ExecutionDone): _NOT_EXEC,
    (S.FAULT, MotionError): _NOT_EXEC,
    (S.FAULT, HomingDone): _NOT_HOME,
    (S.FAULT, ControllerLost): (_no(_ALREADY_DOWN, LINK_DOWN), _go(None, link_up=False)),
    (S.FAULT, ControllerConnected): (_no(_ALREADY_UP, LINK_UP), _go(None, Abort, link_up=True)),
})

_CONTEXT_KEYS = frozenset(f.name for f in fields(Context))


def _check_table() -> None:
    """Import-time sanity: the table covers the full product and sets only known flags."""
    for s in State:
        for e in EVENTS:
            if (s, e) not in TABLE:
                raise AssertionError(f"TABLE misses ({s.name}, {e.__name__})")
    for key, rule in TABLE.items():
        if isinstance(rule, str):
            continue
        if rule[-1].when is not None:
            raise AssertionError(f"{key}: the last branch must be unguarded (else some events fall through)")
        for b in rule:
            unknown = set(b.sets) - _CONTEXT_KEYS
            if unknown:
                raise AssertionError(f"{key}: unknown context flag(s) {sorted(unknown)}")


_check_table()


class CellMachine:
    """The cell's state plus context; ``handle`` is the only way to change them."""

    def __init__(self, state: State = State.IDLE, context: Context | None = None) -> None:
        self._state = state
        self._ctx = context if context is not None else Context()

    @property
    def state(self) -> State:
        return self._state

    @property
    def context(self) -> Context:
        return self._ctx

    def branch_for(self, event: Event) -> Branch:
        """The branch that would handle ``event`` now; raises StateError if it is rejected."""
        rule = TABLE[(self._state, type(event))]
        if isinstance(rule, str):
            raise StateError(self._state.value, event.name, rule)
        for b in rule:
            if b.when is None or b.when(self._ctx, event):
                if b.reject is not None:
                    raise StateError(self._state.value, event.name, b.reject)
                return b
        raise AssertionError("unreachable: the last branch is unguarded")  # pragma: no cover

    def handle(self, event: Event) -> list[Action]:
        """Apply ``event``; return the actions to carry out, in order.

        A rejected event raises StateError and changes nothing.
        """
        b = self.branch_for(event)
        ctx = replace(self._ctx, **b.sets) if b.sets else self._ctx
        if b.fault is not None:
            reason = getattr(event, "reason", None) if b.fault == FROM_EVENT else b.fault
            ctx = replace(ctx, fault_reason=reason or event.name)
        actions = [a.make(event) if isinstance(a, type) else a for a in b.actions]
        target = self._state if b.target is None else b.target
        if target is not self._state:
            actions.append(SetLight(*LIGHT[target]))
        actions.append(PublishStatus())
        self._state, self._ctx = target, ctx
        return actions
