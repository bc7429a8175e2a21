"""The ProMP hidden semi-Markov model as a Pyro program.

Two programs share the parameters of a fitted model (:class:`~.em.HSMMParams`):

``PyroHSMM.generate(n_segments)``, the generative story::

    k_0 ~ Categorical(pi)                      first primitive
    for i = 0 .. n_segments - 1:
        k_i ~ Categorical(A[k_{i-1}])          (i > 0) next primitive
        d_i ~ LogNormal(m_{k_i}, s_{k_i})      duration, samples (rounded)
        y_i ~ MultivariateNormal(Psi mu_k, Psi Sigma_k Psi^T + R (x) I)
                                               the ProMP marginal over the
                                               segment's phase linspace(0, 1, d_i)
    trajectory = concat(y_0, ..., y_{n-1})

Segments are independent given their primitives (the HSMM's assumption):
generated trajectories jump at the boundaries. For continuous tasks, export the
library (:meth:`EMHSMMSegmenter.to_library`) to the StitchMP generator.

``PyroHSMM.model(trajectories, lattice)``, the scoring program: the segment
boundaries and primitives are summed out exactly over the candidate lattice
by the semi-Markov forward recursion (``torch.logsumexp``), each segment's
density being the log-probability of a ``pyro.distributions``
``MultivariateNormal`` (the ProMP marginal, built from
:class:`probseg.promp.ProMP`'s mean trajectory and block basis) plus a
``LogNormal`` duration and ``Categorical`` primitive choices; the marginal of
each trajectory enters the trace through ``pyro.factor``, so
``poutine.trace(model).get_trace(...).log_prob_sum()`` is ``log p(X | theta)``
on the lattice. It builds the full ``(L D) x (L D)`` covariance of every
segment and is meant for checking and small data; the fit uses the same
density in the numpy path of :mod:`.scoring` (the tests check that both
agree).

Plate-free on purpose: trajectories have different lengths and lattices.
"""

from __future__ import annotations

import numpy as np
import pyro
import pyro.distributions as dist
import torch
from pyro import poutine

from probseg.promp import ProMP

from .em import HSMMParams
from .lattice import Lattice

__all__ = ["PyroHSMM"]


