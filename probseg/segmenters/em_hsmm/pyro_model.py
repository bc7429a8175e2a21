"""The ProMP hidden semi-Markov model as Pyro programs: the model that is fitted, and its uses.

:class:`HSMMModel` is the model itself, with priors on every parameter; the
MAP fit of :mod:`.pyro_fit` (``engine="pyro"``) ascends its log joint as read
from ``poutine.trace``, whatever sites the model declares, so a model changed
here (another duration law, another emission) is fitted by the same code::

    pi           ~ Dirichlet(1 + c)                       first primitive     (K,)
    A[l]         ~ Dirichlet(1 + c)                       transitions         (K, K)
    mu           ~ flat                                   ProMP mean weights  (K, D B)
    Sigma        ~ ShrinkageInverseWishart(lambda, T)     weight covariances  (K, D B, D B)
    R            ~ flat on R_d > noise_floor_d            observation noise   (D,)
    duration     ~ the duration piece's sites             e.g. (m_k, s_k > floor)
    emission     ~ the emission piece's sites             e.g. Student-t df
    log p(X | .) = sum_n log Z_n                          pyro.factor("log_likelihood")

    log Z_n: the segmentation and labels of trajectory n summed out exactly by
    the semi-Markov forward recursion over its candidate lattice
    (:class:`~.torch_lattice.TorchLattice`), with segment scores
    log p_emission(y_seg | k) + log p_duration(L_seg | k)

With ``pseudocount`` ``c``, ``lambda`` pseudo-segments of the covariance
prior and its block-diagonal target ``T``, these are exactly the priors of
the closed-form EM (:mod:`.em`): its MAP objective is this model's log joint
up to the Dirichlet normalising constants. Durations are in samples.

Duration pieces (``duration=``): ``"lognormal"`` (sites ``dur_mean``,
``dur_std > dur_std_floor``; the default, the closed form's), ``"gamma"``
(``dur_concentration`` in ``(0, 1 / dur_std_floor^2]``, so that the
coefficient of variation stays above the floor, and ``dur_rate > 0``),
``"negbinomial"`` (``dur_total_count > 0``, ``dur_probs`` in (0, 1); a
law over whole numbers of samples), all with flat priors on their supports;
or a callable ``f(K)`` that returns a ``torch.distributions.Distribution``
over lengths with batch shape ``(K,)`` (or ``()``), called inside the model
(its ``pyro.param`` and ``pyro.sample`` statements are fitted with the rest;
it runs with float64 as the default dtype, on the model's device).

Emission pieces (``emission=``): ``"gaussian"``, the ProMP marginal
``N(Psi mu_k, S_k)``, ``S_k = Psi Sigma_k Psi^T + R (x) I``; ``"student_t"``,
the multivariate Student-t with the same location and scale matrix ``S_k``
and ``df ~ Gamma(2, 0.1)`` (one for all primitives; Juarez and Steel 2010).
It is the segment-level scale mixture: every segment draws its own
precision ``lambda ~ Gamma(df / 2, df / 2)`` and its samples from
``N(Psi mu_k, S_k / lambda)``, so one aberrant segment is explained by a
small ``lambda`` instead of inflating the shared noise and the covariances.
The choice (rather than a Student-t per sample) keeps the density exact in
closed form from the same two terms as the Gaussian (the Mahalanobis term
and ``log |S_k|``). Over a whole segment of ``L D`` values, ``df`` also
absorbs how much the segments' residual variance differs (with a basis that
does not fit every segment equally well, ``df`` comes out small), so the
fitted ``R`` and ``Sigma`` are scales, not the Gaussian's covariances.

:class:`PyroHSMM` holds a fitted model's parameters and gives two programs:

``PyroHSMM.generate(n_segments)``, the generative story::

    k_0 ~ Categorical(pi)                      first primitive
    for i = 0 .. n_segments - 1:
        k_i ~ Categorical(A[k_{i-1}])          (i > 0) next primitive
        d_i ~ duration of k_i                  samples (rounded)
        y_i ~ MultivariateNormal(Psi mu_k, Psi Sigma_k Psi^T + R (x) I)
                                               (MultivariateStudentT with df for
                                               the Student-t emission) over the
                                               segment's phase linspace(0, 1, d_i)
    trajectory = concat(y_0, ..., y_{n-1})

Segments are independent given their primitives (the HSMM's assumption):
generated trajectories jump at the boundaries. For continuous tasks, export the
library (:meth:`EMHSMMSegmenter.to_library`) to the StitchMP generator.

``PyroHSMM.model(trajectories, lattice)``, the scoring program: the segment
boundaries and primitives are summed out over the candidate lattice by the
forward recursion written out node by node (``torch.logsumexp``), each
segment's density being the log-probability of a ``pyro.distributions``
``MultivariateNormal`` (or ``MultivariateStudentT``) built with the full
``(L D) x (L D)`` covariance from :class:`probseg.promp.ProMP`'s mean
trajectory and block basis, plus the duration; the marginal of each
trajectory enters the trace through ``pyro.factor``. It is an independent
check of :class:`HSMMModel`'s batched computation (the tests compare them),
meant for small data.

References
----------
Juarez, Steel (2010). Model-based clustering of non-Gaussian panel data based
on skew-t distributions. Journal of Business & Economic Statistics 28(1)
(the Gamma(2, 0.1) prior on the degrees of freedom).
"""

