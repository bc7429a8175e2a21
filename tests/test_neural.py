"""NeuralSegmenter: learning, batching independence, persistence, resume and bad input."""

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import toy_demos

from probseg.library import PrimitiveLibrary
from probseg.metrics import f_score
from probseg.segmenters.base import NotFittedError, Segmenter
from probseg.segmenters.neural import NeuralSegmenter
from probseg.stitch import stitch

TINY = dict(width=16, depth=4, epochs=6, batch_size=8, threads=1, seed=0)


@pytest.fixture(scope="module")
def data():
    lib = PrimitiveLibrary(toy_demos(), "cartesian", ["x", "y", "z"], dt=0.01, n_basis=12)
    return stitch(lib, 80, seed=1), stitch(lib, 20, seed=2)


@pytest.fixture(scope="module")
def fitted(data):
    return NeuralSegmenter(**TINY).fit(data[0])


def test_learns_boundaries_and_labels(data, fitted):
    train, test = data
    pred = fitted.predict(test)
    assert f_score(test.boundaries, pred, margin_s=0.1, dt=0.01).f >= 0.9
    labels = fitted.predict_labels(test)
    assert [len(lab) for lab in labels] == [len(b) + 1 for b in pred]
    agree = np.mean(
        [
            a == b
            for la, lb, pa, pb in zip(labels, test.labels, pred, test.boundaries, strict=True)
            if len(pa) == len(pb)
            for a, b in zip(la, lb, strict=True)
        ]
    )
    assert agree >= 0.9
    assert len(fitted.history_) >= 1 and 0.0 <= fitted.val_f_ <= 1.0
    assert fitted.receptive_field() == 1 + 4 * 15


def test_output_does_not_depend_on_batch_padding(data, fitted):
    test = data[1].trajectories()
    short = min(test, key=len)
    alone = fitted.predict_proba([short], dt=0.01)[0]
    batched = fitted.predict_proba([short, max(test, key=len)], dt=0.01)[0]
    np.testing.assert_allclose(alone, batched, atol=1e-5)


def test_save_load_roundtrip(tmp_path, data, fitted):
    path = tmp_path / "nn.npz"
    fitted.save(path)
    again = Segmenter.load(path)
    test = data[1]
    for a, b in zip(fitted.predict(test), again.predict(test), strict=True):
        np.testing.assert_array_equal(a, b)
    np.load(path, allow_pickle=False)


def test_interrupted_training_resumes_to_the_same_model(tmp_path, data, monkeypatch):
    train, test = data
    full = NeuralSegmenter(**TINY).fit(train)
    ckpt = tmp_path / "run.ckpt"
    real = NeuralSegmenter._save_checkpoint
    calls = {"n": 0}

    def interrupt(self, *args, **kwargs):
        real(self, *args, **kwargs)
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt

    monkeypatch.setattr(NeuralSegmenter, "_save_checkpoint", interrupt)
    with pytest.raises(KeyboardInterrupt):
        NeuralSegmenter(**TINY, checkpoint=str(ckpt)).fit(train)
    monkeypatch.setattr(NeuralSegmenter, "_save_checkpoint", real)
    resumed = NeuralSegmenter(**TINY, checkpoint=str(ckpt)).fit(train)
    assert len(resumed.history_) == len(full.history_)
    np.testing.assert_allclose(
        np.concatenate(resumed.predict_proba(test)),
        np.concatenate(full.predict_proba(test)),
        atol=1e-5,
    )
    # a checkpoint of other settings is refused, not silently reused
    with pytest.raises(ValueError, match="other settings or data"):
        NeuralSegmenter(**{**TINY, "width": 8}, checkpoint=str(ckpt)).fit(train)
    import torch

    payload = torch.load(ckpt, weights_only=True)
    assert "net" in payload


