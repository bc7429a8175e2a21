"""The classic baselines: uniform, zero-velocity (Fod et al.), ruptures, ClaSP.

Synthetic data with obvious boundaries: piecewise minimum-jerk movements
between random points in 3-D that come to rest at every boundary, dt = 0.01 s.
Every fit uses one set (A) and every score another (B), so tuning can only see
training data. ClaSP tests are marked ``slow`` and, like the contract tests,
run only with ``PROBSEG_SLOW=1`` (claspy compiles for 25-40 s in every new
process); nothing else here imports claspy.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from baselines import _tuning
from baselines.changepoint import KernelCPDSegmenter, PeltSegmenter, trajectory_features
from baselines.clasp import ClaSPSegmenter
from baselines.uniform import UniformSegmenter
from baselines.zvc import ZeroVelocitySegmenter
from probseg.metrics import f_score
from probseg.segmenters.base import Segmenter, get_segmenter, resample

DT = 0.01
RUN_SLOW = os.environ.get("PROBSEG_SLOW") == "1"


def slow(fn):
    """``@pytest.mark.slow`` and skipped unless ``PROBSEG_SLOW=1``."""
    skip = pytest.mark.skipif(not RUN_SLOW, reason="ClaSP is slow; set PROBSEG_SLOW=1")
    return pytest.mark.slow(skip(fn))


# ------------------------------------------------------------------ data
def min_jerk(a, b, n):
    s = np.arange(n) / n
    s = 10 * s**3 - 15 * s**4 + 6 * s**5
    return a + (b - a)[None] * s[:, None]


def reaches(n_traj, seed, seg=(40, 120), n_seg=(3, 7), noise=1e-4, d=3):
    """Rest-to-rest reaches between random points; boundaries at the stops."""
    rng = np.random.default_rng(seed)
    X, B = [], []
    for _ in range(n_traj):
        k = int(rng.integers(n_seg[0], n_seg[1] + 1))
        pts = rng.uniform(-0.3, 0.3, size=(k + 1, d))
        parts, ends, t = [], [], 0
        for i in range(k):
            n = int(rng.integers(seg[0], seg[1] + 1))
            parts.append(min_jerk(pts[i], pts[i + 1], n))
            t += n
            ends.append(t)
        x = np.concatenate([*parts, pts[-1][None]])
        X.append(x + noise * rng.standard_normal(x.shape))
        B.append(np.array(ends[:-1], dtype=np.int64))
    return X, B


def dips(n_traj, seed, dip=0.3):
    """Straight 2-D movements whose speed drops to 0 at full stops and to
    ``dip`` (of a peak of 1) at dips. Returns X, stops, stops + dips."""
    rng = np.random.default_rng(seed)
    X, stops, alls = [], [], []
    for _ in range(n_traj):
        n_sub = int(rng.integers(4, 8))
        levels = [0.0] + [dip if rng.random() < 0.5 else 0.0 for _ in range(n_sub - 1)] + [0.0]
        speed, s_b, a_b, t = [], [], [], 0
        for i in range(n_sub):
            n = int(rng.integers(50, 90))
            tau = np.arange(n) / n
            lo = np.where(tau < 0.5, levels[i], levels[i + 1])
            speed.append(lo + (1 - lo) * np.sin(np.pi * tau) ** 2)
            t += n
            if i < n_sub - 1:
                a_b.append(t)
                if levels[i + 1] == 0.0:
                    s_b.append(t)
        v = np.concatenate(speed) * 0.01
        direction = rng.standard_normal(2)
        direction /= np.linalg.norm(direction)
        X.append(np.cumsum(v)[:, None] * direction[None])
        stops.append(np.array(s_b, dtype=np.int64))
        alls.append(np.array(a_b, dtype=np.int64))
    return X, stops, alls


@pytest.fixture(scope="module")
def sets():
    Xa, Ba = reaches(30, seed=0)
    Xb, Bb = reaches(30, seed=1)
    return Xa, Ba, Xb, Bb


def score(true, pred):
    return f_score(true, pred, margin_s=0.1, dt=DT)


# ----------------------------------------------------- recovery (A -> B)
def test_zvc_recovers_rest_boundaries(sets):
    Xa, Ba, Xb, Bb = sets
    seg = ZeroVelocitySegmenter().fit(Xa, Ba, dt=DT)
    s = score(Bb, seg.predict(Xb, dt=DT))
    assert s.f >= 0.9, s.as_dict()
    assert seg.mode_ in ("speed", "crossing") and seg.tuning_score_ >= 0.9
    assert np.isclose(seg.smooth_, 3.0) and seg.min_segment_ >= 1


def test_zvc_crossing_mode(sets):
    Xa, Ba, Xb, Bb = sets
    seg = ZeroVelocitySegmenter(mode="crossing").fit(Xa, Ba, dt=DT)
    assert seg.mode_ == "crossing"
    assert score(Bb, seg.predict(Xb, dt=DT)).f >= 0.8


def test_zvc_proba_marks_the_candidates(sets):
    Xa, Ba, Xb, _ = sets
    seg = ZeroVelocitySegmenter(mode="speed").fit(Xa, Ba, dt=DT)
    for p, b in zip(seg.predict_proba(Xb[:5]), seg.predict(Xb[:5]), strict=True):
        assert p.min() >= 0 and p.max() <= 1
        assert np.all(p[b] >= 1 - seg.threshold_ - 1e-12)


@pytest.mark.parametrize("kernel", ["linear", "rbf"])
def test_kernelcpd_recovers_rest_boundaries(sets, kernel):
    Xa, Ba, Xb, Bb = sets
    seg = KernelCPDSegmenter(kernel=kernel, max_tune=15).fit(Xa, Ba, dt=DT)
    s = score(Bb, seg.predict(Xb, dt=DT))
    assert s.f >= 0.9, (s.as_dict(), seg.features_, seg.penalty_)
    assert seg.penalty_ in [float(p) for p in np.logspace(-2, 2, 17)]


def test_kernelcpd_downsampled(sets):
    Xa, Ba, Xb, Bb = sets
    seg = KernelCPDSegmenter(downsample=2, max_tune=15).fit(Xa, Ba, dt=DT)
    assert seg.min_size_ == 5  # 0.1 s = 10 samples = 5 downsampled samples
    assert score(Bb, seg.predict(Xb, dt=DT)).f >= 0.9


def test_pelt_recovers_rest_boundaries(sets):
    Xa, Ba, Xb, Bb = sets
    seg = PeltSegmenter(feature_grid=("direction", "smooth_direction"), max_tune=8).fit(
        Xa, Ba, dt=DT
    )
    pred = seg.predict(Xb[:15], dt=DT)
    assert all(np.all(b % 5 == 0) for b in pred)  # jump = 5
    assert score(Bb[:15], pred).f >= 0.9


def test_pelt_l2_matches_kernelcpd_linear(sets):
    """The O(1) l2 cost gives Pelt the same optimum as ruptures' own l2 cost."""
    import ruptures as rpt

    from baselines.changepoint import _CumsumL2Cost

    f = trajectory_features(sets[0][0], "pos+vel", 2.0)
    pen = 6 * np.log(len(f))
    ours = rpt.Pelt(custom_cost=_CumsumL2Cost(), min_size=10, jump=5).fit(f).predict(pen=pen)
    theirs = rpt.Pelt(model="l2", min_size=10, jump=5).fit(f).predict(pen=pen)
    assert ours == theirs


