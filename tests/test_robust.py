"""``pipeline.robust.median`` is ``np.median`` bit for bit, and does not import ``numpy.ma``."""

from __future__ import annotations

import subprocess
import sys
import warnings

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from smartweldd.pipeline.robust import median

floats = st.floats(min_value=-1e9, max_value=1e9, allow_nan=False, allow_infinity=False)


@settings(max_examples=300, deadline=None)
@given(st.lists(floats, min_size=1, max_size=60))
def test_equals_numpys_median_bit_for_bit(xs: list[float]) -> None:
    assert median(xs) == float(np.median(np.array(xs)))
    assert np.float64(median(xs)).tobytes() == np.float64(np.median(np.array(xs))).tobytes()


def test_nan_and_empty_as_numpy() -> None:
    assert np.isnan(median([1.0, float("nan"), 2.0]))
    assert np.isnan(median([]))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        assert np.isnan(np.median(np.array([])))  # numpy agrees (with a warning)


def test_large_random_arrays_even_and_odd() -> None:
    rng = np.random.default_rng(3)
    for n in (2, 3, 1000, 1001, 14109):
        a = rng.normal(size=n) * 37.0
        assert median(a) == float(np.median(a))


def test_does_not_import_numpy_ma() -> None:
    code = ("import sys; from smartweldd.pipeline.robust import median; median([3.0, 1.0, 2.0, 5.0]); "
            "print('numpy.ma' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
