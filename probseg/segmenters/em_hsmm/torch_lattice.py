"""The candidate lattice in torch: exact log Z batched over trajectories, marginals by autograd.

:class:`TorchLattice` runs the semi-Markov forward recursion of
:mod:`.lattice` on torch tensors, vectorised over trajectories and
primitives (a loop over the lattice nodes only), on the same
:class:`~.lattice.Lattice` (``seg_index``, ``n_last``)::

    pre[0, k]   = log pi_k
    alpha[j, k] = logsumexp_{s < S} (pre[j - 1 - s, k] + e[(j, s), k])
    pre[j, k]   = logsumexp_l (alpha[j, l] + log A[l, k])
    log Z_n     = logsumexp_k alpha[M_n, k]

``log Z`` is differentiable in the segment scores and in ``log pi``,
``log A``; its gradients are the posterior marginals (the forward-backward
identity, :meth:`TorchLattice.marginals`)::

    d log Z / d e[s, k]      = p(segment s occurs with primitive k | X)       (gamma)
    d log Z / d log pi_k     = expected number of first segments with k
    d log Z / d log A[l, k]  = expected number of transitions l -> k         (xi)

so a model written in torch gets its E-step quantities, and a gradient-based
fit its gradients, from the one computation. Missing edges carry the score
``NEG = -1e30`` instead of ``-inf``: every ``logsumexp`` then has finite
gradients (an edge with score ``NEG`` has posterior exactly 0).

:class:`TorchSegments` holds the sufficient statistics of every lattice
segment (:class:`~.scoring.SegmentStats`) on the device and evaluates the
terms of the ProMP marginal of :mod:`.scoring` in torch, batched over the
segment lengths: the Mahalanobis term and the log-determinant of

.. math::  vec(Y) \\sim N(\\Psi_L \\mu_k, \\Psi_L \\Sigma_k \\Psi_L^T + R \\otimes I_L)

for every segment and primitive (matrix determinant lemma and Woodbury, with
``H = Sigma_k^-1 + Psi_L^T R^-1 Psi_L``, the weights' posterior precision,
factored once per length and primitive). A Gaussian emission is
``-(n log 2 pi + logdet + quad) / 2``; a
Student-t (:mod:`.pyro_model`) uses the same two terms.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from .lattice import Lattice
from .scoring import SegmentStats, basis

__all__ = ["NEG", "ModelDomainError", "TorchLattice", "TorchSegments", "boundary_probabilities"]

#: the score of an impossible segment (finite, so that gradients stay finite)
NEG = -1e30
LOG_2PI = math.log(2.0 * math.pi)


class ModelDomainError(ValueError):
    """The parameters lie where the model's densities are not finite (NaN scores, a
    covariance that is not positive definite, a trajectory with no possible segmentation)."""


class TorchLattice:
    """A :class:`~.lattice.Lattice` on a torch device.

    Parameters
    ----------
    lattice : Lattice
    device : torch.device or str, optional
    dtype : torch.dtype
    """

    def __init__(self, lattice: Lattice, device=None, dtype=torch.float64):
        self.lattice = lattice
        self.device = torch.device("cpu") if device is None else torch.device(device)
        self.dtype = dtype
        idx = lattice.seg_index.copy()
        idx[idx < 0] = lattice.n_segments  # the padding row of :meth:`dense`
        self.index = torch.as_tensor(idx, device=self.device)
        self.last = torch.as_tensor(lattice.n_last, device=self.device)
        self.n_segments = int(lattice.n_segments)

    @property
    def n_traj(self) -> int:
        return int(self.index.shape[0])

    def dense(self, scores: torch.Tensor) -> torch.Tensor:
        """Scores ``(n_segments, K)`` as ``(N, M_max + 1, S, K)``, ``NEG`` off the lattice."""
        k = scores.shape[1]
        pad = torch.full((1, k), NEG, dtype=scores.dtype, device=scores.device)
        return torch.cat([scores.clamp_min(NEG), pad])[self.index]

    def log_partition(self, scores, log_pi, log_a) -> torch.Tensor:
        """``log Z_n``: the log marginal of every trajectory over its segmentations and labels.

        Parameters
        ----------
        scores : torch.Tensor, shape (n_segments, K)
            Log-score of every segment under every primitive (observation plus
            duration); ``-inf`` is allowed (an impossible segment), NaN is not.
        log_pi : torch.Tensor, shape (K,)
        log_a : torch.Tensor, shape (K, K)

        Returns
        -------
        torch.Tensor, shape (N,)
            Differentiable; below ``NEG / 2`` where no segmentation is possible.
        """
        if scores.shape[0] != self.n_segments:
            raise ValueError(
                f"scores must have one row per lattice segment ({self.n_segments}); "
                f"got shape {tuple(scores.shape)}"
            )
        if bool(torch.isnan(scores).any()):
            bad = torch.nonzero(torch.isnan(scores).any(dim=1))[:5, 0].tolist()
            rows = self.lattice.seg_traj[bad].tolist()
            raise ModelDomainError(
                f"segment scores are NaN (segments {bad} of trajectories {rows}): the "
                "model's densities are not defined at its parameters"
            )
        e = self.dense(scores)
        n, m1, s_max, k = e.shape
        log_a = log_a.clamp_min(NEG)
        # window[:, q] = pre[j - 1 - q]: the log-mass entering node j - 1 - q (a rolling
        # buffer: one concatenation per node instead of stacking s_max tensors)
        window = torch.cat(
            [
                log_pi.clamp_min(NEG).expand(n, 1, k),
                torch.full((n, s_max - 1, k), NEG, dtype=scores.dtype, device=scores.device),
            ],
            dim=1,
        )
        alphas = []
        for j in range(1, m1):
            s = min(s_max, j)
            alpha = torch.logsumexp(window[:, :s] + e[:, j, :s], dim=1)  # (N, K)
            alphas.append(alpha)
            pre = torch.logsumexp(alpha[:, :, None] + log_a[None], dim=1)
            window = torch.cat([pre[:, None], window[:, : s_max - 1]], dim=1)
        alpha = torch.stack(alphas, dim=1)  # (N, M_max, K): nodes 1 .. M_max
        ends = alpha[torch.arange(n, device=alpha.device), self.last - 1]
        return torch.logsumexp(ends, dim=1)

    def marginals(self, scores, log_pi, log_a):
        """Posterior marginals as the gradients of ``log Z`` (see the module docstring).

        Returns
        -------
        log_z : torch.Tensor, shape (N,)
        gamma : torch.Tensor, shape (n_segments, K)
            Posterior of every segment and label (as ``Lattice.forward_backward``).
        first : torch.Tensor, shape (K,)
        xi : torch.Tensor, shape (K, K)
        """
        with torch.enable_grad():
            s = scores.detach().clone().requires_grad_(True)
            lp = log_pi.detach().clone().requires_grad_(True)
            la = log_a.detach().clone().requires_grad_(True)
            log_z = self.log_partition(s, lp, la)
            gamma, first, xi = torch.autograd.grad(log_z.sum(), [s, lp, la])
        return log_z.detach(), gamma, first, xi


def boundary_probabilities(lattice: Lattice, gamma: np.ndarray, lengths) -> list[np.ndarray]:
    """Posterior probability that a segment starts at each sample (0 off the candidates).

    Parameters
    ----------
    lattice : Lattice
    gamma : ndarray, shape (n_segments, K)
        Segment posteriors.
    lengths : sequence of int
        ``T_n`` of every trajectory.
    """
    out = [np.zeros(int(t)) for t in lengths]
    seg_p = np.asarray(gamma).sum(axis=1)
    inner = lattice.seg_start > 0
    for n, o in enumerate(out):
        mine = inner & (lattice.seg_traj == n)
        np.add.at(o, lattice.seg_start[mine], seg_p[mine])
    return [np.clip(o, 0.0, 1.0) for o in out]


class TorchSegments:
    """Sufficient statistics of every lattice segment on a device, grouped by length.

    Segments of equal length share ``Phi_L^T Phi_L`` and so the factor of
    ``H``; the triangular solves run over buckets of lengths whose segment
    counts round up to the same power of two (at most twice the segments,
    padding included).

    Parameters
    ----------
    stats : SegmentStats
    device : torch.device or str, optional
    dtype : torch.dtype
    """

    def __init__(self, stats: SegmentStats, device=None, dtype=torch.float64):
        dev = torch.device("cpu") if device is None else torch.device(device)
        self.device, self.dtype = dev, dtype
        self.n_dofs, self.n_basis = int(stats.n_dofs), int(stats.n_basis)
        n = len(stats.length)
        self.n_segments = n
        tt = {"dtype": dtype, "device": dev}
        self.proj = torch.as_tensor(stats.proj, **tt)  # (n, D, B)
        self.sq = torch.as_tensor(stats.sq, **tt)  # (n, D)
        self.length = torch.as_tensor(stats.length, **tt)  # (n,)
        # groups (segments of one length) ordered so that every bucket (groups whose
        # counts round up to the same power of two) is a contiguous range of them
        sizes = np.array([len(idx) for _, idx in stats.groups])
        pad = 2 ** np.ceil(np.log2(sizes)).astype(np.int64)
        groups = [stats.groups[g] for g in np.argsort(pad, kind="stable")]
        pad = np.sort(pad, kind="stable")
        glen = [length for length, _ in groups]
        self.gram = torch.as_tensor(
            np.stack([basis(length, self.n_basis, stats.width)[1] for length in glen]), **tt
        )  # (G, B, B)
        gid = np.empty(n, dtype=np.int64)
        for g, (_, idx) in enumerate(groups):
            gid[idx] = g
        self.gid = torch.as_tensor(gid, device=dev)
        self.buckets = []
        order = []
        for p in np.unique(pad):
            gs = np.flatnonzero(pad == p)
            table = np.full((len(gs), int(p)), n, dtype=np.int64)  # n: the padding row
            for r, g in enumerate(gs):
                ids = groups[g][1]
                table[r, : len(ids)] = ids
            valid = table < n
            order.append(table[valid])
            rows = slice(int(gs[0]), int(gs[-1]) + 1)
            self.buckets.append(
                (rows, torch.as_tensor(table, device=dev), torch.as_tensor(valid, device=dev))
            )
        perm = np.concatenate(order)
        inv = np.empty(n, dtype=np.int64)
        inv[perm] = np.arange(n)
        self.inv_perm = torch.as_tensor(inv, device=dev)

    def promp_terms(self, mu, sigma, noise):
        """Mahalanobis term and log-determinant of every segment's ProMP marginal.

        Parameters
        ----------
        mu : torch.Tensor, shape (K, D * B)
        sigma : torch.Tensor, shape (K, D * B, D * B)
            Weight covariances (symmetric positive definite).
        noise : torch.Tensor, shape (D,)
            Observation noise variances (> 0).

        Returns
        -------
        quad : torch.Tensor, shape (n_segments, K)
            ``r^T S^-1 r`` with ``r = vec(Y) - Psi mu_k`` and ``S`` the marginal covariance.
        logdet : torch.Tensor, shape (n_segments, K)
            ``log |S|``.
        n_dims : torch.Tensor, shape (n_segments,)
            ``L * D``, the dimension of ``vec(Y)``.
        """
        k, p = mu.shape
        d, b = self.n_dofs, self.n_basis
        if p != d * b or sigma.shape != (k, p, p) or noise.shape != (d,):
            raise ValueError(
                f"ProMP parameters must have shapes mu (K, {d * b}), sigma (K, {d * b}, "
                f"{d * b}), noise ({d},); got {tuple(mu.shape)}, {tuple(sigma.shape)}, "
                f"{tuple(noise.shape)}"
            )
        chol, info = torch.linalg.cholesky_ex(0.5 * (sigma + sigma.mT))
        if bool((info != 0).any()):
            bad = torch.nonzero(info)[:, 0].tolist()
            raise ModelDomainError(f"sigma of primitives {bad} is not positive definite")
        inv = 1.0 / noise
        # |S| = |R (x) I| |Sigma| |H| and r^T S^-1 r = r^T R^-1 r - u^T H^-1 u, with
        # H = Sigma^-1 + Psi^T R^-1 Psi (per length and primitive) and u = Psi^T R^-1 r
        prec = torch.cholesky_inverse(chol)  # (K, P, P)
        logdet_sigma = 2.0 * torch.log(torch.diagonal(chol, dim1=-2, dim2=-1)).sum(-1)
        eye = torch.diag_embed(inv)  # (D, D)
        a = torch.einsum("gbc,de->gdbec", self.gram, eye).reshape(-1, 1, p, p)  # (G, 1, P, P)
        lm, info = torch.linalg.cholesky_ex(prec[None] + a)  # (G, K, P, P)
        if bool((info != 0).any()):
            raise ModelDomainError("Sigma^-1 + Psi^T R^-1 Psi is not positive definite")
        logdet_m = logdet_sigma + 2.0 * torch.log(torch.diagonal(lm, dim1=-2, dim2=-1)).sum(-1)
        mu3 = mu.reshape(k, d, b)
        gmu = torch.einsum("gbc,kdc->gkdb", self.gram, mu3)  # Phi^T Phi mu, (G, K, D, B)
        mu_inv = mu3 * inv[None, :, None]
        mgm = torch.einsum("kdb,gkdb->gk", mu_inv, gmu)
        u = (self.proj[:, None] - gmu[self.gid]) * inv[None, None, :, None]  # (n, K, D, B)
        rr = (
            (self.sq @ inv)[:, None]
            - 2.0 * torch.einsum("kdb,ndb->nk", mu_inv, self.proj)
            + mgm[self.gid]
        )
        u = u.reshape(-1, k, p)
        t = torch.cat([u, torch.zeros((1, k, p), dtype=u.dtype, device=u.device)])
        parts = []
        for rows, table, valid in self.buckets:
            tb = t[table].permute(0, 2, 3, 1)  # (n_g, K, P, s)
            v = torch.linalg.solve_triangular(lm[rows], tb, upper=False)
            parts.append((v * v).sum(dim=2).permute(0, 2, 1)[valid])  # (n_valid, K)
        vv = torch.cat(parts)[self.inv_perm]
        quad = rr - vv
        logdet = (self.length * torch.log(noise).sum())[:, None] + logdet_m[self.gid]
        return quad, logdet, self.length * d

    def gaussian_scores(self, mu, sigma, noise) -> torch.Tensor:
        """Log ProMP marginal of every segment under every primitive, shape (n_segments, K)."""
        quad, logdet, n_dims = self.promp_terms(mu, sigma, noise)
        return -0.5 * (n_dims[:, None] * LOG_2PI + logdet + quad)
