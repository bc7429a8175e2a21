"""Penalised change-point detection with ruptures: KernelCPD and Pelt.

Both segmenters cut each trajectory where the statistics of a feature signal
change, minimising the sum of segment costs plus a penalty per change point
(``ruptures``; C. Truong, L. Oudre, N. Vayatis, "Selective review of offline
change point detection methods", Signal Processing 167, 2020).

Features (``features``), computed per trajectory
------------------------------------------------
The velocity ``v`` is the derivative of the Gaussian-smoothed trajectory
(standard deviation ``smooth_s``; 0: central differences), per sample.

* ``"pos+vel"``: positions and velocities, each column standardised over
  this trajectory (zero mean, unit standard deviation; a constant column
  becomes 0), so scale and units do not matter;
* ``"pos"`` / ``"vel"``: only one of the two, standardised the same way;
* ``"direction"``: the velocity direction ``v / (|v| + 0.05 q)`` with ``q``
  the 95th percentile of ``|v|`` over the trajectory: a unit vector while the
  movement is under way, shrinking to 0 at rest. A straight reach has a
  constant direction, so a change of direction (typical at a primitive
  boundary) is a change of mean that the costs see directly, whereas the
  bell-shaped speed of a reach makes a mean-shift model cut ``"vel"`` or
  ``"pos+vel"`` *inside* the movement;
* ``"smooth_direction"``: ``"direction"`` smoothed by a Gaussian of standard
  deviation ``direction_smooth_s`` (0.1 s): a speed-weighted local mean
  direction. It ignores the gradual turns of a curved reach (a bump half way)
  but keeps the abrupt turn at a stop;
* ``"auto"``: chosen on the training data among ``feature_grid`` (default
  ``FEATURE_GRID``), or ``"pos+vel"`` without training boundaries.

``downsample=k`` keeps every ``k``-th feature sample (after the smoothing);
change points found at index ``i`` map back to ``i k``.

Penalty
-------
The penalty handed to ruptures is ``penalty * c * log(n)``, ``n`` the number
of (downsampled) samples and ``c`` the number of feature columns for the
linear kernel / ``"l2"`` cost (whose cost per sample grows with the number of
unit-variance columns) and ``c = 1`` for the ``"rbf"`` kernel (cost per sample
at most 1): a BIC-like ``log n`` growth with the signal's length, with the
variance taken out by the standardisation. The multiplier ``penalty`` is
chosen on the training data.

Settings chosen on the training data
------------------------------------
With training boundaries and ``tune=True``, the shared procedure of
:mod:`baselines._tuning` picks (KernelCPD: ``kernel``,) ``features`` and
``penalty`` maximising the micro F-score at the tuning margin (``margin_s``,
default 0.1 s) on at most ``max_tune`` training pieces (trajectories, or runs
of whole segments of long ones). The grid is the product of the kernels
(KernelCPD with ``kernel="auto"``, the default: ``KERNELS``, linear first, so
a tie keeps the cheaper mean-shift model), the feature
candidates (``[features]`` unless ``"auto"``) and ``penalty_grid``
(KernelCPD: ``PENALTY_GRID``, 17 values ``10**-2 .. 10**2``, quarter decades;
Pelt: ``PELT_PENALTY_GRID``, 7 values ``10**-2 .. 10**1``, half decades,
because pure-Python Pelt is slow and slowest at high penalties). Candidates
run from the highest penalty down within each feature set, so a tie goes to
the larger penalty (fewer boundaries). Pelt's ``model``, ``min_segment``
and ``jump`` are not tuned. The rbf kernel matters on real recordings whose
segments differ in their distribution rather than their mean (motion capture:
CMU subject 86, F@0.25 s 0.17 with the linear kernel, 0.35 chosen per fold).

Cost
----
KernelCPD is ruptures' C implementation. Pelt is pure Python: its ``"l2"``
model is computed here from running sums (O(1) per segment, the same optimum
as ruptures' own l2 cost); the ``"rbf"`` model uses ruptures' cost,
O(segment length^2) per evaluation. Hence Pelt's defaults ``jump=5``, a
coarser penalty grid and ``max_tune=20``. Both grow with the square of a
trajectory's length; three things keep them bounded on long recordings:
``fit_recordings`` fits at the scale of the movement (``Segmenter.fit_rate``;
``min_segment_s`` and the smoothing are in seconds, so they follow the rate,
``jump`` counts samples at that rate), tuning runs on pieces of at most
``baselines._tuning.PIECE_SAMPLES`` samples, and the rbf kernel's ``gamma``
comes from :func:`median_gamma` on at most ``GAMMA_SAMPLES`` samples instead
of ruptures' full Gram matrix.
"""

