"""One basis size of an EM/HSMM fit: the restarts, the model search and the final run.

:meth:`EMHSMMSegmenter._fit <.segmenter.EMHSMMSegmenter>` runs :func:`run_one`
once per value of its ``n_basis`` grid (in worker processes with
``n_jobs > 1``; it is a module-level function of picklable inputs for that)
and keeps the result with the best BIC.

Search on a subsample
---------------------
The model search (over-complete starts, sparsification, moves:
:func:`.search.select_model`) compares many models, each by a few EM
iterations over every training trajectory. With more than
``search_trajectories`` trajectories it runs on a random subsample of that
many (drawn with the fit's seed, the same for every basis size). The basis
sizes are compared by the BIC of their models on that subsample, and the winner's library is
then refined by EM on all trajectories to convergence (:func:`refine_all`).
The search's cost is then bounded, and the fit grows with the number of
trajectories only through that one final EM run.

One search for the basis grid
-----------------------------
With ``basis_search="smallest"`` (the default), only the smallest basis size
of the grid is searched; every other size starts from that model's
segmentation of the same trajectories (:func:`transfer`: a hard M-step at
that size, then EM with sparsification), and the BIC ranks them all. The
number of primitives is a property of the movements more than of the
basis, and a search at the smallest basis costs about a third of one at
1.5 times as many basis functions (the factorisations grow with the cube of
``D B``). ``basis_search="each"`` searches every size.
"""

from __future__ import annotations

import numpy as np

from . import em, proposal_start, search, supervision
from .scoring import SegmentStats

__all__ = ["run_one", "transfer", "refine_all", "no_transitions", "CLOSED_FORM"]

#: the engine, duration and emission of the closed-form fit
CLOSED_FORM = ("closed_form", "lognormal", "gaussian")


