"""The numpy Savitzky-Golay used by the filter stage equals scipy's (which costs 0.6 s to import)."""

import numpy as np
import pytest
from scipy.signal import savgol_filter

from smartweldd.pipeline.filtering import savgol_quadratic


@pytest.mark.parametrize("window", [5, 7, 25, 101])
@pytest.mark.parametrize("shape", [(400,), (400, 3)])
def test_matches_scipy_interp_mode(window: int, shape: tuple[int, ...]) -> None:
    x = np.random.default_rng(window).normal(size=shape).cumsum(axis=0)
    assert np.abs(savgol_quadratic(x, window) - savgol_filter(x, window, 2, axis=0, mode="interp")).max() < 1e-9


def test_a_quadratic_passes_unchanged() -> None:
    t = np.linspace(-3, 3, 200)
    x = 2.0 + 0.5 * t - 1.5 * t**2
    assert np.allclose(savgol_quadratic(x, 31), x, atol=1e-10)
