"""The change-point HSMM as a Pyro program, and its MAP fit (``engine="pyro"``).

:class:`ChangepointProgram` is the model of :mod:`.changepoint` written as a
Pyro program over the standardised bins of the training recordings::

    pi         ~ Dirichlet(2)                               first state      (K,)    (K > 1)
    A[k, -k]   ~ Dirichlet(2)                               transitions      (K, K-1) (K > 2)
    mean       ~ flat                                       mean of the segment means (K, F)
    between    ~ CovariancePrior(lambda_b, T_k)             their covariance (K, F, F)
    within     ~ CovariancePrior(lambda, I)                 the bins' covariance about
                                                            their segment's mean (K, F, F)
    duration   ~ the duration piece's sites (lengths in bins; log-normal by default)
    log p(Z | .) = sum_n log Z_n                            pyro.factor("log_likelihood")

``log Z_n`` sums out the segmentation, the states and every segment's own
mean ``mu ~ N(mean_k, between_k)`` exactly: each segment of the regular
lattice of bin edges scores its tempered bins' marginal (the closed form of
:mod:`.changepoint`, written here with triangular solves instead of an
eigendecomposition so that its gradient is defined where eigenvalues
coincide) plus its duration, and the semi-Markov forward recursion of
:class:`~.torch_lattice.TorchLattice` adds them up. ``CovariancePrior`` is
``-s / 2 sum_k (log |S_k| + tr(S_k^-1 T_k))``, the shrinkage the closed-form
M-step applies (``lambda`` = ``cov_prior_strength``; ``lambda_b`` =
``lambda`` with one state, :data:`~.changepoint._BETWEEN_PSEUDO` with
several, ``T_k`` the pooled target of the labelled start). With one state and
the log-normal duration this log joint is the closed-form EM's objective up
to a constant (tested), so both engines reach the same MAP. With several
states the closed form damps the duration spread by a pseudo-segment at the
pooled spread; the program keeps flat duration priors.

Duration pieces are those of :mod:`.pyro_model` (``"lognormal"``,
``"gamma"``, ``"negbinomial"`` or a callable ``f(K)`` returning a torch
distribution over lengths in bins): a modified duration law is fitted by the
same code. :func:`fit_map` ascends the log joint read from
``poutine.trace(poutine.condition(model, values))`` by L-BFGS (strong Wolfe
line search) over every latent site and every ``pyro.param`` of the
program, in coordinates re-centred every ``chunk`` iterations at the current
values and scaled by the expected counts (the segments and bins of each
state, from the posterior marginals: the gradient of ``log Z``), so that
the Fisher information of every coordinate is about one per bin.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pyro
import pyro.distributions as dist
import torch
from pyro import poutine
from pyro.distributions import constraints
from torch.distributions import transform_to

from .lattice import Lattice
from .pyro_fit import MAX_SCALE, map_rounds, soft_cap
from .pyro_model import (
    LDLTransform,
    covariance_ldl,
    duration_log_prob,
    duration_piece,
    flat_prior,
)
from .torch_lattice import LOG_2PI, ModelDomainError

__all__ = ["CovariancePrior", "ChangepointProgram", "Recording", "fit_map", "log_joint"]


class CovariancePrior(dist.TorchDistribution):
    """``log p(S_1..K) = -s / 2 sum_k (log |S_k| + tr(S_k^-1 T_k))`` (improper; full targets).

    ``target`` (K, F, F): the matrices ``T_k``. The MAP with data is the
    closed-form shrinkage ``(scatter + s T_k) / (n + s)``. No sampler.
    """

    arg_constraints: dict = {}
    support = constraints.independent(covariance_ldl, 1)

    def __init__(self, strength: float, target: torch.Tensor, validate_args=None):
        self.strength = float(strength)
        self.target = target
        super().__init__(torch.Size(), target.shape, validate_args=validate_args)

    def log_prob(self, value: torch.Tensor) -> torch.Tensor:
        chol, info = torch.linalg.cholesky_ex(0.5 * (value + value.mT))
        if bool((info != 0).any()):
            raise ModelDomainError(
                "a covariance of the change-point model is not positive definite"
            )
        logdet = 2.0 * torch.log(torch.diagonal(chol, dim1=-2, dim2=-1)).sum(-1)
        tr = torch.diagonal(torch.cholesky_solve(self.target, chol), dim1=-2, dim2=-1).sum(-1)
        return -0.5 * self.strength * (logdet + tr).sum(-1)

    def sample(self, sample_shape=()):
        raise NotImplementedError("CovariancePrior is improper: it has no sampler")


class _ExactLogZ(torch.autograd.Function):
    """``log Z`` of a one-trajectory lattice by the numpy forward-backward, with its exact
    gradients: the posterior marginals of the segments, the first state and the transitions
    (``d log Z / d scores = gamma``, ``/ d log_pi = first``, ``/ d log_a = xi``). It is
    the recursion of :class:`~.torch_lattice.TorchLattice` without a graph node per lattice
    node (several times faster on long recordings; tested against it)."""

    @staticmethod
    def forward(ctx, scores, log_pi, log_a, lattice):
        sc = scores.detach().cpu().numpy()
        if np.isnan(sc).any():
            raise ModelDomainError(
                "segment scores are NaN: the model's densities are not defined at its parameters"
            )
        log_z, gamma, first, xi = lattice.forward_backward(
            sc, log_pi.detach().cpu().numpy(), log_a.detach().cpu().numpy()
        )
        tt = {"dtype": scores.dtype, "device": scores.device}
        ctx.save_for_backward(
            torch.as_tensor(gamma, **tt), torch.as_tensor(first, **tt), torch.as_tensor(xi, **tt)
        )
        return torch.as_tensor(float(log_z.sum()), **tt)

    @staticmethod
    def backward(ctx, grad):
        gamma, first, xi = ctx.saved_tensors
        return grad * gamma, grad * first, grad * xi, None


def exact_log_z(lattice: Lattice, scores, log_pi, log_a) -> torch.Tensor:
    """``sum_n log Z_n`` of ``lattice`` (differentiable; see :class:`_ExactLogZ`)."""
    return _ExactLogZ.apply(scores, log_pi, log_a, lattice)


class Recording:
    """One recording's standardised bins and its lattice, on a device.

    ``z`` (n, F) bins; ``lattice`` the regular grid lattice of its bin edges
    (one trajectory, as :func:`~.stationary.grid_lattice` builds it).
    """

    def __init__(self, z: np.ndarray, lattice: Lattice, device, dtype=torch.float64):
        tt = {"dtype": dtype, "device": device}
        self.n = int(len(z))
        self.z = torch.as_tensor(np.asarray(z), **tt)
        self.lattice = lattice
        self.start = torch.as_tensor(lattice.seg_start, device=device)
        self.end = torch.as_tensor(lattice.seg_end, device=device)
        self.length_index = self.end - self.start - 1
        self.lengths = (self.end - self.start).to(dtype)
        self.min_span = int(lattice.min_duration)
        self.max_span = int(min(lattice.max_duration, self.n))


class ChangepointProgram:
    """The Pyro program of the change-point HSMM (module docstring).

    Parameters
    ----------
    k, f : int
        States and bin features.
    weight : float
        The bins' tempering weight ``w``.
    strength, between_strength : float
        ``lambda`` of the within and of the between covariance priors.
    target : ndarray, shape (K, F, F)
        Targets of the between covariances.
    duration : str or callable
        A duration piece of :mod:`.pyro_model` (lengths in bins).
    dur_floor : float
        The log-normal's lowest spread (and the gamma's cap on its concentration).
    device : torch.device
    """

    def __init__(
        self, k, f, weight, strength, between_strength, target, duration, dur_floor, device
    ):
        self.k, self.f = int(k), int(f)
        self.weight = float(weight)
        self.strength, self.between_strength = float(strength), float(between_strength)
        self.tt = {"dtype": torch.float64, "device": torch.device(device)}
        self.target = torch.as_tensor(np.asarray(target, dtype=np.float64), **self.tt)
        self.eye = torch.eye(self.f, **self.tt).expand(self.k, self.f, self.f).contiguous()
        self.duration = duration_piece(duration, dur_floor)

    # ------------------------------------------------------------ pieces
    def _chain(self):
        """``(log_pi, log_a)`` from the chain's sites (none with one state)."""
        k, tt = self.k, self.tt
        if k == 1:
            return torch.zeros(1, **tt), torch.zeros(1, 1, **tt)
        pi = pyro.sample("pi", dist.Dirichlet(torch.full((k,), 2.0, **tt)))
        off = ~torch.eye(k, dtype=torch.bool, device=tt["device"])
        if k == 2:
            a_off = torch.ones(k, 1, **tt)
        else:
            a_off = pyro.sample("A", dist.Dirichlet(torch.full((k, k - 1), 2.0, **tt)).to_event(1))
        log_a = torch.full((k, k), -math.inf, **tt).masked_scatter(off, torch.log(a_off))
        return torch.log(pi), log_a

    def _parameters(self):
        log_pi, log_a = self._chain()
        mean = pyro.sample("mean", flat_prior((self.k, self.f), constraints.real, self.tt))
        between = pyro.sample("between", CovariancePrior(self.between_strength, self.target))
        within = pyro.sample("within", CovariancePrior(self.strength, self.eye))
        dur = self.duration(self.k, self.tt)
        return log_pi, log_a, mean, between, within, dur

    def state_scores(self, rec: Recording, mean, between, within) -> torch.Tensor:
        """Emission log-marginal (n_segments, K) of every lattice segment (``mu`` summed out)."""
        w, f, tt = self.weight, self.f, self.tt
        chol, info = torch.linalg.cholesky_ex(0.5 * (within + within.mT))
        if bool((info != 0).any()):
            raise ModelDomainError("a within-segment covariance is not positive definite")
        spans = torch.arange(1, rec.max_span + 1, **tt)
        out = []
        for k in range(self.k):
            lk = chol[k]
            u = (
                math.sqrt(w)
                * torch.linalg.solve_triangular(lk, (rec.z - mean[k]).mT, upper=False).mT
            )
            logdet = 2.0 * torch.log(torch.diagonal(lk)).sum()
            q = -0.5 * (u * u).sum(1) - 0.5 * w * (f * LOG_2PI + logdet)
            zero = torch.zeros(1, f, **tt)
            cu = torch.cat([zero, torch.cumsum(u, 0)])
            cq = torch.cat([zero[:, 0], torch.cumsum(q, 0)])
            half = torch.linalg.solve_triangular(lk, between[k], upper=False)
            c = w * torch.linalg.solve_triangular(lk, half.mT, upper=False)
            c = 0.5 * (c + c.mT)
            m = torch.eye(f, **tt) + spans[:, None, None] * c  # (S, F, F)
            cm, info = torch.linalg.cholesky_ex(m)
            if bool((info != 0).any()):
                raise ModelDomainError("a between-segment covariance is not positive semi-definite")
            logdet_m = 2.0 * torch.log(torch.diagonal(cm, dim1=-2, dim2=-1)).sum(-1)
            cols = []
            for span in range(1, rec.max_span + 1):
                if span < rec.min_span:
                    cols.append(torch.zeros(rec.n + 1, **tt))
                    continue
                s = (cu[span:] - cu[:-span]).mT  # (F, n + 1 - span): segments ending at span..n
                y1 = torch.linalg.solve_triangular(cm[span - 1], s, upper=False)
                y2 = torch.linalg.solve_triangular(cm[span - 1], c @ s, upper=False)
                # S^T C (I + L C)^-1 S / 2 - log|I + L C| / 2
                col = 0.5 * (y1 * y2).sum(0) - 0.5 * logdet_m[span - 1]
                cols.append(torch.cat([torch.zeros(span, **tt), col]))
            dense = torch.stack(cols)  # (S, n + 1): span, end
            out.append(dense[rec.length_index, rec.end] + cq[rec.end] - cq[rec.start])
        return torch.stack(out, dim=1)

    def scores(self, rec: Recording, mean, between, within, dur) -> torch.Tensor:
        """Segment log-scores (n_segments, K): emission plus duration."""
        emit = self.state_scores(rec, mean, between, within)
        return emit + duration_log_prob(dur, rec.lengths, self.k, what="duration")

    # ------------------------------------------------------------ model
    def model(self, data: list[Recording]):
        """The program: priors, then ``pyro.factor`` of ``sum_n log Z_n``."""
        log_pi, log_a, mean, between, within, dur = self._parameters()
        total = torch.zeros((), **self.tt)
        for rec in data:
            sc = self.scores(rec, mean, between, within, dur)
            total = total + exact_log_z(rec.lattice, sc, log_pi, log_a)
        if not bool(torch.isfinite(total.detach())) or float(total.detach()) < -1e29:
            raise ModelDomainError("the change-point model's log-likelihood is not finite")
        pyro.factor("log_likelihood", total)
        return log_pi, log_a

    def evaluate(self, data, values: dict, params: dict | None = None):
        """``(log_pi, log_a, [scores per recording])`` at the given site values."""
        fn = poutine.condition(
            poutine.substitute(self._parameters, data=dict(params or {})), data=values
        )
        with torch.no_grad(), poutine.block():
            log_pi, log_a, mean, between, within, dur = fn()
            return log_pi, log_a, [self.scores(r, mean, between, within, dur) for r in data]

    def init_values(self, params) -> dict:
        """Site values of a closed-form parameter set (:class:`~.changepoint._Params`)."""
        out = {
            "mean": params.mean,
            "between": params.between,
            "within": params.within,
        }
        if self.k > 1:
            out["pi"] = np.exp(params.log_pi)
        if self.k > 2:
            off = ~np.eye(self.k, dtype=bool)
            out["A"] = np.exp(params.log_a[off]).reshape(self.k, self.k - 1)
        p0 = SimpleNamespace(dur_mean=params.dur_mu, dur_std=params.dur_sigma)
        out.update(self.duration.init(p0))
        return out


