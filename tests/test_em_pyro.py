"""The EM/HSMM model as a Pyro program fitted through Pyro (``engine="pyro"``).

References: the numpy forward-backward of :mod:`probseg.segmenters.em_hsmm.lattice`
and brute-force enumeration for the torch recursion; ProMP.log_likelihood and
Pyro's ``MultivariateStudentT`` on the full covariance for the segment
densities; the closed-form EM for the Pyro MAP of the default model; scipy's
gamma MLE for the fitted gamma durations.

Data: three primitives in the plane (A -> B -> C -> A, minimum-jerk with a
sideways bump), chained into trajectories that rest at every boundary, with
durations drawn from a gamma law per primitive and white noise.
"""

from __future__ import annotations

import warnings

import numpy as np
import pyro
import pyro.distributions as dist
import pytest
import scipy.stats
import torch

from probseg.promp import ProMP
from probseg.segmenters.base import Segmenter
from probseg.segmenters.em_hsmm import EMHSMMSegmenter, em, pyro_fit, search
from probseg.segmenters.em_hsmm.lattice import brute_force_log_z, build_lattice
from probseg.segmenters.em_hsmm.pyro_model import HSMMModel, NonFiniteLikelihood, PyroHSMM
from probseg.segmenters.em_hsmm.scoring import SegmentStats
from probseg.segmenters.em_hsmm.torch_lattice import (
    ModelDomainError,
    TorchLattice,
    TorchSegments,
    boundary_probabilities,
)

POINTS = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, 0.8]])
#: planted durations (samples): gamma with this mean and coefficient of variation
DURATIONS = ((40.0, 0.1), (70.0, 0.15), (55.0, 0.1))
NOISE = 2e-3
SETTINGS = dict(
    n_primitives=3,
    n_basis=6,
    n_restarts=1,
    min_duration_samples=10,
    candidate_spacing_samples=8,
    smooth_samples=2,
    max_span=4,
    tol=1e-7,
    downsample=1,  # durations and laws in the data's samples
)


def planted(n_traj: int, seed: int, outlier=None):
    """Trajectories, true boundaries, labels and durations (``outlier``: an aberrant segment)."""
    rng = np.random.default_rng(seed)
    X, bounds, labels, lengths = [], [], [], []
    for i in range(n_traj):
        k = int(rng.integers(3))
        pieces, labs, lens = [], [], []
        for j in range(int(rng.integers(4, 7))):
            mean, cv = DURATIONS[k]
            n = int(np.rint(rng.gamma(1.0 / cv**2, mean * cv**2)))
            a, b = POINTS[k], POINTS[(k + 1) % 3]
            s = np.linspace(0.0, 1.0, n)
            s = 10 * s**3 - 15 * s**4 + 6 * s**5
            side = np.array([a[1] - b[1], b[0] - a[0]]) * 0.15 * (1 + 0.1 * rng.standard_normal())
            y = a + (b - a) * s[:, None] + side * np.sin(np.pi * np.linspace(0, 1, n))[:, None]
            if (i, j) == outlier:  # 25 times as noisy; its own stream keeps the rest unchanged
                y = y + 25 * NOISE * np.random.default_rng(seed + 1).standard_normal(y.shape)
            pieces.append(y)
            labs.append(k)
            lens.append(n)
            k = (k + 1) % 3
        x = np.vstack(pieces)
        X.append(x + NOISE * rng.standard_normal(x.shape))
        bounds.append(np.cumsum(lens)[:-1])
        labels.append(labs)
        lengths.append(lens)
    return X, bounds, labels, lengths


def small_lattice(rng, k=3):
    cuts = [np.array([4, 9, 13, 20]), np.array([6, 11]), np.zeros(0, dtype=np.int64)]
    lat = build_lattice(cuts, [26, 18, 7], min_duration=3, max_duration=17, max_span=3)
    scores = rng.normal(-5.0, 3.0, size=(lat.n_segments, k))
    log_pi = np.log(rng.dirichlet(np.ones(k)))
    log_a = np.log(rng.dirichlet(np.ones(k), size=k))
    return lat, scores, log_pi, log_a