def test_uniform_recovers_equal_segments():
    rng = np.random.default_rng(3)

    def equal(n):
        ks = rng.integers(2, 7, size=n)
        X = [rng.standard_normal((50 * k, 2)) for k in ks]
        return X, [np.arange(50, 50 * k, 50) for k in ks]

    Xa, Ba = equal(10)
    Xb, Bb = equal(10)
    seg = UniformSegmenter().fit(Xa, Ba, dt=DT)
    assert seg.segment_length_ == 50.0
    for p, b in zip(seg.predict(Xb, dt=DT), Bb, strict=True):
        np.testing.assert_array_equal(p, b)
    # shorter than one segment: no boundary
    assert seg.predict([np.zeros((50, 2)), np.zeros((7, 2))], dt=DT)[1].size == 0
    assert seg.predict([np.zeros((50, 2))], dt=DT)[0].size == 0


def test_uniform_is_the_floor(sets):
    Xa, Ba, Xb, Bb = sets
    floor = score(Bb, UniformSegmenter().fit(Xa, Ba, dt=DT).predict(Xb, dt=DT)).f
    zvc = score(Bb, ZeroVelocitySegmenter().fit(Xa, Ba, dt=DT).predict(Xb, dt=DT)).f
    assert floor < 0.5 < zvc