from __future__ import annotations

import numpy as np
import ruptures as rpt
from ruptures.base import BaseCost
from ruptures.exceptions import BadSegmentationParameters, NotEnoughPoints
from scipy.ndimage import gaussian_filter1d

from probseg.segmenters.base import Segmenter
from probseg.signal import velocity

from ._tuning import float_samples, grid_search, tuning_margin

__all__ = [
    "KernelCPDSegmenter",
    "PeltSegmenter",
    "trajectory_features",
    "FEATURES",
    "FEATURE_GRID",
    "PENALTY_GRID",
    "PELT_PENALTY_GRID",
]

FEATURES = ("pos+vel", "pos", "vel", "direction", "smooth_direction")
#: feature sets tried by ``features="auto"``
FEATURE_GRID = ("pos+vel", "vel", "direction", "smooth_direction")
#: KernelCPD penalty multipliers (quarter decades, 1e-2 .. 1e2)
PENALTY_GRID = tuple(float(v) for v in np.logspace(-2, 2, 17))
#: Pelt penalty multipliers (half decades, 1e-2 .. 1e1)
PELT_PENALTY_GRID = tuple(float(v) for v in np.logspace(-2, 1, 7))
#: kernels tried by ``kernel="auto"`` (in this order: a tie goes to the linear one)
KERNELS = ("linear", "rbf")
#: the rbf kernel's median heuristic reads at most this many samples of a signal
GAMMA_SAMPLES = 1000
_DIRECTION_EPS = 0.05


def _standardise(f: np.ndarray) -> np.ndarray:
    sd = f.std(axis=0)
    ok = sd > 1e-12 * max(1.0, float(np.abs(f).max(initial=0.0)))
    out = np.zeros_like(f)
    out[:, ok] = (f[:, ok] - f[:, ok].mean(axis=0)) / sd[ok]
    return out


def trajectory_features(
    x: np.ndarray, kind: str, sigma: float, direction_sigma: float = 0.0
) -> np.ndarray:
    """Feature signal of one ``(T, D)`` trajectory (see the module docstring).

    Parameters
    ----------
    x : ndarray, shape (T, D)
    kind : {"pos+vel", "pos", "vel", "direction", "smooth_direction"}
    sigma : float
        Gaussian smoothing of the velocity, standard deviation in samples.
    direction_sigma : float
        Gaussian smoothing of the direction for ``"smooth_direction"``
        (samples).

    Returns
    -------
    ndarray, shape (T, n_features)
    """
    if kind not in FEATURES:
        raise ValueError(f"features must be one of {FEATURES} or 'auto'; got {kind!r}")
    if kind == "pos":
        return _standardise(x)
    v = velocity(x, sigma)
    if kind == "vel":
        return _standardise(v)
    if kind == "pos+vel":
        return _standardise(np.hstack([x, v]))
    speed = np.linalg.norm(v, axis=1)
    q = float(np.percentile(speed, 95))
    if not q > 0:
        return np.zeros_like(v)
    u = v / (speed + _DIRECTION_EPS * q)[:, None]
    if kind == "smooth_direction" and direction_sigma > 0:
        u = gaussian_filter1d(u, direction_sigma, axis=0, mode="nearest")
    return u


