"""Zero-velocity / speed-minimum segmentation (after Fod, Matarić & Jenkins 2002).

Fod et al. ("Automated derivation of primitives for movement classification",
Autonomous Robots 12, 2002) cut a movement where it (nearly) stops: either
where the joint velocities cross zero, or where the summed squared velocity
falls below a threshold. Two modes are offered here, on the trajectory's own
coordinates (the positions of the chosen view):

``mode="speed"`` (speed minima)
    1. velocity: the derivative of a Gaussian-smoothed trajectory
       (``scipy.ndimage.gaussian_filter1d(order=1)``, standard deviation
       ``smooth_s`` seconds; 0 means plain central differences), per DoF;
    2. speed ``v(t)``: the Euclidean norm of the velocity over the DoFs;
    3. normalised speed ``s(t) = v(t) / q``, where ``q`` is the
       ``scale_percentile`` (95th) percentile of ``v`` over *this* trajectory,
       a robust scale that adapts the threshold to each trajectory's pace and
       units (a trajectory with ``q = 0`` never moves and gets no boundary);
    4. candidates: local minima of ``s`` (a plateau counts once, at its
       middle) with ``s <= threshold`` and at least ``min_segment`` samples
       from both ends of the trajectory;
    5. merging: candidates are accepted from the lowest speed up, each one
       suppressing any other closer than ``min_segment`` samples, so that
       boundaries are at least ``min_segment`` apart and, of two close minima,
       the lower-speed one is kept.

``mode="crossing"`` (Fod's zero-velocity crossings)
    A DoF "crosses" at ``t`` when its smoothed velocity changes sign between
    ``t - 1`` and ``t``; a crossing counts within ``h = max(1, round(2 sigma))``
    samples of ``t`` (``sigma`` the smoothing in samples). The score
    ``c(t)`` is the fraction of DoFs crossing near ``t``; candidates are local
    maxima (plateau middles) of ``c`` with ``c >= crossing_threshold``, at least
    ``min_segment`` from both ends, accepted from the highest score down
    (ties: lower speed first) with the same ``min_segment`` suppression.

``mode="auto"`` chooses between the two on the training data (``"speed"``
when there are no training boundaries).

Settings chosen on the training data
------------------------------------
With training boundaries (``fit(X, boundaries)``) and ``tune=True``, the
shared procedure of :mod:`baselines._tuning` picks, by the highest training
F-score at the tuning margin (``margin_s``, default 0.1 s) on at most
``max_tune`` trajectories (or pieces of long ones):

* ``threshold`` from ``threshold_grid`` (default ``THRESHOLD_GRID``,
  fractions of the speed scale ``q``, increasing);
* ``crossing_threshold`` from ``crossing_grid`` (default ``CROSSING_GRID``,
  fractions of DoFs, decreasing), in crossing mode;
* ``min_segment`` from ``min_segment_grid`` (default ``MIN_SEGMENT_GRID``):
  fractions of the median training segment length, decreasing, so the grid
  needs no ``dt``;
* the mode, when ``mode="auto"`` (speed candidates come first).

Candidates are ordered from conservative (few boundaries) to liberal, so a
tie goes to the more conservative one. The smoothing is not tuned. Without
boundaries (or with ``tune=False``) the settings are used as given.

``predict_proba`` is zero except at the candidates of step 4 (all of them,
whatever the threshold), where it is ``clip(1 - s, 0, 1)`` in speed mode and
``c`` in crossing mode: thresholding it at ``1 - threshold`` (or
``crossing_threshold``) before merging reproduces the candidates.
"""

from __future__ import annotations

import numpy as np

from probseg.segmenters.base import Segmenter
from probseg.signal import median_segment_length, peaks_to_boundaries, select_spaced, velocity

from ._tuning import float_samples, grid_search, tuning_margin

__all__ = ["ZeroVelocitySegmenter", "THRESHOLD_GRID", "CROSSING_GRID", "MIN_SEGMENT_GRID"]