def test_uniform_without_boundaries_needs_n_segments():
    X = [np.zeros((100, 2)), np.zeros((120, 2)), np.zeros((140, 2))]
    with pytest.raises(ValueError, match="n_segments"):
        UniformSegmenter().fit(X)
    seg = UniformSegmenter(n_segments=4).fit(X)
    assert seg.segment_length_ == 30.0
    np.testing.assert_array_equal(seg.predict([np.zeros((100, 2))])[0], [30, 60, 90])


# ------------------------------------------------------------- tuning
def test_tuning_picks_the_threshold_that_fits_the_training_data():
    Xa, stops_a, all_a = dips(25, seed=4)
    Xb, stops_b, all_b = dips(25, seed=5)
    grid = {"threshold_grid": (0.1, 0.5), "min_segment_grid": (0.4,), "mode": "speed"}
    only_stops = ZeroVelocitySegmenter(**grid).fit(Xa, stops_a, dt=DT)
    with_dips = ZeroVelocitySegmenter(**grid).fit(Xa, all_a, dt=DT)
    assert only_stops.threshold_ == 0.1
    assert with_dips.threshold_ == 0.5
    # each applies what it learnt on A to B, whatever B's own boundaries are
    assert score(stops_b, only_stops.predict(Xb, dt=DT)).f >= 0.9
    assert score(all_b, with_dips.predict(Xb, dt=DT)).f >= 0.9
    assert score(all_b, only_stops.predict(Xb, dt=DT)).recall < 0.8
    # every candidate was scored on the training data
    assert [r["params"]["threshold"] for r in only_stops.tuning_table_] == [0.1, 0.5]
    assert only_stops.tuning_score_ == max(r["f"] for r in only_stops.tuning_table_)


def test_tuning_never_looks_at_test_data(sets):
    Xa, Ba, Xb, Bb = sets
    seg = KernelCPDSegmenter(max_tune=10).fit(Xa, Ba, dt=DT)
    state = {k: v for k, v in vars(seg).items() if k.endswith("_")}
    seg.predict(Xb, dt=DT)
    seg.predict(Xa, dt=DT)
    assert {k: v for k, v in vars(seg).items() if k.endswith("_")} == state
    # the same training set gives the same settings, whatever test set follows
    again = KernelCPDSegmenter(max_tune=10).fit(Xa, Ba, dt=DT)
    assert (again.features_, again.penalty_) == (seg.features_, seg.penalty_)


def test_without_boundaries_the_settings_stay(sets):
    Xa, _, _, _ = sets
    z = ZeroVelocitySegmenter(threshold=0.2, min_segment_s=0.3).fit(Xa, dt=DT)
    assert (z.mode_, z.threshold_, z.min_segment_, z.tuning_score_) == ("speed", 0.2, 30, None)
    k = KernelCPDSegmenter(penalty=2.0).fit(Xa, dt=DT)
    assert (k.features_, k.penalty_, k.tuning_table_) == ("pos+vel", 2.0, [])
    k = KernelCPDSegmenter(penalty=2.0, features="direction", tune=False)
    k.fit(Xa, [np.zeros(0, dtype=int)] * len(Xa), dt=DT)
    assert (k.features_, k.penalty_, k.tuning_score_) == ("direction", 2.0, None)


def test_grid_search_helper():
    X = [np.zeros((100, 1)) for _ in range(40)]
    B = [np.array([30, 60]) for _ in X]
    seen = []

    def predict(items, c):
        seen.append(len(items))
        return [np.array([30, 60]) + c["shift"] for _ in items]

    res = _tuning.grid_search(predict, X, B, {"shift": [3, 0, 1]}, margin=0, max_tune=7, seed=1)
    assert res.params == {"shift": 0} and res.score == 1.0
    assert seen == [7, 7, 7] and len(res.indices) == 7 and res.indices == sorted(res.indices)
    assert [r["f"] for r in res.table] == [0.0, 1.0, 0.0]
    # ties go to the earliest candidate; margins widen what counts
    res = _tuning.grid_search(predict, X, B, [{"shift": 1}, {"shift": 0}], margin=1, max_tune=None)
    assert res.params == {"shift": 1} and len(res.indices) == 40
    # the subsample is seeded
    assert _tuning.subsample(40, 7, 1) == _tuning.subsample(40, 7, 1)
    assert _tuning.subsample(40, 7, 1) != _tuning.subsample(40, 7, 2)
    assert _tuning.subsample(5, 7, 1) == [0, 1, 2, 3, 4]
    with pytest.raises(ValueError, match="empty"):
        _tuning.grid_candidates([])


