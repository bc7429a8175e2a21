"""Choosing the settings of the classic detectors on training data.

Every unsupervised baseline with tunable settings uses the same procedure
when it is fitted with ground-truth boundaries:

1. **Subsample** the training set: at most ``max_tune`` trajectories, drawn
   without replacement by ``numpy.random.default_rng(seed)`` and kept in their
   original order (all of them when there are fewer). The test data are never
   seen: only the ``X`` and ``boundaries`` handed to ``fit`` enter here.
2. **Evaluate** every candidate of a documented grid (a list of settings
   dicts, in a fixed order): predict the boundaries of the subsample with
   those settings and score them against the training boundaries with the
   micro-averaged neighbourhood F-score (:func:`probseg.metrics.f_score`) at
   the tuning margin (the baseline's ``margin_s`` / ``margin_samples``).
3. **Choose** the candidate with the highest F-score; ties go to the earliest
   candidate of the grid (the grids are ordered so that the earlier of two
   equal candidates is the more conservative one, see each baseline).

The chosen settings become learned attributes of the segmenter (for example
``threshold_``, ``penalty_``, ``min_segment_``) together with
``tuning_score_`` (the training F-score of the chosen candidate) and
``tuning_table_`` (every candidate with its score, JSON-able).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "TuningResult",
    "float_samples",
    "grid_candidates",
    "grid_search",
    "subsample",
    "tuning_margin",
]


@dataclass
class TuningResult:
    """Outcome of :func:`grid_search`.

    Attributes
    ----------
    params : dict
        The chosen candidate.
    score : float
        Its micro F-score on the (subsampled) training data.
    table : list of dict
        Every candidate, in grid order, as ``{"params": ..., "f": ...}``.
    indices : list of int
        The training trajectories used (indices into the ``X`` given).
    """

    params: dict
    score: float
    table: list = field(default_factory=list)
    indices: list = field(default_factory=list)


def grid_candidates(grid: Mapping[str, Sequence] | Sequence[Mapping]) -> list[dict]:
    """Expand a grid into a list of settings dicts.

    A mapping ``{name: values}`` gives the Cartesian product in
    ``itertools.product`` order (the last name varies fastest); a sequence of
    dicts is taken as it is.
    """
    if isinstance(grid, Mapping):
        names = list(grid)
        values = [list(grid[n]) for n in names]
        for n, v in zip(names, values, strict=True):
            if len(v) == 0:
                raise ValueError(f"tuning grid: {n!r} has no values")
        return [dict(zip(names, combo, strict=True)) for combo in itertools.product(*values)]
    out = [dict(c) for c in grid]
    if not out:
        raise ValueError("tuning grid is empty")
    return out


def subsample(n: int, max_tune: int | None, seed) -> list[int]:
    """Indices of at most ``max_tune`` of ``n`` items, seeded, in increasing order."""
    if max_tune is None or n <= max_tune:
        return list(range(n))
    if int(max_tune) != max_tune or max_tune < 1:
        raise ValueError(f"max_tune must be a positive integer or None; got {max_tune!r}")
    rng = np.random.default_rng(seed)
    return sorted(int(i) for i in rng.choice(n, size=int(max_tune), replace=False))


def tuning_margin(segmenter, dt) -> int:
    """The tuning margin of ``segmenter`` in samples (``margin_samples`` or ``margin_s``)."""
    samples = segmenter.margin_samples
    if samples is not None:
        if int(samples) != samples or samples < 0:
            raise ValueError(f"margin_samples must be an integer >= 0; got {samples!r}")
        return int(samples)
    if segmenter.margin_s is None:
        raise ValueError("margin: give margin_s (seconds) or margin_samples")
    if dt is None:
        raise ValueError(
            f"margin_s={segmenter.margin_s} is in seconds but the data have no dt; "
            "give margin_samples instead (or fit with dt)"
        )
    if not (np.isfinite(segmenter.margin_s) and segmenter.margin_s >= 0):
        raise ValueError(f"margin_s must be a number >= 0; got {segmenter.margin_s!r}")
    return int(np.floor(segmenter.margin_s / dt + 1e-9))


def float_samples(seconds, samples, dt, name: str) -> float:
    """A non-negative duration setting (e.g. a smoothing width) in samples, as a float.

    ``samples`` wins when given; ``seconds`` is divided by ``dt`` (no
    flooring: widths need not be whole samples); ``None`` for both means 0.
    Seconds without a ``dt`` raise ``ValueError`` naming ``{name}_samples``.
    """
    if samples is not None:
        value = samples
    elif seconds is None:
        value = 0.0
    elif dt is None:
        raise ValueError(
            f"{name}_s={seconds} is in seconds but the data have no dt; "
            f"give {name}_samples instead (or fit with dt)"
        )
    else:
        value = float(seconds) / dt
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number; got {value!r}") from None
    if not (np.isfinite(value) and value >= 0):
        raise ValueError(
            f"{name} must be >= 0; got {name}_s={seconds!r}, {name}_samples={samples!r}"
        )
    return value


def grid_search(
    predict: Callable[[list, dict], list],
    X: Sequence[np.ndarray],
    boundaries: Sequence[np.ndarray],
    grid,
    margin: int,
    max_tune: int | None = 50,
    seed=0,
    prepare: Callable[[list], list] | None = None,
) -> TuningResult:
    """Choose the settings that maximise the training F-score (module docstring).

    Parameters
    ----------
    predict : callable ``(items, params) -> list of int arrays``
        Boundaries of every item of the subsample under the settings
        ``params``; ``items`` are the subsampled trajectories, or what
        ``prepare`` made of them.
    X, boundaries : lists
        Training trajectories and their ground-truth interior boundaries.
    grid : mapping or sequence of dicts
        Candidates (see :func:`grid_candidates`).
    margin : int
        Tuning margin in samples.
    max_tune : int or None
        At most this many trajectories are used (None: all).
    seed : int
        Seed of the subsample.
    prepare : callable, optional
        Applied once to the subsampled trajectories (e.g. to compute features
        shared by all candidates).

    Returns
    -------
    TuningResult
    """
    from probseg.metrics import f_score

    candidates = grid_candidates(grid)
    idx = subsample(len(X), max_tune, seed)
    xs = [X[i] for i in idx]
    truth = [np.asarray(boundaries[i], dtype=np.int64) for i in idx]
    items = prepare(xs) if prepare is not None else xs
    best, best_f, table = None, -np.inf, []
    for cand in candidates:
        pred = predict(items, cand)
        pred = [_clean(p, len(x)) for p, x in zip(pred, xs, strict=True)]
        f = float(f_score(truth, pred, margin=int(margin)).f)
        table.append({"params": _jsonable(cand), "f": f})
        if f > best_f + 1e-12:
            best, best_f = cand, f
    return TuningResult(params=dict(best), score=best_f, table=table, indices=idx)


def _clean(b, t: int) -> np.ndarray:
    b = np.unique(np.asarray(b, dtype=np.int64).reshape(-1))
    return b[(b > 0) & (b < t)]


def _jsonable(d: dict) -> dict:
    out = {}
    for k, v in d.items():
        out[k] = v.item() if isinstance(v, np.generic) else v
    return out
