"""Uniform-length baseline: the floor any segmenter must beat.

It ignores the signal. Fitted with boundaries, it learns the median length
``L`` (in samples at the training ``dt``) of all training segments (first and
last segments included) and predicts boundaries at ``floor(k L + 1/2)``,
``k = 1, 2, ...``, while they are interior (``< T``): a trajectory of at most
``L`` samples gets none. Input at another ``dt`` is resampled to the training
rate by the base class, so ``L`` keeps its duration.

Without boundaries it needs ``n_segments``: ``L`` is then the median training
trajectory length divided by ``n_segments``; without either, ``fit`` raises
``ValueError``.
"""

from __future__ import annotations

import numpy as np

from probseg.segmenters.base import Segmenter
from probseg.signal import median_segment_length

__all__ = ["UniformSegmenter"]


class UniformSegmenter(Segmenter):
    """Boundaries at multiples of the median training segment length.

    Parameters
    ----------
    n_segments : int, optional
        Used only when ``fit`` gets no boundaries: the segment length is the
        median training trajectory length over ``n_segments``.
    fit_rate : "movement", "data" or float
        The rate ``fit_recordings`` fits at (``Segmenter.fit_rate``: the
        movement's by default); ``fit`` takes the data as given.

    Attributes
    ----------
    segment_length_ : float
        Segment length in samples (at the training ``dt``).
    """

    supervised = False
    has_proba = False
    min_length = 3

    def __init__(self, n_segments: int | None = None, fit_rate="movement"):
        self.n_segments = n_segments
        self.fit_rate = fit_rate

    @classmethod
    def _get_test_params(cls) -> dict:
        return {"n_segments": 3}

    def _fit(self, X, boundaries, labels, dt) -> None:
        if self.n_segments is not None:
            n = self.n_segments
            if isinstance(n, bool) or int(n) != n or n < 1:
                raise ValueError(f"n_segments must be an integer >= 1 or None; got {n!r}")
        if boundaries is not None:
            length = median_segment_length(boundaries, [len(x) for x in X])
        elif self.n_segments is not None:
            length = float(np.median([len(x) for x in X])) / int(self.n_segments)
        else:
            raise ValueError(
                "UniformSegmenter: fit needs training boundaries (to learn the median "
                "segment length) or the n_segments setting"
            )
        self.segment_length_ = float(max(length, 1.0))

    def _predict(self, X, dt):
        out = []
        length = float(self.segment_length_)
        for x in X:
            t = len(x)
            k = np.arange(1, int(np.ceil(t / length)) + 1)
            b = np.floor(k * length + 0.5).astype(np.int64)
            out.append(b[(b > 0) & (b < t)])
        return out