#: default grid of speed thresholds (fractions of the trajectory's speed scale)
THRESHOLD_GRID = (0.02, 0.05, 0.1, 0.15, 0.2, 0.3, 0.4, 0.5)
#: default grid of crossing thresholds (fractions of DoFs crossing zero velocity)
CROSSING_GRID = (1.0, 0.75, 0.5, 0.25)
#: default grid of minimum segment lengths (fractions of the median training segment)
MIN_SEGMENT_GRID = (0.7, 0.5, 0.35, 0.25, 0.15, 0.1)

_MODES = ("auto", "speed", "crossing")


def _greedy(cand: np.ndarray, order: np.ndarray, min_dist: int) -> np.ndarray:
    """Accept ``cand`` in ``order``, each at least ``min_dist`` from all accepted."""
    return select_spaced(cand, order, min_dist)


class _Prepared:
    """Per-trajectory quantities shared by all candidate settings."""

    __slots__ = ("t", "s", "smin", "smin_val", "cmax", "cmax_val", "cmax_speed")

    def __init__(self, x: np.ndarray, sigma: float, percentile: float):
        t = len(x)
        self.t = t
        v = velocity(x, sigma)
        speed = np.linalg.norm(v, axis=1)
        q = float(np.percentile(speed, percentile))
        if not q > 0:
            self.s = np.full(t, np.inf)
            empty = np.zeros(0, dtype=np.int64)
            self.smin, self.smin_val = empty, np.zeros(0)
            self.cmax, self.cmax_val, self.cmax_speed = empty, np.zeros(0), np.zeros(0)
            return
        s = speed / q
        self.s = s
        # all local minima of the normalised speed (plateau middles)
        self.smin = peaks_to_boundaries(-s, threshold=-np.inf, min_distance=1)
        self.smin_val = s[self.smin]
        # zero-velocity crossings per DoF, dilated by h samples
        h = max(1, int(round(2 * sigma)))
        cross = np.zeros_like(v, dtype=bool)
        cross[1:] = (v[1:] * v[:-1]) < 0
        near = np.zeros_like(cross)
        for j in range(v.shape[1]):
            idx = np.flatnonzero(cross[:, j])
            if len(idx) == 0:
                continue
            diff = np.zeros(t + 1, dtype=np.int64)
            np.add.at(diff, np.maximum(idx - h, 0), 1)
            np.add.at(diff, np.minimum(idx + h + 1, t), -1)
            near[:, j] = np.cumsum(diff[:t]) > 0
        c = near.mean(axis=1)
        self.cmax = peaks_to_boundaries(c, threshold=1e-12, min_distance=1)
        self.cmax_val = c[self.cmax]
        self.cmax_speed = s[self.cmax]


def _boundaries(p: _Prepared, mode: str, thr: float, cthr: float, m: int) -> np.ndarray:
    lo, hi = m, p.t - m
    if mode == "speed":
        keep = (p.smin_val <= thr) & (p.smin >= lo) & (p.smin <= hi)
        cand, val = p.smin[keep], p.smin_val[keep]
        order = np.argsort(val, kind="stable")
    else:
        keep = (p.cmax_val >= cthr - 1e-12) & (p.cmax >= lo) & (p.cmax <= hi)
        cand = p.cmax[keep]
        order = np.lexsort((p.cmax_speed[keep], -p.cmax_val[keep]))
    if len(cand) == 0:
        return np.zeros(0, dtype=np.int64)
    return _greedy(cand, order, m)


