"""The ProMP model: fit, conditioning on via-points, sampling, likelihood; batched
endpoint-conditioned sampling (:class:`EndpointSampler`)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.linalg import cho_solve, cholesky, solve_triangular

from .._validation import as_rng, as_trajectory, check_finite
from .basis import check_phase, rbf_basis, safe_cholesky

__all__ = ["EndpointSampler", "ProMP", "ViaPoint"]

_LOG_2PI = float(np.log(2.0 * np.pi))


@dataclass(frozen=True)
class ViaPoint:
    """An observation to condition a ProMP on.

    Attributes
    ----------
    z : float
        Phase of the observation, in ``[0, 1]`` (0 is the start of the
        movement, 1 its end); any other value raises ``ValueError``.
    value : ndarray, shape (D,) or (len(dofs),)
        Desired position (or velocity) of every observed DoF.
    cov : float or ndarray of shape (n,) or (n, n)
        Observation covariance ``Sigma_y*`` over the ``n`` observed DoFs (a
        scalar is isotropic); smaller means the conditioned ProMP passes
        closer to ``value``.
    kind : {"position", "velocity"}
        What ``value`` constrains. Velocities are in units per second when
        ``duration`` is given, otherwise per unit phase.
    duration : float, optional
        Duration of the movement in seconds, for velocity via-points.
    dofs : sequence of int, optional
        The DoFs observed (distinct indices); default all. The others are
        left free, and move only through their correlation with these.
    """

    z: float
    value: np.ndarray
    cov: float | np.ndarray = 1e-8
    kind: str = "position"
    duration: float | None = None
    dofs: tuple[int, ...] | None = None

    def __post_init__(self) -> None:
        if np.ndim(self.z) != 0:
            raise ValueError(f"via-point phase z must be one real number in [0, 1]; got {self.z!r}")
        object.__setattr__(self, "z", float(check_phase(self.z, "z of the via-point")))


class ProMP:
    """A phase-based probabilistic movement primitive over ``D`` DoFs.

    Parameters
    ----------
    n_dofs : int
        Number of degrees of freedom ``D``.
    n_basis : int
        Basis functions per DoF ``K`` (default 20).
    width : float, optional
        RBF standard deviation in phase units (default one centre spacing).
    ridge : float
        Ridge penalty ``lambda`` of the per-demonstration regression.
    cov_reg : float
        Regulariser added to the weight covariance: ``Sigma_w = S + cov_reg *
        mean(diag(S)) * I + cov_floor * I``. With fewer demonstrations than
        weights the sample covariance ``S`` is singular; this keeps it SPD.
    cov_floor : float
        Absolute floor added to the diagonal of ``Sigma_w``.

    Attributes
    ----------
    mu_w_ : ndarray, shape (D * K,)
        Mean weights (DoF-major).
    sigma_w_ : ndarray, shape (D * K, D * K)
        Weight covariance (SPD).
    obs_var_ : ndarray, shape (D,)
        Per-DoF variance of the regression residual (observation noise).
    n_demos_ : int
        Number of demonstrations it was fitted on.
    """

    def __init__(
        self,
        n_dofs: int,
        n_basis: int = 20,
        width: float | None = None,
        ridge: float = 1e-6,
        cov_reg: float = 1e-4,
        cov_floor: float = 1e-10,
    ) -> None:
        if int(n_dofs) != n_dofs or n_dofs < 1:
            raise ValueError(f"n_dofs must be a positive integer; got {n_dofs}")
        if int(n_basis) != n_basis or n_basis < 2:
            raise ValueError(f"n_basis must be an integer >= 2; got {n_basis}")
        if width is not None and not (np.isfinite(width) and width > 0):
            raise ValueError(f"width must be a positive finite number; got {width}")
        if not (np.isfinite(ridge) and ridge >= 0):
            raise ValueError(f"ridge must be >= 0; got {ridge}")
        if not (np.isfinite(cov_reg) and cov_reg >= 0):
            raise ValueError(f"cov_reg must be >= 0; got {cov_reg}")
        self.n_dofs = int(n_dofs)
        self.n_basis = int(n_basis)
        self.width = None if width is None else float(width)
        self.ridge = float(ridge)
        self.cov_reg = float(cov_reg)
        self.cov_floor = float(cov_floor)
        self.mu_w_: np.ndarray | None = None
        self.sigma_w_: np.ndarray | None = None
        self.obs_var_: np.ndarray | None = None
        self.n_demos_ = 0

    # ------------------------------------------------------------------ basis
    @property
    def n_weights(self) -> int:
        """Length ``D * K`` of the weight vector."""
        return self.n_dofs * self.n_basis

    def phase(self, n_steps: int) -> np.ndarray:
        """Phase of each of ``n_steps`` equally spaced samples, shape (n_steps,)."""
        return np.linspace(0.0, 1.0, int(n_steps))

    def basis(self, z, derivative: bool = False):
        """Basis matrix ``Phi``, shape (T, K) (see :func:`rbf_basis`); ``z`` in ``[0, 1]``."""
        check_phase(z, "z")
        return rbf_basis(z, self.n_basis, self.width, derivative=derivative)

    def block_basis(self, z) -> np.ndarray:
        """Block basis ``Psi = kron(I_D, Phi)``, shape (T * D, D * K).

        ``Psi @ w`` is the DoF-major stacked trajectory ``vec(Y)``; ``z`` in
        ``[0, 1]``.
        """
        return np.kron(np.eye(self.n_dofs), self.basis(z))

    def block_basis_at(self, z: float) -> np.ndarray:
        """``Psi_t`` at one phase ``z`` in ``[0, 1]``, shape (D * K, D): ``y_t = Psi_t^T w``."""
        check_phase(z, "z")
        return self.block_basis(np.array([float(z)])).T

    # -------------------------------------------------------------- learning
    def _check_fitted(self) -> None:
        if self.mu_w_ is None:
            raise ValueError("this ProMP is not fitted yet; call fit(demonstrations) first")

    def weights_from_trajectory(self, trajectory) -> np.ndarray:
        """Ridge-regression weights of one trajectory.

        ``W = (Phi^T Phi + lambda I)^-1 Phi^T Y`` per DoF, which equals the
        paper's ``w = (Psi^T Psi + lambda I)^-1 Psi^T vec(Y)`` because ``Psi``
        is block diagonal.

        Parameters
        ----------
        trajectory : array-like, shape (T, D)

        Returns
        -------
        w : ndarray, shape (D * K,)
        """
        y = as_trajectory(trajectory, "trajectory", n_dofs=self.n_dofs, min_steps=self.n_basis)
        phi = self.basis(self.phase(len(y)))
        gram = phi.T @ phi + self.ridge * np.eye(self.n_basis)
        w = np.linalg.solve(gram, phi.T @ y)  # (K, D)
        return np.ascontiguousarray(w.T).reshape(-1)

    def fit(self, demonstrations: Sequence[np.ndarray]) -> ProMP:
        """Fit the Gaussian over weights to demonstrations.

        Parameters
        ----------
        demonstrations : list of array-like, each of shape (T_i, D)
            At least two demonstrations, each with at least ``n_basis`` steps.
            Durations may differ: each is mapped onto phase ``[0, 1]``.

        Returns
        -------
        self
        """
        if isinstance(demonstrations, np.ndarray) and demonstrations.ndim == 2:
            raise ValueError("demonstrations must be a list of (T, D) arrays; got one 2-D array")
        demos = list(demonstrations)
        if len(demos) < 2:
            raise ValueError(
                f"demonstrations must hold at least 2 trajectories to estimate a "
                f"covariance; got {len(demos)}"
            )
        weights = np.empty((len(demos), self.n_weights))
        sq_res = np.zeros(self.n_dofs)
        n_rows = 0
        for i, demo in enumerate(demos):
            y = as_trajectory(
                demo, f"demonstrations[{i}]", n_dofs=self.n_dofs, min_steps=self.n_basis
            )
            w = self.weights_from_trajectory(y)
            weights[i] = w
            fit = self.basis(self.phase(len(y))) @ w.reshape(self.n_dofs, self.n_basis).T
            sq_res += ((y - fit) ** 2).sum(axis=0)
            n_rows += len(y)
        self._set_from_weights(weights, sq_res / n_rows)
        self.n_demos_ = len(demos)
        return self

    def _set_from_weights(self, weights: np.ndarray, obs_var: np.ndarray) -> None:
        mu = weights.mean(axis=0)
        s = np.cov(weights, rowvar=False, ddof=1).reshape(self.n_weights, self.n_weights)
        scale = float(np.mean(np.diag(s)))
        s = s + (self.cov_reg * scale + self.cov_floor) * np.eye(self.n_weights)
        self.mu_w_ = mu
        self.sigma_w_ = 0.5 * (s + s.T)
        self.obs_var_ = np.maximum(np.asarray(obs_var, dtype=np.float64), 1e-12)

    @classmethod
    def from_params(
        cls,
        mu_w: np.ndarray,
        sigma_w: np.ndarray,
        n_dofs: int,
        n_basis: int,
        width: float | None = None,
        obs_var: np.ndarray | None = None,
        **kwargs,
    ) -> ProMP:
        """Build a ProMP from given weight statistics.

        Parameters
        ----------
        mu_w : ndarray, shape (D * K,)
        sigma_w : ndarray, shape (D * K, D * K)
            Symmetric positive semi-definite.
        obs_var : ndarray, shape (D,), optional
            Observation noise variance per DoF (default 1e-12).
        """
        p = cls(n_dofs, n_basis, width, **kwargs)
        mu = np.asarray(mu_w, dtype=np.float64).reshape(-1)
        sig = np.asarray(sigma_w, dtype=np.float64)
        if mu.shape != (p.n_weights,):
            raise ValueError(f"mu_w must have shape ({p.n_weights},); got {mu.shape}")
        if sig.shape != (p.n_weights, p.n_weights):
            raise ValueError(
                f"sigma_w must have shape ({p.n_weights}, {p.n_weights}); got {sig.shape}"
            )
        check_finite(mu, "mu_w")
        check_finite(sig, "sigma_w")
        if not np.allclose(sig, sig.T, atol=1e-10 * max(1.0, float(np.abs(sig).max()))):
            raise ValueError("sigma_w must be symmetric")
        p.mu_w_ = mu.copy()
        p.sigma_w_ = 0.5 * (sig + sig.T)
        if obs_var is None:
            p.obs_var_ = np.full(p.n_dofs, 1e-12)
        else:
            ov = np.asarray(obs_var, dtype=np.float64).reshape(-1)
            if ov.shape != (p.n_dofs,) or np.any(ov < 0) or not np.all(np.isfinite(ov)):
                raise ValueError(f"obs_var must be {p.n_dofs} non-negative finite values")
            p.obs_var_ = np.maximum(ov, 1e-12)
        p.n_demos_ = 0
        return p

    def copy(self) -> ProMP:
        """A deep copy."""
        self._check_fitted()
        p = ProMP.from_params(
            self.mu_w_,
            self.sigma_w_,
            self.n_dofs,
            self.n_basis,
            self.width,
            self.obs_var_,
            ridge=self.ridge,
            cov_reg=self.cov_reg,
            cov_floor=self.cov_floor,
        )
        p.n_demos_ = self.n_demos_
        return p

    # ------------------------------------------------------------ statistics
    def mean_trajectory(self, n_steps: int) -> np.ndarray:
        """Mean trajectory, shape (n_steps, D)."""
        self._check_fitted()
        phi = self.basis(self.phase(n_steps))
        return phi @ self.mu_w_.reshape(self.n_dofs, self.n_basis).T

    def cov_trajectory(self, n_steps: int, with_noise: bool = False) -> np.ndarray:
        """Per-step covariance between DoFs ``Psi_t^T Sigma_w Psi_t``, shape (n_steps, D, D)."""
        self._check_fitted()
        phi = self.basis(self.phase(n_steps))
        s = self.sigma_w_.reshape(self.n_dofs, self.n_basis, self.n_dofs, self.n_basis)
        cov = np.einsum("tk,dkel,tl->tde", phi, s, phi)
        if with_noise:
            cov = cov + np.diag(self.obs_var_)[None]
        return cov

    def var_trajectory(self, n_steps: int, with_noise: bool = False) -> np.ndarray:
        """Per-step variance of each DoF, shape (n_steps, D)."""
        self._check_fitted()
        phi = self.basis(self.phase(n_steps))
        s = self.sigma_w_.reshape(self.n_dofs, self.n_basis, self.n_dofs, self.n_basis)
        blocks = s[np.arange(self.n_dofs), :, np.arange(self.n_dofs), :]  # (D, K, K)
        var = np.einsum("tk,dkl,tl->td", phi, blocks, phi)
        if with_noise:
            var = var + self.obs_var_[None]
        return var

    # ----------------------------------------------------------- conditioning
    def _observation(self, via: ViaPoint) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if via.dofs is None:
            dofs = np.arange(self.n_dofs)
        else:
            dofs = np.asarray(via.dofs).reshape(-1)
            if (
                len(dofs) == 0
                or dofs.dtype.kind not in "iu"
                or len(np.unique(dofs)) != len(dofs)
                or dofs.min() < 0
                or dofs.max() >= self.n_dofs
            ):
                raise ValueError(
                    f"via-point dofs must be distinct DoF indices in 0..{self.n_dofs - 1}; "
                    f"got {via.dofs!r}"
                )
        d = len(dofs)
        value = np.asarray(via.value, dtype=np.float64).reshape(-1)
        if value.shape != (d,):
            raise ValueError(f"via-point value must have shape ({d},); got {value.shape}")
        check_finite(value, "via-point value")
        check_phase(via.z, "z of the via-point")
        cov = np.asarray(via.cov, dtype=np.float64)
        if cov.ndim == 0:
            cov = float(cov) * np.eye(d)
        elif cov.shape == (d,):
            cov = np.diag(cov)
        elif cov.shape != (d, d):
            raise ValueError(
                f"via-point cov must be a scalar, shape ({d},) or ({d}, {d}); got {cov.shape}"
            )
        check_finite(cov, "via-point cov")
        if np.any(np.linalg.eigvalsh(0.5 * (cov + cov.T)) < -1e-12):
            raise ValueError("via-point cov must be positive semi-definite")
        phi, dphi = self.basis(np.array([via.z]), derivative=True)
        if via.kind == "position":
            row = phi[0]
        elif via.kind == "velocity":
            if via.duration is not None and not via.duration > 0:
                raise ValueError(f"via-point duration must be > 0; got {via.duration}")
            row = dphi[0] / (via.duration if via.duration is not None else 1.0)
        else:
            raise ValueError(f"via-point kind must be 'position' or 'velocity'; got {via.kind!r}")
        h = np.kron(np.eye(self.n_dofs), row[None, :])[dofs]  # (n, D*K) = Psi_t^T
        return h, value, cov

    def _stack(self, via_points) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if isinstance(via_points, ViaPoint):
            via_points = [via_points]
        via_points = list(via_points)
        if not via_points:
            raise ValueError("via_points must hold at least one ViaPoint")
        obs = [self._observation(v) for v in via_points]
        h = np.vstack([o[0] for o in obs])
        y = np.concatenate([o[1] for o in obs])
        m = len(y)
        r = np.zeros((m, m))
        at = 0
        for o in obs:
            n = len(o[1])
            r[at : at + n, at : at + n] = o[2]
            at += n
        return h, y, r

    def condition(self, via_points) -> ProMP:
        """Condition on one or several via-points at once.

        Implements ``L = Sigma_w H^T (Sigma_y* + H Sigma_w H^T)^-1``,
        ``mu_w_new = mu_w + L (y* - H mu_w)``, ``Sigma_w_new = Sigma_w - L H
        Sigma_w`` where ``H`` stacks the ``Psi_t^T`` of all via-points (the
        paper's update, for several observations jointly).

        Parameters
        ----------
        via_points : ViaPoint or list of ViaPoint
            Each at a phase ``z`` in ``[0, 1]``.

        Returns
        -------
        ProMP
            A new, conditioned ProMP; ``self`` is unchanged.

        Raises
        ------
        ValueError
            A via-point's phase outside ``[0, 1]``, or a value, covariance,
            kind or DoF selection that does not fit this ProMP.
        """
        self._check_fitted()
        h, y, r = self._stack(via_points)
        s = self.sigma_w_
        sh = s @ h.T  # (DK, m)
        innov = r + h @ sh
        c = safe_cholesky(innov, "innovation covariance")
        gain = cho_solve((c, True), sh.T).T  # (DK, m)
        mu = self.mu_w_ + gain @ (y - h @ self.mu_w_)
        sig = s - gain @ sh.T
        out = self.copy()
        out.mu_w_ = mu
        out.sigma_w_ = 0.5 * (sig + sig.T)
        return out

    def condition_position(self, z: float, value, cov=1e-8) -> ProMP:
        """Condition on one position via-point at phase ``z`` in ``[0, 1]``.

        See :meth:`condition`; a phase outside ``[0, 1]`` raises ``ValueError``.
        """
        return self.condition([ViaPoint(z, np.asarray(value), cov, "position")])

    def endpoint_sampler(self, start_cov=1e-8, end_cov=1e-8) -> EndpointSampler:
        """A cached sampler for conditioning on start and end positions.

        The conditioning gain depends only on the ProMP and the conditioning
        phases, not on the values, so it is computed once here and reused for
        every sample (see :class:`EndpointSampler`).
        """
        return EndpointSampler(self, start_cov, end_cov)

    # --------------------------------------------------------------- sampling
    def sample_weights(self, n_samples: int = 1, seed=None) -> np.ndarray:
        """Draw weight vectors, shape (n_samples, D * K)."""
        self._check_fitted()
        rng = as_rng(seed)
        chol = safe_cholesky(self.sigma_w_, "sigma_w")
        eps = rng.standard_normal((int(n_samples), self.n_weights))
        return self.mu_w_[None] + eps @ chol.T

    def trajectories_from_weights(self, weights: np.ndarray, n_steps: int) -> np.ndarray:
        """Trajectories of weight vectors, shape (n_samples, n_steps, D)."""
        w = np.asarray(weights, dtype=np.float64).reshape(-1, self.n_dofs, self.n_basis)
        phi = self.basis(self.phase(n_steps))
        return np.einsum("tk,mdk->mtd", phi, w)

    def sample(
        self, n_steps: int, n_samples: int = 1, seed=None, with_noise: bool = False
    ) -> np.ndarray:
        """Sample trajectories.

        Parameters
        ----------
        n_steps : int
            Steps per trajectory (phase ``0..1`` equally spaced).
        n_samples : int
        seed : int or numpy.random.Generator, optional
        with_noise : bool
            Add the observation noise ``obs_var_`` to every sample.

        Returns
        -------
        ndarray, shape (n_samples, n_steps, D)
        """
        if int(n_steps) != n_steps or n_steps < 1:
            raise ValueError(f"n_steps must be a positive integer; got {n_steps}")
        rng = as_rng(seed)
        y = self.trajectories_from_weights(self.sample_weights(n_samples, rng), int(n_steps))
        if with_noise:
            y = y + rng.standard_normal(y.shape) * np.sqrt(self.obs_var_)
        return y

    # ------------------------------------------------------------- likelihood
    def log_likelihood(self, trajectory, obs_var=None) -> float:
        """Exact log-density of a trajectory, with the weights marginalised.

        ``vec(Y) ~ N(Psi mu_w, Psi Sigma_w Psi^T + R)`` with ``R`` the diagonal
        observation noise (``obs_var_`` per DoF, repeated over time). Evaluated
        in ``O(T D K^2 + (D K)^3)`` with the matrix determinant lemma and the
        Woodbury identity, never forming the ``(T D) x (T D)`` covariance.

        Parameters
        ----------
        trajectory : array-like, shape (T, D)
        obs_var : array-like, shape (D,), optional
            Observation noise variance per DoF (default ``obs_var_``).

        Returns
        -------
        float
        """
        self._check_fitted()
        y = as_trajectory(trajectory, "trajectory", n_dofs=self.n_dofs)
        ov = self.obs_var_ if obs_var is None else np.asarray(obs_var, dtype=np.float64)
        if ov.shape != (self.n_dofs,) or np.any(ov <= 0):
            raise ValueError(f"obs_var must be {self.n_dofs} positive values")
        t, d, k = len(y), self.n_dofs, self.n_basis
        phi = self.basis(self.phase(t))  # (T, K)
        resid = y - phi @ self.mu_w_.reshape(d, k).T  # (T, D)
        chol_s = safe_cholesky(self.sigma_w_, "sigma_w")  # Sigma = L L^T
        # G = L^T Psi^T R^-1 Psi L with Psi^T R^-1 Psi = blockdiag(Phi^T Phi / r_d)
        gram = phi.T @ phi
        a = np.kron(np.diag(1.0 / ov), gram)  # (DK, DK)
        g = chol_s.T @ a @ chol_s
        m = np.eye(d * k) + g
        cm = cholesky(m, lower=True, check_finite=False)
        logdet = t * float(np.sum(np.log(ov))) + 2.0 * float(np.sum(np.log(np.diag(cm))))
        u = ((phi.T @ resid) / ov[None, :]).T.reshape(-1)  # Psi^T R^-1 r, (DK,)
        v = solve_triangular(cm, chol_s.T @ u, lower=True, check_finite=False)
        quad = float(np.sum(resid**2 / ov[None, :])) - float(v @ v)
        return -0.5 * (t * d * _LOG_2PI + logdet + quad)

    # ---------------------------------------------------------- serialisation
    def to_arrays(self) -> dict[str, np.ndarray]:
        """Arrays and settings that :meth:`from_arrays` restores exactly."""
        self._check_fitted()
        return {
            "mu_w": self.mu_w_,
            "sigma_w": self.sigma_w_,
            "obs_var": self.obs_var_,
            "settings": np.array(
                [
                    self.n_dofs,
                    self.n_basis,
                    -1.0 if self.width is None else self.width,
                    self.ridge,
                    self.cov_reg,
                    self.cov_floor,
                    self.n_demos_,
                ],
                dtype=np.float64,
            ),
        }

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray]) -> ProMP:
        """Inverse of :meth:`to_arrays`."""
        st = np.asarray(arrays["settings"], dtype=np.float64)
        if st.shape != (7,):
            raise ValueError(f"ProMP settings must have 7 entries; got shape {st.shape}")
        width = None if st[2] < 0 else float(st[2])
        p = cls.from_params(
            arrays["mu_w"],
            arrays["sigma_w"],
            int(st[0]),
            int(st[1]),
            width,
            arrays["obs_var"],
            ridge=float(st[3]),
            cov_reg=float(st[4]),
            cov_floor=float(st[5]),
        )
        p.n_demos_ = int(st[6])
        return p

    def __repr__(self) -> str:
        state = f"fitted on {self.n_demos_} demos" if self.mu_w_ is not None else "not fitted"
        return f"ProMP(n_dofs={self.n_dofs}, n_basis={self.n_basis}, {state})"


class EndpointSampler:
    """Samples a ProMP conditioned on its start and end positions, in batches.

    Conditioning on ``y(0) = a`` and ``y(1) = b`` gives
    ``mu_new = mu_w + L (y* - H mu_w) = c + L y*`` and a covariance that does not
    depend on ``y*``, so the gain ``L``, the offset ``c`` and the Cholesky
    factor of ``Sigma_w_new`` are computed once per primitive. A batch of ``M``
    samples then costs two small matrix products.

    Parameters
    ----------
    promp : ProMP
        A fitted ProMP.
    start_cov, end_cov : float or ndarray (D,) or (D, D)
        Observation covariance of the start and end via-points; ``None``
        leaves that end unconditioned.
    """

    def __init__(self, promp: ProMP, start_cov=1e-8, end_cov=1e-8) -> None:
        promp._check_fitted()
        self.promp = promp
        d = promp.n_dofs
        vias, self._slots = [], []
        if start_cov is not None:
            vias.append(ViaPoint(0.0, np.zeros(d), start_cov))
            self._slots.append("start")
        if end_cov is not None:
            vias.append(ViaPoint(1.0, np.zeros(d), end_cov))
            self._slots.append("end")
        s = promp.sigma_w_
        if vias:
            h, _, r = promp._stack(vias)
            sh = s @ h.T
            c = safe_cholesky(r + h @ sh, "innovation covariance")
            gain = cho_solve((c, True), sh.T).T  # (DK, m)
            self.gain = gain
            self.offset = promp.mu_w_ - gain @ (h @ promp.mu_w_)
            post = s - gain @ sh.T
        else:
            self.gain = np.zeros((promp.n_weights, 0))
            self.offset = promp.mu_w_.copy()
            post = s
        self.sigma_post = 0.5 * (post + post.T)
        self.chol_post = safe_cholesky(self.sigma_post, "conditioned sigma_w", jitter=1e-10)
        self._basis_cache: dict[int, np.ndarray] = {}

    def mean_weights(self, start=None, end=None) -> np.ndarray:
        """Conditioned mean weights for a batch of endpoints.

        Parameters
        ----------
        start, end : ndarray, shape (M, D)
            Endpoints (only those that were conditioned at construction).

        Returns
        -------
        ndarray, shape (M, D * K)
        """
        parts = []
        for slot, val in (("start", start), ("end", end)):
            if slot in self._slots:
                if val is None:
                    raise ValueError(f"{slot} is required: this sampler conditions on it")
                parts.append(np.atleast_2d(np.asarray(val, dtype=np.float64)))
        if not parts:
            return np.broadcast_to(self.offset, (1, self.offset.size)).copy()
        ystar = np.hstack(parts)
        if ystar.shape[1] != self.gain.shape[1]:
            raise ValueError(
                f"endpoints must have {self.promp.n_dofs} DoFs; got {parts[0].shape[1]}"
            )
        return self.offset[None] + ystar @ self.gain.T

    def sample_weights(self, start=None, end=None, rng=None, n: int | None = None) -> np.ndarray:
        """Conditioned weight samples, shape (M, D * K)."""
        mean = self.mean_weights(start, end)
        if n is not None and mean.shape[0] == 1:
            mean = np.repeat(mean, n, axis=0)
        rng = as_rng(rng)
        eps = rng.standard_normal(mean.shape)
        return mean + eps @ self.chol_post.T

    def basis(self, n_steps: int) -> np.ndarray:
        """Cached basis matrix for ``n_steps`` equally spaced phases, shape (n_steps, K)."""
        phi = self._basis_cache.get(n_steps)
        if phi is None:
            phi = self.promp.basis(self.promp.phase(n_steps))
            self._basis_cache[n_steps] = phi
        return phi

    def sample(self, n_steps, start=None, end=None, rng=None) -> list[np.ndarray]:
        """Sample a batch of conditioned trajectories.

        Parameters
        ----------
        n_steps : int or array-like of int, shape (M,)
            Steps of each sample.
        start, end : ndarray, shape (M, D)
        rng : int or numpy.random.Generator, optional

        Returns
        -------
        list of ndarray, each of shape (n_steps[i], D)
        """
        w = self.sample_weights(start, end, rng, n=np.size(n_steps))
        m = w.shape[0]
        steps = np.broadcast_to(np.asarray(n_steps, dtype=np.int64), (m,))
        d, k = self.promp.n_dofs, self.promp.n_basis
        w = w.reshape(m, d, k)
        out: list[np.ndarray | None] = [None] * m
        for n in np.unique(steps):
            idx = np.flatnonzero(steps == n)
            # (T, K) @ (M, K, D) -> (M, T, D): one batched matmul per length
            traj = np.matmul(self.basis(int(n)), w[idx].transpose(0, 2, 1))
            for j, i in enumerate(idx):
                out[i] = traj[j]
        return out  # type: ignore[return-value]
