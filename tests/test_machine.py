"""The cell state machine: every (state, event) pair, guards, the thesis 3.1 flow, the generated docs."""

from __future__ import annotations

import itertools
from dataclasses import fields, replace
from pathlib import Path

import pytest

from smartweldd.cell import diagram
from smartweldd.cell.machine import (
    EVENTS,
    LIGHT,
    TABLE,
    Abort,
    AbortCmd,
    CancelRecording,
    CellMachine,
    Context,
    ControllerConnected,
    ControllerLost,
    DiscardCmd,
    DownButton,
    Event,
    Execute,
    ExecuteCmd,
    ExecutionDone,
    Home,
    HomeCmd,
    HomingDone,
    MotionError,
    Process,
    ProcessingDone,
    ProcessingFailed,
    PublishStatus,
    ReprocessCmd,
    SetLeadThrough,
    SetLight,
    StartRecording,
    State,
    StopRecording,
    UpButton,
    Upload,
)
from smartweldd.errors import StateError

S = State
REPO = Path(__file__).resolve().parents[1]

#: the context each state normally has when it is reached along the thesis flow
TYPICAL: dict[State, Context] = {
    S.IDLE: Context(link_up=True),
    S.LEAD_THROUGH: Context(link_up=True, lead_through=True),
    S.RECORDING: Context(link_up=True, lead_through=True, has_recording=True),
    S.PROCESSING: Context(link_up=True, lead_through=True, has_recording=True),
    S.READY: Context(link_up=True, has_recording=True, has_movelist=True),
    S.EXECUTING: Context(link_up=True, has_recording=True, has_movelist=True),
    S.HOMING: Context(link_up=True, has_recording=True, has_movelist=True),
    S.FAULT: Context(link_up=True, has_recording=True, fault_reason="controller lost"),
}

#: one instance per event type (execute confirmed; the unconfirmed case has its own test)
SAMPLE: dict[type[Event], Event] = {
    UpButton: UpButton(), DownButton: DownButton(), ExecuteCmd: ExecuteCmd(confirmed=True),
    AbortCmd: AbortCmd(), HomeCmd: HomeCmd(), DiscardCmd: DiscardCmd(), ReprocessCmd: ReprocessCmd(),
    ProcessingDone: ProcessingDone(), ProcessingFailed: ProcessingFailed("no movement"),
    ExecutionDone: ExecutionDone(), MotionError: MotionError("50050 at move 7"), HomingDone: HomingDone(),
    ControllerLost: ControllerLost("peer silent for 2.0 s"), ControllerConnected: ControllerConnected(),
}

#: written out by hand (not read from TABLE): the target of every pair accepted in the typical context;
#: every pair not listed must be rejected
ACCEPTED: dict[tuple[State, type[Event]], State] = {
    (S.IDLE, UpButton): S.LEAD_THROUGH, (S.IDLE, AbortCmd): S.IDLE, (S.IDLE, HomeCmd): S.HOMING,
    (S.IDLE, ControllerLost): S.IDLE,
    (S.LEAD_THROUGH, UpButton): S.HOMING, (S.LEAD_THROUGH, DownButton): S.RECORDING,
    (S.LEAD_THROUGH, AbortCmd): S.LEAD_THROUGH, (S.LEAD_THROUGH, ControllerLost): S.FAULT,
    (S.RECORDING, UpButton): S.PROCESSING, (S.RECORDING, DownButton): S.PROCESSING,
    (S.RECORDING, AbortCmd): S.LEAD_THROUGH, (S.RECORDING, ControllerLost): S.FAULT,
    (S.PROCESSING, UpButton): S.PROCESSING, (S.PROCESSING, AbortCmd): S.PROCESSING,
    (S.PROCESSING, ProcessingDone): S.READY, (S.PROCESSING, ProcessingFailed): S.FAULT,
    (S.PROCESSING, ControllerLost): S.FAULT,
    (S.READY, UpButton): S.LEAD_THROUGH, (S.READY, ExecuteCmd): S.EXECUTING, (S.READY, AbortCmd): S.READY,
    (S.READY, HomeCmd): S.HOMING, (S.READY, DiscardCmd): S.IDLE, (S.READY, ReprocessCmd): S.PROCESSING,
    (S.READY, ControllerLost): S.READY,
    (S.EXECUTING, AbortCmd): S.READY, (S.EXECUTING, ExecutionDone): S.HOMING,
    (S.EXECUTING, MotionError): S.FAULT, (S.EXECUTING, ControllerLost): S.FAULT,
    (S.HOMING, AbortCmd): S.READY, (S.HOMING, MotionError): S.FAULT, (S.HOMING, HomingDone): S.READY,
    (S.HOMING, ControllerLost): S.FAULT,
    (S.FAULT, AbortCmd): S.FAULT, (S.FAULT, HomeCmd): S.HOMING, (S.FAULT, DiscardCmd): S.IDLE,
    (S.FAULT, ReprocessCmd): S.PROCESSING, (S.FAULT, ProcessingDone): S.FAULT,
    (S.FAULT, ProcessingFailed): S.FAULT, (S.FAULT, ControllerLost): S.FAULT,
}

