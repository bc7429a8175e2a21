"""aeon's segmenters behind the Segmenter interface (baselines.aeon, the ``aeon`` family).

The references are independent of the code under test: change points planted
in synthetic signals, scipy's normal density, aeon's own segmenters called
directly, and the checks of ``tests/test_segmenter_contract.py`` themselves
(run here on family members, which the contract's registry does not list).
aeon's ClaSP compiles numba code on its first call in a process (3 s with
numba's cache, up to 40 s without): one module fixture warms it up and only
two tests use it.
"""

from __future__ import annotations

import importlib.util
import warnings

import numpy as np
import pytest
import test_segmenter_contract as contract
from scipy.stats import norm
from test_segmenter_contract import check_boundaries, easy  # noqa: F401  (a fixture)

from baselines import aeon_adapters as ad
from baselines.aeon import SLOW, AeonSegmenter, family
from probseg.segmenters import base
from probseg.segmenters.base import Segmenter, get_segmenter, resolve_segmenter

DT = 0.01
COUNTED = ["GreedyGaussianSegmenter", "InformationGainSegmenter", "BinSegmenter"]


# ------------------------------------------------------------------ data
def planted(seed, n_seg=4, seg_len=(50, 70), d=3, noise=0.05):
    """Piecewise-constant levels along a random direction; the change points."""
    rng = np.random.default_rng(seed)
    u = rng.standard_normal(d)
    u /= np.linalg.norm(u)
    levels = rng.permutation([-1.5, -0.5, 0.5, 1.5])[:n_seg]
    lens = rng.integers(*seg_len, size=n_seg)
    x = np.concatenate([np.outer(np.ones(n), c * u) for n, c in zip(lens, levels, strict=True)])
    x += noise * rng.standard_normal(x.shape)
    return x, np.cumsum(lens)[:-1]


def sines(seed, periods=(8, 20, 12), seg_len=(90, 110), noise=0.05):
    """One channel whose period changes at the change points (what ClaSP sees)."""
    rng = np.random.default_rng(seed)
    parts = [np.sin(2 * np.pi * np.arange(int(rng.integers(*seg_len))) / p) for p in periods]
    x = np.concatenate(parts)[:, None]
    return x + noise * rng.standard_normal(x.shape), np.cumsum([len(p) for p in parts])[:-1]


def assert_found(pred, truth, tol):
    """The same number of boundaries as planted, each within ``tol`` samples."""
    for p, t in zip(pred, truth, strict=True):
        assert len(p) == len(t), (p, t)
        assert np.all(np.abs(p - t) <= tol), (p, t)


