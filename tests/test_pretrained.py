"""The pretrained general detector: channel-count-invariant features, any channel
counts at fit and predict, the shipped model, fine-tuning, the training script."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks import pretrain
from probseg.metrics import f_score
from probseg.segmenters.base import get_segmenter
from probseg.segmenters.neural import (
    FEATURE_SETS,
    GENERAL_CHANNELS,
    NeuralSegmenter,
    features,
    general_features,
    n_features,
)
from probseg.segmenters.neural.general import pretrained_path
from probseg.segmenters.neural.training import tune_decision
from probseg.signal import peaks_to_boundaries

DT = 0.02


def _trajectory(t=400, d=3, seed=0, noise=1e-3):
    """Smooth reaches with a stop in the middle, ``d`` mixed channels, light noise."""
    rng = np.random.default_rng(seed)
    s = np.linspace(0, 1, t)
    base = np.stack(
        [np.clip(3 * s, 0, 1) ** 2, np.sin(6 * np.pi * s) * (s > 0.5), np.cos(2 * s)], 1
    )
    x = base @ rng.standard_normal((3, d))
    return x + noise * rng.standard_normal(x.shape)


def _tiny(**kw):
    return NeuralSegmenter(
        features="general",
        width=8,
        depth=2,
        epochs=2,
        batch_size=4,
        patience=5,
        val_fraction=0.25,
        threads=1,
        **kw,
    )


def _tasks(n, seed=0):
    """Trajectories of 1 to 6 channels with two boundaries at rest each."""
    rng = np.random.default_rng(seed)
    X, B = [], []
    for i in range(n):
        d = 1 + i % 6
        lens = rng.integers(40, 70, 3)
        parts, pos = [], np.zeros(d)
        for n_ in lens:
            goal = pos + rng.standard_normal(d)
            z = np.linspace(0, 1, n_)[:, None]
            parts.append(pos + (goal - pos) * (3 * z**2 - 2 * z**3))
            pos = goal
        X.append(np.concatenate(parts) + 1e-3 * rng.standard_normal((sum(lens), d)))
        B.append(np.cumsum(lens)[:-1])
    return X, B


# ------------------------------------------------------------- the features
def test_general_features_shape_and_count():
    x = _trajectory()
    f = general_features(x, DT)
    assert f.shape == (len(x), GENERAL_CHANNELS) and f.dtype == np.float32
    assert np.isfinite(f).all()
    assert FEATURE_SETS["general"] == GENERAL_CHANNELS
    for d in (1, 4, 20):
        assert n_features("general", d - 3 if d > 3 else 0, positions=min(d, 3)) == 13
        assert features(_trajectory(d=d), DT, "general").shape[1] == GENERAL_CHANNELS
    # the other sets are those of inputs.features
    assert features(x, DT, "periodic").shape[1] == FEATURE_SETS["periodic"]
    # without a rate (window in samples) and on a very short trajectory
    assert general_features(x, 1.0, window=25).shape == f.shape
    assert general_features(x[:3], DT).shape == (3, GENERAL_CHANNELS)


@pytest.mark.parametrize("d", [1, 3, 7])
def test_general_features_invariances(d):
    x = _trajectory(d=d, seed=d)
    f = general_features(x, DT)
    rng = np.random.default_rng(1)
    perm = rng.permutation(d)
    scaled = x.copy()
    scaled[:, 0] *= 1e3
    variants = {
        "permuted": x[:, perm],
        "scaled": scaled,
        "offset": x + 50.0,
        "constant column": np.hstack([x, np.full((len(x), 1), 7.3)]),
        "duplicated": np.hstack([x, x]),
        "all at once": np.hstack([x[:, perm] * 0.01, np.zeros((len(x), 2)), x]),
    }
    for name, y in variants.items():
        np.testing.assert_allclose(general_features(y, DT), f, atol=2e-4, rtol=2e-4, err_msg=name)


def test_a_still_noisy_column_is_not_blown_up():
    x = _trajectory(d=2)
    rng = np.random.default_rng(2)
    noisy = np.hstack([x, 1e-4 * rng.standard_normal((len(x), 1))])
    f, g = general_features(x, DT), general_features(noisy, DT)
    # the noise column, scaled by its noise floor, barely changes the relative speed
    assert np.abs(f[:, 2] - g[:, 2]).mean() < 0.1


# -------------------------------------------------- any channel count at fit
def test_fit_and_predict_on_varying_channel_counts():
    X, B = _tasks(12)
    seg = _tiny().fit(X, B, dt=DT)
    assert seg.any_dofs and seg.is_fitted
    pred = seg.predict([_trajectory(d=1), _trajectory(d=12)], dt=DT)
    for b, t in zip(pred, (400, 400), strict=True):
        assert b.dtype == np.int64 and np.all((b > 0) & (b < t))
    with pytest.raises(ValueError, match="fitted without labels"):
        seg.predict_labels([X[0]], dt=DT)
    with pytest.raises(ValueError, match="empty"):
        seg.predict([])
    with pytest.raises(ValueError, match="wrap it in a list"):
        seg.predict(X[0])
    with pytest.raises(ValueError, match="finite"):
        bad = X[1].copy()
        bad[5, 0] = np.nan
        seg.predict([X[0], bad])


def test_other_features_stay_strict_about_the_dof_count():
    X, B = _tasks(6)
    seg = NeuralSegmenter(features="periodic", width=8, depth=2, epochs=1, position_columns=None)
    assert not seg.any_dofs
    with pytest.raises(ValueError, match="same number of DoFs"):
        seg.fit(X, B, dt=DT)


# ------------------------------------------------------- the shipped model
def test_pretrained_loads_the_shipped_file_and_predicts_on_1_and_12_channels():
    seg = NeuralSegmenter.pretrained()
    assert seg.is_fitted and seg.features == "general" and seg.warm_start
    assert pretrained_path("general").is_file()
    X = [_trajectory(d=1, seed=3), _trajectory(d=12, seed=4)]
    for b, p, x in zip(seg.predict(X, dt=DT), seg.predict_proba(X, dt=DT), X, strict=True):
        assert b.dtype == np.int64 and np.all(np.diff(b) > 0)
        assert np.all((b > 0) & (b < len(x)))
        assert p.shape == (len(x),) and np.all((p >= 0) & (p <= 1))
    with pytest.raises(ValueError, match="fitted without labels"):
        seg.predict_labels(X, dt=DT)


def test_unknown_pretrained_name():
    with pytest.raises(ValueError, match="no pretrained detector 'nope'"):
        NeuralSegmenter.pretrained("nope")
    with pytest.raises(ValueError, match="no pretrained detector"):
        get_segmenter("neural_pretrained", name="nope")


def test_fine_tuning_starts_from_the_pretrained_weights():
    import torch

    seg = NeuralSegmenter.pretrained(epochs=1, threads=1, batch_size=4)
    before = {k: v.clone() for k, v in seg.net_.state_dict().items()}
    mean = seg.feat_mean_.copy()
    X, B = _tasks(8, seed=5)
    seen = {}
    loop = seg._train_loop

    def spy(net, *args, **kw):  # the network training starts from
        seen.update({k: v.clone() for k, v in net.state_dict().items()})
        return loop(net, *args, **kw)

    seg._train_loop = spy
    seg.fit(X, B, dt=DT)
    assert all(torch.equal(seen[k], before[k]) for k in before)
    np.testing.assert_array_equal(seg.feat_mean_, mean)  # the pretrained standardisation
    assert seg.classes_ == []
    # a fresh detector of the same settings starts elsewhere
    fresh = NeuralSegmenter(**(seg.get_params() | {"warm_start": False}))
    fresh._train_loop = spy
    fresh.fit(X, B, dt=DT)
    assert not all(torch.equal(seen[k], before[k]) for k in before)


def test_zero_shot_segmenter_is_the_pretrained_detector():
    X = [_trajectory(d=4, seed=6), _trajectory(d=4, seed=7)]
    zs = get_segmenter("neural_pretrained", threads=1).fit(X, dt=DT)
    ref = NeuralSegmenter.pretrained()
    np.testing.assert_array_equal(zs.predict_proba(X, dt=DT)[0], ref.predict_proba(X, dt=DT)[0])
    assert zs.n_dofs_ == 4 and not zs.has_labels
    with pytest.raises(ValueError, match="4 DoFs"):
        zs.predict([_trajectory(d=2)], dt=DT)


def test_segment_scale_decision_reaches_the_labels_granularity():
    # each labelled boundary (every 100 steps) has a peak of 0.9 with two of 0.8 at 20
    # steps either side, as a detector fires on the movements around an activity change
    t, margin = 400, 5
    truth = np.array([100, 200, 300])
    p = np.zeros(t)
    p[np.concatenate([truth - 20, truth + 20])] = 0.8
    p[truth] = 0.9
    # the margin-scale grid (distances up to 3 margins = 15, thresholds up to 0.7) keeps
    # the side peaks: P 1/3, R 1
    th, md, f = tune_decision([p], [truth], margin)
    assert f == pytest.approx(0.5)
    # at the scale of the labelled segments (median 100: distances 25, 50, 75) they go
    th_s, md_s, f_s = tune_decision([p], [truth], margin, segment_scale=True)
    assert f_s == pytest.approx(1.0) and md_s in (25, 50, 75)
    np.testing.assert_array_equal(peaks_to_boundaries(p, th_s, md_s), truth)


def test_calibrated_segmenter_keeps_the_weights_and_chooses_its_decision():
    X, B = _tasks(6, seed=3)
    X = [x[:, :1].repeat(2, axis=1) + 0.0 for x in X]  # two channels each
    cal = get_segmenter("neural_calibrated", threads=1).fit(X, B, dt=DT)
    ref = NeuralSegmenter.pretrained(threads=1)
    # the shipped weights, untouched
    np.testing.assert_array_equal(cal.predict_proba(X, dt=DT)[0], ref.predict_proba(X, dt=DT)[0])
    # the decision is the one calibrate chooses at the scale of the segments
    ref._fitted_on(X, DT)
    ref.calibrate(X, B, dt=DT, segment_scale=True)
    assert (cal.threshold_, cal.min_distance_) == (ref.threshold_, ref.min_distance_)
    # the shipped decision is on its grid: calibrated F on the data is at least zero-shot's
    zs = get_segmenter("neural_pretrained", threads=1).fit(X, dt=DT)
    assert cal.calibration_f_ >= f_score(B, zs.predict(X, dt=DT), margin=cal.margin_samples_).f
    assert cal.margin_samples_ == 12  # 0.25 s at the model's 0.02 s
    with pytest.raises(ValueError, match="needs boundaries"):
        get_segmenter("neural_calibrated", threads=1).fit(X, dt=DT)


# ---------------------------------------------------------- the training script
def test_pretrain_script_end_to_end(tmp_path, capsys):
    out = tmp_path / "m.npz"
    args = ["--n-tasks", "6", "--epochs", "1", "--seed", "1", "--out", str(out)]
    assert pretrain.main([*args, "--width", "8", "--depth", "2", "--threads", "1"]) == 0
    text = capsys.readouterr().out
    assert "validation F" in text and "training:" in text and out.is_file()
    assert (tmp_path / "m.npz.ckpt").is_file()
    seg = NeuralSegmenter.load(out)
    assert seg.features == "general" and seg.checkpoint is None
    assert seg.predict([_trajectory(d=2)], dt=DT)[0].dtype == np.int64
    # a rerun resumes from the checkpoint (nothing left to train) to the same model
    assert pretrain.main([*args, "--width", "8", "--depth", "2", "--threads", "1"]) == 0
    again = NeuralSegmenter.load(out)
    x = [_trajectory(d=3)]
    np.testing.assert_array_equal(seg.predict_proba(x, dt=DT)[0], again.predict_proba(x, dt=DT)[0])


def test_pretrain_script_random_libraries_only(tmp_path, capsys, monkeypatch):
    import probseg.corpus as corpus

    seen = {}
    real = corpus.general_corpus

    def spy(n, seed=0, config=None):
        seen["config"] = config
        return real(n, seed=seed, config=config)

    monkeypatch.setattr(pretrain, "general_corpus", spy)
    out = tmp_path / "r.npz"
    args = ["--n-tasks", "6", "--epochs", "1", "--out", str(out), "--builtin-fraction", "0"]
    assert pretrain.main([*args, "--width", "8", "--depth", "2", "--threads", "1"]) == 0
    assert seen["config"].builtin_fraction == 0.0 and out.is_file()
    X, B, sources = real(6, seed=0, config=seen["config"])
    assert all(s.startswith("random") for s in sources)
    with pytest.raises(SystemExit):
        pretrain.main(["--out", str(out), "--builtin-fraction", "1.5"])
