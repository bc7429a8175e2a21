"""The MAP fit through Pyro (``engine="pyro"``): any :class:`~.pyro_model.HSMMModel`, one code path.

The model (:class:`~.pyro_model.HSMMModel`, a Pyro program whose
segmentation is summed out exactly by the torch forward recursion of
:mod:`.torch_lattice`) is fitted by MAP: L-BFGS (strong Wolfe line search)
ascends its log joint, read from ``poutine.trace(poutine.condition(model,
values))`` (``log_prob_sum``: every prior plus the ``pyro.factor`` of
``log Z``), over every latent sample site of the trace and every
``pyro.param`` the model declares. Sites are discovered from the trace and
moved to unconstrained space through ``torch.distributions.transform_to`` of
their supports; nothing here knows the duration law or the emission, so a
modified model is fitted as it is written. Sites the initial values do not
name start at their prior's median (``init_to_median``), or at a feasible
point of a flat prior.

The optimiser's coordinates (a preconditioner, not part of the model: the
MAP is that of the model's own parameters) are re-centred every ``chunk``
iterations at the current values, where the expected counts (from the
marginals) give the scales: with ``N_k`` the expected segments of primitive
``k``, ``C_k`` the Cholesky factor of ``Sigma_k`` and ``w_k = sqrt(n_obs / N_k)``,
``mu_k = mu_k' + C_k w_k nu_k`` and ``Sigma_k = C_k LDL(w_k Z_k) C_k^T`` (whitened:
the Fisher information of ``nu_k`` and ``Z_k`` is about the identity, whatever
the scale and correlations of ``Sigma_k``); the first and transition
probabilities, the noise and the log-normal durations get their count-based
scales; any other site ``sqrt(n_obs / sum_k N_k)`` (per primitive for the
built-in duration laws). Without this, L-BFGS needs thousands of iterations
where EM needs a hundred (the weight covariances shrink by orders of
magnitude from the k-means start). Line-search trials where the model's
densities are not finite are rejected.

The loss is the negative log joint per sample (``n_obs``); the fit has
converged when ``chunk`` iterations raised the log joint by less than
``tol`` nats per sample (EM's test applies to one iteration). After the fit,
the posterior marginals (segment posteriors ``gamma``, first and transition
counts) come from the gradient of ``log Z``
(:meth:`~.torch_lattice.TorchLattice.marginals`). The result carries the
closed-form parameter set (:class:`~.em.HSMMParams`) as well; for a duration
law other than the log-normal its ``dur_mean`` and ``dur_std`` are the mean
and standard deviation of ``log L`` under the fitted law (computed on the
lengths ``1 .. 4 x`` the longest lattice segment), which
:meth:`~.segmenter.EMHSMMSegmenter.to_library` uses.

The fit runs inside its own Pyro parameter store (``ParamStoreDict.scope``):
the caller's store is left as it was.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from functools import partial
from types import SimpleNamespace

import numpy as np
import pyro
import torch
from pyro import poutine
from pyro.infer.autoguide.initialization import InitMessenger, init_to_median, init_to_value
from torch.distributions import transform_to

from . import em, search
from .pyro_model import (
    Component,
    HSMMModel,
    LDLTransform,
    duration_log_prob,
    duration_piece,
    emission_piece,
)
from .torch_lattice import ModelDomainError, TorchLattice, TorchSegments

__all__ = ["resolve_device", "MAPFit", "fit_map", "fit_segmenter_model", "bic", "fitted_scores"]

#: the sample sites of every model (the rest belong to the duration and emission pieces)
CORE = ("pi", "A", "mu", "sigma", "noise")
ENGINES = ("closed_form", "pyro")
#: cap on a scale that grows as a parameter nears the bound of its support
MAX_SCALE = 1e3


def resolve_device(device) -> torch.device:
    """``"auto"``: the GPU where ``torch.cuda.is_available()``, else the CPU."""
    if device is None or device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError):
        raise ValueError(f"device must be 'auto', 'cpu' or 'cuda[:N]'; got {device!r}") from None
    if dev.type not in ("cpu", "cuda"):
        raise ValueError(f"device must be 'auto', 'cpu' or 'cuda[:N]'; got {device!r}")
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(
            f"device={device!r} but torch.cuda.is_available() is False; use 'auto' or 'cpu'"
        )
    return dev


@dataclass
class MAPFit:
    """Outcome of :func:`fit_map`.

    Attributes
    ----------
    samples : dict of str to ndarray
        MAP values of the sample sites (constrained).
    user_params : dict of str to ndarray
        Values of the model's ``pyro.param`` sites (a user piece's).
    history : list of float
        Log joint at the start and after every ``chunk`` L-BFGS iterations
        (non-decreasing).
    log_likelihood : float
        ``sum_n log Z_n`` at the MAP.
    converged : bool
    n_iter : int
        L-BFGS iterations run.
    gamma : ndarray, shape (n_segments, K)
    first : ndarray, shape (K,)
    xi : ndarray, shape (K, K)
    params : HSMMParams or None
        The closed-form parameter set (see the module docstring).
    """

    samples: dict
    user_params: dict
    history: list = field(default_factory=list)
    log_likelihood: float = -np.inf
    converged: bool = False
    n_iter: int = 0
    gamma: np.ndarray | None = None
    first: np.ndarray | None = None
    xi: np.ndarray | None = None
    params: em.HSMMParams | None = None

    @property
    def objective(self) -> float:
        return self.history[-1] if self.history else -np.inf

    @property
    def acc(self):
        """The expected segment counts as ``acc.count`` (as :class:`~.em.EMResult`'s)."""
        return SimpleNamespace(count=self.gamma.sum(axis=0))

    @property
    def sites(self) -> dict:
        """The values beyond :data:`CORE`: duration and emission sites and user params."""
        return {
            "samples": {k: v for k, v in self.samples.items() if k not in CORE},
            "params": dict(self.user_params),
        }


def log_joint(model: HSMMModel, segments, lattice, values: dict) -> torch.Tensor:
    """``log p(X, theta)``: the trace of the model conditioned on ``values``."""
    tr = poutine.trace(poutine.condition(model.model, data=values)).get_trace(segments, lattice)
    return tr.log_prob_sum()


class _Coordinates:
    """The optimiser's coordinates around ``anchor`` (see the module docstring)."""

    def __init__(self, model: HSMMModel, anchor: dict, supports: dict, marg, n_obs: int):
        _, first, xi, count = marg
        self.model, self.anchor, self.supports = model, anchor, supports
        n_seg = max(float(count.sum()), 1.0)
        # a nearly unused primitive is flat, but huge steps would leave float64's range
        floor = max(1.0, 0.1 * n_seg / count.shape[0])
        self.w = torch.sqrt(n_obs / count.clamp_min(floor))  # (K,)
        self.chol = torch.linalg.cholesky(anchor["sigma"])
        self.z = {k: torch.zeros_like(v, requires_grad=True) for k, v in anchor.items()}
        self.base, self.scale = {}, {}
        pri = model.priors
        for name, v in anchor.items():
            if name in ("mu", "sigma"):
                continue
            self.base[name] = transform_to(supports[name]).inv(v).detach()
            if name == "pi":
                n = float(first.sum()) if pri.transitions else n_seg
                sc = torch.full_like(v, math.sqrt(n_obs / max(n, 1.0)))
            elif name == "A":
                sc = torch.sqrt(n_obs / xi.sum(dim=1, keepdim=True).clamp_min(1.0)).expand_as(v)
            elif name == "noise":
                floor = torch.as_tensor(pri.noise_floor, dtype=v.dtype, device=v.device)
                sc = math.sqrt(2.0) * (v / (v - floor)).clamp(max=MAX_SCALE)
            elif name == "dur_mean" and model.duration.name == "lognormal":
                sc = anchor["dur_std"] * self.w
            elif name == "dur_std" and model.duration.name == "lognormal":
                sc = self.w * (v / (v - model.duration.floor)).clamp(max=MAX_SCALE) / math.sqrt(2)
            elif name in model.duration.sites and v.shape == self.w.shape:
                sc = self.w.clone()
            else:
                sc = torch.full_like(v, math.sqrt(n_obs / n_seg))
            self.scale[name] = sc

    @property
    def leaves(self) -> list:
        return list(self.z.values())

    def values(self) -> dict:
        z, w = self.z, self.w
        out = {
            "mu": self.anchor["mu"] + (self.chol @ (z["mu"] * w[:, None])[..., None])[..., 0],
            "sigma": self.chol
            @ LDLTransform()(soft_cap(z["sigma"] * w[:, None, None]))
            @ self.chol.mT,
        }
        for name, base in self.base.items():
            out[name] = transform_to(self.supports[name])(base + self.scale[name] * z[name])
        return out


def _check_conditioning(sigma, limit: float = 1e-6) -> None:
    """Refuse covariances whose Cholesky diagonal spans more than ``1 / limit`` (condition
    number above about ``1e12``): float64 could not tell them from singular ones."""
    chol, info = torch.linalg.cholesky_ex(sigma)
    diag = torch.diagonal(chol, dim1=-2, dim2=-1)
    if bool((info != 0).any()) or bool((diag.min(-1).values < limit * diag.max(-1).values).any()):
        raise ModelDomainError("a weight covariance is numerically singular")


def soft_cap(x, cap: float = 10.0):
    """``x`` near 0, at most ``cap`` in size: a round moves ``Sigma`` by at most ``e^cap``."""
    return cap * torch.tanh(x / cap)


def _marginals(model, segments, lattice, values, params):
    log_pi, log_a, scores = model.evaluate(segments, values, params)
    log_z, gamma, first, xi = lattice.marginals(scores, log_pi, log_a)
    return log_z, gamma, first, xi, gamma.sum(dim=0), log_pi, log_a


def lbfgs_round(leaves, values_of, loss_of, start_loss: float, steps: int):
    """One round of at most ``steps`` L-BFGS iterations (strong Wolfe) over ``leaves``.

    ``values_of()`` maps the leaves to the model's values, ``loss_of(values)``
    to the loss (a tensor); a trial where either raises
    :class:`~.torch_lattice.ModelDomainError` (outside the model's domain) is
    rejected. The leaves end at the best point seen (a line search may end
    elsewhere). Returns ``(best loss, the values there or None when no
    trial beat start_loss, iterations run)``.
    """
    best = [float(start_loss), [p.detach().clone() for p in leaves], None]
    opt = torch.optim.LBFGS(
        leaves,
        lr=1.0,
        max_iter=steps,
        max_eval=4 * steps,
        tolerance_grad=1e-12,
        tolerance_change=0.0,  # a round runs to its end: the rounds test convergence
        history_size=50,
        line_search_fn="strong_wolfe",
    )
    ref = leaves[0]

    def closure():
        opt.zero_grad()
        try:
            values = values_of()
            loss = loss_of(values)
        except ModelDomainError:  # a line-search trial outside the model's domain
            for p in leaves:
                p.grad = torch.zeros_like(p)
            return torch.tensor(abs(best[0]) * 10.0 + 1e6, dtype=ref.dtype, device=ref.device)
        loss.backward()
        if float(loss.detach()) < best[0]:
            best[0] = float(loss.detach())
            best[1] = [p.detach().clone() for p in leaves]
            best[2] = {k: v.detach() for k, v in values.items()}
        return loss

    opt.step(closure)
    with torch.no_grad():
        for p, v in zip(leaves, best[1], strict=True):
            p.copy_(v)
    return best[0], best[2], max(int(opt.state[ref].get("n_iter", 0)), 1)


def map_rounds(program, args, init_t, n_iter, tol, n_obs, chunk, make_coords, loss_of):
    """Rounds of :func:`lbfgs_round` on the MAP of a Pyro ``program(*args)``.

    The program is traced once with ``init_t`` (constrained values of its
    sample sites; the others start at their prior's median) inside its own
    parameter store. Before each round of at most ``chunk`` iterations,
    ``make_coords(current values, supports, current params)`` gives the
    optimiser's coordinates (``leaves`` and ``values()``); the model's
    ``pyro.param`` sites are optimised beside them. ``loss_of(values)`` is the
    loss per sample. Converged when a round raised the log joint by less than
    ``tol`` per sample; at most ``n_iter`` iterations. Returns ``(values,
    params, history, converged, iterations)``; ``history`` holds the log joint
    at the start and after each round.
    """
    scale = 1.0 / float(n_obs)
    with pyro.get_param_store().scope():
        seeded = InitMessenger(init_to_value(values=init_t, fallback=init_to_median))(program)
        tr = poutine.trace(seeded).get_trace(*args)
        latent = [n for n, s in tr.nodes.items() if s["type"] == "sample" and not s["is_observed"]]
        supports = {n: tr.nodes[n]["fn"].support for n in latent}
        cur = {n: tr.nodes[n]["value"].detach() for n in latent}
        user = {n: s["value"].unconstrained() for n, s in tr.nodes.items() if s["type"] == "param"}
        history = [float(tr.log_prob_sum().detach())]
        done, converged = 0, False
        while done < int(n_iter):
            params = {n: pyro.param(n).detach() for n in user}
            coords = make_coords(cur, supports, params)
            leaves = coords.leaves + list(user.values())
            steps = min(int(chunk), int(n_iter) - done)
            loss, found, n = lbfgs_round(
                leaves, coords.values, loss_of, -history[-1] * scale, steps
            )
            done += n
            cur = found if found is not None else cur
            history.append(-loss / scale)
            if history[-1] - history[-2] < float(tol) * n_obs:
                converged = True
                break
        params = {n: pyro.param(n).detach() for n in user}
    return cur, params, history, converged, done


def fit_map(
    model: HSMMModel,
    segments: TorchSegments,
    lattice: TorchLattice,
    init: dict,
    n_iter: int,
    tol: float,
    n_obs: int,
    chunk: int = 50,
) -> MAPFit:
    """MAP of ``model`` by L-BFGS on its log joint (see the module docstring).

    Parameters
    ----------
    model : HSMMModel
    segments, lattice : TorchSegments, TorchLattice
        The data, on one device.
    init : dict of str to array
        Initial values of sample sites (constrained).
    n_iter : int
        Cap on the L-BFGS iterations.
    tol : float
        Convergence: ``chunk`` iterations raised the log joint by less than
        ``tol`` nats per sample.
    n_obs : int
        Samples in the data (the loss is per sample).
    chunk : int
        Iterations between two re-centrings of the coordinates.

    Raises
    ------
    ValueError
        The log-likelihood is not finite at the initial values (naming the
        trajectories), or a piece of the model is invalid (naming it).
    """
    tt = {"dtype": segments.dtype, "device": segments.device}
    init_t = {k: torch.as_tensor(np.asarray(v), **tt) for k, v in init.items()}
    scale = 1.0 / float(n_obs)

    def make_coords(cur, supports, params):
        marg = _marginals(model, segments, lattice, cur, params)[1:5]
        return _Coordinates(model, cur, supports, marg, n_obs)

    def loss_of(values):
        _check_conditioning(values["sigma"])
        return -log_joint(model, segments, lattice, values) * scale

    cur, params, history, converged, done = map_rounds(
        model.model, (segments, lattice), init_t, n_iter, tol, n_obs, chunk, make_coords, loss_of
    )
    log_z, gamma, first, xi, _, log_pi, log_a = _marginals(model, segments, lattice, cur, params)
    out = MAPFit(
        samples={k: v.cpu().numpy() for k, v in cur.items()},
        user_params={k: v.cpu().numpy() for k, v in params.items()},
        history=history,
        log_likelihood=float(log_z.sum()),
        converged=converged,
        n_iter=done,
        gamma=gamma.cpu().numpy(),
        first=first.cpu().numpy(),
        xi=xi.cpu().numpy(),
    )
    out.params = _closed_form_params(model, out, log_pi, log_a, segments)
    return out


def _closed_form_params(model: HSMMModel, fit: MAPFit, log_pi, log_a, segments) -> em.HSMMParams:
    s = fit.samples
    if model.duration.name == "lognormal":
        dm, ds = s["dur_mean"], s["dur_std"]
    else:  # mean and standard deviation of log L under the fitted law, on a grid
        tt = {"dtype": segments.dtype, "device": segments.device}
        grid = torch.arange(1, 4 * int(segments.length.max()) + 1, **tt)
        law = poutine.condition(
            poutine.substitute(model.duration, data=_tensors(fit.user_params, tt)),
            data=_tensors(s, tt),
        )(model.k, tt)
        with torch.no_grad():
            lp = duration_log_prob(law, grid, model.k).cpu().numpy()  # (n, K)
        w = np.exp(lp - lp.max(axis=0))
        w /= w.sum(axis=0)
        logl = np.log(grid.cpu().numpy())[:, None]
        dm = (w * logl).sum(axis=0)
        ds = np.sqrt(np.maximum((w * (logl - dm) ** 2).sum(axis=0), 0.0))
        ds = np.maximum(ds, model.priors.dur_std_floor)
    return em.HSMMParams(
        mu=s["mu"],
        sigma=s["sigma"],
        noise=s["noise"],
        log_pi=log_pi.cpu().numpy(),
        log_a=log_a.cpu().numpy(),
        dur_mean=np.asarray(dm, dtype=np.float64),
        dur_std=np.asarray(ds, dtype=np.float64),
    )


def _tensors(d: dict, tt) -> dict:
    return {k: torch.as_tensor(np.asarray(v), **tt) for k, v in d.items()}


def bic(
    fit: MAPFit, d: int, b: int, transitions: bool, covariance: str = "diagonal", lam: float = 0.0
) -> float:
    """The BIC of :func:`.search.bic`, the duration and emission counted by their values' sizes."""
    k = fit.params.n_primitives
    extra = sum(np.size(v) for v in fit.sites["samples"].values())
    extra += sum(np.size(v) for v in fit.sites["params"].values())
    n_seg = max(float(fit.gamma.sum()), 2.0)
    base = search.bic(fit, d, b, transitions, covariance, lam)
    return base - 0.5 * (extra - 2 * k) * np.log(n_seg)


# ------------------------------------------------------------ the segmenter
def model_of(seg, n_primitives: int, n_dofs: int, n_basis: int, priors: em.Priors) -> HSMMModel:
    """The :class:`HSMMModel` of an ``EMHSMMSegmenter``'s settings."""
    return HSMMModel(n_primitives, n_dofs, n_basis, priors, seg.duration, seg.emission)


def check_settings(seg) -> None:
    """The settings of the Pyro route: ``engine``, ``duration``, ``emission``, ``device``."""
    if seg.engine not in ENGINES:
        raise ValueError(f"engine must be one of {ENGINES}; got {seg.engine!r}")
    resolve_device(seg.device)
    duration_piece(seg.duration, float(seg.dur_std_floor))
    emission_piece(seg.emission)
    if seg.engine == "closed_form":
        raise ValueError(
            f"duration={seg.duration!r}, emission={seg.emission!r} have no closed-form "
            "M-step; fit them with engine='pyro'"
        )
    if seg.n_primitives is None or seg.init != "kmeans":
        raise ValueError(
            "engine='pyro' fits a fixed number of primitives from the k-means start: set "
            "n_primitives and init='kmeans' (the BIC search over the number of primitives, "
            "init='labels' and init='proposal' run on engine='closed_form' only)"
        )


def fit_segmenter_model(seg, X, lattice, stats, priors, p0: em.HSMMParams, n_obs: int) -> MAPFit:
    """One MAP fit of a segmenter's model from the closed-form start ``p0``.

    ``seg.n_iter`` caps the re-centrings (``chunk = 50`` L-BFGS iterations each).
    """
    dev = resolve_device(seg.device)
    model = model_of(seg, p0.n_primitives, X[0].shape[1], stats.n_basis, priors)
    segments = TorchSegments(stats, dev)
    tl = TorchLattice(lattice, dev)
    chunk = 50
    fit = fit_map(
        model,
        segments,
        tl,
        model.init_values(p0),
        int(seg.n_iter) * chunk,
        float(seg.tol),
        n_obs,
        chunk,
    )
    if not fit.converged:
        warnings.warn(
            f"the Pyro MAP fit stopped after n_iter={seg.n_iter} rounds of {chunk} L-BFGS "
            f"iterations without converging (tol={seg.tol}); raise n_iter",
            stacklevel=2,
        )
    return fit


def run_one(seg, X, ctx, b: int, lattice, stats, priors) -> dict:
    """The restarts of :func:`.fitting.run_one` at one basis size, each a Pyro MAP fit.

    Same k-means starts (seeds ``[seed, restart, n_basis]``) as the closed form.
    """
    check_settings(seg)
    n_obs, d = ctx["n_obs"], X[0].shape[1]
    log, best = [], None
    for r in range(int(seg.n_restarts)):
        rng = np.random.default_rng([int(seg.seed), r, b])
        k = int(seg.n_primitives)
        p0 = search.initial_library(
            X, lattice, stats, priors, k, int(seg.init_trajectories), 16, ctx["scale"], rng, True
        )  # without transitions, the model ignores p0's A
        fit = fit_segmenter_model(seg, X, lattice, stats, priors, p0, n_obs)
        score = bic(fit, d, b, bool(seg.transitions), str(seg.bic_covariance), priors.cov_strength)
        log.append({**search._record("pyro", fit, score, False), "restart": r, "n_basis": b})
        if best is None or score > best[1]:
            best = (fit, score, len(log) - 1)
    fit, score, i = best
    log[i]["accepted"] = True
    count = fit.acc.count
    return {
        "params": fit.params,
        "history": list(fit.history),
        "log_likelihood": float(fit.log_likelihood),
        "converged": bool(fit.converged),
        "count": count.copy(),
        "score": float(score),
        "max_duration": int(lattice.max_duration),
        "n_basis": int(b),
        "log": log,
        "sites": reorder_sites(seg, fit.sites, np.argsort(-count, kind="stable")),
    }


def reorder_sites(seg, sites: dict, order) -> dict:
    """A fit's :attr:`MAPFit.sites` with the primitives in the segmenter's ``order``, JSON-able.

    The built-in duration laws' sites are per primitive and reordered; a
    callable's values are kept as fitted, with ``order`` to pick its columns.
    """
    order = np.asarray(order, dtype=np.int64)
    callable_law = callable(seg.duration) and not isinstance(seg.duration, str)
    out = {"samples": {}, "params": {}, "order": order.tolist() if callable_law else None}
    for name, v in sites["samples"].items():
        v = np.asarray(v)
        if name.startswith("dur_") and not callable_law:
            v = v[order]
        out["samples"][name] = v.tolist()
    out["params"] = {k: np.asarray(v).tolist() for k, v in sites["params"].items()}
    return out


def _fitted(seg):
    """The model, device and site values of a fitted segmenter (closed-form sites included)."""
    dev = resolve_device(seg.device)
    d = int(seg.n_dofs_)
    priors = em.Priors(  # only the supports matter for the scores
        cov_strength=1.0,
        cov_target=np.ones(d),
        pseudocount=1.0,
        noise_floor=np.zeros(d),
        dur_std_floor=float(seg.dur_std_floor),
        n_basis=int(seg.n_basis_),
        transitions=bool(seg.transitions),
    )
    model = model_of(seg, int(seg.n_primitives_), d, int(seg.n_basis_), priors)
    sites = seg.pyro_sites_
    model.duration_order = sites.get("order")
    tt = {"dtype": torch.float64, "device": dev}
    samples = {
        "pi": np.exp(seg.log_pi_),
        "mu": seg.mu_,
        "sigma": seg.sigma_,
        "noise": seg.noise_,
        **sites["samples"],
    }
    if seg.transitions:
        samples["A"] = np.exp(seg.log_a_)
    return model, dev, _tensors(samples, tt), _tensors(sites["params"], tt)


def fitted_scores(seg, stats) -> np.ndarray:
    """Segment scores of a Pyro-fitted segmenter's model, shape (n_segments, K), numpy."""
    model, dev, samples, params = _fitted(seg)
    _, _, scores = model.evaluate(TorchSegments(stats, dev), samples, params)
    return scores.cpu().numpy()


def _component(law, order, k):
    return Component(law, order[k])


def fitted_program(seg):
    """:class:`~.pyro_model.PyroHSMM` of a fitted segmenter, with its duration law and emission."""
    from .pyro_model import PyroHSMM

    seg._check_fitted()
    if getattr(seg, "pyro_sites_", None) is None:
        return PyroHSMM(seg._params(), int(seg.n_basis_), None)
    model, _, samples, params = _fitted(seg)
    tt = {"dtype": torch.float64, "device": torch.device("cpu")}
    samples = {k: v.cpu() for k, v in samples.items()}
    params = {k: v.cpu() for k, v in params.items()}
    law = poutine.condition(poutine.substitute(model.duration, data=params), data=samples)(
        model.k, tt
    )
    if model.duration_order is not None:  # a callable's columns, in the fit's order
        order = list(model.duration_order)
        law = partial(_component, law, order)
    df = samples.get("df")
    return PyroHSMM(seg._params(), int(seg.n_basis_), None, law, None if df is None else float(df))