# ------------------------------------------------------ seconds, samples
def test_settings_in_seconds_follow_dt(sets):
    Xa = sets[0][:3]
    for dt, expect in ((0.01, 20), (0.02, 10)):
        seg = ZeroVelocitySegmenter(min_segment_s=0.2, tune=False).fit(Xa, dt=dt)
        assert seg.min_segment_ == expect and np.isclose(seg.smooth_, 0.03 / dt)
        seg = ZeroVelocitySegmenter(min_segment_samples=7, smooth_samples=2, tune=False)
        assert seg.fit(Xa, dt=dt).min_segment_ == 7 and seg.smooth_ == 2.0
        seg = KernelCPDSegmenter(min_segment_s=0.1, tune=False).fit(Xa, dt=dt)
        assert seg.min_size_ == int(np.floor(0.1 / dt + 1e-9))


def test_other_rate_is_resampled(sets):
    Xa, Ba, Xb, Bb = sets
    seg = ZeroVelocitySegmenter().fit(Xa, Ba, dt=DT)
    fine = [resample(x, DT, DT / 2) for x in Xb[:10]]
    pred = seg.predict(fine, dt=DT / 2)
    assert f_score([2 * b for b in Bb[:10]], pred, margin_s=0.1, dt=DT / 2).f >= 0.9


def test_seconds_without_dt_is_a_clear_error(sets):
    Xa, Ba, _, _ = sets
    with pytest.raises(ValueError, match="smooth_samples"):
        ZeroVelocitySegmenter().fit(Xa)
    with pytest.raises(ValueError, match="min_segment"):
        ZeroVelocitySegmenter(smooth_samples=2, tune=False).fit(Xa)
    with pytest.raises(ValueError, match="margin_samples"):
        ZeroVelocitySegmenter(smooth_samples=2, min_segment_samples=10).fit(Xa, Ba)
    with pytest.raises(ValueError, match="no dt"):
        KernelCPDSegmenter().fit(Xa, Ba)
    with pytest.raises(ValueError, match="no dt"):
        PeltSegmenter(smooth_samples=2, direction_smooth_samples=10).fit(Xa, Ba)
    # everything in samples: no dt needed, and the same result as with dt
    samples = {
        "smooth_samples": 3.0,
        "min_segment_samples": 20,
        "margin_samples": 10,
        "threshold_grid": (0.05, 0.1, 0.2),
    }
    a = ZeroVelocitySegmenter(**samples).fit(Xa, Ba)
    b = ZeroVelocitySegmenter(**samples).fit(Xa, Ba, dt=DT)
    assert a.dt_ is None and a.threshold_ == b.threshold_
    for u, v in zip(a.predict(Xa[:5]), b.predict(Xa[:5]), strict=True):
        np.testing.assert_array_equal(u, v)
    assert UniformSegmenter().fit(Xa, Ba).predict(Xa[:1])[0].size > 0


