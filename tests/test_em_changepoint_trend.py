"""A drift per segment in the change-point HSMM (``em_changepoint``, ``trend=True``).

Checks: a segment's score (mean and drift summed out, tempered) against the
stacked Gaussian of scipy, for segments placed anywhere in a recording; the
EM objective never decreasing; planted reaches kept as one segment each
where the model without drift adds steps; save/load and the
errors.
"""

from __future__ import annotations

import numpy as np
import pytest
from test_em_changepoint import DT, _random_params, _stacked_log_marginal

from probseg.metrics import f_score
from probseg.segmenters.em_hsmm.changepoint import ChangepointHSMMSegmenter
from probseg.segmenters.em_hsmm.stationary import grid_lattice


@pytest.mark.parametrize("weight", [1.0, 0.3])
def test_segment_score_with_drift_matches_the_stacked_gaussian(weight):
    rng = np.random.default_rng(2)
    params = _random_params(rng, 3, k=2)
    a = rng.standard_normal((2, 3, 3))
    params.slope = 0.2 * a @ a.transpose(0, 2, 1) + 0.05 * np.eye(3)
    seg = ChangepointHSMMSegmenter()
    z = rng.standard_normal((9, 3))
    lat = grid_lattice(len(z), 1, 9)
    sc = seg._scores(params, z, lat, weight)
    for i in range(lat.n_segments):
        s, e = int(lat.seg_start[i]), int(lat.seg_end[i])
        got = sc[i] - params.duration(np.array([float(e - s)]))[0]
        want = [_stacked_log_marginal(z[s:e], params, k, weight) for k in range(2)]
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)


def _ramps(n_traj: int, seed: int):
    """Recordings of a hold, a slow reach, a hold and a reach back (dt 0.01 s)."""
    rng = np.random.default_rng(seed)
    X, B = [], []
    for _ in range(n_traj):
        lens = rng.integers(150, 250, size=4)
        a, b = rng.normal(0, 1, 2), rng.normal(0, 1, 2)
        parts = [
            np.repeat(a[None], lens[0], 0),
            a + np.linspace(0, 1, lens[1])[:, None] * (b - a),
            np.repeat(b[None], lens[2], 0),
            b + np.linspace(0, 1, lens[3])[:, None] * (a - b),
        ]
        x = np.concatenate(parts) + 0.01 * rng.standard_normal((int(lens.sum()), 2))
        X.append(x)
        B.append(np.cumsum(lens)[:-1])
    return X, B


def test_a_reach_is_one_segment_with_drift():
    X, B = _ramps(3, 0)
    kw = {"init": "none", "emission_weight": 0.3}
    plain = ChangepointHSMMSegmenter(**kw).fit(X, dt=DT)
    drift = ChangepointHSMMSegmenter(trend=True, **kw).fit(X, dt=DT)
    assert np.all(np.diff(drift.history_) >= -1e-6 * abs(drift.history_[-1]))
    n_true = sum(len(b) for b in B)
    # without drift a reach gets extra steps (11 cuts for 9, F 0.9 on these data)
    n_plain = sum(len(p) for p in plain.predict(X, dt=DT))
    pred = drift.predict(X, dt=DT)
    assert sum(len(p) for p in pred) == n_true < n_plain
    assert f_score(B, pred, 25).f == 1.0 > f_score(B, plain.predict(X, dt=DT), 25).f


def test_trend_with_labels_saves_and_loads(tmp_path):
    X, B = _ramps(3, 1)
    L = [["hold", "reach", "hold", "reach"] for _ in X]
    seg = ChangepointHSMMSegmenter(trend=True).fit(X, B, L, dt=DT)
    assert seg.cp_slope_.shape == (2, 4, 4) and np.all(np.linalg.eigvalsh(seg.cp_slope_) > 0)
    # the reaches' drift is far larger than the holds'
    i_hold, i_reach = seg.state_names_.index("hold"), seg.state_names_.index("reach")
    assert np.trace(seg.cp_slope_[i_reach]) > 10 * np.trace(seg.cp_slope_[i_hold])
    path = tmp_path / "cp.npz"
    seg.save(path)
    back = ChangepointHSMMSegmenter.load(path)
    for a, b in zip(seg.predict(X, dt=DT), back.predict(X, dt=DT), strict=True):
        np.testing.assert_array_equal(a, b)
    assert f_score(B, seg.predict(X, dt=DT), 25).f >= 0.9


def test_trend_errors():
    X, B = _ramps(2, 2)
    with pytest.raises(ValueError, match="trend must be"):
        ChangepointHSMMSegmenter(init="none", trend="yes").fit(X, dt=DT)
    with pytest.raises(ValueError, match="engine='closed_form'"):
        ChangepointHSMMSegmenter(init="none", trend=True, engine="pyro").fit(X, dt=DT)


def test_auto_trend_is_on_with_labels_and_off_without():
    X, B = _ramps(2, 3)
    L = [["hold", "reach", "hold", "reach"] for _ in X]
    assert ChangepointHSMMSegmenter().fit(X, B, L, dt=DT).trend_ is True
    assert ChangepointHSMMSegmenter(init="none", n_iter=2).fit(X, dt=DT).trend_ is False
    assert ChangepointHSMMSegmenter(trend=False).fit(X, B, L, dt=DT).trend_ is False
    labelled_pyro = ChangepointHSMMSegmenter(engine="pyro", refine=True, n_iter=1)
    assert labelled_pyro.fit(X, B, L, dt=DT).trend_ is False  # the program has no drift
