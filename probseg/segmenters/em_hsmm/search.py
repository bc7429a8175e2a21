"""Choosing the number of primitives: an over-complete start, sparsification, and BIC moves.

The number of primitives ``K`` is chosen by the model, not given by the user:

1. **Over-complete start** (one per random restart). The lattice segments (every edge, not one
   segmentation) of at most ``init_trajectories`` training trajectories are
   clustered by k-means into ``init_primitives`` groups on a fixed-length
   representation (positions at ``n_phase`` equally spaced phases, in units of
   each DoF's standard deviation, and the log-duration); each group gives a
   primitive (a hard M-step). The library is thus rich enough to hold the
   true primitives beside pieces and unions of them, and the exact E-step,
   which compares all segmentations at once, decides between them. With
   fewer than ``2 * init_primitives`` lattice segments (few or short
   trajectories), the start has half as many primitives as there are
   segments (a documented fallback, no error).
2. **Sparsification.** During EM, a primitive whose expected number of
   segments falls under ``min_count`` is removed (it explains nothing). Each
   start runs at most ``start_iter`` (30) iterations: the starts are only
   compared. Of the restarts, the one with the best BIC is searched further.
3. **Moves, accepted by BIC.** From the converged model, greedy moves are
   tried in this order: *remove* all primitives under ``prune_fraction`` (0.2)
   of the median count at once, *remove* one of the three smallest primitives
   (those under ``remove_fraction``, 0.5, of the median count), *split* one of
   the ``n_split`` (4) primitives that explain their own segments worst
   (lowest mean log-density per sample: likely mixtures) in two, by 2-means
   of those segments, *merge* one of the ``n_merge`` (4) pairs whose segments
   lose least log-density per sample when scored by the other primitive
   (likely duplicates). Each proposal runs ``move_iter`` EM iterations and
   is accepted when it raises

   ``BIC = log p(X | theta) - n_params / 2 * log(n_segments)``,

   with, per primitive, ``D * B`` mean weights, the weight covariance (see
   below), two duration parameters and ``K - 1`` transition probabilities,
   plus ``K - 1`` first-primitive probabilities; ``n_segments`` is the
   expected number of segments. The covariance is counted by
   ``covariance``: ``"diagonal"`` (default) counts its ``D * B`` variances
   only; ``"full"`` all ``D * B (D * B + 1) / 2`` entries; ``"effective"``
   the entries times the share ``n_k / (n_k + lambda)`` that primitive
   ``k``'s ``n_k`` expected segments hold against the prior's ``lambda``
   pseudo-segments (the degrees of freedom of the shrinkage estimate, whose
   every entry is the sample scatter scaled by ``n_k / (n_k + lambda)``
   plus the prior's share). An accepted model is run to convergence (at ten times
   the tolerance ``tol``, as are the runs of the search) before the next
   proposals; the search stops when no proposal of a round is accepted or
   after ``max_moves`` proposals.
4. A final EM run at the chosen ``K`` (no removal) gives the monotone history.

With ``n_primitives`` given, steps 2-3 are skipped: k-means of the lattice
segments into ``n_primitives`` groups initialises EM at that fixed ``K``.

:class:`~probseg.segmenters.em_hsmm.EMHSMMSegmenter` runs this for every restart and
every basis size of its ``n_basis`` grid, and keeps the model with the best
BIC: the number of basis functions per primitive (its temporal resolution)
is chosen by the same criterion as the number of primitives.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import em
from .lattice import Lattice
from .scoring import SegmentStats

__all__ = ["SearchSettings", "n_parameters", "bic", "initial_library", "select_model"]


@dataclass
class SearchSettings:
    """Settings of the model selection (see the module docstring)."""

    init_primitives: int = 100
    init_trajectories: int = 100
    min_count: float = 2.0
    n_iter: int = 100
    move_iter: int = 6
    tol: float = 1e-5
    #: over-relaxed steps in the final run (:func:`.em.run_em`); the search's runs take plain steps
    accelerate: bool = False
    max_moves: int = 30
    prune_fraction: float = 0.2
    remove_fraction: float = 0.5
    n_split: int = 4
    n_merge: int = 4
    n_phase: int = 16
    transitions: bool = True
    start_iter: int | None = 30
    #: how the BIC counts the weight covariances (see :func:`n_parameters`)
    covariance: str = "diagonal"


#: the ways :func:`n_parameters` counts a weight covariance
COVARIANCE_COUNTS = ("diagonal", "effective", "full")


def n_parameters(
    k: int,
    d: int,
    b: int,
    transitions: bool = True,
    covariance: str = "diagonal",
    counts=None,
    cov_strength: float = 0.0,
) -> float:
    """Free parameters counted by the BIC (see the module docstring).

    ``covariance="effective"`` needs ``counts`` (expected segments of each of
    the ``k`` primitives) and ``cov_strength`` (the prior's ``lambda``); the
    count is then not an integer.
    """
    if covariance not in COVARIANCE_COUNTS:
        raise ValueError(f"covariance must be one of {COVARIANCE_COUNTS}; got {covariance!r}")
    db = d * b
    per = 2 * db + 2  # means, variances, two duration parameters
    trans = k * (k - 1) if transitions else 0
    total = float(k * per + trans + (k - 1))
    off = db * (db - 1) / 2.0  # off-diagonal covariance entries
    if covariance == "full":
        total += k * off
    elif covariance == "effective":
        if counts is None or len(counts) != k:
            raise ValueError("covariance='effective' needs the expected count of every primitive")
        n = np.maximum(np.asarray(counts, dtype=np.float64), 0.0)
        lam = float(cov_strength)
        share = n / (n + lam) if lam > 0 else np.ones_like(n)
        # every entry (variances too) is shrunk by the same share
        total += float(np.sum(share * (off + db))) - k * db
    return total


def bic(
    result: em.EMResult,
    d: int,
    b: int,
    transitions: bool = True,
    covariance: str = "diagonal",
    cov_strength: float = 0.0,
) -> float:
    """``log p(X | theta) - n_params / 2 * log(n_segments)`` of an EM result."""
    k = result.params.n_primitives
    counts = np.asarray(result.acc.count, dtype=np.float64)
    n_seg = max(float(counts.sum()), 2.0)
    n_par = n_parameters(k, d, b, transitions, covariance, counts, cov_strength)
    return result.log_likelihood - 0.5 * n_par * np.log(n_seg)


def initial_library(
    X,
    lattice: Lattice,
    stats: SegmentStats,
    priors: em.Priors,
    k: int,
    n_traj: int,
    n_phase: int,
    scale: np.ndarray,
    rng: np.random.Generator,
    exact_k: bool = False,
) -> em.HSMMParams:
    """Primitives from k-means of the lattice segments of a subsample of trajectories.

    Raises
    ------
    ValueError
        With ``exact_k``, when there are fewer than ``2 k`` lattice segments.
    """
    n = lattice.n_traj
    chosen = np.arange(n) if n <= n_traj else np.sort(rng.choice(n, size=n_traj, replace=False))
    edges = np.flatnonzero(np.isin(lattice.seg_traj, chosen))
    if exact_k and len(edges) < 2 * k:
        edges = np.arange(lattice.n_segments)
    if len(edges) < 2 * k:
        if exact_k:
            raise ValueError(
                f"too few candidate segments for n_primitives={k}: the lattices of the "
                f"{n} trajectories hold {len(edges)} segments, at least {2 * k} (two per "
                "primitive) are needed; give more trajectories, lower n_primitives or "
                "loosen the candidate settings"
            )
        k = max(1, len(edges) // 2)
    feats = em.segment_features(X, lattice, edges, n_phase, scale)
    labels = em.kmeans(feats, k, rng)
    k_used = k
    if not exact_k:
        labels, k_used = em.compact_labels(labels, k)
    return em.init_params(
        stats, [[int(e)] for e in edges], [[int(lab)] for lab in labels], k_used, priors
    )


def _group_params(stats, groups, priors, noise):
    """Mean, covariance and duration of primitives fitted to hard groups of segments."""
    k = len(groups)
    ids = [s for g in groups for s in g]
    labs = [i for i, g in enumerate(groups) for _ in g]
    acc = em.hard_statistics(stats, ids, labs, k)
    d, b = stats.n_dofs, stats.n_basis
    old = em.HSMMParams(
        mu=np.zeros((k, d * b)),
        sigma=np.repeat(np.diag(priors.target_diag())[None], k, axis=0),
        noise=noise,
        log_pi=np.full(k, -np.log(k)),
        log_a=np.full((k, k), -np.log(k)),
        dur_mean=np.zeros(k),
        dur_std=np.ones(k),
    )
    return em.m_step(acc, np.zeros(k), np.zeros((k, k)), old, priors)


def split_primitive(X, lattice, stats, params, gamma, k, priors, n_phase, scale, rng):
    """Primitive ``k`` split in two by 2-means of the segments it explains (None if too few)."""
    mine = np.flatnonzero(gamma[:, k] > 0.5)
    if len(mine) < 4:
        return None
    feats = em.segment_features(X, lattice, mine, n_phase, scale)
    lab = em.kmeans(feats, 2, rng)
    groups = [mine[lab == 0].tolist(), mine[lab == 1].tolist()]
    if min(len(g) for g in groups) < 2:
        return None
    g = _group_params(stats, groups, priors, params.noise)
    kk = params.n_primitives
    mu = np.vstack([params.mu, g.mu[1:]])
    mu[k] = g.mu[0]
    sigma = np.concatenate([params.sigma, g.sigma[1:]])
    sigma[k] = g.sigma[0]
    dm = np.append(params.dur_mean, g.dur_mean[1])
    dm[k] = g.dur_mean[0]
    ds = np.append(params.dur_std, g.dur_std[1])
    ds[k] = g.dur_std[0]
    pi = np.exp(params.log_pi)
    pi = np.append(pi, 0.5 * pi[k])
    pi[k] *= 0.5
    a = np.exp(params.log_a)
    a = np.vstack([a, a[k][None]])
    a = np.hstack([a, 0.5 * a[:, k : k + 1]])
    a[:, k] *= 0.5
    assert a.shape == (kk + 1, kk + 1)
    return em.HSMMParams(mu, sigma, params.noise.copy(), np.log(pi), np.log(a), dm, ds)


def _fit_quality(stats, res):
    """Hard segments of each primitive and the per-sample log-score of all of them.

    Returns ``own`` (list of segment-id arrays, the segments each primitive
    explains with responsibility > 0.5) and ``scores / length`` (n_segments, K).
    """
    scores = em.segment_log_scores(stats, res.params)
    per_sample = scores / stats.length[:, None]
    own = [np.flatnonzero(res.gamma[:, k] > 0.5) for k in range(res.params.n_primitives)]
    return own, per_sample


def _proposals(X, lattice, stats, res, priors, cfg, scale, rng):
    """Candidate moves of one round, in the order they are tried.

    Splits are tried first for the primitives that explain their own
    segments worst (lowest mean log-density per sample: mixtures of several
    movements); merges first for the pairs whose segments lose least when
    scored by the other primitive (near-duplicates).
    """
    p = res.params
    k = p.n_primitives
    counts = res.acc.count
    small = np.flatnonzero(counts < cfg.prune_fraction * np.median(counts))
    if 1 < len(small) < k:
        yield (
            f"remove {len(small)} small",
            p.subset(np.flatnonzero(counts >= cfg.prune_fraction * np.median(counts))),
        )
    if k > 1:
        for i in np.argsort(counts, kind="stable")[:3]:
            if counts[i] < cfg.remove_fraction * np.median(counts):
                yield f"remove p{i}", p.subset([j for j in range(k) if j != i])
    own, per_sample = _fit_quality(stats, res)
    fit = np.array([per_sample[o, i].mean() if len(o) else np.inf for i, o in enumerate(own)])
    for i in np.argsort(fit, kind="stable")[: cfg.n_split]:
        new = split_primitive(
            X, lattice, stats, p, res.gamma, int(i), priors, cfg.n_phase, scale, rng
        )
        if new is not None:
            yield f"split p{i}", new
    if k > 1:
        # loss[a, b]: mean per-sample log-score lost when a's segments are scored by b
        loss = np.full((k, k), np.inf)
        for a, o in enumerate(own):
            if len(o):
                loss[a] = (per_sample[o, a][:, None] - per_sample[o]).mean(axis=0)
        sym = loss + loss.T
        iu = np.triu_indices(k, 1)
        for idx in np.argsort(sym[iu], kind="stable")[: cfg.n_merge]:
            a, b = int(iu[0][idx]), int(iu[1][idx])
            if np.isfinite(sym[a, b]):
                yield f"merge p{a} p{b}", em.merge_pair(p, res.acc, a, b, priors)


def duration_support(params: em.HSMMParams, n_std: float = 4.0) -> tuple[int, int]:
    """Durations (samples) within ``n_std`` log-standard deviations of some primitive's mean."""
    lo = np.exp(params.dur_mean - n_std * params.dur_std).min()
    hi = np.exp(params.dur_mean + n_std * params.dur_std).max()
    return int(np.floor(lo)), int(np.ceil(hi))


def select_model(
    X,
    lattice,
    stats,
    priors,
    cfg: SearchSettings,
    scale,
    rngs,
    n_obs,
    log,
    rebuild=None,
    final_tol: float | None = None,
    initial=None,
):
    """Steps 1-4 of the module docstring; returns the final EM result, its BIC and the lattice.

    Every generator of ``rngs`` gives one start (step 1-2, a random restart:
    its own subsample of trajectories and k-means seeding); the search
    (step 3) continues from the start with the best BIC. ``log`` (a list)
    receives one JSON-able record per EM run. ``rebuild`` (optional) maps a
    duration range ``(lo, hi)`` in samples to a new ``(lattice, stats)`` pair:
    after the first EM run of a start, the lattice is cut down to the
    durations that the primitives support (``duration_support``), which makes
    the later runs faster. ``cfg.start_iter`` (optional) caps the iterations
    of each start's runs (the starts are only compared; the chosen one is
    refined by the moves and the final run). ``final_tol`` (default
    ``cfg.tol``) is the tolerance of the final run.
    """
    d, b = stats.n_dofs, stats.n_basis
    loose = 10.0 * cfg.tol  # the search compares models; only the final run needs tol
    starts = []
    start_iter = cfg.n_iter if cfg.start_iter is None else min(cfg.n_iter, cfg.start_iter)
    for i, rng in enumerate(rngs):
        if initial is not None:
            p0 = initial[i]
        else:
            p0 = initial_library(
                X,
                lattice,
                stats,
                priors,
                cfg.init_primitives,
                cfg.init_trajectories,
                cfg.n_phase,
                scale,
                rng,
            )
        res = em.run_em(stats, lattice, p0, priors, start_iter, loose, n_obs, cfg.min_count)
        lat_i, stats_i = lattice, stats
        if rebuild is not None:
            new = rebuild(duration_support(res.params))
            if new is not None:
                lat_i, stats_i = new
                res = em.run_em(
                    stats_i, lat_i, res.params, priors, start_iter, loose, n_obs, cfg.min_count
                )
        score = bic(res, d, b, cfg.transitions, cfg.covariance, priors.cov_strength)
        log.append({**_record("start", res, score, accepted=False), "restart": i})
        starts.append((score, res, lat_i, stats_i, rng, len(log) - 1))
    best = int(np.argmax([st[0] for st in starts]))
    cur, res, lattice, stats, rng, rec = starts[best]
    log[rec]["accepted"] = True
    trials = 0
    improved = True
    while improved and trials < cfg.max_moves:
        improved = False
        for name, proposal in _proposals(X, lattice, stats, res, priors, cfg, scale, rng):
            trials += 1
            r = em.run_em(
                stats, lattice, proposal, priors, cfg.move_iter, loose, n_obs, cfg.min_count
            )
            score = bic(r, d, b, cfg.transitions, cfg.covariance, priors.cov_strength)
            accepted = score > cur
            log.append({**_record(name, r, score, accepted), "restart": best})
            if accepted:
                res = em.run_em(
                    stats, lattice, r.params, priors, cfg.n_iter, loose, n_obs, cfg.min_count
                )
                cur = bic(res, d, b, cfg.transitions, cfg.covariance, priors.cov_strength)
                improved = True
                break
            if trials >= cfg.max_moves:
                break
    tol = cfg.tol if final_tol is None else final_tol
    final = em.run_em(
        stats, lattice, res.params, priors, cfg.n_iter, tol, n_obs, accelerate=cfg.accelerate
    )
    score = bic(final, d, b, cfg.transitions, cfg.covariance, priors.cov_strength)
    log.append({**_record("final", final, score, accepted=True), "restart": best})
    return final, score, lattice, stats


def _record(name, res, score, accepted) -> dict:
    return {
        "move": name,
        "n_primitives": int(res.params.n_primitives),
        "iterations": max(len(res.history) - 1, 0),
        "log_likelihood": float(res.log_likelihood),
        "objective": float(res.objective),
        "bic": float(score),
        "accepted": bool(accepted),
        "converged": bool(res.converged),
    }