def log_joint(program: ChangepointProgram, data, values: dict) -> torch.Tensor:
    """``log p(Z, theta)``: the trace of the program conditioned on ``values``."""
    tr = poutine.trace(poutine.condition(program.model, data=values)).get_trace(data)
    return tr.log_prob_sum()


def _marginals(program, data, values, params):
    """Expected segments, bins, first states and transitions of each state (torch)."""
    log_pi, log_a, scores = program.evaluate(data, values, params)
    k = program.k
    tt = program.tt
    n_seg, n_bins = torch.zeros(k, **tt), torch.zeros(k, **tt)
    first, trans = torch.zeros(k, **tt), torch.zeros(k, k, **tt)
    log_like = 0.0
    lp, la = log_pi.cpu().numpy(), log_a.cpu().numpy()
    for rec, sc in zip(data, scores, strict=True):
        lz, gamma, f1, xi = rec.lattice.forward_backward(sc.cpu().numpy(), lp, la)
        gamma = torch.as_tensor(gamma, **tt)
        log_like += float(lz.sum())
        n_seg += gamma.sum(0)
        n_bins += rec.lengths @ gamma
        first += torch.as_tensor(f1, **tt)
        trans += torch.as_tensor(xi, **tt)
    return SimpleNamespace(
        n_seg=n_seg, n_bins=n_bins, first=first, trans=trans, log_likelihood=log_like
    )


