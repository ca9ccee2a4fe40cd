"""What the daemon measured, for tests and the benchmark."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path


@dataclass
class Metrics:
    """Monotonic seconds and counts; ``demos`` lists every MCAP file finished, in order."""

    stop_press_mono: float | None = None
    movelist_published_mono: float | None = None
    processing_s: float | None = None
    #: the pipeline's stage timings of the last move list (``ProcessResult.timings``)
    processing_timings: dict[str, float] = field(default_factory=dict)
    samples_recorded: int = 0
    rejected_events: int = 0
    demos: list[Path] = field(default_factory=list)

    @property
    def stop_to_movelist_s(self) -> float | None:
        if self.stop_press_mono is None or self.movelist_published_mono is None:
            return None
        return self.movelist_published_mono - self.stop_press_mono
