"""The recording's joint samples in one growing numpy buffer (issue 15).

Per-sample Python objects (a float for t, a tuple of six floats for q) cost about 360 bytes a sample: a 10 min
recording at 250 Hz grew the daemon by 5.4 MB/min to a 577 MB peak. Here a sample is 56 bytes (7 float64) in
two arrays that double when full, so appending is O(1) amortised and the largest copy (at 150 000 samples,
8 MB) takes a few ms on the event loop.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


class SampleBuffer:
    """Append ``(t_s, q_deg[6])``; :meth:`arrays` gives copies ``t`` (N,) and ``q`` (N, 6) sized to fit."""

    def __init__(self, capacity: int = 4096) -> None:
        self._capacity0 = capacity
        self._t = np.empty(capacity)
        self._q = np.empty((capacity, 6))
        self._n = 0

    def __len__(self) -> int:
        return self._n

    @property
    def last_t(self) -> float | None:
        return float(self._t[self._n - 1]) if self._n else None

    def append(self, t_s: float, q_deg: Sequence[float]) -> None:
        if self._n == len(self._t):
            self._grow()
        self._t[self._n] = t_s
        self._q[self._n] = q_deg
        self._n += 1

    def _grow(self) -> None:
        cap = 2 * len(self._t)
        t, q = np.empty(cap), np.empty((cap, 6))
        t[: self._n], q[: self._n] = self._t[: self._n], self._q[: self._n]
        self._t, self._q = t, q

    def arrays(self) -> tuple[Array, Array]:
        return self._t[: self._n].copy(), self._q[: self._n].copy()

    def take(self) -> tuple[Array, Array]:
        """The samples as ``t`` (N,) and ``q`` (N, 6), and the buffer empty again, without copying them.

        The arrays are shrunk to fit in place (``ndarray.resize``: a ``realloc``, which for a buffer this large
        is an ``mremap``, not a copy): at the stop press of a 10 min recording at 250 Hz, copying 8.4 MB into
        fresh pages took 6-20 ms of the event loop. No view of the buffers ever leaves this class (``since``
        copies), so nothing can see them move."""
        t, q, n = self._t, self._q, self._n
        self._t, self._q, self._n = np.empty(self._capacity0), np.empty((self._capacity0, 6)), 0
        t.resize(n, refcheck=False)
        q.resize((n, 6), refcheck=False)
        return t, q

    def since(self, n: int) -> tuple[Array, Array]:
        """Copies of the samples after the first ``n`` (what the incremental pipeline has not had yet)."""
        return self._t[n: self._n].copy(), self._q[n: self._n].copy()

    def clear(self) -> None:
        """Empty, and give back a large buffer's memory (the next recording starts small again)."""
        self._t, self._q, self._n = np.empty(self._capacity0), np.empty((self._capacity0, 6)), 0

    @property
    def nbytes(self) -> int:
        return int(self._t.nbytes + self._q.nbytes)
