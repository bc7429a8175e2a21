"""``to_library`` of the bin-feature HSMMs: a ProMP per state, fitted to the model's segments."""

from __future__ import annotations

import numpy as np
import pytest
from test_em_stationary import DT, planted

from probseg.library import PrimitiveLibrary
from probseg.metrics import f_score
from probseg.promp import ProMP
from probseg.recording_set import Recording, RecordingSet
from probseg.segmenters import get_segmenter
from probseg.segmenters.base import NotFittedError
from probseg.stitch import StitchConfig, stitch

NAMES = ("em_stationary", "em_changepoint")


@pytest.fixture(scope="module")
def fitted():
    X, B, L = planted(6, seed=11)
    return X, {n: get_segmenter(n).fit(X, B, L, dt=DT) for n in NAMES}


@pytest.mark.parametrize("name", NAMES)
def test_each_promp_is_the_ridge_fit_of_its_predicted_segments(fitted, name):
    X, models = fitted
    seg = models[name]
    lib = seg.to_library(X, dt=DT, dof_names=["a", "b"], n_basis=8)
    bounds = seg.predict(X, dt=DT)
    labels = seg.predict_labels(X, dt=DT)
    demos: dict[str, list] = {}
    for x, b, lab in zip(X, bounds, labels, strict=True):
        edges = np.concatenate([[0], b, [len(x)]]).astype(int)
        for s, e, k in zip(edges[:-1], edges[1:], lab, strict=True):
            if e - s >= 8:
                demos.setdefault(k, []).append(x[s:e])
    kept = sorted(k for k, v in demos.items() if len(v) >= 2)
    assert lib.names == kept
    assert lib.dof_names == ["a", "b"] and lib.dt == DT and lib.space == "cartesian"
    for k in kept:
        ref = ProMP(2, 8).fit(demos[k])
        np.testing.assert_allclose(lib.promps[k].mean_trajectory(50), ref.mean_trajectory(50))
        np.testing.assert_allclose(lib.promps[k].cov_trajectory(50), ref.cov_trajectory(50))


@pytest.mark.parametrize("name", NAMES)
def test_the_primitives_are_the_planted_activities(fitted, name):
    X, models = fitted
    Xt, Bt, _ = planted(3, seed=12)
    seg = models[name]
    assert f_score(Bt, seg.predict(Xt, dt=DT), margin=20).f >= 0.9  # bins of 10 samples
    lib = seg.to_library(X, dt=DT, n_basis=8)
    assert lib.names == ["act0", "act1", "act2"]
    mean = {k: lib.promps[k].mean_trajectory(100) for k in lib.names}
    # still at 0, oscillating about 0 (amplitude 1), still at 1 (module test_em_stationary)
    assert np.abs(mean["act0"][10:90]).max() < 0.1
    assert np.abs(mean["act2"][10:90] - 1.0).max() < 0.1
    spread = {k: lib.promps[k].var_trajectory(100)[10:90].mean() for k in lib.names}
    assert spread["act1"] > 10 * max(spread["act0"], spread["act2"])
    trans = np.asarray(lib.settings["segmentation"]["transition"])
    np.testing.assert_allclose(trans.sum(axis=1), 1.0)
    np.testing.assert_allclose(np.diag(trans), 0.0, atol=1e-12)  # no self-transitions
    assert lib.settings["segmentation"]["states"] == list(seg.state_names_)
    assert lib.settings["segmentation"]["model"] == type(seg).__name__