class PyroHSMM:
    """Pyro programs of a ProMP HSMM with fixed parameters.

    Parameters
    ----------
    params : HSMMParams
    n_basis : int
    width : float, optional
        RBF width of the ProMPs (default one centre spacing).
    """

    def __init__(self, params: HSMMParams, n_basis: int, width: float | None = None):
        self.params = params
        self.n_basis = int(n_basis)
        self.width = width
        self.n_dofs = len(params.noise)
        self.promps = [
            ProMP.from_params(
                params.mu[k], params.sigma[k], self.n_dofs, self.n_basis, width, params.noise
            )
            for k in range(params.n_primitives)
        ]
        t = torch.float64
        self._log_pi = torch.as_tensor(params.log_pi, dtype=t)
        self._log_a = torch.as_tensor(params.log_a, dtype=t)
        self._dur_mean = torch.as_tensor(params.dur_mean, dtype=t)
        self._dur_std = torch.as_tensor(params.dur_std, dtype=t)

    # -------------------------------------------------------- distributions
    def segment_distribution(self, k: int, n_steps: int) -> dist.MultivariateNormal:
        """ProMP ``k``'s marginal over ``n_steps`` samples, on DoF-major ``vec(Y)``."""
        promp = self.promps[k]
        mean = promp.mean_trajectory(n_steps).T.reshape(-1)  # DoF-major
        psi = promp.block_basis(promp.phase(n_steps))  # (n_steps * D, D * B)
        cov = psi @ promp.sigma_w_ @ psi.T + np.kron(np.diag(promp.obs_var_), np.eye(n_steps))
        return dist.MultivariateNormal(
            torch.as_tensor(mean, dtype=torch.float64),
            covariance_matrix=torch.as_tensor(0.5 * (cov + cov.T), dtype=torch.float64),
        )

    def duration_distribution(self, k: int) -> dist.LogNormal:
        """Log-normal duration (samples) of primitive ``k``."""
        return dist.LogNormal(self._dur_mean[k], self._dur_std[k])

    # ------------------------------------------------------------ generate
    def generate(self, n_segments: int):
        """The generative program (see the module docstring).

        Sample sites: ``k_i`` (primitive), ``d_i`` (duration), ``y_i``
        (the segment, DoF-major ``vec``).

        Returns
        -------
        trajectory : torch.Tensor, shape (T, D)
        """
        pieces = []
        k = None
        for i in range(int(n_segments)):
            logits = self._log_pi if k is None else self._log_a[k]
            k = int(pyro.sample(f"k_{i}", dist.Categorical(logits=logits)))
            d = pyro.sample(f"d_{i}", self.duration_distribution(k))
            n = max(int(torch.round(d)), 2)
            y = pyro.sample(f"y_{i}", self.segment_distribution(k, n))
            pieces.append(y.reshape(self.n_dofs, n).T)
        return torch.cat(pieces, dim=0)

    def sample_trajectory(self, n_segments: int, seed=None):
        """Run :meth:`generate` under ``poutine.trace``.

        Parameters
        ----------
        n_segments : int
        seed : int, optional
            Seeds torch's generator inside a forked RNG state (the global state
            is left as it was).

        Returns
        -------
        trajectory : ndarray, shape (T, D)
        boundaries : ndarray of int64
            First index of every segment but the first.
        labels : list of int
            Primitive of each segment.
        """
        if int(n_segments) != n_segments or n_segments < 1:
            raise ValueError(f"n_segments must be a positive integer; got {n_segments}")
        with torch.random.fork_rng(devices=[]):
            if seed is not None:
                torch.manual_seed(int(np.random.default_rng(seed).integers(2**31)))
            tr = poutine.trace(self.generate).get_trace(int(n_segments))
        traj = tr.nodes["_RETURN"]["value"].numpy()
        labels = [int(tr.nodes[f"k_{i}"]["value"]) for i in range(int(n_segments))]
        lengths = [
            int(tr.nodes[f"y_{i}"]["value"].shape[0]) // self.n_dofs for i in range(n_segments)
        ]
        bounds = np.cumsum(lengths)[:-1].astype(np.int64)
        return traj, bounds, labels

    # --------------------------------------------------------------- score
    def _segment_scores(self, y: torch.Tensor, nodes, seg_ids, lattice: Lattice):
        """``log p(segment, duration | k)`` of the given lattice segments, (n, K)."""
        k_count = self.params.n_primitives
        out = torch.empty((len(seg_ids), k_count), dtype=torch.float64)
        for r, sid in enumerate(seg_ids):
            a, b = int(lattice.seg_start[sid]), int(lattice.seg_end[sid])
            vec = y[a:b].T.reshape(-1)
            length = torch.tensor(float(b - a), dtype=torch.float64)
            for k in range(k_count):
                out[r, k] = self.segment_distribution(k, b - a).log_prob(vec) + (
                    self.duration_distribution(k).log_prob(length)
                )
        return out

    def model(self, trajectories, lattice: Lattice):
        """The scoring program: ``pyro.factor`` of each trajectory's lattice marginal.

        Parameters
        ----------
        trajectories : list of ndarray or torch.Tensor, each (T_n, D)
        lattice : Lattice
            Built on the same trajectories.
        """
        for n, y in enumerate(trajectories):
            y = torch.as_tensor(np.asarray(y), dtype=torch.float64)
            m = int(lattice.n_last[n])
            idx = lattice.seg_index[n]
            ids = [(j, s, int(idx[j, s])) for j in range(1, m + 1) for s in range(idx.shape[1])]
            ids = [t for t in ids if t[2] >= 0]
            scores = self._segment_scores(y, lattice.nodes[n], [t[2] for t in ids], lattice)
            incoming: dict[int, list] = {}
            for r, (j, s, _) in enumerate(ids):
                incoming.setdefault(j, []).append((j - s - 1, r))
            # semi-Markov forward recursion over the lattice nodes
            pre = {0: self._log_pi}  # log p(data so far, a segment with label k starts at node i)
            alpha = {}  # log p(data so far, a segment with label k ends at node j)
            for j in range(1, m + 1):
                terms = [pre[i] + scores[r] for i, r in incoming.get(j, []) if i in pre]
                if not terms:
                    continue
                alpha[j] = torch.logsumexp(torch.stack(terms), dim=0)
                if j < m:
                    pre[j] = torch.logsumexp(alpha[j][:, None] + self._log_a, dim=0)
            if m not in alpha:
                raise ValueError(f"trajectory {n}: its lattice has no segmentation")
            pyro.factor(f"trajectory_{n}", torch.logsumexp(alpha[m], dim=0))

    def log_marginal(self, trajectories, lattice: Lattice) -> float:
        """``log p(X | theta)`` on the lattice, from the trace of :meth:`model`."""
        tr = poutine.trace(self.model).get_trace(trajectories, lattice)
        return float(tr.log_prob_sum())
