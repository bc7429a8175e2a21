"""How each segmenter of ``aeon.segmentation`` is called by :mod:`baselines.aeon`.

aeon's segmenters differ in what they take (a number of change points, of
segments or of regimes; a penalty; a window; emission densities), in the
series they accept (univariate only, multivariate only, both) and in what
they return (change points, or one segment label per sample). This module
translates probseg's few settings into each one's constructor arguments,
shapes the feature signal into a series it accepts, and turns its output into
interior boundaries. It reads aeon 1.6.0's own signatures and tags, so a
segmenter of aeon that is not listed below still runs when its arguments fit
the generic rules.

Constructor arguments (all at the working rate, :mod:`baselines.aeon`)
----------------------------------------------------------------------
Generic, by the name of the argument in aeon's signature:

* ``n_cps`` / ``k_max`` (change points) get ``n - 1``, ``n_regimes`` /
  ``n_segments`` get ``n``, ``n`` the number of segments of the piece; when
  ``n`` is unknown (no training boundaries, no ``n_segments``) they keep
  aeon's defaults;
* ``period_length`` gets the window (samples);
* ``min_size`` gets the minimum segment and ``jump`` 1 (every sample may be
  a change point);
* ``random_state`` / ``seed`` get the segmenter's ``seed``.

Special cases:

* ``HMMSegmenter`` needs emission densities and a transition matrix
  (:func:`hmm_arguments`): ``n_states`` Gaussians whose means are the
  quantiles ``(s + 1/2) / n_states`` of the piece's own signal and whose
  common standard deviation is the mean spacing of those means (so
  neighbouring states overlap by one standard deviation); staying in a state
  has probability ``1 - q`` and each switch ``q / (n_states - 1)`` with
  ``q = exp(-penalty)``: ``penalty`` is the cost of a boundary in nats. The
  densities are floored at ``1e-300`` so that no sample has probability 0
  (aeon's Viterbi takes logarithms);
* ``InformationGainSegmenter`` gets ``step=1`` (every sample is a
  candidate) and, as input, every column min-max scaled to [0, 1] beside
  its complement ``1 - column`` (the augmentation of Sadri et al. 2017: the
  entropy needs non-negative values and every row then has the same sum);
* ``EAggloSegmenter`` starts from blocks of ``min_size`` samples
  (``member``), which bounds its cost by ``(n / min_size)^2`` instead of
  ``n^2``, and takes the penalty by name (``"len_penalty"``,
  ``"mean_diff_penalty"``; ``"none"``: no penalty);
* ``HidalgoSegmenter`` gets ``K = n_states`` manifolds.

Series shape
------------
By aeon's tags: a univariate-only segmenter (``BinSegmenter``,
``ClaSPSegmenter``, ``HMMSegmenter``, ``FLUSSSegmenter``) gets the first
principal component of the feature signal (:func:`first_component`); a
multivariate-only one (``GreedyGaussianSegmenter``, ``HidalgoSegmenter``)
given a single column gets that column and its reflection ``max - column``
beside it (the augmentation aeon's own documentation suggests).

Output
------
Segmenters with the tag ``returns_dense`` give change points (aeon's name
for the sparse list); the others give one label per sample, and a boundary
is every index whose label differs from the previous one
(:func:`boundaries_from_output`).
"""

from __future__ import annotations

import inspect
import math
import warnings

import numpy as np

__all__ = [
    "COUNT_ARGUMENTS",
    "EAGGLO_PENALTIES",
    "aeon_class",
    "aeon_segmenters",
    "boundaries_from_output",
    "first_component",
    "hmm_arguments",
    "init_arguments",
    "run_aeon",
    "run_aeon_counts",
    "series_for",
    "takes_count",
    "takes_penalty",
]

