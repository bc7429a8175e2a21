"""Over-relaxed EM steps (``accelerate``): the same objective, fewer iterations."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from probseg.segmenters.em_hsmm import EMHSMMSegmenter, em
from probseg.stitch import StitchConfig, stitch


@pytest.fixture(scope="module")
def toy_tasks(toy_library):
    ds = stitch(toy_library, 16, seed=4, config=StitchConfig(regime="rest"))
    return ds.trajectories("cartesian"), ds.dt


def _fit(X, dt, accelerate, **kw):
    seg = EMHSMMSegmenter(
        n_primitives=4, n_basis=8, n_restarts=1, accelerate=accelerate, seed=0, **kw
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # n_iter reached on purpose in some runs
        return seg.fit(X, dt=dt)


def test_accelerated_runs_reach_the_plain_optimum_in_fewer_iterations(toy_tasks):
    X, dt = toy_tasks
    plain = _fit(X, dt, False, n_iter=300, tol=1e-8)
    fast = _fit(X, dt, True, n_iter=300, tol=1e-8)
    hp, hf = np.array(plain.history_), np.array(fast.history_)
    # both monotone (MAP EM; an over-relaxed step is kept only when it improves)
    for h in (hp, hf):
        assert np.all(np.diff(h) >= -1e-9 * np.abs(h[1:]))
    assert len(hf) < len(hp), (len(hf), len(hp))
    assert hf[-1] >= hp[-1] - 1e-6 * abs(hp[-1])
    # the same segmentation
    for a, b in zip(plain.predict(X, dt=dt), fast.predict(X, dt=dt), strict=True):
        np.testing.assert_array_equal(a, b)


def _params(rng, k=3, d=4):
    a = rng.standard_normal((k, d, d))
    sigma = a @ a.transpose(0, 2, 1) + 0.1 * np.eye(d)
    pi = rng.dirichlet(np.ones(k))
    trans = rng.dirichlet(np.ones(k), size=k)
    trans[0, 1] = 0.0  # a transition that never happens
    trans[0] /= trans[0].sum()
    with np.errstate(divide="ignore"):
        return em.HSMMParams(
            mu=rng.standard_normal((k, d)),
            sigma=sigma,
            noise=rng.uniform(0.5, 2.0, 2),
            log_pi=np.log(pi),
            log_a=np.log(trans),
            dur_mean=rng.uniform(3, 4, k),
            dur_std=rng.uniform(0.1, 0.3, k),
        )


def test_relaxed_step_is_the_em_step_at_one_and_keeps_the_support():
    rng = np.random.default_rng(0)
    old, new = _params(rng), _params(rng)
    new.log_a[0, 1] = -np.inf
    priors = em.Priors(
        cov_strength=1.0,
        cov_target=np.ones(2),
        pseudocount=0.0,
        noise_floor=np.full(2, 0.6),
        dur_std_floor=0.05,
        n_basis=2,
        transitions=True,
    )
    same = em._relaxed(old, new, 1.0, priors)
    np.testing.assert_allclose(same.mu, new.mu, rtol=1e-12)
    np.testing.assert_allclose(same.sigma, new.sigma, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(np.exp(same.log_a), np.exp(new.log_a), atol=1e-12)
    for eta in (2.0, 8.0, 32.0):
        out = em._relaxed(old, new, eta, priors)
        assert out is not None
        np.linalg.cholesky(out.sigma)  # positive definite
        np.testing.assert_allclose(np.exp(out.log_pi).sum(), 1.0)
        np.testing.assert_allclose(np.exp(out.log_a).sum(axis=1), 1.0)
        assert out.log_a[0, 1] == -np.inf  # a zero probability stays zero
        assert np.all(out.noise >= 0.6) and np.all(out.dur_std >= 0.05)
        np.testing.assert_allclose(out.mu, old.mu + eta * (new.mu - old.mu))


def test_accelerate_must_be_a_bool(toy_tasks):
    X, dt = toy_tasks
    with pytest.raises(ValueError, match="accelerate must be True or False"):
        EMHSMMSegmenter(accelerate="yes").fit(X, dt=dt)


def test_an_extrapolated_library_that_cannot_be_scored_is_refused(toy_tasks, monkeypatch):
    # an over-relaxed library may be too ill-conditioned for the Cholesky factor of the
    # posterior precision; that step is refused and the plain EM step taken instead
    X, dt = toy_tasks
    plain = _fit(X, dt, False, n_iter=40, tol=1e-8)
    real = em.e_step
    relaxed = []  # the proposed libraries themselves (kept alive: ids are reused)

    def fake_relaxed(params, new, eta, priors):
        out = em.HSMMParams(
            new.mu, new.sigma, new.noise, new.log_pi, new.log_a, new.dur_mean, new.dur_std
        )
        relaxed.append(out)
        return out

    def e_step(stats, lattice, params, *a, **k):
        if any(params is r for r in relaxed):
            raise np.linalg.LinAlgError("the posterior precision of the weights is not PD")
        return real(stats, lattice, params, *a, **k)

    monkeypatch.setattr(em, "_relaxed", fake_relaxed)
    monkeypatch.setattr(em, "e_step", e_step)
    fast = _fit(X, dt, True, n_iter=40, tol=1e-8)
    assert relaxed  # steps were tried, and every one refused: the plain run
    np.testing.assert_allclose(fast.history_, plain.history_, rtol=1e-12)
