"""A semi-Markov change-point model: every segment an activity of its own.

:class:`~.stationary.StationaryHSMMSegmenter` gives each *state* a Gaussian
over the bins, so a segment must look like one of a finite set of states
seen in training. Where the labels do not name the same activity across
recordings (per-trial state numbers), or a held-out recording shows an
activity no training recording has, there is no such state.
:class:`ChangepointHSMMSegmenter` drops the state identity and keeps what a
change of activity is: the bins of one segment scatter around a mean of
their own, and the means of different segments differ. Over the same bin
features (:func:`~.stationary.bin_features`) and the same regular lattice of
bin edges:

* segment ``s`` draws its mean ``mu_s ~ N(m, B)`` (between segments), and its
  bins ``y ~ N(mu_s, W)`` (within a segment), ``W`` and ``B`` full
  covariances shared by all segments; its length ``L ~ LogNormal(d, s)``;
* ``mu_s`` is summed out in closed form. With the bins tempered by the weight
  ``w`` (as in ``em_stationary``) and ``u_b = sqrt(w) U^T A^{-1}(y_b - m)``
  (``A A^T = W``, ``U diag(lam) U^T = w A^{-1} B A^{-T}``), a segment's
  log-marginal is, up to terms summed over every bin (the same for every
  segmentation), ``sum_d [lam_d S_d^2 / (2 (1 + L lam_d)) - log(1 + L lam_d) / 2]``
  with ``S = sum_b u_b`` over its bins: one cumulative sum per recording
  scores every segment of the lattice;
* this is the product-partition model of Bayesian change-point detection
  (Barry and Hartigan 1993; Fearnhead 2006) written as a one-state hidden
  semi-Markov model, so the exact forward-backward and Viterbi of
  :mod:`.lattice` apply unchanged.

Fitting
-------
``init="labels"`` (the default when labels are given): ``W`` is the pooled
covariance of the labelled segments' bins around their own means, ``m`` and
``B`` the mean and covariance of the segment means, the duration law the
log-normal of the segment lengths (both covariances shrunk toward the
identity by ``cov_prior_strength`` pseudo-observations). The labels' names
are not used, only where they change. ``refine=True`` runs EM from there.

``init="none"`` (the default without labels): EM from a start of windows of
``_START_BINS`` bins (their within and between covariances), with the
segmentation and every segment's mean latent. The E-step is the exact
forward-backward over the lattice and the Gaussian posterior of each
segment's mean; the M-step updates ``m``, ``B``, ``W`` and the duration law
in closed form (MAP under the shrinkage priors). The tempered log-marginal
plus the log-priors never decreases (tested).

``emission_weight="auto"`` chooses ``w`` as in ``em_stationary``: leave one
training trajectory out, the highest summed F at ``margin_s``, ties to the
weight nearest ``UNSUPERVISED_WEIGHT``; without labels ``UNSUPERVISED_WEIGHT``.
Prediction is the Viterbi segmentation; ``predict_proba`` the exact
posterior probability that a segment starts at a bin edge.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter1d

from .lattice import Lattice
from .stationary import UNSUPERVISED_WEIGHT, StationaryHSMMSegmenter, bin_features

__all__ = ["ChangepointHSMMSegmenter", "segment_log_marginal"]

_DUR_SIGMA_FLOOR = 0.3  # lowest log-duration spread (log units)
#: window length (bins) of the unsupervised start, and the start's median duration
_START_BINS = 20
_NO_STATE = (np.zeros(1), np.zeros((1, 1)))  # log_pi, log_a of the one state


def _sym(a: np.ndarray) -> np.ndarray:
    return 0.5 * (a + a.T)


class _Prior:
    """The learned parameters (arrays only, so that they save without pickle)."""

    def __init__(self, mean, between, within, dur_mu, dur_sigma):
        self.mean = np.asarray(mean, dtype=np.float64)
        self.between = _sym(np.asarray(between, dtype=np.float64))
        self.within = _sym(np.asarray(within, dtype=np.float64))
        self.dur_mu = float(dur_mu)
        self.dur_sigma = float(dur_sigma)

    def rotation(self, weight: float):
        """``(T, lam)``: ``u = T (y - m)`` has unit within-noise; ``lam`` the between variances."""
        chol = np.linalg.cholesky(self.within)
        inv = np.linalg.solve(chol, np.eye(len(chol)))
        b = weight * _sym(inv @ self.between @ inv.T)
        lam, vec = np.linalg.eigh(b)
        return np.sqrt(weight) * vec.T @ inv, np.maximum(lam, 0.0), chol

    def duration(self, lengths: np.ndarray) -> np.ndarray:
        ll = np.log(lengths)
        s = self.dur_sigma
        return -0.5 * ((ll - self.dur_mu) / s) ** 2 - ll - np.log(s) - 0.5 * np.log(2 * np.pi)


def segment_log_marginal(u_sum: np.ndarray, lengths: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """Log-marginal of segments (mean summed out) from their whitened sums, less per-bin terms.

    ``u_sum`` (m, F): the sums of the whitened, rotated bins of each segment;
    ``lengths`` (m,): their lengths; ``lam`` (F,): the between variances in
    those coordinates. See the module docstring.
    """
    nl = lengths[:, None] * lam[None, :]
    return np.sum(0.5 * lam * u_sum**2 / (1.0 + nl) - 0.5 * np.log1p(nl), axis=1)


class ChangepointHSMMSegmenter(StationaryHSMMSegmenter):
    """Semi-Markov change-point segmentation: a Gaussian mean per segment (module docstring).

    Parameters
    ----------
    init : {"auto", "labels", "none"}
        ``"labels"``: the model of the labelled segments; ``"none"``:
        unsupervised EM; ``"auto"``: labels when the fit gets them.
    bin_s, bin_samples, emission_weight, margin_s, margin_samples,
    min_duration_s, max_duration_s, n_iter, refine, tol, cov_prior_strength
        As for :class:`~.stationary.StationaryHSMMSegmenter`.
    seed : int
        Unused (the fit has no random step); kept for the common interface.
    """

    has_proba = True
    has_labels = False
    min_length = 4
    default_view = "cartesian"
    fit_rate = "data"

    def __init__(
        self,
        init: str = "auto",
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
        seed: int = 0,
    ):
        self.init = init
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
        self.seed = seed

    @classmethod
    def _get_test_params(cls) -> dict:
        return {"n_iter": 3, "emission_weight": 0.3}

    def _check_settings(self) -> None:
        if self.init not in ("auto", "labels", "none"):
            raise ValueError(f"init must be 'auto', 'labels' or 'none'; got {self.init!r}")
        w = self.emission_weight
        if not (w == "auto" or (isinstance(w, int | float) and np.isfinite(w) and w > 0)):
            raise ValueError(f"emission_weight must be 'auto' or a number > 0; got {w!r}")
        if int(self.n_iter) < 0:
            raise ValueError(f"n_iter must be >= 0; got {self.n_iter!r}")
        if not self.cov_prior_strength > 0:
            raise ValueError(f"cov_prior_strength must be > 0; got {self.cov_prior_strength!r}")

    # --------------------------------------------------------------- fit
    def _fit(self, X, boundaries, labels, dt) -> None:
        self._check_settings()
        use_labels = self.init == "labels" or (self.init == "auto" and boundaries is not None)
        if use_labels and boundaries is None:
            raise ValueError("init='labels' needs training boundaries")
        step = self._bin(X, boundaries if use_labels else None, dt)
        for i, x in enumerate(X):
            if len(x) < 2 * step:
                raise ValueError(
                    f"X[{i}] has {len(x)} samples; the change-point HSMM needs at least two "
                    f"bins of {step} samples"
                )
        self.bin_samples_ = int(step)
        vel = [
            np.abs(np.gradient(gaussian_filter1d(x, max(step / 2, 1.0), axis=0), axis=0)) for x in X
        ]
        self.vel_scale_ = np.concatenate(vel).std(axis=0) + 1e-12
        raw = [bin_features(x, step, self.vel_scale_) for x in X]
        allf = np.concatenate(raw)
        self.feat_mean_ = allf.mean(axis=0)
        self.feat_scale_ = allf.std(axis=0) + 1e-9
        Z = [(f - self.feat_mean_) / self.feat_scale_ for f in raw]
        if use_labels:
            segs = [
                self._bin_segments(b, len(x), len(z))
                for x, b, z in zip(X, boundaries, Z, strict=True)
            ]
            self._set_limits([e - s for ss in segs for s, e in ss], Z, dt)
            # the names are not used, only where they change
            plain = [["segment"] * len(ss) for ss in segs]
            weight = self._choose_weight(X, boundaries, plain, Z, segs, ["segment"], dt)
            prior = self._from_segments(Z, segs)
            self.emission_weight_ = float(weight)
            prior, self.history_ = self._em(prior, Z) if self.refine else (prior, [])
        else:
            self._set_limits(None, Z, dt)
            w = self.emission_weight
            self.emission_weight_ = UNSUPERVISED_WEIGHT if w == "auto" else float(w)
            prior, self.history_ = self._em(self._start(Z), Z)
        self.n_primitives_ = 1
        self._store(prior)

    def _from_labels(self, Z, segs, labels, names) -> _Prior:
        """The labelled start (the weight choice of the parent calls this)."""
        return self._from_segments(Z, segs)

    def _from_segments(self, Z, segs) -> _Prior:
        """``m``, ``B``, ``W`` and the duration law of a hard segmentation in bins."""
        f = Z[0].shape[1]
        lam = float(self.cov_prior_strength)
        means, lengths = [], []
        within = np.zeros((f, f))
        n_bins = 0
        for z, ss in zip(Z, segs, strict=True):
            for s, e in ss:
                if e - s < 1:
                    continue
                part = z[s:e]
                mu = part.mean(axis=0)
                d = part - mu
                within += d.T @ d
                n_bins += e - s
                means.append(mu)
                lengths.append(e - s)
        means = np.asarray(means)
        m = means.mean(axis=0)
        d = means - m
        between = (d.T @ d + lam * np.eye(f)) / (len(means) + lam)
        within = (within + lam * np.eye(f)) / (max(n_bins - len(means), 0) + lam)
        ll = np.log(np.asarray(lengths, dtype=np.float64))
        return _Prior(m, between, within, ll.mean(), max(float(ll.std()), _DUR_SIGMA_FLOOR))

    def _start(self, Z) -> _Prior:
        """The unsupervised start: windows of ``_START_BINS`` bins as segments."""
        w = max(self.min_bins_, min(_START_BINS, self.max_bins_))
        segs = []
        for z in Z:
            edges = list(range(0, len(z), w))[1:]
            if edges and len(z) - edges[-1] < w // 2:
                edges.pop()
            e = [0, *edges, len(z)]
            segs.append(list(zip(e[:-1], e[1:], strict=True)))
        prior = self._from_segments(Z, segs)
        prior.dur_mu, prior.dur_sigma = float(np.log(w)), 1.0
        return prior

    # -------------------------------------------------------- inference
    def _scores(self, prior: _Prior, z: np.ndarray, lat: Lattice, weight: float):
        """Score of every lattice segment (n_segments,) and the per-bin terms (a float)."""
        rot, lam, chol = prior.rotation(weight)
        u = (z - prior.mean) @ rot.T
        c = np.vstack([np.zeros((1, u.shape[1])), np.cumsum(u, axis=0)])
        length = lat.seg_length.astype(np.float64)
        sc = segment_log_marginal(c[lat.seg_end] - c[lat.seg_start], length, lam)
        sc = sc + prior.duration(length)
        f = z.shape[1]
        logdet = 2.0 * np.sum(np.log(np.diag(chol)))
        per_bin = -0.5 * float(np.sum(u * u)) - len(z) * 0.5 * weight * (
            f * np.log(2 * np.pi) + logdet
        )
        return sc, per_bin

    def _posterior(self, prior: _Prior, z: np.ndarray, weight: float):
        lat = self._lattice(len(z))
        sc, per_bin = self._scores(prior, z, lat, weight)
        log_z, gamma, _, _ = lat.forward_backward(sc[:, None], *_NO_STATE)
        return lat, float(log_z[0]) + per_bin, gamma[:, 0]

    def _viterbi(self, prior: _Prior, z: np.ndarray, weight: float):
        lat = self._lattice(len(z))
        sc, _ = self._scores(prior, z, lat, weight)
        paths, _ = lat.viterbi(sc[:, None], *_NO_STATE)
        return lat.boundaries(paths[0]), [0 for _ in paths[0]]

    def _log_prior(self, prior: _Prior) -> float:
        """Log-density (up to a constant) of the shrinkage priors on ``W`` and ``B``."""
        lam = float(self.cov_prior_strength)
        out = 0.0
        for cov in (prior.within, prior.between):
            _, logdet = np.linalg.slogdet(cov)
            out += -0.5 * lam * (logdet + np.trace(np.linalg.inv(cov)))
        return out

    def _em(self, prior: _Prior, Z, weight: float | None = None):
        """EM over the segmentation and the segment means (module docstring)."""
        w = self.emission_weight_ if weight is None else float(weight)
        lam = float(self.cov_prior_strength)
        f = Z[0].shape[1]
        n_bins = sum(len(z) for z in Z)
        history = []
        for _ in range(int(self.n_iter) + 1):
            rot, lam_d, _ = prior.rotation(w)
            back = np.linalg.inv(rot)  # mu - m = back @ nu
            total = self._log_prior(prior)
            e_n = 0.0
            s_mu = np.zeros(f)
            s_mumu = np.zeros((f, f))
            s_within = np.zeros((f, f))
            s_ll, s_ll2 = 0.0, 0.0
            for z in Z:
                lat, lz, gamma = self._posterior(prior, z, w)
                total += lz
                keep = gamma > 1e-10
                g = gamma[keep]
                st, en = lat.seg_start[keep], lat.seg_end[keep]
                length = (en - st).astype(np.float64)
                cz = np.vstack([np.zeros((1, f)), np.cumsum(z, axis=0)])
                ybar = (cz[en] - cz[st]) / length[:, None]
                u_sum = (ybar - prior.mean) @ rot.T * length[:, None]
                # the posterior of nu per segment: mean lam S / (1 + L lam), var lam / (1 + L lam)
                denom = 1.0 + length[:, None] * lam_d
                nu = lam_d * u_sum / denom
                var = lam_d / denom
                mu = prior.mean + nu @ back.T
                # E[mu mu^T] (about 0) summed with the weights g
                cov_nu = back @ ((g[:, None] * var).sum(axis=0)[:, None] * back.T)
                e_n += g.sum()
                s_mu += g @ mu
                s_mumu += (mu * g[:, None]).T @ mu + cov_nu
                # within: sum_b (y_b - mu)(y_b - mu)^T = sum y y^T - 2 L ybar mu^T + L E[mu mu^T]
                gl = g * length
                cross = (ybar * gl[:, None]).T @ mu
                v_sum = (gl[:, None] * var).sum(axis=0)
                mm = (mu * gl[:, None]).T @ mu + back @ (v_sum[:, None] * back.T)
                s_within += z.T @ z - cross - cross.T + mm
                ll = np.log(length)
                s_ll += float(g @ ll)
                s_ll2 += float(g @ ll**2)
            if not np.isfinite(total):
                raise ValueError("the change-point HSMM reached a non-finite likelihood")
            history.append(total)
            if len(history) > 1 and history[-1] - history[-2] < self.tol * n_bins:
                break
            if len(history) > int(self.n_iter):
                break
            m = s_mu / e_n
            between = (s_mumu - e_n * np.outer(m, m) + lam * np.eye(f)) / (e_n + lam)
            within = (w * s_within + lam * np.eye(f)) / (w * n_bins + lam)
            dmu = s_ll / e_n
            dsig = np.sqrt(max(s_ll2 / e_n - dmu**2, _DUR_SIGMA_FLOOR**2))
            prior = _Prior(m, between, within, dmu, dsig)
        return prior, history

    # --------------------------------------------------------- state I/O
    def _store(self, prior: _Prior) -> None:
        self.prior_mean_ = prior.mean
        self.between_ = prior.between
        self.within_ = prior.within
        self.dur_mu_ = np.array([prior.dur_mu])
        self.dur_sigma_ = np.array([prior.dur_sigma])

    def _model(self) -> _Prior:
        return _Prior(
            self.prior_mean_,
            self.between_,
            self.within_,
            float(self.dur_mu_[0]),
            float(self.dur_sigma_[0]),
        )

    def _decoded(self, X):
        prior = self._model()
        for x in X:
            z = self._features(x)
            if z is None:
                yield x, None, [0]
            else:
                bins, states = self._viterbi(prior, z, self.emission_weight_)
                yield x, bins, states

    def _predict_proba(self, X, dt):
        prior = self._model()
        out = []
        for x in X:
            prob = np.zeros(len(x))
            z = self._features(x)
            if z is not None:
                lat, _, gamma = self._posterior(prior, z, self.emission_weight_)
                p = np.bincount(lat.seg_start, weights=gamma, minlength=len(z) + 1)
                edges = np.arange(1, len(z)) * self.bin_samples_
                prob[edges] = np.clip(p[1 : len(z)], 0.0, 1.0)
            out.append(prob)
        return out
