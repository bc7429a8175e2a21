"""aeon's segmenters behind probseg's Segmenter interface (the ``aeon`` family).

``aeon:GreedyGaussianSegmenter``, ``aeon:InformationGainSegmenter``,
``aeon:HMMSegmenter``, ``aeon:BinSegmenter``, ``aeon:ClaSPSegmenter`` and any
other class of ``aeon.segmentation`` (aeon 1.6.0) by name are
``AeonSegmenter(estimator=NAME)``: the spec resolves through the entry point
``aeon = "baselines.aeon:family"`` of the group ``probseg.segmenter_families``
(:func:`family`). How each aeon class is called is in
:mod:`baselines.aeon_adapters`.

What is segmented
-----------------
Per trajectory, the feature signal of
:func:`baselines.changepoint.trajectory_features` (``"pos+vel"``,
``"pos"``, ``"vel"``, ``"direction"``, ``"smooth_direction"``: standardised
positions / velocities, or the velocity direction) or ``"speed"`` (the norm
of the smoothed velocity), computed at the data's rate and then decimated to
the working rate: every ``k``-th sample, ``k = downsample_``. With
``downsample="auto"``, ``k = floor(movement_dt / dt)`` (at least 1), the
scale of the movement of the training trajectories
(:func:`probseg.signal.movement_dt`, which keeps at least 40 samples in the
median training segment). aeon's segmenters are written in Python (numba for
ClaSP and E-Agglo) and grow with the square of the length or worse, so a
trajectory longer than ``P = max(max_samples, ceil(4 L))`` working samples
(``L`` the median training segment, below) is cut into ``ceil(n / P)``
equal pieces segmented one by one (a piece's edge is never a boundary): the
cost grows linearly with the length, and as a piece holds at least about
four segments, the cost per sample of the count-based segmenters does not
depend on ``L``. Boundaries
found at working index ``i`` map back to ``i k``.

Number of segments and penalty
------------------------------
Segmenters that take a count (``GreedyGaussianSegmenter``,
``InformationGainSegmenter``, ``BinSegmenter``, ``ClaSPSegmenter``, ...) get,
per piece of ``n`` working samples, ``max(1, round(n / (scale L)))``
segments, ``L`` the median training segment length (working samples), at
most ``n // min_size``; ``n_segments=int`` fixes the count of every
trajectory instead; with neither training boundaries nor ``n_segments``
aeon's own default count is used. ``HMMSegmenter`` takes a ``penalty``, the
cost of a boundary in nats (``HMM_PENALTY`` = 8 untuned), and ``n_states``
Gaussian states derived from each piece's own quantiles;
``EAggloSegmenter`` a penalty name (``"none"`` untuned). The window of
``ClaSPSegmenter`` / ``FLUSSSegmenter`` (``period_length``) is ``window``, or
``max(3, round(L / 4))``, or aeon's default 10 without ``L``.

Settings chosen on the training data
------------------------------------
With training boundaries and ``tune=True``, the shared procedure of
:mod:`baselines._tuning` (at most ``max_tune`` training pieces, F-score at
the tuning margin ``margin_s``) picks, from the product of

* the features, from ``feature_grid`` (``FEATURE_GRID``) when
  ``features="auto"``;
* for a count: ``scale`` from ``SCALE_GRID`` (1.4 .. 0.7, long segments
  first) when ``n_segments`` is None;
* for ``HMMSegmenter``: ``penalty`` from ``HMM_PENALTY_GRID`` (32 .. 2, the
  highest first) when ``penalty`` is None; for ``EAggloSegmenter`` the names
  of ``EAGGLO_PENALTIES``;

the candidate with the highest F (ties: the earliest, the most conservative).
The same piece is never segmented twice with the same arguments, and the
greedy members serve every count of a piece from one run
(:func:`~baselines.aeon_adapters.run_aeon_counts`). Without boundaries (or
with ``tune=False``) ``"auto"`` features are ``"pos+vel"`` and the scale 1.

Cost (``slow``)
---------------
``AeonSegmenter.slow`` is True for the class (its family holds slow members)
and, on an instance, says whether its estimator is slow (``SLOW``): ClaSP
and E-Agglo compile numba code on their first call in a process (3-40 s),
FLUSS too (stumpy, not installed here), Hidalgo runs 1000 Gibbs sweeps, and
an unlisted class is assumed slow. Greedy Gaussian, information gain, BinSeg,
the HMM and Random are not. Measured on one thread (sandwich tasks of about
8 s at 100 Hz; a 138 s recording at 120 Hz, working rate 30 Hz): predict
230-370 ms per task and 8.7 s for the recording (greedy Gaussian), 160-170
ms and 5.5 s (information gain), 20-25 ms and 0.5 s (BinSeg), 10 ms and
0.13 s (HMM); fit with tuning on 60 tasks 3-34 s.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from probseg.segmenters.base import Segmenter
from probseg.signal import median_segment_length, movement_dt, velocity

from ._tuning import float_samples, grid_search, tuning_margin
from .aeon_adapters import (
    EAGGLO_PENALTIES,
    aeon_class,
    aeon_segmenters,
    init_arguments,
    run_aeon,
    run_aeon_counts,
    takes_count,
    takes_penalty,
)
from .changepoint import FEATURES, trajectory_features

__all__ = [
    "AeonSegmenter",
    "FEATURE_GRID",
    "HMM_PENALTY",
    "HMM_PENALTY_GRID",
    "SCALE_GRID",
    "SIGNALS",
    "SLOW",
    "aeon_segmenters",
    "family",
]

SIGNALS = (*FEATURES, "speed")
#: feature signals tried by ``features="auto"``
FEATURE_GRID = ("pos", "pos+vel", "vel", "direction")
#: multipliers of the median training segment tried for a count (long segments first)
SCALE_GRID = (1.4, 1.2, 1.0, 0.85, 0.7, 0.55, 0.45)
#: HMM boundary penalties (nats) tried, the highest first
HMM_PENALTY_GRID = (32.0, 16.0, 8.0, 4.0, 2.0, 1.0, 0.5)
#: the HMM's penalty when it is not tuned
HMM_PENALTY = 8.0
#: estimator -> slow (first-call compilation or long sampling); unlisted: slow
SLOW = {
    "BinSegmenter": False,
    "ClaSPSegmenter": True,
    "EAggloSegmenter": True,
    "FLUSSSegmenter": True,
    "GreedyGaussianSegmenter": False,
    "HMMSegmenter": False,
    "HidalgoSegmenter": True,
    "InformationGainSegmenter": False,
    "RandomSegmenter": False,
}


def family(member: str) -> tuple[type[Segmenter], dict]:
    """``aeon:Member`` -> ``(AeonSegmenter, {"estimator": Member})``.

    Raises
    ------
    KeyError
        ``member`` is not a segmenter of ``aeon.segmentation`` (the message
        lists them).
    """
    names = aeon_segmenters()
    if member not in names:
        raise KeyError(
            f"aeon has no segmenter {member!r}; aeon.segmentation has: {', '.join(names)}"
        )
    return AeonSegmenter, {"estimator": member}


class _PerEstimator:
    """A capability that depends on the estimator: ``default`` on the class,
    the estimator's entry of ``table`` on an instance."""

    def __init__(self, table: dict, default):
        self.table = table
        self.default = default

    def __get__(self, obj, owner=None):
        if obj is None:
            return self.default
        return self.table.get(getattr(obj, "estimator", None), self.default)


