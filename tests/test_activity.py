"""The activity channels of the neural detector and the synthetic activity corpus.

Checks: the channels do not depend on the columns' order, units, offsets or
an added constant column; the two-sided contrasts peak at a planted change
of posture and at a change of movement with the same posture; the channels
land on exactly the model's grid at every rate; a detector with
``features="activity"`` trains, predicts on other channel counts and saves;
the corpus is reproducible and well formed, and bad settings are refused.
"""

from __future__ import annotations

import numpy as np
import pytest

from probseg.activity_corpus import ActivityConfig, activity_corpus
from probseg.segmenters.neural import NeuralSegmenter
from probseg.segmenters.neural.activity import (
    ACTIVITY_CHANNELS,
    WINDOWS_S,
    activity_at_rate,
    activity_features,
)
from probseg.segmenters.neural.inputs import FEATURE_SETS
from probseg.signal import resample

DT = 0.02
#: the posture contrast at the half-window of 1 s: channel 2 + 3 * index
POSTURE_1S = 2 + 3 * WINDOWS_S.index(1.0)
ACTIVITY_1S = POSTURE_1S + 1


def _moving(n: int, d: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.arange(n) * DT
    return np.sin(2 * np.pi * 1.3 * t[:, None] + rng.uniform(0, 6, d)) + 0.01 * rng.standard_normal(
        (n, d)
    )


def test_channel_count_matches_the_feature_set():
    f = activity_features(_moving(400, 3, 0), DT)
    assert f.shape == (400, ACTIVITY_CHANNELS) and FEATURE_SETS["activity"] == ACTIVITY_CHANNELS
    assert f.dtype == np.float32 and np.all(np.isfinite(f))


def test_channels_do_not_depend_on_order_units_offsets_or_a_constant_column():
    x = _moving(600, 4, 1)
    x[300:] += np.array([0.5, -1.0, 0.0, 2.0])
    f = activity_features(x, DT)
    y = x[:, [2, 0, 3, 1]] * np.array([30.0, 0.01, 1.0, 7.0]) + np.array([5.0, -2.0, 0.0, 1e3])
    y = np.column_stack([y, np.full(len(y), 4.2)])
    np.testing.assert_allclose(activity_features(y, DT), f, rtol=1e-4, atol=1e-4)


def test_posture_contrast_peaks_at_a_change_of_posture():
    rng = np.random.default_rng(2)
    x = 0.01 * rng.standard_normal((1000, 3))
    x[600:] += np.array([1.0, 0.5, -0.5])
    f = activity_features(x, DT)
    assert abs(int(np.argmax(f[:, POSTURE_1S])) - 600) <= 2


def test_activity_contrast_peaks_where_only_the_movement_changes():
    t = np.arange(1200) * DT
    amp = np.where(t < 12.0, 1.0, 0.15)
    x = (amp * np.sin(2 * np.pi * 1.0 * t))[:, None] * np.array([1.0, 0.5])
    f = activity_features(x, DT)
    # the mean posture is the same on both sides; the level of movement is not
    assert abs(int(np.argmax(f[:, ACTIVITY_1S])) - 600) <= 10


@pytest.mark.parametrize("dt", [0.005, 1 / 120, 0.0106, 0.02, 1 / 30, 0.1])
@pytest.mark.parametrize("model_dt", [0.1, 0.02])
def test_channels_land_on_the_model_grid(dt, model_dt):
    x = np.cumsum(np.random.default_rng(3).standard_normal((777, 2)), axis=0)
    f = activity_at_rate(x, dt, model_dt)
    assert f.shape == (len(resample(x, dt, model_dt)), ACTIVITY_CHANNELS)
    assert np.all(np.isfinite(f))


def test_without_a_rate_the_channels_are_the_data_s_own():
    x = _moving(300, 2, 4)
    np.testing.assert_array_equal(activity_at_rate(x, None, None), activity_features(x, 1.0, 25))


def test_bad_shape_is_refused():
    with pytest.raises(ValueError, match="shape"):
        activity_features(np.zeros(10), DT)


def test_corpus_is_reproducible_and_well_formed():
    cfg = ActivityConfig(channels=(2, 5), segments=(2, 4))
    X, B, K = activity_corpus(6, seed=3, config=cfg)
    X2, B2, _ = activity_corpus(6, seed=3, config=cfg)
    X3, _, _ = activity_corpus(6, seed=4, config=cfg)
    for x, x2, b, b2, k in zip(X, X2, B, B2, K, strict=True):
        np.testing.assert_array_equal(x, x2)
        np.testing.assert_array_equal(b, b2)
        assert 2 <= x.shape[1] <= 5 and np.all(np.isfinite(x))
        assert len(b) == len(k) - 1 and np.all(np.diff(b) > 0)
        assert b[0] > 0 and b[-1] < len(x)
        # activities last at least 1.5 s
        edges = np.concatenate([[0], b, [len(x)]])
        assert np.diff(edges).min() >= int(1.5 / cfg.dt) - 1
    assert not np.array_equal(X[0][:10], X3[0][:10])


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"segments": (1, 3)}, "segments"),
        ({"duration_s": (0.0, 3.0)}, "duration_s"),
        ({"transition_s": (0.1, 2.0)}, "transition_s"),
        ({"kind_probs": (0.5, 0.5, 0.5)}, "kind_probs"),
        ({"noise_free": 1.5}, "noise_free"),
    ],
)
def test_bad_corpus_settings(kwargs, match):
    with pytest.raises(ValueError, match=match):
        activity_corpus(2, config=ActivityConfig(**kwargs))
    with pytest.raises(ValueError, match="n_tasks"):
        activity_corpus(0)


