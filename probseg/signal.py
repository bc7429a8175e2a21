"""Signal helpers shared by the core, the segmenters and the baselines.

One implementation of each: linear resampling to another sampling period,
(smoothed) velocity and speed, the moving average and normalised speed that
rest detection and candidate cuts read, peak picking on a per-step score, and
segment-length statistics of labelled trajectories.

Every function takes ``(T, D)`` float arrays (one row per sample) or ``(T,)``
scores and works in samples; conversions from seconds happen in the caller.
"""

from __future__ import annotations

import bisect
from collections.abc import Sequence

import numpy as np
from scipy.ndimage import gaussian_filter1d

__all__ = [
    "median_segment_length",
    "moving_average",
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
    cand: np.ndarray, order: np.ndarray, min_distance: int, max_count: int | None = None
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
        Stop after this many accepted candidates.

    Returns
    -------
    ndarray of int64
        The accepted indices, sorted.
    """
    taken: list[int] = []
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