from __future__ import annotations

import math
from contextlib import contextmanager

import numpy as np
import pyro
import pyro.distributions as dist
import torch
from pyro import poutine
from pyro.distributions import constraints
from torch.distributions import Distribution

from probseg.promp import ProMP

from .em import HSMMParams, Priors
from .lattice import Lattice
from .torch_lattice import LOG_2PI, NEG, ModelDomainError, TorchLattice, TorchSegments

__all__ = [
    "PyroHSMM",
    "Component",
    "HSMMModel",
    "ShrinkageInverseWishart",
    "DURATIONS",
    "EMISSIONS",
    "duration_piece",
    "emission_piece",
]


# ------------------------------------------------------------------ priors
class _CovarianceLDL(type(constraints.positive_definite)):
    """Positive-definite matrices whose unconstrained coordinates are ``log D`` and ``U`` of
    ``Sigma = U D U^T`` (``U`` unit lower triangular): the off-diagonal coordinates are
    scale-free, so a gradient fit that shrinks ``Sigma`` by orders of magnitude stays well
    conditioned (torch's ``positive_definite`` uses the raw Cholesky entries)."""


covariance_ldl = _CovarianceLDL()


class LDLTransform(torch.distributions.transforms.Transform):
    """Unconstrained ``(P, P)`` (strict lower part: ``U``, diagonal: ``log D``) to ``U D U^T``."""

    domain = constraints.independent(constraints.real, 2)
    codomain = covariance_ldl

    def __eq__(self, other):
        return isinstance(other, LDLTransform)

    def _call(self, x):
        u = torch.tril(x, -1) + torch.eye(x.shape[-1], dtype=x.dtype, device=x.device)
        d = torch.exp(torch.diagonal(x, dim1=-2, dim2=-1))
        return (u * d[..., None, :]) @ u.mT

    def _inverse(self, y):
        chol = torch.linalg.cholesky(y)
        s = torch.diagonal(chol, dim1=-2, dim2=-1)
        return torch.tril(chol / s[..., None, :], -1) + torch.diag_embed(2.0 * torch.log(s))


@torch.distributions.transform_to.register(_CovarianceLDL)
def _transform_to_covariance_ldl(constraint):
    return LDLTransform()