def test_activity_detector_trains_predicts_any_channel_count_and_saves(tmp_path):
    X, B, _ = activity_corpus(24, seed=5, config=ActivityConfig(channels=(2, 6)))
    seg = NeuralSegmenter(
        features="activity",
        position_columns=None,
        model_dt=0.1,
        width=8,
        depth=3,
        epochs=2,
        threads=1,
        seed=0,
        margin_s=0.25,
    ).fit(X[:20], B[:20], dt=DT)
    assert seg.any_dofs
    other = [x[:, :1] for x in X[20:]] + [np.column_stack([x, x]) for x in X[20:]]
    pred = seg.predict(other, dt=DT)
    assert len(pred) == len(other)
    for p, x in zip(pred, other, strict=True):
        assert np.all((p > 0) & (p < len(x))) and np.all(np.diff(p) > 0)
    seg.save(tmp_path / "act.npz")
    back = NeuralSegmenter.load(tmp_path / "act.npz")
    for u, v in zip(back.predict(other, dt=DT), pred, strict=True):
        np.testing.assert_array_equal(u, v)


# ------------------------------------------------------- the shipped activity detector
def test_shipped_activity_detector_segments_held_out_corpus_recordings():
    from probseg.metrics import f_score
    from probseg.segmenters import get_segmenter

    seg = NeuralSegmenter.pretrained("activity")
    assert seg.features == "activity" and seg.model_dt == 0.1 and seg.any_dofs
    # recordings of a seed the shipped model never saw (it was trained on seed 0)
    X, B, _ = activity_corpus(12, seed=123)
    pred = seg.predict(X, dt=DT)
    assert f_score(B, pred, margin=int(0.5 / DT)).f >= 0.8
    zs = get_segmenter("neural_pretrained", name="activity", threads=1).fit(X[:1], dt=DT)
    np.testing.assert_array_equal(zs.predict(X[:1], dt=DT)[0], pred[0])


def test_pretrain_script_activity_corpus(tmp_path, capsys):
    from benchmarks import pretrain

    out = tmp_path / "a.npz"
    args = ["--corpus", "activity", "--n-tasks", "6", "--epochs", "1", "--out", str(out)]
    assert pretrain.main([*args, "--width", "8", "--depth", "2", "--threads", "1"]) == 0
    assert "validation F" in capsys.readouterr().out
    seg = NeuralSegmenter.load(out)
    assert seg.features == "activity" and seg.model_dt == 0.1