class _Coordinates:
    """The optimiser's coordinates around ``anchor`` (module docstring)."""

    def __init__(self, program, anchor: dict, supports: dict, marg, n_obs: int):
        self.anchor, self.supports = anchor, supports
        w = program.weight
        floor = max(1.0, 0.1 * float(marg.n_seg.sum()) / program.k)
        n_seg = marg.n_seg.clamp_min(floor)
        n_bins = marg.n_bins.clamp_min(floor)
        self.s_seg = torch.sqrt(n_obs / n_seg)  # (K,)
        self.s_bin = torch.sqrt(n_obs / (w * n_bins))
        avg_len = n_bins / n_seg
        # a state's mean is known to about (between + within / (w L)) / N
        self.c_mean = torch.linalg.cholesky(
            anchor["between"] + anchor["within"] / (w * avg_len)[:, None, None]
        )
        self.c_between = torch.linalg.cholesky(anchor["between"])
        self.c_within = torch.linalg.cholesky(anchor["within"])
        self.z = {n: torch.zeros_like(v, requires_grad=True) for n, v in anchor.items()}
        self.base, self.scale = {}, {}
        dur = program.duration
        total = math.sqrt(n_obs / max(float(marg.n_seg.sum()), 1.0))
        for name, v in anchor.items():
            if name in ("mean", "between", "within"):
                continue
            self.base[name] = transform_to(supports[name]).inv(v).detach()
            if name == "pi":
                sc = torch.full_like(v, math.sqrt(n_obs / max(float(marg.first.sum()), 1.0)))
            elif name == "A":
                rows = marg.trans.sum(1)[:, None].clamp_min(1.0)
                sc = torch.sqrt(n_obs / rows).expand_as(v)
            elif name == "dur_mean" and dur.name == "lognormal":
                sc = anchor["dur_std"] * self.s_seg
            elif name == "dur_std" and dur.name == "lognormal":
                ratio = (v / (v - dur.floor)).clamp(max=MAX_SCALE)
                sc = self.s_seg * ratio / math.sqrt(2.0)
            elif v.shape == self.s_seg.shape:
                sc = self.s_seg.clone()
            else:
                sc = torch.full_like(v, total)
            self.scale[name] = sc

    @property
    def leaves(self) -> list:
        return list(self.z.values())

    def values(self) -> dict:
        z, a = self.z, self.anchor
        out = {
            "mean": a["mean"]
            + (self.c_mean @ (z["mean"] * self.s_seg[:, None])[..., None])[..., 0],
            "between": self.c_between
            @ LDLTransform()(soft_cap(z["between"] * self.s_seg[:, None, None]))
            @ self.c_between.mT,
            "within": self.c_within
            @ LDLTransform()(soft_cap(z["within"] * self.s_bin[:, None, None]))
            @ self.c_within.mT,
        }
        for name, base in self.base.items():
            out[name] = transform_to(self.supports[name])(base + self.scale[name] * z[name])
        return out