class ShrinkageInverseWishart(dist.TorchDistribution):
    """The inverse-Wishart-type prior of ``K`` weight covariances (improper for small ``lambda``).

    ``log p(Sigma_1..K) = -lambda / 2 sum_k (log |Sigma_k| + tr(T Sigma_k^-1))``,
    ``T = diag(target)``: for ``lambda > P + 1`` an inverse Wishart
    ``IW(lambda T, lambda - P - 1)`` up to its normalising constant; for
    smaller ``lambda`` improper, its MAP with data is still proper (the
    closed-form M-step ``(S_k + lambda T) / (N_k + lambda)``). It has no
    sampler: fits start from given values.

    Parameters
    ----------
    strength : float
        ``lambda`` (pseudo-segments).
    target : torch.Tensor, shape (P,)
        Diagonal of ``T``.
    n : int
        Number of matrices ``K`` (the event shape is ``(K, P, P)``).
    """

    arg_constraints: dict = {}
    support = constraints.independent(covariance_ldl, 1)

    def __init__(self, strength: float, target: torch.Tensor, n: int, validate_args=None):
        self.strength = float(strength)
        self.target = target
        p = int(target.shape[0])
        super().__init__(torch.Size(), torch.Size((int(n), p, p)), validate_args=validate_args)

    def log_prob(self, value: torch.Tensor) -> torch.Tensor:
        chol = torch.linalg.cholesky(0.5 * (value + value.mT))
        logdet = 2.0 * torch.log(torch.diagonal(chol, dim1=-2, dim2=-1)).sum(-1)
        prec_diag = torch.diagonal(torch.cholesky_inverse(chol), dim1=-2, dim2=-1)
        return -0.5 * self.strength * (logdet + prec_diag @ self.target).sum(-1)

    def sample(self, sample_shape=()):
        raise NotImplementedError("ShrinkageInverseWishart is improper: it has no sampler")


def flat_prior(shape, support, tt) -> dist.ImproperUniform:
    """A flat (improper) prior over ``support`` with event shape ``shape``."""
    return dist.ImproperUniform(constraints.independent(support, len(shape)), (), shape)


@contextmanager
def _float64_on(device):
    """Default dtype float64 and ``device`` as the default device (for user callables)."""
    old = torch.get_default_dtype()
    torch.set_default_dtype(torch.float64)
    try:
        with torch.device(device):
            yield
    finally:
        torch.set_default_dtype(old)


# ------------------------------------------------------------- durations
class LogNormalDuration:
    """``L ~ LogNormal(dur_mean_k, dur_std_k)``, ``dur_std_k > floor``, flat priors."""

    name = "lognormal"
    sites = ("dur_mean", "dur_std")

    def __init__(self, floor: float):
        self.floor = float(floor)

    def __call__(self, k: int, tt) -> Distribution:
        m = pyro.sample("dur_mean", flat_prior((k,), constraints.real, tt))
        s = pyro.sample("dur_std", flat_prior((k,), constraints.greater_than(self.floor), tt))
        return dist.LogNormal(m, s)

    def init(self, p0: HSMMParams) -> dict:
        return {
            "dur_mean": p0.dur_mean,
            "dur_std": np.maximum(p0.dur_std, self.floor * (1.0 + 1e-3)),
        }


def _moments(p0: HSMMParams):
    """Mean and variance (samples^2) of the log-normal durations of ``p0``."""
    s2 = p0.dur_std**2
    mean = np.exp(p0.dur_mean + 0.5 * s2)
    return mean, np.expm1(s2) * mean**2


class GammaDuration:
    """``L ~ Gamma(dur_concentration_k, dur_rate_k)``; concentration ``<= 1 / floor^2``."""

    name = "gamma"
    sites = ("dur_concentration", "dur_rate")

    def __init__(self, floor: float):
        self.max_concentration = 1.0 / float(floor) ** 2

    def __call__(self, k: int, tt) -> Distribution:
        support = constraints.interval(0.0, self.max_concentration)
        a = pyro.sample("dur_concentration", flat_prior((k,), support, tt))
        b = pyro.sample("dur_rate", flat_prior((k,), constraints.positive, tt))
        return dist.Gamma(a, b)

    def init(self, p0: HSMMParams) -> dict:
        mean, var = _moments(p0)
        a = np.clip(mean**2 / var, 1e-3, self.max_concentration * (1.0 - 1e-3))
        return {"dur_concentration": a, "dur_rate": a / mean}


