"""Segmentation metrics: the neighbourhood F-score over boundaries (and the label scores).

Neighbourhood F-score
---------------------
The score of the paper compares the *interior* boundaries of a trajectory,
``0 < b < T`` (``b`` is the first index of a new segment; 0 and ``T`` are never
listed):

* a predicted boundary ``p`` is *compatible* with a ground-truth boundary
  ``t`` when ``|t - p| <= margin`` (inclusive), ``margin`` a number of samples;
* true positives (TP) are the pairs of a **maximum one-to-one matching** of
  compatible truths and predictions: each truth takes at most one prediction
  and each prediction serves at most one truth, and no other matching has more
  pairs;
* every prediction outside the matching is a false positive (FP), including a
  second prediction near a boundary that is already matched;
* every truth outside the matching is a false negative (FN).

Then ``p = TP / (TP + FP)``, ``r = TP / (TP + FN)`` and ``F = 2 p r / (p + r)``.

Why a sweep gives a maximum matching
------------------------------------
Each truth ``t`` can use exactly the predictions in the window
``[t - margin, t + margin]``: a bipartite graph between points on a line and
windows of one common length (a convex, indeed interval, bipartite graph).
Visiting the truths in increasing order and giving each one the *earliest*
still-unmatched prediction of its window is optimal. Exchange argument: let
``M`` be a maximum matching that agrees with the sweep on the first ``k``
truths, and let ``t`` be truth ``k + 1``, to which the sweep gives ``p``.

* If the sweep finds no prediction for ``t``, neither can ``M`` (every
  prediction of ``t``'s window that is free after the first ``k`` truths was
  seen by the sweep), so they agree on ``t``.
* If ``M`` gives ``t`` another prediction ``p'``, then ``p' > p`` (``p`` is the
  earliest free one). If ``p`` is free in ``M``, give ``p`` to ``t`` instead.
  If a later truth ``t'' >= t`` holds ``p`` in ``M``, swap: ``t`` takes ``p``
  and ``t''`` takes ``p'``, which lies in ``t''``'s window because
  ``t'' - margin <= p < p' <= t + margin <= t'' + margin``.
* If ``M`` leaves ``t`` unmatched, give it ``p`` (taking ``p`` from the later
  truth that held it, if any): the size does not drop.

Each step keeps ``M`` maximum and extends the agreement, so the sweep's
matching is maximum. Matching a truth to its *nearest* prediction instead is
not: with truths ``[10, 14]``, predictions ``[8, 11]`` and margin 3, truth 10
takes its nearest prediction 11 and leaves truth 14 nothing (TP = 1), while
10-8 and 14-11 give TP = 2. Visiting predictions in order and giving each its
nearest truth fails in the same way (truths ``[3, 8]``, predictions ``[6, 9]``,
margin 3: 6 takes 8, so 9 and 3 stay single).

The sweep costs ``O(n_true + n_pred)`` per trajectory.

Empty cases
-----------
Ratios whose denominator is zero are defined as follows, and the same rules
apply to one trajectory and to the sums over a data set:

* ``p = TP / (TP + FP)``, and ``p = 1`` when nothing is predicted (no
  prediction is wrong);
* ``r = TP / (TP + FN)``, and ``r = 1`` when there is no ground truth (no
  boundary can be missed);
* ``F = 2 p r / (p + r)``, and ``F = 0`` when ``p + r = 0``.

So, for one trajectory:

=====================  ===========  =====  =====  =====
ground truth           predictions  p      r      F
=====================  ===========  =====  =====  =====
none                   none         1      1      1
none                   some         0      1      0
some                   none         1      0      0
=====================  ===========  =====  =====  =====

``F`` always equals ``2 TP / (2 TP + FP + FN)``, with ``0 / 0 := 1``.

Averages over a data set
------------------------
The headline is the **micro** average: TP, FP and FN are summed over all
trajectories and the ratios are taken once (a trajectory with many boundaries
weighs more). The **macro** average is the mean of the per-trajectory values
(a trajectory with neither truth nor prediction counts as ``F = 1``).
Per-trajectory values are always returned.

Margins
-------
A margin is an ``int`` number of samples (``margin=``) or a duration in seconds
(``margin_s=`` with the data's ``dt``), converted as
``floor(seconds / dt + 1e-9)`` (``probseg._validation.seconds_to_samples``).
Data without a ``dt`` need margins in samples. ``dt`` may be one number or one
per trajectory (recordings may differ in rate).

Label scores
------------
The scores of segment names (per-sample label accuracy, adjusted Rand index,
majority accuracy per segment) live in :mod:`probseg.label_metrics`; they are
importable from here as well.

References
----------
The F-score as used in the paper "The Application of Deep Learning in
Movement Segmentation" (section on evaluation): "Segmentations within a
neighborhood of the ground truth are considered true positives, while more than
one determined segmentation within the neighborhood of the ground truth are
considered false positives."
"""

