"""Label scores: how well a segmenter names the segments it finds.

When a segmenter also names the segments, the label sequences are compared
sample by sample: every sample gets the label of the segment that holds it.
:func:`segment_label_accuracy` is the fraction of samples whose labels agree
(for segmenters that use the library's primitive names), :func:`label_ari` the
adjusted Rand index of the two per-sample sequences (for unsupervised
segmenters whose names, ``"p0"``, ``"p1"``, ..., are arbitrary), and
:func:`segment_majority_accuracy` the fraction of true segments whose majority
predicted label is their true label. :func:`label_scores` gives all three over
a data set.

The adjusted Rand index (:func:`adjusted_rand_index`) is computed from the
contingency table of the two labelings as in Hubert & Arabie (1985): with
``n_ij`` the number of samples labelled ``i`` by one and ``j`` by the other,
``a_i`` and ``b_j`` the row and column sums, ``n`` the number of samples and
``C(m) = m (m - 1) / 2`` the number of pairs among ``m`` samples,

``ARI = (sum_ij C(n_ij) - E) / ((A + B) / 2 - E)`` with ``A = sum_i C(a_i)``,
``B = sum_j C(b_j)`` and the expected index ``E = A B / C(n)``.

The pair counts are exact integers and the ratio is rounded once. When the
denominator vanishes (fewer than two samples, both labelings one cluster, or
both all singletons) the two partitions are identical and the index is 1.

Every name here is also importable from :mod:`probseg.metrics`.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass

import numpy as np

from probseg._validation import as_boundaries, n_steps_per_trajectory

__all__ = [
    "LabelScore",
    "adjusted_rand_index",
    "frame_labels",
    "segment_label_accuracy",
    "segment_majority_accuracy",
    "label_ari",
    "label_scores",
]


@dataclass(frozen=True)
class LabelScore:
    """Label scores of a data set (see :func:`label_scores`).

    Attributes
    ----------
    accuracy : float
        Per-sample label agreement, micro-averaged over all samples.
    segment_accuracy : float
        Fraction of all true segments whose majority predicted label is right.
    ari : float
        Adjusted Rand index of the per-sample sequences of all trajectories,
        concatenated (label names are shared across trajectories).
    per_trajectory_accuracy, per_trajectory_segment_accuracy, per_trajectory_ari :
        ndarray of float64, shape (n_trajectories,)
    """

    accuracy: float
    segment_accuracy: float
    ari: float
    per_trajectory_accuracy: np.ndarray
    per_trajectory_segment_accuracy: np.ndarray
    per_trajectory_ari: np.ndarray


# --------------------------------------------------------------------------- labels


def _check_labels(labels, n_bounds: int, name: str) -> list[str]:
    labels = list(labels)
    if len(labels) != n_bounds + 1:
        raise ValueError(
            f"{name} must hold one label per segment, len(boundaries) + 1 = {n_bounds + 1}; "
            f"got {len(labels)}"
        )
    for i, lab in enumerate(labels):
        if not isinstance(lab, str):
            raise ValueError(f"{name}[{i}] must be a string label; got {lab!r}")
    return labels


def _check_steps(n_steps) -> int:
    if isinstance(n_steps, bool | np.bool_) or not isinstance(n_steps, numbers.Integral):
        raise ValueError(f"n_steps must be a positive int; got {n_steps!r}")
    if n_steps < 1:
        raise ValueError(f"n_steps must be a positive int; got {n_steps}")
    return int(n_steps)


def frame_labels(boundaries, labels, n_steps: int) -> np.ndarray:
    """Per-sample labels of a piecewise-constant segmentation.

    Parameters
    ----------
    boundaries : array-like of int, shape (n_b,)
        Interior boundaries ``0 < b < n_steps``.
    labels : sequence of str, length n_b + 1
        One label per segment.
    n_steps : int
        Trajectory length ``T``.

    Returns
    -------
    ndarray of str, shape (n_steps,)
        ``out[k]`` is the label of the segment that holds sample ``k``.
    """
    n_steps = _check_steps(n_steps)
    b = as_boundaries(boundaries, n_steps, "boundaries")
    labels = _check_labels(labels, len(b), "labels")
    lengths = np.diff(np.concatenate(([0], b, [n_steps])))
    return np.repeat(np.array(labels, dtype=str), lengths)


def _coded(true_bounds, true_labels, pred_bounds, pred_labels, n_steps):
    """Per-sample integer codes of both label sequences (one shared code book)."""
    n_steps = _check_steps(n_steps)
    tb = as_boundaries(true_bounds, n_steps, "true_bounds")
    pb = as_boundaries(pred_bounds, n_steps, "pred_bounds")
    tl = _check_labels(true_labels, len(tb), "true_labels")
    pl = _check_labels(pred_labels, len(pb), "pred_labels")
    book: dict[str, int] = {}
    tcode = np.array([book.setdefault(s, len(book)) for s in tl], dtype=np.int64)
    pcode = np.array([book.setdefault(s, len(book)) for s in pl], dtype=np.int64)
    t_len = np.diff(np.concatenate(([0], tb, [n_steps])))
    p_len = np.diff(np.concatenate(([0], pb, [n_steps])))
    return np.repeat(tcode, t_len), np.repeat(pcode, p_len), tb, n_steps


def segment_label_accuracy(true_bounds, true_labels, pred_bounds, pred_labels, n_steps) -> float:
    """Fraction of samples whose predicted label equals the true label.

    Both segmentations are expanded to one label per sample (see
    :func:`frame_labels`) and compared sample by sample, so a wrong label
    costs as many samples as its segment is long, and a misplaced boundary
    costs the samples between the two positions. Labels must share names
    (supervised segmenters); use :func:`label_ari` for arbitrary names.

    Parameters
    ----------
    true_bounds, pred_bounds : array-like of int, shapes (n_t,) and (n_p,)
        Interior boundaries of one trajectory.
    true_labels, pred_labels : sequence of str, lengths n_t + 1 and n_p + 1
    n_steps : int
        Trajectory length ``T``.

    Returns
    -------
    float in [0, 1]
    """
    t, p, _, _ = _coded(true_bounds, true_labels, pred_bounds, pred_labels, n_steps)
    return float(np.mean(t == p))


def segment_majority_accuracy(true_bounds, true_labels, pred_bounds, pred_labels, n_steps) -> float:
    """Fraction of true segments whose majority predicted label is right.

    For each true segment, the predicted label covering most of its samples
    (ties go to the label that comes first in the segment) is compared with
    the true label; every segment counts once, whatever its length.

    Parameters
    ----------
    As in :func:`segment_label_accuracy`.

    Returns
    -------
    float in [0, 1]
    """
    t, p, tb, n_steps = _coded(true_bounds, true_labels, pred_bounds, pred_labels, n_steps)
    return float(np.mean(_majority_hits(t, p, tb, n_steps)))


def _majority_hits(t, p, tb, n_steps) -> np.ndarray:
    edges = np.concatenate(([0], tb, [n_steps]))
    hits = np.empty(len(edges) - 1, dtype=bool)
    for k in range(len(edges) - 1):
        seg = p[edges[k] : edges[k + 1]]
        vals, first, counts = np.unique(seg, return_index=True, return_counts=True)
        best = np.flatnonzero(counts == counts.max())
        winner = vals[best[np.argmin(first[best])]]
        hits[k] = winner == t[edges[k]]
    return hits


def label_ari(true_bounds, true_labels, pred_bounds, pred_labels, n_steps) -> float:
    """Adjusted Rand index of the per-sample label sequences.

    Invariant to renaming the labels, so it fits unsupervised segmenters
    whose primitive names (``"p0"``, ...) are arbitrary. Computed by
    :func:`adjusted_rand_index`: 1 for identical partitions of the samples
    (including both having one label throughout), about 0 for chance.

    Parameters
    ----------
    As in :func:`segment_label_accuracy`.

    Returns
    -------
    float in [-0.5, 1]
    """
    t, p, _, _ = _coded(true_bounds, true_labels, pred_bounds, pred_labels, n_steps)
    return float(adjusted_rand_index(t, p))


def label_scores(
    true_bounds_list, true_labels_list, pred_bounds_list, pred_labels_list, n_steps
) -> LabelScore:
    """Label scores of a data set.

    Parameters
    ----------
    true_bounds_list, pred_bounds_list : list of array-like of int
        Interior boundaries, one array per trajectory.
    true_labels_list, pred_labels_list : list of sequence of str
        Segment labels, one sequence per trajectory.
    n_steps : int or sequence of int
        Trajectory lengths.

    Returns
    -------
    LabelScore
        ``accuracy`` is micro-averaged over all samples, ``segment_accuracy``
        over all true segments, and ``ari`` is computed once over the
        concatenated per-sample sequences (names are taken to mean the same
        primitive in every trajectory, as a segmenter's learned library does).
    """
    lists = (true_bounds_list, true_labels_list, pred_bounds_list, pred_labels_list)
    n_traj = len(true_bounds_list)
    if any(len(x) != n_traj for x in lists):
        raise ValueError(
            "true_bounds_list, true_labels_list, pred_bounds_list and pred_labels_list must "
            f"have one entry per trajectory each; got lengths {[len(x) for x in lists]}"
        )
    if n_traj == 0:
        raise ValueError("label_scores needs at least one trajectory; got none")
    steps = n_steps_per_trajectory(n_steps, n_traj)
    # one code book over the whole data set, so names are shared across trajectories
    book: dict[str, int] = {}
    all_t, all_p, acc, seg_hits, seg_acc, ari = [], [], [], [], [], []
    for i in range(n_traj):
        n = _check_steps(steps[i])
        tb = as_boundaries(true_bounds_list[i], n, f"true_bounds_list[{i}]")
        pb = as_boundaries(pred_bounds_list[i], n, f"pred_bounds_list[{i}]")
        tl = _check_labels(true_labels_list[i], len(tb), f"true_labels_list[{i}]")
        pl = _check_labels(pred_labels_list[i], len(pb), f"pred_labels_list[{i}]")
        tcode = np.array([book.setdefault(s, len(book)) for s in tl], dtype=np.int64)
        pcode = np.array([book.setdefault(s, len(book)) for s in pl], dtype=np.int64)
        t = np.repeat(tcode, np.diff(np.concatenate(([0], tb, [n]))))
        p = np.repeat(pcode, np.diff(np.concatenate(([0], pb, [n]))))
        hits = _majority_hits(t, p, tb, n)
        all_t.append(t)
        all_p.append(p)
        acc.append(np.mean(t == p))
        seg_hits.append(hits)
        seg_acc.append(hits.mean())
        ari.append(adjusted_rand_index(t, p))
    t_all, p_all = np.concatenate(all_t), np.concatenate(all_p)
    return LabelScore(
        accuracy=float(np.mean(t_all == p_all)),
        segment_accuracy=float(np.concatenate(seg_hits).mean()),
        ari=float(adjusted_rand_index(t_all, p_all)),
        per_trajectory_accuracy=np.array(acc, dtype=np.float64),
        per_trajectory_segment_accuracy=np.array(seg_acc, dtype=np.float64),
        per_trajectory_ari=np.array(ari, dtype=np.float64),
    )


# --------------------------------------------------------------------------- ARI


def _pairs(counts: np.ndarray) -> int:
    """``sum C(m) = sum m (m - 1) / 2`` over the counts, as an exact Python int."""
    c = counts.astype(np.int64)
    return int((c * (c - 1) // 2).sum())


def adjusted_rand_index(labels_true, labels_pred) -> float:
    """Adjusted Rand index of two labelings of the same samples.

    Hubert & Arabie's (1985) index from the contingency table (see the module
    docstring); it gives the same values as
    ``sklearn.metrics.adjusted_rand_score``, including its edge cases (1.0
    for no or one sample, for two single-cluster labelings and for two
    all-singleton labelings).

    Parameters
    ----------
    labels_true, labels_pred : array-like, shape (n_samples,)
        Cluster labels (any sortable values: ints, strings); only which
        samples share a label matters.

    Returns
    -------
    float in [-0.5, 1]
        1 for identical partitions, about 0 for independent ones.

    References
    ----------
    Hubert, L., Arabie, P. (1985). Comparing partitions. Journal of
    Classification 2, 193-218.
    """
    a = np.asarray(labels_true)
    b = np.asarray(labels_pred)
    if a.ndim != 1 or b.ndim != 1:
        raise ValueError(
            f"labels_true and labels_pred must be 1-D; got shapes {a.shape} and {b.shape}"
        )
    if a.shape != b.shape:
        raise ValueError(
            "labels_true and labels_pred must label the same samples; got "
            f"{a.size} and {b.size} labels"
        )
    n = int(a.size)
    if n < 2:
        return 1.0
    _, ai = np.unique(a, return_inverse=True)
    bu, bi = np.unique(b, return_inverse=True)
    ai = ai.reshape(-1).astype(np.int64)
    bi = bi.reshape(-1).astype(np.int64)
    _, cell = np.unique(ai * len(bu) + bi, return_counts=True)  # nonzero n_ij
    index = _pairs(cell)
    rows = _pairs(np.bincount(ai))
    cols = _pairs(np.bincount(bi))
    total = n * (n - 1) // 2
    # (index - E) / ((A + B) / 2 - E) with E = A B / C(n), in integers
    num = 2 * (total * index - rows * cols)
    den = total * (rows + cols) - 2 * rows * cols
    if den == 0:
        return 1.0
    return num / den
