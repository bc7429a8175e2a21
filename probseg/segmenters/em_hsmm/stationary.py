"""An HSMM whose segments are stationary: activities rather than strokes.

The ProMP emission of :class:`~probseg.segmenters.em_hsmm.EMHSMMSegmenter`
describes a segment as one stroke whose shape is stretched over its
duration. Many labelled recordings cut at changes of *activity* instead: a
person jogs, then squats; a robot wipes with a force, then lifts. Such a
segment repeats or holds a posture for as long as it lasts, and a stroke model
of its whole duration averages it away. :class:`StationaryHSMMSegmenter` keeps
the hidden semi-Markov chain, the log-normal durations and the exact
forward-backward of :mod:`.lattice`, and gives each state a stationary
Gaussian over short windows of the signal:

* the recording is cut into bins of ``bin_s`` seconds (``bin_samples``
  samples); the features of a bin are the mean of the Gaussian-smoothed
  signal over it and ``log`` of its mean absolute velocity per channel (how
  much each channel moves), standardised over the training data; with
  ``standardise="recording"`` every recording's columns are first centred
  and scaled by its own mean and spread (:func:`per_recording`), so that a
  sensor's offset or gain that differs between recordings is not read as
  a different activity;
* state ``k`` scores a bin ``y`` by ``w log N(y | m_k, S_k)`` with a full
  covariance ``S_k``, shrunk toward the identity by ``cov_prior_strength``
  pseudo-bins; the weight ``w`` (``emission_weight``) tempers the bins, which
  are not independent draws (neighbouring bins of one activity are
  correlated), against the duration and transition terms;
* a segment of bins ``[i, j)`` with state ``k`` scores
  ``w sum_{i <= b < j} log N(y_b | m_k, S_k) + log LogNormal(j - i | d_k, s_k)``;
  every bin edge is a candidate cut, so the lattice is the regular grid of
  the bins (a segment spans at most ``max_duration`` bins).

Fitting
-------
``init="labels"`` (semi-supervised, the default when labels are given): one
state per training label, its Gaussian and duration law estimated from the
labelled segments, the transitions counted from the label sequences (a
Dirichlet(1) prior); the states keep the labels. With ``refine=True``,
``n_iter`` EM iterations on the training recordings follow (exact segment
posteriors, weighted M-step).

``init="kmeans"`` (unsupervised): k-means of the training bins gives the
starting states (the best of five runs, each bin's label then replaced
by the most frequent one within ``min_duration`` bins around it, so that the
starting segments are not single bins), EM refines them; without ``n_states``
the number of states is chosen by BIC, trying ``2, 3, ...`` up to
``max_states`` and stopping once two sizes in a row score below the best.

``emission_weight="auto"``: with labelled training data of at least two
trajectories, ``w`` is chosen from ``WEIGHT_GRID`` by leave-one-trajectory-out
over the training trajectories (the start from labels of the others, Viterbi
boundaries of the held-out one, the highest summed F at ``margin_s``; ties go
to the weight nearest ``UNSUPERVISED_WEIGHT``); otherwise ``UNSUPERVISED_WEIGHT``.

Prediction is the Viterbi segmentation; ``predict_proba`` is the exact
posterior probability that a segment starts at a bin edge.
"""

from __future__ import annotations

import itertools

import numpy as np
from scipy.ndimage import gaussian_filter1d

from ...metrics import f_score
from ..base import Segmenter
from .em import kmeans
from .lattice import Lattice
from .supervision import drop_rare_labels

__all__ = [
    "STANDARDISE",
    "StationaryHSMMSegmenter",
    "WEIGHT_GRID",
    "UNSUPERVISED_WEIGHT",
    "bin_features",
    "per_recording",
]

#: the ``standardise`` settings: the training set's statistics, or each recording's own
STANDARDISE = ("set", "recording")

#: tempering weights tried by ``emission_weight="auto"`` (increasing)
WEIGHT_GRID = (0.01, 0.03, 0.1, 0.3, 1.0)
#: the weight without labels to choose it on
UNSUPERVISED_WEIGHT = 0.1
_VEL_FLOOR = 1e-3  # fraction of a channel's velocity scale added before the log
_DUR_SIGMA_FLOOR = 0.3  # lowest log-duration spread (log units)
#: shortest unsupervised segment in bins (0.5 s at the default bins): the
#: brief movement between two activities is not an activity of its own
_UNSUPERVISED_MIN_BINS = 5


