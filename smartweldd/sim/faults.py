"""Fault injection for the simulated controller: what a real cell does to a daemon on a bad day.

Declarative faults are set up front in :class:`Faults`; faults at a moment the test chooses are methods of
:class:`smartweldd.sim.controller.SimController` (``drop_connections()``, ``stall(s)``, ``send_garbage(n)``).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Faults:
    #: close both sockets after this many JOINTS samples (counted over the simulator's life), once
    drop_after_samples: int | None = None
    #: send every button edge twice (same edge_no): a bouncing contact or a resent frame
    duplicate_buttons: bool = False
    #: send each button's release before its press (edge numbers swapped in order)
    reorder_buttons: bool = False
    #: refuse this move index of every upload with ACK BAD_MOVE and an ERROR frame
    refuse_move: int | None = None
    #: answer HELLO with this protocol version instead of ours (a controller with other RAPID code)
    hello_version: int | None = None
