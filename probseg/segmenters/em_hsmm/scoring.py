"""Segment statistics and the exact ProMP marginal of every lattice segment.

A segment ``Y`` of ``L`` samples (shape ``(L, D)``) under primitive ``k`` is
``vec(Y) = Psi_L w + eps`` with ``w ~ N(mu_k, Sigma_k)`` and
``eps ~ N(0, R (x) I_L)``, ``R = diag(r_1, ..., r_D)`` the observation noise,
``Psi_L = I_D (x) Phi_L`` the block basis of :mod:`probseg.promp` over the
segment's phase ``linspace(0, 1, L)`` (DoF-major, as there). The marginal

.. math::  vec(Y) \\sim N(\\Psi_L \\mu_k, \\Psi_L \\Sigma_k \\Psi_L^T + R \\otimes I_L)

is evaluated as in :meth:`probseg.promp.ProMP.log_likelihood` (matrix
determinant lemma and Woodbury identity), but from per-segment sufficient
statistics ``Phi_L^T Y`` and ``sum_t y_t^2``, through the posterior precision
of the weights

.. math::  H = \\Sigma_k^{-1} + \\Psi_L^T (R^{-1} \\otimes I_L) \\Psi_L,

whose data term is block-diagonal (``Phi_L^T Phi_L / r_d`` per DoF):
``log|Cov| = L log|R| + log|Sigma_k| + log|H|`` and the quadratic form is
``r^T R^-1 r - u^T H^-1 u`` with ``r = vec(Y) - Psi_L mu_k`` and
``u = Psi_L^T R^-1 r``. The basis depends only on the length ``L``, so ``H``
and its factor are computed once per length and primitive (batched over
lengths) and shared by all segments of that length. Forming ``H`` costs an
addition; the factorisation is the only cubic step.

The same quantities give the posterior of the weights of a segment,
``w | Y, k ~ N(m, P)`` with ``P = H^-1`` and ``m = mu_k + H^-1 u``, which the
M-step needs.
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


def _sigma_inverse(chol):
    """``Sigma^-1`` of every primitive and ``log|Sigma|``, from the Cholesky factors."""
    k, p, _ = chol.shape
    inv = np.empty_like(chol)
    for i in range(k):
        inv[i], info = lapack.dtrtri(chol[i], lower=1)
        if info != 0:
            raise np.linalg.LinAlgError(f"the weight covariance of primitive {i} is singular")
    logdet = 2.0 * np.log(np.diagonal(chol, axis1=1, axis2=2)).sum(axis=1)
    return inv.transpose(0, 2, 1) @ inv, logdet


def _factors(grams, sig_inv, sig_logdet, inv_noise):
    """Posterior precision factors of every (length, primitive) pair at once.

    ``H = Sigma^-1 + Psi^T R^-1 Psi`` (``Psi^T R^-1 Psi`` is block-diagonal:
    ``G_L / r_d`` per DoF) is the precision of the weights given a segment.
    With ``H = L L^T``: ``H^-1 = Linv^T Linv``, and the determinant lemma gives
    ``log|M| = log|I + C^T Psi^T R^-1 Psi C| = log|Sigma| + log|H|``.

    Parameters
    ----------
    grams : ndarray, shape (n_lengths, B, B)
    sig_inv : ndarray, shape (K, P, P)
    sig_logdet : ndarray, shape (K,)
    inv_noise : ndarray, shape (D,)

    Returns
    -------
    linv : ndarray, shape (n_lengths, K, P, P)
        Inverse of the lower Cholesky factor of each ``H``.
    logdet : ndarray, shape (n_lengths, K)
        ``log|M|``.
    """
    import torch

    nl, b, _ = grams.shape
    k, p, _ = sig_inv.shape
    d = len(inv_noise)
    h = np.repeat(sig_inv[None], nl, axis=0)  # (nl, K, P, P)
    for j in range(d):
        sl = slice(j * b, (j + 1) * b)
        h[:, :, sl, sl] += (grams * inv_noise[j])[:, None]
    ht = torch.from_numpy(h)
    lower, info = torch.linalg.cholesky_ex(ht)
    if bool((info != 0).any()):
        raise np.linalg.LinAlgError(
            "the posterior precision of the weights is not positive definite"
        )
    eye = torch.eye(p, dtype=ht.dtype).expand(nl, k, p, p)
    linv = torch.linalg.solve_triangular(lower, eye, upper=False).numpy()
    logdet_h = 2.0 * torch.log(torch.diagonal(lower, dim1=-2, dim2=-1)).sum(-1).numpy()
    return linv, logdet_h + sig_logdet[None]


#: (length, primitive) factors computed per batch (bytes of the precision matrices)
_BATCH_BYTES = 32 * 2**20


def _length_batches(stats, k: int):
    """The length groups of ``stats`` in batches whose factors fit in ``_BATCH_BYTES``."""
    p = stats.n_dofs * stats.n_basis
    per = max(1, _BATCH_BYTES // max(1, k * p * p * 8))
    groups = stats.groups
    for i in range(0, len(groups), per):
        yield groups[i : i + per]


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
    sig_inv, sig_logdet = _sigma_inverse(chol)
    out = np.empty((len(stats.length), k))
    for batch in _length_batches(stats, k):
        grams = np.stack([basis(length, b, stats.width)[1] for length, _ in batch])
        linv, logdet = _factors(grams, sig_inv, sig_logdet, inv_noise)
        for i, (length, idx) in enumerate(batch):
            if keep:
                cache[length] = linv[i]
            u, rr = _residual_terms(stats, idx, grams[i], mu3, inv_noise)
            # u^T H^-1 u = |Linv u|^2, per primitive
            v = u.transpose(1, 0, 2) @ linv[i].transpose(0, 2, 1)  # (K, n, p)
            quad = rr - np.einsum("kni,kni->nk", v, v)
            out[idx] = -0.5 * (length * d * _LOG_2PI + length * log_noise + logdet[i][None] + quad)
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
    sig = None  # Sigma^-1 and log|Sigma|, computed when a length is not cached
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
            linv = cache[length][ks]
        else:
            if sig is None:
                sig = _sigma_inverse(chol)
            linv = _factors(gram[None], sig[0][ks], sig[1][ks], inv_noise)[0][0]
        u, rr = _residual_terms(stats, idx, gram, mu3[ks], inv_noise)
        # posterior P = H^-1 = Linv^T Linv;  m = mu + H^-1 u = mu + Linv^T (Linv u)
        v = u.transpose(1, 0, 2) @ linv.transpose(0, 2, 1)  # (k', n, p)
        m = (mu[ks][:, None, :] + v @ linv).transpose(1, 0, 2)  # (n, k', p)
        big_p = linv.transpose(0, 2, 1) @ linv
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