class NegBinomialDuration:
    """``L ~ NegativeBinomial(dur_total_count_k, dur_probs_k)`` over whole samples."""

    name = "negbinomial"
    sites = ("dur_total_count", "dur_probs")

    def __init__(self, floor: float):
        self.floor = float(floor)

    def __call__(self, k: int, tt) -> Distribution:
        r = pyro.sample("dur_total_count", flat_prior((k,), constraints.positive, tt))
        p = pyro.sample("dur_probs", flat_prior((k,), constraints.unit_interval, tt))
        return dist.NegativeBinomial(total_count=r, probs=p)

    def init(self, p0: HSMMParams) -> dict:
        mean, var = _moments(p0)
        var = np.maximum(var, 1.5 * mean)  # the negative binomial is over-dispersed
        probs = 1.0 - mean / var
        return {"dur_total_count": mean * (1.0 - probs) / probs, "dur_probs": probs}


class CallableDuration:
    """A user's duration law: ``fn(K)`` returns a distribution over lengths, batch ``(K,)``."""

    name = "callable"
    sites: tuple = ()

    def __init__(self, fn):
        self.fn = fn

    def __call__(self, k: int, tt) -> Distribution:
        try:
            with _float64_on(tt["device"]):
                d = self.fn(k)
        except ValueError as exc:  # torch's argument validation
            raise ValueError(f"duration={self.fn!r}: {exc}") from exc
        if not isinstance(d, Distribution):
            raise ValueError(
                f"duration={self.fn!r} must return a torch.distributions.Distribution over "
                f"segment lengths; duration({k}) returned {type(d).__name__}"
            )
        return d

    def init(self, p0: HSMMParams) -> dict:
        return {}


DURATIONS = {
    "lognormal": LogNormalDuration,
    "gamma": GammaDuration,
    "negbinomial": NegBinomialDuration,
}


def duration_piece(duration, floor: float):
    """The duration piece of ``duration`` (a name of :data:`DURATIONS` or a callable)."""
    if callable(duration) and not isinstance(duration, str):
        return CallableDuration(duration)
    if duration not in DURATIONS:
        raise ValueError(
            f"duration must be one of {sorted(DURATIONS)} or a callable returning a "
            f"torch.distributions.Distribution over lengths; got {duration!r}"
        )
    return DURATIONS[duration](floor)


def duration_log_prob(d: Distribution, lengths: torch.Tensor, k: int, what="duration"):
    """``log p(L | k)`` of every segment length, shape (n, K), with support checks."""
    for name, c in getattr(d, "arg_constraints", {}).items():
        v = d.__dict__.get(name)
        if constraints.is_dependent(c) or not isinstance(v, torch.Tensor):
            continue
        if not bool(torch.all(c.check(v))):
            raise ValueError(
                f"{what}: the parameter {name!r} of its {type(d).__name__} left its support "
                f"({c}); declare it with a constraint (pyro.param(..., constraint=...)) or "
                "as a pyro.sample site with a prior on that support"
            )
    try:
        lp = d.log_prob(lengths[:, None])
    except (ValueError, RuntimeError) as exc:
        raise ValueError(f"{what}: log_prob of the segment lengths failed ({exc})") from exc
    n = lengths.shape[0]
    if lp.shape not in ((n, 1), (n, k)):
        raise ValueError(
            f"{what}: the distribution must have batch shape ({k},) or () (one law per "
            f"primitive); log_prob of ({n}, 1) lengths has shape {tuple(lp.shape)}"
        )
    return lp.expand(n, k)


# -------------------------------------------------------------- emissions
class GaussianEmission:
    """The ProMP marginal ``N(Psi mu_k, Psi Sigma_k Psi^T + R (x) I)``."""

    name = "gaussian"
    sites: tuple = ()

    def __call__(self, k: int, tt):
        return lambda quad, logdet, n_dims: -0.5 * (n_dims[:, None] * LOG_2PI + logdet + quad)

    def init(self) -> dict:
        return {}


class StudentTEmission:
    """Multivariate Student-t with the ProMP marginal as scale matrix, ``df ~ Gamma(2, 0.1)``."""

    name = "student_t"
    sites = ("df",)

    def __call__(self, k: int, tt):
        df = pyro.sample("df", dist.Gamma(torch.tensor(2.0, **tt), torch.tensor(0.1, **tt)))
        return lambda quad, logdet, n_dims: student_t_log_prob(df, quad, logdet, n_dims)

    def init(self) -> dict:
        return {"df": 20.0}


