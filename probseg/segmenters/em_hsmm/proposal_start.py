"""The unsupervised start from a boundary detector's segmentation (``init="proposal"``).

With ``init="proposal"``, :class:`~probseg.segmenters.em_hsmm.EMHSMMSegmenter`
reads no boundary and no label; the model file of its ``candidates`` setting
(a saved segmenter with ``predict_proba``, for example a
:class:`~probseg.segmenters.neural.NeuralSegmenter`, or ``"pretrained"``: the
detector shipped with the package) proposes where the training trajectories
are cut, and the EM learner decides what the segments are:

1. **Proposed segmentation.** The model's own decision (:meth:`predict`) on
   every training trajectory. Its boundaries are forced onto the lattice,
   with the cuts one candidate spacing either side (as the labelled
   boundaries of ``init="labels"`` are), beside the peaks of its boundary
   probability.
2. **Start.** The proposed segments are clustered by k-means (the best of
   ``N_INIT`` seedings) on the representation of the model search
   (positions at ``n_phase`` phases in units of each DoF's spread, and the
   log-duration) joined by each segment's displacement from its first
   sample, into ``init_primitives`` groups and into its half, quarter and
   eighth (:func:`start_sizes`; each at most half the number of segments),
   or into ``n_primitives`` when that is given. A hard M-step of each
   grouping gives a first library; the search continues from the one with
   the best BIC after its first EM runs (one set of starts per random
   restart, each with its own k-means seeding).
3. **EM and model search.** From that start the search runs as in the
   unsupervised fit (:func:`.search.select_model`: sparsification, then
   remove, split and merge moves accepted by BIC), or, with
   ``n_primitives``, EM at that number. Every cut stays free to move to any
   lattice candidate: the proposal is only a start.

Where the proposal's boundaries are close to the truth but not exact (on
blended boundaries, where the speed does not drop), the exact E-step over
the lattice then moves them to where the library explains the movement
best; the detector alone does not know the primitives, and EM alone, from
k-means of every lattice segment, converges to cuts at the speed minima.
The start is only as good as the detector: on blended sandwich tasks the
shipped detector (whose training corpus holds such tasks) lifts F@0.1 s from
0.01 to 0.95, one trained without the built-in scenes to 0.06 only
(``docs/measured/em-hsmm``).
"""

from __future__ import annotations

import numpy as np

from . import em
from .scoring import SegmentStats

#: number of start sizes: ``init_primitives``, its half, its quarter, ...
START_SIZES = 4
#: k-means runs per start (the one of least inertia is kept)
N_INIT = 10

__all__ = ["proposed_boundaries", "proposed_cuts", "initial_from_segmentation"]


def proposed_boundaries(proposal, X: list, dt) -> list[np.ndarray]:
    """The proposal model's boundaries of every trajectory of ``X`` (its own decision).

    Raises
    ------
    ValueError
        When the model returns a boundary list of another length than ``X``.
    """
    out = proposal.predict(X, dt=dt)
    if len(out) != len(X):
        raise ValueError(
            f"init='proposal': the proposal model returned {len(out)} boundary arrays "
            f"for {len(X)} trajectories"
        )
    return [np.unique(np.asarray(b, dtype=np.int64)) for b in out]


def proposed_cuts(sources, X: list, dt) -> tuple[list, dict]:
    """Training cuts with the proposed boundaries forced in (step 1), and those boundaries.

    Parameters
    ----------
    sources : CandidateSources
        With its ``proposal`` model (the model file of ``candidates``).
    X : list of ndarray, each of shape (T_i, D)
    dt : float or None

    Returns
    -------
    cuts : list of ndarray of int64
    proposed : dict
        ``boundaries`` (the proposed boundaries, full rate) and ``pseudo``
        (True: they carry no labels, and are merged rather than refused
        where two fall on one working sample).
    """
    from .supervision import forced_cuts

    bounds = proposed_boundaries(sources.proposal, sources.candidate_columns(X), dt)
    forced = forced_cuts(bounds, [len(x) for x in X], int(sources.spacing))
    return sources.cuts(X, dt, forced), {"boundaries": bounds, "pseudo": True}


