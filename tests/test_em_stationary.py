"""The HSMM with stationary Gaussian states (``em_stationary``).

Checks: the bin features against a direct computation, the state density
against scipy, the regular-grid lattice against the general lattice builder,
the exact boundary posterior against a brute-force sum over every
segmentation, recovery of planted activity changes (semi-supervised and
unsupervised, the number of states by BIC), the weight choice and the errors.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter1d
from scipy.stats import multivariate_normal

from probseg.metrics import f_score
from probseg.segmenters import get_segmenter
from probseg.segmenters.em_hsmm.lattice import build_lattice
from probseg.segmenters.em_hsmm.stationary import (
    UNSUPERVISED_WEIGHT,
    WEIGHT_GRID,
    StationaryHSMMSegmenter,
    _Model,
    bin_features,
    grid_lattice,
)

DT = 0.01


def planted(n_traj: int, seed: int):
    """Recordings of three activities: still at 0, oscillating about 0, still at 1.

    Two of them share their mean; only how much they move tells them apart.
    """
    rng = np.random.default_rng(seed)
    X, B, L = [], [], []
    for _ in range(n_traj):
        order = [int(rng.integers(3))]
        while len(order) < 5:
            order.append(int(rng.choice([k for k in range(3) if k != order[-1]])))
        parts, bounds, t = [], [], 0
        for k in order:
            n = int(rng.integers(100, 200))
            tt = np.arange(n) * DT
            base = np.zeros((n, 2))
            if k == 1:
                base[:, 0] = np.sin(2 * np.pi * 2.0 * tt + rng.uniform(0, 6.3))
                base[:, 1] = np.cos(2 * np.pi * 2.0 * tt)
            elif k == 2:
                base += 1.0
            parts.append(base + 0.02 * rng.standard_normal((n, 2)))
            t += n
            bounds.append(t)
        # people and robots move from one activity to the next in about 0.1 s
        X.append(gaussian_filter1d(np.concatenate(parts), 5.0, axis=0, mode="nearest"))
        B.append(np.array(bounds[:-1]))
        L.append([f"act{k}" for k in order])
    return X, B, L


def test_bin_features_direct():
    rng = np.random.default_rng(0)
    x = np.cumsum(rng.standard_normal((53, 3)), axis=0)
    step = 5
    f = bin_features(x, step)
    sm = gaussian_filter1d(x, 2.5, axis=0, mode="nearest")
    vel = np.abs(np.gradient(sm, axis=0))
    assert f.shape == (10, 6)
    for b in range(10):
        sl = slice(b * step, (b + 1) * step)
        np.testing.assert_allclose(f[b, :3], sm[sl].mean(axis=0))
        np.testing.assert_allclose(
            f[b, 3:], np.log(vel[sl].mean(axis=0) + 1e-3 * vel.std(axis=0) + 1e-12)
        )


def test_state_density_matches_scipy():
    rng = np.random.default_rng(1)
    a = rng.standard_normal((2, 3, 3))
    covs = a @ a.transpose(0, 2, 1) + np.eye(3)
    means = rng.standard_normal((2, 3))
    m = _Model(means, covs, np.zeros(2), np.ones(2), np.log([0.5, 0.5]), np.zeros((2, 2)))
    z = rng.standard_normal((7, 3))
    got = m.bin_log_density(z)
    for k in range(2):
        np.testing.assert_allclose(got[:, k], multivariate_normal(means[k], covs[k]).logpdf(z))


@pytest.mark.parametrize("n,lo,hi", [(10, 2, 4), (7, 3, 3), (30, 1, 30), (12, 1, 5)])
def test_grid_lattice_equals_the_general_builder(n, lo, hi):
    a = grid_lattice(n, lo, hi)
    b = build_lattice([np.arange(1, n)], [n], lo, hi, min(hi, n))
    assert sorted(zip(a.seg_start, a.seg_end, strict=True)) == sorted(
        zip(b.seg_start, b.seg_end, strict=True)
    )
    # every segment id points at its own (end, span)
    j, s = np.nonzero(a.seg_index[0] >= 0)
    ids = a.seg_index[0, j, s]
    np.testing.assert_array_equal(a.seg_end[ids], j)
    np.testing.assert_array_equal(a.seg_start[ids], j - s - 1)


def test_unreachable_length_allows_every_span():
    lat = grid_lattice(7, 3, 3)  # 7 is no sum of 3s
    assert lat.min_duration == 1 and lat.n_segments > 0


def _brute_force_boundary_marginals(dens, model, lo, hi):
    """P(a segment starts at bin edge e), by enumerating segmentations and labels."""
    n, k = dens.shape
    c = np.vstack([np.zeros((1, k)), np.cumsum(dens, axis=0)])
    weights, starts = [], []

    def compositions(rest):
        if rest == 0:
            yield []
            return
        for d in range(lo, min(hi, rest) + 1):
            for tail in compositions(rest - d):
                yield [d, *tail]

    for comp in compositions(n):
        edges = np.concatenate([[0], np.cumsum(comp)])
        for labs in itertools.product(range(k), repeat=len(comp)):
            if any(a == b for a, b in itertools.pairwise(labs)):
                continue
            lp = model.log_pi[labs[0]]
            lp += sum(model.log_a[a, b] for a, b in itertools.pairwise(labs))
            for (s, e), lab in zip(itertools.pairwise(edges), labs, strict=True):
                lp += c[e, lab] - c[s, lab]
                ll = np.log(e - s)
                sig = model.dur_sigma[lab]
                lp += -0.5 * ((ll - model.dur_mu[lab]) / sig) ** 2 - ll - np.log(sig)
                lp -= 0.5 * np.log(2 * np.pi)
            weights.append(lp)
            starts.append(edges[1:-1])
    w = np.exp(np.array(weights) - np.max(weights))
    w /= w.sum()
    p = np.zeros(n + 1)
    for wi, st in zip(w, starts, strict=True):
        p[st] += wi
    return p


def test_boundary_posterior_equals_brute_force():
    X, B, L = planted(3, seed=0)
    seg = StationaryHSMMSegmenter(n_iter=0, emission_weight=0.5, bin_samples=40)
    seg.fit(X, B, L, dt=DT)
    seg.min_bins_, seg.max_bins_ = 1, 4
    seg._lattices = {}
    x = X[0][:360]  # 9 bins
    proba = seg.predict_proba([x])[0]
    model = seg._model()
    dens = 0.5 * model.bin_log_density(seg._features(x))
    p = _brute_force_boundary_marginals(dens, model, 1, 4)
    edges = np.arange(1, 9) * 40
    np.testing.assert_allclose(proba[edges], p[1:9], atol=1e-10)
    others = np.setdiff1d(np.arange(len(x)), edges)
    assert np.all(proba[others] == 0)


def test_semi_supervised_recovers_planted_activities():
    X, B, L = planted(6, seed=1)
    Xt, Bt, Lt = planted(3, seed=2)
    seg = get_segmenter("em_stationary").fit(X, B, L, dt=DT)
    assert seg.n_primitives_ == 3 and seg.state_names_ == ["act0", "act1", "act2"]
    assert seg.emission_weight_ in WEIGHT_GRID and len(seg.weight_scores_) == len(WEIGHT_GRID)
    pred = seg.predict(Xt, dt=DT)
    assert f_score(Bt, pred, margin=10).f == 1.0
    labels = seg.predict_labels(Xt, dt=DT)
    assert labels == Lt


def test_unsupervised_finds_three_states_by_bic():
    X, B, _ = planted(6, seed=3)
    Xt, Bt, _ = planted(3, seed=4)
    seg = StationaryHSMMSegmenter(max_states=5, seed=0).fit(X, dt=DT)
    assert seg.emission_weight_ == UNSUPERVISED_WEIGHT
    assert seg.n_primitives_ == 3
    assert f_score(Bt, seg.predict(Xt, dt=DT), margin=10).f >= 0.9


def test_em_does_not_decrease_the_likelihood():
    X, B, L = planted(4, seed=5)
    seg = StationaryHSMMSegmenter(emission_weight=0.3, n_iter=6, tol=0.0, refine=True)
    seg.fit(X, B, L, dt=DT)
    h = np.array(seg.history_)
    assert len(h) >= 2
    # the M-step is exact for the emissions and transitions and damped for the
    # durations (a pseudo-segment prior), so allow a tiny slack per bin
    assert np.all(np.diff(h) > -1e-3 * sum(len(x) // 10 for x in X))


def test_one_training_trajectory_uses_the_fixed_weight():
    X, B, L = planted(1, seed=6)
    seg = StationaryHSMMSegmenter(n_iter=1).fit(X, B, L, dt=DT)
    assert seg.emission_weight_ == UNSUPERVISED_WEIGHT


def test_short_input_is_one_segment():
    X, B, L = planted(3, seed=7)
    seg = StationaryHSMMSegmenter(n_iter=0, emission_weight=0.3).fit(X, B, L, dt=DT)
    x = X[0][:15]  # under two bins of 10 samples
    assert len(seg.predict([x], dt=DT)[0]) == 0
    assert np.all(seg.predict_proba([x], dt=DT)[0] == 0)
    assert len(seg.predict_labels([x], dt=DT)[0]) == 1


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"init": "viterbi"}, "init must be"),
        ({"emission_weight": -1.0}, "emission_weight must be"),
        ({"emission_weight": "cv"}, "emission_weight must be"),
        ({"max_states": 1}, "max_states must be"),
        ({"n_iter": -1}, "n_iter must be"),
        ({"cov_prior_strength": 0.0}, "cov_prior_strength must be"),
    ],
)
def test_bad_settings(kwargs, match):
    X, B, L = planted(2, seed=8)
    with pytest.raises(ValueError, match=match):
        StationaryHSMMSegmenter(**kwargs).fit(X, B, L, dt=DT)


def test_bad_input():
    X, B, L = planted(2, seed=9)
    with pytest.raises(ValueError, match="needs training boundaries"):
        StationaryHSMMSegmenter(init="labels").fit(X, dt=DT)
    with pytest.raises(ValueError, match="min_duration_s needs the data's dt"):
        StationaryHSMMSegmenter(min_duration_s=0.5).fit(X, B, L)
    with pytest.raises(ValueError, match=r"X\[1\] has 15 samples"):
        StationaryHSMMSegmenter().fit([X[0], X[1][:15]], dt=DT)


def test_diagonal_covariance_option():
    X, B, L = planted(3, seed=10)
    seg = StationaryHSMMSegmenter(covariance="diagonal", emission_weight=0.3).fit(X, B, L, dt=DT)
    for c in seg.covs_:
        np.testing.assert_array_equal(c, np.diag(np.diag(c)))
    full = StationaryHSMMSegmenter(emission_weight=0.3).fit(X, B, L, dt=DT)
    np.testing.assert_allclose(
        np.diagonal(seg.covs_, axis1=1, axis2=2), np.diagonal(full.covs_, axis1=1, axis2=2)
    )
    m = seg._model()
    k, f = m.means.shape
    # means, variances, two duration parameters per state; first state; transitions
    assert m.n_parameters(diagonal=True) == k * (2 * f + 2) + (k - 1) + k * (k - 2)
    assert m.n_parameters() == k * (f + f * (f + 1) // 2 + 2) + (k - 1) + k * (k - 2)
    with pytest.raises(ValueError, match="covariance must be"):
        StationaryHSMMSegmenter(covariance="spherical").fit(X, B, L, dt=DT)


def test_duration_limits_bound_the_predicted_segments():
    X, B, L = planted(3, seed=11)
    seg = StationaryHSMMSegmenter(emission_weight=0.3, min_duration_s=0.5, max_duration_s=1.2).fit(
        X, B, L, dt=DT
    )
    assert (seg.min_bins_, seg.max_bins_) == (5, 12)
    for x, b in zip(X, seg.predict(X, dt=DT), strict=True):
        d = np.diff(np.concatenate([[0], b, [len(x) // 10 * 10]]))
        assert d.min() >= 50 and d.max() <= 120