def student_t_log_prob(df, quad, logdet, n_dims):
    """Log-density of a multivariate Student-t from its Mahalanobis term and ``log |S|``."""
    n = n_dims[:, None]
    half = 0.5 * (df + n)
    return (
        torch.lgamma(half)
        - torch.lgamma(0.5 * df)
        - 0.5 * n * (torch.log(df) + math.log(math.pi))
        - 0.5 * logdet
        - half * torch.log1p(quad.clamp_min(0.0) / df)
    )


EMISSIONS = {"gaussian": GaussianEmission, "student_t": StudentTEmission}


def emission_piece(emission):
    if emission not in EMISSIONS:
        raise ValueError(f"emission must be one of {sorted(EMISSIONS)}; got {emission!r}")
    return EMISSIONS[emission]()


# -------------------------------------------------------------- the model
class HSMMModel:
    """The ProMP HSMM with priors on every parameter, as a Pyro program (module docstring).

    Parameters
    ----------
    n_primitives, n_dofs, n_basis : int
    priors : Priors
        Prior settings (as the closed-form EM's).
    duration : str or callable
        See the module docstring.
    emission : str
        ``"gaussian"`` or ``"student_t"``.
    """

    def __init__(
        self,
        n_primitives: int,
        n_dofs: int,
        n_basis: int,
        priors: Priors,
        duration="lognormal",
        emission="gaussian",
    ):
        self.k, self.d, self.b = int(n_primitives), int(n_dofs), int(n_basis)
        self.priors = priors
        self.duration = duration_piece(duration, priors.dur_std_floor)
        self.emission = emission_piece(emission)
        #: primitive ``i`` of the scores is the duration law's column ``duration_order[i]``
        self.duration_order = None

    @property
    def closed_form(self) -> bool:
        """The default model: its MAP also has the closed-form EM of :mod:`.em`."""
        return self.duration.name == "lognormal" and self.emission.name == "gaussian"

    def parameters(self, segments: TorchSegments):
        """Declare every parameter site; returns ``log pi`` (K,), ``log A`` (K, K), scores."""
        k, p, d = self.k, self.d * self.b, self.d
        tt = {"dtype": segments.dtype, "device": segments.device}
        c = float(self.priors.pseudocount)
        pi = pyro.sample("pi", dist.Dirichlet(torch.full((k,), 1.0 + c, **tt)))
        log_pi = torch.log(pi)
        if self.priors.transitions:
            a = pyro.sample("A", dist.Dirichlet(torch.full((k, k), 1.0 + c, **tt)).to_event(1))
            log_a = torch.log(a)
        else:  # every segment draws its primitive from pi
            log_a = log_pi.expand(k, k)
        mu = pyro.sample("mu", flat_prior((k, p), constraints.real, tt))
        target = torch.as_tensor(self.priors.target_diag(), **tt)
        sigma = pyro.sample("sigma", ShrinkageInverseWishart(self.priors.cov_strength, target, k))
        floor = torch.as_tensor(self.priors.noise_floor, **tt)
        noise = pyro.sample("noise", flat_prior((d,), constraints.greater_than(floor), tt))
        law = self.duration(k, tt)
        emit = self.emission(k, tt)
        quad, logdet, n_dims = segments.promp_terms(mu, sigma, noise)
        dur = duration_log_prob(law, segments.length, k)
        if self.duration_order is not None:
            dur = dur[:, torch.as_tensor(self.duration_order, device=dur.device)]
        return log_pi, log_a, emit(quad, logdet, n_dims) + dur

    def model(self, segments: TorchSegments, lattice: TorchLattice):
        """The Pyro program: parameters, then ``pyro.factor`` of ``sum_n log Z_n``."""
        log_pi, log_a, scores = self.parameters(segments)
        log_z = lattice.log_partition(scores, log_pi, log_a)
        check_log_z(log_z)
        pyro.factor("log_likelihood", log_z.sum())
        return log_z

    def init_values(self, p0: HSMMParams) -> dict:
        """Initial values of the sites from closed-form parameters (e.g. the k-means start)."""
        floor = self.priors.noise_floor
        out = {
            "pi": np.exp(p0.log_pi),
            "mu": p0.mu,
            "sigma": p0.sigma,
            "noise": np.maximum(p0.noise, floor * (1.0 + 1e-3)),
            **self.duration.init(p0),
            **self.emission.init(),
        }
        if self.priors.transitions:
            out["A"] = np.exp(p0.log_a)
        return out

    def evaluate(self, segments: TorchSegments, samples: dict, params: dict | None = None):
        """``log pi``, ``log A`` and the segment scores at fixed values (no gradients).

        ``samples``: the values of the sample sites; ``params``: those of any
        ``pyro.param`` of a user's piece.
        """
        fn = poutine.condition(
            poutine.substitute(self.parameters, data=dict(params or {})), data=samples
        )
        with torch.no_grad():
            return fn(segments)


