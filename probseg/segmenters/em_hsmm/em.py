"""Expectation maximisation for the ProMP hidden semi-Markov model.

The E-step is exact: the forward-backward recursion over the candidate
lattice (:mod:`.lattice`) gives the posterior of every segment and label, and
the Gaussian posterior of each segment's ProMP weights (:mod:`.scoring`). The
M-step maximises the expected complete-data log-likelihood plus the log-prior
in closed form:

* ProMP means: ``mu_k = sum_s g_sk m_sk / N_k``, the responsibility-weighted
  mean of the weight posteriors (each ``m_sk`` a Bayesian ridge regression of
  the segment onto the basis, shrunk toward the current ``mu_k``);
* ProMP covariances, with an inverse-Wishart-type prior of ``lambda``
  pseudo-segments at the block-diagonal target ``T = blockdiag_d(tau_d^2 I_B)``
  (``log p(Sigma) = -lambda/2 (log|Sigma| + tr(T Sigma^-1))``):
  ``Sigma_k = (S_k + lambda T) / (N_k + lambda)`` with
  ``S_k = sum_s g_sk ((m_sk - mu_k)(m_sk - mu_k)^T + P_sk)``, a shrinkage of the
  weighted covariance toward block-diagonal (no correlation between DoFs);
* observation noise per DoF: the expected squared residual per sample,
  floored at ``noise_floor_d`` (a constraint, so still the maximiser);
* log-normal durations: weighted mean and standard deviation of ``log L``
  (the standard deviation floored);
* first-primitive probabilities and the transition matrix: Dirichlet MAP with
  a pseudo-count ``c`` per entry (``(n + c) / (N + K c)``); without
  transitions, one categorical over the primitives of all segments.

Every step maximises the same objective, so ``log p(X | theta) + log p(theta)``
never decreases (up to the responsibilities under 1e-10 that are skipped).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .lattice import Lattice
from .scoring import Accumulator, SegmentStats, accumulate, basis, segment_scores

__all__ = [
    "HSMMParams",
    "Priors",
    "EMResult",
    "duration_logpdf",
    "log_prior",
    "e_step",
    "m_step",
    "run_em",
    "init_params",
    "init_from_labels",
    "kmeans",
    "segment_features",
    "hard_statistics",
    "merge_pair",
]

_LOG_2PI = float(np.log(2.0 * np.pi))
#: responsibilities (and counts) under this are treated as zero
_TINY = 1e-10


@dataclass
class HSMMParams:
    """Parameters of the ProMP hidden semi-Markov model with ``K`` primitives.

    Attributes
    ----------
    mu : ndarray, shape (K, D * B)
        Mean weights of each ProMP (DoF-major).
    sigma : ndarray, shape (K, D * B, D * B)
        Weight covariance of each ProMP.
    noise : ndarray, shape (D,)
        Observation noise variance per DoF (shared by the primitives).
    log_pi : ndarray, shape (K,)
        Log-probability of the first segment's primitive.
    log_a : ndarray, shape (K, K)
        Log transition matrix ``log p(k_{i+1} = b | k_i = a)``.
    dur_mean, dur_std : ndarray, shape (K,)
        Log-normal duration (in samples) of each primitive: mean and standard
        deviation of ``log L``.
    """

    mu: np.ndarray
    sigma: np.ndarray
    noise: np.ndarray
    log_pi: np.ndarray
    log_a: np.ndarray
    dur_mean: np.ndarray
    dur_std: np.ndarray

    @property
    def n_primitives(self) -> int:
        return len(self.log_pi)

    def chol(self) -> np.ndarray:
        """Lower Cholesky factors of ``sigma``, shape (K, D * B, D * B)."""
        return np.linalg.cholesky(self.sigma)

    def subset(self, keep) -> HSMMParams:
        """The primitives ``keep`` only (first and transition probabilities renormalised)."""
        keep = np.asarray(keep, dtype=np.int64)
        pi = np.exp(self.log_pi[keep])
        a = np.exp(self.log_a[np.ix_(keep, keep)])
        return HSMMParams(
            mu=self.mu[keep].copy(),
            sigma=self.sigma[keep].copy(),
            noise=self.noise.copy(),
            log_pi=np.log(pi / pi.sum()),
            log_a=np.log(a / a.sum(axis=1, keepdims=True)),
            dur_mean=self.dur_mean[keep].copy(),
            dur_std=self.dur_std[keep].copy(),
        )

    def is_finite(self) -> bool:
        return all(
            np.all(np.isfinite(getattr(self, f)))
            for f in ("mu", "sigma", "noise", "dur_mean", "dur_std")
        ) and not (np.any(np.isnan(self.log_pi)) or np.any(np.isnan(self.log_a)))


@dataclass
class Priors:
    """Fixed prior settings of one fit (see the module docstring).

    Attributes
    ----------
    cov_strength : float
        ``lambda``, pseudo-segments of the covariance prior.
    cov_target : ndarray, shape (D,)
        ``tau_d^2``: the target weight variance of each DoF.
    pseudocount : float
        Dirichlet pseudo-count ``c`` of the first and transition probabilities.
    noise_floor : ndarray, shape (D,)
        Lower bound of the observation noise variance per DoF.
    dur_std_floor : float
        Lower bound of the log-duration standard deviation.
    n_basis : int
    width : float or None
    transitions : bool
        Learn a transition matrix; False: every segment draws its primitive
        from ``pi`` (each row of ``A`` is ``pi``).
    """

    cov_strength: float
    cov_target: np.ndarray
    pseudocount: float
    noise_floor: np.ndarray
    dur_std_floor: float
    n_basis: int
    width: float | None = None
    transitions: bool = True

    def target_diag(self) -> np.ndarray:
        """Diagonal of ``T``, shape (D * B,)."""
        return np.repeat(self.cov_target, self.n_basis)


@dataclass
class EMResult:
    """Outcome of :func:`run_em`.

    Attributes
    ----------
    params : HSMMParams
    history : list of float
        Objective ``log p(X | theta) + log p(theta)`` after each M-step (the
        first entry at the initial parameters).
    log_likelihood : float
        ``log p(X | theta)`` of the final parameters.
    converged : bool
    acc : Accumulator
        Statistics of the last E-step.
    gamma : ndarray, shape (n_segments, K)
    """

    params: HSMMParams
    history: list = field(default_factory=list)
    log_likelihood: float = -np.inf
    converged: bool = False
    acc: Accumulator | None = None
    gamma: np.ndarray | None = None

    @property
    def objective(self) -> float:
        return self.history[-1] if self.history else -np.inf


# ------------------------------------------------------------------ densities
def duration_logpdf(length, dur_mean, dur_std) -> np.ndarray:
    """Log-normal log-density of durations (samples), shape (n, K)."""
    logd = np.log(np.asarray(length, dtype=np.float64))[:, None]
    z = (logd - dur_mean[None]) / dur_std[None]
    return -logd - np.log(dur_std[None]) - 0.5 * _LOG_2PI - 0.5 * z**2


def log_prior(params: HSMMParams, priors: Priors) -> float:
    """``log p(theta)`` up to a constant (see the module docstring)."""
    chol = params.chol()
    logdet = 2.0 * np.log(np.diagonal(chol, axis1=1, axis2=2)).sum(axis=1)
    inv = np.linalg.inv(chol)
    prec_diag = np.einsum("kji,kji->ki", inv, inv)  # diag(Sigma^-1)
    tr = prec_diag @ priors.target_diag()
    lp = -0.5 * priors.cov_strength * float(np.sum(logdet + tr))
    c = priors.pseudocount
    lp += c * float(np.sum(params.log_pi))
    if priors.transitions:
        lp += c * float(np.sum(params.log_a))
    return lp


def segment_log_scores(stats: SegmentStats, params: HSMMParams, cache=None) -> np.ndarray:
    """Observation plus duration log-density of every segment, shape (n_segments, K)."""
    obs = segment_scores(stats, params.mu, params.chol(), params.noise, cache)
    return obs + duration_logpdf(stats.length, params.dur_mean, params.dur_std)


# --------------------------------------------------------------------- E, M
def e_step(stats: SegmentStats, lattice: Lattice, params: HSMMParams):
    """Exact E-step.

    Returns
    -------
    log_z : ndarray, shape (N,)
    acc : Accumulator
    first : ndarray, shape (K,)
    xi : ndarray, shape (K, K)
    gamma : ndarray, shape (n_segments, K)
    """
    cache: dict = {}
    scores = segment_log_scores(stats, params, cache)
    log_z, gamma, first, xi = lattice.forward_backward(scores, params.log_pi, params.log_a)
    if not np.all(np.isfinite(log_z)):
        bad = np.flatnonzero(~np.isfinite(log_z))
        raise FloatingPointError(
            f"the log-likelihood of trajectories {bad[:5].tolist()} is not finite"
        )
    acc = accumulate(stats, gamma, params.mu, params.chol(), params.noise, _TINY, cache)
    return log_z, acc, first, xi, gamma


def m_step(acc: Accumulator, first, xi, old: HSMMParams, priors: Priors) -> HSMMParams:
    """Closed-form MAP M-step (see the module docstring)."""
    k = old.n_primitives
    n = acc.count
    alive = n > _TINY
    safe = np.where(alive, n, 1.0)
    mu = np.where(alive[:, None], acc.sum_w / safe[:, None], old.mu)
    scatter = acc.sum_ww - n[:, None, None] * np.einsum("ki,kj->kij", mu, mu)
    lam = priors.cov_strength
    sigma = (scatter + lam * np.diag(priors.target_diag())[None]) / (n + lam)[:, None, None]
    sigma = 0.5 * (sigma + sigma.transpose(0, 2, 1))
    noise = np.maximum(acc.sse / max(acc.n_obs, _TINY), priors.noise_floor)
    dm = np.where(alive, acc.sum_logd / safe, old.dur_mean)
    var = np.where(alive, acc.sum_logd2 / safe - dm**2, old.dur_std**2)
    ds = np.maximum(np.sqrt(np.maximum(var, 0.0)), priors.dur_std_floor)
    c = priors.pseudocount
    if priors.transitions:
        pi = (first + c) / (first.sum() + k * c)
        a = (xi + c) / (xi.sum(axis=1, keepdims=True) + k * c)
    else:  # one categorical for every segment: counts of all segments
        pi = (n + c) / (n.sum() + k * c)
        a = np.repeat(pi[None], k, axis=0)
    with np.errstate(divide="ignore"):
        return HSMMParams(mu, sigma, noise, np.log(pi), np.log(a), dm, ds)


#: the step factor of an accepted over-relaxed step grows by this factor (see run_em)
OVERRELAX_GROWTH = 2.0
#: and is capped here
OVERRELAX_MAX = 32.0


def _relaxed(old: HSMMParams, new: HSMMParams, eta: float, priors: Priors) -> HSMMParams | None:
    """The over-relaxed step ``old + eta (new - old)``, in coordinates that keep the support.

    Means and log-duration means move linearly; covariances through their
    Cholesky factors (so they stay positive semi-definite); noise variances
    and duration standard deviations in log space, then floored as the M-step
    floors them; first and transition probabilities in log space, then
    renormalised (a zero probability stays zero). None where the result is
    not a valid parameter set (a singular covariance, non-finite values).
    """
    with np.errstate(all="ignore"):
        l0, l1 = old.chol(), new.chol()
        lc = l0 + eta * (l1 - l0)
        sigma = lc @ lc.transpose(0, 2, 1)

        def logmove(a, b):
            out = a + eta * (b - a)
            return np.where(np.isfinite(a) & np.isfinite(b), out, b)

        def lognorm(m):
            top = np.max(m, axis=-1, keepdims=True)
            return m - top - np.log(np.sum(np.exp(m - top), axis=-1, keepdims=True))

        out = HSMMParams(
            mu=old.mu + eta * (new.mu - old.mu),
            sigma=0.5 * (sigma + sigma.transpose(0, 2, 1)),
            noise=np.maximum(
                np.exp(logmove(np.log(old.noise), np.log(new.noise))), priors.noise_floor
            ),
            log_pi=lognorm(logmove(old.log_pi, new.log_pi)),
            log_a=lognorm(logmove(old.log_a, new.log_a)),
            dur_mean=old.dur_mean + eta * (new.dur_mean - old.dur_mean),
            dur_std=np.maximum(
                np.exp(logmove(np.log(old.dur_std), np.log(new.dur_std))), priors.dur_std_floor
            ),
        )
    if not out.is_finite():
        return None
    try:
        out.chol()
    except np.linalg.LinAlgError:
        return None
    return out


def run_em(
    stats: SegmentStats,
    lattice: Lattice,
    params: HSMMParams,
    priors: Priors,
    n_iter: int,
    tol: float,
    n_obs: int,
    prune_below: float | None = None,
    accelerate: bool = False,
) -> EMResult:
    """EM with a convergence monitor.

    Stops when the objective grew by less than ``tol * n_obs`` (``tol`` nats
    per sample) or after ``n_iter`` M-steps. With ``prune_below``, primitives
    whose expected number of segments falls under it are removed after each
    M-step (the number of primitives then changes, and so does the objective:
    the history restarts after each removal and only runs at a fixed number of
    primitives are monotone).

    With ``accelerate``, each iteration tries the over-relaxed step
    ``theta + eta (M(theta) - theta)`` (:func:`_relaxed`; adaptive
    over-relaxed bound optimisation after Salakhutdinov and Roweis 2003):
    it is kept when its objective exceeds that of ``theta``, and ``eta`` then
    grows (``OVERRELAX_GROWTH``, at most ``OVERRELAX_MAX``); otherwise the
    plain EM step ``M(theta)`` is taken and ``eta`` starts again at 1. The
    objective still never decreases; a refused step costs one more E-step.
    """
    hist: list[float] = []
    converged = False
    n_done = 0
    eta = 1.0
    current = e_step(stats, lattice, params)
    while True:
        log_z, acc, first, xi, gamma = current
        ll = float(log_z.sum())
        hist.append(ll + log_prior(params, priors))
        if len(hist) > 1 and hist[-1] - hist[-2] < tol * n_obs:
            converged = True
            break
        if n_done >= n_iter:
            break
        new = m_step(acc, first, xi, params, priors)
        n_done += 1
        if not new.is_finite():
            raise FloatingPointError("the M-step produced non-finite parameters")
        if prune_below is not None:
            alive = np.flatnonzero(acc.count >= prune_below)
            if 0 < len(alive) < new.n_primitives:
                new = new.subset(alive)
                hist = []
                eta = 1.0
        if accelerate and eta > 1.0 and new.n_primitives == params.n_primitives:
            cand = _relaxed(params, new, eta, priors)
            if cand is not None:
                try:
                    trial = e_step(stats, lattice, cand)
                except (FloatingPointError, np.linalg.LinAlgError):
                    # an extrapolated library can be too ill-conditioned to score: refused
                    trial = None
                if trial is not None and (
                    float(trial[0].sum()) + log_prior(cand, priors) > hist[-1]
                ):
                    params, current = cand, trial
                    eta = min(eta * OVERRELAX_GROWTH, OVERRELAX_MAX)
                    continue
            eta = 1.0
        elif accelerate:
            eta = OVERRELAX_GROWTH
        params = new
        current = e_step(stats, lattice, params)
    return EMResult(params, hist, ll, converged, acc, gamma)


# ------------------------------------------------------------ initialisation
def compact_labels(labels: np.ndarray, k: int) -> tuple[np.ndarray, int]:
    """Labels ``0..k-1`` renumbered ``0..m-1`` over the ``m`` groups that occur, and ``m``."""
    used = np.unique(labels)
    remap = np.full(k, -1)
    remap[used] = np.arange(len(used))
    return remap[labels], len(used)


def kmeans(features: np.ndarray, k: int, rng: np.random.Generator, n_iter: int = 50):
    """Lloyd's k-means with k-means++ seeding; returns labels, shape (n,)."""
    n = len(features)
    centres = [features[rng.integers(n)]]
    d2 = np.sum((features - centres[0]) ** 2, axis=1)
    for _ in range(1, k):
        total = d2.sum()
        i = int(rng.choice(n, p=d2 / total)) if total > 0 else int(rng.integers(n))
        centres.append(features[i])
        d2 = np.minimum(d2, np.sum((features - features[i]) ** 2, axis=1))
    c = np.array(centres)
    labels = np.zeros(n, dtype=np.int64)
    f2 = np.einsum("ij,ij->i", features, features)
    for it in range(n_iter):
        # |f - c|^2 = |f|^2 - 2 f.c + |c|^2: one matrix product instead of an (n, k, d) array
        dist = np.maximum(f2[:, None] - 2.0 * (features @ c.T) + np.einsum("ij,ij->i", c, c), 0.0)
        new = np.argmin(dist, axis=1)
        if it > 0 and np.array_equal(new, labels):
            break
        labels = new
        counts = np.bincount(labels, minlength=k)
        sums = np.stack(
            [np.bincount(labels, weights=features[:, j], minlength=k) for j in range(c.shape[1])],
            axis=1,
        )
        full = counts > 0
        c[full] = sums[full] / counts[full, None]
        for j in np.flatnonzero(~full):  # re-seed an empty cluster at the worst-fitted point
            far = int(np.argmax(dist[np.arange(n), labels]))
            c[j] = features[far]
            labels[far] = j
    return labels


