"""``EMHSMMSegmenter``: the Lioutikov-style EM library learner behind the Segmenter interface."""

from __future__ import annotations

import json
import warnings

import numpy as np

from probseg.promp import ProMP
from probseg.segmenters.base import Segmenter

from . import em, fitting, proposal_start, search, supervision, working
from .candidates import CandidateSources, parse_sources, read_proposal, sources_of
from .lattice import Lattice, build_lattice
from .scoring import SegmentStats

__all__ = ["EMHSMMSegmenter"]

#: the largest duration (samples) meaning "unlimited"
_NO_LIMIT = 10**9


class EMHSMMSegmenter(Segmenter):
    """Unsupervised segmentation by learning a ProMP library with EM (after Lioutikov et al.).

    The model (see :mod:`probseg.segmenters.em_hsmm`): a trajectory is a sequence of
    segments; each picks a primitive (first-primitive probabilities and a
    transition matrix, a hidden semi-Markov model), a log-normal duration of
    that primitive, and its samples from the primitive's ProMP over the
    segment's phase. Segment boundaries are restricted to candidate cut points
    (speed minima), which makes the E-step exact. ``fit`` needs no
    boundaries (given ones are ignored) and chooses the number of primitives
    itself unless ``n_primitives`` is set. ``predict`` gives the most
    probable (Viterbi) segmentation, ``predict_labels`` its primitives
    (``"p0"``, ``"p1"``, ... in decreasing order of use in the training data),
    and :meth:`to_library` exports the learned library.

    Parameters
    ----------
    n_primitives : int, optional
        Fixed number of primitives (EM at that ``K``). None (default): chosen
        by the model, see :mod:`probseg.segmenters.em_hsmm.search`. Restarts (and
        ``n_basis`` values) are compared by BIC.
    init_primitives : int
        Size of the over-complete initial library (model selection only).
    init_trajectories : int
        At most this many training trajectories feed the initial clustering.
    n_basis : int or sequence of int
        Basis functions per DoF of every ProMP; a sequence is a grid from
        which the model picks by BIC (see ``basis_search``).
        The resolution matters: with many basis functions, simple neighbouring
        primitives can merge into one; with few, complex primitives split at
        their pauses. The default lets the data choose between 10 and 15.
    min_duration_s, min_duration_samples : float, int
        Shortest segment (samples win over seconds).
    max_duration_s, max_duration_samples : float, int, optional
        Longest segment (None: unlimited, then cut down to the learned
        primitives' durations during the fit).
    max_span : int
        A segment spans at most this many candidate gaps.
    candidate_threshold : float
        Speed minima up to this fraction of the trajectory's speed scale are
        candidates (generous: a superset of the boundaries is wanted).
    candidate_spacing_s, candidate_spacing_samples : float, int
        Minimum distance between candidates.
    smooth_s, smooth_samples : float
        Gaussian smoothing of the velocity for the candidates.
    max_candidates : int
        Cap on the candidates per trajectory.
    crossings : bool
        Add the zero-velocity crossings of single DoFs to the candidates.
    candidate_columns : int, optional
        Only the first this many columns give the candidates (their speed
        and crossings), e.g. 3 for Cartesian positions followed by a measured
        force, whose noise would otherwise set the speed minima; the ProMPs
        still model every column. None: all columns.
    candidates : str or list
        Source of the cuts (:mod:`.candidates`): ``"speed"`` (default),
        ``"kinematic"`` (also acceleration and direction extrema: blended
        boundaries), ``"grid"``, the path of a saved model file with
        ``predict_proba`` (its boundary peaks; its bytes are kept in
        ``proposal_model_`` and saved with this model), or a list (the union:
        ``["speed", "model.npz"]`` is the hybrid). Dense sources need larger
        ``max_span`` and ``max_candidates``.
    proposal_threshold : float
        Lowest peak of the model file's boundary probability that is a candidate.
    init : {"kmeans", "labels", "proposal"}
        ``"kmeans"`` (default): unsupervised, given boundaries and labels are
        ignored. ``"labels"``: semi-supervised (:mod:`.supervision`), ``fit``
        needs boundaries and labels: one primitive per label, started from its
        labelled segments and refined by EM; the primitives keep the labels.
        ``"proposal"``: unsupervised, started from the segmentation that the
        model file of ``candidates`` (or ``"pretrained"``) predicts on the
        training trajectories (:mod:`.proposal_start`), then searched as with
        ``"kmeans"``; boundaries and labels are ignored.
    transitions : bool
        Learn a transition matrix (HSMM); False: every segment draws its
        primitive from one categorical distribution.
    bic_covariance : {"diagonal", "effective", "full"}
        How the BIC (:mod:`.search`) counts each primitive's weight
        covariance: its variances only (default), its entries weighted by
        the share of the primitive's expected segments against the prior's
        ``cov_prior_strength`` pseudo-segments (their degrees of freedom), or
        every entry. A larger count asks more evidence for each primitive.
    n_iter : int
        Cap on the EM iterations of one run (Pyro: rounds of 50 L-BFGS steps).
    tol : float
        Convergence: the objective grew by less than ``tol`` nats per sample.
    accelerate : bool
        Over-relaxed EM steps (``engine="closed_form"``) in the runs at a fixed
        number of primitives that end a fit (refinement on all trajectories,
        fixed ``n_primitives``, the start from labels); the search's runs take
        plain steps. The objective never decreases either way (:func:`.em.run_em`).
    n_restarts : int
        Random restarts (subsample and k-means seeds) per ``n_basis`` value:
        the best start (BIC) is searched further (with ``n_primitives``: the
        best of the EM runs is kept).
    move_iter, max_moves : int
        EM iterations per proposed move and cap on the proposals of the model
        selection.
    min_count : float
        Primitives explaining fewer expected segments are removed during the
        model selection.
    cov_prior_strength : float
        ``lambda``: pseudo-segments of the weight-covariance prior.
    cov_prior_scale : float
        Target weight variance of each DoF as a fraction of the DoF's variance
        in the training data.
    noise_floor : float
        Lower bound of the observation noise standard deviation as a fraction
        of each DoF's standard deviation.
    pseudocount : float
        Dirichlet pseudo-count of the first and transition probabilities
        (> 0 keeps every transition possible on new data).
    dur_std_floor : float
        Lower bound of the log-duration standard deviation.
    engine, duration, emission, device : str
        ``engine="pyro"`` fits the Pyro model (:mod:`.pyro_model`; ``duration``
        ``"lognormal"``, ``"gamma"``, ``"negbinomial"`` or a callable, ``emission``
        ``"gaussian"`` or ``"student_t"``) by MAP on ``device`` (:mod:`.pyro_fit`).
    view : str, optional
        View of a SegmentationDataset (default ``"cartesian"``); ``"joint"``
        learns in joint space.
    n_jobs : int
        Worker processes, one basis size each; the result is the same for
        any number.
    downsample : "auto" or int
        The working rate (:mod:`.working`): the model sees every
        ``downsample``-th sample; ``"auto"`` takes the scale of the movement,
        keeping at least 5 samples in the shortest allowed segment.
        Boundaries are reported at the full-rate candidate positions.
    search_trajectories : int, optional
        The model search runs on a random subsample of at most this many
        training trajectories; the chosen library is then refined by EM on all
        of them (:mod:`.fitting`). None: search on all.
    basis_search : {"smallest", "each"}
        With an ``n_basis`` grid and the model search: search the smallest
        basis size only and carry its model to the others (default), or
        search every size (:mod:`.fitting`).
    seed : int
        Seed of every random choice.

    Attributes
    ----------
    n_primitives_ : int
    n_basis_ : int
        The basis size chosen.
    mu_ : ndarray, shape (K, D * B)
        Mean weights of each primitive's ProMP (DoF-major).
    sigma_ : ndarray, shape (K, D * B, D * B)
        Weight covariances.
    noise_ : ndarray, shape (D,)
        Observation noise variance per DoF.
    log_pi_ : ndarray, shape (K,)
    log_a_ : ndarray, shape (K, K)
    dur_mean_, dur_std_ : ndarray, shape (K,)
        Log-normal durations in working samples (``working_dt_``).
    downsample_ : int
        The working grid's step; ``working_dt_ = downsample_ * dt``.
    counts_ : ndarray, shape (K,)
        Expected number of training segments of each primitive.
    history_ : list of float
        MAP objective of the final EM run (non-decreasing).
    log_likelihood_, objective_, bic_ : float
    converged_ : bool
    search_log_ : list of dict
        Every EM run of the fit (restart, move, K, log-likelihood, BIC, accepted).
    n_train_segments_ : float
        Expected number of segments in the training data.

    References
    ----------
    Lioutikov, Neumann, Maeda, Peters (2017). Learning movement primitive
    libraries through probabilistic segmentation. IJRR 36(8).
    min_duration_, max_duration_, spacing_ : int
        Segment durations in working samples, candidate spacing in samples at
        the training ``dt``; without a user limit, ``max_duration_`` is the longest duration
        the learned primitives support (mean + 4 standard deviations of the
        log-duration), which is then also used for prediction.
    smooth_ : float
    space_ : str
    dof_names_ : list of str or None
    label_names_ : list of str or None
        With ``init="labels"``: the name (training label) of every primitive.
    proposal_model_ : ndarray of uint8 or None
        Bytes of the candidates' model file (``proposal_sha256_``: their hash).
    """

    supervised = False
    has_labels = True
    has_proba = True
    min_length = 3

    def __init__(
        self,
        n_primitives: int | None = None,
        init_primitives: int = 100,
        init_trajectories: int = 100,
        n_basis: int | tuple = (10, 15),
        min_duration_s: float | None = 0.2,
        min_duration_samples: int | None = None,
        max_duration_s: float | None = None,
        max_duration_samples: int | None = None,
        max_span: int = 8,
        candidate_threshold: float = 0.3,
        candidate_spacing_s: float | None = 0.1,
        candidate_spacing_samples: int | None = None,
        smooth_s: float | None = 0.03,
        smooth_samples: float | None = None,
        max_candidates: int = 40,
        crossings: bool = False,
        candidate_columns: int | None = None,
        candidates: str | list = "speed",
        proposal_threshold: float = 0.05,
        init: str = "kmeans",
        transitions: bool = True,
        bic_covariance: str = "diagonal",
        n_iter: int = 100,
        tol: float = 1e-5,
        accelerate: bool = True,
        n_restarts: int = 3,
        move_iter: int = 6,
        max_moves: int = 30,
        min_count: float = 2.0,
        cov_prior_strength: float = 2.0,
        cov_prior_scale: float = 1e-3,
        noise_floor: float = 1e-2,
        pseudocount: float = 0.5,
        dur_std_floor: float = 0.02,
        engine: str = "closed_form",
        duration="lognormal",
        emission: str = "gaussian",
        device: str = "auto",
        view: str | None = None,
        n_jobs: int = 1,
        downsample="auto",
        search_trajectories: int | None = 60,
        basis_search: str = "smallest",
        seed: int = 0,
    ):
        self.n_primitives = n_primitives
        self.init_primitives = init_primitives
        self.init_trajectories = init_trajectories
        self.n_basis = n_basis
        self.min_duration_s = min_duration_s
        self.min_duration_samples = min_duration_samples
        self.max_duration_s = max_duration_s
        self.max_duration_samples = max_duration_samples
        self.max_span = max_span
        self.candidate_threshold = candidate_threshold
        self.candidate_spacing_s = candidate_spacing_s
        self.candidate_spacing_samples = candidate_spacing_samples
        self.smooth_s = smooth_s
        self.smooth_samples = smooth_samples
        self.max_candidates = max_candidates
        self.crossings = crossings
        self.candidate_columns = candidate_columns
        self.candidates = candidates
        self.proposal_threshold = proposal_threshold
        self.init = init
        self.transitions = transitions
        self.bic_covariance = bic_covariance
        self.n_iter = n_iter
        self.tol = tol
        self.accelerate = accelerate
        self.n_restarts = n_restarts
        self.move_iter = move_iter
        self.max_moves = max_moves
        self.min_count = min_count
        self.cov_prior_strength = cov_prior_strength
        self.cov_prior_scale = cov_prior_scale
        self.noise_floor = noise_floor
        self.pseudocount = pseudocount
        self.dur_std_floor = dur_std_floor
        self.engine, self.duration, self.emission = engine, duration, emission
        self.device = device
        self.view = view
        self.n_jobs = n_jobs
        self.downsample = downsample
        self.search_trajectories = search_trajectories
        self.basis_search = basis_search
        self.seed = seed

    @classmethod
    def _get_test_params(cls) -> dict:
        return {
            "init_primitives": 12,
            "init_trajectories": 10,
            "n_basis": 8,
            "max_span": 5,
            "n_iter": 4,
            "tol": 1e-2,
            "n_restarts": 1,
            "move_iter": 2,
            "max_moves": 2,
        }

    @classmethod
    def _get_recovery_params(cls) -> dict:
        return {
            "init_primitives": 20,
            "init_trajectories": 20,
            "n_basis": 10,
            "max_span": 6,
            "n_iter": 30,
            "n_restarts": 1,
            "move_iter": 4,
            "max_moves": 6,
        }

    # ---------------------------------------------------------- settings
    def _check_settings(self) -> None:
        def positive_int(name, low=1):
            v = getattr(self, name)
            if isinstance(v, bool) or int(v) != v or v < low:
                raise ValueError(f"{name} must be an integer >= {low}; got {v!r}")

        if self.n_primitives is not None:
            positive_int("n_primitives")
        for name in ("init_primitives", "init_trajectories", "max_span", "max_candidates"):
            positive_int(name)
        for name in ("n_iter", "move_iter", "max_moves"):
            positive_int(name, 0)
        positive_int("n_restarts")
        positive_int("n_jobs")
        working.check_downsample(self.downsample)
        if self.search_trajectories is not None:
            positive_int("search_trajectories", 2)
        if not isinstance(self.accelerate, bool | np.bool_):
            raise ValueError(f"accelerate must be True or False; got {self.accelerate!r}")
        if self.bic_covariance not in search.COVARIANCE_COUNTS:
            raise ValueError(
                f"bic_covariance must be one of {search.COVARIANCE_COUNTS}; "
                f"got {self.bic_covariance!r}"
            )
        if self.basis_search not in ("smallest", "each"):
            raise ValueError(
                f"basis_search must be 'smallest' or 'each'; got {self.basis_search!r}"
            )
        if self.candidate_columns is not None:
            positive_int("candidate_columns")
        self._basis_grid()
        for name in ("candidate_threshold", "tol", "noise_floor", "cov_prior_scale"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a number > 0; got {v!r}")
        for name in ("cov_prior_strength", "pseudocount", "dur_std_floor", "min_count"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a number >= 0; got {v!r}")
        if self.cov_prior_strength <= 0:
            raise ValueError("cov_prior_strength must be > 0 (it keeps the covariances SPD)")
        if self.dur_std_floor <= 0:
            raise ValueError("dur_std_floor must be > 0")
        _, model = parse_sources(self.candidates)
        supervision.check_settings(self.init, self.n_primitives, self.proposal_threshold, model)

    def _basis_grid(self) -> list[int]:
        grid = self.n_basis if isinstance(self.n_basis, list | tuple) else [self.n_basis]
        if len(grid) == 0:
            raise ValueError("n_basis must be an integer >= 2 or a non-empty list of them")
        for v in grid:
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 2:
                raise ValueError(
                    f"n_basis must be an integer >= 2 or a list of them; got {self.n_basis!r}"
                )
        return sorted({int(v) for v in grid})

    def _resolve_durations(self, dt) -> tuple[int, int]:
        lo = self._samples(self.min_duration_s, self.min_duration_samples, dt, "min_duration")
        if self.max_duration_samples is None and self.max_duration_s is None:
            hi = _NO_LIMIT
        else:
            hi = self._samples(self.max_duration_s, self.max_duration_samples, dt, "max_duration")
        if hi < lo:
            raise ValueError(f"max_duration ({hi} samples) is shorter than min_duration ({lo})")
        return int(lo), int(hi)

    def _smoothing(self, dt) -> float:
        if self.smooth_samples is not None:
            return float(self.smooth_samples)
        if self.smooth_s is None:
            return 0.0
        if dt is None:
            raise ValueError(
                "smooth is given in seconds but the data have no dt; give smooth_samples"
            )
        return float(self.smooth_s) / dt

    # -------------------------------------------------------------- fit
    def fit(self, X, boundaries=None, labels=None, dt=None) -> EMHSMMSegmenter:
        """Learn the library and segmentation from unlabelled trajectories.

        Boundaries and labels (given, or carried by a data set) are ignored:
        the learner is unsupervised, unless ``init="labels"``, which needs them
        (see :mod:`.supervision`).

        Parameters
        ----------
        X : list of ndarray, each of shape (T_i, D), or SegmentationDataset
        boundaries : list of ndarray of int, optional
        labels : list of list of str, optional
        dt : float, optional

        Returns
        -------
        self
        """
        from probseg.data import SegmentationDataset

        space, names = (self.view or "cartesian"), None
        labelled = self.init == "labels"
        if isinstance(X, SegmentationDataset):
            v, dt = self._dataset_view(X, dt)
            space, names = v, list(X.dof_names[v])
            if labelled:
                boundaries = X.boundaries if boundaries is None else boundaries
                labels = X.labels if labels is None else labels
            X = X.trajectories(v)  # boundaries and labels are used with init="labels" only
        if not labelled:
            boundaries = labels = None
        elif boundaries is None or labels is None:
            raise ValueError("init='labels' needs boundaries and labels in fit (or a data set)")
        self.n_dofs_ = None  # a failed fit leaves no fitted-looking model
        super().fit(X, boundaries, labels, dt)
        self.space_ = space if space in ("joint", "cartesian") else "cartesian"
        self.dof_names_ = names
        return self

    def _sources(self) -> CandidateSources:
        """The candidate sources at the fitted spacing and smoothing."""
        return sources_of(self)

    def _lattice(self, X, min_dur: int, max_dur: int, cuts=None) -> Lattice:
        if cuts is None:
            cuts = self._sources().cuts(X, getattr(self, "dt_", None))
        return build_lattice(cuts, [len(x) for x in X], min_dur, max_dur, int(self.max_span))

    def _fit(self, X, boundaries, labels, dt) -> None:
        self._check_settings()
        self.smooth_ = self._smoothing(dt)
        self.spacing_ = max(
            1,
            self._samples(
                self.candidate_spacing_s, self.candidate_spacing_samples, dt, "candidate_spacing"
            ),
        )
        min_dur, max_dur = self._resolve_durations(dt)
        allx = np.concatenate(X, axis=0)
        var = allx.var(axis=0)
        if not np.any(var > 0):
            raise ValueError(
                "X holds no movement: every DoF is constant over all trajectories, so there "
                "is nothing to segment or learn"
            )
        # a DoF that never moves gets a small positive scale (documented fallback)
        var = np.maximum(var, 1e-6 * var.max())
        cuts, labelled = self._training_cuts(X, boundaries, labels, dt, int(min_dur))
        step = working.working_step(self.downsample, X, dt, int(min_dur))
        grid = working.to_working(X, cuts, step)
        if labelled is not None:
            labelled = supervision.on_working_grid(labelled, grid)
        self.downsample_ = int(step)
        self.working_dt_ = None if dt is None else float(dt) * step
        min_dur, max_dur = working.working_durations(min_dur, max_dur, step, _NO_LIMIT)
        ctx = {
            "cuts": grid.cuts,
            "labelled": labelled,
            "var": var,
            "scale": np.sqrt(var),
            "min_dur": int(min_dur),
            "max_dur": int(max_dur),
            "smooth": float(self.smooth_),
            "spacing": int(self.spacing_),
            "n_obs": int(sum(len(x) for x in grid.X)),
            "threads": int(self.n_jobs) > 1,
        }
        params = self.get_params()
        jobs = [(type(self), params, grid.X, ctx, b) for b in self._basis_grid()]
        carried = (
            self.basis_search == "smallest"
            and self.n_primitives is None
            and (labelled is None or labelled.get("pseudo"))
            and (self.engine, self.duration, self.emission) == fitting.CLOSED_FORM
        )
        if carried and len(jobs) > 1:  # one search, carried to the other basis sizes
            first = fitting.run_one(jobs[0])
            results = [first] + [fitting.transfer(job, first) for job in jobs[1:]]
        elif int(self.n_jobs) == 1 or len(jobs) == 1:
            results = [fitting.run_one(job) for job in jobs]
        else:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor

            workers = min(int(self.n_jobs), len(jobs))
            with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as ex:
                results = list(ex.map(fitting.run_one, jobs))
        log: list[dict] = []
        best = None
        for job, out in zip(jobs, results, strict=True):  # in job order: same for any n_jobs
            log.extend(out["log"])
            if best is None or out["score"] > best[1]["score"]:
                best = (job, out)
        if best[1].get("refine"):  # searched on a subsample: refit the winner on all
            best = (best[0], fitting.refine_all(*best))
            log.append(best[1]["log"][-1])
        best = best[1]
        self.n_basis_ = int(best["n_basis"])
        params = best["params"]
        if not params.is_finite() or not np.all(np.isfinite(best["history"])):
            raise FloatingPointError(
                "EM produced a non-finite library; check the data scale and settings"
            )
        order = np.argsort(-best["count"], kind="stable")
        params = params.subset(order)
        if not self.transitions:
            params = fitting.no_transitions(params)
        self.n_primitives_ = int(params.n_primitives)
        self.mu_ = params.mu
        self.sigma_ = params.sigma
        self.noise_ = params.noise
        self.log_pi_ = params.log_pi
        self.log_a_ = params.log_a
        self.dur_mean_ = params.dur_mean
        self.dur_std_ = params.dur_std
        self.counts_ = best["count"][order]
        named = labelled is not None and not labelled.get("pseudo")
        self.label_names_ = [labelled["names"][i] for i in order] if named else None
        self.history_ = [float(h) for h in best["history"]]
        self.log_likelihood_ = float(best["log_likelihood"])
        self.objective_ = float(best["history"][-1])
        self.bic_ = float(best["score"])
        self.converged_ = bool(best["converged"])
        self.search_log_ = log
        self.min_duration_ = int(min_dur)
        self.max_duration_ = int(best["max_duration"])
        self.n_train_segments_ = float(best["count"].sum())
        self.pyro_sites_ = best.get("sites")  # a Pyro fit's other sites, in this order
        if not best["converged"] and self.engine == "closed_form":
            warnings.warn(
                f"EM stopped after n_iter={self.n_iter} iterations without converging "
                f"(tol={self.tol}); raise n_iter for a converged library",
                stacklevel=3,
            )

    def _training_cuts(self, X, boundaries, labels, dt, min_dur: int):
        """Training cuts (the model file read, its bytes kept) and the labelled data."""
        for i, x in enumerate(X):
            if len(x) < min_dur:
                raise ValueError(
                    f"X[{i}] has {len(x)} samples, fewer than the shortest segment "
                    f"(min_duration = {min_dur} samples); drop it or lower min_duration"
                )
        self._proposal, self.proposal_model_, self.proposal_sha256_ = read_proposal(self.candidates)
        if self.init == "proposal":
            return proposal_start.proposed_cuts(self._sources(), X, dt)
        if self.init != "labels":
            return self._sources().cuts(X, dt), None
        return supervision.labelled_cuts(self._sources(), X, boundaries, labels, dt)

    # ----------------------------------------------------------- helpers
    def _params(self) -> em.HSMMParams:
        return em.HSMMParams(
            np.asarray(self.mu_),
            np.asarray(self.sigma_),
            np.asarray(self.noise_),
            np.asarray(self.log_pi_),
            np.asarray(self.log_a_),
            np.asarray(self.dur_mean_),
            np.asarray(self.dur_std_),
        )

    def _grid(self, X) -> working.WorkingGrid:
        """Full-rate trajectories and their candidate cuts on the fitted working grid."""
        cuts = self._sources().cuts(X, getattr(self, "dt_", None))
        return working.to_working(X, cuts, int(getattr(self, "downsample_", 1)))

    def _scored(self, X):
        """Working grid, lattice, parameters and segment log-scores under the fitted model."""
        grid = self._grid(X)
        lattice = self._lattice(grid.X, int(self.min_duration_), int(self.max_duration_), grid.cuts)
        stats = SegmentStats(grid.X, lattice, int(self.n_basis_), None)
        if getattr(self, "pyro_sites_", None) is None:
            return grid, lattice, self._params(), em.segment_log_scores(stats, self._params())
        from . import pyro_fit

        return grid, lattice, self._params(), pyro_fit.fitted_scores(self, stats)

    def _decode(self, X):
        grid, lattice, params, scores = self._scored(X)
        paths, _ = lattice.viterbi(scores, params.log_pi, params.log_a)
        return grid, lattice, paths

    def _predict(self, X, dt):
        grid, lattice, paths = self._decode(X)
        return [grid.boundaries(n, lattice.boundaries(p)) for n, p in enumerate(paths)]

    def _predict_proba(self, X, dt):
        """The exact posterior probability of a boundary at every sample.

        The sum, over every segmentation of the candidate lattice and every
        labelling, of the posterior of those that start a segment there (the
        forward-backward marginals of the segments that start at each node);
        zero off the candidate nodes.
        """
        grid, lattice, params, scores = self._scored(X)
        _, gamma, _, _ = lattice.forward_backward(scores, params.log_pi, params.log_a)
        out = [np.zeros(len(x)) for x in X]
        seg_p = gamma.sum(axis=1)
        inner = lattice.seg_start > 0
        for n, o in enumerate(out):
            mine = inner & (lattice.seg_traj == n)
            np.add.at(o, grid.boundaries(n, lattice.seg_start[mine]), seg_p[mine])
        return [np.clip(o, 0.0, 1.0) for o in out]

    def _predict_labels(self, X, dt):
        _, _, paths = self._decode(X)
        names = self.primitive_names
        return [[names[k] for _, k in p] for p in paths]

    @property
    def primitive_names(self) -> list[str]:
        """Names of the learned primitives: ``["p0", "p1", ...]``, or the training labels."""
        self._check_fitted()
        given = getattr(self, "label_names_", None)
        return list(given) if given else [f"p{k}" for k in range(int(self.n_primitives_))]

    def promps(self) -> dict[str, ProMP]:
        """The learned ProMPs by primitive name."""
        self._check_fitted()
        d, b = int(self.n_dofs_), int(self.n_basis_)
        return {
            name: ProMP.from_params(self.mu_[k], self.sigma_[k], d, b, obs_var=self.noise_)
            for k, name in enumerate(self.primitive_names)
        }

    def log_likelihood(self, X, dt=None) -> float:
        """``log p(X | theta)``: the marginal over all segmentations of the candidate lattices.

        Parameters
        ----------
        X : list of ndarray, each of shape (T_i, D), or SegmentationDataset
        dt : float, optional

        Returns
        -------
        float
            Summed over the trajectories.
        """
        _, lattice, params, scores = self._scored(self._prepare(X, dt)[0])
        log_z, _, _, _ = lattice.forward_backward(scores, params.log_pi, params.log_a)
        return float(log_z.sum())

    def lattice(self, X, dt=None) -> tuple[Lattice, list[np.ndarray]]:
        """The candidate lattice of trajectories (fitted settings) and their working signals.

        Both are on the working grid (:mod:`.working`: every ``downsample_``-th
        sample). With :meth:`pyro_model`, ``PyroHSMM.log_marginal(arrays,
        lattice)`` scores new data through Pyro (equal to :meth:`log_likelihood`).
        """
        grid = self._grid(self._prepare(X, dt)[0])
        lat = self._lattice(grid.X, int(self.min_duration_), int(self.max_duration_), grid.cuts)
        return lat, grid.X

    def pyro_model(self):
        """The learned model as a Pyro program (:class:`.pyro_model.PyroHSMM`)."""
        from . import pyro_fit

        return pyro_fit.fitted_program(self)

    def sample_trajectory(self, n_segments: int, seed=None):
        """Generate a trajectory from the learned model (see :meth:`PyroHSMM.sample_trajectory`).

        It is on the working grid: one sample per ``working_dt_`` (``downsample_`` steps of
        the training data).

        Returns
        -------
        trajectory : ndarray, shape (T, D)
        boundaries : ndarray of int64
        labels : list of str
        """
        traj, bounds, labs = self.pyro_model().sample_trajectory(n_segments, seed=seed)
        return traj, bounds, [f"p{k}" for k in labs]

    def to_library(self, n_demos: int = 10, seed=0, dof_names=None, threshold=None):
        """The learned library as a :class:`~probseg.library.PrimitiveLibrary`.

        Each primitive's demonstrations are ``n_demos`` samples of its learned
        ProMP with durations drawn from its duration model (at least
        ``n_basis`` working steps), at the data's rate (``downsample_`` samples
        per working step); the library's ProMPs are then replaced by the
        learned ones (so the library holds exactly the EM result). The
        transition graph is the library's own (end-to-start distances of the
        demonstrations); when some primitive would have no successor under the
        default threshold, the threshold is raised to the smallest value that
        gives every primitive one. The learned first and transition
        probabilities are kept in ``settings["em_hsmm"]``.

        Parameters
        ----------
        n_demos : int
            Demonstrations sampled per primitive (>= 2).
        seed : int or numpy.random.Generator
        dof_names : list of str, optional
            Default: those of the fitted data set, else ``dof0, dof1, ...``.
        threshold : float, optional
            Transition threshold (default: the library's automatic one).
        """
        from probseg.library import PrimitiveLibrary

        self._check_fitted()
        if int(n_demos) != n_demos or n_demos < 2:
            raise ValueError(f"n_demos must be an integer >= 2; got {n_demos}")
        rng = np.random.default_rng(seed) if not isinstance(seed, np.random.Generator) else seed
        d, b = int(self.n_dofs_), int(self.n_basis_)
        names = dof_names or self.dof_names_ or [f"dof{i}" for i in range(d)]
        promps = self.promps()
        demos = {}
        for k, (name, p) in enumerate(promps.items()):
            # durations are in working samples; demonstrations are at the data's rate
            lengths = np.exp(self.dur_mean_[k] + self.dur_std_[k] * rng.standard_normal(n_demos))
            lengths = np.maximum(np.rint(lengths).astype(int), max(b, int(self.min_duration_)))
            lengths = lengths * int(getattr(self, "downsample_", 1))
            demos[name] = [p.sample(int(n), seed=rng)[0] for n in lengths]
        settings = {
            "em_hsmm": {
                "log_pi": self.log_pi_.tolist(),
                "transition": np.exp(self.log_a_).tolist(),
                "dur_mean": self.dur_mean_.tolist(),
                "dur_std": self.dur_std_.tolist(),
                "params": json.loads(json.dumps(self.get_params(), default=str)),
            }
        }
        kwargs = dict(
            space=self.space_,
            dof_names=names,
            dt=self.dt_,
            n_basis=b,
            source="learned by probseg.segmenters.em_hsmm.EMHSMMSegmenter",
            settings=settings,
        )
        try:
            lib = PrimitiveLibrary(demos, threshold=threshold, **kwargs)
        except ValueError as exc:
            if threshold is not None or "no successor" not in str(exc):
                raise
            ends = np.array([np.mean([x[-1] for x in demos[n]], 0) for n in promps])
            starts = np.array([np.mean([x[0] for x in demos[n]], 0) for n in promps])
            dist = np.linalg.norm(ends[:, None] - starts[None], axis=-1)
            lib = PrimitiveLibrary(demos, threshold=1.001 * float(dist.min(axis=1).max()), **kwargs)
        for name, p in promps.items():
            lib.promps[name] = p
        return lib
