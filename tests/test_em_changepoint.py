"""The semi-Markov change-point model (``em_changepoint``).

Checks: a segment's score (its mean summed out, tempered) against the
stacked Gaussian of scipy, the exact boundary posterior against a brute-force
sum over every segmentation scored by scipy, EM never lowering its
objective, recovery of planted changes of mean (from labels and without),
that label names do not matter, the weight choice, short input, and the
errors.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter1d
from scipy.stats import multivariate_normal

from probseg.metrics import f_score
from probseg.segmenters import get_segmenter
from probseg.segmenters.em_hsmm.changepoint import ChangepointHSMMSegmenter, _Params
from probseg.segmenters.em_hsmm.stationary import UNSUPERVISED_WEIGHT, WEIGHT_GRID, grid_lattice

DT = 0.01


def planted(n_traj: int, seed: int):
    """Recordings of five segments each, every one at a fresh random level; no level recurs."""
    rng = np.random.default_rng(seed)
    X, B, L = [], [], []
    for _ in range(n_traj):
        parts, bounds, t = [], [], 0
        for _ in range(5):
            n = int(rng.integers(100, 200))
            level = rng.normal(0.0, 1.0, size=2)
            wobble = 0.05 * np.sin(2 * np.pi * 1.5 * np.arange(n) * DT + rng.uniform(0, 6.3))
            parts.append(level + wobble[:, None] + 0.02 * rng.standard_normal((n, 2)))
            t += n
            bounds.append(t)
        X.append(gaussian_filter1d(np.concatenate(parts), 5.0, axis=0, mode="nearest"))
        B.append(np.array(bounds[:-1]))
        L.append([f"piece{i}" for i in range(5)])
    return X, B, L


def _random_params(rng, f: int, k: int = 1) -> _Params:
    a = rng.standard_normal((k, f, f))
    b = rng.standard_normal((k, f, f))
    eye = np.eye(f)
    within = a @ a.transpose(0, 2, 1) + 0.3 * eye
    between = b @ b.transpose(0, 2, 1) + 0.5 * eye
    log_a = np.zeros((1, 1)) if k == 1 else np.log(np.full((k, k), 1.0 / (k - 1)))
    if k > 1:
        np.fill_diagonal(log_a, -np.inf)
    return _Params(
        rng.standard_normal((k, f)),
        between,
        within,
        np.repeat(eye[None], k, axis=0),
        rng.normal(1.0, 0.2, size=k),
        np.full(k, 0.6),
        np.log(np.full(k, 1.0 / k)),
        log_a,
    )


def _stacked_log_marginal(y: np.ndarray, params: _Params, k: int, weight: float) -> float:
    """log of the integral of prod_b N(y_b | mu, W)^w N(mu | m, B) over mu, by scipy (state k).

    ``N(y | mu, W)^w = N(y | mu, W / w) c`` with ``log c`` below; the stacked
    bins are then Gaussian with covariance ``I (x) W / w + J (x) B``, plus
    ``tau tau^T (x) C`` with a drift (``tau``: the centred bin index).
    """
    n, f = y.shape
    within, between = params.within[k], params.between[k]
    cov = np.kron(np.eye(n), within / weight) + np.kron(np.ones((n, n)), between)
    # a drift per segment (trend=True): beta ~ N(0, C) times the centred bin index
    tau = np.arange(n) - (n - 1) / 2.0
    cov = cov + np.kron(np.outer(tau, tau), params.slope[k])
    mean = np.tile(params.mean[k], n)
    _, logdet_w = np.linalg.slogdet(within)
    log_c = -0.5 * weight * (f * np.log(2 * np.pi) + logdet_w) + 0.5 * (
        f * np.log(2 * np.pi) + logdet_w - f * np.log(weight)
    )
    return float(multivariate_normal(mean, cov).logpdf(y.reshape(-1)) + n * log_c)


@pytest.mark.parametrize("weight", [1.0, 0.3])
def test_segment_score_matches_the_stacked_gaussian(weight):
    rng = np.random.default_rng(0)
    params = _random_params(rng, 3, k=2)
    seg = ChangepointHSMMSegmenter()
    for n in (1, 4, 7):
        y = rng.standard_normal((n, 3))
        lat = grid_lattice(n, n, n)  # one segment, all n bins
        sc = seg._scores(params, y, lat, weight)
        assert sc.shape == (1, 2)
        got = sc[0] - params.duration(np.array([float(n)]))[0]
        want = [_stacked_log_marginal(y, params, k, weight) for k in range(2)]
        np.testing.assert_allclose(got, want, rtol=1e-9)


def _compositions(rest: int, lo: int, hi: int):
    if rest == 0:
        yield []
        return
    for d in range(lo, min(hi, rest) + 1):
        for tail in _compositions(rest - d, lo, hi):
            yield [d, *tail]


@pytest.mark.parametrize("trend", [False, True])
@pytest.mark.parametrize("states", ["none", "labels"])
def test_boundary_posterior_equals_brute_force(states, trend):
    X, B, _ = planted(3, seed=1)
    L = [["a", "b"] * 2 + ["a"] for _ in X]  # two alternating states
    seg = ChangepointHSMMSegmenter(states=states, emission_weight=0.5, bin_samples=40, trend=trend)
    seg.fit(X, B, L, dt=DT)
    assert seg._model().has_trend == trend
    params = seg._model()
    assert params.k == (1 if states == "none" else 2)
    seg.min_bins_, seg.max_bins_ = 1, 4
    seg._lattices = {}
    x = X[0][:320]  # 8 bins
    proba = seg.predict_proba([x])[0]
    z = seg._features(x)
    log_w, starts = [], []
    for comp in _compositions(len(z), 1, 4):
        edges = np.concatenate([[0], np.cumsum(comp)])
        for labs in itertools.product(range(params.k), repeat=len(comp)):
            lp = params.log_pi[labs[0]]
            lp += sum(params.log_a[a, b] for a, b in itertools.pairwise(labs))
            if not np.isfinite(lp):
                continue
            for s, e, k in zip(edges[:-1], edges[1:], labs, strict=True):
                lp += _stacked_log_marginal(z[s:e], params, k, 0.5)
                lp += params.duration(np.array([float(e - s)]))[0, k]
            log_w.append(lp)
            starts.append(edges[1:-1])
    w = np.exp(np.array(log_w) - max(log_w))
    w /= w.sum()
    p = np.zeros(len(z) + 1)
    for wi, st in zip(w, starts, strict=True):
        p[st] += wi
    edges = np.arange(1, len(z)) * 40
    np.testing.assert_allclose(proba[edges], p[1 : len(z)], atol=1e-9)
    assert np.all(proba[np.setdiff1d(np.arange(len(x)), edges)] == 0)


def test_semi_supervised_recovers_planted_changes():
    X, B, L = planted(6, seed=2)
    Xt, Bt, _ = planted(3, seed=3)
    seg = get_segmenter("em_changepoint").fit(X, B, L, dt=DT)
    assert seg.emission_weight_ in WEIGHT_GRID and len(seg.weight_scores_) == len(WEIGHT_GRID)
    assert seg.history_ == []
    assert f_score(Bt, seg.predict(Xt, dt=DT), margin=10).f >= 0.9


def test_without_states_the_label_names_do_not_matter():
    X, B, L = planted(4, seed=4)
    Xt, _, _ = planted(2, seed=5)
    a = ChangepointHSMMSegmenter(states="none").fit(X, B, L, dt=DT).predict(Xt, dt=DT)
    other = [["same"] * len(lab) for lab in L]
    b = ChangepointHSMMSegmenter(states="none").fit(X, B, other, dt=DT).predict(Xt, dt=DT)
    c = ChangepointHSMMSegmenter().fit(X, B, dt=DT)  # boundaries alone: one state
    assert c.n_primitives_ == 1
    for u, v, w in zip(a, b, c.predict(Xt, dt=DT), strict=True):
        np.testing.assert_array_equal(u, v)
        np.testing.assert_array_equal(u, w)


def recurring(n_traj: int, seed: int):
    """Three activities at fixed levels (one of them at a level that varies per segment)."""
    rng = np.random.default_rng(seed)
    levels = np.array([[0.0, 0.0], [1.0, -1.0], [-1.0, 1.0]])
    X, B, L = [], [], []
    for _ in range(n_traj):
        order = [int(rng.integers(3))]
        while len(order) < 5:
            order.append(int(rng.choice([k for k in range(3) if k != order[-1]])))
        parts, bounds, t = [], [], 0
        for k in order:
            n = int(rng.integers(100, 200))
            level = levels[k] + (rng.normal(0.0, 0.5, size=2) if k == 0 else 0.0)
            parts.append(level + 0.03 * rng.standard_normal((n, 2)))
            t += n
            bounds.append(t)
        X.append(gaussian_filter1d(np.concatenate(parts), 5.0, axis=0, mode="nearest"))
        B.append(np.array(bounds[:-1]))
        L.append([f"act{k}" for k in order])
    return X, B, L


def test_states_from_labels_learn_each_label_and_name_the_segments():
    X, B, L = recurring(6, seed=14)
    Xt, Bt, Lt = recurring(3, seed=15)
    seg = ChangepointHSMMSegmenter().fit(X, B, L, dt=DT)
    assert seg.state_names_ == ["act0", "act1", "act2"] and seg.n_primitives_ == 3
    # act0's levels vary (sd 0.5), the others' do not: the between-segment
    # variances of the position features (the first two) learned for act0 are
    # far larger
    spread = np.diagonal(seg.cp_between_, axis1=1, axis2=2)[:, :2].sum(axis=1)
    assert spread[0] > 10 * max(spread[1], spread[2])
    assert f_score(Bt, seg.predict(Xt, dt=DT), margin=10).f >= 0.9
    assert seg.predict_labels(Xt, dt=DT) == Lt


def test_unsupervised_em_recovers_planted_changes():
    X, _, _ = planted(6, seed=6)
    Xt, Bt, _ = planted(3, seed=7)
    assert ChangepointHSMMSegmenter().fit(X, dt=DT).emission_weight_ == UNSUPERVISED_WEIGHT
    # the planted bins are nearly independent draws, so a weight above the
    # default's 0.1 (set for real recordings, whose bins are strongly correlated)
    start = ChangepointHSMMSegmenter(emission_weight=0.3, n_iter=0).fit(X, dt=DT)
    seg = ChangepointHSMMSegmenter(emission_weight=0.3).fit(X, dt=DT)
    assert len(seg.history_) >= 2
    f_start = f_score(Bt, start.predict(Xt, dt=DT), margin=10).f
    f_em = f_score(Bt, seg.predict(Xt, dt=DT), margin=10).f
    assert f_em >= 0.9 and f_em > f_start
    # the learned segment length is near the planted one (100-200 samples: 10-20 bins)
    assert 10.0 < np.exp(seg.cp_dur_mu_[0]) < 20.0


@pytest.mark.parametrize("start", ["none", "labels"])
def test_em_does_not_decrease_its_objective(start):
    X, B, L = planted(4, seed=8)
    seg = ChangepointHSMMSegmenter(init=start, emission_weight=0.3, n_iter=8, tol=0.0, refine=True)
    seg.fit(X, B if start == "labels" else None, dt=DT)
    h = np.array(seg.history_)
    assert len(h) >= 3
    # exact M-steps (MAP under the shrinkage priors) except the floor on the
    # log-duration spread; allow rounding only
    assert np.all(np.diff(h) > -1e-6 * abs(h[0]))


def test_one_training_trajectory_uses_the_fixed_weight():
    X, B, L = planted(1, seed=9)
    seg = ChangepointHSMMSegmenter().fit(X, B, L, dt=DT)
    assert seg.emission_weight_ == UNSUPERVISED_WEIGHT


def test_short_input_is_one_segment():
    X, B, L = planted(3, seed=10)
    seg = ChangepointHSMMSegmenter(emission_weight=0.3).fit(X, B, L, dt=DT)
    x = X[0][:15]  # under two bins of 10 samples
    assert len(seg.predict([x], dt=DT)[0]) == 0
    assert np.all(seg.predict_proba([x], dt=DT)[0] == 0)
    assert len(seg.predict_labels([x], dt=DT)[0]) == 1


def test_save_load_gives_the_same_segmentation(tmp_path):
    X, B, L = planted(3, seed=11)
    seg = ChangepointHSMMSegmenter().fit(X, B, L, dt=DT)
    seg.save(tmp_path / "cp.npz")
    back = ChangepointHSMMSegmenter.load(tmp_path / "cp.npz")
    for u, v in zip(seg.predict(X, dt=DT), back.predict(X, dt=DT), strict=True):
        np.testing.assert_array_equal(u, v)
    np.testing.assert_allclose(seg.predict_proba(X[:1], dt=DT)[0], back.predict_proba(X[:1])[0])


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"init": "kmeans"}, "init must be"),
        ({"states": "kmeans"}, "states must be"),
        ({"emission_weight": 0.0}, "emission_weight must be"),
        ({"emission_weight": "cv"}, "emission_weight must be"),
        ({"n_iter": -1}, "n_iter must be"),
        ({"cov_prior_strength": -1.0}, "cov_prior_strength must be"),
    ],
)
def test_bad_settings(kwargs, match):
    X, B, L = planted(2, seed=12)
    with pytest.raises(ValueError, match=match):
        ChangepointHSMMSegmenter(**kwargs).fit(X, B, L, dt=DT)


def test_bad_input():
    X, B, L = planted(2, seed=13)
    with pytest.raises(ValueError, match="needs training boundaries"):
        ChangepointHSMMSegmenter(init="labels").fit(X, dt=DT)
    with pytest.raises(ValueError, match="max_duration_s needs the data's dt"):
        ChangepointHSMMSegmenter(max_duration_s=3.0).fit(X, B, L)
    with pytest.raises(ValueError, match=r"X\[1\] has 12 samples"):
        ChangepointHSMMSegmenter().fit([X[0], X[1][:12]], dt=DT)
    bad = [X[0].copy()]
    bad[0][5, 1] = np.nan
    with pytest.raises(ValueError, match="NaN|finite"):
        ChangepointHSMMSegmenter().fit(bad, dt=DT)


def test_scores_in_chunks_equal_scores_at_once(monkeypatch):
    import probseg.segmenters.em_hsmm.changepoint as cp

    rng = np.random.default_rng(20)
    params = _random_params(rng, 3, k=2)
    z = rng.standard_normal((30, 3))
    lat = grid_lattice(30, 1, 12)
    seg = ChangepointHSMMSegmenter()
    whole = seg._scores(params, z, lat, 0.4)
    monkeypatch.setattr(cp, "_CHUNK", 7)
    np.testing.assert_allclose(seg._scores(params, z, lat, 0.4), whole, rtol=1e-12, atol=1e-12)