def test_bad_input(tmp_path, data, fitted):
    train, test = data
    x = test.trajectories()[0]
    with pytest.raises(ValueError, match="3 DoFs"):
        fitted.predict([x[:, :2]], dt=0.01)
    with pytest.raises(ValueError, match="finite"):
        fitted.predict([np.where(np.arange(len(x))[:, None] == 5, np.nan, x)], dt=0.01)
    with pytest.raises(ValueError, match="at least"):
        fitted.predict([x[:4]], dt=0.01)
    with pytest.raises(NotFittedError):
        NeuralSegmenter().predict([x], dt=0.01)
    with pytest.raises(ValueError, match="Cartesian positions"):
        NeuralSegmenter(**TINY).fit(
            [np.zeros((50, 2)) + np.arange(50)[:, None]] * 3, [np.array([25])] * 3, dt=0.01
        )
    with pytest.raises(ValueError, match="arch"):
        NeuralSegmenter(arch="transformer").fit(train)
    # weights of another architecture
    path = tmp_path / "nn.npz"
    fitted.save(path)
    arrays = dict(np.load(path, allow_pickle=False))
    key = next(k for k in arrays if k.startswith("weights/") and k.endswith("inp.weight"))
    arrays[key] = np.zeros((3, 3, 3), dtype=np.float32)
    np.savez(tmp_path / "bad.npz", **arrays)
    with pytest.raises(ValueError, match="do not fit the architecture"):
        Segmenter.load(tmp_path / "bad.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="corrupt"):
        Segmenter.load(tmp_path / "junk.npz")


def test_bigru_runs(data):
    seg = NeuralSegmenter(**{**TINY, "arch": "bigru", "epochs": 2}).fit(data[0])
    assert len(seg.predict(data[1])) == len(data[1])


def test_periodicity_against_a_direct_sum_and_on_known_movements():
    from probseg.segmenters.neural import periodicity

    rng = np.random.default_rng(0)
    dt, period = 0.02, 50
    t = np.arange(400)
    circle = np.stack([np.cos(2 * np.pi * t / period), np.sin(2 * np.pi * t / period), 0 * t], 1)
    s = np.linspace(0, 1, 400)[:, None]
    reach = np.array([0.3, -0.2, 0.1]) * (10 * s**3 - 15 * s**4 + 6 * s**5)
    window, lags = 150, (15, 120)
    for x in (circle, reach):
        v = np.gradient(x, dt, axis=0)
        out = periodicity(v, window, lags)
        assert out.shape == (400, 2) and np.isfinite(out).all()
        # the score at one step, summed out directly
        i = 200

        def r(lag, v=v, i=i):
            taus = [u for u in range(400 - lag) if abs(u + lag // 2 - i) <= window // 2]
            taus = [u for u in taus if i - window // 2 <= u + lag // 2 <= i + window // 2]
            a, b = v[taus], v[[u + lag for u in taus]]
            return (a * b).sum() / np.sqrt((a * a).sum() * (b * b).sum())

        want = max(min(r(lag), -r(max(1, lag // 2))) for lag in range(lags[0], lags[1] + 1))
        np.testing.assert_allclose(out[i, 0], want, atol=1e-9)
        if x is circle:
            assert out[i, 0] > 0.99
            assert abs(out[i, 1] * lags[1] - period) <= 1
        else:
            assert out[100:300, 0].max() < 0.05  # a reach never reverses
    # rest (pure noise) scores low, and too short an input gives zeros
    noise = periodicity(1e-4 * rng.standard_normal((400, 3)), window, lags)
    assert np.median(noise[:, 0]) < 0.3
    np.testing.assert_array_equal(periodicity(np.ones((10, 3)), window, lags), 0.0)


def test_feature_sets_have_their_documented_channels():
    from probseg.segmenters.neural import FEATURE_SETS, features

    rng = np.random.default_rng(1)
    x = np.cumsum(rng.standard_normal((300, 3)), axis=0) * 1e-3
    for kind, n in FEATURE_SETS.items():
        f = features(x, 0.02, kind)
        assert f.shape == (300, n) and f.dtype == np.float32 and np.isfinite(f).all()
    # the motion channels do not see where the workspace is; the others do
    moved = x + np.array([0.3, -0.2, 0.5])
    np.testing.assert_allclose(features(moved, 0.02, "motion"), features(x, 0.02, "motion"),
                               atol=1e-6)  # fmt: skip
    np.testing.assert_array_equal(features(x, 0.02, "speed")[:, 3:], features(x, 0.02, "motion"))
    with pytest.raises(ValueError, match="features must be one of"):
        features(x, 0.02, "fourier")


def test_decode_scale_none_counts_one_observation_per_half_receptive_field():
    from probseg.segmenters.neural import NeuralSegmenter

    tcn = NeuralSegmenter(depth=4, kernel=3, decode_scale=None)
    assert tcn.receptive_field() == 1 + 2 * 15
    assert tcn._decode_scale() == pytest.approx(2 / 31)
    assert NeuralSegmenter(arch="bigru", decode_scale=None)._decode_scale() == 0.02
    assert NeuralSegmenter()._decode_scale() == 1.0


def test_ensemble_fit_shares_the_split_and_averages(data, fitted):
    train, test = data
    ens = NeuralSegmenter(**TINY, ensemble=2).fit(train)
    # member 0 is the model ensemble=1 trains; member 1 has seed 1 and the same split
    np.testing.assert_array_equal(
        np.concatenate(ens._member_logits(test.trajectories(), 0.01)[0]),
        np.concatenate(fitted._member_logits(test.trajectories(), 0.01)[0]),
    )
    assert len(ens.members_) == 2 and ens.members_[0].net_ is ens.net_
    assert ens.members_[1].seed == 1 and ens.members_[1].n_dofs_ == 3
    X = test.trajectories()
    p0 = [1 / (1 + np.exp(-o[0])) for o in fitted._member_logits(X, 0.01)]
    p1 = [1 / (1 + np.exp(-o[0])) for o in ens.members_[1]._member_logits(X, 0.01)]
    for a, b, c in zip(ens._model_logits(X, 0.01), p0, p1, strict=True):
        np.testing.assert_allclose(1 / (1 + np.exp(-a[0])), (b + c) / 2, rtol=1e-6, atol=1e-7)
    assert not np.allclose(p0[0], p1[0], atol=1e-3)  # two different networks
    assert f_score(test.boundaries, ens.predict(test), margin_s=0.1, dt=0.01).f >= 0.9


def test_a_file_of_format_1_still_loads(tmp_path, data, fitted):
    """Files written before ensembles (format 1, no member list) load as single models."""
    from probseg._io import load_npz, save_npz
    from probseg.segmenters.base import FORMAT, SCHEMA_VERSION

    fitted.save(tmp_path / "now.npz")
    arrays, meta = load_npz(tmp_path / "now.npz", FORMAT, SCHEMA_VERSION)
    assert meta["state"]["format_version"] == 2 and meta["state"]["members"] == []
    meta["state"]["format_version"] = 1
    del meta["state"]["members"]
    save_npz(tmp_path / "old.npz", arrays, meta)
    old = Segmenter.load(tmp_path / "old.npz")
    assert old.members_ == []
    for a, b in zip(old.predict(data[1]), fitted.predict(data[1]), strict=True):
        np.testing.assert_array_equal(a, b)
    meta["state"]["format_version"] = 7
    save_npz(tmp_path / "future.npz", arrays, meta)
    with pytest.raises(ValueError, match="format 7; expected 1 or 2"):
        Segmenter.load(tmp_path / "future.npz")


def test_a_model_file_of_the_single_module_layout_predicts_as_before():
    """A model saved when the detector was one module (commit c7c59fa) still loads and
    predicts the boundaries it predicted then, and names the class by its public path."""
    from probseg._io import load_npz
    from probseg.segmenters.base import FORMAT, SCHEMA_VERSION

    legacy = Path(__file__).parent / "data" / "legacy"
    _arrays, meta = load_npz(legacy / "neural.npz", FORMAT, SCHEMA_VERSION)
    assert meta["class"] == "probseg.segmenters.neural:NeuralSegmenter"
    with np.load(legacy / "inputs.npz") as f:
        X = [f[f"arr_{i}"] for i in range(len([k for k in f.files if k.startswith("arr_")]))]
        dt = float(f["dt"])
    expected = json.loads((legacy / "predictions.json").read_text())["neural"]
    seg = Segmenter.load(legacy / "neural.npz")
    assert type(seg) is NeuralSegmenter
    assert [b.tolist() for b in seg.predict(X, dt=dt)] == expected
    # saved again, the file names the same class path
    assert f"{type(seg).__module__}:{type(seg).__qualname__}" == meta["class"]


def test_features_of_any_number_of_position_columns():
    from probseg.segmenters.neural import FEATURE_SETS, features, n_features

    rng = np.random.default_rng(1)
    q = np.cumsum(rng.standard_normal((300, 5)), axis=0)  # five joint angles
    per = {"kinematic": (3, 1), "speed": (3, 4), "motion": (2, 4), "periodic": (3, 6)}
    # "general" and "activity" read every column alike, whatever their number:
    # tests/test_pretrained.py, tests/test_activity.py
    assert set(FEATURE_SETS) - set(per) == {"general", "activity"}
    for kind in per:
        a, b = per[kind]
        f = features(q, 0.02, kind, positions=5)
        assert f.shape == (300, a * 5 + b) == (300, n_features(kind, 0, positions=5))
        assert f.dtype == np.float32 and np.isfinite(f).all()
        assert n_features(kind) == a * 3 + b == FEATURE_SETS[kind]
        # three of the five as positions, two as signals: value and rate each
        assert features(q, 0.02, kind, positions=3).shape[1] == n_features(kind, 2) == a * 3 + b + 4
    f = features(q, 0.02, "kinematic", positions=5)
    v = np.gradient(q, 0.02, axis=0)
    np.testing.assert_allclose(f[:, :5], q - q.mean(axis=0), rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(f[:, 5:10], v, rtol=1e-5, atol=1e-3)
    # one speed: the norm over every velocity column
    np.testing.assert_allclose(f[:, 15], np.linalg.norm(v, axis=1), rtol=1e-5)
    # the default is three positions: as before for x y z
    np.testing.assert_array_equal(
        features(q[:, :3], 0.02, "speed"), features(q, 0.02, "speed", positions=3)[:, :13]
    )
    with pytest.raises(ValueError, match=r"\(T, 6 \+ n_extra\): positions first"):
        features(q, 0.02, positions=6)
    with pytest.raises(ValueError, match=r"\(T, 3 \+ n_extra\): Cartesian positions first"):
        features(q[:, :2], 0.02)
    with pytest.raises(ValueError, match="positions must be a positive integer"):
        n_features("speed", positions=0)


def test_position_columns_setting_resolves_per_space():
    from probseg.segmenters.neural import position_columns_of

    assert position_columns_of("auto", 4, "cartesian") == 3  # x y z, then a force
    assert position_columns_of("auto", 12, "joint") == 12
    assert position_columns_of("auto", 1, "joint") == 1  # one joint angle is a movement too
    assert position_columns_of(None, 7) == 7
    assert position_columns_of(2, 5, "joint") == 2
    with pytest.raises(ValueError, match=r"reads Cartesian positions \(3 columns.*have 1 col"):
        position_columns_of("auto", 1, "cartesian")
    with pytest.raises(
        ValueError,
        match="position_columns=6 reads the first 6 columns as positions; the data have 5",
    ):
        position_columns_of(6, 5, "joint")
    for bad in ("all", 0, 2.5, True):
        with pytest.raises(ValueError, match="position_columns must be 'auto', None or a positive"):
            position_columns_of(bad, 5)
    with pytest.raises(ValueError, match="position_columns must be 'auto', None or a positive"):
        NeuralSegmenter(position_columns="joints").fit([np.zeros((20, 3))], [np.array([10])])


def test_fit_on_joint_data_reads_every_column_when_told(tmp_path):
    from probseg.library import PrimitiveLibrary

    mix = 50.0 * np.random.default_rng(1).standard_normal((3, 4))
    demos = {k: [10.0 + y @ mix for y in v] for k, v in toy_demos(n_demos=6).items()}
    lib = PrimitiveLibrary(demos, "joint", ["q0", "q1", "q2", "q3"], dt=0.01, n_basis=12)
    train = stitch(lib, 16, seed=1)
    small = dict(width=8, depth=2, epochs=2, batch_size=8, threads=1)
    # fit reads x y z and extra signals by default; every column when told
    m = NeuralSegmenter(position_columns=None, **small).fit(train)
    assert m.position_columns_ == 4 and m.net_.inp.in_channels == 3 * 4 + 1
    assert NeuralSegmenter(**small).fit(train).position_columns_ == 3
    X = train.trajectories("joint")[:2]
    p = m.predict_proba(X, dt=0.01)
    m.save(tmp_path / "joint.npz")
    again = Segmenter.load(tmp_path / "joint.npz")
    assert again.position_columns_ == 4 and again.position_columns is None
    for a, b in zip(again.predict_proba(X, dt=0.01), p, strict=True):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match="position_columns=5 reads the first 5 columns"):
        NeuralSegmenter(position_columns=5, **small).fit(train)
    with pytest.raises(ValueError, match="reads Cartesian positions"):
        NeuralSegmenter(**small).fit(
            [x[:, :2] for x in X], [b for b in train.boundaries[:2]], dt=0.01
        )


def test_a_model_saved_before_position_columns_reads_three():
    legacy = Path(__file__).parent / "data" / "legacy"
    seg = Segmenter.load(legacy / "neural.npz")
    assert "position_columns_" not in vars(seg) and seg._positions() == 3
    assert seg.position_columns == "auto"