class ZeroVelocitySegmenter(Segmenter):
    """Boundaries at speed minima or zero-velocity crossings (Fod et al. 2002).

    See the module docstring for the procedure and the tuning.

    Parameters
    ----------
    mode : {"auto", "speed", "crossing"}
        ``"auto"`` picks the mode on the training data (``"speed"`` without
        training boundaries).
    threshold : float
        Speed-mode threshold, a fraction (> 0) of the trajectory's speed scale.
    crossing_threshold : float
        Crossing-mode threshold, a fraction in (0, 1] of DoFs.
    min_segment_s, min_segment_samples : float, int
        Minimum segment length in seconds or samples (samples win).
    smooth_s, smooth_samples : float
        Standard deviation of the Gaussian smoothing in seconds or samples
        (samples win); 0 disables it.
    scale_percentile : float
        Percentile of the trajectory's speed used as its scale (0, 100].
    tune : bool
        Choose the settings on the training data when ``fit`` gets boundaries.
    threshold_grid, crossing_grid, min_segment_grid : sequences, optional
        Tuning grids (None: the module defaults; ``min_segment_grid`` in
        fractions of the median training segment length).
    margin_s, margin_samples : float, int
        Tuning margin in seconds or samples (samples win).
    max_tune : int or None
        At most this many training pieces (trajectories, or parts of long
        ones: :mod:`baselines._tuning`) are used for tuning.
    seed : int
        Seed of the tuning subsample.
    fit_rate : "movement", "data" or float
        The rate ``fit_recordings`` fits at (``Segmenter.fit_rate``: the
        movement's by default); ``fit`` takes the data as given.

    Attributes
    ----------
    mode_ : str
    threshold_, crossing_threshold_ : float
    min_segment_ : int
        Minimum segment length in samples at the training ``dt``.
    smooth_ : float
        Smoothing standard deviation in samples.
    tuning_score_ : float or None
        Training F-score of the chosen settings (None when not tuned).
    tuning_table_ : list of dict
        Every candidate with its training F-score (empty when not tuned).
    """

    supervised = False
    has_proba = True
    min_length = 3

    def __init__(
        self,
        mode: str = "auto",
        threshold: float = 0.1,
        crossing_threshold: float = 0.5,
        min_segment_s: float | None = 0.2,
        min_segment_samples: int | None = None,
        smooth_s: float | None = 0.03,
        smooth_samples: float | None = None,
        scale_percentile: float = 95.0,
        tune: bool = True,
        threshold_grid=None,
        crossing_grid=None,
        min_segment_grid=None,
        margin_s: float | None = 0.1,
        margin_samples: int | None = None,
        max_tune: int | None = 50,
        seed: int = 0,
        fit_rate="movement",
    ):
        self.mode = mode
        self.threshold = threshold
        self.crossing_threshold = crossing_threshold
        self.min_segment_s = min_segment_s
        self.min_segment_samples = min_segment_samples
        self.smooth_s = smooth_s
        self.smooth_samples = smooth_samples
        self.scale_percentile = scale_percentile
        self.tune = tune
        self.threshold_grid = threshold_grid
        self.crossing_grid = crossing_grid
        self.min_segment_grid = min_segment_grid
        self.margin_s = margin_s
        self.margin_samples = margin_samples
        self.max_tune = max_tune
        self.seed = seed
        self.fit_rate = fit_rate

    @classmethod
    def _get_test_params(cls) -> dict:
        return {
            "min_segment_samples": 5,
            "smooth_samples": 2.0,
            "margin_samples": 10,
            "threshold_grid": (0.1, 0.3),
            "min_segment_grid": (0.3,),
            "crossing_grid": (0.5,),
            "max_tune": 5,
        }

    # ----------------------------------------------------------- settings
    def _check_settings(self) -> None:
        if self.mode not in _MODES:
            raise ValueError(f"mode must be one of {_MODES}; got {self.mode!r}")
        if not (np.isfinite(self.threshold) and self.threshold > 0):
            raise ValueError(f"threshold must be a number > 0; got {self.threshold!r}")
        if not (0 < self.crossing_threshold <= 1):
            raise ValueError(
                f"crossing_threshold must be in (0, 1]; got {self.crossing_threshold!r}"
            )
        if not (0 < self.scale_percentile <= 100):
            raise ValueError(f"scale_percentile must be in (0, 100]; got {self.scale_percentile!r}")
        for name in ("threshold_grid", "crossing_grid", "min_segment_grid"):
            grid = getattr(self, name)
            if grid is not None and (len(grid) == 0 or not all(np.isfinite(g) for g in grid)):
                raise ValueError(f"{name} must be a non-empty sequence of numbers or None")
        if self.min_segment_grid is not None and min(self.min_segment_grid) <= 0:
            raise ValueError(
                f"min_segment_grid must hold fractions > 0; got {self.min_segment_grid}"
            )

    def _min_segment(self, dt) -> int:
        m = self._samples(self.min_segment_s, self.min_segment_samples, dt, "min_segment")
        if m < 1:
            raise ValueError(f"min_segment must be >= 1 sample; got {m}")
        return int(m)

    # ---------------------------------------------------------------- fit
    def _fit(self, X, boundaries, labels, dt) -> None:
        self._check_settings()
        self.smooth_ = float_samples(self.smooth_s, self.smooth_samples, dt, "smooth")
        self.mode_ = "speed" if self.mode == "auto" else self.mode
        self.threshold_ = float(self.threshold)
        self.crossing_threshold_ = float(self.crossing_threshold)
        self.tuning_score_ = None
        self.tuning_table_ = []
        if boundaries is None or not self.tune:
            self.min_segment_ = self._min_segment(dt)
            return
        margin = tuning_margin(self, dt)
        median = median_segment_length(boundaries, [len(x) for x in X])
        fracs = self.min_segment_grid or MIN_SEGMENT_GRID
        mins = sorted({max(1, int(round(f * median))) for f in fracs}, reverse=True)
        modes = ["speed", "crossing"] if self.mode == "auto" else [self.mode]
        cands = []
        for mode in modes:
            if mode == "speed":
                for thr in self.threshold_grid or THRESHOLD_GRID:
                    for m in mins:
                        cands.append({"mode": "speed", "threshold": float(thr), "min_segment": m})
            else:
                for cthr in self.crossing_grid or CROSSING_GRID:
                    for m in mins:
                        cands.append(
                            {
                                "mode": "crossing",
                                "crossing_threshold": float(cthr),
                                "min_segment": m,
                            }
                        )
        sigma, pct = self.smooth_, float(self.scale_percentile)

        def prepare(xs):
            return [_Prepared(x, sigma, pct) for x in xs]

        def predict(items, c):
            return [
                _boundaries(
                    p,
                    c["mode"],
                    c.get("threshold", self.threshold_),
                    c.get("crossing_threshold", self.crossing_threshold_),
                    c["min_segment"],
                )
                for p in items
            ]

        res = grid_search(
            predict, X, boundaries, cands, margin, self.max_tune, self.seed, prepare=prepare
        )
        self.mode_ = res.params["mode"]
        self.threshold_ = float(res.params.get("threshold", self.threshold_))
        self.crossing_threshold_ = float(
            res.params.get("crossing_threshold", self.crossing_threshold_)
        )
        self.min_segment_ = int(res.params["min_segment"])
        self.tuning_score_ = res.score
        self.tuning_table_ = res.table

    # ------------------------------------------------------------ predict
    def _prepared(self, X):
        return [_Prepared(x, float(self.smooth_), float(self.scale_percentile)) for x in X]

    def _predict(self, X, dt):
        return [
            _boundaries(
                p, self.mode_, self.threshold_, self.crossing_threshold_, int(self.min_segment_)
            )
            for p in self._prepared(X)
        ]

    def _predict_proba(self, X, dt):
        out = []
        m = int(self.min_segment_)
        for p in self._prepared(X):
            prob = np.zeros(p.t)
            if self.mode_ == "speed":
                cand, val = p.smin, np.clip(1.0 - p.smin_val, 0.0, 1.0)
            else:
                cand, val = p.cmax, p.cmax_val
            keep = (cand >= m) & (cand <= p.t - m)
            prob[cand[keep]] = val[keep]
            out.append(prob)
        return out
