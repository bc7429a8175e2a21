"""Candidate cut points: a generous superset of the segment boundaries.

Lioutikov et al. (2017) restrict the boundaries of their segmentation to a
set of candidates found by a cheap heuristic, so that the sum over all
segmentations is exact and fast. Here the candidates are the local minima of
the smoothed speed (after Fod, Matarić & Jenkins 2002), with a threshold
that is deliberately generous, optionally joined by the zero-velocity
crossings of the single DoFs:

1. velocity: derivative of a Gaussian-smoothed trajectory
   (``scipy.ndimage.gaussian_filter1d(order=1)``, ``smooth`` samples; 0 means
   central differences);
2. speed ``v(t)`` (Euclidean norm over the DoFs), normalised by its
   95th percentile over the trajectory, ``s(t) = v(t) / q``;
3. candidates: local minima of ``s`` (a plateau counts once, at its middle)
   with ``s <= threshold``; with ``crossings=True`` also every sample where
   the velocity of at least one DoF changes sign;
4. candidates closer than ``spacing`` samples to either end are dropped; the
   others are accepted from the lowest speed up, each suppressing any other
   within ``spacing`` samples; at most ``max_candidates`` are kept (the
   lowest speeds).

A trajectory that never moves (``q = 0``) has no candidates: it is one
segment.
"""

from __future__ import annotations

import numpy as np

from probseg.signal import normalised_speed, peaks_to_boundaries, select_spaced, velocity

__all__ = ["candidate_cuts"]


def candidate_cuts(
    x: np.ndarray,
    threshold: float,
    spacing: int,
    smooth: float,
    max_candidates: int,
    crossings: bool = False,
) -> np.ndarray:
    """Candidate boundaries of one trajectory (see the module docstring).

    Parameters
    ----------
    x : ndarray, shape (T, D)
    threshold : float
        Speed threshold as a fraction of the trajectory's speed scale.
    spacing : int
        Minimum distance in samples between two candidates and to the ends.
    smooth : float
        Gaussian smoothing of the velocity, standard deviation in samples.
    max_candidates : int
        Cap on the number of candidates.
    crossings : bool
        Add the zero-velocity crossings of single DoFs.

    Returns
    -------
    ndarray of int64, shape (n_candidates,)
        Sorted interior indices ``spacing <= c <= T - spacing``.
    """
    t = len(x)
    s = normalised_speed(x, smooth)
    if t < 3 or not np.isfinite(s).all():
        return np.zeros(0, dtype=np.int64)
    cand = peaks_to_boundaries(-s, threshold=-float(threshold), min_distance=1)
    if crossings:
        v = velocity(x, smooth)
        flips = np.flatnonzero(np.any(v[1:] * v[:-1] < 0, axis=1)) + 1
        cand = np.union1d(cand, flips)
    cand = cand[(cand >= spacing) & (cand <= t - spacing)]
    if len(cand) == 0:
        return np.zeros(0, dtype=np.int64)
    order = np.argsort(s[cand], kind="stable")
    return select_spaced(cand, order, spacing, max_candidates)