@pytest.fixture(scope="module")
def clasp_warm():
    """One call of aeon's ClaSP (compiles its numba code once for the module)."""
    x, _ = sines(0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ad.aeon_class("ClaSPSegmenter")(period_length=10, n_cps=1).fit_predict(x[:, 0])


# -------------------------------------------------------------- the family
def test_family_members_resolve_to_the_wrapper():
    cls, fixed = resolve_segmenter("aeon:HMMSegmenter")
    assert cls is AeonSegmenter and fixed == {"estimator": "HMMSegmenter"}
    seg = get_segmenter("aeon:BinSegmenter", n_segments=3)
    assert type(seg) is AeonSegmenter
    assert seg.estimator == "BinSegmenter" and seg.n_segments == 3
    assert family("GreedyGaussianSegmenter") == (
        AeonSegmenter,
        {"estimator": "GreedyGaussianSegmenter"},
    )
    names = ad.aeon_segmenters()
    assert {"GreedyGaussianSegmenter", "HMMSegmenter", "ClaSPSegmenter"} <= set(names)
    assert "BaseSegmenter" not in names


def test_unknown_estimator_names_list_aeons_segmenters():
    with pytest.raises(KeyError, match="InformationGainSegmenter"):
        get_segmenter("aeon:NoSuchSegmenter")
    seg = AeonSegmenter("NoSuchSegmenter")  # __init__ only stores
    with pytest.raises(ValueError, match="not a segmenter of aeon.segmentation.*BinSegmenter"):
        seg.fit([planted(0)[0]], dt=DT)
    assert not seg.is_fitted


def test_slow_is_declared_per_estimator():
    assert AeonSegmenter.slow is True  # the class: the family holds slow members
    assert AeonSegmenter("ClaSPSegmenter").slow is True
    assert AeonSegmenter("HMMSegmenter").slow is False
    assert AeonSegmenter("SomethingElse").slow is True
    assert set(SLOW) == set(ad.aeon_segmenters())


# -------------------------------------------------- planted change points
@pytest.mark.parametrize("estimator", [*COUNTED, "HMMSegmenter"])
def test_tuned_on_training_boundaries_finds_planted_change_points(estimator):
    train = [planted(s) for s in range(3)]
    test = [planted(s) for s in (10, 11, 12)]
    seg = AeonSegmenter(estimator, features="pos", downsample=1, n_states=4, margin_samples=3)
    seg.fit([x for x, _ in train], [b for _, b in train], dt=DT)
    assert seg.tuning_score_ >= 0.8 and len(seg.tuning_table_) > 1
    if estimator == "HMMSegmenter":
        assert seg.scale_ is None and seg.penalty_ in (32.0, 16.0, 8.0, 4.0, 2.0, 1.0, 0.5)
    else:
        assert seg.penalty_ is None and seg.scale_ is not None
    pred = seg.predict([x for x, _ in test], dt=DT)
    check_boundaries(pred, [x for x, _ in test])
    assert_found(pred, [b for _, b in test], tol=2)


@pytest.mark.parametrize("estimator", COUNTED)
def test_fixed_number_of_segments(estimator):
    x, b = planted(3, n_seg=3)
    seg = AeonSegmenter(estimator, n_segments=3, features="pos", downsample=1).fit([x], dt=DT)
    assert seg.scale_ is None and seg.tuning_table_ == []
    assert_found(seg.predict([x], dt=DT), [b], tol=2)


def test_without_boundaries_aeons_default_count():
    # BinSegmenter's own default is one change point: the largest jump
    x, b = planted(4, n_seg=2)
    seg = AeonSegmenter("BinSegmenter", features="pos", downsample=1).fit([x], dt=DT)
    assert seg.median_segment_ is None and seg.features_ == "pos"
    assert_found(seg.predict([x], dt=DT), [b], tol=2)


def test_clasp_finds_changes_of_period(clasp_warm):
    test = [sines(s) for s in (1, 2)]
    seg = AeonSegmenter("ClaSPSegmenter", n_segments=3, window=10, features="pos", downsample=1)
    pred = seg.fit([x for x, _ in test], dt=DT).predict([x for x, _ in test], dt=DT)
    # ClaSP places a change within about one window (10 samples)
    assert_found(pred, [b for _, b in test], tol=10)


@pytest.mark.parametrize("estimator", ["GreedyGaussianSegmenter", "InformationGainSegmenter"])
def test_stages_of_one_run_equal_runs_per_count(estimator, clasp_warm):
    cls = ad.aeon_class(estimator)
    f = planted(5, n_seg=4)[0]
    knobs = {"penalty": None, "window": 10, "min_size": 3, "n_states": 3, "seed": 0}
    staged = ad.run_aeon_counts(cls, f, knobs, {}, [2, 3, 4, 5])
    for c in (2, 3, 4, 5):
        direct = ad.run_aeon(cls, f, {**knobs, "n_segments": c}, {})
        np.testing.assert_array_equal(staged[c], direct, err_msg=f"{c} segments")
    assert len(staged[4]) == 3


def test_clasp_stages_equal_runs_per_count(clasp_warm):
    cls = ad.aeon_class("ClaSPSegmenter")
    f = np.concatenate([sines(6)[0], sines(7, periods=(15, 6))[0]])
    knobs = {"penalty": None, "window": 10, "min_size": 3, "n_states": 3, "seed": 0}
    staged = ad.run_aeon_counts(cls, f, knobs, {}, [2, 3, 4])
    for c in (2, 3, 4):
        direct = ad.run_aeon(cls, f, {**knobs, "n_segments": c}, {})
        np.testing.assert_array_equal(staged[c], direct, err_msg=f"{c} segments")


# ------------------------------------------------- working rate and pieces
def test_pieces_and_the_working_rate(monkeypatch):
    seen = []

    def fake(cls, f, knobs, extra):
        seen.append((len(f), knobs["n_segments"]))
        return np.array([len(f) // 2], dtype=np.int64)

    monkeypatch.setattr("baselines.aeon.run_aeon", fake)
    x = np.cumsum(np.random.default_rng(0).standard_normal((1000, 2)), axis=0)
    seg = AeonSegmenter("BinSegmenter", downsample=4, max_samples=60, tune=False)
    seg.fit([x], [np.array([100, 300, 500, 700, 900])], dt=DT)
    # median segment 200 data samples = 50 working samples: pieces of up to 4 * 50
    assert seg.median_segment_ == 50.0 and seg.piece_samples_ == 200
    (pred,) = seg.predict([x], dt=DT)
    # 250 working samples in two equal pieces of 125, each cut in its middle,
    # with round(125 / 50) = 2 segments each; indices back at the data's rate
    assert seen == [(125, 2), (125, 2)]
    np.testing.assert_array_equal(pred, np.array([62, 125 + 62]) * 4)


def test_auto_downsample_follows_the_movement_rate():
    # piecewise-linear reaches sampled far finer than the movement needs
    rng = np.random.default_rng(8)
    knots = np.array([0, 300, 660, 1000, 1320])
    pts = rng.uniform(-1, 1, size=(len(knots), 3))
    t = np.arange(knots[-1] + 1)
    x = np.stack([np.interp(t, knots, pts[:, j]) for j in range(3)], axis=1)
    b = knots[1:-1]
    seg = AeonSegmenter("BinSegmenter", features="vel", tune=False).fit([x], [b], dt=DT)
    k = seg.downsample_
    lengths = np.diff([0, *b, len(x)])  # 300, 360, 340, 321
    assert k > 1 and seg.median_segment_ == pytest.approx(np.median(lengths) / k)
    assert_found(seg.predict([x], dt=DT), [b], tol=2 * k)


# ------------------------------------------------------------- adapters
def test_hmm_emissions_from_quantiles():
    z = np.random.default_rng(1).standard_normal(500)
    args = ad.hmm_arguments(z, 4, penalty=3.0)
    means = np.quantile(z, [0.125, 0.375, 0.625, 0.875])
    sd = np.mean(np.diff(means))
    for g, m in zip(args["emission_funcs"], means, strict=True):
        for v in (-2.0, 0.1, 1.7):
            assert g(v) == pytest.approx(norm.pdf(v, loc=m, scale=sd), rel=1e-12)
        assert g(1e6) == ad.DENSITY_FLOOR  # never 0: Viterbi takes logarithms
    a = args["transition_prob_mat"]
    np.testing.assert_allclose(a.sum(axis=1), 1.0)
    np.testing.assert_allclose(np.diag(a), 1 - np.exp(-3.0))
    assert a[0, 1] == pytest.approx(np.exp(-3.0) / 3)


def test_series_reductions():
    rng = np.random.default_rng(2)
    t = np.linspace(-1, 1, 200)
    u = np.array([0.3, -0.9, 0.2])
    f = np.outer(t, u) + 1e-3 * rng.standard_normal((200, 3))
    z = ad.first_component(f)
    # the dominant direction's scores, signed so that the largest loading (|-0.9|) is positive
    assert np.corrcoef(z, -t)[0, 1] > 0.999
    assert ad.series_for(ad.aeon_class("BinSegmenter"), f).shape == (200,)
    one = f[:, :1]
    two = ad.series_for(ad.aeon_class("GreedyGaussianSegmenter"), one)
    np.testing.assert_allclose(two, np.hstack([one, one.max() - one]))
    g = ad.series_for(ad.aeon_class("InformationGainSegmenter"), f)
    assert g.shape == (200, 6) and g.min() >= 0 and g.max() <= 1
    np.testing.assert_allclose(g.sum(axis=1), 3.0)


def test_outputs_become_interior_boundaries():
    # labels per sample (aeon's returns_dense False): a boundary where a label changes
    got = ad.boundaries_from_output([0, 0, 1, 1, 1, 0, 0], 7, dense=False, name="X")
    np.testing.assert_array_equal(got, [2, 5])
    # change points (returns_dense True): sorted, unique, interior
    got = ad.boundaries_from_output([9, 0, 3, 3, 10], 10, dense=True, name="X")
    assert got.dtype == np.int64 and got.tolist() == [3, 9]
    assert ad.boundaries_from_output(None, 10, dense=True, name="X").tolist() == []
    with pytest.raises(ValueError, match="X gave 3 labels for a series of 5"):
        ad.boundaries_from_output([0, 1, 1], 5, dense=False, name="X")


# ------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    ("params", "match"),
    [
        ({"estimator": "HMMSegmenter", "n_segments": 3}, "HMMSegmenter takes no number"),
        ({"estimator": "BinSegmenter", "penalty": 2.0}, "BinSegmenter takes no penalty"),
        ({"estimator": "HMMSegmenter", "penalty": -1.0}, "penalty must be a number > 0"),
        ({"estimator": "EAggloSegmenter", "penalty": "big"}, "penalty must be one of"),
        ({"estimator": "BinSegmenter", "n_segments": 0}, "n_segments must be an integer >= 1"),
        ({"estimator": "BinSegmenter", "features": "acc"}, "features must be 'auto' or one of"),
        ({"estimator": "BinSegmenter", "downsample": 0}, "downsample must be 'auto'"),
        ({"estimator": "BinSegmenter", "estimator_params": {"nope": 1}}, r"has no \['nope'\]"),
    ],
)
def test_bad_settings(params, match):
    seg = AeonSegmenter(**params)
    with pytest.raises(ValueError, match=match):
        seg.fit([planted(0)[0]], dt=DT)
    assert not seg.is_fitted


def test_bad_trajectories():
    x, b = planted(0)
    seg = AeonSegmenter("BinSegmenter", features="pos", downsample=1).fit([x], [b], dt=DT)
    with pytest.raises(ValueError, match="at least 3"):
        seg.predict([x[:2]], dt=DT)
    bad = x.copy()
    bad[7, 1] = np.nan
    with pytest.raises(ValueError, match="finite"):
        seg.predict([x, bad], dt=DT)
    with pytest.raises(ValueError, match="finite"):
        AeonSegmenter("BinSegmenter").fit([bad], dt=DT)
    # the shortest accepted trajectory gives (empty) valid output
    check_boundaries(seg.predict([x[:3]], dt=DT), [x[:3]])


@pytest.mark.skipif(importlib.util.find_spec("stumpy") is not None, reason="stumpy is installed")
def test_missing_dependency_is_named():
    with pytest.raises(ValueError, match="FLUSSSegmenter.*stumpy"):
        AeonSegmenter("FLUSSSegmenter").fit([planted(0)[0]], dt=DT)


# --------------------------------------------------------- save and load
def test_save_load_round_trip_of_a_tuned_model(tmp_path):
    train = [planted(s) for s in range(3)]
    seg = AeonSegmenter("GreedyGaussianSegmenter", features="pos", downsample=2, max_tune=2)
    seg.fit([x for x, _ in train], [b for _, b in train], dt=DT)
    seg.save(tmp_path / "ggs.npz")
    again = AeonSegmenter.load(tmp_path / "ggs.npz")
    assert again.get_params() == seg.get_params()
    assert again.tuning_table_ == seg.tuning_table_ and again.scale_ == seg.scale_
    X = [planted(s)[0] for s in (20, 21)]
    for u, v in zip(again.predict(X, dt=DT), seg.predict(X, dt=DT), strict=True):
        np.testing.assert_array_equal(u, v)


# ----------------------------------- the contract's checks on family members
#: the class's test settings (HMM) and the greedy Gaussian member
CONTRACT_MEMBERS = {
    "aeon_test_hmm": None,
    "aeon_test_ggs": {"estimator": "GreedyGaussianSegmenter", "features": "direction"},
}
CONTRACT_CHECKS = [
    contract.test_output_format,
    contract.test_determinism,
    contract.test_not_fitted_error,
    contract.test_save_load_round_trip,
    contract.test_bad_input,
    contract.test_foreign_or_corrupt_model_file,
    contract.test_capabilities_are_honoured,
    contract.test_recovers_obvious_boundaries,
]
#: these two read the class's own test settings, so they run on its test member only
CLASS_CHECKS = [contract.test_test_params_are_settings, contract.test_module_class_spec]


@pytest.fixture
def as_registered(monkeypatch):
    """Run the contract's checks on a family member under a temporary registry name."""

    def use(name):
        base._registry()
        monkeypatch.setitem(base._REGISTRY, name, "baselines.aeon:AeonSegmenter")
        # the contract skips classes that declare slow = True (the family's class does)
        monkeypatch.setattr(contract, "segmenter_or_skip", lambda _name: AeonSegmenter)
        extra = CONTRACT_MEMBERS[name]
        if extra is not None:
            params = {**AeonSegmenter._get_test_params(), "max_tune": 3, **extra}
            monkeypatch.setattr(contract, "make", lambda cls: cls(**params))

    return use


@pytest.mark.parametrize("name", list(CONTRACT_MEMBERS))
@pytest.mark.parametrize("check", CONTRACT_CHECKS, ids=lambda f: f.__name__)
def test_contract(check, name, as_registered, easy, tmp_path):  # noqa: F811
    as_registered(name)
    kwargs = {"name": name, "easy": easy, "tmp_path": tmp_path}
    check(**{k: kwargs[k] for k in check.__code__.co_varnames[: check.__code__.co_argcount]})


@pytest.mark.parametrize("check", CLASS_CHECKS, ids=lambda f: f.__name__)
def test_contract_class_settings(check, as_registered):
    as_registered("aeon_test_hmm")
    check(name="aeon_test_hmm")


def test_saved_family_member_loads_through_segmenter_load(tmp_path):
    x, b = planted(0)
    seg = AeonSegmenter("BinSegmenter", features="pos", downsample=1).fit([x], [b], dt=DT)
    seg.save(tmp_path / "m.npz")
    for again in (AeonSegmenter.load(tmp_path / "m.npz"), Segmenter.load(tmp_path / "m.npz")):
        assert type(again) is AeonSegmenter and again.estimator == "BinSegmenter"
        np.testing.assert_array_equal(again.predict([x], dt=DT)[0], seg.predict([x], dt=DT)[0])