from __future__ import annotations

import numbers
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from probseg._validation import as_boundaries, n_steps_per_trajectory, seconds_to_samples
from probseg.label_metrics import (
    LabelScore,
    adjusted_rand_index,
    frame_labels,
    label_ari,
    label_scores,
    segment_label_accuracy,
    segment_majority_accuracy,
)

__all__ = [
    "BoundaryScore",
    "BoundaryCurve",
    "LabelScore",
    "PerTrajectoryScores",
    "match_boundaries",
    "f_score",
    "f_score_curve",
    "frame_labels",
    "segment_label_accuracy",
    "segment_majority_accuracy",
    "label_ari",
    "label_scores",
    "adjusted_rand_index",
    "bootstrap_f_interval",
]


# --------------------------------------------------------------------------- results


@dataclass(frozen=True)
class PerTrajectoryScores:
    """Boundary scores of every trajectory of a data set.

    Attributes
    ----------
    tp, fp, fn : ndarray of int64, shape (n_trajectories,)
        True positives, false positives and false negatives.
    precision, recall, f : ndarray of float64, shape (n_trajectories,)
        Ratios with the empty-case rules of the module docstring.
    margin : ndarray of int64, shape (n_trajectories,)
        The margin in samples used for each trajectory.
    """

    tp: np.ndarray
    fp: np.ndarray
    fn: np.ndarray
    precision: np.ndarray
    recall: np.ndarray
    f: np.ndarray
    margin: np.ndarray


@dataclass(frozen=True)
class BoundaryScore:
    """Neighbourhood F-score of a data set.

    Attributes
    ----------
    tp, fp, fn : int
        Sums over the data set.
    precision, recall, f : float
        Micro averages (ratios of the sums): the headline numbers.
    macro_precision, macro_recall, macro_f : float
        Means of the per-trajectory values.
    margin : int or None
        The margin in samples; ``None`` when it differs between trajectories
        (``margin_s`` with one ``dt`` per trajectory), see
        ``per_trajectory.margin``.
    n_trajectories : int
    per_trajectory : PerTrajectoryScores
    """

    tp: int
    fp: int
    fn: int
    precision: float
    recall: float
    f: float
    macro_precision: float
    macro_recall: float
    macro_f: float
    margin: int | None
    n_trajectories: int
    per_trajectory: PerTrajectoryScores

    def as_dict(self) -> dict:
        """The scalar fields as a plain dict (for tables and JSON)."""
        return {
            "tp": self.tp,
            "fp": self.fp,
            "fn": self.fn,
            "precision": self.precision,
            "recall": self.recall,
            "f": self.f,
            "macro_precision": self.macro_precision,
            "macro_recall": self.macro_recall,
            "macro_f": self.macro_f,
            "margin": self.margin,
            "n_trajectories": self.n_trajectories,
        }


@dataclass(frozen=True)
class BoundaryCurve:
    """Micro-averaged neighbourhood F-score as a function of the margin.

    Attributes
    ----------
    margins : ndarray of int64, shape (n_margins,)
        Margins in samples (for ``margins_s`` with one ``dt`` per trajectory,
        the margins of the first trajectory; see ``margins_s``).
    margins_s : ndarray of float64, shape (n_margins,) or None
        The margins in seconds, when they were given so.
    tp, fp, fn : ndarray of int64, shape (n_margins,)
    precision, recall, f : ndarray of float64, shape (n_margins,)
        Micro averages at each margin.
    macro_f : ndarray of float64, shape (n_margins,)
    """

    margins: np.ndarray
    margins_s: np.ndarray | None
    tp: np.ndarray
    fp: np.ndarray
    fn: np.ndarray
    precision: np.ndarray
    recall: np.ndarray
    f: np.ndarray
    macro_f: np.ndarray