# ------------------------------------------------------- fine-tuning a shipped detector
def _recording_set(n: int, seed: int):
    from probseg.recording_set import Recording, RecordingSet

    cfg = ActivityConfig(channels=(3, 3), segments=(3, 4), duration_s=(2.0, 6.0))
    X, B, K = activity_corpus(n, seed=seed, config=cfg)
    recs = [
        Recording.from_boundaries(f"r{i}", x, b, labels=k)
        for i, (x, b, k) in enumerate(zip(X, B, K, strict=True))
    ]
    return RecordingSet(recs, dt=DT, space="joint")


def test_fine_tuning_trains_the_shipped_network_on_the_mixture_then_calibrates():
    import torch

    from probseg.segmenters import get_segmenter

    rs = _recording_set(4, seed=40)
    seg = get_segmenter(
        "neural_finetuned", epochs=1, n_spliced=6, n_augmented=4, n_corpus=3, threads=1
    )
    shipped = NeuralSegmenter.pretrained("activity")
    seg.fit_recordings(rs, indices=[0, 1, 2])
    assert seg.n_finetune_["spliced"] == 6 and seg.n_finetune_["corpus"] == 3
    assert 1 <= seg.n_finetune_["augmented"] <= 4
    assert "calibrate" in seg.calibrated_on_ and seg.n_dofs_ == 3
    # trained further: the weights moved; the feature standardisation is the shipped one
    a, b = seg.net_.state_dict(), shipped.net_.state_dict()
    assert not all(torch.equal(a[k], b[k]) for k in a)
    np.testing.assert_array_equal(seg.feat_mean_, shipped.feat_mean_)
    pred = seg.predict([rs.recordings[3].data], dt=DT)[0]
    assert np.all((pred > 0) & (pred < rs.recordings[3].n_steps))
    with pytest.raises(ValueError, match="unlabelled"):
        seg.fit_recordings(rs, unlabelled=True)


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"epochs": 0}, "epochs must be"),
        ({"n_corpus": -1}, "n_corpus must be"),
        ({"lr": 0.0}, "lr"),
    ],
)
def test_fine_tuning_refuses_bad_settings(kwargs, match):
    from probseg.segmenters import get_segmenter

    rs = _recording_set(2, seed=41)
    with pytest.raises(ValueError, match=match):
        get_segmenter("neural_finetuned", threads=1, **kwargs).fit_recordings(rs)
    empty = get_segmenter("neural_finetuned", threads=1, n_spliced=0, n_augmented=0, n_corpus=0)
    with pytest.raises(ValueError, match="mixture is empty"):
        empty.fit_recordings(rs)


def test_fine_tuning_on_a_folder_of_one_recording():
    from probseg.segmenters import get_segmenter

    rs = _recording_set(1, seed=42)
    seg = get_segmenter("neural_finetuned", epochs=1, n_spliced=3, n_augmented=2, n_corpus=2)
    seg.set_params(threads=1).fit_recordings(rs)
    assert seg.n_finetune_["spliced"] == 3 and seg.is_fitted
    x = rs.recordings[0].data
    with pytest.raises(ValueError, match="at least"):
        seg.predict([x[:20]], dt=DT)  # under the network's 8 steps at 0.1 s


def test_self_training_never_reads_the_labels():
    from probseg.recording_set import Recording, RecordingSet
    from probseg.segmenters import get_segmenter

    rs = _recording_set(3, seed=43)
    # the same recordings with other boundaries and labels
    other = RecordingSet(
        [
            Recording.from_boundaries(r.name, r.data, [r.n_steps // 2], labels=["a", "b"])
            for r in rs.recordings
        ],
        dt=rs.dt,
        space=rs.space,
    )
    kw = {"epochs": 1, "n_spliced": 3, "n_augmented": 2, "n_corpus": 2, "threads": 1}
    a = get_segmenter("neural_selftrained", **kw).fit_recordings(rs)
    b = get_segmenter("neural_selftrained", **kw).fit_recordings(other, unlabelled=True)
    assert a.pseudo_boundaries_ == b.pseudo_boundaries_ > 0
    x = [r.data for r in rs.recordings]
    for u, v in zip(a.predict_proba(x, dt=DT), b.predict_proba(x, dt=DT), strict=True):
        np.testing.assert_array_equal(u, v)
    with pytest.raises(ValueError, match="needs labels"):
        get_segmenter("neural_selftrained", teacher="neural_calibrated", **kw).fit_recordings(rs)