def start_features(X, lattice, seg_ids, n_phase: int, scale: np.ndarray) -> np.ndarray:
    """The search's segment representation with each segment's displacement beside it.

    Positions at ``n_phase`` phases in units of each DoF's spread and the
    log-duration (:func:`.em.segment_features`), plus the same positions
    less the segment's first one. A blended segment begins inside the
    previous movement, so its positions alone mix the neighbour into it; its
    displacement is the movement's own (on the true segments of blended
    sandwich tasks, k-means into 14 groups: label ARI 0.66-0.68 from
    positions, 0.76-0.81 with displacements; ``docs/measured/em-hsmm``).
    """
    f = em.segment_features(X, lattice, seg_ids, n_phase, scale)
    d = X[0].shape[1]
    pos = f[:, :-1].reshape(len(f), d, n_phase)
    disp = (pos - pos[:, :, :1]).reshape(len(f), -1)
    return np.hstack([f[:, :-1], disp, f[:, -1:]])


def best_kmeans(features: np.ndarray, k: int, rng: np.random.Generator, n_init: int = N_INIT):
    """The labels of the best of ``n_init`` k-means runs (:func:`.em.kmeans`), by inertia."""
    best, best_cost = None, np.inf
    for _ in range(int(n_init)):
        lab = em.kmeans(features, k, rng)
        cost = 0.0
        for j in np.unique(lab):
            g = features[lab == j]
            cost += float(((g - g.mean(axis=0)) ** 2).sum())
        if cost < best_cost:
            best, best_cost = lab, cost
    return best


def start_sizes(largest: int, n: int = START_SIZES) -> list[int]:
    """Sizes of the starts: ``largest`` halved ``n - 1`` times (at least 2), smallest first."""
    sizes = {max(2, int(round(largest / 2**i))) for i in range(n)}
    return sorted(sizes)


def initial_from_segmentation(
    X: list,
    boundaries: list,
    k: int,
    priors: em.Priors,
    n_phase: int,
    scale: np.ndarray,
    rng: np.random.Generator,
    exact_k: bool = False,
) -> em.HSMMParams:
    """A first library from k-means of the segments of one segmentation per trajectory.

    Parameters
    ----------
    X : list of ndarray, each of shape (T_i, D)
    boundaries : list of ndarray of int
        Interior boundaries of each trajectory (on the samples of ``X``).
    k : int
        Number of groups; without ``exact_k`` at most half the number of
        segments, and groups that k-means leaves empty are dropped.
    priors : em.Priors
    n_phase : int
        Phases of the k-means representation.
    scale : ndarray of shape (D,)
        Spread of each DoF.
    rng : numpy.random.Generator
    exact_k : bool
        Keep exactly ``k`` primitives.

    Raises
    ------
    ValueError
        With ``exact_k``, when the segmentation has fewer than ``2 k`` segments.
    """
    lengths = [len(x) for x in X]
    for n, (b, t) in enumerate(zip(boundaries, lengths, strict=True)):
        b = np.asarray(b)
        if len(b) and (b.min() <= 0 or b.max() >= t or np.any(np.diff(b) <= 0)):
            raise ValueError(
                f"init='proposal': the proposed boundaries of trajectory {n} are not sorted "
                f"interior samples of its {t} samples"
            )
    lat, paths = em.segmentation_lattice(X, boundaries)
    ids = np.array([s for q in paths for s in q], dtype=np.int64)
    if exact_k and len(ids) < 2 * k:
        raise ValueError(
            f"too few proposed segments for n_primitives={k}: the proposal model cuts the "
            f"{len(X)} trajectories into {len(ids)} segments, at least {2 * k} (two per "
            "primitive) are needed; give more trajectories or lower n_primitives"
        )
    k = int(k) if exact_k else max(1, min(int(k), len(ids) // 2))
    feats = start_features(X, lat, ids, n_phase, scale)
    lab = best_kmeans(feats, k, rng)
    if not exact_k:
        lab, k = em.compact_labels(lab, k)
    labels, i = [], 0
    for q in paths:
        labels.append([int(v) for v in lab[i : i + len(q)]])
        i += len(q)
    stats = SegmentStats(X, lat, priors.n_basis, priors.width)
    return em.init_params(stats, paths, labels, k, priors)
