"""The change-point HSMM as a Pyro program (``em_changepoint``, ``engine="pyro"``).

Checks: the exact ``log Z`` and its gradients against the torch recursion of
``TorchLattice``; the program's segment scores against the closed form of
``changepoint.py`` (itself checked against scipy); the program's log joint
against the closed-form EM objective (equal up to a constant); both engines
reaching the same MAP and the same boundaries; a modified duration law (a
built-in one and a user's callable with a ``pyro.param``) fitted by the same
code; save/load; and the errors.
"""

from __future__ import annotations

import numpy as np
import pyro
import pyro.distributions as dist
import pytest
import torch
from test_em_changepoint import DT, _random_params, planted

from probseg.metrics import f_score
from probseg.segmenters.em_hsmm.changepoint import ChangepointHSMMSegmenter
from probseg.segmenters.em_hsmm.changepoint_pyro import (
    ChangepointProgram,
    Recording,
    exact_log_z,
    log_joint,
)
from probseg.segmenters.em_hsmm.stationary import grid_lattice
from probseg.segmenters.em_hsmm.torch_lattice import TorchLattice

TT = {"dtype": torch.float64}


def _program(params, weight, k, f, duration="lognormal"):
    lam = 5.0
    return ChangepointProgram(
        k, f, weight, lam, lam if k == 1 else 1.0, params.target, duration, 0.3, "cpu"
    )


def _values(params, program) -> dict:
    return {n: torch.as_tensor(np.asarray(v), **TT) for n, v in program.init_values(params).items()}


@pytest.mark.parametrize("k", [1, 3])
def test_exact_log_z_and_gradients_match_the_torch_recursion(k):
    rng = np.random.default_rng(0)
    lat = grid_lattice(23, 2, 9)
    sc = torch.as_tensor(rng.normal(0.0, 2.0, (lat.n_segments, k)), **TT)
    lp = torch.log(torch.as_tensor(rng.dirichlet(np.ones(k)), **TT))
    a = rng.dirichlet(np.ones(k), size=k) if k > 1 else np.ones((1, 1))
    la = torch.log(torch.as_tensor(a, **TT))
    grads = []
    for fn in (
        lambda s, p, q: exact_log_z(lat, s, p, q),
        lambda s, p, q: TorchLattice(lat).log_partition(s, p, q).sum(),
    ):
        leaves = [t.clone().requires_grad_(True) for t in (sc, lp, la)]
        out = fn(*leaves)
        out.backward()
        grads.append((float(out.detach()), [t.grad.numpy() for t in leaves]))
    assert grads[0][0] == pytest.approx(grads[1][0], rel=1e-12)
    for g0, g1 in zip(grads[0][1], grads[1][1], strict=True):
        np.testing.assert_allclose(g0, g1, atol=1e-10)


@pytest.mark.parametrize("k", [1, 2, 3])
def test_program_scores_equal_the_closed_form(k):
    rng = np.random.default_rng(k)
    f, weight = 3, 0.4
    params = _random_params(rng, f, k)
    z = rng.standard_normal((31, f))
    lat = grid_lattice(len(z), 2, 12)
    want = ChangepointHSMMSegmenter()._scores(params, z, lat, weight)
    program = _program(params, weight, k, f)
    _, _, (got,) = program.evaluate([Recording(z, lat, "cpu")], _values(params, program))
    np.testing.assert_allclose(got.numpy(), want, rtol=1e-9, atol=1e-9)


def _closed_form_objective(seg, params, Z) -> float:
    """The closed-form EM's objective: its log-priors plus sum_n log Z_n."""
    total = seg._log_prior(params)
    for z in Z:
        total += seg._posterior(params, z, seg.emission_weight_)[1]
    return total


