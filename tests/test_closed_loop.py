"""The closed-loop segmenter: EM library -> stitched tasks -> neural detector, no label used."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from probseg.segmenters.base import Segmenter, get_segmenter
from probseg.segmenters.closed_loop import ClosedLoopSegmenter
from probseg.stitch import StitchConfig, stitch


@pytest.fixture(scope="module")
def tasks(toy_library):
    return stitch(toy_library, 12, seed=3, config=StitchConfig(regime="rest"))


def _fitted(tasks, **fit):
    seg = ClosedLoopSegmenter(**ClosedLoopSegmenter._get_test_params())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the tiny EM does not converge
        return seg.fit(tasks.trajectories("cartesian"), dt=tasks.dt, **fit)


def test_no_label_is_used(tasks):
    X = tasks.trajectories("cartesian")
    plain = _fitted(tasks)
    told = _fitted(tasks, boundaries=tasks.boundaries, labels=tasks.labels)
    for a, b in zip(plain.predict(X, dt=tasks.dt), told.predict(X, dt=tasks.dt), strict=True):
        np.testing.assert_array_equal(a, b)
    pa = plain.predict_proba(X[:2], dt=tasks.dt)
    pb = told.predict_proba(X[:2], dt=tasks.dt)
    for a, b in zip(pa, pb, strict=True):
        np.testing.assert_array_equal(a, b)


def test_stages_and_labels_are_the_learned_primitives(tasks):
    seg = _fitted(tasks)
    em = seg.em_segmenter
    assert seg.n_primitives_ == em.n_primitives_
    assert seg.synthetic_val_f_ == seg.detector_.val_f_
    assert seg.detector_.dt_ == pytest.approx(tasks.dt)
    # the detector was trained on tasks of the learned library: its classes are its primitives
    assert set(seg.detector_.classes_) <= set(em.promps())
    labels = seg.predict_labels(tasks.trajectories("cartesian")[:3], dt=tasks.dt)
    assert all(set(lab) <= set(em.promps()) for lab in labels)


def test_save_keeps_the_detector_and_drops_the_em_stage(tasks, tmp_path):
    seg = _fitted(tasks)
    path = tmp_path / "loop.npz"
    seg.save(path)
    back = Segmenter.load(path)
    assert isinstance(back, ClosedLoopSegmenter) and back.em_segmenter is None
    assert back.n_primitives_ == seg.n_primitives_
    assert back.synthetic_val_f_ == seg.synthetic_val_f_
    X = tasks.trajectories("cartesian")[:4]
    for a, b in zip(seg.predict(X, dt=tasks.dt), back.predict(X, dt=tasks.dt), strict=True):
        np.testing.assert_array_equal(a, b)


def test_fit_recordings_reads_no_label(recset):
    kw = ClosedLoopSegmenter._get_test_params()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a = ClosedLoopSegmenter(**kw).fit_recordings(recset, [0, 1, 2])
        b = ClosedLoopSegmenter(**kw).fit_recordings(recset, [0, 1, 2], unlabelled=True)
    x = recset.recordings[3].data
    np.testing.assert_array_equal(a.predict([x], dt=recset.dt)[0], b.predict([x], dt=recset.dt)[0])
    assert a.dt_ == b.dt_
    assert a.n_stitched_ == kw["n_stitched"]


def test_fit_recordings_n_stitched_is_for_that_fit_only(recset):
    kw = ClosedLoopSegmenter._get_test_params()
    seg = ClosedLoopSegmenter(**kw)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        seg.fit_recordings(recset, [0, 1, 2], n_stitched=kw["n_stitched"] + 4)
    assert seg.n_stitched == kw["n_stitched"] and seg.n_stitched_ == kw["n_stitched"] + 4
    assert not hasattr(seg, "_n_stitched_override")
    with pytest.raises(ValueError, match="n_stitched must be an integer >= 4"):
        seg.fit_recordings(recset, [0, 1, 2], n_stitched=2)


@pytest.mark.parametrize(
    "bad, match",
    [
        ({"em": [1, 2]}, "em must be a dict"),
        ({"detector": {"seed": 3}}, "give the seed"),
        ({"n_stitched": 2}, "n_stitched"),
        ({"library_demos": 1}, "library_demos"),
        ({"rounds": 0}, "rounds must be an integer >= 1"),
        ({"rounds": 1.5}, "rounds must be an integer >= 1"),
        ({"self_train": 1}, "self_train must be True or False"),
    ],
)
def test_bad_settings_are_named(tasks, bad, match):
    seg = ClosedLoopSegmenter(**dict(ClosedLoopSegmenter._get_test_params(), **bad))
    with pytest.raises(ValueError, match=match):
        seg.fit(tasks.trajectories("cartesian"), dt=tasks.dt)


def test_registered_and_a_file_without_its_detector_is_refused(tasks, tmp_path):
    assert isinstance(get_segmenter("closed_loop"), ClosedLoopSegmenter)
    seg = _fitted(tasks)
    js, arrays = seg._get_state()
    js = dict(js)
    del js["detector"]
    with pytest.raises(ValueError, match="lacks its detector"):
        ClosedLoopSegmenter()._set_state(js, arrays)


def test_a_second_round_starts_from_the_first_detector(tasks, monkeypatch):
    """Round 2's EM is started from round 1's detector (its file's bytes); the detector
    of the last round is the one kept, and every round is recorded."""
    from probseg.segmenters.em_hsmm.candidates import digest

    saved = []
    orig = ClosedLoopSegmenter._new_detector

    def spy(self):
        det = orig(self)
        real_save = det.save

        def save(path):
            real_save(path)
            with open(path, "rb") as fh:
                saved.append(fh.read())

        det.save = save
        return det

    monkeypatch.setattr(ClosedLoopSegmenter, "_new_detector", spy)
    seg = _fitted_with(tasks, rounds=2)
    first, second = seg.em_stages
    assert first.init != "proposal" and first.candidates == "speed"  # the settings given
    assert second.init == "proposal" and second is seg.em_segmenter
    assert second.candidates.endswith("detector0.npz")
    assert len(saved) == 1 and second.proposal_sha256_ == digest(saved[0])
    assert [r["n_primitives"] for r in seg.rounds_] == [first.n_primitives_, second.n_primitives_]
    assert seg.n_primitives_ == second.n_primitives_
    assert seg.synthetic_val_f_ == seg.detector_.val_f_ == seg.rounds_[-1]["synthetic_val_f"]


@pytest.mark.parametrize("self_train", [True, False])
def test_self_training_adds_the_demonstrations_with_the_em_cuts(tasks, monkeypatch, self_train):
    from probseg.segmenters.neural import NeuralSegmenter

    calls = []
    real_fit = NeuralSegmenter.fit

    def spy(det, X, boundaries=None, labels=None, dt=None):
        calls.append((X, boundaries, labels))
        return real_fit(det, X, boundaries, labels, dt=dt)

    monkeypatch.setattr(NeuralSegmenter, "fit", spy)
    seg = _fitted_with(tasks, self_train=self_train)
    X = tasks.trajectories("cartesian")
    ((TX, TB, TL),) = calls
    n = seg.n_stitched_
    if not self_train:  # the stitched data set alone
        assert len(TX) == n and TB is None
        return
    assert len(TX) == n + len(X)
    em = seg.em_segmenter
    for x, tx in zip(X, TX[n:], strict=True):
        np.testing.assert_array_equal(x, tx)
    for b, tb in zip(em.predict(X, dt=tasks.dt), TB[n:], strict=True):
        np.testing.assert_array_equal(b, tb)
    assert TL[n:] == em.predict_labels(X, dt=tasks.dt)
    assert set(lab for ls in TL for lab in ls) <= set(em.promps())


def _fitted_with(tasks, **settings):
    seg = ClosedLoopSegmenter(**dict(ClosedLoopSegmenter._get_test_params(), **settings))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return seg.fit(tasks.trajectories("cartesian"), dt=tasks.dt)