def fit_map(
    program: ChangepointProgram,
    data: list[Recording],
    init: dict,
    n_iter: int,
    tol: float,
    chunk: int = 25,
) -> SimpleNamespace:
    """MAP of ``program`` by L-BFGS on its log joint (module docstring).

    ``init``: constrained values of the sample sites (a site it does not name
    starts at its prior's median). ``n_iter`` caps the L-BFGS iterations; the
    fit has converged when ``chunk`` iterations raised the log joint by less
    than ``tol`` nats per bin. Returns ``samples`` and ``user_params`` (numpy),
    ``history`` (the log joint at the start and after every round,
    non-decreasing), ``log_likelihood``, ``converged`` and ``n_iter``.
    """
    tt = program.tt
    n_obs = sum(r.n for r in data)
    scale = 1.0 / float(n_obs)
    init_t = {k: torch.as_tensor(np.asarray(v), **tt) for k, v in init.items()}

    def make_coords(cur, supports, params):
        marg = _marginals(program, data, cur, params)
        return _Coordinates(program, cur, supports, marg, n_obs)

    def loss_of(values):
        return -log_joint(program, data, values) * scale

    cur, params, history, converged, done = map_rounds(
        program.model, (data,), init_t, n_iter, tol, n_obs, chunk, make_coords, loss_of
    )
    marg = _marginals(program, data, cur, params)
    return SimpleNamespace(
        samples={k: v.cpu().numpy() for k, v in cur.items()},
        user_params={k: v.cpu().numpy() for k, v in params.items()},
        history=history,
        log_likelihood=marg.log_likelihood,
        converged=converged,
        n_iter=done,
    )