# --------------------------------------------------------------------------- input checks


def _check_margin_samples(margin, name: str = "margin") -> int:
    if isinstance(margin, bool | np.bool_) or not isinstance(margin, numbers.Integral):
        raise ValueError(
            f"{name} is a number of samples and must be an int; got {margin!r} "
            f"({type(margin).__name__}). Give a duration in seconds as margin_s= with dt="
        )
    margin = int(margin)
    if margin < 0:
        raise ValueError(f"{name} must be >= 0 samples; got {margin}")
    return margin


def _margins_per_trajectory(margin, margin_s, dt, n_traj: int) -> np.ndarray:
    """Resolve ``margin`` / ``margin_s`` (+ ``dt``) into int64 samples, shape (n_traj,)."""
    if (margin is None) == (margin_s is None):
        raise ValueError(
            "give exactly one of margin (samples) and margin_s (seconds, with dt); "
            f"got margin={margin!r}, margin_s={margin_s!r}"
        )
    if margin is not None:
        return np.full(n_traj, _check_margin_samples(margin), dtype=np.int64)
    if (
        isinstance(margin_s, bool | np.bool_)
        or not isinstance(margin_s, numbers.Real)
        or not np.isfinite(margin_s)
        or margin_s < 0
    ):
        raise ValueError(f"margin_s must be a finite number of seconds >= 0; got {margin_s!r}")
    if dt is None:
        # seconds_to_samples raises the shared message: margins in samples for data without dt
        seconds_to_samples(margin_s, None, "margin_s")
    if np.ndim(dt) == 0:
        m = seconds_to_samples(float(margin_s), float(dt), "margin_s")
        return np.full(n_traj, m, dtype=np.int64)
    dts = list(dt)
    if len(dts) != n_traj:
        raise ValueError(
            f"dt must be one number or one per trajectory ({n_traj}); got {len(dts)} values"
        )
    return np.array(
        [seconds_to_samples(float(margin_s), d, f"margin_s (dt[{i}])") for i, d in enumerate(dts)],
        dtype=np.int64,
    )


def _raise_bad_boundaries(arr: np.ndarray, n_steps: int | None, name: str) -> None:
    """Raise the error for one trajectory's boundaries known to be invalid."""
    if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must hold finite integer sample indices; got {arr.tolist()}")
    if n_steps is not None:
        as_boundaries(arr, int(n_steps), name)  # raises with the shared message
    if arr.ndim != 1:
        raise ValueError(f"{name} must be a 1-D array of indices; got shape {arr.shape}")
    if not np.issubdtype(arr.dtype, np.integer) and not (
        np.issubdtype(arr.dtype, np.floating) and np.all(arr == np.round(arr))
    ):
        raise ValueError(f"{name} must hold integer sample indices; got dtype {arr.dtype}")
    a = arr.astype(np.int64)
    if np.any(np.diff(a) <= 0):
        raise ValueError(f"{name} must be sorted and unique; got {a.tolist()}")
    if a[0] <= 0:
        raise ValueError(f"{name} must be interior indices b > 0; got {a.tolist()}")
    raise ValueError(f"{name} is not a valid boundary array: {arr!r}")  # pragma: no cover


