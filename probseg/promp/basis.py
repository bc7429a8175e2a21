"""The phase and the normalised radial basis functions of a ProMP, and a guarded Cholesky."""

from __future__ import annotations

import numpy as np
from scipy.linalg import cholesky

from .._validation import check_finite

__all__ = ["check_phase", "default_width", "rbf_basis", "safe_cholesky"]


def check_phase(z, name: str = "z") -> np.ndarray:
    """Validate phases: finite real numbers in ``[0, 1]`` (the movement's span).

    Returns the phases as a float64 array of the input's shape; raises
    ``ValueError`` naming ``name``, the allowed range and the first bad value.
    """
    raw = np.asarray(z)
    if raw.dtype.kind not in "iuf":
        raise ValueError(f"phase {name} must be a real number in [0, 1]; got {z!r}")
    arr = raw.astype(np.float64, copy=False)
    bad = ~(np.isfinite(arr) & (arr >= 0.0) & (arr <= 1.0))
    if bad.any():
        first = arr.reshape(-1)[np.flatnonzero(bad.reshape(-1))[0]]
        raise ValueError(
            f"phase {name} must lie in [0, 1] (0 is the start of the movement, 1 its end); "
            f"got {float(first)!r}"
        )
    return arr


def default_width(n_basis: int) -> float:
    # One centre spacing: neighbouring basis functions overlap enough for a
    # smooth fit without making Phi^T Phi ill-conditioned.
    return 1.0 / max(n_basis - 1, 1)


def rbf_basis(
    z: np.ndarray, n_basis: int, width: float | None = None, derivative: bool = False
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Normalised radial basis functions over the phase.

    ``b_k(z) = exp(-(z - c_k)^2 / (2 h^2))`` with centres ``c_k`` evenly spaced on
    ``[0, 1]`` and ``phi_k = b_k / sum_j b_j``.

    Parameters
    ----------
    z : array-like, shape (T,)
        Phase values. The basis itself is defined for any finite real
        number (the movement spans ``[0, 1]``); the :class:`ProMP` methods
        and :class:`ViaPoint` accept phases in ``[0, 1]`` only.
    n_basis : int
        Number of basis functions ``K``.
    width : float, optional
        Standard deviation ``h`` of each RBF in phase units; default one
        centre spacing ``1 / (K - 1)``.
    derivative : bool
        Also return ``d phi / d z``.

    Returns
    -------
    phi : ndarray, shape (T, K)
    dphi : ndarray, shape (T, K)
        Only when ``derivative`` is True.
    """
    z = np.asarray(z, dtype=np.float64).reshape(-1)
    check_finite(z, "z")
    h = default_width(n_basis) if width is None else float(width)
    centres = np.linspace(0.0, 1.0, n_basis)
    diff = z[:, None] - centres[None, :]
    # Subtracting the row maximum of the exponent keeps the normalisation
    # finite far outside [0, 1]; it cancels in phi.
    expo = -0.5 * (diff / h) ** 2
    expo -= expo.max(axis=1, keepdims=True)
    b = np.exp(expo)
    s = b.sum(axis=1, keepdims=True)
    phi = b / s
    if not derivative:
        return phi
    db = -diff / h**2 * b
    ds = db.sum(axis=1, keepdims=True)
    dphi = db / s - phi * ds / s
    return phi, dphi


def safe_cholesky(a: np.ndarray, name: str = "covariance", jitter: float = 1e-12) -> np.ndarray:
    """Lower Cholesky factor of a symmetric PSD matrix, adding jitter if needed.

    The jitter starts at ``jitter * mean(diag(a))`` and grows tenfold until the
    factorisation succeeds (at most 10 times).
    """
    a = 0.5 * (a + a.T)
    scale = float(np.mean(np.diag(a))) if a.size else 1.0
    scale = scale if scale > 0 else 1.0
    eps = 0.0
    for _ in range(12):
        try:
            return cholesky(a + eps * np.eye(a.shape[0]), lower=True, check_finite=False)
        except np.linalg.LinAlgError:
            eps = jitter * scale if eps == 0.0 else eps * 10.0
    raise ValueError(f"{name} is not positive semi-definite (Cholesky failed with jitter {eps})")
