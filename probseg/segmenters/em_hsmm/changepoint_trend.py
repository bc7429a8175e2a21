"""A drift per segment in the change-point HSMM (``trend=True``): reaches are one segment.

A segment mean of its own (:mod:`.changepoint`) describes a hold or a
repeated movement; a slow reach from one posture to another, whose bins move
steadily, it can only approximate by a staircase of short segments. With
``trend=True`` every segment also draws a drift ``beta ~ N(0, C_k)`` (per
bin, in standardised units): its bins are
``y_b = mu + (b - c) beta + e_b`` with ``c`` the segment's middle bin.

Since ``sum_b (b - c) = 0`` over the segment, the drift's term is orthogonal
to the mean's, and both are summed out in closed form, each in its own
whitened, rotated coordinates: with ``u_b`` the bins whitened by
``W_k`` and tempered by ``w``, ``R = sqrt(w) V^T A^{-1}``
(``V diag(lam) V^T = w A^{-1} C_k A^{-T}``), ``T = sum_b (b - c) R (y_b - m_k)``
and ``Q = L (L^2 - 1) / 12``, the drift adds
``sum_d [lam_d T_d^2 / (2 (1 + Q lam_d)) - log(1 + Q lam_d) / 2]`` to the
segment's log-marginal: the same form as the mean's, from two cumulative sums
(of the rotated bins and of the bin index times them). The posterior of
``R beta`` is ``N(lam T / (1 + Q lam), lam / (1 + Q lam))`` per coordinate,
which gives the M-step of ``C_k`` (shrunk toward :data:`SLOPE_FLOOR` times the
identity by the between prior's pseudo-segments) and the drift's share of
the bins' scatter. ``C_k = 0`` is the model without drift.
"""

from __future__ import annotations

import numpy as np

__all__ = ["SLOPE_FLOOR", "slope_rotation", "trend_marginal", "trend_moments", "index_sums"]

#: the drift covariance's shrinkage target (times the identity; standardised units per bin)
SLOPE_FLOOR = 1e-4


def _sym(a):
    return 0.5 * (a + np.swapaxes(a, -1, -2))


def slope_rotation(within: np.ndarray, slope: np.ndarray, weight: float):
    """``(R, lam)``: ``R beta`` has independent coordinates of variance ``lam`` (docstring)."""
    chol = np.linalg.cholesky(within)
    inv = np.linalg.solve(chol, np.eye(len(chol)))
    lam, vec = np.linalg.eigh(weight * _sym(inv @ slope @ inv.T))
    return np.sqrt(weight) * vec.T @ inv, np.maximum(lam, 0.0)


def index_sums(v: np.ndarray):
    """Cumulative sums of ``v`` (n, F) and of ``b v_b``, each with a leading zero row."""
    f = v.shape[1]
    b = np.arange(len(v), dtype=np.float64)[:, None]
    zero = np.zeros((1, f))
    return np.vstack([zero, np.cumsum(v, axis=0)]), np.vstack([zero, np.cumsum(b * v, axis=0)])


def centred_sums(sums, start, end) -> np.ndarray:
    """``sum_b (b - c) v_b`` of the segments ``[start, end)`` (c their middle bin)."""
    c1, cb = sums
    mid = 0.5 * (start + end - 1).astype(np.float64)
    return (cb[end] - cb[start]) - mid[:, None] * (c1[end] - c1[start])


def quad_length(length: np.ndarray) -> np.ndarray:
    """``Q = sum_b (b - c)^2 = L (L^2 - 1) / 12``."""
    length = np.asarray(length, dtype=np.float64)
    return length * (length**2 - 1.0) / 12.0


def trend_marginal(t_sum: np.ndarray, q: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """The drift's share of segments' log-marginals (docstring), shape (m,)."""
    nq = q[:, None] * lam[None, :]
    return np.sum(0.5 * lam * t_sum**2 / (1.0 + nq) - 0.5 * np.log1p(nq), axis=1)


def trend_moments(z_sums, start, end, g, rot, lam):
    """The drift's posterior moments, weighted by ``g``, for the M-step.

    ``z_sums``: :func:`index_sums` of the bins (unrotated). Returns
    ``(sum_g E[beta beta^T], sum_g E[Q beta beta^T] - (Y beta^T + beta Y^T))``
    with ``Y = sum_b (b - c) y_b``: the second is the drift's share of the
    bins' scatter about their segment's line.
    """
    y_t = centred_sums(z_sums, start, end)  # (m, F), y space
    q = quad_length(end - start)
    t_sum = y_t @ rot.T
    denom = 1.0 + q[:, None] * lam
    back = np.linalg.inv(rot)
    nu = lam * t_sum / denom  # (m, F): the posterior mean of R beta
    beta = nu @ back.T
    var = lam / denom
    # E[beta beta^T] = beta beta^T + back diag(var) back^T
    s_bb = (beta * g[:, None]).T @ beta + back @ ((g @ var)[:, None] * back.T)
    s_qbb = (beta * (g * q)[:, None]).T @ beta + back @ (((g * q) @ var)[:, None] * back.T)
    cross = (y_t * g[:, None]).T @ beta
    return s_bb, s_qbb - cross - cross.T


def hard_slopes(z_sums, start, end):
    """Least-squares drift of each segment (zero for one-bin segments) and ``Q``."""
    y_t = centred_sums(z_sums, start, end)
    q = quad_length(end - start)
    slope = np.where(q[:, None] > 0, y_t / np.maximum(q, 1e-12)[:, None], 0.0)
    return slope, q
