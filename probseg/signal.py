"""Signal helpers shared by the core, the segmenters and the baselines.

One implementation of each: linear resampling to another sampling period,
(smoothed) velocity and speed, the moving average and normalised speed that
rest detection and candidate cuts read, peak picking on a per-step score, and
segment-length statistics of labelled trajectories, and the sampling period at
which a set of trajectories is represented well (:func:`movement_dt`).

Every function takes ``(T, D)`` float arrays (one row per sample) or ``(T,)``
scores and works in samples; conversions from seconds happen in the caller
(:func:`movement_dt` takes the ``dt`` itself and answers in its unit).
"""

from __future__ import annotations

import bisect
from collections.abc import Sequence

import numpy as np
from scipy.ndimage import gaussian_filter1d

__all__ = [
    "median_segment_length",
    "moving_average",
    "movement_dt",
    "normalised_speed",
    "peaks_to_boundaries",
    "resample",
    "segment_lengths",
    "select_spaced",
    "speed",
    "velocity",
]


# ------------------------------------------------------------- resampling
def resample(x: np.ndarray, dt_from: float, dt_to: float) -> np.ndarray:
    """Linear resampling of a ``(T, D)`` trajectory from one period to another.

    The output covers the same duration ``(T - 1) * dt_from``: it has
    ``floor((T - 1) * dt_from / dt_to + 1e-9) + 1`` samples, sample ``j`` at
    time ``j * dt_to``.
    """
    t = len(x)
    duration = (t - 1) * dt_from
    n = int(np.floor(duration / dt_to + 1e-9)) + 1
    src = np.arange(t) * dt_from
    dst = np.arange(n) * dt_to
    return np.stack([np.interp(dst, src, x[:, j]) for j in range(x.shape[1])], axis=1)


# ------------------------------------------------------------- derivatives
def velocity(x: np.ndarray, sigma: float = 0.0) -> np.ndarray:
    """Per-sample velocity of a ``(T, D)`` trajectory, shape ``(T, D)``.

    With ``sigma > 0`` the derivative of a Gaussian of standard deviation
    ``sigma`` samples (edges repeated); otherwise central differences
    (:func:`numpy.gradient`). A single sample has zero velocity.
    """
    x = np.asarray(x, dtype=np.float64)
    if len(x) < 2:
        return np.zeros_like(x)
    if sigma > 0:
        return gaussian_filter1d(x, sigma, axis=0, order=1, mode="nearest")
    return np.gradient(x, axis=0)


def speed(x: np.ndarray, sigma: float = 0.0, columns: int | None = None) -> np.ndarray:
    """Norm of :func:`velocity` over the first ``columns`` columns (default all), ``(T,)``."""
    x = np.asarray(x, dtype=np.float64)
    return np.linalg.norm(velocity(x[:, :columns], sigma), axis=1)


