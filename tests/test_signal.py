"""probseg.signal.movement_dt: the scale of the movement against closed forms."""

import numpy as np
import pytest

from probseg.signal import (
    MOVEMENT_POWER,
    MOVEMENT_SAFETY,
    MOVEMENT_SEGMENT_SAMPLES,
    movement_dt,
)

DT = 0.01
N = 20_000  # 200 s: frequency bins of 0.005 Hz, so a line sits within a few bins


def sines(freqs, amps, n=N, dt=DT, phase=0.3):
    t = np.arange(n) * dt
    return sum(a * np.sin(2 * np.pi * f * t + phase) for f, a in zip(freqs, amps, strict=True))


def near(f0, n=N, dt=DT, safety=MOVEMENT_SAFETY):
    """The rule without its bounds, Nyquist at ``safety`` times ``f0``, within two
    frequency bins (the Hann window spreads a line over one bin either side)."""
    return pytest.approx(1.0 / (2 * safety * f0), rel=2.0 / (n * dt * f0))


def test_constants_are_the_documented_ones():
    assert (MOVEMENT_POWER, MOVEMENT_SAFETY, MOVEMENT_SEGMENT_SAMPLES) == (0.95, 2.0, 40)


def test_one_sinusoid_gives_four_samples_per_period():
    for f0 in (0.5, 2.0, 5.0):
        x = sines([f0], [1.0])[:, None]
        # the Hann window spreads the line over +-1 bin of 1 / (N dt) = 0.005 Hz
        assert movement_dt([x], DT) == near(f0)


def test_sum_of_sinusoids_follows_the_share_of_velocity_power():
    # velocity power of a sin(2 pi f t) is proportional to (a f)^2: the 5 Hz line
    # holds (0.1 * 5)^2 / (1 + 0.25) = 20 % of it, more than 1 - 0.95
    x = sines([1.0, 5.0], [1.0, 0.1])[:, None]
    assert movement_dt([x], DT) == near(5.0)
    # with a 0.02 amplitude it holds (0.02 * 5)^2 / 1.01 = 1 %: below the 5 % left out
    x = sines([1.0, 5.0], [1.0, 0.02])[:, None]
    assert movement_dt([x], DT) == near(1.0)
    # ... unless 99.5 % of the power must lie below f_q
    assert movement_dt([x], DT, power=0.995) == near(5.0)
    # a safety factor of 1 puts the Nyquist frequency on the line itself
    assert movement_dt([x], DT, safety=1.0) == near(1.0, safety=1.0)


def test_columns_count_once_whatever_their_units():
    slow = sines([1.0], [1.0])
    fast = sines([4.0], [1.0], phase=1.0)
    x = np.stack([slow, fast], axis=1)
    # each column's spectrum is normalised: the 4 Hz column holds half the power
    assert movement_dt([x], DT) == near(4.0)
    assert movement_dt([x * [1000.0, 0.001]], DT) == movement_dt([x], DT)


def test_trajectories_are_pooled_by_length():
    a = sines([1.0], [1.0])[:, None]
    b = sines([3.0], [1.0], n=N // 2)[:, None]
    # b holds a third of the pooled power, so f_q is its line
    assert movement_dt([a, b], DT) == near(3.0, n=N // 2)
    # a trajectory of 400 samples holds 2 % of it: a's line
    short = b[:400]
    assert movement_dt([a, short], DT, segment_samples=1) == near(1.0)
    assert movement_dt([short], DT, segment_samples=1) == near(3.0, n=400)


def test_white_noise_keeps_the_data_rate():
    # the velocity power of white positions grows as sin^2(pi f dt): its 95 %
    # point is at 0.96 of the Nyquist frequency, finer than the data
    x = np.random.default_rng(0).standard_normal((N, 3))
    assert movement_dt([x], DT) == DT


def test_nothing_moving_keeps_the_data_rate():
    const = np.full((500, 2), 3.0)
    ramp = np.outer(np.arange(500) * DT, [1.0, -2.0]) + 7.0
    assert movement_dt([const], DT) == DT
    assert movement_dt([ramp], DT) == DT
    assert movement_dt([const[:3]], DT) == DT  # too short to say anything


def test_without_dt_the_answer_is_in_samples():
    x = sines([1 / 50], [1.0], dt=1.0)[:, None]  # a period of 50 samples
    assert movement_dt([x]) == near(1 / 50, dt=1.0)
    assert movement_dt([x], None) == movement_dt([x], 1.0)


def test_segments_and_trajectories_keep_enough_samples():
    x = sines([0.25], [1.0])[:, None]  # slow: the rule alone says 1 s
    assert movement_dt([x], DT) == near(0.25)
    # median segment 400 samples = 4 s: at most 4 s / 40 = 0.1 s
    b = np.arange(400, N, 400)
    assert movement_dt([x], DT, [b]) == pytest.approx(0.1)
    assert movement_dt([x], DT, [b], segment_samples=10) == pytest.approx(0.4)
    # a short trajectory (2000 samples = 20 s) bounds it to 0.5 s
    assert movement_dt([x, x[:2000]], DT) == pytest.approx(0.5)
    # never finer than the data, even when the segments are short
    assert movement_dt([x], DT, [np.arange(10, N, 10)]) == DT


def test_bad_arguments():
    x = sines([1.0], [1.0], n=200)[:, None]
    for kwargs in ({"power": 1.0}, {"power": 0.0}, {"safety": 0.5}, {"segment_samples": 0}):
        with pytest.raises(ValueError):
            movement_dt([x], DT, **kwargs)
    with pytest.raises(ValueError, match="dt"):
        movement_dt([x], -1.0)
    with pytest.raises(ValueError, match="at least one"):
        movement_dt([], DT)
