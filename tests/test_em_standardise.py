"""``standardise="recording"`` of the bin-feature HSMMs (``em_stationary``, ``em_changepoint``).

Every recording is centred and scaled by its own statistics: a per-column
offset and gain of a held-out recording (a sensor's bias) then changes
nothing, exactly; without it the same shift breaks the segmentation.
"""

from __future__ import annotations

import numpy as np
import pytest
from test_em_stationary import DT, planted

from probseg.metrics import f_score
from probseg.segmenters import get_segmenter
from probseg.segmenters.em_hsmm.stationary import per_recording


def test_per_recording_is_the_columns_z_score():
    rng = np.random.default_rng(0)
    x = rng.normal([3.0, -1.0, 5.0], [2.0, 0.1, 1e-3], size=(200, 3))
    x[:, 2] = 7.0  # a column that does not vary is only centred
    z = per_recording(x)
    np.testing.assert_allclose(z[:, :2].mean(axis=0), 0.0, atol=1e-12)
    np.testing.assert_allclose(z[:, :2].std(axis=0), 1.0, atol=1e-12)
    np.testing.assert_array_equal(z[:, 2], 0.0)
    np.testing.assert_allclose(z[:, 0], (x[:, 0] - x[:, 0].mean()) / x[:, 0].std())


def _biased(X, seed):
    """Each recording with an offset and a positive gain per column."""
    rng = np.random.default_rng(seed)
    return [x * rng.uniform(0.5, 2.0, x.shape[1]) + rng.uniform(-3, 3, x.shape[1]) for x in X]


@pytest.mark.parametrize("name", ["em_stationary", "em_changepoint"])
def test_a_sensor_bias_changes_nothing_per_recording(name):
    X, B, L = planted(6, seed=1)
    Xt, Bt, _ = planted(3, seed=2)
    Xb = _biased(Xt, seed=3)
    seg = get_segmenter(name, standardise="recording").fit(_biased(X, 4), B, L, dt=DT)
    pred = seg.predict(Xt, dt=DT)
    pred_b = seg.predict(Xb, dt=DT)
    for a, b in zip(pred, pred_b, strict=True):
        np.testing.assert_array_equal(a, b)
    assert seg.predict_labels(Xt, dt=DT) == seg.predict_labels(Xb, dt=DT)
    assert f_score(Bt, pred_b, margin=10).f >= 0.9
    # the training set's statistics read the same bias as another activity
    plain = get_segmenter(name).fit(X, B, L, dt=DT)
    assert f_score(Bt, plain.predict(Xt, dt=DT), margin=10).f >= 0.9
    assert f_score(Bt, plain.predict(Xb, dt=DT), margin=10).f < 0.6


@pytest.mark.parametrize("name", ["em_stationary", "em_changepoint"])
def test_standardise_survives_save_and_load(name, tmp_path):
    X, B, L = planted(4, seed=5)
    seg = get_segmenter(name, standardise="recording", emission_weight=0.3).fit(X, B, L, dt=DT)
    seg.save(tmp_path / "m.npz")
    back = type(seg).load(tmp_path / "m.npz")
    assert back.standardise == "recording"
    Xb = _biased(X[:2], seed=6)
    for a, b in zip(seg.predict(Xb, dt=DT), back.predict(Xb, dt=DT), strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("name", ["em_stationary", "em_changepoint"])
def test_standardise_must_be_named(name):
    X, B, L = planted(2, seed=7)
    with pytest.raises(ValueError, match="standardise must be one of"):
        get_segmenter(name, standardise="per_column").fit(X, B, L, dt=DT)
