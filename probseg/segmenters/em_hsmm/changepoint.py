"""A semi-Markov model in which every segment draws a mean of its own.

:class:`~.stationary.StationaryHSMMSegmenter` gives each *state* one fixed
Gaussian over the bins, so a segment must look like one of the states seen in
training. That fails where one label covers an activity done at different
postures or paces, where the labels are per-trial state numbers that do not
name the same activity across recordings, and where a held-out recording
shows levels no training recording had. :class:`ChangepointHSMMSegmenter`
keeps what a change of activity is: the bins of one segment scatter about a
mean of their own, and the means of consecutive segments differ. Over the
same bin features (:func:`~.stationary.bin_features`) and the same regular
lattice of bin edges, state ``k`` of ``K``:

* a segment of state ``k`` draws its mean ``mu ~ N(m_k, B_k)`` (the law of
  the state's segment means), its bins ``y ~ N(mu, W_k)`` (about that mean),
  and its length ``L ~ LogNormal(d_k, s_k)``; the states follow a Markov
  chain without self-transitions, as in ``em_stationary``;
* ``mu`` is summed out in closed form. With the bins tempered by the weight
  ``w`` (as in ``em_stationary``), ``u_b = sqrt(w) U^T A^{-1} (y_b - m_k)``
  (``A A^T = W_k``, ``U diag(lam) U^T = w A^{-1} B_k A^{-T}``) and
  ``S = sum_b u_b`` over the segment's bins, its log-marginal is
  ``sum_b [-|u_b|^2 / 2 - w (F log 2 pi + log det W_k) / 2]
  + sum_d [lam_d S_d^2 / (2 (1 + L lam_d)) - log(1 + L lam_d) / 2]``:
  two cumulative sums per recording and state score every segment of the
  lattice (:func:`segment_log_marginal`); the exact forward-backward and
  Viterbi of :mod:`.lattice` apply unchanged;
* ``B_k -> 0`` gives ``em_stationary``'s state; one state (``K = 1``) is the
  product-partition model of Bayesian change-point detection (Barry and
  Hartigan 1993; Fearnhead 2006) written as a semi-Markov model.

Fitting
-------
``init="labels"`` (the default when boundaries are given), ``states="labels"``
(the default): one state per training label. ``W_k`` is the covariance of its
segments' bins about their own means, ``m_k`` and ``B_k`` the mean and the
covariance of its segment means, shrunk by :data:`_BETWEEN_PSEUDO`
pseudo-segment toward the spread of segment means pooled over the labels
(itself shrunk toward :data:`_BETWEEN_FLOOR` times the identity), so that a
label whose segments all look alike keeps a nearly fixed mean. Durations and
transitions as in ``em_stationary``. ``states="none"`` (or boundaries without
labels): one state for every segment, ``B`` shrunk toward the identity; the
names are not used, only where they change. ``refine=True`` runs EM from
the labelled start.

``init="none"`` (the default without boundaries): one state, EM from a start
of windows of ``_START_BINS`` bins, with the segmentation and every
segment's mean latent. The E-step is the exact forward-backward over the
lattice and the Gaussian posterior of each segment's mean; the M-step updates
the means, ``B``, ``W``, the durations and the transitions in closed form
(MAP under the shrinkage priors). The tempered log-marginal plus the
log-priors never decreases (tested; with several states the duration update
is damped by a pseudo-segment, as in ``em_stationary``).

``engine="pyro"`` replaces these closed-form steps by the MAP of the same
model written as a Pyro program (:mod:`.changepoint_pyro`), which also fits
another duration law (``duration=``) without new inference code.

``trend=True`` gives every segment a drift as well as a mean
(:mod:`.changepoint_trend`). ``proposal=`` adds a boundary detector's
evidence at every bin edge (the weighted log-odds of its probability;
:mod:`.changepoint_proposal`).

``emission_weight="auto"`` chooses ``w`` as in ``em_stationary``: leave one
training trajectory out (ten contiguous folds beyond ten trajectories), the
highest summed F at ``margin_s``, ties to the weight nearest
``UNSUPERVISED_WEIGHT``; without labels ``UNSUPERVISED_WEIGHT``. Prediction is
the Viterbi segmentation and its states' names; ``predict_proba`` the exact
posterior probability that a segment starts at a bin edge.
"""

from __future__ import annotations

import numpy as np

from . import changepoint_trend as trend
from .lattice import Lattice
from .stationary import UNSUPERVISED_WEIGHT, WEIGHT_GRID, StationaryHSMMSegmenter
from .supervision import drop_rare_labels

__all__ = ["ChangepointHSMMSegmenter", "segment_log_marginal"]

