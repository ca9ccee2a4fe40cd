"""``median``: numpy's median of a 1-D array, bit for bit, without importing ``numpy.ma``. Pure.

``np.median`` checks its result for NaN through ``np.ma.isMaskedArray``, and that first touch imports
``numpy.ma`` (25-45 ms of CPU on this 2-core VM), which ``smartweldd process`` then paid inside its first
``process()`` call for nothing: no array here is masked. Issue 10 asks the command to be no slower than the
thesis baseline. The partition and the mean of the middle pair are the operations ``np.median`` does on a
1-D array, in the same order, so the result has the same bits (``tests/test_robust.py``).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike


def median(values: ArrayLike) -> float:
    """The median of ``values`` (flattened), NaN when any value is NaN or there is none, as ``np.median``."""
    a = np.asarray(values, dtype=float).ravel()
    n = a.size
    if n == 0 or np.isnan(a).any():
        return float("nan")
    h = n // 2
    if n % 2:  # the mean of the one middle value, as numpy takes it (it turns -0.0 into 0.0)
        return float(np.mean(np.partition(a, h)[h:h + 1]))
    part = np.partition(a, (h - 1, h))
    return float(np.mean(part[h - 1:h + 1]))