def per_recording(x: np.ndarray) -> np.ndarray:
    """``x`` (T, D) with every column centred and scaled by its own mean and spread.

    A column that does not vary (spread at most ``1e-12`` times its level) is
    only centred.
    """
    x = np.asarray(x, dtype=np.float64)
    mean = x.mean(axis=0)
    sd = x.std(axis=0)
    flat = sd <= 1e-12 * (np.abs(mean) + 1.0)
    return (x - mean) / np.where(flat, 1.0, sd)


def _smooth(x: np.ndarray, step: int) -> np.ndarray:
    """The Gaussian smoothing of the features (sigma ``max(step / 2, 1)`` samples)."""
    return gaussian_filter1d(x, sigma=max(step / 2.0, 1.0), axis=0, mode="nearest")


def bin_features(x: np.ndarray, step: int, vel_scale: np.ndarray | None = None) -> np.ndarray:
    """Features of the bins of ``step`` samples of one recording, shape (T // step, 2 D).

    The mean of the Gaussian-smoothed signal (sigma ``max(step / 2, 1)``
    samples) over each bin, then ``log(mean |velocity| + floor)`` per
    channel, ``floor`` being ``1e-3`` times ``vel_scale`` (the channels'
    velocity scale, by default this recording's standard deviation of it).
    A last partial bin is dropped.
    """
    n = x.shape[0] // step
    sm = _smooth(x, step)
    vel = np.abs(np.gradient(sm, axis=0))
    if vel_scale is None:
        vel_scale = vel.std(axis=0)
    pos = sm[: n * step].reshape(n, step, -1).mean(axis=1)
    v = vel[: n * step].reshape(n, step, -1).mean(axis=1)
    return np.concatenate([pos, np.log(v + _VEL_FLOOR * vel_scale + 1e-12)], axis=1)