def median_gamma(f: np.ndarray) -> float:
    """The rbf kernel's ``gamma`` by the median heuristic, on a bounded sample.

    ``1 / median`` of the squared distances between all pairs of rows of
    ``f`` (1 when that median is 0), as ruptures computes it when no
    ``gamma`` is given, but on at most ``GAMMA_SAMPLES`` evenly spaced rows
    (every ``ceil(n / GAMMA_SAMPLES)``-th): ruptures' own heuristic builds
    the full ``n x n`` Gram matrix, 900 MB for a recording of 10 000
    samples. Signals of up to ``GAMMA_SAMPLES`` rows get ruptures' value.
    """
    from scipy.spatial.distance import pdist

    f = np.asarray(f, dtype=np.float64)
    f = f.reshape(-1, 1) if f.ndim == 1 else f
    step = max(1, int(np.ceil(len(f) / GAMMA_SAMPLES)))
    d = pdist(f[::step], metric="sqeuclidean")
    med = float(np.median(d)) if len(d) else 0.0
    return 1.0 / med if med != 0 else 1.0


class _CumsumL2Cost(BaseCost):
    """The ``"l2"`` cost (squared deviation from the segment mean) in O(1) per segment.

    Same value as ``ruptures.costs.CostL2`` (``n * sum of column variances``),
    computed from running sums ``sum x`` and ``sum |x|^2`` instead of a pass
    over the segment; pure-Python Pelt spends most of its time in this call.
    """

    model = "l2"

    def __init__(self):
        self.signal = None
        self.min_size = 1

    def fit(self, signal) -> _CumsumL2Cost:
        sig = np.asarray(signal, dtype=np.float64)
        self.signal = sig.reshape(-1, 1) if sig.ndim == 1 else sig
        n, d = self.signal.shape
        self._s1 = np.zeros((n + 1, d))
        np.cumsum(self.signal, axis=0, out=self._s1[1:])
        self._s2 = np.concatenate(
            [[0.0], np.cumsum(np.einsum("ij,ij->i", self.signal, self.signal))]
        )
        return self

    def error(self, start, end) -> float:
        n = end - start
        if n < self.min_size:
            raise NotEnoughPoints
        m = self._s1[end] - self._s1[start]
        return max(0.0, float(self._s2[end] - self._s2[start]) - float(m @ m) / n)