def _as_boundary_list(bs, name: str, n_steps: np.ndarray | None):
    """Validate a list of boundary arrays at once.

    Returns ``(values, counts)``: all boundaries concatenated (int64, shape
    (sum of counts,)) and the number per trajectory (int64, shape (n_traj,)).
    The checks are vectorised over the whole list; only when one fails is the
    culprit looked up trajectory by trajectory, for a message that names it.
    """
    arrs = []
    bad = None
    for i, b in enumerate(bs):
        a = np.asarray(b)
        if a.size == 0:
            a = np.zeros(0, dtype=np.int64)
        elif a.ndim != 1 or a.dtype.kind not in "iu":
            if (
                a.ndim == 1
                and a.dtype.kind == "f"
                and np.all(np.isfinite(a))
                and np.all(a == np.round(a))
            ):
                a = a.astype(np.int64)
            elif bad is None:
                bad = i
        arrs.append(a)
    n_traj = len(arrs)
    if bad is not None:
        _raise_bad_boundaries(
            arrs[bad], None if n_steps is None else n_steps[bad], f"{name}[{bad}]"
        )
    counts = np.fromiter((len(a) for a in arrs), dtype=np.int64, count=n_traj)
    values = np.concatenate(arrs).astype(np.int64, copy=False) if n_traj else np.zeros(0, int)
    if values.size == 0:
        return values, counts
    traj = np.repeat(np.arange(n_traj), counts)
    same = traj[1:] == traj[:-1]
    ok_sorted = np.diff(values)[same] > 0
    ok = values > 0
    if n_steps is not None:
        ok &= values < n_steps[traj]
    if not (ok.all() and ok_sorted.all()):
        bad_elem = np.zeros(values.size, dtype=bool)
        bad_elem[~ok] = True
        bad_elem[1:][same & (np.diff(values) <= 0)] = True
        i = int(traj[np.argmax(bad_elem)])
        _raise_bad_boundaries(arrs[i], None if n_steps is None else n_steps[i], f"{name}[{i}]")
    return values, counts


def _check_lists(true_list, pred_list) -> int:
    for name, lst in (("true_list", true_list), ("pred_list", pred_list)):
        if isinstance(lst, np.ndarray) and lst.ndim == 1 and lst.dtype != object:
            raise ValueError(
                f"{name} must be a list of boundary arrays (one per trajectory); got one 1-D "
                "array: wrap it in a list, or use match_boundaries for one trajectory"
            )
        if not isinstance(lst, Sequence | np.ndarray) or isinstance(lst, str):
            raise ValueError(
                f"{name} must be a list of boundary arrays (one per trajectory); "
                f"got {type(lst).__name__}"
            )
        if len(lst) > 0 and np.ndim(lst[0]) == 0:
            raise ValueError(
                f"{name} must be a list of boundary arrays (one per trajectory); its first "
                f"entry is a scalar ({lst[0]!r}): wrap one trajectory's boundaries in a list, "
                "or use match_boundaries"
            )
    if len(true_list) != len(pred_list):
        raise ValueError(
            "true_list and pred_list must hold one boundary array per trajectory each; "
            f"got {len(true_list)} and {len(pred_list)}"
        )
    if len(true_list) == 0:
        raise ValueError("true_list and pred_list must hold at least one trajectory; got none")
    return len(true_list)


# --------------------------------------------------------------------------- matching


def _sweep(true_vals: list, pred_vals: list, lo: list, hi: list) -> tuple[list, list]:
    """Greedy maximum matching of sorted truths to sorted predictions.

    Truth ``i`` may take any prediction in ``[lo[i], hi[i]]``; windows are
    sorted like the truths (one common width per trajectory, trajectories
    spaced far enough apart that no window reaches a neighbour). Each truth
    takes the earliest unmatched prediction of its window; see the module
    docstring for why this is a maximum matching.
    """
    ti_out, pj_out = [], []
    j, n = 0, len(pred_vals)
    for i in range(len(true_vals)):
        a = lo[i]
        while j < n and pred_vals[j] < a:
            j += 1
        if j == n:
            break
        if pred_vals[j] <= hi[i]:
            ti_out.append(i)
            pj_out.append(j)
            j += 1
    return ti_out, pj_out