#: constructor arguments holding a count, and what they count minus the
#: number of segments (-1: change points, 0: segments / regimes)
COUNT_ARGUMENTS = {"n_cps": -1, "k_max": -1, "n_regimes": 0, "n_segments": 0}
#: the penalty names of ``EAggloSegmenter`` ("none": no penalty)
EAGGLO_PENALTIES = ("none", "len_penalty", "mean_diff_penalty")
#: segmenters whose penalty this module translates
PENALISED = ("HMMSegmenter", "EAggloSegmenter")
#: segmenters whose result for fewer segments is a stage of one run (:func:`run_aeon_counts`)
NESTED = ("GreedyGaussianSegmenter", "InformationGainSegmenter", "ClaSPSegmenter")
#: densities below this are raised to it (aeon's Viterbi takes their logarithm)
DENSITY_FLOOR = 1e-300


# ----------------------------------------------------------------- classes
def aeon_segmenters() -> list[str]:
    """Names of the segmenter classes of ``aeon.segmentation``."""
    import aeon.segmentation as seg
    from aeon.segmentation.base import BaseSegmenter

    return sorted(
        name
        for name in seg.__all__
        if isinstance(getattr(seg, name), type)
        and issubclass(getattr(seg, name), BaseSegmenter)
        and getattr(seg, name) is not BaseSegmenter
    )


def aeon_class(name) -> type:
    """The class ``aeon.segmentation.<name>``; ``ValueError`` listing them otherwise."""
    names = aeon_segmenters()
    if not isinstance(name, str) or name not in names:
        raise ValueError(
            f"estimator {name!r} is not a segmenter of aeon.segmentation; "
            f"aeon has: {', '.join(names)}"
        )
    import importlib.util

    import aeon.segmentation as seg

    cls = getattr(seg, name)
    deps = _tag(cls, "python_dependencies", None) or []
    for dep in [deps] if isinstance(deps, str) else deps:
        module = dep.split("<")[0].split(">")[0].split("=")[0].split("!")[0].strip()
        if importlib.util.find_spec(module) is None:
            raise ValueError(
                f"estimator {name!r} needs the package {dep!r}, which is not installed "
                f"(pip install {dep})"
            )
    return cls


def init_arguments(cls) -> dict[str, inspect.Parameter]:
    """The keyword arguments of ``cls.__init__`` by name."""
    return {
        k: p
        for k, p in inspect.signature(cls.__init__).parameters.items()
        if k != "self" and p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)
    }


def takes_count(cls) -> bool:
    """True when the segmenter takes a number of segments or change points."""
    return cls.__name__ != "HMMSegmenter" and bool(set(init_arguments(cls)) & set(COUNT_ARGUMENTS))


def takes_penalty(cls) -> bool:
    """True when this module translates a penalty for the segmenter."""
    return cls.__name__ in PENALISED


def _tag(cls, name: str, default):
    return cls.get_class_tag(name, raise_error=False, tag_value_default=default)


# ------------------------------------------------------------------ series
def first_component(f: np.ndarray) -> np.ndarray:
    """Scores of the first principal component of ``f`` (T, C) -> (T,).

    Columns are centred (not scaled: the features are standardised already);
    the sign makes the largest loading positive, so the result does not
    depend on the SVD's sign convention. One column is returned as it is.
    """
    if f.shape[1] == 1:
        return f[:, 0].copy()
    c = f - f.mean(axis=0)
    _, _, vt = np.linalg.svd(c, full_matrices=False)
    v = vt[0]
    if v[np.argmax(np.abs(v))] < 0:
        v = -v
    return c @ v


def _unit_with_complement(f: np.ndarray) -> np.ndarray:
    lo = f.min(axis=0)
    span = np.ptp(f, axis=0)
    span[span <= 0] = 1.0
    g = (f - lo) / span
    return np.hstack([g, 1.0 - g])


def series_for(cls, f: np.ndarray) -> np.ndarray:
    """The series handed to ``cls`` for the feature signal ``f`` (module docstring)."""
    if cls.__name__ == "InformationGainSegmenter":
        return _unit_with_complement(f)
    univariate = _tag(cls, "capability:univariate", True)
    multivariate = _tag(cls, "capability:multivariate", False)
    if not multivariate:
        return first_component(f)
    if not univariate and f.shape[1] == 1:
        return np.hstack([f, f.max(axis=0) - f])
    return f


