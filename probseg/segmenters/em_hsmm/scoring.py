"""Segment statistics and the exact ProMP marginal of every lattice segment.

A segment ``Y`` of ``L`` samples (shape ``(L, D)``) under primitive ``k`` is
``vec(Y) = Psi_L w + eps`` with ``w ~ N(mu_k, Sigma_k)`` and
``eps ~ N(0, R (x) I_L)``, ``R = diag(r_1, ..., r_D)`` the observation noise,
``Psi_L = I_D (x) Phi_L`` the block basis of :mod:`probseg.promp` over the
segment's phase ``linspace(0, 1, L)`` (DoF-major, as there). The marginal

.. math::  vec(Y) \\sim N(\\Psi_L \\mu_k, \\Psi_L \\Sigma_k \\Psi_L^T + R \\otimes I_L)

is evaluated as in :meth:`probseg.promp.ProMP.log_likelihood` (matrix
determinant lemma and Woodbury identity, ``Sigma_k = C_k C_k^T``,
``M = I + C_k^T Psi_L^T R^-1 Psi_L C_k``), but from per-segment sufficient
statistics ``Phi_L^T Y`` and ``sum_t y_t^2``: the basis depends only on the
length ``L``, so ``M`` and its factor are computed once per length and
primitive and shared by all segments of that length.

The same quantities give the posterior of the weights of a segment,
``w | Y, k ~ N(m, P)`` with ``P = C_k M^-1 C_k^T`` and
``m = mu_k + P Psi_L^T R^-1 (vec(Y) - Psi_L mu_k)``, which the M-step needs.
"""

from __future__ import annotations

import functools

import numpy as np
from scipy.linalg import lapack

from probseg.promp import rbf_basis

__all__ = ["SegmentStats", "basis", "segment_scores", "accumulate", "Accumulator"]

_LOG_2PI = float(np.log(2.0 * np.pi))


@functools.lru_cache(maxsize=4096)
def _basis_cached(n_steps: int, n_basis: int, width: float | None):
    phi = rbf_basis(np.linspace(0.0, 1.0, n_steps), n_basis, width)
    gram = phi.T @ phi
    phi.setflags(write=False)
    gram.setflags(write=False)
    return phi, gram


def basis(n_steps: int, n_basis: int, width: float | None = None):
    """``Phi`` of shape (n_steps, n_basis) over ``linspace(0, 1, n_steps)`` and ``Phi^T Phi``."""
    return _basis_cached(int(n_steps), int(n_basis), None if width is None else float(width))


class SegmentStats:
    """Sufficient statistics of every segment of a lattice.

    Attributes
    ----------
    length : ndarray of int64, shape (n_segments,)
    proj : ndarray, shape (n_segments, D, B)
        ``(Phi_L^T Y)^T`` of every segment (DoF-major rows).
    sq : ndarray, shape (n_segments, D)
        ``sum_t y_t^2`` per DoF.
    groups : list of (int, ndarray)
        Segment ids by length.
    """

    def __init__(self, X, lattice, n_basis: int, width: float | None):
        self.n_basis = int(n_basis)
        self.width = width
        n = lattice.n_segments
        d = X[0].shape[1]
        self.n_dofs = d
        self.length = lattice.seg_length.copy()
        self.proj = np.empty((n, d, self.n_basis))
        self.sq = np.empty((n, d))
        # prefix sums of squares give sum_t y_t^2 of any range in O(1)
        csq = [np.vstack([np.zeros((1, d)), np.cumsum(x**2, axis=0)]) for x in X]
        for sid in range(n):
            t, a, b = lattice.seg_traj[sid], lattice.seg_start[sid], lattice.seg_end[sid]
            phi, _ = basis(b - a, self.n_basis, width)
            self.proj[sid] = (phi.T @ X[t][a:b]).T
            self.sq[sid] = csq[t][b] - csq[t][a]
        order = np.argsort(self.length, kind="stable")
        lens = self.length[order]
        cut = np.flatnonzero(np.diff(lens)) + 1
        self.groups = [
            (int(lens[g[0]]), order[g[0] : g[-1] + 1])
            for g in np.split(np.arange(n), cut)
            if len(g)
        ]


