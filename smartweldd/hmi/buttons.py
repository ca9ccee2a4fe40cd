"""Which buttons of the page apply in the cell's current state, read from the cell state machine's table.

The page must not offer what the daemon will refuse, and the rule must not be written twice: so the answer is
asked of :class:`smartweldd.cell.machine.CellMachine` itself, in the state the status reports, with the
context flags the status tells (``controller_link``, ``has_movelist``). What the status does not tell
(lead-through on or off, a recording kept) is taken as the state implies. The daemon stays the judge: a
button that is enabled here and still refused (the state moved on meanwhile) gets the daemon's reason shown
beside it. Pure: no I/O.
"""

from __future__ import annotations

from smartweldd.cell import machine as m
from smartweldd.errors import StateError

#: the page's buttons -> the machine event each one sends
BUTTON_EVENTS: dict[str, m.Event] = {
    "execute": m.ExecuteCmd(confirmed=True),
    "abort": m.AbortCmd(),
    "home": m.HomeCmd(),
    "discard": m.DiscardCmd(),
    "reprocess": m.ReprocessCmd(),
}
#: set_pattern is not a machine event; the daemon refuses it while something runs (daemon._set_pattern)
PATTERN_BUSY = ("executing", "processing", "homing")


def context_for(state: m.State, *, link_up: bool, has_movelist: bool) -> m.Context:
    """The machine context as far as a Status reveals it."""
    lead = state in (m.State.LEAD_THROUGH, m.State.RECORDING)
    # a move list or a fault after processing means a recording exists; idle/lead-through start without one
    has_recording = has_movelist or state in (m.State.RECORDING, m.State.PROCESSING, m.State.READY,
                                              m.State.FAULT)
    return m.Context(link_up=link_up, lead_through=lead, has_recording=has_recording,
                     has_movelist=has_movelist)


def button_states(state: str, *, link_up: bool, has_movelist: bool) -> dict[str, str | None]:
    """Button name -> None when it applies now, else the machine's reason why not (the page's tooltip).

    Abort is always enabled: it is the operator's stop and the machine accepts it in every state.
    """
    st = m.State(state)
    machine = m.CellMachine(st, context_for(st, link_up=link_up, has_movelist=has_movelist))
    out: dict[str, str | None] = {}
    for name, event in BUTTON_EVENTS.items():
        try:
            machine.branch_for(event)
            out[name] = None
        except StateError as exc:
            out[name] = exc.reason
    out["abort"] = None
    out["set_pattern"] = f"cannot change the pattern while {state}" if state in PATTERN_BUSY else None
    return out