@pytest.mark.parametrize("labels", [False, True])
def test_log_joint_is_the_closed_form_objective_up_to_a_constant(labels):
    X, B, L = planted(2, 3)
    if labels:
        # the program has no drift: the labelled model without it
        seg = ChangepointHSMMSegmenter(emission_weight=0.3, trend=False).fit(X, B, L, dt=DT)
    else:
        seg = ChangepointHSMMSegmenter(init="none", emission_weight=0.3, n_iter=4).fit(X, dt=DT)
    Z = [seg._features(x) for x in X]
    fitted = seg._model()
    # inside the log-normal's support (sigma > 0.3) for both: the program's start nudges
    # a spread at the floor into it
    fitted.dur_sigma = np.maximum(fitted.dur_sigma, 0.4)
    moved = _random_params(np.random.default_rng(5), fitted.mean.shape[1], fitted.k)
    moved.log_pi, moved.log_a, moved.target = fitted.log_pi, fitted.log_a, fitted.target
    program = _program(fitted, seg.emission_weight_, fitted.k, fitted.mean.shape[1])
    data = [Recording(z, seg._lattice(len(z)), "cpu") for z in Z]
    diff_pyro = float(log_joint(program, data, _values(fitted, program))) - float(
        log_joint(program, data, _values(moved, program))
    )
    diff_cf = _closed_form_objective(seg, fitted, Z) - _closed_form_objective(seg, moved, Z)
    assert abs(diff_cf) > 10.0  # the two parameter sets differ
    assert diff_pyro == pytest.approx(diff_cf, rel=1e-9)