# --------------------------------------------------------- bad settings
@pytest.mark.parametrize(
    "cls, kwargs, match",
    [
        (ZeroVelocitySegmenter, {"mode": "fast"}, "mode"),
        (ZeroVelocitySegmenter, {"threshold": -1.0}, "threshold"),
        (ZeroVelocitySegmenter, {"crossing_threshold": 2.0}, "crossing_threshold"),
        (ZeroVelocitySegmenter, {"scale_percentile": 0}, "scale_percentile"),
        (ZeroVelocitySegmenter, {"smooth_s": -0.1}, "smooth"),
        (ZeroVelocitySegmenter, {"min_segment_grid": (0.5, -1)}, "min_segment_grid"),
        (ZeroVelocitySegmenter, {"max_tune": 0}, "max_tune"),
        (ZeroVelocitySegmenter, {"margin_samples": -1}, "margin_samples"),
        (KernelCPDSegmenter, {"kernel": "poly"}, "kernel"),
        (KernelCPDSegmenter, {"features": "acc"}, "features"),
        (KernelCPDSegmenter, {"feature_grid": ("pos", "acc")}, "feature_grid"),
        (KernelCPDSegmenter, {"penalty": 0}, "penalty"),
        (KernelCPDSegmenter, {"penalty_grid": (1.0, -2.0)}, "penalty_grid"),
        (KernelCPDSegmenter, {"downsample": 0}, "downsample"),
        (KernelCPDSegmenter, {"gamma": -1.0, "kernel": "rbf"}, "gamma"),
        (PeltSegmenter, {"model": "l1"}, "model"),
        (PeltSegmenter, {"jump": 0}, "jump"),
        (UniformSegmenter, {"n_segments": 0}, "n_segments"),
        (ClaSPSegmenter, {"window_size": 2}, "window_size"),
        (ClaSPSegmenter, {"window_size": "big"}, "window_size"),
        (ClaSPSegmenter, {"n_segments": "many"}, "n_segments"),
        (ClaSPSegmenter, {"signal": "acc"}, "signal"),
        (ClaSPSegmenter, {"excl_radius": 3}, "excl_radius"),
        (ClaSPSegmenter, {"validation": "t-test"}, "validation"),
    ],
)
def test_bad_settings_are_named(sets, cls, kwargs, match):
    Xa, Ba, _, _ = sets
    with pytest.raises(ValueError, match=match):
        cls(**kwargs).fit(Xa[:3], Ba[:3], dt=DT)


# ------------------------------------------------- edges, save and load
FAST = [
    (UniformSegmenter, {}),
    (ZeroVelocitySegmenter, {}),
    (ZeroVelocitySegmenter, {"mode": "crossing"}),
    (KernelCPDSegmenter, {"max_tune": 10}),
    (KernelCPDSegmenter, {"kernel": "rbf", "max_tune": 5, "feature_grid": ("direction",)}),
    (PeltSegmenter, {"max_tune": 3, "features": "direction", "penalty_grid": (0.3, 1.0)}),
]


@pytest.mark.parametrize("cls, kwargs", FAST)
def test_short_and_still_trajectories(sets, cls, kwargs):
    Xa, Ba, _, _ = sets
    seg = cls(**kwargs).fit(Xa[:10], Ba[:10], dt=DT)
    short = [Xa[0][:n] for n in (3, 4, 5, 8, 12, 25)] + [np.zeros((300, 3))]
    pred = seg.predict(short, dt=DT)
    for b, x in zip(pred[:-1], short[:-1], strict=True):
        assert b.dtype == np.int64 and np.all((b > 0) & (b < len(x)))
        assert len(b) <= 1 or cls is UniformSegmenter
    if cls is not UniformSegmenter:
        assert pred[-1].size == 0, "a trajectory at rest has no boundary"


@pytest.mark.parametrize("cls, kwargs", FAST)
def test_save_load_round_trip(sets, tmp_path, cls, kwargs):
    Xa, Ba, Xb, _ = sets
    seg = cls(**kwargs).fit(Xa[:10], Ba[:10], dt=DT)
    seg.save(tmp_path / "m.npz")
    for again in (Segmenter.load(tmp_path / "m.npz"), cls.load(tmp_path / "m.npz")):
        assert type(again) is cls and _plain(again.get_params()) == _plain(seg.get_params())
        for u, v in zip(again.predict(Xb, dt=DT), seg.predict(Xb, dt=DT), strict=True):
            np.testing.assert_array_equal(u, v)
        if cls.has_proba:
            for u, v in zip(again.predict_proba(Xb), seg.predict_proba(Xb), strict=True):
                np.testing.assert_array_equal(u, v)
        assert getattr(again, "tuning_table_", None) == getattr(seg, "tuning_table_", None)


def _plain(params):
    return json.loads(json.dumps(params))  # tuples come back as lists


def test_registry_names():
    for name, cls in [
        ("uniform", UniformSegmenter),
        ("zvc", ZeroVelocitySegmenter),
        ("kernelcpd", KernelCPDSegmenter),
        ("pelt", PeltSegmenter),
        ("clasp", ClaSPSegmenter),
    ]:
        assert type(get_segmenter(name)) is cls
    assert ClaSPSegmenter.slow is True
    assert not getattr(ZeroVelocitySegmenter, "slow", False)