# --------------------------------------------------------------------- HMM
class _Gaussian:
    """A normal density with a floor, as the scalar callable aeon's HMM calls per sample."""

    def __init__(self, mean: float, sd: float):
        self.mean = float(mean)
        self.sd = float(sd)
        self._norm = 1.0 / (self.sd * math.sqrt(2.0 * math.pi))

    def __call__(self, x) -> float:
        z = (float(x) - self.mean) / self.sd
        return max(self._norm * math.exp(-0.5 * z * z), DENSITY_FLOOR)


def hmm_arguments(z: np.ndarray, n_states: int, penalty: float) -> dict:
    """``emission_funcs`` and ``transition_prob_mat`` of ``HMMSegmenter`` for ``z`` (T,).

    See the module docstring: quantile means, one shared standard deviation
    (the mean spacing of the means; the signal's own standard deviation when
    the means coincide, 1 for a constant signal), switching probability
    ``exp(-penalty)`` spread evenly over the other states.
    """
    s = int(n_states)
    means = np.quantile(z, (np.arange(s) + 0.5) / s)
    sd = float(np.mean(np.diff(means)))
    if not sd > 1e-12 * max(1.0, float(np.abs(z).max())):
        sd = float(np.std(z)) or 1.0
    q = math.exp(-float(penalty))
    trans = np.full((s, s), q / (s - 1))
    np.fill_diagonal(trans, 1.0 - q)
    return {"emission_funcs": [_Gaussian(m, sd) for m in means], "transition_prob_mat": trans}


# -------------------------------------------------------------------- call
def _arguments(cls, n: int, knobs: dict, extra: dict) -> dict:
    """Constructor arguments of ``cls`` for a piece of ``n`` samples."""
    sig = init_arguments(cls)
    name = cls.__name__
    kw: dict = {}
    n_seg = knobs.get("n_segments")
    for arg, offset in COUNT_ARGUMENTS.items():
        if arg in sig and n_seg is not None and name != "HMMSegmenter":
            kw[arg] = int(n_seg) + offset
    if "period_length" in sig and knobs.get("window") is not None:
        kw["period_length"] = int(knobs["window"])
    if "min_size" in sig:
        kw["min_size"] = int(knobs["min_size"])
    if "jump" in sig:
        kw["jump"] = 1
    for arg in ("random_state", "seed"):
        if arg in sig:
            kw[arg] = int(knobs["seed"])
    if name == "InformationGainSegmenter":
        kw["step"] = 1
    elif name == "EAggloSegmenter":
        kw["member"] = np.arange(n) // max(1, int(knobs["min_size"]))
        pen = knobs.get("penalty")
        kw["penalty"] = None if pen in (None, "none") else pen
    elif name == "HidalgoSegmenter":
        kw["K"] = int(knobs["n_states"])
    kw.update(extra)
    return kw


def boundaries_from_output(out, n: int, dense: bool, name: str) -> np.ndarray:
    """Interior boundaries (sorted, unique, ``0 < b < n``) from an aeon output.

    ``dense`` is aeon's ``returns_dense`` tag: change points when True, one
    label per sample when False (a boundary where the label changes).
    """
    if out is None:  # aeon's ClaSP returns nothing when the series is too short
        return np.zeros(0, dtype=np.int64)
    a = np.asarray(out).reshape(-1)
    if dense:
        b = a.astype(np.int64)
    else:
        if len(a) != n:
            raise ValueError(f"{name} gave {len(a)} labels for a series of {n} samples")
        b = np.flatnonzero(a[1:] != a[:-1]).astype(np.int64) + 1
    b = np.unique(b)
    return b[(b > 0) & (b < n)]


def _clean(b, n: int) -> np.ndarray:
    b = np.unique(np.asarray(b, dtype=np.int64).reshape(-1))
    return b[(b > 0) & (b < n)]


