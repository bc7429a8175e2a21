"""ClaSP segmentation (claspy's ``BinaryClaSPSegmentation``).

ClaSP (Ermshaus, Schäfer & Leser, "ClaSP: parameter-free time series
segmentation", Data Mining and Knowledge Discovery 37, 2023) scores every split
point of a series by how well a k-nearest-neighbour classifier on sliding
windows separates the left from the right part, splits at the best point when
a validation test accepts it, and recurses (binary segmentation). claspy
0.2.x accepts univariate and multivariate series (``(n, d)`` arrays).

What is segmented
-----------------
``signal`` picks the series handed to claspy, computed per trajectory by
:func:`baselines.changepoint.trajectory_features` (``"pos+vel"``, ``"pos"``,
``"vel"``, ``"direction"``: standardised positions/velocities or velocity
direction) or ``"speed"`` (the norm of the Gaussian-smoothed velocity, 1-D).
On piecewise reaching movements the multivariate ``"pos+vel"`` works best of
these, the speed alone worst (its bell-shaped profile repeats in every
segment, so windows do not tell segments apart); ``downsample=k`` keeps every
``k``-th sample (claspy's cost grows faster than linearly with length).

claspy's minimum segment is ``window_size * excl_radius`` samples and a
series shorter than twice that is not split, so the window must follow the
segment length of the data:

* ``window_size="train"`` (default): with training boundaries,
  ``round(window_fraction * L / excl_radius)`` (at least 3) with ``L`` the
  median training segment length (in downsampled samples) and
  ``window_fraction`` 0.5 unless tuned: the minimum segment is then half the
  median segment. Without training boundaries it falls back to ``"suss"``;
* ``"suss"``, ``"fft"``, ``"acf"``: claspy's own estimate per trajectory
  (on these data "suss" tends to choose windows longer than a segment and
  finds nothing);
* an int: that many (downsampled) samples.

``n_segments="learn"`` lets claspy's validation test decide how many
segments; an int fixes it; ``"train"`` uses ``round(T / L)`` per trajectory.

Settings chosen on the training data (limited: ClaSP is slow)
--------------------------------------------------------------
With training boundaries and ``tune=True``, the shared procedure of
:mod:`baselines._tuning` evaluates, on at most ``max_tune`` (default 10)
training trajectories (or pieces of long ones), the product of

* ``window_fraction`` in ``WINDOW_FRACTION_GRID`` (0.5, 0.35, 0.25), when
  ``window_size="train"``;
* the validation in ``VALIDATION_GRID`` (claspy's significance test with
  its default p-value threshold, which is very strict for multivariate
  series, 1e-30; the same test at p = 1e-5; the score threshold 0.75), when
  ``validation="auto"``;

and keeps the best micro F-score at the tuning margin (ties: the first).
Nothing else is tuned. When neither setting is tunable the fit only computes
``L``. Without boundaries, ``"auto"`` validation is the significance test.

Cost
----
The first claspy call in a process compiles numba code (tens of seconds);
claspy is imported only when a ClaSPSegmenter is fitted or used, and the
class sets ``slow = True`` so that fast test suites skip it.
"""

from __future__ import annotations

import warnings

import numpy as np

from probseg.segmenters.base import Segmenter
from probseg.signal import median_segment_length

from ._tuning import float_samples, grid_search, tuning_margin
from .changepoint import FEATURES, trajectory_features

__all__ = ["ClaSPSegmenter", "WINDOW_FRACTION_GRID", "VALIDATION_GRID", "SIGNALS"]

SIGNALS = (*FEATURES, "speed")
#: window fractions tried with ``window_size="train"``
WINDOW_FRACTION_GRID = (0.5, 0.35, 0.25)
#: (validation, threshold) pairs tried with ``validation="auto"``
VALIDATION_GRID = (
    ("significance_test", "default"),
    ("significance_test", 1e-5),
    ("score_threshold", 0.75),
)
_WINDOW_METHODS = ("suss", "fft", "acf")