def _match_many(tv, tc, pv, pc, margins):
    """Per-trajectory TP of many trajectories in one sweep.

    Parameters
    ----------
    tv, pv : ndarray of int64
        Concatenated truths and predictions (each trajectory sorted).
    tc, pc : ndarray of int64, shape (n_traj,)
        Counts per trajectory.
    margins : ndarray of int64, shape (n_traj,)

    Returns
    -------
    tp : ndarray of int64, shape (n_traj,)
    """
    n_traj = len(tc)
    if tv.size == 0 or pv.size == 0:
        return np.zeros(n_traj, dtype=np.int64)
    top = int(max(tv.max(), pv.max()))
    # a margin above the largest index changes nothing; clipping keeps offsets small
    m = np.minimum(margins, top)
    stride = top + 2 * int(m.max()) + 2
    offs = np.arange(n_traj, dtype=np.int64) * stride
    t_traj = np.repeat(np.arange(n_traj), tc)
    t_shift = tv + offs[t_traj]
    p_shift = pv + np.repeat(offs, pc)
    mt = m[t_traj]
    ti, _ = _sweep(
        t_shift.tolist(), p_shift.tolist(), (t_shift - mt).tolist(), (t_shift + mt).tolist()
    )
    return np.bincount(t_traj[ti], minlength=n_traj).astype(np.int64)


