"""The EM/HSMM learner started from a boundary detector's segmentation (``init="proposal"``).

The start against the hard M-step of the same groups, the start sizes, the
shipped detector as a model source (``candidates="pretrained"``), a fit that
reads no label, on blended sandwich tasks far above the k-means start, and
the errors of bad settings.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from probseg.library import load_library
from probseg.metrics import f_score
from probseg.segmenters.base import Segmenter
from probseg.segmenters.em_hsmm import EMHSMMSegmenter, em, proposal_start
from probseg.segmenters.em_hsmm import candidates as cand
from probseg.stitch import StitchConfig, stitch

SMALL = {
    "n_basis": 10,
    "n_restarts": 1,
    "init_primitives": 32,
    "max_moves": 4,
    "move_iter": 3,
    "n_iter": 40,
    "tol": 1e-4,
}


def _priors(d=2, b=4):
    return em.Priors(
        cov_strength=2.0,
        cov_target=np.full(d, 1e-3),
        pseudocount=0.5,
        noise_floor=np.full(d, 1e-4),
        dur_std_floor=0.02,
        n_basis=b,
    )


@pytest.fixture(scope="module")
def blend_tasks():
    ds = stitch(load_library("sandwich"), 45, seed=5, config=StitchConfig(regime="blend"))
    return ds[:30], ds[30:]


def _fit(seg, data, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # small settings: EM may stop before converging
        return seg.fit(data, **kw)


def test_start_is_the_hard_m_step_of_the_k_means_groups():
    # two kinds of segments: rising and falling ramps, 20 to 30 samples long
    rng = np.random.default_rng(0)
    X, bounds, kinds = [], [], []
    for _ in range(6):
        pieces, kind = [], []
        for j in range(4):
            n = int(rng.integers(20, 31))
            up = (j % 2 == 0) ^ bool(rng.integers(2))
            ramp = np.linspace(0.0, 1.0 if up else -1.0, n)
            pieces.append(np.stack([ramp, 0.5 * ramp], axis=1) + 0.01 * rng.standard_normal((n, 2)))
            kind.append(int(not up))
        X.append(np.concatenate(pieces))
        bounds.append(np.cumsum([len(p) for p in pieces])[:-1])
        kinds.append(kind)
    scale = np.concatenate(X).std(axis=0)
    priors = _priors()
    p = proposal_start.initial_from_segmentation(
        X, bounds, 2, priors, 16, scale, np.random.default_rng(1)
    )
    ref = em.init_from_labels(X, bounds, kinds, 2, priors)
    # k-means recovers the two kinds (up to their order): the same hard M-step
    order = [0, 1] if np.allclose(p.mu[0], ref.mu[0]) else [1, 0]
    np.testing.assert_allclose(p.mu, ref.mu[order], rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(p.sigma, ref.sigma[order], rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(p.dur_mean, ref.dur_mean[order])
    np.testing.assert_allclose(p.log_a, ref.log_a[np.ix_(order, order)])
    # at most half the segments become primitives without exact_k
    q = proposal_start.initial_from_segmentation(
        X, bounds, 100, priors, 16, scale, np.random.default_rng(1)
    )
    assert q.n_primitives <= 12
    with pytest.raises(ValueError, match="too few proposed segments for n_primitives=13"):
        proposal_start.initial_from_segmentation(
            X, bounds, 13, priors, 16, scale, np.random.default_rng(1), exact_k=True
        )
    with pytest.raises(ValueError, match="trajectory 1 are not sorted"):
        proposal_start.initial_from_segmentation(
            X, [bounds[0], bounds[1][::-1]] + bounds[2:], 2, priors, 16, scale,
            np.random.default_rng(1),
        )  # fmt: skip


def test_start_sizes_halve_down_from_init_primitives():
    assert proposal_start.start_sizes(100) == [12, 25, 50, 100]
    assert proposal_start.start_sizes(32) == [4, 8, 16, 32]
    assert proposal_start.start_sizes(3) == [2, 3]


def test_pretrained_is_a_model_source():
    names, model = cand.parse_sources(["speed", "pretrained"])
    assert names == ["speed"] and model == "pretrained"
    seg, blob = cand.load_proposal("pretrained")
    assert seg.has_proba and len(blob) > 1000
    from probseg.segmenters.neural import NeuralSegmenter

    shipped = NeuralSegmenter.pretrained()
    x = np.cumsum(np.random.default_rng(2).standard_normal((300, 3)), axis=0) * 0.01
    np.testing.assert_allclose(
        seg.predict_proba([x], dt=0.01)[0], shipped.predict_proba([x], dt=0.01)[0]
    )


def test_proposal_start_segments_blended_tasks_and_reads_no_label(blend_tasks, tmp_path):
    train, test = blend_tasks
    seg = _fit(EMHSMMSegmenter(candidates="pretrained", init="proposal", **SMALL), train)
    f = f_score(test.boundaries, seg.predict(test), margin_s=0.1, dt=test.dt)
    base = _fit(EMHSMMSegmenter(**SMALL), train)
    f0 = f_score(test.boundaries, base.predict(test), margin_s=0.1, dt=test.dt)
    # blend: the speed does not drop at a boundary (k-means start: F 0.10, this start 0.91)
    assert f.f >= 0.85, f
    assert f.f >= f0.f + 0.5, (f.f, f0.f)
    assert seg.label_names_ is None and seg.proposal_model_ is not None
    # no boundary or label is read: the same model from the bare trajectories
    X = train.trajectories("cartesian")
    bare = _fit(EMHSMMSegmenter(candidates="pretrained", init="proposal", **SMALL), X, dt=train.dt)
    np.testing.assert_array_equal(bare.mu_, seg.mu_)
    for a, b in zip(bare.predict(test), seg.predict(test), strict=True):
        np.testing.assert_array_equal(a, b)
    seg.save(tmp_path / "em.npz")
    back = Segmenter.load(tmp_path / "em.npz")
    for a, b in zip(back.predict(test), seg.predict(test), strict=True):
        np.testing.assert_array_equal(a, b)


def test_proposal_start_with_a_fixed_number_of_primitives(blend_tasks):
    train, _ = blend_tasks
    settings = {**SMALL, "n_primitives": 5}
    seg = _fit(EMHSMMSegmenter(candidates="pretrained", init="proposal", **settings), train)
    assert seg.n_primitives_ == 5
    with pytest.raises(ValueError, match="too few proposed segments for n_primitives=400"):
        _fit(
            EMHSMMSegmenter(
                candidates="pretrained", init="proposal", **{**SMALL, "n_primitives": 400}
            ),
            train[:3],
        )


def test_proposal_start_needs_a_model_source():
    with pytest.raises(ValueError, match="init='proposal' .* candidates must name a model file"):
        EMHSMMSegmenter(init="proposal").fit([np.zeros((50, 2)) + np.arange(50)[:, None]])
    with pytest.raises(ValueError, match="init must be one of"):
        EMHSMMSegmenter(init="detector").fit([np.zeros((50, 2)) + np.arange(50)[:, None]])


def test_start_features_add_the_displacement_and_best_kmeans_has_least_inertia():
    from probseg.segmenters.em_hsmm.lattice import build_lattice

    rng = np.random.default_rng(3)
    X = [np.cumsum(rng.standard_normal((90, 2)), axis=0) for _ in range(3)]
    lat = build_lattice([np.array([30, 60])] * 3, [90] * 3, 1, 10**9, 1)
    ids = np.arange(lat.n_segments)
    scale = np.concatenate(X).std(axis=0)
    f = proposal_start.start_features(X, lat, ids, 8, scale)
    base = em.segment_features(X, lat, ids, 8, scale)
    np.testing.assert_array_equal(f[:, :16], base[:, :-1])
    np.testing.assert_array_equal(f[:, -1], base[:, -1])
    pos = base[:, :-1].reshape(-1, 2, 8)
    np.testing.assert_allclose(f[:, 16:-1], (pos - pos[:, :, :1]).reshape(len(f), -1))

    def inertia(lab, feats):
        return sum(((feats[lab == j] - feats[lab == j].mean(0)) ** 2).sum() for j in set(lab))

    feats = rng.standard_normal((200, 3))
    best = proposal_start.best_kmeans(feats, 6, np.random.default_rng(0), n_init=10)
    again = np.random.default_rng(0)
    singles = [inertia(em.kmeans(feats, 6, again), feats) for _ in range(10)]
    assert inertia(best, feats) == pytest.approx(min(singles))


def test_the_pyro_route_refuses_the_proposal_start():
    x = [np.cumsum(np.random.default_rng(0).standard_normal((80, 2)), axis=0)]
    seg = EMHSMMSegmenter(
        init="proposal", candidates="pretrained", engine="pyro", duration="gamma", n_primitives=2
    )
    with pytest.raises(ValueError, match="init='proposal' run on engine='closed_form' only"):
        seg.fit(x, dt=0.01)
