"""The contract every registered segmenter passes, checked automatically.

Each test is parametrised over the whole registry of
:mod:`probseg.segmenters.base`; a new segmenter gets these checks by being
registered. Every segmenter runs with the tiny settings it declares in
``_get_test_params()``. Skipped, with the reason shown:

* a registered name whose module does not exist (yet);
* a class with ``slow = True`` (ClaSP compiles for a minute in every new
  process), unless the environment sets ``PROBSEG_SLOW=1``.

Checks: settings, output format (sorted, unique, interior ``int64`` indices,
one array per input), input left unchanged, a data set gives the same as its
arrays, determinism, not-fitted errors, a save/load round trip, bad input (DoF
count, NaN, empty list, too short, foreign or corrupt model files),
capability declarations (``predict_proba``, ``predict_labels``), ``module:Class``
specs, and the recovery of obvious boundaries on an easy stitched sample (the
toy library of ``tests/conftest.py``, rest regime, fit on 20 tasks, predict
10: F >= 0.8 at 0.1 s, except for ``uniform``, the floor, which only has to
give valid output). A class whose tiny settings are too small to learn the
easy sample may declare ``_get_recovery_params()`` (a classmethod, still
small) for that one check; it defaults to ``_get_test_params()``.
"""

from __future__ import annotations

import os
import textwrap

import numpy as np
import pytest

from probseg.data import SegmentationDataset
from probseg.metrics import f_score
from probseg.segmenters import base
from probseg.segmenters.base import (
    NotFittedError,
    Segmenter,
    available_segmenters,
    get_segmenter,
    segmenter_class,
)
from probseg.stitch import StitchConfig, stitch

RUN_SLOW = os.environ.get("PROBSEG_SLOW") == "1"
NAMES = sorted(base._registry())
#: segmenters exempt from the recovery threshold (they ignore the signal)
FLOORS = {"uniform"}
EASY_MIN_F = 0.8
N_TRAIN, N_TEST = 20, 10


# ------------------------------------------------------------------ helpers
def segmenter_or_skip(name: str) -> type[Segmenter]:
    """The class registered under ``name``, or skip the test with the reason."""
    if name not in available_segmenters():
        module = base._registry()[name].split(":")[0]
        pytest.skip(f"{name}: module {module} does not exist yet")
    cls = segmenter_class(name)
    if getattr(cls, "slow", False) and not RUN_SLOW:
        pytest.skip(f"{name} declares slow = True; set PROBSEG_SLOW=1 to run it")
    return cls


def make(cls: type[Segmenter]) -> Segmenter:
    return cls(**cls._get_test_params())


@pytest.fixture(scope="module")
def easy(toy_library):
    """Train (20) and test (10) tasks stitched from the toy library, rest regime."""
    cfg = StitchConfig(regime="rest", n_primitives=(3, 4))
    ds = stitch(toy_library, N_TRAIN + N_TEST, seed=11, config=cfg, dtype=np.float64)
    return ds[:N_TRAIN], ds[N_TRAIN:]


_FITTED: dict[str, Segmenter] = {}


def fitted(name: str, cls, train) -> Segmenter:
    """One model per segmenter fitted on the easy training set (shared; do not refit)."""
    if name not in _FITTED:
        _FITTED[name] = make(cls).fit(train)
    return _FITTED[name]


def check_boundaries(pred, X) -> None:
    assert isinstance(pred, list), type(pred)
    assert len(pred) == len(X), "one output per input trajectory"
    for i, (b, x) in enumerate(zip(pred, X, strict=True)):
        assert isinstance(b, np.ndarray), f"pred[{i}] is a {type(b).__name__}"
        assert b.ndim == 1 and b.dtype == np.int64, (b.shape, b.dtype)
        assert np.all(np.diff(b) > 0), f"pred[{i}] not sorted and unique: {b}"
        assert np.all((b > 0) & (b < len(x))), f"pred[{i}] not interior (T={len(x)}): {b}"