def as_t(*arrays):
    return [torch.as_tensor(a, dtype=torch.float64) for a in arrays]


# ------------------------------------------------------------ torch lattice
def test_torch_forward_and_autograd_marginals_match_forward_backward():
    rng = np.random.default_rng(0)
    lat, scores, log_pi, log_a = small_lattice(rng)
    scores[3, 1] = -np.inf  # an impossible segment and label
    log_z, gamma, first, xi = lat.forward_backward(scores, log_pi, log_a)
    tl = TorchLattice(lat)
    lz = tl.log_partition(*as_t(scores, log_pi, log_a))
    np.testing.assert_allclose(lz.numpy(), log_z, rtol=1e-12)
    for n in range(lat.n_traj):
        assert float(lz[n]) == pytest.approx(
            brute_force_log_z(lat, n, scores, log_pi, log_a), abs=1e-10
        )
    # d log Z / d scores = segment posteriors; d / d log pi, log A = first and transition counts
    lz2, g, f, x = tl.marginals(*as_t(scores, log_pi, log_a))
    np.testing.assert_allclose(g.numpy(), gamma, atol=1e-12)
    np.testing.assert_allclose(f.numpy(), first, atol=1e-12)
    np.testing.assert_allclose(x.numpy(), xi, atol=1e-12)
    assert float(g[3, 1]) == 0.0
    # boundary posteriors: 1 - Z(without any segment starting at the node) / Z
    probs = boundary_probabilities(lat, g.numpy(), [26, 18, 7])
    node = 2  # trajectory 0's node at sample 9
    off = scores.copy()
    off[(lat.seg_traj == 0) & (lat.seg_start == 9)] = -np.inf
    off[(lat.seg_traj == 0) & (lat.seg_end == 9)] = -np.inf
    z_off = lat.forward_backward(off, log_pi, log_a)[0][0]
    assert lat.nodes[0][node] == 9
    assert probs[0][9] == pytest.approx(1.0 - np.exp(z_off - log_z[0]), abs=1e-12)
    assert probs[2].sum() == 0.0  # a trajectory without candidates has no boundary


def test_nan_scores_are_refused_naming_the_segments():
    rng = np.random.default_rng(1)
    lat, scores, log_pi, log_a = small_lattice(rng)
    scores[5, 0] = np.nan
    with pytest.raises(ModelDomainError, match=r"segments \[5\] of trajectories \[0\]"):
        TorchLattice(lat).log_partition(*as_t(scores, log_pi, log_a))


def test_torch_segment_densities_are_the_promp_marginal_and_its_student_t():
    rng = np.random.default_rng(2)
    d, b, k = 2, 4, 2
    X = [rng.standard_normal((30, d)).cumsum(0) * 0.1 for _ in range(2)]
    lat = build_lattice([np.array([9, 17]), np.array([12])], [30, 30], 3, 40, 3)
    a = rng.standard_normal((k, d * b, d * b))
    sigma = a @ a.transpose(0, 2, 1) * 0.01 + 0.01 * np.eye(d * b)
    mu, noise = rng.standard_normal((k, d * b)), rng.uniform(0.01, 0.05, d)
    segs = TorchSegments(SegmentStats(X, lat, b, None))
    gauss = segs.gaussian_scores(*as_t(mu, sigma, noise)).numpy()
    quad, logdet, n_dims = segs.promp_terms(*as_t(mu, sigma, noise))
    from probseg.segmenters.em_hsmm.pyro_model import student_t_log_prob

    t_scores = student_t_log_prob(torch.tensor(3.5, dtype=torch.float64), quad, logdet, n_dims)
    params = em.HSMMParams(mu, sigma, noise, np.zeros(k), np.zeros((k, k)), np.zeros(k), np.ones(k))
    prog = PyroHSMM(params, b, df=3.5)
    for sid in range(lat.n_segments):
        y = X[lat.seg_traj[sid]][lat.seg_start[sid] : lat.seg_end[sid]]
        vec = torch.as_tensor(y.T.reshape(-1))
        for j in range(k):
            p = ProMP.from_params(mu[j], sigma[j], d, b, obs_var=noise)
            assert gauss[sid, j] == pytest.approx(p.log_likelihood(y), rel=1e-10)
            ref = prog.segment_distribution(j, len(y)).log_prob(vec)  # MultivariateStudentT
            assert float(t_scores[sid, j]) == pytest.approx(float(ref), rel=1e-9)


