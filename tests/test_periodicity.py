"""The periodicity score of the neural detector's inputs: strides and edge cases."""

from __future__ import annotations

import numpy as np
import pytest

from probseg.segmenters.neural.inputs import periodicity


def _movement(t=900, d=3, seed=0):
    rng = np.random.default_rng(seed)
    s = np.arange(t)
    v = np.stack([np.cos(2 * np.pi * s / 37 + k) for k in range(d)], 1)
    v[: t // 3] *= 0.01  # a rest, then an oscillation
    return v + 0.05 * rng.standard_normal((t, d))


@pytest.mark.parametrize("stride", [2, 3, 7])
def test_a_stride_is_exact_on_its_grid_and_close_in_between(stride):
    v = _movement()
    full = periodicity(v, 200, (15, 150))
    coarse = periodicity(v, 200, (15, 150), stride=stride)
    grid = np.r_[np.arange(0, len(v), stride), len(v) - 1]
    np.testing.assert_array_equal(coarse[grid, 0], full[grid, 0])
    np.testing.assert_array_equal(coarse[grid, 1], full[grid, 1])
    # in between: the linear interpolation of a score averaged over 200 steps
    assert np.abs(coarse[:, 0] - full[:, 0]).mean() < 0.01
    # inside the oscillation a period is found everywhere (37 steps or a multiple)
    period = coarse[400:800, 1] * 150
    assert np.all(np.minimum(period % 37, 37 - period % 37) <= 1)


def test_stride_must_be_a_positive_integer():
    with pytest.raises(ValueError, match="stride"):
        periodicity(_movement(), 200, (15, 150), stride=0)
    # too short for the smallest lag: zeros, whatever the stride
    np.testing.assert_array_equal(periodicity(np.ones((10, 2)), 50, (15, 40), stride=3), 0.0)
