"""The EM / HSMM library learner (Lioutikov et al. 2017) of ``probseg.segmenters.em_hsmm``.

Data: tasks stitched (rest regime) from a known Cartesian library of four
primitives, each of which pauses in the middle (minimum-jerk to a via-point,
a rest, minimum-jerk onwards), so that speed minima are not all boundaries.
Protocol for the comparison with the zero-velocity baseline: both segmenters
are fitted on the same training trajectories *without* boundaries (the
unsupervised protocol; so ``zvc`` keeps its default settings, untuned) and
scored on held-out tasks at the default margin of 0.1 s.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch

from probseg.library import PrimitiveLibrary
from probseg.metrics import f_score, label_scores
from probseg.promp import ProMP
from probseg.segmenters.base import get_segmenter
from probseg.segmenters.em_hsmm import EMHSMMSegmenter, em, search
from probseg.segmenters.em_hsmm.lattice import brute_force_log_z, build_lattice, logsumexp
from probseg.segmenters.em_hsmm.pyro_model import PyroHSMM
from probseg.segmenters.em_hsmm.scoring import SegmentStats, segment_scores
from probseg.stitch import StitchConfig, stitch

DT = 0.01
POINTS = {"A": (0.0, 0.0, 0.0), "B": (0.4, 0.0, 0.0), "C": (0.2, 0.35, 0.1)}
EDGES = {"ab": ("A", "B"), "bc": ("B", "C"), "ca": ("C", "A"), "ba": ("B", "A")}
N_TRAIN, N_TEST = 25, 15


def min_jerk(a, b, n):
    s = np.linspace(0.0, 1.0, n)
    s = 10 * s**3 - 15 * s**4 + 6 * s**5
    return a + (b - a)[None] * s[:, None]


def pause_demos(n_demos=10, seed=0):
    """Demonstrations that rest 0.15-0.3 s at a via-point in their middle."""
    rng = np.random.default_rng(seed)
    demos = {}
    for e, (name, (a, b)) in enumerate(EDGES.items()):
        pa, pb = np.array(POINTS[a]), np.array(POINTS[b])
        off = np.array([0.0, 0.0, 0.08 + 0.04 * e])
        off[e % 2] += 0.05
        via = 0.5 * (pa + pb) + off
        demos[name] = []
        for _ in range(n_demos):
            n1, n2 = (int(v) for v in rng.integers(50, 80, size=2))
            rest = int(rng.integers(15, 30))
            v = via + 0.005 * rng.standard_normal(3)
            y = np.vstack(
                [
                    min_jerk(pa + 0.004 * rng.standard_normal(3), v, n1),
                    np.repeat(v[None], rest, axis=0),
                    min_jerk(v, pb + 0.004 * rng.standard_normal(3), n2),
                ]
            )
            demos[name].append(y)
    return demos


@pytest.fixture(scope="module")
def pause_library():
    return PrimitiveLibrary(pause_demos(), "cartesian", ["x", "y", "z"], dt=DT, n_basis=15)


@pytest.fixture(scope="module")
def pause_data(pause_library):
    cfg = StitchConfig(regime="rest", n_primitives=(3, 5))
    train = stitch(pause_library, N_TRAIN, seed=1, config=cfg, dtype=np.float64)
    test = stitch(pause_library, N_TEST, seed=2, config=cfg, dtype=np.float64)
    return train, test


FAST = {"init_trajectories": N_TRAIN, "n_restarts": 2}


@pytest.fixture(scope="module")
def learned(pause_data):
    """The model fitted (K chosen by the model) on the pause data."""
    return EMHSMMSegmenter(**FAST).fit(pause_data[0])


def random_model(k, d, b, rng):
    a = rng.standard_normal((k, d * b, d * b))
    sigma = a @ a.transpose(0, 2, 1) * 0.01 + 0.01 * np.eye(d * b)
    pi = rng.dirichlet(np.ones(k))
    tr = rng.dirichlet(np.ones(k), size=k)
    return em.HSMMParams(
        mu=rng.standard_normal((k, d * b)),
        sigma=sigma,
        noise=rng.uniform(0.01, 0.05, d),
        log_pi=np.log(pi),
        log_a=np.log(tr),
        dur_mean=np.log(rng.uniform(5, 15, k)),
        dur_std=rng.uniform(0.2, 0.5, k),
    )


# ------------------------------------------------------------ exact inference
def test_forward_recursion_equals_brute_force_enumeration():
    rng = np.random.default_rng(0)
    cuts = [np.array([4, 9, 13, 20]), np.array([6, 11]), np.zeros(0, dtype=np.int64)]
    lengths = [26, 18, 7]
    lat = build_lattice(cuts, lengths, min_duration=3, max_duration=17, max_span=3)
    k = 3
    scores = rng.normal(-5.0, 3.0, size=(lat.n_segments, k))
    log_pi = np.log(rng.dirichlet(np.ones(k)))
    log_a = np.log(rng.dirichlet(np.ones(k), size=k))
    log_z, gamma, first, xi = lat.forward_backward(scores, log_pi, log_a)
    for n in range(lat.n_traj):
        assert log_z[n] == pytest.approx(brute_force_log_z(lat, n, scores, log_pi, log_a), abs=1e-9)
    # responsibilities: every sample is covered by exactly one segment in expectation
    for n, t in enumerate(lengths):
        cover = np.zeros(t)
        for sid in np.flatnonzero(lat.seg_traj == n):
            cover[lat.seg_start[sid] : lat.seg_end[sid]] += gamma[sid].sum()
        np.testing.assert_allclose(cover, 1.0, atol=1e-10)
    np.testing.assert_allclose(first.sum(), lat.n_traj)
    # the expected counts are the gradients of log Z (central differences of the
    # brute-force enumeration): first = d/d log_pi, xi = d/d log_a, gamma = d/d scores
    eps = 1e-5

    def brute(sc=scores, lp=log_pi, la=log_a):
        return sum(brute_force_log_z(lat, n, sc, lp, la) for n in range(lat.n_traj))

    for i in range(k):
        d = np.zeros(k)
        d[i] = eps
        assert first[i] == pytest.approx((brute(lp=log_pi + d) - brute(lp=log_pi - d)) / (2 * eps))
        for j in range(k):
            d2 = np.zeros((k, k))
            d2[i, j] = eps
            num = (brute(la=log_a + d2) - brute(la=log_a - d2)) / (2 * eps)
            assert xi[i, j] == pytest.approx(num, abs=1e-6)
    for sid in (0, lat.n_segments // 2, lat.n_segments - 1):
        d3 = np.zeros_like(scores)
        d3[sid, 1] = eps
        num = (brute(sc=scores + d3) - brute(sc=scores - d3)) / (2 * eps)
        assert gamma[sid, 1] == pytest.approx(num, abs=1e-6)
    # Viterbi: the best path's score is the largest of all enumerated ones
    paths, best = lat.viterbi(scores, log_pi, log_a)
    for n, path in enumerate(paths):
        lp = log_pi[path[0][1]] + sum(scores[s, lab] for s, lab in path)
        lp += sum(log_a[a[1], b[1]] for a, b in zip(path[:-1], path[1:], strict=True))
        assert lp == pytest.approx(best[n])
        assert best[n] == pytest.approx(brute_force_log_z(lat, n, scores, log_pi, log_a, "max"))


def test_unreachable_lattice_falls_back_to_every_edge():
    # a gap longer than max_duration: the trajectory keeps all edges and one segmentation
    lat = build_lattice([np.array([5])], [40], min_duration=3, max_duration=10, max_span=2)
    assert lat.n_segments == 3
    log_z, *_ = lat.forward_backward(np.zeros((3, 1)), np.zeros(1), np.zeros((1, 1)))
    assert np.isfinite(log_z[0])


def test_segment_scores_are_the_promp_marginal():
    rng = np.random.default_rng(1)
    d, b, k = 3, 6, 2
    X = [rng.standard_normal((50, d)).cumsum(0) * 0.1 for _ in range(2)]
    lat = build_lattice([np.array([17, 30]), np.array([22])], [50, 50], 1, 100, 3)
    params = random_model(k, d, b, rng)
    sc = segment_scores(SegmentStats(X, lat, b, None), params.mu, params.chol(), params.noise)
    for sid in range(lat.n_segments):
        y = X[lat.seg_traj[sid]][lat.seg_start[sid] : lat.seg_end[sid]]
        for j in range(k):
            p = ProMP.from_params(params.mu[j], params.sigma[j], d, b, obs_var=params.noise)
            assert sc[sid, j] == pytest.approx(p.log_likelihood(y), rel=1e-10)


def test_weight_posteriors_are_bayesian_linear_regression():
    """accumulate sums the exact posterior N(m, P) of each segment's weights (dense reference)."""
    from probseg.promp import rbf_basis
    from probseg.segmenters.em_hsmm.scoring import accumulate

    rng = np.random.default_rng(3)
    d, b, k = 2, 5, 3
    X = [rng.standard_normal((40, d)).cumsum(0) * 0.1]
    lat = build_lattice([np.array([13, 27])], [40], 1, 100, 2)
    params = random_model(k, d, b, rng)
    stats = SegmentStats(X, lat, b, None)
    gamma = rng.uniform(0.0, 1.0, (lat.n_segments, k))
    acc = accumulate(stats, gamma, params.mu, params.chol(), params.noise, threshold=0.0)
    sum_w = np.zeros((k, d * b))
    sum_ww = np.zeros((k, d * b, d * b))
    for sid in range(lat.n_segments):
        y = X[0][lat.seg_start[sid] : lat.seg_end[sid]]
        n = len(y)
        psi = np.kron(np.eye(d), rbf_basis(np.linspace(0.0, 1.0, n), b))
        r_inv = np.kron(np.diag(1.0 / params.noise), np.eye(n))
        for j in range(k):
            prec = np.linalg.inv(params.sigma[j]) + psi.T @ r_inv @ psi
            cov = np.linalg.inv(prec)
            rhs = np.linalg.solve(params.sigma[j], params.mu[j]) + psi.T @ r_inv @ y.T.reshape(-1)
            m = cov @ rhs
            sum_w[j] += gamma[sid, j] * m
            sum_ww[j] += gamma[sid, j] * (np.outer(m, m) + cov)
    np.testing.assert_allclose(acc.count, gamma.sum(axis=0), rtol=1e-12)
    np.testing.assert_allclose(acc.sum_w, sum_w, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(acc.sum_ww, sum_ww, rtol=1e-8, atol=1e-10)


# ------------------------------------------------------------------- Pyro
def test_pyro_scoring_program_matches_the_numpy_e_step():
    rng = np.random.default_rng(2)
    d, b, k = 2, 4, 2
    X = [rng.standard_normal((24, d)).cumsum(0) * 0.2, rng.standard_normal((15, d)).cumsum(0)]
    lat = build_lattice([np.array([6, 12, 17]), np.array([7])], [24, 15], 3, 20, 3)
    params = random_model(k, d, b, rng)
    stats = SegmentStats(X, lat, b, None)
    scores = em.segment_log_scores(stats, params)
    log_z, *_ = lat.forward_backward(scores, params.log_pi, params.log_a)
    model = PyroHSMM(params, b)
    from pyro import poutine

    tr = poutine.trace(model.model).get_trace(X, lat)
    assert {"trajectory_0", "trajectory_1"} <= set(tr.nodes)
    assert float(tr.log_prob_sum()) == pytest.approx(float(log_z.sum()), rel=1e-9)
    assert model.log_marginal(X, lat) == pytest.approx(float(log_z.sum()), rel=1e-9)
    # and against enumeration of every segmentation
    brute = sum(brute_force_log_z(lat, n, scores, params.log_pi, params.log_a) for n in range(2))
    assert model.log_marginal(X, lat) == pytest.approx(brute, rel=1e-9)


def test_pyro_scores_the_learned_model_like_the_fit(pause_data, learned):
    # one short trajectory: the Pyro path builds the full covariance of every segment
    x = pause_data[1].trajectories("cartesian")[0][:260]
    lat, arrays = learned.lattice([x], dt=DT)
    pyro_ll = learned.pyro_model().log_marginal(arrays, lat)
    assert pyro_ll == pytest.approx(learned.log_likelihood([x], dt=DT), rel=1e-8)


def test_pyro_generates_trajectories_with_a_seed(learned):
    state = torch.random.get_rng_state()
    traj, bounds, labels = learned.sample_trajectory(4, seed=3)
    assert torch.equal(state, torch.random.get_rng_state()), "the global torch RNG is untouched"
    again = learned.sample_trajectory(4, seed=3)
    np.testing.assert_array_equal(traj, again[0])
    assert traj.ndim == 2 and traj.shape[1] == 3 and np.all(np.isfinite(traj))
    assert len(labels) == 4 and len(bounds) == 3 and np.all(np.diff(bounds) > 0)
    assert set(labels) <= set(learned.primitive_names)
    # the trace holds the sample sites of the generative story
    from pyro import poutine

    tr = poutine.trace(learned.pyro_model().generate).get_trace(2)
    assert {"k_0", "d_0", "y_0", "k_1", "d_1", "y_1"} <= set(tr.nodes)
    # segments look like their primitive: the first segment is near its ProMP's mean
    promp = learned.promps()[labels[0]]
    seg = traj[: bounds[0]]
    err = np.abs(seg - promp.mean_trajectory(len(seg))).max()
    assert err < 10 * np.sqrt(promp.var_trajectory(len(seg), with_noise=True).max())


# ---------------------------------------------------------------------- EM
@pytest.mark.parametrize("seed", [0, 1])
def test_em_objective_never_decreases_at_fixed_k(pause_data, seed):
    seg = EMHSMMSegmenter(
        n_primitives=4, init_trajectories=N_TRAIN, n_iter=12, tol=1e-12, n_restarts=1, seed=seed
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # it stops at n_iter on purpose
        seg.fit(pause_data[0])
    h = np.array(seg.history_)
    assert len(h) == 13 and seg.n_primitives_ == 4
    # MAP EM: log-likelihood plus log-prior, monotone up to round-off
    assert np.all(np.diff(h) >= -1e-9 * np.abs(h[1:])), np.diff(h)
    assert h[-1] > h[0]
    assert seg.objective_ == h[-1]


def test_recovers_boundaries_primitives_and_labels(pause_data, learned):
    train, test = pause_data
    pred = learned.predict(test)
    labels = learned.predict_labels(test)
    f = f_score(test.boundaries, pred, margin_s=0.1, dt=DT)
    lengths = [len(x) for x in test.trajectories("cartesian")]
    ari = label_scores(test.boundaries, test.labels, pred, labels, lengths).ari
    zvc = get_segmenter("zvc").fit(train.trajectories("cartesian"), dt=DT)  # no boundaries
    fz = f_score(test.boundaries, zvc.predict(test), margin_s=0.1, dt=DT)
    print(f"\nem_hsmm: F={f.f:.3f} K={learned.n_primitives_} ARI={ari:.3f}; zvc: F={fz.f:.3f}")
    assert fz.precision < 0.7, "the pauses must put speed minima inside the primitives"
    assert f.f >= 0.9
    assert f.f > fz.f
    assert learned.n_primitives_ == len(EDGES)
    assert ari >= 0.9
    assert learned.converged_


def _check_search(log, b: int, n_restarts: int):
    """The starts and accepted moves of the search at basis size ``b``."""
    runs = [r for r in log if r["n_basis"] == b]
    starts = [r for r in runs if r["move"] == "start"]
    assert len(starts) == n_restarts
    best = max(starts, key=lambda r: r["bic"])
    assert best["accepted"] and sum(r["accepted"] for r in starts) == 1
    # accepted moves raise the BIC, one after another
    moves = [r["bic"] for r in runs if r["accepted"] and r["move"] not in ("start", "final")]
    assert all(y > x for x, y in zip([best["bic"], *moves], moves, strict=False))


def test_model_selection_starts_overcomplete_and_keeps_the_best_bic(learned):
    log = learned.search_log_
    assert log[0]["move"] == "start" and log[-1]["move"] in ("final", "from n_basis=10")
    assert max(r["n_primitives"] for r in log) > learned.n_primitives_
    # basis_search="smallest": the search runs at 10 only, its model is carried to 15
    _check_search(log, 10, learned.n_restarts)
    assert [r["move"] for r in log if r["n_basis"] == 15] == ["from n_basis=10"]
    # the basis size is chosen by BIC too: the best of the two wins
    ranked = [r for r in log if r["move"] in ("final", "from n_basis=10")]
    assert {r["n_basis"] for r in ranked} == {10, 15} and learned.n_basis_ in (10, 15)
    assert learned.bic_ == pytest.approx(max(r["bic"] for r in ranked))
    k, d, b = 4, 3, 15
    assert search.n_parameters(k, d, b) == k * (2 * d * b + 2) + k * (k - 1) + k - 1


def test_bic_counts_the_covariance_as_asked():
    k, d, b, lam = 3, 2, 5, 2.0
    db = d * b
    counts = np.array([4.0, 10.0, 0.5])
    diag = search.n_parameters(k, d, b)
    full = search.n_parameters(k, d, b, covariance="full")
    assert full == diag + k * db * (db - 1) / 2
    # effective: every covariance entry weighted by n_k / (n_k + lambda), written out
    share = counts / (counts + lam)
    expect = k * db + np.sum(share) * db * (db + 1) / 2 + 2 * k + k * (k - 1) + (k - 1)
    eff = search.n_parameters(k, d, b, covariance="effective", counts=counts, cov_strength=lam)
    assert eff == pytest.approx(expect, rel=1e-12)
    # no prior: the effective count is the full count; a strong prior pulls it under it
    free = search.n_parameters(k, d, b, covariance="effective", counts=counts, cov_strength=0.0)
    assert free == pytest.approx(full)
    assert eff < full
    with pytest.raises(ValueError, match="covariance must be one of"):
        search.n_parameters(k, d, b, covariance="dense")
    with pytest.raises(ValueError, match="needs the expected count of every primitive"):
        search.n_parameters(k, d, b, covariance="effective", counts=counts[:2])


def test_a_larger_covariance_count_asks_more_evidence(pause_data, learned):
    seg = EMHSMMSegmenter(**{**FAST, "bic_covariance": "full"}).fit(pause_data[0])
    assert seg.n_primitives_ <= learned.n_primitives_
    # the BIC it reports is the full count's, recomputed from the fitted model
    d, b = seg.mu_.shape[1] // seg.n_basis_, seg.n_basis_
    n_seg = seg.counts_.sum()
    n_par = search.n_parameters(seg.n_primitives_, d, b, covariance="full")
    assert seg.bic_ == pytest.approx(seg.log_likelihood_ - 0.5 * n_par * np.log(n_seg), rel=1e-9)
    with pytest.raises(ValueError, match="bic_covariance must be one of"):
        EMHSMMSegmenter(bic_covariance="dense").fit(pause_data[0])


def test_every_basis_size_searched_on_request(pause_data, learned):
    seg = EMHSMMSegmenter(**{**FAST, "basis_search": "each"}).fit(pause_data[0])
    log = seg.search_log_
    for b in (10, 15):
        _check_search(log, b, seg.n_restarts)
    finals = [r for r in log if r["move"] == "final"]
    assert {r["n_basis"] for r in finals} == {10, 15}
    assert seg.bic_ == pytest.approx(max(r["bic"] for r in finals))
    # the search at 10 is the same in both modes
    first = [r for r in log if r["n_basis"] == 10]
    assert first == [r for r in learned.search_log_ if r["n_basis"] == 10]
    with pytest.raises(ValueError, match="basis_search must be 'smallest' or 'each'"):
        EMHSMMSegmenter(basis_search="all").fit(pause_data[0])


def test_split_and_merge_moves_give_valid_models():
    rng = np.random.default_rng(4)
    params = random_model(3, 2, 4, rng)
    acc = em.Accumulator(3, 2, 4)
    acc.count[:] = [5.0, 3.0, 2.0]
    acc.sum_w[:] = params.mu * acc.count[:, None]
    acc.sum_ww[:] = params.sigma * acc.count[:, None, None] + np.einsum(
        "k,ki,kj->kij", acc.count, params.mu, params.mu
    )
    acc.sum_logd[:] = params.dur_mean * acc.count
    acc.sum_logd2[:] = (params.dur_mean**2 + params.dur_std**2) * acc.count
    priors = em.Priors(1.0, np.full(2, 0.1), 0.5, np.full(2, 1e-4), 0.02, 4)
    merged = em.merge_pair(params, acc, 0, 2, priors)
    assert merged.n_primitives == 2 and merged.is_finite()
    np.testing.assert_allclose(np.exp(merged.log_pi).sum(), 1.0)
    np.testing.assert_allclose(np.exp(merged.log_a).sum(axis=1), 1.0)
    np.linalg.cholesky(merged.sigma)
    sub = params.subset([2, 0])
    np.testing.assert_array_equal(sub.mu, params.mu[[2, 0]])
    np.testing.assert_allclose(np.exp(sub.log_a).sum(axis=1), 1.0)


def test_predict_is_deterministic_and_labels_name_learned_primitives(pause_data, learned):
    test = pause_data[1]
    labels = learned.predict_labels(test)
    assert {s for lab in labels for s in lab} <= set(learned.primitive_names)
    assert learned.primitive_names == [f"p{k}" for k in range(learned.n_primitives_)]
    assert np.all(np.diff(learned.counts_) <= 0), "p0 is the most used primitive"
    for a, b in zip(learned.predict(test), learned.predict(test), strict=True):
        np.testing.assert_array_equal(a, b)
    assert np.isfinite(learned.log_likelihood(test))


def test_worker_processes_give_the_same_model(pause_data):
    kw = dict(init_primitives=12, init_trajectories=8, n_iter=4, tol=1e-2, max_moves=2, seed=5)
    X = pause_data[0].trajectories("cartesian")[:8]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        one = EMHSMMSegmenter(n_jobs=1, **kw).fit(X, dt=DT)
        two = EMHSMMSegmenter(n_jobs=2, **kw).fit(X, dt=DT)
    np.testing.assert_array_equal(one.mu_, two.mu_)
    assert one.n_basis_ == two.n_basis_ and one.search_log_ == two.search_log_


def test_categorical_primitive_choice_without_transitions(pause_data):
    seg = EMHSMMSegmenter(n_primitives=4, transitions=False, n_iter=5, tol=1e-3, n_restarts=1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        seg.fit(pause_data[0])
    np.testing.assert_allclose(np.exp(seg.log_a_), np.exp(seg.log_pi_)[None].repeat(4, 0))
    check_boundaries_valid(seg.predict(pause_data[1]), pause_data[1])


def check_boundaries_valid(pred, ds):
    for b, x in zip(pred, ds.trajectories("cartesian"), strict=True):
        assert b.dtype == np.int64 and np.all(np.diff(b) > 0) and np.all((b > 0) & (b < len(x)))


# ---------------------------------------------------------------- library
def test_learned_library_feeds_the_stitcher(learned, tmp_path):
    lib = learned.to_library(n_demos=5, seed=0)
    assert isinstance(lib, PrimitiveLibrary)
    assert lib.names == learned.primitive_names and lib.space == "cartesian"
    assert lib.dof_names == ["x", "y", "z"] and lib.dt == DT
    for k, name in enumerate(lib.names):
        np.testing.assert_array_equal(lib.promps[name].mu_w_, learned.mu_[k])
        np.testing.assert_array_equal(lib.promps[name].sigma_w_, learned.sigma_[k])
    assert lib.transitions.any(axis=1).all()
    ds = stitch(lib, 3, seed=0)
    assert len(ds) == 3 and set(sum(ds.labels, [])) <= set(lib.names)
    lib.save(tmp_path / "lib.npz")
    again = PrimitiveLibrary.load(tmp_path / "lib.npz")
    np.testing.assert_array_equal(again.promps["p0"].mu_w_, learned.mu_[0])
    assert again.settings["em_hsmm"]["transition"] == np.exp(learned.log_a_).tolist()


def test_joint_space_view():
    from probseg.library import load_library

    lib = load_library("sandwich", n_demos=4)
    ds = stitch(lib, 4, seed=0, config=StitchConfig(n_primitives=(3, 3)), dtype=np.float64)
    seg = EMHSMMSegmenter(n_primitives=3, view="joint", n_basis=6, n_iter=3, tol=1e-2, n_restarts=1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        seg.fit(ds)
    assert seg.n_dofs_ == 7 and seg.space_ == "joint"
    check_boundaries_valid(seg.predict(ds), ds)
    lib2 = seg.to_library(n_demos=3)
    assert lib2.space == "joint" and lib2.n_dofs == 7 and lib2.dof_names == ds.dof_names["joint"]


# -------------------------------------------------------------- bad input
def test_too_few_candidates_for_the_requested_model():
    x = min_jerk(np.zeros(2), np.ones(2), 60)
    with pytest.raises(ValueError, match="too few candidate segments for n_primitives=5"):
        EMHSMMSegmenter(n_primitives=5).fit([x], dt=DT)


def test_too_few_trajectories_shrink_the_initial_library():
    # one trajectory, few lattice segments: documented fallback, a smaller start
    x = np.vstack([min_jerk(np.zeros(2), np.ones(2), 60), min_jerk(np.ones(2), np.zeros(2), 60)])
    seg = EMHSMMSegmenter(n_restarts=1, max_moves=2).fit([x], dt=DT)
    assert 1 <= seg.n_primitives_ and np.all(np.isfinite(seg.mu_))
    assert seg.search_log_[0]["n_primitives"] <= 100


def test_constant_signal_is_refused_and_constant_dofs_fall_back(pause_data):
    with pytest.raises(ValueError, match="no movement"):
        EMHSMMSegmenter().fit([np.ones((80, 3)), np.ones((90, 3))], dt=DT)
    # a DoF that never moves (and segments that rest) still give a finite library
    X = [x.copy() for x in pause_data[0].trajectories("cartesian")[:10]]
    for x in X:
        x[:, 2] = 0.25
    X.append(np.full((120, 3), 0.3))
    seg = EMHSMMSegmenter(n_primitives=3, n_iter=5, tol=1e-3, n_restarts=1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        seg.fit(X, dt=DT)
    for name in ("mu_", "sigma_", "noise_", "log_pi_", "log_a_", "dur_mean_", "dur_std_"):
        assert np.all(np.isfinite(getattr(seg, name))), name
    assert np.all(seg.noise_ > 0)
    assert np.all(np.linalg.eigvalsh(seg.sigma_) > 0)
    check_boundaries_valid(seg.predict(X[:3], dt=DT), _Wrap(X[:3]))


class _Wrap:
    def __init__(self, X):
        self.X = X

    def trajectories(self, view):
        return self.X


def test_nan_and_mixed_dofs_are_refused(pause_data):
    X = [x.copy() for x in pause_data[0].trajectories("cartesian")[:4]]
    X[1][10, 0] = np.nan
    with pytest.raises(ValueError, match="finite"):
        EMHSMMSegmenter().fit(X, dt=DT)
    X[1][10, 0] = 0.0
    with pytest.raises(ValueError, match="same number of DoFs"):
        EMHSMMSegmenter().fit([X[0], X[1][:, :2]], dt=DT)
    for bad in (1, (), (12, 1), 2.5):
        with pytest.raises(ValueError, match="n_basis"):
            EMHSMMSegmenter(n_basis=bad).fit(X, dt=DT)
    with pytest.raises(ValueError, match="samples"):
        EMHSMMSegmenter().fit(X)  # settings in seconds need a dt


def test_logsumexp_of_empty_mass_is_minus_infinity():
    out = logsumexp(np.array([[-np.inf, -np.inf], [0.0, np.log(3.0)]]), axis=1)
    assert out[0] == -np.inf and out[1] == pytest.approx(np.log(4.0))


# ------------------------------------------------------------- benchmark
def test_scaling_benchmark_runs_at_a_tiny_size(capsys):
    from benchmarks import em_scaling

    assert em_scaling.main(["--sizes", "3,5", "--n-test", "2", "--tiny", "--jobs", "1"]) == 0
    out = capsys.readouterr().out
    assert "fit time grows as n^" in out and "zvc_F" in out


def test_candidate_columns_take_the_cuts_from_the_positions(pause_data):

    rng = np.random.default_rng(3)
    X = pause_data[0].trajectories("cartesian")[:6]
    noisy = [np.hstack([x, 0.05 * rng.standard_normal((len(x), 1))]) for x in X]
    kw = dict(init_primitives=12, init_trajectories=6, n_iter=4, tol=1e-2, max_moves=2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        seg = EMHSMMSegmenter(candidate_columns=3, **kw).fit(noisy, dt=DT)
    # the lattice's nodes are the cut candidates of the positions alone
    lat = seg._lattice(noisy, 1, 10**6)
    lat_pos = seg._lattice(X, 1, 10**6)
    assert [n.tolist() for n in lat.nodes] == [n.tolist() for n in lat_pos.nodes]
    # while with every column the noise moves them
    every = EMHSMMSegmenter(**kw).set_params()
    every.spacing_, every.smooth_ = seg.spacing_, seg.smooth_
    lat_all = every._lattice(noisy, 1, 10**6)
    assert [n.tolist() for n in lat_all.nodes] != [n.tolist() for n in lat.nodes]
    assert seg.n_dofs_ == 4 and seg.mu_.shape[1] == 4 * seg.n_basis_  # the ProMPs model all 4
    with pytest.raises(ValueError, match="candidate_columns=5 but the trajectories have 4"):
        EMHSMMSegmenter(candidate_columns=5, **kw).fit(noisy, dt=DT)
    with pytest.raises(ValueError, match="candidate_columns must be an integer"):
        EMHSMMSegmenter(candidate_columns=0, **kw).fit(noisy, dt=DT)


def test_boundary_posterior_is_one_minus_the_mass_of_segmentations_without_the_cut(
    pause_data, learned
):
    """predict_proba at a candidate node c equals 1 - Z(no segment starts at c) / Z,
    computed by a second forward pass with those segments removed."""
    X = pause_data[1].trajectories("cartesian")[:2]
    probs = learned.predict_proba(X)
    lat, Xw = learned.lattice(X)  # on the working grid
    grid = learned._grid(X)
    assert [len(x) for x in Xw] == [len(x) for x in grid.X]
    params = learned._params()
    scores = em.segment_log_scores(SegmentStats(Xw, lat, int(learned.n_basis_), None), params)
    log_z, _, _, _ = lat.forward_backward(scores, params.log_pi, params.log_a)
    for n, p in enumerate(probs):
        assert p.shape == (len(X[n]),) and np.all((p >= 0) & (p <= 1))
        nodes = lat.nodes[n][1:-1]
        at = grid.boundaries(n, nodes)  # full-rate samples of the working nodes
        assert np.all(np.diff(at) > 0)
        assert np.all(p[np.setdiff1d(np.arange(len(p)), at)] == 0)  # mass on the nodes only
        for c, full in list(zip(nodes, at, strict=True))[:: max(1, len(nodes) // 6)]:
            cut = scores.copy()
            cut[(lat.seg_traj == n) & (lat.seg_start == c)] = -np.inf
            log_z_without, _, _, _ = lat.forward_backward(cut, params.log_pi, params.log_a)
            ref = -np.expm1(log_z_without[n] - log_z[n])
            assert p[full] == pytest.approx(ref, abs=1e-9)
        # the decoded boundaries are among the likely ones
        assert np.all(p[learned.predict([X[n]])[0]] > 0.5)
