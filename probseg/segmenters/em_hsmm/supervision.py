"""The semi-supervised EM/HSMM fit: one primitive per training label, refined by EM.

With ``init="labels"``, :class:`~probseg.segmenters.em_hsmm.EMHSMMSegmenter`
learns from labelled training trajectories:

1. **Lattice.** The candidate cuts of every training trajectory (its
   ``candidates`` sources) are joined by the training boundaries and the
   cuts one candidate spacing either side of each (:func:`forced_cuts`),
   which are kept whatever the spacing and the cap: the labelled
   segmentation is a path of the lattice (when its segments respect the
   duration limits and ``max_span``), and EM may move a boundary by one spacing.
2. **Start** (:func:`~probseg.segmenters.em_hsmm.em.init_from_labels`). The
   labelled segments, each its own segment, give a hard M-step: per label a
   ProMP (ridge weights, their mean and prior-shrunk covariance), a
   log-normal duration from the labelled lengths, and first and transition
   probabilities counted from the label sequences.
3. **Refinement.** EM at that number of primitives (no removal, no moves)
   over the training lattices, cut down to the durations the start supports
   (as the unsupervised search does); the result's BIC compares basis sizes.

The primitives keep their labels' names.
"""

from __future__ import annotations

import numpy as np

from . import em, search

__all__ = [
    "check_settings",
    "forced_cuts",
    "labelled_cuts",
    "refine_from_labels",
    "MIN_LABEL_SEGMENTS",
    "drop_rare_labels",
    "rare_labels",
]

#: the values of the ``init`` setting
INITS = ("kmeans", "labels", "proposal")


def check_settings(init, n_primitives, proposal_threshold, model=None) -> None:
    """Validate ``init`` (with ``n_primitives`` and ``model``, the model file) and the threshold."""
    v = proposal_threshold
    if isinstance(v, bool) or not isinstance(v, int | float) or not (0 <= v < 1):
        raise ValueError(f"proposal_threshold must be a number in [0, 1); got {v!r}")
    if init not in INITS:
        raise ValueError(f"init must be one of {INITS}; got {init!r}")
    if init == "proposal" and model is None:
        raise ValueError(
            "init='proposal' starts from a boundary detector's segmentation: candidates must "
            "name a model file (a saved segmenter with predict_proba) or 'pretrained'"
        )
    if init == "labels" and n_primitives is not None:
        raise ValueError(
            "init='labels' takes the number of primitives from the training labels; "
            f"leave n_primitives None (got {n_primitives})"
        )


def forced_cuts(boundaries: list, lengths: list, spacing: int) -> list[np.ndarray]:
    """The training boundaries and the cuts ``spacing`` samples either side (interior ones)."""
    out = []
    for b, t in zip(boundaries, lengths, strict=True):
        b = np.asarray(b, dtype=np.int64)
        c = np.unique(np.concatenate([b, b - int(spacing), b + int(spacing)]))
        out.append(c[(c > 0) & (c < int(t))])
    return out


def labelled_cuts(sources, X, boundaries, labels, dt) -> tuple[list, dict]:
    """Training cuts with the labelled boundaries forced in (step 1), and the labelled data.

    Parameters
    ----------
    sources : CandidateSources
    X : list of ndarray, each of shape (T_i, D)
    boundaries : list of ndarray of int
    labels : list of list of str
    dt : float or None

    Returns
    -------
    cuts : list of ndarray of int64
    labelled : dict
        ``names`` (sorted labels), ``labels`` (indices; -1 for a label with
        fewer than :data:`MIN_LABEL_SEGMENTS` segments, left out of the start:
        :func:`rare_labels`), ``boundaries``, ``k``.
    """
    rare = rare_labels(labels)
    names = sorted({str(s) for lab in labels for s in lab} - set(rare))
    pos = {n: i for i, n in enumerate(names)}
    # a rare label's segments are left out of the start (index -1)
    index = [[pos.get(str(s), -1) for s in lab] for lab in labels]
    forced = forced_cuts(boundaries, [len(x) for x in X], int(sources.spacing))
    cuts = sources.cuts(X, dt, forced)
    return cuts, {"names": names, "labels": index, "boundaries": boundaries, "k": len(names)}