def run_one(job) -> dict:
    """The restarts at one basis size; module level so that workers can run it.

    ``job`` is ``(cls, params, X, ctx, b)``: the segmenter class and its
    settings, the working signals, the fit's context and the basis size.
    """
    cls, params, X, ctx, b = job
    if ctx["threads"]:
        from threadpoolctl import threadpool_limits

        with threadpool_limits(1):
            return run_one((cls, params, X, {**ctx, "threads": False}, b))
    seg = _segmenter(cls, params, ctx)
    min_dur, user_max, n_obs = ctx["min_dur"], ctx["max_dur"], ctx["n_obs"]
    d = X[0].shape[1]
    priors = _priors(seg, ctx["var"], b)
    cuts = ctx["cuts"]
    lattice = seg._lattice(X, min_dur, user_max, cuts)
    stats = SegmentStats(X, lattice, b, None)

    def rebuilder(Xs, cs, lat0):
        cache: dict = {}

        def rebuild(support):
            hi = min(user_max, max(support[1], min_dur + 1))
            if hi >= int(lat0.seg_length.max()):
                return None
            if hi not in cache:
                lat = seg._lattice(Xs, min_dur, hi, cs)
                cache[hi] = (lat, SegmentStats(Xs, lat, b, None))
            return cache[hi]

        return rebuild

    if (seg.engine, seg.duration, seg.emission) != CLOSED_FORM:
        from . import pyro_fit

        return pyro_fit.run_one(seg, X, ctx, b, lattice, stats, priors)
    rngs = [np.random.default_rng([int(seg.seed), r, b]) for r in range(int(seg.n_restarts))]
    log: list[dict] = []
    pseudo = ctx["labelled"] is not None and bool(ctx["labelled"].get("pseudo"))
    proposed = ctx["labelled"]["boundaries"] if pseudo else None

    def proposal_starts(Xs, bounds, sizes, exact=False):
        """Starts from the proposed segmentation (``init="proposal"``): per restart and size.

        Returns the starts and the restart generator of each (for its search).
        """
        init = [
            proposal_start.initial_from_segmentation(
                Xs, bounds, k, priors, 16, ctx["scale"], rng, exact_k=exact
            )
            for rng in rngs
            for k in sizes
        ]
        return init, [rng for rng in rngs for _ in sizes]

    sizes = proposal_start.start_sizes(int(seg.init_primitives))

    if ctx["labelled"] is not None and not pseudo:
        cfg = {
            "n_iter": int(seg.n_iter),
            "tol": float(seg.tol),
            "n_obs": n_obs,
            "accelerate": bool(seg.accelerate),
            "criterion": _criterion(seg, priors),
        }
        res, score, lattice, rec = supervision.refine_from_labels(
            X, lattice, stats, priors, ctx["labelled"], cfg, rebuilder(X, cuts, lattice)
        )
        log.append(rec)
    elif seg.n_primitives is None:
        cfg = search.SearchSettings(
            init_primitives=int(seg.init_primitives),
            init_trajectories=int(seg.init_trajectories),
            min_count=float(seg.min_count),
            n_iter=int(seg.n_iter),
            move_iter=int(seg.move_iter),
            tol=float(seg.tol),
            max_moves=int(seg.max_moves),
            transitions=bool(seg.transitions),
            accelerate=bool(seg.accelerate),
            covariance=str(seg.bic_covariance),
        )
        sub = _subsample(len(X), seg.search_trajectories, int(seg.seed))
        if sub is None:
            init, rr = proposal_starts(X, proposed, sizes) if pseudo else (None, rngs)
            res, score, lattice, _ = search.select_model(
                X, lattice, stats, priors, cfg, ctx["scale"], rr, n_obs, log,
                rebuilder(X, cuts, lattice), initial=init,
            )  # fmt: skip
            out = _result(res, score, lattice, b, log)
            out["sub"] = None
            return out
        else:
            Xs, cs = [X[i] for i in sub], [cuts[i] for i in sub]
            lat_s = seg._lattice(Xs, min_dur, user_max, cs)
            stats_s = SegmentStats(Xs, lat_s, b, None)
            n_obs_s = int(sum(len(x) for x in Xs))
            # the final run on the subsample only ranks the basis sizes: loose tolerance
            sub_bounds = None if not pseudo else [proposed[i] for i in sub]
            init, rr = proposal_starts(Xs, sub_bounds, sizes) if pseudo else (None, rngs)
            res_s, score_s, lat_s, _ = search.select_model(
                Xs, lat_s, stats_s, priors, cfg, ctx["scale"], rr, n_obs_s, log,
                rebuilder(Xs, cs, lat_s), final_tol=10.0 * float(seg.tol), initial=init,
            )  # fmt: skip
            for rec in log:
                rec["trajectories"] = len(sub)
            out = _result(res_s, score_s, lat_s, b, log)
            out["refine"] = True  # by refine_all, if this basis size wins
            out["sub"] = sub
            return out
    else:
        best = None
        k = int(seg.n_primitives)
        first = proposal_starts(X, proposed, [k], exact=True)[0] if pseudo else None
        for r, rng in enumerate(rngs):
            if pseudo:
                p0 = first[r]
            else:
                p0 = search.initial_library(
                    X,
                    lattice,
                    stats,
                    priors,
                    int(seg.n_primitives),
                    int(seg.init_trajectories),
                    16,
                    ctx["scale"],
                    rng,
                    exact_k=True,
                )
            if not seg.transitions:
                p0 = no_transitions(p0)
            res = em.run_em(
                stats,
                lattice,
                p0,
                priors,
                int(seg.n_iter),
                float(seg.tol),
                n_obs,
                accelerate=bool(seg.accelerate),
            )
            score = search.bic(res, d, b, *_criterion(seg, priors))
            log.append({**search._record("fixed", res, score, accepted=False), "restart": r})
            if best is None or score > best[1]:
                best = (res, score, len(log) - 1)
        res, score, i = best
        log[i]["accepted"] = True
    return _result(res, score, lattice, b, log)


def refine_all(job, out: dict) -> dict:
    """The searched library of ``out`` (a subsample's) refined by EM on every trajectory of ``job``.

    The lattice keeps the duration limit the search reached; the result's
    BIC is on all trajectories, and the search log gains one record
    (``"all trajectories"``).
    """
    cls, params, X, ctx, b = job
    seg = _segmenter(cls, params, ctx)
    priors = _priors(seg, ctx["var"], b)
    lattice = seg._lattice(X, ctx["min_dur"], min(ctx["max_dur"], out["max_duration"]), ctx["cuts"])
    stats = SegmentStats(X, lattice, b, None)
    res = em.run_em(
        stats,
        lattice,
        out["params"],
        priors,
        int(seg.n_iter),
        float(seg.tol),
        ctx["n_obs"],
        accelerate=bool(seg.accelerate),
    )
    score = search.bic(res, X[0].shape[1], b, *_criterion(seg, priors))
    log = list(out["log"])
    log.append({**search._record("all trajectories", res, score, True), "restart": -1})
    return _result(res, score, lattice, b, log)


