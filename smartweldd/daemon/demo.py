"""The current demonstration: the data the recorder, the processing runner and the robot commander share."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from smartweldd.movelist import MoveList


@dataclass
class DemoState:
    """Written by the recorder (ids, samples) and the processing runner (move list); read by the rest."""

    #: the id of what the HMI sees: the demonstration, or its latest reprocess ``<base_id>-r<n>``
    demo_id: str | None = None
    #: the demonstration's own id (reprocessed move lists get ``<base_id>-r<n>``)
    base_id: str | None = None
    #: the finished recording: seconds from the first sample [N], joints in degrees [N, 6]
    t_s: np.ndarray | None = None
    q_deg: np.ndarray | None = None
    movelist: MoveList | None = None
    #: reprocesses of this demonstration so far (the ``n`` of the last ``<base_id>-r<n>``)
    reprocesses: int = 0
    #: counts accepted move lists, so auto-confirm runs each new list once
    movelist_gen: int = 0
    #: why the current cycle may not execute (it faulted, or was aborted while processing); cleared when a
    #: new processing job starts (a new recording or an operator's reprocess). Issue 12: a list made in a
    #: cycle that failed was executed without a confirmation.
    tainted: str | None = None

    def forget_recording(self) -> None:
        self.t_s = self.q_deg = None

    def discard(self) -> None:
        """Drop the waiting move list and the recording it came from (``DiscardMoveList``)."""
        self.movelist = None
        self.forget_recording()