def segment_features(X, lattice: Lattice, seg_ids, n_phase: int, scale: np.ndarray):
    """Fixed-length representation of segments: positions at ``n_phase`` phases and log-duration."""
    out = np.empty((len(seg_ids), n_phase * X[0].shape[1] + 1))
    for r, sid in enumerate(seg_ids):
        x = X[lattice.seg_traj[sid]][lattice.seg_start[sid] : lattice.seg_end[sid]]
        grid = np.linspace(0.0, len(x) - 1, n_phase)
        res = np.stack([np.interp(grid, np.arange(len(x)), x[:, j]) for j in range(x.shape[1])])
        out[r, :-1] = (res / scale[:, None]).reshape(-1)
        out[r, -1] = np.log(len(x)) * np.sqrt(n_phase)
    return out


def hard_statistics(stats: SegmentStats, seg_ids, labels, k: int, ridge: float = 1e-6):
    """M-step statistics of segments with hard labels, weights by ridge regression."""
    d, b = stats.n_dofs, stats.n_basis
    acc = Accumulator(k, d, b)
    for sid, lab in zip(seg_ids, labels, strict=True):
        length = int(stats.length[sid])
        _, gram = basis(length, b, stats.width)
        w = np.linalg.solve(gram + ridge * np.eye(b), stats.proj[sid].T).T  # (D, B)
        res = stats.sq[sid] - 2.0 * np.sum(w * stats.proj[sid], axis=1)
        res += np.einsum("db,bc,dc->d", w, gram, w)
        acc.count[lab] += 1
        acc.sum_w[lab] += w.reshape(-1)
        acc.sum_ww[lab] += np.outer(w.reshape(-1), w.reshape(-1))
        acc.sse += np.maximum(res, 0.0)
        acc.n_obs += length
        acc.sum_logd[lab] += np.log(length)
        acc.sum_logd2[lab] += np.log(length) ** 2
    return acc