class NonFiniteLikelihood(ModelDomainError):
    """The log-likelihood of some trajectories is not finite."""


def check_log_z(log_z: torch.Tensor) -> None:
    bad = ~torch.isfinite(log_z) | (log_z < 0.5 * NEG)
    if bool(bad.any()):
        idx = torch.nonzero(bad)[:5, 0].tolist()
        raise NonFiniteLikelihood(
            f"the log-likelihood of trajectories {idx} is not finite under the model "
            "(-inf: no segmentation of their candidate lattice has a positive density, e.g. "
            "a duration law with no mass at its segment lengths; NaN or +inf: the "
            "parameters leave the model's support)"
        )


# ------------------------------------------------------ the fitted model
class Component(dist.TorchDistribution):
    """Component ``k`` of a distribution with batch shape ``(K,)`` (or all of a ``()`` one)."""

    arg_constraints: dict = {}

    def __init__(self, base: Distribution, k: int):
        self.base, self.k = base, int(k)
        super().__init__(torch.Size(), base.event_shape, validate_args=False)

    @property
    def support(self):
        return self.base.support

    def _pick(self, x):
        return x[..., self.k] if len(self.base.batch_shape) else x

    def sample(self, sample_shape=()):
        return self._pick(self.base.sample(torch.Size(sample_shape)))

    def log_prob(self, value):
        return self._pick(self.base.log_prob(value.unsqueeze(-1)))


class PyroHSMM:
    """Pyro programs of a ProMP HSMM with fixed parameters.

    Parameters
    ----------
    params : HSMMParams
    n_basis : int
    width : float, optional
        RBF width of the ProMPs (default one centre spacing).
    duration : torch.distributions.Distribution or callable, optional
        Durations (samples) with batch shape ``(K,)``, or a function of the
        primitive returning its law; default the log-normals of ``params``.
    df : float, optional
        Degrees of freedom of a Student-t emission (default Gaussian).
    """

    def __init__(
        self,
        params: HSMMParams,
        n_basis: int,
        width: float | None = None,
        duration=None,
        df: float | None = None,
    ):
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
        self.duration = duration
        self.df = None if df is None else float(df)

    # -------------------------------------------------------- distributions
    def segment_distribution(self, k: int, n_steps: int):
        """ProMP ``k``'s marginal over ``n_steps`` samples, on DoF-major ``vec(Y)``.

        A ``MultivariateNormal``, or a ``MultivariateStudentT`` with ``df``.
        """
        promp = self.promps[k]
        mean = promp.mean_trajectory(n_steps).T.reshape(-1)  # DoF-major
        psi = promp.block_basis(promp.phase(n_steps))  # (n_steps * D, D * B)
        cov = psi @ promp.sigma_w_ @ psi.T + np.kron(np.diag(promp.obs_var_), np.eye(n_steps))
        loc = torch.as_tensor(mean, dtype=torch.float64)
        cov = torch.as_tensor(0.5 * (cov + cov.T), dtype=torch.float64)
        if self.df is not None:
            df = torch.tensor(self.df, dtype=torch.float64)
            return dist.MultivariateStudentT(df, loc, torch.linalg.cholesky(cov))
        return dist.MultivariateNormal(loc, covariance_matrix=cov)

    def duration_distribution(self, k: int):
        """Duration (samples) of primitive ``k``: log-normal unless ``duration`` was given."""
        if isinstance(self.duration, Distribution):
            return Component(self.duration, k)
        if self.duration is not None:
            return self.duration(k)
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