def test_nothing_fast_imports_claspy():
    code = (
        "import sys, numpy as np\n"
        "import baselines.clasp, baselines.zvc, baselines.changepoint, baselines.uniform\n"
        "from probseg.segmenters.base import get_segmenter\n"
        "try:\n"
        "    get_segmenter('clasp', window_size=1).fit([np.zeros((50, 2))], dt=0.01)\n"
        "except ValueError:\n"
        "    pass\n"
        "assert 'claspy' not in sys.modules, 'claspy was imported'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


# ------------------------------------------------------------ ClaSP (slow)
@slow
def test_clasp_beats_the_floor(sets):
    Xa, Ba, Xb, Bb = sets
    seg = ClaSPSegmenter(max_tune=5).fit(Xa[:10], Ba[:10], dt=DT)
    assert seg.window_size_ == max(3, round(seg.window_fraction_ * seg.median_segment_ / 5))
    pred = seg.predict(Xb[:10], dt=DT)
    floor = UniformSegmenter().fit(Xa, Ba, dt=DT).predict(Xb[:10], dt=DT)
    assert score(Bb[:10], pred).f >= 0.5 > score(Bb[:10], floor).f
    # deterministic
    for u, v in zip(pred, seg.predict(Xb[:10], dt=DT), strict=True):
        np.testing.assert_array_equal(u, v)


@slow
def test_clasp_save_load_and_short_input(sets, tmp_path):
    Xa, Ba, Xb, _ = sets
    seg = ClaSPSegmenter(tune=False).fit(Xa[:5], Ba[:5], dt=DT)
    assert seg.tuning_score_ is None and seg.window_size_ == round(0.5 * seg.median_segment_ / 5)
    seg.save(tmp_path / "c.npz")
    again = Segmenter.load(tmp_path / "c.npz")
    for u, v in zip(again.predict(Xb[:3], dt=DT), seg.predict(Xb[:3], dt=DT), strict=True):
        np.testing.assert_array_equal(u, v)
    short = [Xa[0][:n] for n in (3, 10, 40)] + [np.zeros((200, 3))]
    assert all(b.size == 0 for b in seg.predict(short, dt=DT))
    # without training boundaries it falls back to claspy's own window estimate
    assert ClaSPSegmenter().fit(Xa[:2], dt=DT).window_size_ == "suss"


# ------------------------------------- long recordings: rate, pieces, kernels
def oversampled(X, B, factor):
    """The trajectories sampled ``factor`` times faster (boundaries scaled)."""
    xs = [resample(x, DT, DT / factor) for x in X]
    return xs, [np.asarray(b) * factor for b in B]


def test_every_baseline_has_the_fit_rate_setting():
    for name in ("uniform", "zvc", "kernelcpd", "pelt", "clasp"):
        cls = type(get_segmenter(name))
        assert "fit_rate" in cls._param_names() and cls().fit_rate == "movement"
        assert get_segmenter(name, fit_rate="data").fit_rate == "data"


def test_fit_recordings_tunes_at_the_movement_rate(sets):
    from probseg.recordings import Recording, RecordingSet

    Xa, Ba, Xb, Bb = sets
    fast = 5  # 500 Hz: five times finer than the movement needs
    xa, ba = oversampled(Xa[:10], Ba[:10], fast)
    rs = RecordingSet(
        [
            Recording.from_boundaries(f"r{i}", x, b)
            for i, (x, b) in enumerate(zip(xa, ba, strict=True))
        ],
        DT / fast,
    )
    seg = ZeroVelocitySegmenter().fit_recordings(rs)
    # the median segment (about 80 samples at 100 Hz) keeps 40 samples: 0.02 s, 50 Hz
    assert seg.dt_ == pytest.approx(0.02)
    xb, bb = oversampled(Xb[:10], Bb[:10], fast)
    pred = seg.predict(xb, dt=DT / fast)
    assert all(np.all((b > 0) & (b < len(x))) for b, x in zip(pred, xb, strict=True))
    assert f_score(bb, pred, margin_s=0.1, dt=DT / fast).f >= 0.9
    # opting out: the data's rate, and the same boundaries as a plain fit
    data = ZeroVelocitySegmenter(fit_rate="data").fit_recordings(rs)
    assert data.dt_ == pytest.approx(DT / fast)
    plain = ZeroVelocitySegmenter().fit(xa, ba, dt=DT / fast)
    for u, v in zip(data.predict(xb[:3]), plain.predict(xb[:3]), strict=True):
        np.testing.assert_array_equal(u, v)


def test_tuning_pieces_tile_at_the_boundaries():
    lengths = [500, 3000]
    bounds = [np.array([200]), np.array([400, 900, 1500, 2900])]
    pieces = _tuning.tuning_pieces(lengths, bounds, 1000)
    # 1500-2900 is longer than 1000: two chunks, the second joined by 2900-3000
    assert pieces == [(0, 0, 500), (1, 0, 900), (1, 900, 1500), (1, 1500, 2200), (1, 2200, 3000)]
    assert _tuning.tuning_pieces(lengths, bounds, None) == [(0, 0, 500), (1, 0, 3000)]
    with pytest.raises(ValueError, match="max_len"):
        _tuning.tuning_pieces(lengths, bounds, 1)
    # tiles, at most max_len each, cut at boundaries or inside overlong segments only
    rng = np.random.default_rng(0)
    for _ in range(20):
        t = int(rng.integers(50, 5000))
        b = np.unique(rng.integers(1, t, size=int(rng.integers(0, 30))))
        got = _tuning.tuning_pieces([t], [b], 300)
        assert got[0][1] == 0 and got[-1][2] == t
        assert all(p[2] == q[1] for p, q in zip(got[:-1], got[1:], strict=True))
        assert all(0 < hi - lo <= 300 for _, lo, hi in got)


def test_grid_search_tunes_on_pieces_of_long_trajectories():
    # one long trajectory: its value is its index; boundaries every 100 samples
    X = [np.arange(5000, dtype=float)[:, None]]
    B = [np.arange(100, 5000, 100)]
    seen = []

    def predict(items, c):
        seen.append([len(x) for x in items])
        return [np.flatnonzero((x[:, 0] + c["shift"]) % 100 == 0) for x in items]

    res = _tuning.grid_search(predict, X, B, {"shift": [1, 0]}, margin=0, max_tune=None)
    assert res.params == {"shift": 0} and res.score == 1.0
    assert seen[0] == [1000] * 5 and res.indices == [0] and len(res.pieces) == 5
    # the pieces are subsampled as trajectories were
    res = _tuning.grid_search(predict, X, B, {"shift": [0]}, margin=0, max_tune=2, seed=3)
    assert len(res.pieces) == 2 and seen[-1] == [1000, 1000]
    # three median segments when that is longer than PIECE_SAMPLES
    B = [np.arange(500, 5000, 500)]
    _tuning.grid_search(predict, X, B, {"shift": [0]}, margin=0, max_tune=None)
    assert seen[-1] == [1500, 1500, 1500, 500]
    # whole trajectories when asked
    _tuning.grid_search(predict, X, B, {"shift": [0]}, margin=0, piece_samples=None)
    assert seen[-1] == [5000]


def test_median_gamma_is_ruptures_heuristic_on_a_bounded_sample():
    from ruptures.costs import CostRbf
    from scipy.spatial.distance import pdist

    from baselines.changepoint import GAMMA_SAMPLES, median_gamma

    f = np.random.default_rng(1).standard_normal((400, 3))
    assert median_gamma(f) == pytest.approx(CostRbf().fit(f).gamma, rel=1e-12)
    long = np.random.default_rng(2).standard_normal((5 * GAMMA_SAMPLES + 3, 2))
    step = 6  # ceil(5003 / 1000)
    assert median_gamma(long) == pytest.approx(1 / np.median(pdist(long[::step], "sqeuclidean")))
    assert median_gamma(np.zeros((50, 2))) == 1.0


def test_kernelcpd_chooses_its_kernel(sets):
    Xa, Ba, Xb, Bb = sets
    kw = {"max_tune": 5, "feature_grid": ("direction",), "penalty_grid": (0.3, 1.0, 3.0)}
    seg = KernelCPDSegmenter(**kw).fit(Xa[:10], Ba[:10], dt=DT)
    assert seg.kernel == "auto" and seg.kernel_ in ("linear", "rbf")
    kernels = [row["params"]["kernel"] for row in seg.tuning_table_]
    assert kernels == ["linear"] * 3 + ["rbf"] * 3
    assert score(Bb, seg.predict(Xb, dt=DT)).f >= 0.9
    assert KernelCPDSegmenter(kernel="rbf", **kw).fit(Xa[:10], Ba[:10], dt=DT).kernel_ == "rbf"
    # without training boundaries: the linear kernel
    assert KernelCPDSegmenter().fit(Xa[:3], dt=DT).kernel_ == "linear"