class _ChangePoint(Segmenter):
    """Shared machinery of the two ruptures segmenters."""

    supervised = False
    has_proba = False
    min_length = 3
    _default_penalty_grid: tuple = PENALTY_GRID

    # subclasses: _costs() -> the cost names to try (kernels / models);
    # _algo(min_size, f, cost) -> unfitted ruptures estimator for signal f;
    # _columns_factor(n_features, cost) -> the c of the penalty
    def _costs(self) -> list[str]:  # pragma: no cover - abstract
        raise NotImplementedError

    def _algo(self, min_size: int, f: np.ndarray, cost: str):  # pragma: no cover - abstract
        raise NotImplementedError

    def _columns_factor(self, n_features: int, cost: str) -> float:  # pragma: no cover
        raise NotImplementedError

    def _check_common(self) -> None:
        if self.features != "auto" and self.features not in FEATURES:
            raise ValueError(f"features must be one of {FEATURES} or 'auto'; got {self.features!r}")
        if self.feature_grid is not None:
            bad = [f for f in self.feature_grid if f not in FEATURES]
            if bad or len(self.feature_grid) == 0:
                raise ValueError(f"feature_grid must hold names from {FEATURES}; got {bad}")
        if not (np.isfinite(self.penalty) and self.penalty > 0):
            raise ValueError(f"penalty must be a number > 0; got {self.penalty!r}")
        if self.penalty_grid is not None:
            g = np.asarray(self.penalty_grid, dtype=float)
            if g.size == 0 or not np.all(np.isfinite(g)) or np.any(g <= 0):
                raise ValueError(f"penalty_grid must hold numbers > 0; got {self.penalty_grid!r}")
        k = self.downsample
        if isinstance(k, bool) or int(k) != k or k < 1:
            raise ValueError(f"downsample must be an integer >= 1; got {k!r}")

    # ------------------------------------------------------------- core
    def _signal(self, x: np.ndarray, kind: str) -> np.ndarray:
        f = trajectory_features(x, kind, float(self.smooth_), float(self.direction_smooth_))
        return f[:: int(self.downsample)]

    def _fitted_algo(self, f: np.ndarray, cost: str):
        """A ruptures estimator fitted to ``f``, or None when ``f`` is too short."""
        min_size = int(self.min_size_)
        if len(f) < 2 * min_size:
            return None
        return self._algo(min_size, f, cost).fit(f)

    def _run(self, algo, f: np.ndarray, penalty: float, cost: str) -> np.ndarray:
        if algo is None:
            return np.zeros(0, dtype=np.int64)
        pen = float(penalty) * self._columns_factor(f.shape[1], cost) * np.log(max(len(f), 2))
        try:
            bkps = algo.predict(pen=pen)
        except (BadSegmentationParameters, NotEnoughPoints):
            return np.zeros(0, dtype=np.int64)
        return np.asarray(bkps[:-1], dtype=np.int64) * int(self.downsample)

    # -------------------------------------------------------------- fit
    def _fit(self, X, boundaries, labels, dt) -> None:
        self._check_common()
        self._check_specific()
        self.smooth_ = float_samples(self.smooth_s, self.smooth_samples, dt, "smooth")
        self.direction_smooth_ = float_samples(
            self.direction_smooth_s, self.direction_smooth_samples, dt, "direction_smooth"
        )
        m = self._samples(self.min_segment_s, self.min_segment_samples, dt, "min_segment")
        if m < 1:
            raise ValueError(f"min_segment must be >= 1 sample; got {m}")
        self.min_size_ = max(1, int(np.ceil(m / int(self.downsample))))
        self.features_ = "pos+vel" if self.features == "auto" else self.features
        self.penalty_ = float(self.penalty)
        costs = self._costs()
        setattr(self, self._cost_attr, costs[0])
        self.tuning_score_ = None
        self.tuning_table_ = []
        if boundaries is None or not self.tune:
            return
        margin = tuning_margin(self, dt)
        kinds = (
            list(self.feature_grid or FEATURE_GRID) if self.features == "auto" else [self.features]
        )
        pens = sorted(
            (float(p) for p in (self.penalty_grid or self._default_penalty_grid)), reverse=True
        )
        key = self._cost_attr.rstrip("_")
        cands = [{key: c, "features": k, "penalty": p} for c in costs for k in kinds for p in pens]

        def prepare(xs):
            sigs = {k: [self._signal(x, k) for x in xs] for k in kinds}
            pairs = [(c, k) for c in costs for k in kinds]
            return {(c, k): [(f, self._fitted_algo(f, c)) for f in sigs[k]] for c, k in pairs}

        def predict(items, c):
            return [
                self._run(a, f, c["penalty"], c[key]) for f, a in items[(c[key], c["features"])]
            ]

        res = grid_search(
            predict, X, boundaries, cands, margin, self.max_tune, self.seed, prepare=prepare
        )
        setattr(self, self._cost_attr, res.params[key])
        self.features_ = res.params["features"]
        self.penalty_ = float(res.params["penalty"])
        self.tuning_score_ = res.score
        self.tuning_table_ = res.table

    def _check_specific(self) -> None:
        pass

    def _predict(self, X, dt):
        out = []
        for x in X:
            f = self._signal(x, self.features_)
            cost = getattr(self, self._cost_attr, None) or self._costs()[0]
            out.append(self._run(self._fitted_algo(f, cost), f, self.penalty_, cost))
        return out