def _ratios(tp, fp, fn):
    """precision, recall, F with the module's empty-case rules (arrays or scalars)."""
    tp = np.asarray(tp, dtype=np.float64)
    fp = np.asarray(fp, dtype=np.float64)
    fn = np.asarray(fn, dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        p = np.where(tp + fp > 0, tp / (tp + fp), 1.0)
        r = np.where(tp + fn > 0, tp / (tp + fn), 1.0)
        f = np.where(p + r > 0, 2.0 * p * r / (p + r), 0.0)
    return p, r, f


def match_boundaries(
    true,
    pred,
    margin: int | None = None,
    *,
    margin_s: float | None = None,
    dt: float | None = None,
    n_steps: int | None = None,
    return_pairs: bool = False,
):
    """Match predicted to true boundaries of one trajectory (maximum matching).

    Parameters
    ----------
    true, pred : array-like of int, shape (n_true,) and (n_pred,)
        Sorted, unique interior boundaries (``0 < b``, and ``b < n_steps``
        when ``n_steps`` is given).
    margin : int, optional
        Neighbourhood half-width in samples, inclusive: ``|t - p| <= margin``.
    margin_s : float, optional
        The margin in seconds instead, converted with ``dt``.
    dt : float, optional
        Sampling period in seconds; needed with ``margin_s``.
    n_steps : int, optional
        Length ``T`` of the trajectory, to check ``b < T``.
    return_pairs : bool
        Also return the matched pairs.

    Returns
    -------
    tp, fp, fn : int
    pairs : ndarray of int64, shape (tp, 2)
        Only with ``return_pairs``: rows ``(i, j)`` meaning ``true[i]`` is
        matched to ``pred[j]``, in increasing order of both.

    Examples
    --------
    >>> match_boundaries([10, 14], [8, 11], margin=3)
    (2, 0, 0)
    >>> match_boundaries([50], [48, 52], margin=2)
    (1, 1, 0)
    """
    steps = None if n_steps is None else n_steps_per_trajectory(n_steps, 1)
    tv, _ = _as_boundary_list([true], "true", steps)
    pv, _ = _as_boundary_list([pred], "pred", steps)
    m = int(_margins_per_trajectory(margin, margin_s, dt, 1)[0])
    tl, pl = tv.tolist(), pv.tolist()
    ti, pj = _sweep(tl, pl, [t - m for t in tl], [t + m for t in tl])
    tp = len(ti)
    out = (tp, len(pl) - tp, len(tl) - tp)
    if return_pairs:
        pairs = np.array([ti, pj], dtype=np.int64).T.reshape(-1, 2)
        return (*out, pairs)
    return out


# --------------------------------------------------------------------------- F-score


def f_score(
    true_list,
    pred_list,
    margin: int | None = None,
    margin_s: float | None = None,
    dt=None,
    n_steps=None,
) -> BoundaryScore:
    """Neighbourhood F-score of a data set, micro-averaged.

    Parameters
    ----------
    true_list, pred_list : list of array-like of int, each shape (n_b,)
        Ground-truth and predicted interior boundaries, one array per
        trajectory, the same number of trajectories in both.
    margin : int, optional
        Neighbourhood half-width in samples (inclusive).
    margin_s : float, optional
        The margin in seconds instead; needs ``dt``.
    dt : float or sequence of float, optional
        Sampling period in seconds, one for all trajectories or one each.
    n_steps : int or sequence of int, optional
        Trajectory lengths, to check that boundaries are interior (``b < T``).

    Returns
    -------
    BoundaryScore
        Micro averages (``precision``, ``recall``, ``f``), macro averages and
        per-trajectory values. Empty cases follow the module docstring.

    Raises
    ------
    ValueError
        Unsorted, duplicate, non-integer or non-interior boundaries (the
        message names the trajectory), lists of different lengths, a margin
        that is negative or not an int, both or neither of ``margin`` and
        ``margin_s``, or ``margin_s`` without ``dt``.
    """
    n_traj = _check_lists(true_list, pred_list)
    margins = _margins_per_trajectory(margin, margin_s, dt, n_traj)
    steps = n_steps_per_trajectory(n_steps, n_traj)
    tv, tc = _as_boundary_list(true_list, "true_list", steps)
    pv, pc = _as_boundary_list(pred_list, "pred_list", steps)
    return _score(tv, tc, pv, pc, margins)


def _score(tv, tc, pv, pc, margins) -> BoundaryScore:
    tp = _match_many(tv, tc, pv, pc, margins)
    fp, fn = pc - tp, tc - tp
    p, r, f = _ratios(tp, fp, fn)
    TP, FP, FN = int(tp.sum()), int(fp.sum()), int(fn.sum())
    P, R, F = _ratios(TP, FP, FN)
    uniform = bool(np.all(margins == margins[0]))
    return BoundaryScore(
        tp=TP,
        fp=FP,
        fn=FN,
        precision=float(P),
        recall=float(R),
        f=float(F),
        macro_precision=float(p.mean()),
        macro_recall=float(r.mean()),
        macro_f=float(f.mean()),
        margin=int(margins[0]) if uniform else None,
        n_trajectories=len(tc),
        per_trajectory=PerTrajectoryScores(
            tp=tp, fp=fp, fn=fn, precision=p, recall=r, f=f, margin=margins
        ),
    )


def f_score_curve(
    true_list,
    pred_list,
    margins=None,
    margins_s=None,
    dt=None,
    n_steps=None,
) -> BoundaryCurve:
    """Micro-averaged neighbourhood F-score for each of several margins.

    With a maximum matching, TP can only grow with the margin, so precision,
    recall and F are all non-decreasing along the curve.

    Parameters
    ----------
    true_list, pred_list : list of array-like of int
        As in :func:`f_score`.
    margins : sequence of int, shape (n_margins,), optional
        Margins in samples.
    margins_s : sequence of float, shape (n_margins,), optional
        Margins in seconds instead; needs ``dt``.
    dt, n_steps :
        As in :func:`f_score`.

    Returns
    -------
    BoundaryCurve
        Arrays of shape ``(n_margins,)``, in the order the margins were given.
    """
    n_traj = _check_lists(true_list, pred_list)
    if (margins is None) == (margins_s is None):
        raise ValueError("give exactly one of margins (samples) and margins_s (seconds, with dt)")
    given = margins if margins is not None else margins_s
    if np.ndim(given) != 1 or len(given) == 0:
        raise ValueError(f"margins must be a non-empty 1-D sequence; got {given!r}")
    if margins is not None:
        rows = [_margins_per_trajectory(m, None, None, n_traj) for m in margins]
    else:
        rows = [_margins_per_trajectory(None, m, dt, n_traj) for m in margins_s]
    steps = n_steps_per_trajectory(n_steps, n_traj)
    tv, tc = _as_boundary_list(true_list, "true_list", steps)
    pv, pc = _as_boundary_list(pred_list, "pred_list", steps)
    scores = [_score(tv, tc, pv, pc, row) for row in rows]

    def col(attr, dtype):
        return np.array([getattr(s, attr) for s in scores], dtype=dtype)

    return BoundaryCurve(
        margins=np.array([row[0] for row in rows], dtype=np.int64),
        margins_s=None if margins_s is None else np.asarray(margins_s, dtype=np.float64),
        tp=col("tp", np.int64),
        fp=col("fp", np.int64),
        fn=col("fn", np.int64),
        precision=col("precision", np.float64),
        recall=col("recall", np.float64),
        f=col("f", np.float64),
        macro_f=col("macro_f", np.float64),
    )


# --------------------------------------------------------------- uncertainty
def bootstrap_f_interval(
    tp,
    fp,
    fn,
    groups=None,
    n_boot: int = 2000,
    level: float = 0.95,
    seed: int = 0,
) -> tuple[float, float]:
    """Percentile bootstrap interval of the micro F-score over trajectories or groups.

    The units (trajectories, or the groups they belong to: recordings of one
    subject are drawn together) are resampled with replacement; each
    resample's F is ``2 TP / (2 TP + FP + FN)`` of its summed counts (``0 / 0
    := 1``, as everywhere in this module). With several runs (rows: seeds of
    a stochastic segmenter, all scored on the same trajectories), a resample's
    F is the mean of the runs' F on the same drawn units, so the interval
    covers the spread over the data around the mean over seeds.

    Parameters
    ----------
    tp, fp, fn : array-like of int, shape (n_traj,) or (n_runs, n_traj)
        Per-trajectory counts (``BoundaryScore.per_trajectory``).
    groups : sequence, optional
        A group key per trajectory (default: every trajectory its own unit).
    n_boot : int
        Number of resamples.
    level : float
        Coverage of the interval, in (0, 1).
    seed : int

    Returns
    -------
    (float, float)
        The ``(1 - level) / 2`` and ``(1 + level) / 2`` quantiles.
    """
    tp, fp, fn = (np.atleast_2d(np.asarray(a, dtype=np.float64)) for a in (tp, fp, fn))
    if not (tp.shape == fp.shape == fn.shape) or tp.ndim != 2 or tp.shape[1] == 0:
        raise ValueError(
            "tp, fp and fn must have one shape, (n_traj,) or (n_runs, n_traj) with n_traj >= 1; "
            f"got {tp.shape}, {fp.shape}, {fn.shape}"
        )
    if not (np.isfinite(tp).all() and np.isfinite(fp).all() and np.isfinite(fn).all()):
        raise ValueError("tp, fp and fn must be finite counts")
    if int(n_boot) != n_boot or n_boot < 1:
        raise ValueError(f"n_boot must be a positive integer; got {n_boot}")
    if not 0.0 < float(level) < 1.0:
        raise ValueError(f"level must lie in (0, 1); got {level}")
    n = tp.shape[1]
    if groups is None:
        inverse = np.arange(n)
    else:
        if len(groups) != n:
            raise ValueError(f"groups must hold one key per trajectory ({n}); got {len(groups)}")
        _, inverse = np.unique(np.asarray(groups, dtype=str), return_inverse=True)
    n_units = int(inverse.max()) + 1

    def per_unit(a):  # (n_runs, n_units): counts summed within each unit
        out = np.zeros((a.shape[0], n_units))
        np.add.at(out.T, inverse, a.T)
        return out

    tp_u, fp_u, fn_u = per_unit(tp), per_unit(fp), per_unit(fn)
    rng = np.random.default_rng(seed)
    draws = rng.integers(n_units, size=(int(n_boot), n_units))
    weights = np.zeros((int(n_boot), n_units))
    np.add.at(weights, (np.repeat(np.arange(int(n_boot)), n_units), draws.reshape(-1)), 1.0)
    s_tp, s_fp, s_fn = weights @ tp_u.T, weights @ fp_u.T, weights @ fn_u.T  # (n_boot, n_runs)
    den = 2.0 * s_tp + s_fp + s_fn
    with np.errstate(invalid="ignore", divide="ignore"):
        f = np.where(den > 0, 2.0 * s_tp / den, 1.0)
    f = f.mean(axis=1)
    lo, hi = np.quantile(f, [(1.0 - level) / 2.0, (1.0 + level) / 2.0])
    return float(lo), float(hi)