def test_both_engines_reach_the_same_map_and_boundaries():
    X, B, _ = planted(3, 0)
    kw = {"init": "none", "emission_weight": 0.3}
    cf = ChangepointHSMMSegmenter(**kw).fit(X, dt=DT)
    py = ChangepointHSMMSegmenter(engine="pyro", **kw).fit(X, dt=DT)
    assert py.converged_
    assert np.all(np.diff(py.history_) >= -1e-9)
    n_bins = sum(len(x) // py.bin_samples_ for x in X)
    # the same maximum: EM stops when a step gains under tol per bin
    assert py.history_[-1] == pytest.approx(cf.history_[-1], abs=1e-4 * n_bins)
    for a, b in zip(cf.predict(X, dt=DT), py.predict(X, dt=DT), strict=True):
        np.testing.assert_array_equal(a, b)
    assert f_score(B, py.predict(X, dt=DT), 20).f == 1.0
    p = py.predict_proba(X, dt=DT)
    assert all(np.all((q >= 0) & (q <= 1)) for q in p)
    # EM stops short of the maximum by up to tol per bin; the posteriors agree closely
    np.testing.assert_allclose(
        np.concatenate(p), np.concatenate(cf.predict_proba(X, dt=DT)), atol=0.02
    )


def test_a_gamma_duration_is_fitted_by_the_same_code(tmp_path):
    X, B, _ = planted(3, 0)
    seg = ChangepointHSMMSegmenter(init="none", emission_weight=0.3, engine="pyro")
    seg.set_params(duration="gamma").fit(X, dt=DT)
    assert np.all(np.diff(seg.history_) >= -1e-9)
    assert f_score(B, seg.predict(X, dt=DT), 20).f == 1.0
    a, b = seg.cpsite_dur_concentration_, seg.cpsite_dur_rate_
    true_bins = np.diff(np.concatenate([[0], B[0], [len(X[0])]])) / seg.bin_samples_
    assert a[0] / b[0] == pytest.approx(np.mean(true_bins), rel=0.25)
    path = tmp_path / "cp.npz"
    seg.save(path)
    back = ChangepointHSMMSegmenter.load(path)
    for p, q in zip(seg.predict_proba(X, dt=DT), back.predict_proba(X, dt=DT), strict=True):
        np.testing.assert_allclose(p, q)


def test_a_users_duration_with_a_pyro_param_is_fitted():
    X, B, _ = planted(2, 1)

    def poisson(k):
        rate = pyro.param("rate", torch.full((k,), 5.0), constraint=dist.constraints.positive)
        return dist.Poisson(rate)

    pyro.clear_param_store()
    seg = ChangepointHSMMSegmenter(init="none", emission_weight=0.3, engine="pyro")
    seg.set_params(duration=poisson).fit(X, dt=DT)
    true_bins = (
        np.concatenate(
            [np.diff(np.concatenate([[0], b, [len(x)]])) for x, b in zip(X, B, strict=True)]
        )
        / seg.bin_samples_
    )
    # the Poisson's MAP rate is the mean length of the posterior segments
    assert seg.cpparam_rate_[0] == pytest.approx(np.mean(true_bins), rel=0.2)
    assert f_score(B, seg.predict(X, dt=DT), 20).f >= 0.9
    seg.predict(X, dt=DT)
    # the fit and the prediction leave the caller's parameter store as it was
    assert "rate" not in pyro.get_param_store().keys()


def test_labelled_states_refined_through_pyro():
    X, B, L = planted(3, 2)
    seg = ChangepointHSMMSegmenter(engine="pyro", refine=True, emission_weight=0.3, n_iter=3)
    seg.fit(X, B, L, dt=DT)
    assert seg.n_primitives_ == 5
    assert set(seg.cp_sites_) >= {"pi", "A", "mean", "between", "within"}
    assert np.all(np.diff(seg.history_) >= -1e-9)
    assert seg.history_[-1] > seg.history_[0] + 1.0
    # refining five states on three recordings whose levels never recur lowers F for
    # both engines (closed form 0.82, from 1.0 without refinement): a sanity bound
    assert f_score(B, seg.predict(X, dt=DT), 20).f >= 0.6
    pred = seg.predict_labels(X, dt=DT)
    assert len(pred[0]) == len(seg.predict(X, dt=DT)[0]) + 1
    assert {lab for p in pred for lab in p} <= {f"piece{i}" for i in range(5)}


def test_engine_errors(tmp_path):
    X, B, L = planted(2, 0)
    with pytest.raises(ValueError, match="engine must be"):
        ChangepointHSMMSegmenter(init="none", engine="numpy").fit(X, dt=DT)
    with pytest.raises(ValueError, match="needs engine='pyro'"):
        ChangepointHSMMSegmenter(init="none", duration="gamma").fit(X, dt=DT)
    with pytest.raises(ValueError, match="duration must be one of"):
        ChangepointHSMMSegmenter(init="none", engine="pyro", duration="weibull").fit(X, dt=DT)
    with pytest.raises(ValueError, match="refine=True"):
        ChangepointHSMMSegmenter(engine="pyro").fit(X, B, L, dt=DT)
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="cuda"):
            ChangepointHSMMSegmenter(init="none", engine="pyro", device="cuda").fit(X, dt=DT)
    with pytest.raises(ValueError, match="torch.distributions.Distribution"):
        ChangepointHSMMSegmenter(init="none", engine="pyro", duration=lambda k: 3.0).fit(X, dt=DT)
    # a user's law whose parameter leaves its support (no constraint declared)
    pyro.clear_param_store()
    with pytest.raises(ValueError, match="duration"):
        ChangepointHSMMSegmenter(init="none", engine="pyro").set_params(
            duration=lambda k: dist.Poisson(pyro.param("bad_rate", torch.full((k,), -1.0)))
        ).fit(X, dt=DT)
    seg = ChangepointHSMMSegmenter(init="none", engine="pyro", n_iter=1)
    seg.set_params(duration=lambda k: dist.Poisson(torch.full((k,), 10.0))).fit(X, dt=DT)
    with pytest.raises(ValueError, match="JSON"):
        seg.save(tmp_path / "cp.npz")


def test_the_engines_benchmark_runs_at_a_tiny_size(capsys):
    from benchmarks import changepoint_engines

    assert changepoint_engines.main(["--planted", "2", "--durations", "lognormal"]) == 0
    rows = [r.split() for r in capsys.readouterr().out.splitlines() if r.startswith("planted")]
    assert [r[1] for r in rows] == ["closed_form", "pyro"]
    # the same objective per bin (to the printed digits but the last) and the same boundaries
    assert float(rows[1][3]) == pytest.approx(float(rows[0][3]), abs=1e-4)
    assert rows[1][6] == "1.000"