class KernelCPDSegmenter(_ChangePoint):
    """Kernel change-point detection (``ruptures.KernelCPD``, C, penalised).

    See the module docstring for features, penalty and tuning.

    Parameters
    ----------
    kernel : {"auto", "linear", "rbf"}
        ``"linear"``: changes of the mean (the ``"l2"`` cost); ``"rbf"``:
        changes of the distribution (Gaussian kernel); ``"auto"``: chosen on
        the training data among ``KERNELS`` (``"linear"`` without training
        boundaries).
    gamma : float, optional
        rbf kernel parameter; None uses the median heuristic on each
        trajectory (:func:`median_gamma`).
    features : {"auto", "pos+vel", "pos", "vel", "direction"}
    penalty : float
        Penalty multiplier used when not tuned (> 0).
    min_segment_s, min_segment_samples : float, int
        Minimum segment length (ruptures ``min_size``) in seconds or samples
        (samples win).
    smooth_s, smooth_samples : float
        Gaussian smoothing of the velocity (standard deviation; samples win).
    direction_smooth_s, direction_smooth_samples : float
        Gaussian smoothing of ``"smooth_direction"`` (standard deviation).
    downsample : int
        Keep every ``downsample``-th sample.
    tune : bool
        Choose ``features`` and ``penalty`` on the training boundaries.
    feature_grid, penalty_grid : sequences, optional
        Tuning grids (None: ``FEATURE_GRID``, ``PENALTY_GRID``).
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
    features_ : str
    penalty_ : float
    min_size_ : int
        Minimum segment length in (downsampled) samples.
    smooth_, direction_smooth_ : float
        Smoothing widths in samples.
    tuning_score_ : float or None
    tuning_table_ : list of dict
    """

    def __init__(
        self,
        kernel: str = "auto",
        gamma: float | None = None,
        features: str = "auto",
        penalty: float = 1.0,
        min_segment_s: float | None = 0.1,
        min_segment_samples: int | None = None,
        smooth_s: float | None = 0.02,
        smooth_samples: float | None = None,
        direction_smooth_s: float | None = 0.1,
        direction_smooth_samples: float | None = None,
        downsample: int = 1,
        tune: bool = True,
        feature_grid=None,
        penalty_grid=None,
        margin_s: float | None = 0.1,
        margin_samples: int | None = None,
        max_tune: int | None = 50,
        seed: int = 0,
        fit_rate="movement",
    ):
        self.kernel = kernel
        self.gamma = gamma
        self.features = features
        self.penalty = penalty
        self.min_segment_s = min_segment_s
        self.min_segment_samples = min_segment_samples
        self.smooth_s = smooth_s
        self.smooth_samples = smooth_samples
        self.direction_smooth_s = direction_smooth_s
        self.direction_smooth_samples = direction_smooth_samples
        self.downsample = downsample
        self.tune = tune
        self.feature_grid = feature_grid
        self.penalty_grid = penalty_grid
        self.margin_s = margin_s
        self.margin_samples = margin_samples
        self.max_tune = max_tune
        self.seed = seed
        self.fit_rate = fit_rate

    @classmethod
    def _get_test_params(cls) -> dict:
        return {
            "min_segment_samples": 10,
            "smooth_samples": 2.0,
            "direction_smooth_samples": 10.0,
            "margin_samples": 10,
            "feature_grid": ("direction", "smooth_direction"),
            "penalty_grid": (0.5, 2.0),
            "max_tune": 5,
        }

    _cost_attr = "kernel_"

    def _check_specific(self) -> None:
        if self.kernel not in ("auto", *KERNELS):
            raise ValueError(f"kernel must be 'auto', 'linear' or 'rbf'; got {self.kernel!r}")
        if self.gamma is not None and not (np.isfinite(self.gamma) and self.gamma > 0):
            raise ValueError(f"gamma must be a number > 0 or None; got {self.gamma!r}")

    def _costs(self) -> list[str]:
        return list(KERNELS) if self.kernel == "auto" else [self.kernel]

    def _algo(self, min_size: int, f: np.ndarray, cost: str):
        params = None
        if cost == "rbf":
            params = {"gamma": self.gamma if self.gamma is not None else median_gamma(f)}
        return rpt.KernelCPD(kernel=cost, min_size=min_size, params=params)

    def _columns_factor(self, n_features: int, cost: str) -> float:
        return float(n_features) if cost == "linear" else 1.0