ROBOT_ACTIONS = (SetLeadThrough, Upload, Execute, Home)


def test_table_covers_every_pair_and_samples_every_event() -> None:
    assert set(TABLE) == set(itertools.product(State, EVENTS))
    assert set(SAMPLE) == set(EVENTS)


@pytest.mark.parametrize(("state", "event_type"), list(itertools.product(State, EVENTS)),
                         ids=lambda x: x.value if isinstance(x, State) else x.__name__)
def test_every_pair(state: State, event_type: type[Event]) -> None:
    m = CellMachine(state, TYPICAL[state])
    expected = ACCEPTED.get((state, event_type))
    if expected is None:
        with pytest.raises(StateError) as ei:
            m.handle(SAMPLE[event_type])
        err = ei.value
        assert err.state == state.value and err.event == event_type.name
        assert len(err.reason) > 10, "a rejection must say why"
        assert state.value in str(err) and event_type.name in str(err)
        assert m.state is state and m.context == TYPICAL[state], "a rejected event must change nothing"
        return
    actions = m.handle(SAMPLE[event_type])
    assert m.state is expected
    assert isinstance(actions[-1], PublishStatus)
    lights = [a for a in actions if isinstance(a, SetLight)]
    if expected is state:
        assert lights == []
    else:
        assert lights == [SetLight(*LIGHT[expected])]
    if expected is S.FAULT and state is not S.FAULT:
        assert m.context.fault_reason == SAMPLE[event_type].reason  # type: ignore[attr-defined]
    if state is S.FAULT and expected is not S.FAULT:
        assert m.context.fault_reason is None


def _all_contexts() -> list[Context]:
    flags = [f.name for f in fields(Context) if f.name != "fault_reason"]
    return [Context(**dict(zip(flags, bits, strict=True)), fault_reason="x")
            for bits in itertools.product([False, True], repeat=len(flags))]


@pytest.mark.parametrize("state", list(State), ids=lambda s: s.value)
def test_abort_is_accepted_in_every_state_and_context(state: State) -> None:
    for ctx in _all_contexts():
        m = CellMachine(state, ctx)
        actions = m.handle(AbortCmd())
        moving = state in (S.EXECUTING, S.HOMING, S.FAULT)  # in fault the robot may still be moving
        assert any(isinstance(a, Abort) for a in actions) == moving
        assert not any(isinstance(a, (Upload, Execute, Home, StartRecording)) for a in actions)


@pytest.mark.parametrize("state", [S.IDLE, S.READY, S.FAULT], ids=lambda s: s.value)
def test_nothing_is_sent_to_the_robot_while_the_link_is_down(state: State) -> None:
    # the only states that can be in with the link down (every other state faults when it drops)
    for ctx, ev_type in itertools.product(_all_contexts(), EVENTS):
        if ctx.link_up or ev_type is AbortCmd:
            continue
        m = CellMachine(state, ctx)
        try:
            actions = m.handle(SAMPLE[ev_type])
        except StateError:
            continue
        assert not any(isinstance(a, ROBOT_ACTIONS) for a in actions), (state, ev_type, actions)


def test_rejections_change_nothing_in_any_context() -> None:
    for state, ctx, ev_type in itertools.product(State, _all_contexts(), EVENTS):
        m = CellMachine(state, ctx)
        try:
            m.handle(SAMPLE[ev_type])
        except StateError:
            assert (m.state, m.context) == (state, ctx)