_DUR_SIGMA_FLOOR = 0.3  # lowest log-duration spread (log units)
#: window length (bins) of the unsupervised start, and the start's median duration
_START_BINS = 20
#: with states from labels: the pooled between-segment covariance of a state's
#: segment means is shrunk toward this multiple of the identity (standardised
#: features), so that a state whose label never recurs keeps a nearly fixed mean
_BETWEEN_FLOOR = 0.01
#: pseudo-segments of a state's between-segment covariance prior (with states
#: from labels; one state shrinks toward the identity by ``cov_prior_strength``)
_BETWEEN_PSEUDO = 1.0
#: most folds of the weight choice (leave-one-out up to this many training trajectories)
_MAX_WEIGHT_FOLDS = 10
#: detector weights tried by ``proposal_weight="auto"`` with labels (no evidence, or its log-odds)
PROPOSAL_GRID = (0.0, 1.0)
#: lattice segments scored at once (bounds the memory of the whitened sums)
_CHUNK = 1 << 17


def _sym(a: np.ndarray) -> np.ndarray:
    return 0.5 * (a + np.swapaxes(a, -1, -2))


class _Params:
    """The learned parameters of ``K`` states (arrays only: they save without pickle).

    ``mean`` (K, F): the mean of a state's segment means; ``between`` and
    ``within`` (K, F, F): the covariance of its segment means and of its bins
    about their segment's mean; ``target`` (K, F, F): the shrinkage target of
    ``between``; ``dur_mu``, ``dur_sigma`` (K,): the log-normal durations;
    ``log_pi`` (K,), ``log_a`` (K, K): first state and transitions.
    """

    def __init__(self, mean, between, within, target, dur_mu, dur_sigma, log_pi, log_a, slope=None):
        self.mean = np.asarray(mean, dtype=np.float64)
        self.between = _sym(np.asarray(between, dtype=np.float64))
        self.within = _sym(np.asarray(within, dtype=np.float64))
        self.target = np.asarray(target, dtype=np.float64)
        self.dur_mu = np.asarray(dur_mu, dtype=np.float64)
        self.dur_sigma = np.asarray(dur_sigma, dtype=np.float64)
        self.log_pi = np.asarray(log_pi, dtype=np.float64)
        self.log_a = np.asarray(log_a, dtype=np.float64)
        # the drift covariance of trend=True (module changepoint_trend); 0: no drift
        self.slope = np.zeros_like(self.within) if slope is None else _sym(np.asarray(slope))

    @property
    def k(self) -> int:
        return len(self.mean)

    @property
    def has_trend(self) -> bool:
        return bool(np.any(self.slope))

    def rotation(self, k: int, weight: float):
        """``(T, lam, logdet W)`` of state ``k``: ``u = T (y - m)``, unit within-noise."""
        chol = np.linalg.cholesky(self.within[k])
        inv = np.linalg.solve(chol, np.eye(len(chol)))
        lam, vec = np.linalg.eigh(weight * _sym(inv @ self.between[k] @ inv.T))
        logdet = 2.0 * float(np.sum(np.log(np.diag(chol))))
        return np.sqrt(weight) * vec.T @ inv, np.maximum(lam, 0.0), logdet

    def duration(self, lengths: np.ndarray) -> np.ndarray:
        """``log LogNormal(L | d_k, s_k)`` of lengths (n,) under every state: (n, K)."""
        ll = np.log(lengths)[:, None]
        s = self.dur_sigma
        return -0.5 * ((ll - self.dur_mu) / s) ** 2 - ll - np.log(s) - 0.5 * np.log(2 * np.pi)