# ------------------------------------------------------- the default model
@pytest.fixture(scope="module")
def small_data():
    return planted(6, seed=0)


def test_pyro_map_reaches_the_closed_form_objective(small_data):
    X = small_data[0]
    seg = EMHSMMSegmenter(**SETTINGS)
    seg.smooth_, seg.spacing_ = 2.0, 8
    var = np.concatenate(X).var(axis=0)
    priors = em.Priors(2.0, 1e-3 * var, 0.5, 1e-8 * var, 0.02, 6)  # no bound is active
    lat = seg._lattice(X, 10, 10**9, seg._sources().cuts(X, None))
    stats = SegmentStats(X, lat, 6, None)
    n_obs = sum(len(x) for x in X)
    p0 = search.initial_library(
        X, lat, stats, priors, 3, 100, 16, np.sqrt(var), np.random.default_rng(0), True
    )
    res = em.run_em(stats, lat, p0, priors, 1000, 1e-9, n_obs)
    model = HSMMModel(3, 2, 6, priors)
    segs, tl = TorchSegments(stats), TorchLattice(lat)
    # the log joint of the Pyro program is the closed form's objective (+ Dirichlet constants)
    values = {k: torch.as_tensor(v) for k, v in model.init_values(res.params).items()}
    const = 4 * (torch.lgamma(torch.tensor(4.5)) - 3 * torch.lgamma(torch.tensor(1.5)))
    joint = float(pyro_fit.log_joint(model, segs, tl, values)) - float(const)
    assert joint == pytest.approx(res.history[-1], abs=1e-6)
    fit = pyro_fit.fit_map(model, segs, tl, model.init_values(p0), 2000, 1e-9, n_obs)
    assert fit.converged and np.all(np.diff(fit.history) >= 0)
    pe = fit.params
    objective = em.e_step(stats, lat, pe)[0].sum() + em.log_prior(pe, priors)
    assert res.converged
    assert objective == pytest.approx(res.history[-1], abs=1e-3)  # of ~2e4 nats
    paths_pyro = lat.viterbi(em.segment_log_scores(stats, pe), pe.log_pi, pe.log_a)[0]
    em_scores = em.segment_log_scores(stats, res.params)
    paths_em = lat.viterbi(em_scores, res.params.log_pi, res.params.log_a)[0]
    assert [lat.boundaries(p).tolist() for p in paths_pyro] == [
        lat.boundaries(p).tolist() for p in paths_em
    ]
    np.testing.assert_allclose(fit.gamma, res.gamma, atol=1e-4)


def test_segmenter_pyro_route_segments_like_the_closed_form(small_data):
    X = small_data[0]
    closed = EMHSMMSegmenter(**SETTINGS).fit(X)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # converged: no warning
        fitted = EMHSMMSegmenter(engine="pyro", device="cpu", **SETTINGS).fit(X)
    for a, b in zip(fitted.predict(X), closed.predict(X), strict=True):
        np.testing.assert_array_equal(a, b)
    # the same labelling up to the names: primitives are named by their training counts,
    # which tie here, so the two routes may number them differently
    pairs = {
        (a, b)
        for fa, fb in zip(fitted.predict_labels(X), closed.predict_labels(X), strict=True)
        for a, b in zip(fa, fb, strict=True)
    }
    assert len(pairs) == len({a for a, _ in pairs}) == len({b for _, b in pairs})
    assert fitted.log_likelihood(X) == pytest.approx(closed.log_likelihood(X), abs=0.05)
    assert set(fitted.pyro_sites_["samples"]) == {"dur_mean", "dur_std"}