def _factors(gram, chol, inv_noise):
    """``M = I + C^T A C`` for every primitive, its inverse factor and log-determinant."""
    k, p, _ = chol.shape
    d = len(inv_noise)
    b = gram.shape[0]
    c4 = chol.reshape(k, d, b, p)
    ac = (gram @ c4) * inv_noise[None, :, None, None]  # A C, blockwise
    m = chol.transpose(0, 2, 1) @ ac.reshape(k, p, p)
    m[:, np.arange(p), np.arange(p)] += 1.0
    # M >= I is well conditioned; LAPACK per matrix is faster than numpy's batched inv
    cm_inv = np.empty_like(m)
    logdet = np.empty(k)
    for i in range(k):
        c, info = lapack.dpotrf(m[i], lower=1, clean=1)
        if info != 0:
            raise np.linalg.LinAlgError(f"I + C^T A C is not positive definite (info={info})")
        logdet[i] = 2.0 * np.log(np.diagonal(c)).sum()
        cm_inv[i], info = lapack.dtrtri(c, lower=1)
    return cm_inv, logdet  # M^-1 = cm_inv^T cm_inv


def _residual_terms(stats: SegmentStats, idx, gram, mu3, inv_noise):
    """``u = Psi^T R^-1 r`` (n, K, D*B) and ``r^T R^-1 r`` (n, K), ``r = y - Psi mu``."""
    proj = stats.proj[idx]  # (n, D, B)
    gmu = np.einsum("bc,kdc->kdb", gram, mu3)  # (K, D, B)
    u = (proj[:, None] - gmu[None]) * inv_noise[None, None, :, None]
    sq = stats.sq[idx] @ inv_noise  # (n,)
    cross = np.einsum("kdb,ndb->nk", mu3 * inv_noise[None, :, None], proj)
    mgm = np.einsum("kdb,kdb->k", mu3 * inv_noise[None, :, None], gmu)
    rr = sq[:, None] - 2.0 * cross + mgm[None]
    n, k = rr.shape
    return u.reshape(n, k, -1), rr


#: the factors of one E-step are kept for the M-step statistics up to this size (bytes)
CACHE_BYTES = 128 * 2**20


def segment_scores(stats: SegmentStats, mu, chol, noise, cache: dict | None = None) -> np.ndarray:
    """Exact log marginal of every segment under every primitive.

    Parameters
    ----------
    stats : SegmentStats
    mu : ndarray, shape (K, D * B)
        Mean weights (DoF-major).
    chol : ndarray, shape (K, D * B, D * B)
        Lower Cholesky factors of the weight covariances.
    noise : ndarray, shape (D,)
        Observation noise variance per DoF.
    cache : dict, optional
        Receives the factors per length for :func:`accumulate` (when they fit
        in ``CACHE_BYTES``).

    Returns
    -------
    ndarray, shape (n_segments, K)
    """
    k = mu.shape[0]
    keep = cache is not None and len(stats.groups) * chol[0].size * k * 8 <= CACHE_BYTES
    d, b = stats.n_dofs, stats.n_basis
    mu3 = mu.reshape(k, d, b)
    inv_noise = 1.0 / noise
    log_noise = float(np.sum(np.log(noise)))
    out = np.empty((len(stats.length), k))
    for length, idx in stats.groups:
        _, gram = basis(length, b, stats.width)
        cm_inv, logdet = _factors(gram, chol, inv_noise)
        if keep:
            cache[length] = cm_inv
        u, rr = _residual_terms(stats, idx, gram, mu3, inv_noise)
        # rows: t = (C^T u)^T, v = (cm_inv C^T u)^T, per primitive
        t = u.transpose(1, 0, 2) @ chol  # (K, n, p)
        v = t @ cm_inv.transpose(0, 2, 1)
        quad = rr - np.einsum("kni,kni->nk", v, v)
        out[idx] = -0.5 * (length * d * _LOG_2PI + length * log_noise + logdet[None] + quad)
    return out