def _segmenter(cls, params: dict, ctx: dict):
    """A segmenter of the job's settings with the fit's candidate smoothing and spacing."""
    seg = cls(**params)
    seg.smooth_, seg.spacing_ = ctx["smooth"], ctx["spacing"]
    return seg


def _criterion(seg, priors: em.Priors) -> tuple:
    """``transitions, covariance, cov_strength`` of :func:`.search.bic` for ``seg``'s settings."""
    return bool(seg.transitions), str(seg.bic_covariance), float(priors.cov_strength)


def _priors(seg, var, b: int) -> em.Priors:
    return em.Priors(
        cov_strength=float(seg.cov_prior_strength),
        cov_target=float(seg.cov_prior_scale) * var,
        pseudocount=float(seg.pseudocount),
        noise_floor=float(seg.noise_floor) ** 2 * var,
        dur_std_floor=float(seg.dur_std_floor),
        n_basis=b,
        transitions=bool(seg.transitions),
    )


def _result(res: em.EMResult, score: float, lattice, b: int, log: list) -> dict:
    for rec in log:
        rec["n_basis"] = b
    return {
        "params": res.params,
        "history": list(res.history),
        "log_likelihood": float(res.log_likelihood),
        "converged": bool(res.converged),
        "count": res.acc.count.copy(),
        "score": float(score),
        "max_duration": int(lattice.max_duration),
        "n_basis": int(b),
        "log": log,
    }


def transfer(job, out: dict) -> dict:
    """The library searched at another basis size (``out``) carried to the basis size of ``job``.

    The other model's Viterbi segmentation and labels of the search's
    trajectories (the same subsample) give hard segments; a hard M-step at
    this basis size starts EM with the sparsification of the search (a
    primitive explaining fewer than ``min_count`` segments is removed). The
    result is ranked by its BIC on those trajectories like a searched one.
    """
    cls, params, X, ctx, b = job
    seg = _segmenter(cls, params, ctx)
    priors = _priors(seg, ctx["var"], b)
    sub = out["sub"]
    Xs = X if sub is None else [X[i] for i in sub]
    cs = ctx["cuts"] if sub is None else [ctx["cuts"][i] for i in sub]
    lat = seg._lattice(Xs, ctx["min_dur"], min(ctx["max_dur"], out["max_duration"]), cs)
    other = out["params"]
    scores = em.segment_log_scores(SegmentStats(Xs, lat, int(out["n_basis"]), None), other)
    paths, _ = lat.viterbi(scores, other.log_pi, other.log_a)
    stats = SegmentStats(Xs, lat, b, None)
    p0 = em.init_params(
        stats,
        [[sid for sid, _ in p] for p in paths],
        [[k for _, k in p] for p in paths],
        other.n_primitives,
        priors,
    )
    if not seg.transitions:
        p0 = no_transitions(p0)
    n_obs = int(sum(len(x) for x in Xs))
    tol = float(seg.tol)
    res = em.run_em(
        stats, lat, p0, priors, int(seg.n_iter), 10.0 * tol, n_obs, float(seg.min_count)
    )
    if sub is None:  # no refinement follows: the final run at the tolerance, fixed K
        res = em.run_em(
            stats,
            lat,
            res.params,
            priors,
            int(seg.n_iter),
            tol,
            n_obs,
            accelerate=bool(seg.accelerate),
        )
    score = search.bic(res, stats.n_dofs, b, *_criterion(seg, priors))
    rec = {**search._record(f"from n_basis={out['n_basis']}", res, score, True), "restart": -1}
    if sub is not None:
        rec["trajectories"] = len(sub)
    result = _result(res, score, lat, b, [rec])
    result["refine"] = sub is not None
    result["sub"] = sub
    return result


def _subsample(n: int, limit, seed: int):
    """Sorted indices of the search's trajectories, or None to search on all ``n``."""
    if limit is None or n <= int(limit):
        return None
    rng = np.random.default_rng([seed, 7919])
    return np.sort(rng.choice(n, size=int(limit), replace=False))


def no_transitions(params: em.HSMMParams) -> em.HSMMParams:
    """Every segment draws its primitive from ``pi``: each row of ``A`` is ``pi``."""
    k = params.n_primitives
    return em.HSMMParams(
        params.mu,
        params.sigma,
        params.noise,
        params.log_pi,
        np.repeat(params.log_pi[None], k, axis=0),
        params.dur_mean,
        params.dur_std,
    )