# ---------------------------------------------------------- modified models
@pytest.fixture(scope="module")
def gamma_fit():
    X, bounds, labels, lengths = planted(12, seed=3)
    seg = EMHSMMSegmenter(engine="pyro", duration="gamma", **SETTINGS).fit(X)
    return seg, X, bounds, labels, lengths


def test_gamma_durations_fitted_through_pyro_recover_the_planted_law(gamma_fit):
    seg, X, bounds, labels, lengths = gamma_fit
    pred, labs = seg.predict(X), seg.predict_labels(X)
    for p, t in zip(pred, bounds, strict=True):  # the boundaries, at the candidates near them
        assert len(p) == len(t) and np.abs(p - t).max() <= 6
    conc = np.array(seg.pyro_sites_["samples"]["dur_concentration"])
    rate = np.array(seg.pyro_sites_["samples"]["dur_rate"])
    for k, name in enumerate(seg.primitive_names):
        # the segments decoded as primitive k: its MAP (flat priors) is their gamma MLE
        decoded = [
            int(e - s)
            for p, lab, x in zip(pred, labs, X, strict=True)
            for s, e, lb in zip(np.r_[0, p], np.r_[p, len(x)], lab, strict=True)
            if lb == name
        ]
        a_ref, _, scale_ref = scipy.stats.gamma.fit(decoded, floc=0)
        assert conc[k] == pytest.approx(a_ref, rel=0.05)
        assert conc[k] / rate[k] == pytest.approx(a_ref * scale_ref, rel=0.01)
    # the planted laws: means within 5 %, coefficients of variation within 30 %
    fitted = sorted(zip(conc / rate, 1 / np.sqrt(conc), strict=True))
    for (m, cv), (m_true, cv_true) in zip(fitted, sorted(DURATIONS), strict=True):
        assert m == pytest.approx(m_true, rel=0.05)
        assert cv == pytest.approx(cv_true, rel=0.3)


def test_a_callable_duration_is_fitted_by_the_same_code(gamma_fit):
    seg, X = gamma_fit[0], gamma_fit[1]

    def my_gamma(k):  # the built-in gamma law, written by a user, from another start
        a = pyro.param("a", torch.full((k,), 10.0), constraint=dist.constraints.positive)
        b = pyro.param("b", torch.full((k,), 0.2), constraint=dist.constraints.positive)
        return dist.Gamma(a, b)

    mine = EMHSMMSegmenter(engine="pyro", duration=my_gamma, **SETTINGS).fit(X)
    assert mine.log_likelihood(X) == pytest.approx(seg.log_likelihood(X), abs=0.05)
    for a, b in zip(mine.predict(X), seg.predict(X), strict=True):
        np.testing.assert_array_equal(a, b)
    length = torch.tensor(50.0, dtype=torch.float64)
    prog, ref = mine.pyro_model(), seg.pyro_model()
    for k in range(3):  # primitives in the same order, the callable's columns mapped
        assert float(prog.duration_distribution(k).log_prob(length)) == pytest.approx(
            float(ref.duration_distribution(k).log_prob(length)), abs=2e-3
        )
    with pytest.raises(ValueError, match="not JSON-serialisable"):
        mine.save("/nonexistent/never-written.npz")