def init_params(
    stats: SegmentStats,
    paths: list[list[int]],
    labels: list[list[int]],
    k: int,
    priors: Priors,
    ridge: float = 1e-6,
) -> HSMMParams:
    """Parameters from hard-labelled segments (a hard M-step).

    ``paths`` are sequences of segment ids (a segmentation, or single segments
    of the lattice) and ``labels`` their primitives. Each segment's weights
    are its ridge regression onto the basis; means, covariances (with the
    prior), noise, durations, first and transition probabilities follow the
    M-step formulas with one-hot responsibilities.
    """
    d, b = stats.n_dofs, stats.n_basis
    p = d * b
    first = np.zeros(k)
    xi = np.zeros((k, k))
    for labs in labels:
        first[labs[0]] += 1
        for a_, b_ in zip(labs[:-1], labs[1:], strict=True):
            xi[a_, b_] += 1
    acc = hard_statistics(
        stats, [s for q in paths for s in q], [lab for q in labels for lab in q], k, ridge
    )
    old = HSMMParams(
        mu=np.zeros((k, p)),
        sigma=np.repeat(np.diag(priors.target_diag())[None], k, axis=0),
        noise=priors.noise_floor.copy(),
        log_pi=np.full(k, -np.log(k)),
        log_a=np.full((k, k), -np.log(k)),
        dur_mean=np.full(k, float(np.mean(np.log(stats.length)))),
        dur_std=np.full(k, max(float(np.std(np.log(stats.length))), priors.dur_std_floor)),
    )
    return m_step(acc, first, xi, old, priors)


