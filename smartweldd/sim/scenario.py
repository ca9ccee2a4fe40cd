"""The scripted operator of the simulated controller (thesis 3.1): button presses and the arm's joints. Pure.

The operator of the thesis teaches a seam with the two ASI buttons on the GoFa's flange:

1. **Up**: lead-through on. The operator then guides the torch from where the robot stands to the seam start.
2. **Down**: start recording; the operator leads the torch along the seam (the demonstration).
3. **Down**: stop recording.
4. **Up**: lead-through off; the daemon then sends the robot home.

:class:`Scenario` turns a demonstration (a :class:`~smartweldd.pipeline.recording.Recording`: synthetic from
``smartweldd.sim.demo``, or a recorded CSV/MCAP) into that timeline. Times are scenario seconds from its start
(the simulator scales them with its speed factor).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from smartweldd.pipeline.recording import Recording
from smartweldd.protocol.constants import Button

Array = NDArray[np.float64]


@dataclass(frozen=True)
class ButtonAction:
    t_s: float
    button: Button
    pressed: bool


@dataclass(frozen=True)
class Scenario:
    """A demonstration plus the operator's timing (s). ``press_s`` is how long a button is held."""

    recording: Recording
    start_delay_s: float = 0.5  #: from the start of the scenario to the Up press
    approach_s: float = 2.0  #: lead-through: from the robot's pose to the demonstration's first sample
    settle_s: float = 0.5  #: still at the seam start before Down
    after_s: float = 0.5  #: still at the seam end between the second Down and the second Up
    press_s: float = 0.15

    @property
    def record_start_s(self) -> float:
        """When the first Down is pressed: the demonstration's sample 0 plays from here."""
        return self.start_delay_s + self.press_s + self.approach_s + self.settle_s

    @property
    def record_end_s(self) -> float:
        t = self.recording.t_s
        return self.record_start_s + float(t[-1] - t[0])

    @property
    def duration_s(self) -> float:
        return self.record_end_s + self.after_s + 2 * self.press_s

    def actions(self) -> list[ButtonAction]:
        """The button edges in time order: Up, Down, Down, Up, each pressed then released."""
        out: list[ButtonAction] = []
        for t, b in ((self.start_delay_s, Button.UP), (self.record_start_s, Button.DOWN),
                     (self.record_end_s, Button.DOWN), (self.record_end_s + self.after_s, Button.UP)):
            out.append(ButtonAction(t, b, True))
            out.append(ButtonAction(t + self.press_s, b, False))
        return out

    def joints_at(self, t_s: float, q_rest_deg: Array) -> Array:
        """Joints (6,) at scenario time ``t_s``; before the approach the arm rests at ``q_rest_deg``."""
        rec = self.recording
        q_first = rec.q_deg[0]
        t_approach = self.start_delay_s + self.press_s
        if t_s <= t_approach:
            return np.asarray(q_rest_deg, dtype=float).copy()
        if t_s < t_approach + self.approach_s:
            s = (t_s - t_approach) / self.approach_s
            s = s * s * (3 - 2 * s)  # smoothstep: the operator starts and stops gently
            return np.asarray(q_rest_deg + s * (q_first - np.asarray(q_rest_deg)), dtype=float)
        if t_s < self.record_start_s:
            return q_first.copy()
        tr = rec.t_s[0] + (t_s - self.record_start_s)
        if tr >= rec.t_s[-1]:
            return rec.q_deg[-1].copy()
        return np.array([np.interp(tr, rec.t_s, rec.q_deg[:, j]) for j in range(6)])