class Accumulator:
    """Expected sufficient statistics of the M-step (see :func:`accumulate`)."""

    def __init__(self, k: int, d: int, b: int):
        p = d * b
        self.count = np.zeros(k)  # sum of responsibilities
        self.sum_w = np.zeros((k, p))  # sum gamma m
        self.sum_ww = np.zeros((k, p, p))  # sum gamma (m m^T + P)
        self.sse = np.zeros(d)  # expected squared residual per DoF
        self.n_obs = 0.0  # expected number of samples
        self.sum_logd = np.zeros(k)
        self.sum_logd2 = np.zeros(k)


def accumulate(stats: SegmentStats, gamma, mu, chol, noise, threshold: float = 1e-10, cache=None):
    """Weight posteriors of all segments, summed with their responsibilities.

    Pairs (segment, primitive) with a responsibility under ``threshold`` are
    skipped (their contribution is below the precision of the objective).
    ``cache`` holds the factors of :func:`segment_scores` with the same
    parameters (recomputed where missing).

    Returns
    -------
    Accumulator
    """
    k = mu.shape[0]
    d, b = stats.n_dofs, stats.n_basis
    mu3 = mu.reshape(k, d, b)
    inv_noise = 1.0 / noise
    acc = Accumulator(k, d, b)
    for length, idx in stats.groups:
        g = gamma[idx]
        active = g > threshold
        if not active.any():
            continue
        keep = np.flatnonzero(active.any(axis=1))
        idx, g, active = idx[keep], g[keep], active[keep]
        _, gram = basis(length, b, stats.width)
        ks = np.flatnonzero(active.any(axis=0))
        if cache is not None and length in cache:
            cm_inv = cache[length][ks]
        else:
            cm_inv, _ = _factors(gram, chol[ks], inv_noise)
        u, rr = _residual_terms(stats, idx, gram, mu3[ks], inv_noise)
        ck = chol[ks]
        v = (u.transpose(1, 0, 2) @ ck) @ cm_inv.transpose(0, 2, 1)  # (k', n, p)
        # P = F F^T with F = C cm_inv^T;  m = mu + F v
        f = ck @ cm_inv.transpose(0, 2, 1)
        m = (mu[ks][:, None, :] + v @ f.transpose(0, 2, 1)).transpose(1, 0, 2)  # (n, k', p)
        big_p = f @ f.transpose(0, 2, 1)
        gk = g[:, ks] * active[:, ks]
        wsum = gk.sum(axis=0)
        acc.count[ks] += wsum
        acc.sum_w[ks] += np.einsum("nk,nki->ki", gk, m)
        mt = np.ascontiguousarray(m.transpose(1, 2, 0))  # (k', p, n)
        acc.sum_ww[ks] += (
            mt * gk.T[:, None, :] @ mt.transpose(0, 2, 1) + wsum[:, None, None] * big_p
        )
        # expected residual: |y - Phi m_d|^2 + tr(G P_dd)
        m4 = m.reshape(len(idx), len(ks), d, b)
        proj = stats.proj[idx]
        res = (
            stats.sq[idx][:, None, :]
            - 2.0 * np.einsum("nkdb,ndb->nkd", m4, proj)
            + np.einsum("nkdc,nkdc->nkd", m4 @ gram, m4)
        )
        p4 = big_p.reshape(len(ks), d, b, d, b)
        tr = np.einsum("kdbdc,cb->kd", p4, gram)
        acc.sse += np.einsum("nk,nkd->d", gk, res + tr[None])
        acc.n_obs += float(wsum.sum()) * length
        logd = np.log(length)
        acc.sum_logd[ks] += wsum * logd
        acc.sum_logd2[ks] += wsum * logd**2
    return acc