def xs(ds: SegmentationDataset) -> list[np.ndarray]:
    return [np.array(x, dtype=np.float64) for x in ds.trajectories("cartesian")]


# ------------------------------------------------------------------- checks
@pytest.mark.parametrize("name", NAMES)
def test_test_params_are_settings(name):
    cls = segmenter_or_skip(name)
    params = cls._get_test_params()
    assert set(params) <= set(cls._param_names()), "test params must be constructor settings"
    seg = make(cls)
    assert not seg.is_fitted
    got = seg.get_params()
    assert {k: got[k] for k in params} == params, "__init__ must store settings unchanged"
    assert isinstance(cls.min_length, int) and cls.min_length >= 1


@pytest.mark.parametrize("name", NAMES)
def test_output_format(name, easy):
    cls = segmenter_or_skip(name)
    train, test = easy
    seg = fitted(name, cls, train)
    X = xs(test)
    before = [x.copy() for x in X]
    pred = seg.predict(X, dt=test.dt)
    check_boundaries(pred, X)
    for x, b in zip(X, before, strict=True):
        np.testing.assert_array_equal(x, b, err_msg="predict must not change its input")
    # a data set gives the same as its arrays with its dt
    for a, b in zip(seg.predict(test), pred, strict=True):
        np.testing.assert_array_equal(a, b)
    # one trajectory, and a subset: one output each, the same as in the full list
    one = seg.predict(X[3:4], dt=test.dt)
    check_boundaries(one, X[3:4])
    np.testing.assert_array_equal(one[0], pred[3])


@pytest.mark.parametrize("name", NAMES)
def test_determinism(name, easy):
    cls = segmenter_or_skip(name)
    train, test = easy
    X = xs(test)
    a = make(cls).fit(train)
    b = make(cls).fit(train)
    pa, pb = a.predict(X, dt=test.dt), b.predict(X, dt=test.dt)
    for u, v in zip(pa, pb, strict=True):
        np.testing.assert_array_equal(u, v, err_msg="two fits with the same settings differ")
    # predicting twice and refitting the same object change nothing either
    for u, v in zip(pa, a.predict(X, dt=test.dt), strict=True):
        np.testing.assert_array_equal(u, v)
    for u, v in zip(pa, a.fit(train).predict(X, dt=test.dt), strict=True):
        np.testing.assert_array_equal(u, v)
    if cls.has_proba:
        for u, v in zip(
            a.predict_proba(X, dt=test.dt), b.predict_proba(X, dt=test.dt), strict=True
        ):
            np.testing.assert_array_equal(u, v)


@pytest.mark.parametrize("name", NAMES)
def test_not_fitted_error(name, easy, tmp_path):
    cls = segmenter_or_skip(name)
    X = xs(easy[1])[:2]
    seg = make(cls)
    with pytest.raises(NotFittedError, match="not fitted"):
        seg.predict(X)
    with pytest.raises(NotFittedError):
        seg.save(tmp_path / "m.npz")
    if cls.has_proba:
        with pytest.raises(NotFittedError):
            seg.predict_proba(X)
    if cls.has_labels:
        with pytest.raises(NotFittedError):
            seg.predict_labels(X)
    assert not (tmp_path / "m.npz").exists()


@pytest.mark.parametrize("name", NAMES)
def test_save_load_round_trip(name, easy, tmp_path):
    cls = segmenter_or_skip(name)
    train, test = easy
    seg = fitted(name, cls, train)
    X = xs(test)
    path = tmp_path / "model.npz"
    seg.save(path)
    # pickle-free
    with np.load(path, allow_pickle=False) as npz:
        for k in npz.files:
            npz[k]
    for again in (Segmenter.load(path), cls.load(path)):
        assert type(again) is cls
        assert again.get_params() == seg.get_params() or _json_equal(
            again.get_params(), seg.get_params()
        )
        assert again.is_fitted and again.dt_ == seg.dt_ and again.n_dofs_ == seg.n_dofs_
        for u, v in zip(again.predict(X, dt=test.dt), seg.predict(X, dt=test.dt), strict=True):
            np.testing.assert_array_equal(u, v, err_msg="a loaded model predicts differently")
        if cls.has_proba:
            for u, v in zip(again.predict_proba(X), seg.predict_proba(X), strict=True):
                np.testing.assert_allclose(u, v, rtol=1e-6, atol=1e-9)
        if cls.has_labels:
            assert again.predict_labels(X) == seg.predict_labels(X)
    # saving again gives a file that loads the same (state survives two trips)
    Segmenter.load(path).save(tmp_path / "again.npz")
    for u, v in zip(Segmenter.load(tmp_path / "again.npz").predict(X), seg.predict(X), strict=True):
        np.testing.assert_array_equal(u, v)