class AeonSegmenter(Segmenter):
    """A segmenter of ``aeon.segmentation`` behind the Segmenter interface.

    See the module docstring for the signal, the working rate, the count,
    the penalty and the tuning.

    Parameters
    ----------
    estimator : str
        Class name in ``aeon.segmentation`` (checked by ``fit``; a wrong name
        raises ``ValueError`` listing aeon's segmenters).
    n_segments : int, optional
        Segments of every trajectory (>= 1), for the segmenters that take a
        count (the trajectory is then segmented whole, however long); None:
        from the median training segment (tuned), else aeon's default.
    penalty : float or str, optional
        ``HMMSegmenter``: cost of a boundary in nats (> 0);
        ``EAggloSegmenter``: one of ``EAGGLO_PENALTIES``. None: tuned, else
        ``HMM_PENALTY`` / ``"none"``. Other segmenters take none.
    n_states : int
        ``HMMSegmenter``'s hidden states, ``HidalgoSegmenter``'s manifolds (>= 2).
    features : {"auto", "pos+vel", "pos", "vel", "direction", "smooth_direction", "speed"}
    feature_grid : sequence of str, optional
        Features tried by ``"auto"`` (None: ``FEATURE_GRID``).
    window : int, optional
        ``period_length`` of ClaSP / FLUSS in working samples (>= 3).
    downsample : "auto" or int
        Working rate: keep every ``downsample``-th sample (``"auto"``: the
        movement's scale of the training data).
    max_samples : int
        Longest piece handed to aeon, in working samples (>= 20), unless four
        median training segments are longer.
    min_segment_s, min_segment_samples : float, int
        Shortest segment (BinSeg's ``min_size``, E-Agglo's initial blocks, the
        cap on the count), in seconds or data samples (samples win).
    smooth_s, smooth_samples : float
        Gaussian smoothing of the velocity (standard deviation; samples win).
    direction_smooth_s, direction_smooth_samples : float
        Smoothing of ``"smooth_direction"``.
    estimator_params : dict, optional
        Further constructor arguments of the aeon class (JSON-able, so that
        the model saves); they override the translated ones.
    tune : bool
        Choose features, scale / penalty on the training boundaries.
    margin_s, margin_samples : float, int
        Tuning margin.
    max_tune : int or None
        At most this many training pieces are used for tuning.
    seed : int
        Seed of the tuning subsample and aeon's ``random_state``.
    fit_rate : "movement", "data" or float
        The rate ``fit_recordings`` fits at (``Segmenter.fit_rate``).

    Attributes
    ----------
    downsample_ : int
    median_segment_ : float or None
        Median training segment in working samples.
    features_ : str
    scale_ : float or None
        Segment-length multiplier of the count (None: no count from ``L``).
    penalty_ : float, str or None
    window_ : int or None
    min_size_ : int
        Shortest segment in working samples.
    piece_samples_ : int
        Longest piece handed to aeon, in working samples.
    smooth_, direction_smooth_ : float
        Smoothing widths in data samples.
    tuning_score_ : float or None
    tuning_table_ : list of dict
    """

    supervised = False
    has_proba = False
    min_length = 3
    #: True on the class (the family holds slow members); per estimator on an instance
    slow: ClassVar[bool] = _PerEstimator(SLOW, True)  # type: ignore[assignment]

    def __init__(
        self,
        estimator: str = "GreedyGaussianSegmenter",
        n_segments: int | None = None,
        penalty=None,
        n_states: int = 3,
        features: str = "auto",
        feature_grid=None,
        window: int | None = None,
        downsample="auto",
        max_samples: int = 250,
        min_segment_s: float | None = 0.1,
        min_segment_samples: int | None = None,
        smooth_s: float | None = 0.02,
        smooth_samples: float | None = None,
        direction_smooth_s: float | None = 0.1,
        direction_smooth_samples: float | None = None,
        estimator_params: dict | None = None,
        tune: bool = True,
        margin_s: float | None = 0.1,
        margin_samples: int | None = None,
        max_tune: int | None = 10,
        seed: int = 0,
        fit_rate="movement",
    ):
        self.estimator = estimator
        self.n_segments = n_segments
        self.penalty = penalty
        self.n_states = n_states
        self.features = features
        self.feature_grid = feature_grid
        self.window = window
        self.downsample = downsample
        self.max_samples = max_samples
        self.min_segment_s = min_segment_s
        self.min_segment_samples = min_segment_samples
        self.smooth_s = smooth_s
        self.smooth_samples = smooth_samples
        self.direction_smooth_s = direction_smooth_s
        self.direction_smooth_samples = direction_smooth_samples
        self.estimator_params = estimator_params
        self.tune = tune
        self.margin_s = margin_s
        self.margin_samples = margin_samples
        self.max_tune = max_tune
        self.seed = seed
        self.fit_rate = fit_rate

    @classmethod
    def _get_test_params(cls) -> dict:
        # the HMM: the fastest member that recovers the contract's easy sample
        return {
            "estimator": "HMMSegmenter",
            "smooth_samples": 2.0,
            "direction_smooth_samples": 10.0,
            "margin_samples": 10,
            "max_tune": 5,
        }

    # ----------------------------------------------------------- settings
    @staticmethod
    def _is_int(v) -> bool:
        return not isinstance(v, bool) and isinstance(v, int | np.integer)

    def _check_settings(self, cls) -> None:
        name = cls.__name__
        if self.features != "auto" and self.features not in SIGNALS:
            raise ValueError(f"features must be 'auto' or one of {SIGNALS}; got {self.features!r}")
        if self.feature_grid is not None:
            grid = list(self.feature_grid)
            bad = [f for f in grid if f not in SIGNALS]
            if bad or not grid:
                raise ValueError(f"feature_grid must hold names from {SIGNALS}; got {bad or grid}")
        ns = self.n_segments
        if ns is not None:
            if not self._is_int(ns) or ns < 1:
                raise ValueError(f"n_segments must be an integer >= 1 or None; got {ns!r}")
            if not takes_count(cls):
                raise ValueError(
                    f"{name} takes no number of segments (n_segments={ns}); "
                    + ("it takes a penalty" if takes_penalty(cls) else "leave it None")
                )
        pen = self.penalty
        if pen is not None:
            if name == "HMMSegmenter":
                if isinstance(pen, bool | str) or not (np.isfinite(pen) and pen > 0):
                    raise ValueError(f"penalty must be a number > 0 for {name}; got {pen!r}")
            elif name == "EAggloSegmenter":
                if pen not in EAGGLO_PENALTIES:
                    raise ValueError(f"penalty must be one of {EAGGLO_PENALTIES}; got {pen!r}")
            else:
                raise ValueError(f"{name} takes no penalty (penalty={pen!r}); leave it None")
        if not self._is_int(self.n_states) or self.n_states < 2:
            raise ValueError(f"n_states must be an integer >= 2; got {self.n_states!r}")
        w = self.window
        if w is not None and (not self._is_int(w) or w < 3):
            raise ValueError(f"window must be an integer >= 3 or None; got {w!r}")
        k = self.downsample
        if k != "auto" and (not self._is_int(k) or k < 1):
            raise ValueError(f"downsample must be 'auto' or an integer >= 1; got {k!r}")
        m = self.max_samples
        if not self._is_int(m) or m < 20:
            raise ValueError(f"max_samples must be an integer >= 20; got {m!r}")
        extra = self.estimator_params
        if extra is not None:
            if not isinstance(extra, dict):
                raise ValueError(f"estimator_params must be a dict or None; got {extra!r}")
            known = set(init_arguments(cls))
            bad = sorted(set(extra) - known)
            if bad:
                raise ValueError(f"estimator_params: {name} has no {bad}; it takes {sorted(known)}")

    # --------------------------------------------------------------- core
    def _signal(self, x: np.ndarray, kind: str) -> np.ndarray:
        """Feature signal of ``x`` at the working rate, (n, C)."""
        if kind == "speed":
            f = np.linalg.norm(velocity(x, float(self.smooth_)), axis=1)[:, None]
        else:
            f = trajectory_features(x, kind, float(self.smooth_), float(self.direction_smooth_))
        return np.ascontiguousarray(f[:: int(self.downsample_)])

    def _jobs(self, n: int, scale, penalty) -> list[tuple[int, int, dict]]:
        """The pieces ``(lo, hi, knobs)`` of a working signal of ``n`` samples."""
        # a fixed count is the whole trajectory's: it is segmented in one piece
        parts = 1 if self.n_segments is not None else int(np.ceil(n / int(self.piece_samples_)))
        edges = np.linspace(0, n, parts + 1).round().astype(int)
        jobs = []
        for lo, hi in zip(edges[:-1], edges[1:], strict=True):
            length = int(hi - lo)
            if self.n_segments is not None:
                n_seg = int(self.n_segments)
            elif scale is not None:
                n_seg = max(1, int(round(length / (float(scale) * self.median_segment_))))
            else:
                n_seg = None
            if n_seg is not None:
                n_seg = min(n_seg, max(1, length // int(self.min_size_)))
            knobs = {
                "n_segments": n_seg,
                "penalty": penalty,
                "window": self.window_,
                "min_size": int(self.min_size_),
                "n_states": int(self.n_states),
                "seed": int(self.seed),
            }
            jobs.append((int(lo), int(hi), knobs))
        return jobs

    def _segment(
        self, f: np.ndarray, scale, penalty, cache=None, key=None, scales=()
    ) -> np.ndarray:
        """Boundaries in data samples of a working signal ``f`` (module docstring).

        Tuning passes a ``cache`` (and the ``key`` of ``f`` in it) and all the
        ``scales`` of its grid: a piece is then segmented once for the counts
        of every scale (:func:`~baselines.aeon_adapters.run_aeon_counts`).
        """
        cls = aeon_class(self.estimator)
        extra = dict(self.estimator_params or {})
        out = []
        for i, (lo, hi, knobs) in enumerate(self._jobs(len(f), scale, penalty)):
            n_seg = knobs["n_segments"]
            if cache is None:
                out.append(run_aeon(cls, f[lo:hi], knobs, extra) + lo)
                continue
            ck = (key, lo, hi, penalty)
            found = cache.setdefault(ck, {})
            if n_seg not in found:
                counts = {n_seg} | {
                    self._jobs(len(f), s, penalty)[i][2]["n_segments"] for s in scales
                }
                found.update(run_aeon_counts(cls, f[lo:hi], knobs, extra, list(counts)))
            out.append(found[n_seg] + lo)
        b = np.concatenate(out) if out else np.zeros(0, dtype=np.int64)
        return np.asarray(b, dtype=np.int64) * int(self.downsample_)

    # ---------------------------------------------------------------- fit
    def _fit(self, X, boundaries, labels, dt) -> None:
        cls = aeon_class(self.estimator)
        self._check_settings(cls)
        self.smooth_ = float_samples(self.smooth_s, self.smooth_samples, dt, "smooth")
        self.direction_smooth_ = float_samples(
            self.direction_smooth_s, self.direction_smooth_samples, dt, "direction_smooth"
        )
        lengths = [len(x) for x in X]
        if self.downsample == "auto":
            est = movement_dt(X, dt, boundaries)
            self.downsample_ = max(1, int(np.floor(est / (dt or 1.0) + 1e-9)))
        else:
            self.downsample_ = int(self.downsample)
        k = self.downsample_
        m = self._samples(self.min_segment_s, self.min_segment_samples, dt, "min_segment")
        if m < 1:
            raise ValueError(f"min_segment must be >= 1 sample; got {m}")
        self.min_size_ = max(2, int(np.ceil(m / k)))
        self.median_segment_ = (
            None if boundaries is None else median_segment_length(boundaries, lengths) / k
        )
        L = self.median_segment_
        self.piece_samples_ = int(self.max_samples)
        if L is not None:
            self.piece_samples_ = max(self.piece_samples_, int(np.ceil(4 * L)))
        if self.window is not None:
            self.window_ = int(self.window)
        elif L is not None and "period_length" in init_arguments(cls):
            self.window_ = max(3, int(round(L / 4)))
        else:
            self.window_ = None
        count = takes_count(cls) and self.n_segments is None and L is not None
        self.scale_ = 1.0 if count else None
        name = cls.__name__
        if self.penalty is not None:
            self.penalty_ = self.penalty
        elif name == "HMMSegmenter":
            self.penalty_ = HMM_PENALTY
        elif name == "EAggloSegmenter":
            self.penalty_ = "none"
        else:
            self.penalty_ = None
        self.features_ = "pos+vel" if self.features == "auto" else self.features
        self.tuning_score_ = None
        self.tuning_table_ = []
        if boundaries is None or not self.tune:
            return
        kinds = (
            list(self.feature_grid or FEATURE_GRID) if self.features == "auto" else [self.features]
        )
        scales = list(SCALE_GRID) if count else [self.scale_]
        if self.penalty is None and name == "HMMSegmenter":
            pens = list(HMM_PENALTY_GRID)
        elif self.penalty is None and name == "EAggloSegmenter":
            pens = list(EAGGLO_PENALTIES)
        else:
            pens = [self.penalty_]
        cands = [
            {"features": kind, "scale": s, "penalty": p}
            for kind in kinds
            for s in scales
            for p in pens
        ]
        if len(cands) == 1:
            return
        cache: dict = {}

        def prepare(xs):
            return [{kind: self._signal(x, kind) for kind in kinds} for x in xs]

        def predict(items, c):
            kind = c["features"]
            return [
                self._segment(it[kind], c["scale"], c["penalty"], cache, (j, kind), scales)
                for j, it in enumerate(items)
            ]

        res = grid_search(
            predict,
            X,
            boundaries,
            cands,
            tuning_margin(self, dt),
            self.max_tune,
            self.seed,
            prepare=prepare,
        )
        self.features_ = res.params["features"]
        self.scale_ = res.params["scale"]
        self.penalty_ = res.params["penalty"]
        self.tuning_score_ = res.score
        self.tuning_table_ = res.table

    def _predict(self, X, dt):
        return [
            self._segment(self._signal(x, self.features_), self.scale_, self.penalty_) for x in X
        ]