def segment_log_marginal(u_sum: np.ndarray, lengths: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """The mean-dependent part of segments' log-marginals, from their whitened sums.

    ``u_sum`` (m, F): the sums of the whitened, rotated bins of each segment;
    ``lengths`` (m,): their lengths; ``lam`` (F,): the between variances in
    those coordinates (module docstring). The per-bin terms are added apart.
    """
    nl = lengths[:, None] * lam[None, :]
    return np.sum(0.5 * lam * u_sum**2 / (1.0 + nl) - 0.5 * np.log1p(nl), axis=1)


class _Stats:
    """Expected sufficient statistics of ``K`` states, summed over segments."""

    def __init__(self, k: int, f: int):
        self.n_seg = np.zeros(k)  # segments
        self.n_bins = np.zeros(k)  # bins
        self.s_mu = np.zeros((k, f))  # sum of E[mu]
        self.s_mumu = np.zeros((k, f, f))  # sum of E[mu mu^T]
        self.s_within = np.zeros((k, f, f))  # sum over bins of E[(y - mu)(y - mu)^T]
        self.s_ll = np.zeros(k)  # sum of log lengths
        self.s_ll2 = np.zeros(k)
        self.first = np.zeros(k)
        self.trans = np.zeros((k, k))
        self.s_bb = np.zeros((k, f, f))  # sum of E[beta beta^T] (trend=True)

    def add(self, k, g, z_c, start, end, nu_mu, v_sum=None) -> None:
        """Segments ``[start, end)`` of state ``k`` with weights ``g`` (m,).

        ``z_c``: cumulative sums (n + 1, F) of the bins and (n + 1, F, F) of
        their outer products; ``nu_mu`` (m, F): the posterior mean of each
        segment's mean; ``v_sum``: None (the means known) or the pair of the
        sums of the posterior covariances of the means weighted by ``g`` and
        by ``g`` times the segment lengths (F, F each).
        """
        c1, c2 = z_c
        length = (end - start).astype(np.float64)
        s1 = c1[end] - c1[start]
        gl = g * length
        self.n_seg[k] += g.sum()
        self.n_bins[k] += gl.sum()
        self.s_mu[k] += g @ nu_mu
        self.s_mumu[k] += (nu_mu * g[:, None]).T @ nu_mu
        # sum_b (y_b - mu)(y_b - mu)^T = sum y y^T - s1 mu^T - mu s1^T + L mu mu^T
        n1 = len(c2)
        coverage = np.bincount(end, weights=g, minlength=n1) - np.bincount(
            start, weights=g, minlength=n1
        )
        cross = (s1 * g[:, None]).T @ nu_mu
        lmm = (nu_mu * gl[:, None]).T @ nu_mu
        if v_sum is not None:
            self.s_mumu[k] += v_sum[0]
            lmm = lmm + v_sum[1]
        self.s_within[k] += np.tensordot(coverage, c2, axes=1) - cross - cross.T + lmm
        ll = np.log(length)
        self.s_ll[k] += float(g @ ll)
        self.s_ll2[k] += float(g @ ll**2)


def _cumulative(z: np.ndarray):
    """Cumulative sums of the bins and of their outer products, with a leading zero row."""
    f = z.shape[1]
    c1 = np.vstack([np.zeros((1, f)), np.cumsum(z, axis=0)])
    c2 = np.concatenate([np.zeros((1, f, f)), np.cumsum(z[:, :, None] * z[:, None, :], axis=0)])
    return c1, c2


class ChangepointHSMMSegmenter(StationaryHSMMSegmenter):
    """Semi-Markov segmentation with a Gaussian mean per segment (module docstring).

    Parameters
    ----------
    init : {"auto", "labels", "none"}
        ``"labels"``: the model of the labelled segments; ``"none"``:
        unsupervised EM (one state); ``"auto"``: labels when the fit gets them.
    states : {"labels", "none"}
        With labelled training data: one state per label, each with its own
        law of segment means (``"labels"``), or one state for every segment,
        the names unused (``"none"``, the change-point model). Training
        boundaries without labels give one state.
    bin_s, bin_samples, emission_weight, margin_s, margin_samples,
    min_duration_s, max_duration_s, n_iter, refine, tol, cov_prior_strength
        As for :class:`~.stationary.StationaryHSMMSegmenter`.
    engine : {"closed_form", "pyro"}
        How EM runs (``init="none"``, or ``refine=True``): the closed-form
        E- and M-steps here, or the MAP of the same model written as a Pyro
        program (:mod:`.changepoint_pyro`; L-BFGS, at most ``10 * n_iter``
        iterations, on ``device``). With one state the two reach the same
        maximum (tested). With labels, ``engine="pyro"`` needs
        ``refine=True``.
    duration : str or callable
        The duration law of the Pyro program (lengths in bins):
        ``"lognormal"`` (the closed form's), ``"gamma"``, ``"negbinomial"``,
        or a callable ``f(K)`` returning a ``torch.distributions`` law with
        batch shape ``(K,)``, whose ``pyro.param`` and ``pyro.sample``
        statements are fitted with the rest. Other than ``"lognormal"``
        needs ``engine="pyro"``; a callable cannot be saved.
    device : str
        ``"auto"`` (a GPU where torch sees one), ``"cpu"`` or ``"cuda[:N]"``,
        for ``engine="pyro"``.
    trend : bool or "auto"
        Every segment also draws a drift ``beta ~ N(0, C_k)`` per bin, summed
        out in closed form (:mod:`.changepoint_trend`): a slow reach is one
        segment instead of a staircase. Closed-form engine only. ``"auto"``
        (the default): with labels (where each label's drift covariance is
        estimated from its segments), not for the unsupervised EM.
    proposal : str or None
        A boundary detector whose probabilities enter the model as evidence
        at every bin edge (:mod:`.changepoint_proposal`): the name of a
        detector shipped with probseg (``"activity"``, ``"general"``) or the
        path of a saved segmenter with ``predict_proba``. Needs ``dt``;
        closed-form engine only. None: no detector.
    proposal_weight : float or "auto"
        The weight of the detector's log-odds. ``"auto"``: with labels,
        0 or 1, chosen with the emission weight by the same inner
        leave-one-out (ties to 0, the model without the detector); without
        labels, 1 (the product of experts).
    standardise : {"set", "recording"}
        As for ``em_stationary``: ``"recording"`` centres and scales every
        recording by its own statistics first.
    seed : int
        Unused (the fit has no random step); kept for the common interface.
    """

    has_proba = True
    has_labels = True
    min_length = 4
    default_view = "cartesian"
    fit_rate = "data"

    def __init__(
        self,
        init: str = "auto",
        states: str = "labels",
        bin_s: float = 0.1,
        bin_samples: int | None = None,
        emission_weight: float | str = "auto",
        margin_s: float | None = 0.25,
        margin_samples: int | None = None,
        min_duration_s: float | None = None,
        max_duration_s: float | None = None,
        n_iter: int = 30,
        refine: bool = False,
        tol: float = 1e-6,
        cov_prior_strength: float = 5.0,
        engine: str = "closed_form",
        duration="lognormal",
        device: str = "auto",
        trend: bool | str = "auto",
        proposal: str | None = None,
        proposal_weight: float | str = "auto",
        standardise: str = "set",
        seed: int = 0,
    ):
        self.init = init
        self.states = states
        self.bin_s = bin_s
        self.bin_samples = bin_samples
        self.emission_weight = emission_weight
        self.margin_s = margin_s
        self.margin_samples = margin_samples
        self.min_duration_s = min_duration_s
        self.max_duration_s = max_duration_s
        self.n_iter = n_iter
        self.refine = refine
        self.tol = tol
        self.cov_prior_strength = cov_prior_strength
        self.engine = engine
        self.duration = duration
        self.device = device
        self.trend = trend
        self.proposal = proposal
        self.proposal_weight = proposal_weight
        self.standardise = standardise
        self.seed = seed

    @property
    def _drift(self) -> bool:
        """Whether segments have a drift (``trend_`` once fitted)."""
        return bool(getattr(self, "trend_", self.trend is True))

    @classmethod
    def _get_test_params(cls) -> dict:
        return {"n_iter": 3, "emission_weight": 0.3}

    def _check_settings(self) -> None:
        if self.init not in ("auto", "labels", "none"):
            raise ValueError(f"init must be 'auto', 'labels' or 'none'; got {self.init!r}")
        if self.states not in ("labels", "none"):
            raise ValueError(f"states must be 'labels' or 'none'; got {self.states!r}")
        if self.engine not in ("closed_form", "pyro"):
            raise ValueError(f"engine must be 'closed_form' or 'pyro'; got {self.engine!r}")
        if self.engine == "closed_form" and not (
            isinstance(self.duration, str) and self.duration == "lognormal"
        ):
            raise ValueError(
                f"duration={self.duration!r} needs engine='pyro' (the closed-form EM fits "
                "the log-normal durations only)"
            )
        w = self.proposal_weight
        if not (w == "auto" or (isinstance(w, int | float) and np.isfinite(w) and w >= 0)):
            raise ValueError(f"proposal_weight must be 'auto' or a number >= 0; got {w!r}")
        if not (self.trend == "auto" or isinstance(self.trend, bool | np.bool_)):
            raise ValueError(f"trend must be True, False or 'auto'; got {self.trend!r}")
        if self.trend is True and self.engine == "pyro":
            raise ValueError(
                "trend=True works with engine='closed_form' (the Pyro program has no drift)"
            )
        if self.proposal is not None and self.engine == "pyro":
            raise ValueError(
                "proposal= works with engine='closed_form' (the Pyro program has no "
                "boundary evidence)"
            )
        if self.engine == "pyro":
            from .pyro_fit import resolve_device
            from .pyro_model import duration_piece

            resolve_device(self.device)
            duration_piece(self.duration, _DUR_SIGMA_FLOOR)
        self._check_shared_settings()

    # --------------------------------------------------------------- fit
    def _fit(self, X, boundaries, labels, dt) -> None:
        self._check_settings()
        use_labels = self.init == "labels" or (self.init == "auto" and boundaries is not None)
        if use_labels and boundaries is None:
            raise ValueError("init='labels' needs training boundaries")
        if use_labels and self.engine == "pyro" and not self.refine:
            raise ValueError(
                "engine='pyro' fits the model by MAP over the segmentation: with labelled "
                "training data set refine=True (or use engine='closed_form', whose "
                "labelled fit needs no search)"
            )
        # "auto": a drift where labels estimate it (closed form); none for unsupervised EM
        auto = use_labels and self.engine == "closed_form"
        self.trend_ = bool(auto if self.trend == "auto" else self.trend)
        Z, segs = self._training_bins(X, boundaries if use_labels else None, dt, "change-point")
        self._set_proposal(dt)
        Z = [self._with_evidence(z, x, dt) for z, x in zip(Z, X, strict=True)]
        if use_labels:
            if self.states == "labels" and labels is not None:
                segs, labs, names, self.dropped_labels_ = drop_rare_labels(segs, labels)
            else:
                labs = [["segment"] * len(ss) for ss in segs]
                names = ["segment"]
            self._set_limits([e - s for ss in segs for s, e in ss], Z, dt)
            weight = self._choose_weight(X, boundaries, labs, Z, segs, names, dt)
            params = self._from_labels(Z, segs, labs, names)
            self.emission_weight_ = float(weight)
            params, self.history_ = self._fit_em(params, Z) if self.refine else (params, [])
        else:
            names = ["segment"]
            self._set_limits(None, Z, dt)
            w = self.emission_weight
            self.emission_weight_ = UNSUPERVISED_WEIGHT if w == "auto" else float(w)
            params, self.history_ = self._fit_em(self._start(Z), Z)
        self.state_names_ = names
        self.n_primitives_ = len(names)
        self._store(params)

    def _from_labels(self, Z, segs, labels, names) -> _Params:
        """The labelled start (also what the weight choice fits on the other trajectories)."""
        idx = {lab: i for i, lab in enumerate(names)}
        return self._from_segmentation(
            Z, segs, [[idx[lab] for lab in lab_list] for lab_list in labels], len(names)
        )

    @staticmethod
    def _weight_folds(n: int) -> list[list[int]]:
        """Folds of the weight choice: one trajectory each, or ten contiguous groups of them."""
        if n <= _MAX_WEIGHT_FOLDS:
            return [[i] for i in range(n)]
        return [part.tolist() for part in np.array_split(np.arange(n), _MAX_WEIGHT_FOLDS)]

    def _from_segmentation(self, Z, segs, states, k: int) -> _Params:
        """The parameters of a hard segmentation (every segment's mean its bins' mean)."""
        f = Z[0].shape[1]
        st = _Stats(k, f)
        for z, ss, sts in zip(Z, segs, states, strict=True):
            sts = np.asarray(sts, dtype=np.int64)
            if len(sts):
                st.first[sts[0]] += 1
                change = sts[1:] != sts[:-1]
                np.add.at(st.trans, (sts[:-1][change], sts[1:][change]), 1.0)
            se = np.asarray(ss, dtype=np.int64).reshape(-1, 2)
            keep = se[:, 1] > se[:, 0]
            if not keep.any():
                continue
            c = _cumulative(z)
            s_a, e_a, j_a = se[keep, 0], se[keep, 1], sts[keep]
            ybar = (c[0][e_a] - c[0][s_a]) / (e_a - s_a)[:, None]
            sums = trend.index_sums(z) if self._drift else None
            for j in np.unique(j_a):
                m = j_a == j
                st.add(int(j), np.ones(int(m.sum())), c, s_a[m], e_a[m], ybar[m])
                if self._drift:  # least-squares drifts, and their share of the scatter
                    beta, q = trend.hard_slopes(sums, s_a[m], e_a[m])
                    st.s_bb[j] += beta.T @ beta
                    st.s_within[j] -= (beta * q[:, None]).T @ beta
        lam = float(self.cov_prior_strength)
        if k == 1:
            target = np.eye(f)[None]
        else:
            scatter = sum(self._between_scatter(st, j) for j in range(k) if st.n_seg[j] > 0)
            used = int(np.sum(st.n_seg > 0))
            pooled = (scatter + lam * _BETWEEN_FLOOR * np.eye(f)) / (
                max(st.n_seg.sum() - used, 0.0) + lam
            )
            target = np.repeat(pooled[None], k, axis=0)
        # the bins' scatter about their own segment's mean (line) has L - 1 (L - 2) dof
        dof = st.n_bins - (2.0 if self._drift else 1.0) * st.n_seg
        return self._m_step(st, target, 1.0, np.maximum(dof, 0.0))

    @staticmethod
    def _between_scatter(st: _Stats, j: int) -> np.ndarray:
        m = st.s_mu[j] / st.n_seg[j]
        return st.s_mumu[j] - st.n_seg[j] * np.outer(m, m)

    def _m_step(self, st: _Stats, target, weight: float, dof) -> _Params:
        """MAP update from expected statistics (the shrinkage priors of the module docstring)."""
        k, f = st.s_mu.shape
        lam = float(self.cov_prior_strength)
        eye = np.eye(f)
        mean = np.zeros((k, f))
        between = np.repeat(eye[None], k, axis=0)
        within = np.repeat(eye[None], k, axis=0)
        lam_b = lam if k == 1 else _BETWEEN_PSEUDO
        for j in range(k):
            if st.n_seg[j] > 1e-9:
                mean[j] = st.s_mu[j] / st.n_seg[j]
                between[j] = (self._between_scatter(st, j) + lam_b * target[j]) / (
                    st.n_seg[j] + lam_b
                )
            else:
                between[j] = target[j]
            within[j] = (weight * st.s_within[j] + lam * eye) / (weight * max(dof[j], 0.0) + lam)
        g = st.n_seg
        tot = max(g.sum(), 1e-12)
        mu_all = st.s_ll.sum() / tot
        pooled = max(st.s_ll2.sum() / tot - mu_all**2, _DUR_SIGMA_FLOOR**2)
        mu = np.where(g > 1e-9, st.s_ll / np.maximum(g, 1e-12), mu_all)
        var = np.where(g > 1e-9, st.s_ll2 / np.maximum(g, 1e-12) - mu**2, pooled)
        # one pseudo-segment at the pooled spread (exact ML for one state)
        sigma = np.sqrt(np.maximum((g * np.maximum(var, 0.0) + pooled) / (g + 1.0), 0.0))
        sigma = np.maximum(sigma, _DUR_SIGMA_FLOOR)
        pi = (st.first + 1.0) / (st.first + 1.0).sum()
        if k > 1:
            a = st.trans + 1.0
            np.fill_diagonal(a, 0.0)
            log_a = np.log(np.where(a > 0, a / a.sum(axis=1, keepdims=True), 1.0))
            np.fill_diagonal(log_a, -np.inf)
        else:
            log_a = np.zeros((1, 1))
        slope = np.zeros((k, f, f))
        if self._drift:
            for j in range(k):
                tgt = trend.SLOPE_FLOOR * eye
                slope[j] = (st.s_bb[j] + lam_b * tgt) / (st.n_seg[j] + lam_b)
        return _Params(mean, between, within, target, mu, sigma, np.log(pi), log_a, slope)

    def _start(self, Z) -> _Params:
        """The unsupervised start: windows of ``_START_BINS`` bins as segments of one state."""
        w = max(self.min_bins_, min(_START_BINS, self.max_bins_))
        segs = []
        for z in Z:
            edges = list(range(0, len(z), w))[1:]
            if edges and len(z) - edges[-1] < w // 2:
                edges.pop()
            e = [0, *edges, len(z)]
            segs.append(list(zip(e[:-1], e[1:], strict=True)))
        params = self._from_segmentation(Z, segs, [[0] * len(ss) for ss in segs], 1)
        params.dur_mu, params.dur_sigma = np.array([np.log(w)]), np.array([1.0])
        return params

    # -------------------------------------------------------- inference
    def _scores(self, params: _Params, z: np.ndarray, lat: Lattice, weight: float) -> np.ndarray:
        """Log-score (n_segments, K) of every lattice segment under every state (docstring)."""
        if not isinstance(params, _Params):  # a fitted Pyro program (engine="pyro")
            return params.scores(z, lat)
        out = self._emission_scores(params, z, lat, weight)
        edge = getattr(z, "edge", None)  # a detector's boundary evidence (proposal=)
        if edge is not None:
            out += edge[lat.seg_start][:, None]
        return out

    def _emission_scores(self, params: _Params, z, lat: Lattice, weight: float) -> np.ndarray:
        """The scores of :meth:`_scores` without a detector's evidence."""
        f = z.shape[1]
        length = lat.seg_length.astype(np.float64)
        out = params.duration(length)
        for k in range(params.k):
            rot, lam, logdet = params.rotation(k, weight)
            u = (z - params.mean[k]) @ rot.T
            q = -0.5 * np.sum(u * u, axis=1) - 0.5 * weight * (f * np.log(2 * np.pi) + logdet)
            cu = np.vstack([np.zeros((1, f)), np.cumsum(u, axis=0)])
            cq = np.concatenate([[0.0], np.cumsum(q)])
            out[:, k] += cq[lat.seg_end] - cq[lat.seg_start]
            # in chunks: a long recording has millions of lattice segments
            for a in range(0, len(length), _CHUNK):
                e, st = lat.seg_end[a : a + _CHUNK], lat.seg_start[a : a + _CHUNK]
                out[a : a + _CHUNK, k] += segment_log_marginal(
                    cu[e] - cu[st], length[a : a + _CHUNK], lam
                )
            if params.has_trend:  # the drift, summed out in its own coordinates
                rot2, lam2 = trend.slope_rotation(params.within[k], params.slope[k], weight)
                sums = trend.index_sums((z - params.mean[k]) @ rot2.T)
                for a in range(0, len(length), _CHUNK):
                    e, st = lat.seg_end[a : a + _CHUNK], lat.seg_start[a : a + _CHUNK]
                    out[a : a + _CHUNK, k] += trend.trend_marginal(
                        trend.centred_sums(sums, st, e), trend.quad_length(e - st), lam2
                    )
        return out

    def _posterior(self, params: _Params, z: np.ndarray, weight: float):
        lat = self._lattice(len(z))
        sc = self._scores(params, z, lat, weight)
        log_z, gamma, first, xi = lat.forward_backward(sc, params.log_pi, params.log_a)
        return lat, float(log_z[0]), gamma, first, xi

    def _viterbi(self, params: _Params, z: np.ndarray, weight: float):
        lat = self._lattice(len(z))
        sc = self._scores(params, z, lat, weight)
        paths, _ = lat.viterbi(sc, params.log_pi, params.log_a)
        return lat.boundaries(paths[0]), [lab for _, lab in paths[0]]

    def _log_prior(self, params: _Params) -> float:
        """Log-density (up to a constant) of the priors the M-step maximises."""
        lam = float(self.cov_prior_strength)
        out = float(np.sum(params.log_pi))
        if params.k > 1:
            off = ~np.eye(params.k, dtype=bool)
            out += float(np.sum(params.log_a[off]))
        eye = np.eye(params.mean.shape[1])
        for j in range(params.k):
            for cov, tgt, strength in (
                (params.within[j], eye, lam),
                (params.between[j], params.target[j], lam if params.k == 1 else _BETWEEN_PSEUDO),
            ):
                _, logdet = np.linalg.slogdet(cov)
                out += -0.5 * strength * (logdet + np.trace(np.linalg.solve(cov, tgt)))
            if self._drift and params.has_trend:
                strength = lam if params.k == 1 else _BETWEEN_PSEUDO
                _, logdet = np.linalg.slogdet(params.slope[j])
                tr = trend.SLOPE_FLOOR * np.trace(np.linalg.inv(params.slope[j]))
                out += -0.5 * strength * (logdet + tr)
        return out

    def _em(self, params: _Params, Z, weight: float | None = None):
        """EM over the segmentation, its states and the segment means (module docstring)."""
        w = self.emission_weight_ if weight is None else float(weight)
        f = Z[0].shape[1]
        n_bins = sum(len(z) for z in Z)
        history = []
        for _ in range(int(self.n_iter) + 1):
            st = _Stats(params.k, f)
            total = self._log_prior(params)
            rots = [params.rotation(k, w) for k in range(params.k)]
            backs = [np.linalg.inv(rot) for rot, _, _ in rots]
            rots2 = [
                trend.slope_rotation(params.within[k], params.slope[k], w) if self._drift else None
                for k in range(params.k)
            ]
            for z in Z:
                lat, lz, gamma, first, xi = self._posterior(params, z, w)
                total += lz
                st.first += first
                st.trans += xi
                c = _cumulative(z)
                sums = trend.index_sums(z) if self._drift else None
                for k, (rot, lam_d, _) in enumerate(rots):
                    keep = gamma[:, k] > 1e-10
                    g = gamma[keep, k]
                    s, e = lat.seg_start[keep], lat.seg_end[keep]
                    length = (e - s).astype(np.float64)
                    u_sum = (c[0][e] - c[0][s] - length[:, None] * params.mean[k]) @ rot.T
                    # the posterior of nu = T (mu - m): mean lam S / (1 + L lam),
                    # variance lam / (1 + L lam)
                    denom = 1.0 + length[:, None] * lam_d
                    back = backs[k]
                    mu = params.mean[k] + (lam_d * u_sum / denom) @ back.T
                    var = lam_d / denom
                    v_g = back @ ((g @ var)[:, None] * back.T)
                    v_gl = back @ (((g * length) @ var)[:, None] * back.T)
                    st.add(k, g, c, s, e, mu, (v_g, v_gl))
                    if self._drift:  # the drift's moments and its share of the scatter
                        s_bb, corr = trend.trend_moments(sums, s, e, g, *rots2[k])
                        st.s_bb[k] += s_bb
                        st.s_within[k] += corr
            if not np.isfinite(total):
                raise ValueError("the change-point HSMM reached a non-finite likelihood")
            history.append(total)
            if len(history) > 1 and history[-1] - history[-2] < self.tol * n_bins:
                break
            if len(history) > int(self.n_iter):
                break
            params = self._m_step(st, params.target, w, st.n_bins)
        return params, history

    # ------------------------------------------- a detector's evidence
    def _choose_weight(self, X, boundaries, labels, Z, segs, names, dt) -> float:
        """The emission weight, and with ``proposal_weight="auto"`` whether the detector's
        evidence is used (0 or 1), chosen together by the inner leave-one-out."""
        auto = self.proposal_weight == "auto" and getattr(self, "proposal_model_", None) is not None
        if not auto or len(X) < 2:
            return super()._choose_weight(X, boundaries, labels, Z, segs, names, dt)
        from .changepoint_proposal import with_edges

        grid = WEIGHT_GRID if self.emission_weight == "auto" else (float(self.emission_weight),)
        best = None
        for gamma in PROPOSAL_GRID:
            Zg = [with_edges(np.asarray(z), gamma * z.edge) for z in Z]
            sc = self._weight_cv_scores(X, boundaries, labels, Zg, segs, names, dt, grid)
            # ties: the smaller detector weight, then the weight nearest the fixed one
            near = np.abs(np.log(np.asarray(grid) / UNSUPERVISED_WEIGHT))
            g = int(np.lexsort((near, -sc))[0])  # the best score, then the nearest weight
            key = (float(sc[g]), -gamma, -float(near[g]))
            if best is None or key > best[0]:
                best = (key, gamma, float(grid[g]), sc)
        _, gamma, weight, sc = best
        self.weight_scores_ = [float(v) for v in sc]
        self.proposal_weight_ = float(gamma)
        if gamma == 0.0:  # the detector adds nothing: predict without it
            self.proposal_model_ = None
            self.__dict__.pop("_detector", None)
        for i, z in enumerate(Z):  # the fit from here on sees the chosen evidence
            Z[i] = with_edges(np.asarray(z), gamma * z.edge) if gamma else np.asarray(z)
        return weight

    def _set_proposal(self, dt) -> None:
        """Load ``proposal``'s detector and keep its file's bytes (``proposal_model_``)."""
        self.__dict__.pop("_detector", None)
        if self.proposal is None:
            self.proposal_model_ = None
            return
        if dt is None:
            raise ValueError("proposal= needs the data's dt (fit(..., dt=...)) for its detector")
        from .changepoint_proposal import load_detector

        det, blob = load_detector(self.proposal)
        self._detector = det
        self.proposal_model_ = np.frombuffer(blob, dtype=np.uint8).copy()
        w = self.proposal_weight
        # "auto": chosen with the emission weight where labels allow (_choose_weight), else 1
        self.proposal_weight_ = 1.0 if w == "auto" else float(w)

    def _with_evidence(self, z, x, dt):
        """``z`` with the detector's boundary evidence at its bin edges (or ``z``)."""
        if getattr(self, "proposal_model_", None) is None or z is None:
            return z
        from .changepoint_proposal import detector_from_bytes, edge_evidence, with_edges

        if "_detector" not in self.__dict__:  # a loaded model: its stored detector
            self._detector = detector_from_bytes(self.proposal_model_.tobytes())
        if dt is None:
            raise ValueError("this model reads a detector's evidence: predict(..., dt=...)")
        prob = self._detector.predict_proba([x], dt=dt)[0]
        edge = edge_evidence(prob, len(z), self.bin_samples_, float(self.proposal_weight_))
        return with_edges(z, edge)

    def _predict(self, X, dt):
        self._call_dt = dt
        return super()._predict(X, dt)

    def _predict_labels(self, X, dt):
        self._call_dt = dt
        return super()._predict_labels(X, dt)

    def _predict_proba(self, X, dt):
        self._call_dt = dt
        return super()._predict_proba(X, dt)

    def _features(self, x):
        # the dt of the predict call in progress (the detector needs it)
        return self._with_evidence(super()._features(x), x, self.__dict__.get("_call_dt"))

    # --------------------------------------------------------- state I/O
    _STATE = (
        "mean",
        "between",
        "within",
        "target",
        "dur_mu",
        "dur_sigma",
        "log_pi",
        "log_a",
        "slope",
    )

    def _store(self, params) -> None:
        self.__dict__.pop("_program", None)
        if isinstance(params, dict):  # engine="pyro": the program's fitted sites
            from .changepoint_pyro import store_state

            store_state(self, params)
            return
        self.cp_engine_ = "closed_form"
        for name in self._STATE:
            setattr(self, f"cp_{name}_", getattr(params, name))

    def _model(self):
        if getattr(self, "cp_engine_", "closed_form") == "pyro":
            if "_program" not in self.__dict__:
                from .changepoint_pyro import fitted_program

                self._program = fitted_program(self)
            return self._program
        # a model saved before trend= existed has no drift covariance
        return _Params(*(getattr(self, f"cp_{name}_", None) for name in self._STATE))

    def _pyro_program(self, k: int, f: int, target):
        """The Pyro program of ``k`` states over ``f`` features (``engine="pyro"``)."""
        from .changepoint_pyro import ChangepointProgram
        from .pyro_fit import resolve_device

        lam = float(self.cov_prior_strength)
        return ChangepointProgram(
            k,
            f,
            self.emission_weight_,
            lam,
            lam if k == 1 else _BETWEEN_PSEUDO,
            target,
            self.duration,
            _DUR_SIGMA_FLOOR,
            resolve_device(self.device),
        )

    def _fit_em(self, params: _Params, Z):
        """EM from ``params``: closed form, or the MAP of the Pyro program (``engine``)."""
        if self.engine == "closed_form":
            return self._em(params, Z)
        from .changepoint_pyro import fit_segmenter

        return fit_segmenter(self, params, Z)