def test_execute_needs_confirmation_lead_through_off_and_the_link() -> None:
    ready = TYPICAL[S.READY]
    cases = [
        (ExecuteCmd(confirmed=False), ready, "confirmation"),
        (ExecuteCmd(confirmed=True), replace(ready, lead_through=True), "lead-through"),
        (ExecuteCmd(confirmed=True), replace(ready, link_up=False), "link"),
    ]
    for ev, ctx, word in cases:
        m = CellMachine(S.READY, ctx)
        with pytest.raises(StateError, match=word):
            m.handle(ev)
        assert m.state is S.READY
    m = CellMachine(S.READY, ready)
    assert m.handle(ExecuteCmd(confirmed=True))[:2] == [Upload(), Execute()]


def test_thesis_flow_with_lead_through_off_during_processing() -> None:
    m = CellMachine(S.IDLE, Context())
    with pytest.raises(StateError, match="link"):
        m.handle(UpButton())
    m.handle(ControllerConnected())
    assert m.handle(UpButton())[0] == SetLeadThrough(on=True)
    assert m.handle(DownButton())[0] == StartRecording()
    acts = m.handle(DownButton())
    assert acts[:2] == [StopRecording(), Process()]
    assert m.state is S.PROCESSING
    # the operator ends lead-through before the pipeline is done: the robot holds, homes after
    acts = m.handle(UpButton())
    assert acts[0] == SetLeadThrough(on=False) and not any(isinstance(a, Home) for a in acts)
    assert m.context.home_pending
    acts = m.handle(ProcessingDone())
    assert m.state is S.HOMING and acts[0] == Home()
    m.handle(HomingDone())
    assert m.state is S.READY and not m.context.lead_through
    m.handle(ExecuteCmd(confirmed=True))
    m.handle(ExecutionDone())
    assert m.state is S.HOMING
    m.handle(HomingDone())
    assert m.state is S.READY and m.context.has_movelist  # ready for the next batch of workpieces


def test_thesis_flow_with_lead_through_off_after_processing() -> None:
    m = CellMachine(S.IDLE, Context(link_up=True))
    for ev in (UpButton(), DownButton(), DownButton(), ProcessingDone()):
        m.handle(ev)
    assert m.state is S.READY and m.context.lead_through
    with pytest.raises(StateError, match="lead-through"):
        m.handle(ExecuteCmd(confirmed=True))
    acts = m.handle(UpButton())
    assert m.state is S.HOMING and acts[:2] == [SetLeadThrough(on=False), Home()]


def test_reprocess_passes_parameters() -> None:
    m = CellMachine(S.READY, TYPICAL[S.READY])
    acts = m.handle(ReprocessCmd(params={"fit_tol_mm": 0.5}))
    assert isinstance(acts[0], Process) and dict(acts[0].params) == {"fit_tol_mm": 0.5}


def test_controller_lost_while_recording_then_recover() -> None:
    m = CellMachine(S.RECORDING, TYPICAL[S.RECORDING])
    acts = m.handle(ControllerLost("peer silent for 2.0 s"))
    assert acts[0] == StopRecording()
    assert m.state is S.FAULT and m.context.fault_reason == "peer silent for 2.0 s"
    assert not m.context.link_up
    with pytest.raises(StateError, match="link"):
        m.handle(HomeCmd())
    assert m.handle(ControllerConnected())[0] == Abort()  # first make sure nothing still moves
    assert m.state is S.FAULT and m.context.link_up and m.context.fault_reason
    acts = m.handle(HomeCmd())
    assert m.state is S.HOMING and m.context.fault_reason is None and Home() in acts
    m.handle(HomingDone())
    assert m.state is S.IDLE


def test_motion_error_aborts_and_faults() -> None:
    m = CellMachine(S.EXECUTING, TYPICAL[S.EXECUTING])
    acts = m.handle(MotionError("joint limit J6 at move 12"))
    assert acts[0] == Abort() and m.state is S.FAULT and "move 12" in (m.context.fault_reason or "")


def test_abort_while_recording_cancels_without_processing() -> None:
    m = CellMachine(S.RECORDING, TYPICAL[S.RECORDING])
    acts = m.handle(AbortCmd())
    assert acts[0] == CancelRecording() and not any(isinstance(a, Process) for a in acts)
    assert m.state is S.LEAD_THROUGH


def test_committed_diagram_matches_the_table() -> None:
    committed = (REPO / "docs" / "state-machine.md").read_text(encoding="utf-8")
    assert committed == diagram.render(), "regenerate with: python -m smartweldd.cell.diagram"
    # every state-changing branch is drawn
    assert "processing --> ready: processing_done" in committed
    assert "ready --> executing: execute / Upload, Execute" in committed