def grid_lattice(n: int, min_bins: int, max_bins: int) -> Lattice:
    """The lattice whose nodes are every bin edge ``0 .. n``, built without loops.

    A segment spans ``min_bins .. max_bins`` bins (both clipped to ``n``), as
    :func:`~probseg.segmenters.em_hsmm.lattice.build_lattice` would give with
    every edge a candidate; the segments are numbered by end node, then span.
    Where no sequence of allowed spans reaches ``n``, every span up to
    ``max_bins`` is allowed.
    """
    hi = max(1, min(int(max_bins), n))
    lo = max(1, min(int(min_bins), n))
    if lo > hi:
        lo = hi
    # n is a sum of spans in [lo, hi] iff k lo <= n <= k hi for some k; if it
    # is not, every span up to hi is allowed (as build_lattice does)
    if not any(k * lo <= n <= k * hi for k in range(1, n // lo + 1)):
        lo = 1
    j = np.arange(n + 1)[:, None]
    s = np.arange(hi)[None, :]
    ok = (s + 1 >= lo) & (j - s - 1 >= 0)
    seg_index = np.full((n + 1, hi), -1, dtype=np.int64)
    seg_index[ok] = np.arange(int(ok.sum()))
    jj, ss = np.nonzero(ok)
    return Lattice(
        nodes=[np.arange(n + 1, dtype=np.int64)],
        n_last=np.array([n], dtype=np.int64),
        seg_index=seg_index[None],
        seg_traj=np.zeros(len(jj), dtype=np.int64),
        seg_start=(jj - ss - 1).astype(np.int64),
        seg_end=jj.astype(np.int64),
        min_duration=lo,
        max_duration=hi,
    )


def _best_kmeans(z: np.ndarray, k: int, rng: np.random.Generator, n_init: int = 5) -> np.ndarray:
    """Labels of the best (least within-cluster squares) of ``n_init`` k-means runs."""
    best, best_cost = None, np.inf
    for _ in range(n_init):
        lab = kmeans(z, k, rng)
        cost = 0.0
        for j in range(k):
            part = z[lab == j]
            if len(part):
                cost += float(np.sum((part - part.mean(axis=0)) ** 2))
        if cost < best_cost:
            best, best_cost = lab, cost
    return best


def _smoothed(lab: np.ndarray, lengths: list[int], window: int, k: int) -> np.ndarray:
    """The most frequent label in a centred window of bins, per trajectory (a mode filter)."""
    out = []
    half = window // 2
    for part in np.split(lab, np.cumsum(lengths)[:-1]):
        one_hot = np.eye(k)[part]
        c = np.vstack([np.zeros((1, k)), np.cumsum(one_hot, axis=0)])
        idx = np.arange(len(part))
        lo, hi = np.maximum(idx - half, 0), np.minimum(idx + half + 1, len(part))
        out.append(np.argmax(c[hi] - c[lo], axis=1))
    return np.concatenate(out)


def _scatter(index: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    """``out[i] = sum of values[index == i]`` for (m, K) values: (n, K)."""
    return np.stack(
        [np.bincount(index, weights=values[:, k], minlength=n) for k in range(values.shape[1])],
        axis=1,
    )


def _log_normal_duration(lengths: np.ndarray, mu: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """``log LogNormal(L | mu_k, sigma_k)`` of lengths (n,) under every state: (n, K)."""
    ll = np.log(lengths)[:, None]
    return -0.5 * ((ll - mu) / sigma) ** 2 - ll - np.log(sigma) - 0.5 * np.log(2 * np.pi)


class _Model:
    """The learned parameters; arrays only, so that they save without pickle."""

    def __init__(self, means, covs, dur_mu, dur_sigma, log_pi, log_a):
        self.means = np.asarray(means, dtype=np.float64)
        self.covs = np.asarray(covs, dtype=np.float64)
        self.dur_mu = np.asarray(dur_mu, dtype=np.float64)
        self.dur_sigma = np.asarray(dur_sigma, dtype=np.float64)
        self.log_pi = np.asarray(log_pi, dtype=np.float64)
        self.log_a = np.asarray(log_a, dtype=np.float64)

    @property
    def k(self) -> int:
        return len(self.means)

    def bin_log_density(self, z: np.ndarray) -> np.ndarray:
        """``log N(z_b | m_k, S_k)`` of standardised bins (n, F): (n, K)."""
        n, f = z.shape
        out = np.empty((n, self.k))
        for k in range(self.k):
            chol = np.linalg.cholesky(self.covs[k])
            r = np.linalg.solve(chol, (z - self.means[k]).T)
            logdet = 2.0 * np.sum(np.log(np.diag(chol)))
            out[:, k] = -0.5 * (np.sum(r * r, axis=0) + logdet + f * np.log(2 * np.pi))
        return out

    def n_parameters(self, diagonal: bool = False) -> int:
        """Free parameters: means, covariances, durations, first state, transitions."""
        k, f = self.means.shape
        cov = f if diagonal else f * (f + 1) // 2
        return k * (f + cov + 2) + (k - 1) + k * (k - 2 if k > 2 else 0)


class StationaryHSMMSegmenter(Segmenter):
    """Hidden semi-Markov segmentation with stationary Gaussian states (module docstring).

    Parameters
    ----------
    init : {"auto", "labels", "kmeans"}
        ``"labels"``: semi-supervised, one state per training label;
        ``"kmeans"``: unsupervised; ``"auto"``: labels when the fit gets them.
    n_states : int, optional
        Number of states of the unsupervised fit (None: chosen by BIC, see
        the module docstring).
    max_states : int
        Largest number of states the BIC search tries.
    bin_s, bin_samples : float, int, optional
        Bin width (samples win over seconds). Without ``dt`` and without
        ``bin_samples``: a twentieth of the median labelled segment, or a
        hundredth of the shortest training trajectory.
    emission_weight : float or "auto"
        Tempering of the bins' log-densities (see the module docstring).
    margin_s, margin_samples : float, int, optional
        Tolerance of the F-score that ``emission_weight="auto"`` maximises
        (default 0.25 s; without ``dt``, 2 % of the median labelled segment).
    min_duration_s, max_duration_s : float, optional
        Segment durations allowed at prediction; None: a third of the
        shortest and twice the longest labelled segment, or (unsupervised)
        five bins and half the longest training trajectory.
    n_iter : int
        EM iterations after the start (0: the start itself).
    refine : bool
        Also run EM after the start from labels. Off by default: the labelled
        segmentation is the complete data of the training recordings, its
        estimate is exact, and EM from it on the same recordings can only
        trade the labels for likelihood.
    tol : float
        EM stops when the objective grows by less than ``tol`` per bin.
    cov_prior_strength : float
        Pseudo-bins of the covariance prior (shrinkage toward the identity
        in the standardised features).
    covariance : {"full", "diagonal"}
        Each state's covariance over the features: every entry (default), or
        the variances only (fewer parameters for the BIC to count).
    standardise : {"set", "recording"}
        ``"set"`` (default): the features are standardised with the training
        data's statistics only. ``"recording"``: every recording (in training
        and at prediction) is first centred and scaled column by column by its
        own statistics (:func:`per_recording`): levels that shift between
        recordings (a force sensor's bias, an orientation) no longer separate
        states, at the price of the absolute levels.
    seed : int
        Seed of the k-means starts.
    """

    has_proba = True
    has_labels = True
    min_length = 4
    default_view = "cartesian"
    fit_rate = "data"

    def __init__(
        self,
        init: str = "auto",
        n_states: int | None = None,
        max_states: int = 12,
        bin_s: float = 0.1,
        bin_samples: int | None = None,
        emission_weight: float | str = "auto",
        margin_s: float | None = 0.25,
        margin_samples: int | None = None,
        min_duration_s: float | None = None,
        max_duration_s: float | None = None,
        n_iter: int = 20,
        refine: bool = False,
        tol: float = 1e-5,
        cov_prior_strength: float = 5.0,
        covariance: str = "full",
        standardise: str = "set",
        seed: int = 0,
    ):
        self.init = init
        self.n_states = n_states
        self.max_states = max_states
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
        self.covariance = covariance
        self.standardise = standardise
        self.seed = seed

    @classmethod
    def _get_test_params(cls) -> dict:
        return {"n_iter": 3, "max_states": 4, "emission_weight": 0.3}

    # ------------------------------------------------------------ checks
    def _check_settings(self) -> None:
        if self.init not in ("auto", "labels", "kmeans"):
            raise ValueError(f"init must be 'auto', 'labels' or 'kmeans'; got {self.init!r}")
        if self.n_states is not None and int(self.n_states) < 1:
            raise ValueError(f"n_states must be >= 1 or None; got {self.n_states!r}")
        if int(self.max_states) < 2:
            raise ValueError(f"max_states must be >= 2; got {self.max_states!r}")
        if self.covariance not in ("full", "diagonal"):
            raise ValueError(f"covariance must be 'full' or 'diagonal'; got {self.covariance!r}")
        self._check_shared_settings()

    def _check_shared_settings(self) -> None:
        """The checks of the settings this class shares with its subclasses."""
        w = self.emission_weight
        if not (w == "auto" or (isinstance(w, int | float) and np.isfinite(w) and w > 0)):
            raise ValueError(f"emission_weight must be 'auto' or a number > 0; got {w!r}")
        if int(self.n_iter) < 0:
            raise ValueError(f"n_iter must be >= 0; got {self.n_iter!r}")
        if not self.cov_prior_strength > 0:
            raise ValueError(f"cov_prior_strength must be > 0; got {self.cov_prior_strength!r}")
        if self.standardise not in STANDARDISE:
            raise ValueError(f"standardise must be one of {STANDARDISE}; got {self.standardise!r}")

    def _bin(self, X, boundaries, dt) -> int:
        if self.bin_samples is not None:
            b = int(self.bin_samples)
            if b < 1:
                raise ValueError(f"bin_samples must be >= 1; got {self.bin_samples!r}")
            return b
        if dt is not None:
            return max(1, int(round(float(self.bin_s) / dt)))
        if boundaries is not None:
            lens = np.concatenate(
                [
                    np.diff(np.concatenate([[0], b, [len(x)]]))
                    for x, b in zip(X, boundaries, strict=True)
                ]
            )
            return max(1, int(np.median(lens) // 20))
        return max(1, min(len(x) for x in X) // 100)

    # --------------------------------------------------------------- fit
    def _fit(self, X, boundaries, labels, dt) -> None:
        self._check_settings()
        use_labels = self.init == "labels" or (self.init == "auto" and boundaries is not None)
        if use_labels and boundaries is None:
            raise ValueError("init='labels' needs training boundaries (and labels)")
        if use_labels and labels is None:
            labels = [["segment"] * (len(b) + 1) for b in boundaries]
        Z, segs = self._training_bins(X, boundaries if use_labels else None, dt, "stationary")
        if use_labels:
            segs, labels, names, self.dropped_labels_ = drop_rare_labels(segs, labels)
            self._set_limits([e - s for ss in segs for s, e in ss], Z, dt)
            weight = self._choose_weight(X, boundaries, labels, Z, segs, names, dt)
            model = self._from_labels(Z, segs, labels, names)
            self.state_names_ = names
        else:
            self._set_limits(None, Z, dt)
            weight = (
                UNSUPERVISED_WEIGHT
                if self.emission_weight == "auto"
                else float(self.emission_weight)
            )
            model = None
        self.emission_weight_ = float(weight)
        if use_labels:
            if self.refine:
                model, self.history_ = self._em(model, Z)
            else:
                self.history_ = []
            self.n_primitives_ = model.k
        else:
            model, self.history_, self.bic_ = self._unsupervised(Z)
            self.n_primitives_ = model.k
            self.state_names_ = [f"state{k}" for k in range(model.k)]
        self._store(model)

    def _training_bins(self, X, boundaries, dt, what: str):
        """The standardised bin features of the training data, and its labelled segments in bins.

        Sets ``bin_samples_``, ``vel_scale_``, ``feat_mean_`` and
        ``feat_scale_``; ``segs`` is None without ``boundaries``.
        """
        step = self._bin(X, boundaries, dt)
        X = [self._standardised(x) for x in X]
        for i, x in enumerate(X):
            if len(x) < 2 * step:
                raise ValueError(
                    f"X[{i}] has {len(x)} samples; the {what} HSMM needs at least two "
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
        if boundaries is None:
            return Z, None
        segs = [
            self._bin_segments(b, len(x), len(z)) for x, b, z in zip(X, boundaries, Z, strict=True)
        ]
        return Z, segs

    def _bin_segments(self, b, t: int, n: int) -> list[tuple[int, int]]:
        """Labelled segments in bins: edges rounded to the nearest bin edge, empty ones dropped."""
        edges = np.concatenate([[0], np.rint(np.asarray(b) / self.bin_samples_), [n]])
        edges = np.clip(edges.astype(np.int64), 0, n)
        return [(int(s), int(e)) for s, e in zip(edges[:-1], edges[1:], strict=True)]

    def _set_limits(self, lengths, Z, dt) -> None:
        longest = max(len(z) for z in Z)
        pos = [v for v in lengths if v > 0] if lengths is not None else []
        if pos:
            lo, hi = max(1, int(min(pos) // 3)), int(np.ceil(2 * max(pos)))
        else:
            lo, hi = _UNSUPERVISED_MIN_BINS, max(_UNSUPERVISED_MIN_BINS, longest // 2)
        for name in ("min_duration_s", "max_duration_s"):
            if getattr(self, name) is not None and dt is None:
                raise ValueError(f"{name} needs the data's dt (fit(..., dt=...))")
        if self.min_duration_s is not None and dt is not None:
            lo = max(1, int(round(self.min_duration_s / dt / self.bin_samples_)))
        if self.max_duration_s is not None and dt is not None:
            hi = max(lo, int(round(self.max_duration_s / dt / self.bin_samples_)))
        self.min_bins_ = int(lo)
        self.max_bins_ = int(max(hi, lo))

    def _from_labels(self, Z, segs, labels, names) -> _Model:
        """The start of the semi-supervised fit: every state from its labelled segments."""
        idx = {lab: i for i, lab in enumerate(names)}
        states = [[idx[lab] for lab in labs] for labs in labels]
        return self._from_segmentation(Z, segs, states, len(names))

    def _from_segmentation(self, Z, segs, states, k: int) -> _Model:
        """The model of a hard segmentation: ``segs[n]`` bin ranges with ``states[n]`` states."""
        f = Z[0].shape[1]
        occ = [np.zeros((len(z), k)) for z in Z]
        lengths, resp = [], []
        first = np.zeros(k)
        trans = np.zeros((k, k))
        for o, ss, st in zip(occ, segs, states, strict=True):
            prev = None
            for (s, e), j in zip(ss, st, strict=True):
                if e > s:
                    o[s:e, j] = 1.0
                    lengths.append(e - s)
                    r = np.zeros(k)
                    r[j] = 1.0
                    resp.append(r)
                if prev is None:
                    first[j] += 1
                elif prev != j:
                    trans[prev, j] += 1
                prev = j
        return self._m_step(Z, occ, np.array(lengths, float), np.array(resp), first, trans, f)

    def _m_step(self, Z, occ, lengths, resp, first, trans, f) -> _Model:
        """MAP update from bin occupancies, segment lengths with their state posteriors, counts."""
        k = occ[0].shape[1]
        lam = float(self.cov_prior_strength)
        allz = np.concatenate(Z)
        allo = np.concatenate(occ)
        means, covs = np.zeros((k, f)), np.zeros((k, f, f))
        for j in range(k):
            w = allo[:, j]
            n = w.sum()
            m = (w @ allz) / n if n > 1e-9 else np.zeros(f)
            d = allz - m
            s = (d * w[:, None]).T @ d
            means[j] = m
            if self.covariance == "diagonal":
                s = np.diag(np.diag(s))
            covs[j] = (s + lam * np.eye(f)) / (n + lam)
        ll = np.log(lengths)
        wsum = resp.sum(axis=0)
        mu = np.where(wsum > 1e-9, (resp * ll[:, None]).sum(0) / np.maximum(wsum, 1e-12), ll.mean())
        var = (resp * (ll[:, None] - mu) ** 2).sum(0) / np.maximum(wsum, 1e-12)
        # a weak prior: one pseudo-segment at the pooled spread
        pooled = max(float(ll.var()), _DUR_SIGMA_FLOOR**2)
        sigma = np.sqrt((wsum * var + pooled) / (wsum + 1.0))
        sigma = np.maximum(sigma, _DUR_SIGMA_FLOOR)
        pi = (first + 1.0) / (first + 1.0).sum()
        a = trans + 1.0
        if k > 1:
            np.fill_diagonal(a, 0.0)
        a = a / a.sum(axis=1, keepdims=True)
        with np.errstate(divide="ignore"):
            log_a = np.log(a) if k > 1 else np.zeros((1, 1))
        return _Model(means, covs, mu, sigma, np.log(pi), log_a)

    # -------------------------------------------------------- inference
    def _lattice(self, n: int) -> Lattice:
        """The lattice of the regular grid of ``n`` bins (cached per length)."""
        cache = self.__dict__.setdefault("_lattices", {})
        key = (int(n), self.min_bins_, self.max_bins_)
        if key not in cache:
            if len(cache) > 16:
                cache.clear()
            cache[key] = grid_lattice(*key)
        return cache[key]

    def _scores(self, model: _Model, z: np.ndarray, lat, weight: float) -> np.ndarray:
        dens = weight * model.bin_log_density(z)
        c = np.vstack([np.zeros((1, model.k)), np.cumsum(dens, axis=0)])
        emit = c[lat.seg_end] - c[lat.seg_start]
        return emit + _log_normal_duration(
            lat.seg_length.astype(float), model.dur_mu, model.dur_sigma
        )

    def _posterior(self, model, z, weight):
        lat = self._lattice(len(z))
        sc = self._scores(model, z, lat, weight)
        log_z, gamma, first, xi = lat.forward_backward(sc, model.log_pi, model.log_a)
        return lat, float(log_z[0]), gamma, first, xi

    def _em(self, model: _Model, Z, weight: float | None = None):
        weight = self.emission_weight_ if weight is None else weight
        history = []
        f = Z[0].shape[1]
        for _ in range(int(self.n_iter)):
            occ, lengths, resp = [], [], []
            first = np.zeros(model.k)
            xi = np.zeros((model.k, model.k))
            total = 0.0
            for z in Z:
                lat, lz, gamma, fi, x = self._posterior(model, z, weight)
                total += lz
                d = _scatter(lat.seg_start, gamma, len(z) + 1) - _scatter(
                    lat.seg_end, gamma, len(z) + 1
                )
                occ.append(np.cumsum(d, axis=0)[:-1])
                keep = gamma.sum(axis=1) > 1e-8
                lengths.append(lat.seg_length[keep].astype(float))
                resp.append(gamma[keep])
                first += fi
                xi += x
            history.append(total)
            if not np.isfinite(total):
                raise ValueError("the stationary HSMM reached a non-finite likelihood")
            n_bins = sum(len(z) for z in Z)
            if len(history) > 1 and history[-1] - history[-2] < self.tol * n_bins:
                break
            model = self._m_step(
                Z, occ, np.concatenate(lengths), np.concatenate(resp), first, xi, f
            )
        return model, history

    def _viterbi(self, model: _Model, z: np.ndarray, weight: float):
        lat = self._lattice(len(z))
        sc = self._scores(model, z, lat, weight)
        paths, _ = lat.viterbi(sc, model.log_pi, model.log_a)
        path = paths[0]
        bins = lat.boundaries(path)
        return bins, [lab for _, lab in path]

    # ----------------------------------------------------- weight choice
    def _margin(self, segs, dt) -> int:
        if self.margin_samples is not None:
            return int(self.margin_samples)
        if dt is not None and self.margin_s is not None:
            return max(1, int(round(self.margin_s / dt)))
        lens = [(e - s) * self.bin_samples_ for ss in segs for s, e in ss]
        return max(1, int(round(0.02 * np.median(lens))))

    def _weight_cv_scores(self, X, boundaries, labels, Z, segs, names, dt, grid) -> np.ndarray:
        """Summed held-out F of every weight of ``grid`` over the folds of :meth:`_weight_folds`."""
        margin = self._margin(segs, dt)
        scores = np.zeros(len(grid))
        for held in self._weight_folds(len(X)):
            rest = [j for j in range(len(X)) if j not in held]
            model = self._from_labels(
                [Z[j] for j in rest], [segs[j] for j in rest], [labels[j] for j in rest], names
            )
            for i in held:
                for g, w in enumerate(grid):
                    bins, _ = self._viterbi(model, Z[i], w)
                    pred = self._to_samples(bins, len(X[i]))
                    scores[g] += self._f_of(boundaries[i], pred, margin)
        return scores

    def _choose_weight(self, X, boundaries, labels, Z, segs, names, dt) -> float:
        if self.emission_weight != "auto":
            return float(self.emission_weight)
        if len(X) < 2:
            return UNSUPERVISED_WEIGHT
        scores = self._weight_cv_scores(X, boundaries, labels, Z, segs, names, dt, WEIGHT_GRID)
        self.weight_scores_ = [float(s) for s in scores]
        best = np.flatnonzero(scores >= scores.max() - 1e-12)
        # ties go to the weight nearest the fixed one (in log)
        near = np.abs(np.log(np.asarray(WEIGHT_GRID)[best] / UNSUPERVISED_WEIGHT))
        return float(WEIGHT_GRID[int(best[np.argmin(near)])])

    @staticmethod
    def _weight_folds(n: int) -> list[list[int]]:
        """The held-out trajectories of each fold of the weight choice: one each."""
        return [[i] for i in range(n)]

    @staticmethod
    def _f_of(true, pred, margin) -> float:
        """F of one trajectory (summed over held-out trajectories as the criterion)."""
        return float(f_score([np.asarray(true)], [pred], margin=int(margin)).f)

    def _to_samples(self, bins, t: int) -> np.ndarray:
        b = np.asarray(bins, dtype=np.int64) * self.bin_samples_
        return np.unique(b[(b > 0) & (b < t)])

    # ------------------------------------------------------ unsupervised
    def _unsupervised(self, Z):
        rng = np.random.default_rng(self.seed)
        allz = np.concatenate(Z)
        sizes = (
            [int(self.n_states)]
            if self.n_states is not None
            else range(2, int(self.max_states) + 1)
        )
        best = None
        n_eff = max(2.0, self.emission_weight_ * len(allz))
        for k in sizes:
            lab = _smoothed(
                _best_kmeans(allz, k, rng), [len(z) for z in Z], 2 * self.min_bins_ + 1, k
            )
            segs, states = [], []
            for z_lab in np.split(lab, np.cumsum([len(z) for z in Z])[:-1]):
                edges = np.concatenate([[0], np.flatnonzero(np.diff(z_lab)) + 1, [len(z_lab)]])
                segs.append(list(itertools.pairwise(edges.tolist())))
                states.append(z_lab[edges[:-1]].tolist())
            model = self._from_segmentation(Z, segs, states, k)
            model, hist = self._em(model, Z)
            if hist:
                loglik = hist[-1]
            else:
                loglik = sum(self._posterior(model, z, self.emission_weight_)[1] for z in Z)
            n_par = model.n_parameters(diagonal=self.covariance == "diagonal")
            bic = loglik - 0.5 * n_par * np.log(n_eff)
            if best is None or bic > best[2]:
                best = (model, hist, float(bic))
                worse = 0
            else:
                worse += 1
                if worse >= 2:  # two larger sizes in a row lowered the BIC
                    break
        return best

    # --------------------------------------------------------- state I/O
    def _store(self, model: _Model) -> None:
        self.means_ = model.means
        self.covs_ = model.covs
        self.dur_mu_ = model.dur_mu
        self.dur_sigma_ = model.dur_sigma
        self.log_pi_ = model.log_pi
        self.log_a_ = model.log_a

    def _model(self) -> _Model:
        return _Model(
            self.means_, self.covs_, self.dur_mu_, self.dur_sigma_, self.log_pi_, self.log_a_
        )

    def _standardised(self, x: np.ndarray) -> np.ndarray:
        """``x``, or with ``standardise="recording"`` its :func:`per_recording` version."""
        return per_recording(x) if self.standardise == "recording" else x

    def _features(self, x: np.ndarray) -> np.ndarray | None:
        """Standardised bin features; None for a trajectory shorter than two bins."""
        if len(x) < 2 * self.bin_samples_:
            return None
        x = self._standardised(x)
        return (
            bin_features(x, self.bin_samples_, self.vel_scale_) - self.feat_mean_
        ) / self.feat_scale_

    # ---------------------------------------------------------- predict
    # A trajectory shorter than two bins has no interior bin edge: it is one
    # segment (no boundary, probability 0 everywhere, the most probable
    # first state as its label).
    def _decoded(self, X):
        """``(x, bins, states)`` of every trajectory: its Viterbi boundaries in bins and states."""
        model = self._model()
        for x in X:
            z = self._features(x)
            if z is None:
                yield x, None, [int(np.argmax(model.log_pi))]
            else:
                bins, states = self._viterbi(model, z, self.emission_weight_)
                yield x, bins, states

    def _predict(self, X, dt):
        return [
            np.zeros(0, dtype=np.int64) if bins is None else self._to_samples(bins, len(x))
            for x, bins, _ in self._decoded(X)
        ]

    def _predict_labels(self, X, dt):
        return [[self.state_names_[k] for k in states] for _, _, states in self._decoded(X)]

    def to_library(self, X, dt=None, **kwargs):
        """A ProMP library of this model's segmentation of ``X``: a primitive per state.

        The fitted model cuts the demonstrations ``X`` (a RecordingSet or a
        list of arrays) and names every segment by its state; each state's
        ProMP is fitted to its segments by ridge regression. Settings
        (``space``, ``dof_names``, ``robot``, ``n_basis``, ``min_demos`` and
        those of :class:`~probseg.library.PrimitiveLibrary`) and errors:
        :func:`.segment_library.segmentation_library`.
        """
        from .segment_library import segmentation_library

        return segmentation_library(self, X, dt, **kwargs)

    def _predict_proba(self, X, dt):
        model = self._model()
        out = []
        for x in X:
            prob = np.zeros(len(x))
            z = self._features(x)
            if z is not None:
                lat, _, gamma, _, _ = self._posterior(model, z, self.emission_weight_)
                p = np.bincount(lat.seg_start, weights=gamma.sum(axis=1), minlength=len(z) + 1)
                edges = np.arange(1, len(z)) * self.bin_samples_
                prob[edges] = np.clip(p[1 : len(z)], 0.0, 1.0)
            out.append(prob)
        return out