def run_aeon(cls, f: np.ndarray, knobs: dict, extra: dict) -> np.ndarray:
    """Boundaries that aeon's ``cls`` finds in one feature piece ``f`` (n, C).

    ``knobs``: ``n_segments`` (or None), ``penalty``, ``window``,
    ``min_size``, ``n_states``, ``seed``; ``extra``: constructor arguments
    that override the translated ones. A constant piece, or one with a single
    segment, gets no boundary without a call.
    """
    n_seg = knobs.get("n_segments")
    return run_aeon_counts(cls, f, knobs, extra, [n_seg])[n_seg]


def run_aeon_counts(cls, f: np.ndarray, knobs: dict, extra: dict, counts) -> dict:
    """:func:`run_aeon` for several numbers of segments at once: ``{count: boundaries}``.

    Greedy Gaussian, information gain and ClaSP add change points one at a
    time, so their result for ``c`` segments is a stage of the run for the
    largest count (``NESTED``; aeon 1.6.0 keeps the stages of the first two,
    ClaSP returns its change points in the order it found them): one call
    serves every count, with the same boundaries as one call per count (the
    tests check it). The others are called once per count.
    """
    n = len(f)
    empty = np.zeros(0, dtype=np.int64)
    counts = list(dict.fromkeys(counts))
    out: dict = {c: empty for c in counts}
    todo = [c for c in counts if c is None or c > 1]
    if not todo or n < 4 or np.all(np.ptp(f, axis=0) <= 0):
        return out
    x = series_for(cls, f)
    name = cls.__name__
    nested = name in NESTED and None not in todo and not (set(extra) & set(COUNT_ARGUMENTS))
    runs = [max(todo)] if nested else todo
    dense = bool(_tag(cls, "returns_dense", True))
    for c in runs:
        kw = _arguments(cls, n, {**knobs, "n_segments": c}, extra)
        if name == "HMMSegmenter":
            kw = {**hmm_arguments(x, knobs["n_states"], knobs["penalty"]), **kw}
        if name == "ClaSPSegmenter":
            stages = _clasp_stages(cls, kw, x)
        else:
            est, res = _call(cls, kw, x)
            if not nested:
                out[c] = boundaries_from_output(res, n, dense, name)
                continue
            if name == "GreedyGaussianSegmenter":
                # stage k: [0, change points..., n + 1] after k additions and adjustments
                inter = est.ggs._intermediate_change_points
                stages = [inter[min(k, len(inter) - 1)][1:-1] for k in range(c)]
            else:
                # stage k: [0, change points..., n] after k + 1 additions
                inter = est._igts.intermediate_results_
                stages = [[]] + [r.change_points[1:-1] for r in inter]
        if not nested:
            out[c] = _clean(stages[-1] if stages else [], n)
            continue
        for k in todo:
            out[k] = _clean(stages[min(k - 1, len(stages) - 1)] if stages else [], n)
    return out


def _clasp_stages(cls, kw: dict, x: np.ndarray) -> list:
    """ClaSP's change points as stages: entry ``k`` holds the first ``k``."""
    n = len(x)
    # aeon's ClaSP warns and returns nothing when the window leaves no room
    w = int(kw.get("period_length", 10))
    if n - w < 2 * float(kw.get("exclusion_radius", 0.05)) * n or n < 3 * w:
        return []
    # aeon 1.6.0's ClaSP splits ranges too short for its 3 nearest neighbours
    # and fails inside numba (ValueError / SystemError); its change points come
    # out in the order of a priority queue, so the run with one change point
    # fewer is the same run stopped earlier: retry with fewer until one succeeds
    for n_cps in range(int(kw.get("n_cps", 1)), 0, -1):
        try:
            _, res = _call(cls, {**kw, "n_cps": n_cps}, x)
        except (ValueError, SystemError):
            continue
        found = [] if res is None else [int(v) for v in np.asarray(res).reshape(-1)]
        return [found[:k] for k in range(len(found) + 1)]
    return []


def _call(cls, kw: dict, x: np.ndarray):
    est = cls(**kw)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return est, est.fit_predict(x, axis=0)