# ------------------------------------------------------------ model selection
def merge_pair(params: HSMMParams, acc: Accumulator, a: int, b: int, priors: Priors) -> HSMMParams:
    """Primitive ``b`` merged into ``a`` (pooled statistics), ``b`` removed."""
    n = acc.count[a] + acc.count[b]
    mu = params.mu.copy()
    sigma = params.sigma.copy()
    if n > _TINY:
        mu[a] = (acc.sum_w[a] + acc.sum_w[b]) / n
        scat = acc.sum_ww[a] + acc.sum_ww[b] - n * np.outer(mu[a], mu[a])
        lam = priors.cov_strength
        sigma[a] = (scat + lam * np.diag(priors.target_diag())) / (n + lam)
        sigma[a] = 0.5 * (sigma[a] + sigma[a].T)
    dm = params.dur_mean.copy()
    ds = params.dur_std.copy()
    if n > _TINY:
        m1 = (acc.sum_logd[a] + acc.sum_logd[b]) / n
        v = (acc.sum_logd2[a] + acc.sum_logd2[b]) / n - m1**2
        dm[a] = m1
        ds[a] = max(np.sqrt(max(v, 0.0)), priors.dur_std_floor)
    pi = np.exp(params.log_pi)
    pi[a] += pi[b]
    tr = np.exp(params.log_a)
    wa, wb = acc.count[a], acc.count[b]
    tot = wa + wb if wa + wb > _TINY else 1.0
    tr[a] = (wa * tr[a] + wb * tr[b]) / tot if wa + wb > _TINY else tr[a]
    tr[:, a] += tr[:, b]
    p = HSMMParams(mu, sigma, params.noise.copy(), np.log(pi), np.log(tr), dm, ds)
    keep = [i for i in range(params.n_primitives) if i != b]
    return p.subset(keep)