class PeltSegmenter(_ChangePoint):
    """Pelt change-point detection (``ruptures.Pelt``, pure Python, penalised).

    See the module docstring for features, penalty and tuning. With the
    ``"l2"`` model and ``jump=1`` it solves the same problem as
    :class:`KernelCPDSegmenter` with the linear kernel, far more slowly;
    ``jump`` restricts change points to every ``jump``-th (downsampled)
    sample.

    Parameters
    ----------
    model : {"l2", "rbf"}
    jump : int
        Grid of admissible change points, in (downsampled) samples (>= 1).
    features, penalty, min_segment_s, min_segment_samples, smooth_s, ... :
        All other settings as for :class:`KernelCPDSegmenter` (``penalty_grid`` defaults to
        ``PELT_PENALTY_GRID``, ``max_tune`` to 20).

    Attributes
    ----------
    features_, penalty_, min_size_, smooth_, direction_smooth_, tuning_score_, tuning_table_ :
        As for :class:`KernelCPDSegmenter`.
    """

    _default_penalty_grid = PELT_PENALTY_GRID

    def __init__(
        self,
        model: str = "l2",
        jump: int = 5,
        features: str = "auto",
        penalty: float = 1.0,
        min_segment_s: float | None = 0.1,
        min_segment_samples: int | None = None,
        smooth_s: float | None = 0.02,
        smooth_samples: float | None = None,
        direction_smooth_s: float | None = 0.1,
        direction_smooth_samples: float | None = None,
        downsample: int = 1,
        tune: bool = True,
        feature_grid=None,
        penalty_grid=None,
        margin_s: float | None = 0.1,
        margin_samples: int | None = None,
        max_tune: int | None = 20,
        seed: int = 0,
        fit_rate="movement",
    ):
        self.model = model
        self.jump = jump
        self.features = features
        self.penalty = penalty
        self.min_segment_s = min_segment_s
        self.min_segment_samples = min_segment_samples
        self.smooth_s = smooth_s
        self.smooth_samples = smooth_samples
        self.direction_smooth_s = direction_smooth_s
        self.direction_smooth_samples = direction_smooth_samples
        self.downsample = downsample
        self.tune = tune
        self.feature_grid = feature_grid
        self.penalty_grid = penalty_grid
        self.margin_s = margin_s
        self.margin_samples = margin_samples
        self.max_tune = max_tune
        self.seed = seed
        self.fit_rate = fit_rate

    @classmethod
    def _get_test_params(cls) -> dict:
        return {
            "jump": 5,
            "min_segment_samples": 10,
            "smooth_samples": 2.0,
            "direction_smooth_samples": 10.0,
            "margin_samples": 10,
            "features": "smooth_direction",
            "penalty_grid": (0.5, 2.0),
            "max_tune": 5,
        }

    def _check_specific(self) -> None:
        if self.model not in ("l2", "rbf"):
            raise ValueError(f"model must be 'l2' or 'rbf'; got {self.model!r}")
        j = self.jump
        if isinstance(j, bool) or int(j) != j or j < 1:
            raise ValueError(f"jump must be an integer >= 1; got {j!r}")

    _cost_attr = "model_"

    def _costs(self) -> list[str]:
        return [self.model]

    def _algo(self, min_size: int, f: np.ndarray, cost: str):
        if cost == "l2":
            return rpt.Pelt(custom_cost=_CumsumL2Cost(), min_size=min_size, jump=int(self.jump))
        return rpt.Pelt(model=cost, min_size=min_size, jump=int(self.jump))

    def _columns_factor(self, n_features: int, cost: str) -> float:
        return float(n_features) if cost == "l2" else 1.0
