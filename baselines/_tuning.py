"""Choosing the settings of the classic detectors on training data.

Every unsupervised baseline with tunable settings uses the same procedure
when it is fitted with ground-truth boundaries:

1. **Cut** long trajectories into pieces (:func:`tuning_pieces`): a
   trajectory longer than ``piece_samples`` (``PIECE_SAMPLES`` = 1000, or
   three median training segments when that is more) is cut at its
   ground-truth boundaries into runs of whole segments of at most that many
   samples (a longer segment on its own into equal chunks). The change-point
   costs grow with the square of a trajectory's length, so the pieces bound
   the cost of every candidate by ``max_tune`` times that of one piece
   however long the recordings; a trajectory of the generated benchmark
   tasks (under 1000 samples) is one piece, as before.
2. **Subsample** the pieces: at most ``max_tune``, drawn without
   replacement by ``numpy.random.default_rng(seed)`` and kept in their
   original order (all of them when there are fewer). The test data are never
   seen: only the ``X`` and ``boundaries`` handed to ``fit`` enter here.
3. **Evaluate** every candidate of a documented grid (a list of settings
   dicts, in a fixed order): predict the boundaries of the subsample with
   those settings and score them against the training boundaries with the
   micro-averaged neighbourhood F-score (:func:`probseg.metrics.f_score`) at
   the tuning margin (the baseline's ``margin_s`` / ``margin_samples``).
4. **Choose** the candidate with the highest F-score; ties go to the earliest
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
    "PIECE_SAMPLES",
    "TuningResult",
    "float_samples",
    "grid_candidates",
    "grid_search",
    "subsample",
    "tuning_margin",
    "tuning_pieces",
]

#: longest tuning piece in samples (at the fitted rate), unless three median
#: training segments are longer
PIECE_SAMPLES = 1000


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
    pieces : list of (int, int, int)
        The pieces tuned on: ``(trajectory, start, end)``.
    """

    params: dict
    score: float
    table: list = field(default_factory=list)
    indices: list = field(default_factory=list)
    pieces: list = field(default_factory=list)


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


def tuning_pieces(
    lengths: Sequence[int], boundaries: Sequence[np.ndarray], max_len: int | None
) -> list[tuple[int, int, int]]:
    """Pieces ``(trajectory, start, end)`` of at most ``max_len`` samples.

    A trajectory of at most ``max_len`` samples (or any, with ``max_len``
    None) is one piece. A longer one is cut at its ground-truth boundaries:
    whole segments are gathered while the piece stays within ``max_len``; a
    segment longer than ``max_len`` becomes ``ceil(length / max_len)`` chunks
    of equal length. The pieces tile every trajectory.
    """
    if max_len is not None and (int(max_len) != max_len or max_len < 2):
        raise ValueError(f"max_len must be an integer >= 2 or None; got {max_len!r}")
    out: list[tuple[int, int, int]] = []
    for i, (t, b) in enumerate(zip(lengths, boundaries, strict=True)):
        t = int(t)
        if max_len is None or t <= max_len:
            out.append((i, 0, t))
            continue
        edges = [0, *(int(v) for v in np.asarray(b, dtype=np.int64)), t]
        start = end = 0
        for nxt in edges[1:]:
            if nxt - start <= max_len:
                end = nxt
                continue
            if end > start:
                out.append((i, start, end))
                start = end
            if nxt - start > max_len:
                n = int(np.ceil((nxt - start) / max_len))
                cuts = np.linspace(start, nxt, n + 1).round().astype(int)
                out += [(i, int(a), int(c)) for a, c in zip(cuts[:-2], cuts[1:-1], strict=True)]
                start = int(cuts[-2])
            end = nxt
        out.append((i, start, end))
    return out


def piece_length(boundaries: Sequence[np.ndarray], lengths: Sequence[int]) -> int:
    """The longest tuning piece: ``PIECE_SAMPLES``, or three median segments when longer."""
    from probseg.signal import median_segment_length

    return max(PIECE_SAMPLES, int(np.ceil(3 * median_segment_length(boundaries, lengths))))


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
    piece_samples: int | None | str = "auto",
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
        At most this many pieces are used (None: all).
    seed : int
        Seed of the subsample.
    prepare : callable, optional
        Applied once to the subsampled pieces (e.g. to compute features
        shared by all candidates).
    piece_samples : int, None or "auto"
        Longest piece (:func:`tuning_pieces`; None: whole trajectories;
        ``"auto"``: :func:`piece_length`).

    Returns
    -------
    TuningResult
    """
    from probseg.metrics import f_score

    candidates = grid_candidates(grid)
    lengths = [len(x) for x in X]
    if piece_samples == "auto":
        piece_samples = piece_length(boundaries, lengths)
    pieces = tuning_pieces(lengths, boundaries, piece_samples)
    chosen = [pieces[k] for k in subsample(len(pieces), max_tune, seed)]
    xs, truth = [], []
    for i, lo, hi in chosen:
        b = np.asarray(boundaries[i], dtype=np.int64)
        xs.append(X[i][lo:hi])
        truth.append(b[(b > lo) & (b < hi)] - lo)
    items = prepare(xs) if prepare is not None else xs
    best, best_f, table = None, -np.inf, []
    for cand in candidates:
        pred = predict(items, cand)
        pred = [_clean(p, len(x)) for p, x in zip(pred, xs, strict=True)]
        f = float(f_score(truth, pred, margin=int(margin)).f)
        table.append({"params": _jsonable(cand), "f": f})
        if f > best_f + 1e-12:
            best, best_f = cand, f
    idx = sorted({i for i, _, _ in chosen})
    return TuningResult(params=dict(best), score=best_f, table=table, indices=idx, pieces=chosen)


def _clean(b, t: int) -> np.ndarray:
    b = np.unique(np.asarray(b, dtype=np.int64).reshape(-1))
    return b[(b > 0) & (b < t)]


def _jsonable(d: dict) -> dict:
    out = {}
    for k, v in d.items():
        out[k] = v.item() if isinstance(v, np.generic) else v
    return out