def segmentation_lattice(X, boundaries) -> tuple[Lattice, list[list[int]]]:
    """A lattice whose only cuts are ``boundaries`` (no duration limits), and each path.

    Every segment of the given segmentation is one lattice segment; ``paths[n]``
    lists trajectory ``n``'s segment ids in order.
    """
    from .lattice import build_lattice

    lengths = [len(x) for x in X]
    lat = build_lattice([np.asarray(b) for b in boundaries], lengths, 1, 10**9, 1)
    paths = [
        [int(lat.seg_index[n, j, 0]) for j in range(1, int(lat.n_last[n]) + 1)]
        for n in range(lat.n_traj)
    ]
    return lat, paths


def init_from_labels(X, boundaries, labels, k: int, priors: Priors) -> HSMMParams:
    """Parameters from labelled segmentations: one primitive per label (a hard M-step).

    Every labelled segment is a segment of its own (a lattice whose only cuts
    are the boundaries, one gap per segment, no duration limits), so the
    start does not depend on the candidates: :func:`init_params` of those
    segments gives each label's ProMP, its log-normal duration from the
    labelled lengths, and the first and transition probabilities of the
    label sequences.

    Parameters
    ----------
    X : list of ndarray, each of shape (T_i, D)
    boundaries : list of ndarray of int
        Interior boundaries of each trajectory.
    labels : list of list of int
        Label index (``0 <= label < k``) of every segment, ``len(boundaries[i]) + 1``;
        ``-1`` leaves a segment out of the start.
    k : int
        Number of labels (primitives).
    priors : Priors
        Its ``n_basis`` and ``width`` set the basis.
    """
    lat, paths = segmentation_lattice(X, boundaries)
    stats = SegmentStats(X, lat, priors.n_basis, priors.width)
    for n, (q, lab) in enumerate(zip(paths, labels, strict=True)):
        if len(q) != len(lab):
            raise ValueError(
                f"labels[{n}] has {len(lab)} entries for {len(q)} segments "
                f"(boundaries[{n}] has {len(q) - 1})"
            )
    # a label index of -1 (a label left out) drops the segment: its neighbours meet
    kept = [
        [(s, int(v)) for s, v in zip(q, lab, strict=True) if int(v) >= 0]
        for q, lab in zip(paths, labels, strict=True)
    ]
    kept = [pairs for pairs in kept if pairs]
    return init_params(
        stats,
        [[s for s, _ in pairs] for pairs in kept],
        [[v for _, v in pairs] for pairs in kept],
        k,
        priors,
    )