def moving_average(s: np.ndarray, width: int) -> np.ndarray:
    """Centred moving average of ``(T,)`` with edges repeated (unchanged if ``width <= 1``
    or the signal is shorter than ``width``)."""
    if width <= 1 or len(s) < width:
        return s
    k = np.ones(width) / width
    return np.convolve(np.pad(s, (width // 2, width - 1 - width // 2), mode="edge"), k, "valid")


def normalised_speed(x: np.ndarray, sigma: float, percentile: float = 95.0) -> np.ndarray:
    """Smoothed speed over its ``percentile``-th percentile, ``(T,)``.

    ``inf`` everywhere for a trajectory of one sample or one that never moves.
    """
    if len(x) < 2:
        return np.full(len(x), np.inf)
    s = speed(x, sigma)
    q = float(np.percentile(s, percentile))
    if not q > 0:
        return np.full(len(x), np.inf)
    return s / q


# ------------------------------------------------------------ peak picking
def peaks_to_boundaries(
    proba: np.ndarray, threshold: float = 0.5, min_distance: int = 1
) -> np.ndarray:
    """Turn a per-step boundary probability into boundaries.

    Local maxima of ``proba`` at or above ``threshold`` are candidates
    (a plateau counts once, at its middle); they are accepted from the highest
    down, each suppressing candidates closer than ``min_distance`` samples.
    Indices 0 and ``T`` are never returned.

    Parameters
    ----------
    proba : ndarray, shape (T,)
    threshold : float
    min_distance : int
        Minimum distance in samples between two boundaries (>= 1).

    Returns
    -------
    ndarray of int64, shape (n_boundaries,)
        Sorted interior boundaries.
    """
    p = np.asarray(proba, dtype=np.float64).reshape(-1)
    if int(min_distance) != min_distance or min_distance < 1:
        raise ValueError(f"min_distance must be an integer >= 1; got {min_distance}")
    t = len(p)
    if t < 3:
        return np.zeros(0, dtype=np.int64)
    # plateau-aware local maxima: rises into and falls out of a run of equal values
    dp = np.diff(p)
    change = np.flatnonzero(dp != 0)
    if len(change) == 0:
        return np.zeros(0, dtype=np.int64)
    starts = np.concatenate([[0], change + 1])
    ends = np.concatenate([change, [t - 1]])
    vals = p[starts]
    left_up = np.concatenate([[False], vals[1:] > vals[:-1]])
    right_down = np.concatenate([vals[:-1] > vals[1:], [False]])
    is_peak = left_up & right_down & (vals >= threshold)
    cand = ((starts[is_peak] + ends[is_peak]) // 2).astype(np.int64)
    cand = cand[(cand > 0) & (cand < t)]
    if len(cand) == 0 or min_distance <= 1:
        return np.sort(cand)
    order = cand[np.argsort(-p[cand], kind="stable")]
    taken: list[int] = []
    blocked = np.zeros(t + 1, dtype=bool)
    for c in order:
        if blocked[c]:
            continue
        taken.append(int(c))
        blocked[max(0, c - min_distance + 1) : c + min_distance] = True
    return np.array(sorted(taken), dtype=np.int64)


def select_spaced(
    cand: np.ndarray,
    order: np.ndarray,
    min_distance: int,
    max_count: int | None = None,
    accepted=None,
) -> np.ndarray:
    """Accept candidates in priority order, each at least ``min_distance`` from all accepted.

    Parameters
    ----------
    cand : ndarray of int, shape (n,)
        Candidate indices.
    order : ndarray of int, shape (n,)
        Positions into ``cand``, highest priority first.
    min_distance : int
    max_count : int, optional
        Stop after this many accepted candidates (``accepted`` included).
    accepted : sequence of int, optional
        Indices accepted beforehand: kept whatever their spacing, and every
        candidate must keep ``min_distance`` from them.

    Returns
    -------
    ndarray of int64
        The accepted indices, sorted.
    """
    taken: list[int] = [] if accepted is None else sorted({int(c) for c in accepted})
    if max_count is not None and len(taken) >= max_count:
        return np.array(taken, dtype=np.int64)
    for i in order:
        c = int(cand[i])
        k = bisect.bisect_left(taken, c)
        if k > 0 and c - taken[k - 1] < min_distance:
            continue
        if k < len(taken) and taken[k] - c < min_distance:
            continue
        taken.insert(k, c)
        if max_count is not None and len(taken) >= max_count:
            break
    return np.array(taken, dtype=np.int64)


# ------------------------------------------------------- segment lengths
def segment_lengths(boundaries: Sequence[np.ndarray], lengths: Sequence[int]) -> np.ndarray:
    """Lengths in samples of every segment (first and last included), concatenated.

    Parameters
    ----------
    boundaries : sequence of int arrays
        Interior boundaries of each trajectory.
    lengths : sequence of int
        Number of samples of each trajectory.
    """
    segs = [
        np.diff(np.concatenate([[0], np.asarray(b, dtype=np.int64), [int(t)]]))
        for b, t in zip(boundaries, lengths, strict=True)
    ]
    return np.concatenate(segs) if segs else np.zeros(0, dtype=np.int64)


def median_segment_length(boundaries: Sequence[np.ndarray], lengths: Sequence[int]) -> float:
    """Median of :func:`segment_lengths` (samples)."""
    seg = segment_lengths(boundaries, lengths)
    if len(seg) == 0:
        raise ValueError("median_segment_length needs at least one trajectory")
    return float(np.median(seg))


# ------------------------------------------------------ the movement's scale
#: :func:`movement_dt`: share of the velocity power that must lie below the
#: frequency ``f_q`` the rate is built on
MOVEMENT_POWER = 0.95
#: :func:`movement_dt`: the Nyquist frequency of the chosen rate is this many
#: times ``f_q`` (2: four samples per period of ``f_q``)
MOVEMENT_SAFETY = 2.0
#: :func:`movement_dt`: the median training segment (and the shortest
#: trajectory) keeps at least this many samples at the chosen rate
MOVEMENT_SEGMENT_SAMPLES = 40


def movement_dt(
    X: Sequence[np.ndarray],
    dt: float | None = None,
    boundaries: Sequence[np.ndarray] | None = None,
    power: float = MOVEMENT_POWER,
    safety: float = MOVEMENT_SAFETY,
    segment_samples: int = MOVEMENT_SEGMENT_SAMPLES,
) -> float:
    """The sampling period at which trajectories are represented well.

    "The scale of the movement", estimated from the data alone:

    1. **Velocity spectrum.** For every trajectory and column, the first
       difference ``v`` (the discrete velocity), its mean removed, times a
       Hann window (so that the jump between the two ends of a non-periodic
       ``v`` does not leak power into every frequency), and its periodogram
       ``|rfft|^2`` over the frequencies ``k / (n dt)``.
    2. **Normalisation.** Each column's spectrum is divided by its total
       power, so units and amplitudes do not matter and every moving column
       counts once; a column that does not move (constant, or a ramp of
       constant velocity) is left out. A trajectory's spectrum is the mean of
       its columns', weighted by its number of velocity samples when the
       trajectories are pooled.
    3. **Bandwidth.** ``f_q``: the lowest frequency below which the share
       ``power`` (0.95) of the pooled velocity power lies. Velocity rather
       than position weights the fast parts of the movement (a position
       spectrum is dominated by the slow drift of a trajectory).
    4. **Rate.** ``dt_move = 1 / (2 safety f_q)``: the Nyquist frequency of
       ``dt_move`` is ``safety`` (2) times ``f_q``.
    5. **Bounds.** Never finer than the data (``dt_move >= dt``); never so
       coarse that the median segment of ``boundaries`` (when given) or the
       shortest trajectory keeps fewer than ``segment_samples`` (40) samples
       (unless the data already hold fewer).

    Why not 99 % of the velocity power: measured recordings (motion capture
    at 120 Hz, a robot's force channels) carry a broad, low tail of sensor
    noise and jitter across the whole band that holds a few per cent of the
    velocity power, so its 99 % point sits near the data's own Nyquist
    frequency whatever the movement; 95 % stays on the movement. Noise that
    carries more than 5 % of the velocity power still keeps the data's rate
    (white noise alone does: its velocity power rises towards Nyquist), the
    safe side.

    Parameters
    ----------
    X : sequence of ndarray, each of shape (T_i, D)
    dt : float, optional
        Sampling period of ``X`` in seconds; None: samples (the answer is then
        in samples, as with ``dt=1``).
    boundaries : sequence of int arrays, optional
        Interior boundaries of each trajectory (for the segment bound).
    power : float
        Share of the velocity power below ``f_q``, in (0, 1).
    safety : float
        Nyquist frequency over ``f_q`` (>= 1).
    segment_samples : int
        Samples the median segment keeps at least (>= 1).

    Returns
    -------
    float
        The period, ``>= dt`` (``dt`` itself when nothing moves, when there
        are fewer than four samples, or when the movement fills the band).
    """
    step = 1.0 if dt is None else float(dt)
    if not (np.isfinite(step) and step > 0):
        raise ValueError(f"dt must be a positive number or None; got {dt!r}")
    if not 0 < power < 1:
        raise ValueError(f"power must be in (0, 1); got {power!r}")
    if not (np.isfinite(safety) and safety >= 1):
        raise ValueError(f"safety must be a number >= 1; got {safety!r}")
    if int(segment_samples) != segment_samples or segment_samples < 1:
        raise ValueError(f"segment_samples must be an integer >= 1; got {segment_samples!r}")
    xs = [np.asarray(x, dtype=np.float64) for x in X]
    if not xs:
        raise ValueError("movement_dt needs at least one trajectory")
    xs = [x[:, None] if x.ndim == 1 else x for x in xs]
    freqs, weights = [], []
    for x in xs:
        if len(x) < 4:
            continue
        v = np.diff(x, axis=0)
        v = (v - v.mean(axis=0)) * np.hanning(len(v))[:, None]
        # a column moves when its velocity stands above the rounding error of
        # its positions (a ramp's differences vary by ~1e-16 of its values)
        moving = np.sqrt(np.mean(v**2, axis=0)) > 1e-10 * np.abs(x).max(axis=0)
        p = np.abs(np.fft.rfft(v, axis=0)) ** 2
        total = p.sum(axis=0)
        moving &= total > 0
        if not moving.any():
            continue
        share = (p[:, moving] / total[moving]).mean(axis=1)
        freqs.append(np.fft.rfftfreq(len(v), d=step))
        weights.append(share * len(v))
    coarse = step
    if freqs:
        f = np.concatenate(freqs)
        w = np.concatenate(weights)
        order = np.argsort(f, kind="stable")
        f, cum = f[order], np.cumsum(w[order])
        f_q = float(f[min(len(f) - 1, int(np.searchsorted(cum, power * cum[-1])))])
        if f_q > 0:
            coarse = max(step, 1.0 / (2.0 * safety * f_q))
    # bounds: the median segment and the shortest trajectory keep enough samples
    lengths = [len(x) for x in xs]
    limit = min(lengths) * step / segment_samples
    if boundaries is not None:
        limit = min(limit, median_segment_length(boundaries, lengths) * step / segment_samples)
    return float(max(step, min(coarse, limit)))