def _json_equal(a, b) -> bool:
    import json

    return json.dumps(a, sort_keys=True, default=list) == json.dumps(
        b, sort_keys=True, default=list
    )


@pytest.mark.parametrize("name", NAMES)
def test_bad_input(name, easy):
    cls = segmenter_or_skip(name)
    train, test = easy
    seg = fitted(name, cls, train)
    X = xs(test)
    d = X[0].shape[1]
    with pytest.raises(ValueError, match=f"{d} DoFs"):
        seg.predict([np.hstack([X[0], X[0][:, :1]])])
    bad = X[0].copy()
    bad[len(bad) // 2, 0] = np.nan
    with pytest.raises(ValueError, match="finite"):
        seg.predict([X[1], bad])
    with pytest.raises(ValueError, match="empty"):
        seg.predict([])
    with pytest.raises(ValueError, match="wrap it in a list"):
        seg.predict(X[0])
    n = cls.min_length
    if n > 1:
        with pytest.raises(ValueError, match=f"at least {n}"):
            seg.predict([X[0][: n - 1]])
    # the shortest trajectory it supports gives valid output
    check_boundaries(seg.predict([X[0][:n]]), [X[0][:n]])
    # the same checks on fit
    fresh = make(cls)
    with pytest.raises(ValueError, match="empty"):
        fresh.fit([], dt=train.dt)
    tr = xs(train)
    bad_tr = tr[0].copy()
    bad_tr[len(bad_tr) // 3, -1] = np.inf
    with pytest.raises(ValueError, match="finite"):
        fresh.fit([bad_tr] + tr[1:], list(train.boundaries), dt=train.dt)
    with pytest.raises(ValueError, match="same number of DoFs"):
        fresh.fit([tr[0], tr[1][:, :2]], list(train.boundaries[:2]), dt=train.dt)
    if cls.supervised:
        with pytest.raises(ValueError, match="supervised"):
            fresh.fit(tr, dt=train.dt)
    assert not fresh.is_fitted, "a failed fit must not leave a fitted-looking model"


@pytest.mark.parametrize("name", NAMES)
def test_foreign_or_corrupt_model_file(name, easy, tmp_path):
    cls = segmenter_or_skip(name)
    seg = fitted(name, cls, easy[0])
    # a data set is not a model
    easy[1].save(tmp_path / "data.npz")
    with pytest.raises(ValueError, match="not a saved segmenter"):
        cls.load(tmp_path / "data.npz")
    # a file of another segmenter class
    other = OtherSegmenter().fit([np.zeros((5, 3))])
    other.save(tmp_path / "other.npz")
    with pytest.raises(ValueError, match="OtherSegmenter"):
        cls.load(tmp_path / "other.npz")
    with pytest.raises(ValueError, match="not a registered segmenter"):
        Segmenter.load(tmp_path / "other.npz")
    # corrupt: garbage, a truncated model, a plain npz without metadata
    (tmp_path / "junk.npz").write_bytes(b"PK\x03\x04 this is no zip archive")
    with pytest.raises(ValueError, match="corrupt"):
        cls.load(tmp_path / "junk.npz")
    seg.save(tmp_path / "good.npz")
    raw = (tmp_path / "good.npz").read_bytes()
    (tmp_path / "cut.npz").write_bytes(raw[: len(raw) // 2])
    with pytest.raises(ValueError, match="corrupt"):
        Segmenter.load(tmp_path / "cut.npz")
    np.savez(tmp_path / "plain.npz", w=np.zeros(3))
    with pytest.raises(ValueError, match="not a probseg file"):
        cls.load(tmp_path / "plain.npz")
    with pytest.raises(ValueError, match="does not exist"):
        cls.load(tmp_path / "missing.npz")


class OtherSegmenter(Segmenter):
    """A segmenter of another class, for the foreign-file checks."""

    def __init__(self):
        pass

    def _fit(self, X, boundaries, labels, dt):
        pass

    def _predict(self, X, dt):
        return [np.zeros(0, dtype=np.int64) for _ in X]


@pytest.mark.parametrize("name", NAMES)
def test_capabilities_are_honoured(name, easy):
    cls = segmenter_or_skip(name)
    train, test = easy
    seg = fitted(name, cls, train)
    X = xs(test)
    pred = seg.predict(X)
    if cls.has_proba:
        proba = seg.predict_proba(X)
        assert isinstance(proba, list) and len(proba) == len(X)
        for p, x in zip(proba, X, strict=True):
            assert isinstance(p, np.ndarray) and p.shape == (len(x),) and p.dtype == np.float64
            assert np.all(np.isfinite(p)) and p.min() >= 0.0 and p.max() <= 1.0
    else:
        with pytest.raises(NotImplementedError):
            seg.predict_proba(X)
    if cls.has_labels:
        labels = seg.predict_labels(X)
        assert isinstance(labels, list) and len(labels) == len(X)
        for lab, b in zip(labels, pred, strict=True):
            assert len(lab) == len(b) + 1, "one label per predicted segment"
            assert all(isinstance(s, str) and s for s in lab)
    else:
        with pytest.raises(NotImplementedError):
            seg.predict_labels(X)


@pytest.mark.parametrize("name", NAMES)
def test_module_class_spec(name):
    cls = segmenter_or_skip(name)
    spec = base._registry()[name]
    assert segmenter_class(spec) is cls
    params = cls._get_test_params()
    seg = get_segmenter(spec, **params)
    assert type(seg) is cls and {k: seg.get_params()[k] for k in params} == params


@pytest.mark.parametrize("name", NAMES)
def test_recovers_obvious_boundaries(name, easy):
    cls = segmenter_or_skip(name)
    train, test = easy
    recovery = getattr(cls, "_get_recovery_params", None)
    if recovery is None:
        seg = fitted(name, cls, train)
    else:
        seg = cls(**recovery()).fit(train)
    pred = seg.predict(test)
    check_boundaries(pred, xs(test))
    if name in FLOORS:
        return
    score = f_score(test.boundaries, pred, margin_s=0.1, dt=test.dt)
    assert score.f >= EASY_MIN_F, (
        f"{name}: F = {score.f:.3f} at 0.1 s on the easy stitched sample "
        f"(P = {score.precision:.3f}, R = {score.recall:.3f}); expected >= {EASY_MIN_F}"
    )


# ------------------------------------------------------------- module:Class
def test_module_class_spec_from_a_user_module(tmp_path, monkeypatch):
    (tmp_path / "my_user_segmenters.py").write_text(
        textwrap.dedent(
            """
            import numpy as np
            from probseg.segmenters.base import Segmenter

            class Halves(Segmenter):
                def __init__(self, parts=2):
                    self.parts = parts

                def _fit(self, X, boundaries, labels, dt):
                    self.seen_ = len(X)

                def _predict(self, X, dt):
                    return [np.arange(1, self.parts) * len(x) // self.parts for x in X]
            """
        )
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    seg = get_segmenter("my_user_segmenters:Halves", parts=4)
    assert seg.parts == 4
    pred = seg.fit([np.zeros((100, 2))]).predict([np.zeros((40, 2))])
    assert pred[0].tolist() == [10, 20, 30]
    with pytest.raises(KeyError, match="has no 'Quarters'"):
        get_segmenter("my_user_segmenters:Quarters")