def test_a_recording_set_gives_its_names_and_stitches(fitted, tmp_path):
    X, models = fitted
    seg = models["em_changepoint"]
    recs = [Recording.from_boundaries(f"r{i}", x, [], dt=None) for i, x in enumerate(X)]
    rs = RecordingSet(recs, dt=DT, space="joint", dof_names=["elbow", "wrist"])
    lib = seg.to_library(rs, n_basis=8)
    assert lib.space == "joint" and lib.dof_names == ["elbow", "wrist"] and lib.dt == DT
    tasks = stitch(lib, 3, seed=0, config=StitchConfig(regime="rest"))
    assert len(tasks) == 3
    for b, lab in zip(tasks.boundaries, tasks.labels, strict=True):
        assert len(lab) == len(b) + 1 and set(lab) <= set(lib.names)
    lib.save(tmp_path / "lib.npz")
    back = PrimitiveLibrary.load(tmp_path / "lib.npz")
    assert back.settings["segmentation"] == lib.settings["segmentation"]
    with pytest.raises(ValueError, match="come from the RecordingSet"):
        seg.to_library(rs, space="cartesian")


def test_unsupervised_states_become_primitives():
    """No label anywhere: em_stationary's BIC states are the primitives; em_changepoint's
    unsupervised model has one state, so its library has one primitive."""
    X, _, _ = planted(6, seed=13)
    seg = get_segmenter("em_stationary").fit(X, dt=DT)
    lib = seg.to_library(X, dt=DT, n_basis=8)
    assert seg.n_primitives_ == 3 and lib.names == sorted(seg.state_names_)
    one = get_segmenter("em_changepoint").fit(X, dt=DT).to_library(X, dt=DT, n_basis=8)
    assert one.names == ["segment"]


def _fixed_order(n_traj: int, seed: int):
    """Every recording: still at 0, a move to 1, a slow drift to 2; nothing starts at 2."""
    rng = np.random.default_rng(seed)
    X, B, L = [], [], []
    for _ in range(n_traj):
        n = rng.integers(120, 180, size=3)
        ramp = np.linspace(0.0, 1.0, n[1])
        drift = np.linspace(1.0, 2.0, n[2])
        x = np.concatenate([np.zeros(n[0]), ramp, drift])[:, None] * [1.0, -1.0]
        X.append(x + 0.01 * rng.standard_normal(x.shape))
        B.append(np.cumsum(n)[:2])
        L.append(["still", "move", "drift"])
    return X, B, L


def test_a_last_phase_gets_a_successor_with_a_warning():
    X, B, L = _fixed_order(5, seed=21)
    seg = get_segmenter("em_changepoint").fit(X, B, L, dt=DT)
    with pytest.warns(UserWarning, match="no successor"):
        lib = seg.to_library(X, dt=DT, n_basis=8)
    assert lib.names == ["drift", "move", "still"]
    assert lib.transitions.any(axis=1).all()
    # the raised threshold is the least one: the worst-placed primitive's nearest start
    worst = lib.distances.min(axis=1).max()
    assert worst < lib.threshold <= 1.001 * worst + 1e-12
    with pytest.raises(ValueError, match="no successor"):  # a threshold given is kept
        seg.to_library(X, dt=DT, n_basis=8, threshold=1e-3)


def test_bad_calls_are_refused(fitted):
    X, models = fitted
    seg = models["em_changepoint"]
    with pytest.raises(NotFittedError):
        get_segmenter("em_changepoint").to_library(X, dt=DT)
    with pytest.raises(ValueError, match="columns"):
        seg.to_library([np.zeros((300, 3))], dt=DT)
    with pytest.raises(ValueError, match="dof_names"):
        seg.to_library(X, dt=DT, dof_names=["a"])
    with pytest.raises(ValueError, match="min_demos"):
        seg.to_library(X, dt=DT, min_demos=1)
    with pytest.raises(ValueError, match="n_basis"):
        seg.to_library(X, dt=DT, n_basis=1)
    for key in ("source", "settings", "indices"):
        with pytest.raises(ValueError, match=f"'{key}'"):
            seg.to_library(X, dt=DT, **{key: None})
    with pytest.raises(ValueError, match="enough usable segments"), pytest.warns(UserWarning):
        seg.to_library(X[:1], dt=DT, min_demos=50)