class ClaSPSegmenter(Segmenter):
    """ClaSP binary segmentation (claspy) behind the Segmenter interface.

    See the module docstring for the signal, the window and the tuning.

    Parameters
    ----------
    signal : {"pos+vel", "pos", "vel", "direction", "speed"}
    window_size : "train", "suss", "fft", "acf" or int
    window_fraction : float
        ``window_size="train"`` (untuned): the minimum segment as a fraction
        of the median training segment, in (0, 1].
    n_segments : "learn", "train" or int
    validation : {"auto", "significance_test", "score_threshold"} or None
        claspy's test of a split (None: accept every split).
    threshold : "default" or float
        Its threshold (claspy's default: p = 1e-15 for univariate, 1e-30 for
        multivariate series; score 0.75).
    excl_radius, k_neighbours, n_estimators, distance, score :
        claspy settings (``excl_radius > k_neighbours``).
    smooth_s, smooth_samples : float
        Gaussian smoothing of the velocity (standard deviation; samples win).
    direction_smooth_s, direction_smooth_samples : float
        Smoothing of the ``"smooth_direction"`` signal.
    downsample : int
        Keep every ``downsample``-th sample.
    n_jobs : int
        claspy threads (1: deterministic and friendly to parallel benchmarks).
    random_state : int
        claspy's seed.
    tune : bool
        Choose the window fraction / validation on the training boundaries.
    margin_s, margin_samples : float, int
        Tuning margin.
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
    window_size_ : int or str
        Window in (downsampled) samples, or claspy's method name.
    window_fraction_ : float or None
    validation_ : str or None
    threshold_ : str or float
    median_segment_ : float or None
        Median training segment length in (downsampled) samples.
    smooth_, direction_smooth_ : float
        Smoothing widths in samples.
    tuning_score_ : float or None
    tuning_table_ : list of dict
    """

    supervised = False
    has_proba = False
    min_length = 3
    #: skipped by the fast contract tests: claspy compiles for 25-40 s per process
    slow = True

    def __init__(
        self,
        signal: str = "pos+vel",
        window_size="train",
        window_fraction: float = 0.5,
        n_segments="learn",
        validation: str | None = "auto",
        threshold="default",
        excl_radius: int = 5,
        k_neighbours: int = 3,
        n_estimators: int = 10,
        distance: str = "znormed_euclidean_distance",
        score: str = "roc_auc",
        smooth_s: float | None = 0.02,
        smooth_samples: float | None = None,
        direction_smooth_s: float | None = 0.1,
        direction_smooth_samples: float | None = None,
        downsample: int = 1,
        n_jobs: int = 1,
        random_state: int = 2357,
        tune: bool = True,
        margin_s: float | None = 0.1,
        margin_samples: int | None = None,
        max_tune: int | None = 10,
        seed: int = 0,
        fit_rate="movement",
    ):
        self.signal = signal
        self.window_size = window_size
        self.window_fraction = window_fraction
        self.n_segments = n_segments
        self.validation = validation
        self.threshold = threshold
        self.excl_radius = excl_radius
        self.k_neighbours = k_neighbours
        self.n_estimators = n_estimators
        self.distance = distance
        self.score = score
        self.smooth_s = smooth_s
        self.smooth_samples = smooth_samples
        self.direction_smooth_s = direction_smooth_s
        self.direction_smooth_samples = direction_smooth_samples
        self.downsample = downsample
        self.n_jobs = n_jobs
        self.random_state = random_state
        self.tune = tune
        self.margin_s = margin_s
        self.margin_samples = margin_samples
        self.max_tune = max_tune
        self.seed = seed
        self.fit_rate = fit_rate

    @classmethod
    def _get_test_params(cls) -> dict:
        return {
            "n_estimators": 2,
            "smooth_samples": 2.0,
            "direction_smooth_samples": 10.0,
            "margin_samples": 10,
            "max_tune": 3,
        }

    @classmethod
    def _get_recovery_params(cls) -> dict:
        # the contract's recovery check: the defaults (the tiny settings above
        # are too small to say anything about ClaSP's accuracy)
        return {}

    # ----------------------------------------------------------- settings
    @staticmethod
    def _is_int(v) -> bool:
        return not isinstance(v, bool) and isinstance(v, int | np.integer)

    def _check_settings(self) -> None:
        if self.signal not in SIGNALS:
            raise ValueError(f"signal must be one of {SIGNALS}; got {self.signal!r}")
        ws = self.window_size
        if self._is_int(ws):
            if ws < 3:
                raise ValueError(f"window_size must be >= 3 samples; got {ws}")
        elif ws not in ("train", *_WINDOW_METHODS):
            raise ValueError(
                f"window_size must be 'train', one of {_WINDOW_METHODS} or an int; got {ws!r}"
            )
        if not (0 < self.window_fraction <= 1):
            raise ValueError(f"window_fraction must be in (0, 1]; got {self.window_fraction!r}")
        ns = self.n_segments
        if self._is_int(ns):
            if ns < 1:
                raise ValueError(f"n_segments must be >= 1; got {ns}")
        elif ns not in ("learn", "train"):
            raise ValueError(f"n_segments must be 'learn', 'train' or an int; got {ns!r}")
        if self.validation not in ("auto", "significance_test", "score_threshold", None):
            raise ValueError(
                "validation must be 'auto', 'significance_test', 'score_threshold' or None; "
                f"got {self.validation!r}"
            )
        for name in ("excl_radius", "k_neighbours", "n_estimators", "n_jobs"):
            v = getattr(self, name)
            if not self._is_int(v) or v < 1:
                raise ValueError(f"{name} must be an integer >= 1; got {v!r}")
        if self.excl_radius <= self.k_neighbours:
            raise ValueError(
                f"excl_radius ({self.excl_radius}) must be larger than k_neighbours "
                f"({self.k_neighbours}) (claspy)"
            )
        k = self.downsample
        if not self._is_int(k) or k < 1:
            raise ValueError(f"downsample must be an integer >= 1; got {k!r}")

    # --------------------------------------------------------------- core
    def _series(self, x: np.ndarray) -> np.ndarray:
        sigma = float(self.smooth_)
        if self.signal == "speed":
            f = np.linalg.norm(trajectory_features(x, "vel", sigma), axis=1)[:, None]
        else:
            f = trajectory_features(x, self.signal, sigma, float(self.direction_smooth_))
        return np.ascontiguousarray(f[:: int(self.downsample)])

    def _window(self, fraction: float):
        if self.window_size != "train":
            return self.window_size
        if self.median_segment_ is None:
            return "suss"
        return max(3, int(round(fraction * self.median_segment_ / self.excl_radius)))

    def _segment_one(self, f: np.ndarray, window, validation, threshold) -> np.ndarray:
        from claspy.segmentation import BinaryClaSPSegmentation

        n = len(f)
        empty = np.zeros(0, dtype=np.int64)
        if self._is_int(window) and n < 2 * int(window) * int(self.excl_radius):
            return empty
        if n < 2 * 3 * int(self.excl_radius) or np.all(np.ptp(f, axis=0) <= 0):
            return empty
        if self.n_segments == "train":
            if self.median_segment_ is None:
                n_seg = "learn"
            else:
                n_seg = max(1, int(round(n / self.median_segment_)))
        else:
            n_seg = self.n_segments
        if f.shape[1] == 1:
            f = f[:, 0]
        clasp = BinaryClaSPSegmentation(
            n_segments=n_seg,
            n_estimators=int(self.n_estimators),
            window_size=window,
            k_neighbours=int(self.k_neighbours),
            distance=self.distance,
            score=self.score,
            validation=validation,
            threshold=threshold,
            excl_radius=int(self.excl_radius),
            n_jobs=int(self.n_jobs),
            random_state=int(self.random_state),
        )
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            cps = clasp.fit_predict(f)
        return np.asarray(cps, dtype=np.int64).reshape(-1) * int(self.downsample)

    # ---------------------------------------------------------------- fit
    def _fit(self, X, boundaries, labels, dt) -> None:
        self._check_settings()
        self.smooth_ = float_samples(self.smooth_s, self.smooth_samples, dt, "smooth")
        self.direction_smooth_ = float_samples(
            self.direction_smooth_s, self.direction_smooth_samples, dt, "direction_smooth"
        )
        k = int(self.downsample)
        self.median_segment_ = (
            None
            if boundaries is None
            else median_segment_length(boundaries, [len(x) for x in X]) / k
        )
        self.window_fraction_ = float(self.window_fraction) if self.window_size == "train" else None
        if self.validation == "auto":
            self.validation_, self.threshold_ = VALIDATION_GRID[0]
            if self.threshold != "default":
                self.threshold_ = self.threshold
        else:
            self.validation_, self.threshold_ = self.validation, self.threshold
        self.window_size_ = self._window(float(self.window_fraction))
        self.tuning_score_ = None
        self.tuning_table_ = []
        tune_window = self.window_size == "train"
        tune_validation = self.validation == "auto"
        if boundaries is None or not self.tune or not (tune_window or tune_validation):
            return
        margin = tuning_margin(self, dt)
        fracs = WINDOW_FRACTION_GRID if tune_window else (self.window_fraction,)
        vals = VALIDATION_GRID if tune_validation else ((self.validation_, self.threshold_),)
        cands = [
            {"window_fraction": float(fr), "validation": v, "threshold": t}
            for fr in fracs
            for v, t in vals
        ]

        def predict(items, c):
            w = self._window(c["window_fraction"])
            return [self._segment_one(f, w, c["validation"], c["threshold"]) for f in items]

        res = grid_search(
            predict,
            X,
            boundaries,
            cands,
            margin,
            self.max_tune,
            self.seed,
            prepare=lambda xs: [self._series(x) for x in xs],
        )
        if tune_window:
            self.window_fraction_ = res.params["window_fraction"]
            self.window_size_ = self._window(self.window_fraction_)
        self.validation_ = res.params["validation"]
        self.threshold_ = res.params["threshold"]
        self.tuning_score_ = res.score
        self.tuning_table_ = res.table

    def _predict(self, X, dt):
        return [
            self._segment_one(self._series(x), self.window_size_, self.validation_, self.threshold_)
            for x in X
        ]