def refine_from_labels(X, lattice, stats, priors, labelled: dict, cfg: dict, rebuild):
    """Steps 2-3 of the module docstring at one basis size.

    Parameters
    ----------
    X : list of ndarray, each of shape (T_i, D)
    lattice, stats
        The training lattice (with the forced cuts) and its statistics.
    priors : em.Priors
    labelled : dict
        ``boundaries`` (list of int arrays), ``labels`` (lists of indices) and
        ``k`` (number of labels).
    cfg : dict
        ``n_iter``, ``tol``, ``n_obs``.
    rebuild : callable
        Maps a duration range to a smaller ``(lattice, stats)`` or None (see
        :func:`~probseg.segmenters.em_hsmm.search.select_model`).

    Returns
    -------
    result : em.EMResult
    score : float
        Its BIC.
    lattice : Lattice
        The lattice of the result.
    record : dict
        One search-log entry.
    """
    k = int(labelled["k"])
    # without transitions (priors.transitions False) the hard M-step gives rows of A equal to pi
    p0 = em.init_from_labels(X, labelled["boundaries"], labelled["labels"], k, priors)
    new = rebuild(search.duration_support(p0))
    if new is not None:
        lattice, stats = new
    res = em.run_em(
        stats,
        lattice,
        p0,
        priors,
        cfg["n_iter"],
        cfg["tol"],
        cfg["n_obs"],
        accelerate=bool(cfg.get("accelerate", False)),
    )
    crit = cfg.get("criterion", (priors.transitions,))
    score = search.bic(res, stats.n_dofs, stats.n_basis, *crit)
    record = {**search._record("labels", res, score, accepted=True), "restart": 0}
    return res, score, lattice, record


def on_working_grid(labelled: dict, grid) -> dict:
    """The labelled boundaries placed on the working grid (:mod:`.working`).

    Raises
    ------
    ValueError
        When two boundaries of a trajectory fall on one working sample (a
        segment shorter than the working step).
    """
    out = []
    for n, b in enumerate(labelled["boundaries"]):
        b = np.asarray(b, dtype=np.int64)
        w = np.floor(b / grid.step + 0.5).astype(np.int64)  # as the cuts
        if labelled.get("pseudo"):  # proposed cuts (init="proposal"): merged, not refused
            w = np.unique(w)
            out.append(w[(w > 0) & (w < len(grid.X[n]))])
            continue
        if len(np.unique(w)) != len(w) or (len(w) and (w.min() <= 0 or w.max() >= len(grid.X[n]))):
            raise ValueError(
                f"boundaries[{n}]: a labelled segment is shorter than the working step "
                f"({grid.step} samples); fit with downsample=1 or a smaller downsample"
            )
        out.append(w)
    return {**labelled, "boundaries": out}


#: a training label needs this many segments to become a state of the labelled
#: HSMMs (``em_stationary``, ``em_changepoint``), as a primitive of the neural
#: pipeline's library does
MIN_LABEL_SEGMENTS = 2


def rare_labels(labels: list, min_segments: int = MIN_LABEL_SEGMENTS, stacklevel: int = 3) -> list:
    """The sorted labels with fewer than ``min_segments`` segments, warned about; none if all are.

    See :func:`drop_rare_labels` for why they are left out.
    """
    import warnings
    from collections import Counter

    counts = Counter(str(lab) for lab_list in labels for lab in lab_list)
    rare = sorted(lab for lab, n in counts.items() if n < int(min_segments))
    if not rare or len(rare) == len(counts):
        return []
    warnings.warn(
        f"training labels {rare} have fewer than {int(min_segments)} segments each; they are "
        "left out of the states (a state from one segment is too broad) and their stretches "
        "are explained by the other states",
        UserWarning,
        stacklevel=stacklevel,
    )
    return rare


def drop_rare_labels(segs: list, labels: list, min_segments: int = MIN_LABEL_SEGMENTS):
    """The labelled segments without those of labels seen fewer than ``min_segments`` times.

    A state fitted to one segment has only the prior for the spread of its
    segments (its mean's law, its duration), so it is broad, and a broad
    state explains any stretch of a new recording better than the states
    that many segments made tight: one approach phase per training
    recording then labels everything. Those labels are left out, with a
    warning that names them; their stretches stay in the recordings, and the
    labels before and after them meet in the transition counts. When every
    label is that rare, nothing is left out.

    Parameters
    ----------
    segs : list of list of (int, int)
        Each trajectory's labelled segments.
    labels : list of list of str
        Their labels.

    Returns
    -------
    (segs, labels, names, dropped)
        The kept segments and labels per trajectory, the sorted kept label
        names and the sorted dropped ones.
    """
    seen = {str(lab) for lab_list in labels for lab in lab_list}
    rare = rare_labels(labels, min_segments, stacklevel=4)
    if not rare:
        return [list(s) for s in segs], [list(lab) for lab in labels], sorted(seen), []
    out_s, out_l = [], []
    for ss, lab_list in zip(segs, labels, strict=True):
        keep = [i for i, lab in enumerate(lab_list) if str(lab) not in rare]
        out_s.append([ss[i] for i in keep])
        out_l.append([lab_list[i] for i in keep])
    return out_s, out_l, sorted(seen - set(rare)), rare