class FittedProgram:
    """A fitted program's values, scoring recordings for the numpy lattice (prediction).

    ``k``, ``log_pi`` and ``log_a`` as :class:`~.changepoint._Params` has them;
    :meth:`scores` the segment log-scores of one recording's bins.
    """

    def __init__(self, program: ChangepointProgram, samples: dict, user_params: dict):
        self.program = program
        tt = program.tt
        self.values = {k: torch.as_tensor(np.asarray(v), **tt) for k, v in samples.items()}
        self.params = {k: torch.as_tensor(np.asarray(v), **tt) for k, v in user_params.items()}
        log_pi, log_a, _ = program.evaluate([], self.values, self.params)
        self.k = program.k
        self.log_pi = log_pi.cpu().numpy()
        self.log_a = log_a.cpu().numpy()

    def scores(self, z: np.ndarray, lattice: Lattice) -> np.ndarray:
        rec = Recording(z, lattice, self.program.tt["device"])
        _, _, (sc,) = self.program.evaluate([rec], self.values, self.params)
        return sc.cpu().numpy()


# ------------------------------------------------- the segmenter's route
def fit_segmenter(seg, params, Z):
    """``engine="pyro"``: the MAP of the program from the closed-form ``params``.

    Returns ``(state, history)``: ``state`` the dict that
    :meth:`~.changepoint.ChangepointHSMMSegmenter._store` keeps (the fitted
    sites and any ``pyro.param`` of a user's duration), ``history`` the log
    joint after every round of ``chunk`` L-BFGS iterations (at most
    ``10 * n_iter`` iterations in all).
    """
    program = seg._pyro_program(params.k, params.mean.shape[1], params.target)
    dev = program.tt["device"]
    data = [Recording(z, seg._lattice(len(z)), dev) for z in Z]
    fit = fit_map(program, data, program.init_values(params), 10 * int(seg.n_iter), seg.tol)
    seg.converged_ = bool(fit.converged)
    seg.lbfgs_iterations_ = int(fit.n_iter)
    state = {"samples": fit.samples, "params": fit.user_params, "target": params.target}
    return state, [float(h) for h in fit.history]


def store_state(seg, state: dict) -> None:
    """Keep the fitted sites as arrays of their own (saved without pickle)."""
    seg.cp_engine_ = "pyro"
    seg.cp_sites_ = sorted(state["samples"])
    seg.cp_user_params_ = sorted(state["params"])
    seg.cp_target_ = np.asarray(state["target"], dtype=np.float64)
    for name, v in state["samples"].items():
        setattr(seg, f"cpsite_{name}_", np.asarray(v, dtype=np.float64))
    for name, v in state["params"].items():
        setattr(seg, f"cpparam_{name}_", np.asarray(v, dtype=np.float64))


def fitted_program(seg) -> FittedProgram:
    """The program of a fitted (or loaded) segmenter, at its fitted values."""
    samples = {n: getattr(seg, f"cpsite_{n}_") for n in seg.cp_sites_}
    params = {n: getattr(seg, f"cpparam_{n}_") for n in seg.cp_user_params_}
    k, f = samples["mean"].shape
    return FittedProgram(seg._pyro_program(k, f, seg.cp_target_), samples, params)