def test_pyro_fitted_model_saves_loads_and_generates_with_its_law(gamma_fit, tmp_path):
    seg, X = gamma_fit[0], gamma_fit[1]
    seg.save(tmp_path / "gamma.npz")
    back = Segmenter.load(tmp_path / "gamma.npz")
    assert back.engine == "pyro" and back.duration == "gamma"
    assert back.pyro_sites_ == seg.pyro_sites_
    for a, b in zip(back.predict(X[:3]), seg.predict(X[:3]), strict=True):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_allclose(back.predict_proba(X[:2])[1], seg.predict_proba(X[:2])[1])
    assert back.log_likelihood(X) == pytest.approx(seg.log_likelihood(X), rel=1e-12)
    # the generative program draws durations from the fitted gamma laws
    prog = back.pyro_model()
    conc = torch.tensor(seg.pyro_sites_["samples"]["dur_concentration"], dtype=torch.float64)
    rate = torch.tensor(seg.pyro_sites_["samples"]["dur_rate"], dtype=torch.float64)
    length = torch.tensor(50.0, dtype=torch.float64)
    for k in range(3):
        ref = dist.Gamma(conc[k], rate[k]).log_prob(length)
        assert float(prog.duration_distribution(k).log_prob(length)) == pytest.approx(float(ref))
    traj, bounds, labs = back.sample_trajectory(4, seed=0)
    assert traj.shape[1] == 2 and len(bounds) == 3 and len(labs) == 4


def test_student_t_emission_resists_an_outlier_segment_where_the_gaussian_does_not():
    # one training segment 25 times as noisy: its influence on held-out log-likelihood
    clean, test = planted(6, seed=0)[0], planted(6, seed=9)[0]
    noisy = planted(6, seed=0, outlier=(4, 3))[0]
    fast = {**SETTINGS, "n_iter": 400}
    drop = {}
    for name, extra in (("gaussian", {}), ("student_t", {"engine": "pyro"})):
        fits = [EMHSMMSegmenter(emission=name, **extra, **fast).fit(x) for x in (clean, noisy)]
        assert all(np.all(f.counts_ > 5) for f in fits)  # the same optimum: all primitives used
        drop[name] = fits[0].log_likelihood(test) - fits[1].log_likelihood(test)
        for a, b in zip(fits[0].predict(test), fits[1].predict(test), strict=True):
            np.testing.assert_array_equal(a, b)
    assert drop["gaussian"] > 1000  # the shared noise absorbs the outlier
    assert abs(drop["student_t"]) < 0.02 * drop["gaussian"]


# ------------------------------------------------------------- bad input
def test_settings_and_user_models_that_are_not_valid_are_refused(small_data):
    X = small_data[0][:3]
    cases = [
        ({"duration": "gamma"}, "no closed-form M-step; fit them with engine='pyro'"),
        ({"engine": "pyro", "n_primitives": None}, "set n_primitives"),
        ({"engine": "jax"}, "engine must be one of"),
        ({"engine": "pyro", "duration": "weibull"}, "duration must be one of"),
        ({"engine": "pyro", "emission": "cauchy"}, "emission must be one of"),
        ({"engine": "pyro", "device": "tpu"}, "device must be 'auto', 'cpu'"),
        ({"engine": "pyro", "duration": lambda k: 5}, r"must return a torch.distributions"),
    ]
    if not torch.cuda.is_available():
        cases.append(({"engine": "pyro", "device": "cuda"}, "cuda.is_available"))
    for extra, message in cases:
        with pytest.raises(ValueError, match=message):
            EMHSMMSegmenter(**{**SETTINGS, **extra}).fit(X)

    def negative(k):  # a user parameter outside the gamma's support
        return dist.Gamma(pyro.param("c", torch.full((k,), 2.0)) - 3.0, torch.ones(k))

    with pytest.raises(ValueError, match=r"duration=.*concentration"):
        EMHSMMSegmenter(**{**SETTINGS, "engine": "pyro", "duration": negative}).fit(X)

    def nowhere(k):  # no mass at any segment length: every trajectory impossible
        return dist.Delta(torch.full((k,), 3.0))

    with pytest.raises(NonFiniteLikelihood, match=r"trajectories \[0, 1, 2\] is not finite"):
        EMHSMMSegmenter(**{**SETTINGS, "engine": "pyro", "duration": nowhere}).fit(X)


def test_device_auto_follows_cuda_availability():
    want = "cuda" if torch.cuda.is_available() else "cpu"
    assert pyro_fit.resolve_device("auto").type == want
    assert pyro_fit.resolve_device("cpu").type == "cpu"
