"""The Segmenter base class: peak picking, input checks, resampling, registry, persistence.

These tests use small segmenters defined here, so they do not depend on any
registered implementation (those run through tests/test_segmenter_contract.py).
"""

import numpy as np
import pytest

from probseg.data import SegmentationDataset
from probseg.segmenters import base
from probseg.segmenters.base import (
    NotFittedError,
    Segmenter,
    get_segmenter,
    peaks_to_boundaries,
    resample,
    segmenter_class,
)


# ----------------------------------------------------------------- helpers
class LevelSegmenter(Segmenter):
    """Boundaries where DoF 0 first reaches each multiple of ``step`` (a ramp in time)."""

    has_proba = True
    has_labels = True

    def __init__(self, step: float = 1.0, width_s: float = 0.05):
        self.step = step
        self.width_s = width_s

    def _fit(self, X, boundaries, labels, dt):
        self.offset_ = float(np.mean([x[0, 0] for x in X]))
        self.n_fit_ = len(X)

    def _predict(self, X, dt):
        out = []
        for x in X:
            v = x[:, 0] - self.offset_
            levels = np.arange(self.step, v.max() + 1e-12, self.step)
            out.append(np.searchsorted(v, levels - 1e-9))
        return out

    def _predict_proba(self, X, dt):
        # a Gaussian bump of width width_s around every boundary
        out = []
        for x, b in zip(X, self._predict(X, dt), strict=True):
            t = np.arange(len(x)) * dt
            p = np.zeros(len(x))
            for bi in b:
                p = np.maximum(p, np.exp(-0.5 * ((t - bi * dt) / self.width_s) ** 2))
            out.append(p)
        return out

    def _predict_labels(self, X, dt):
        return [
            [f"p{k % 2}" for k in range(len(self._clean(b, len(x))) + 1)]
            for b, x in zip(self._predict(X, dt), X, strict=True)
        ]


class NeedsBoundaries(Segmenter):
    supervised = True

    def __init__(self):
        pass

    def _fit(self, X, boundaries, labels, dt):
        self.seen_ = [np.asarray(b).tolist() for b in boundaries or []]
        self.labels_seen_ = labels

    def _predict(self, X, dt):
        return [np.array([len(x) // 2]) for x in X]


def ramp(duration=3.0, dt=0.01, dofs=2):
    t = np.arange(int(round(duration / dt)) + 1) * dt
    return np.stack([t] + [np.sin(t * (k + 1)) for k in range(dofs - 1)], axis=1)


# ------------------------------------------------------------ peak picking
def test_peaks_threshold():
    p = np.array([0, 0.2, 0.6, 0.2, 0, 0.4, 0.45, 0.1, 0.9, 0.3, 0.0])
    np.testing.assert_array_equal(peaks_to_boundaries(p, 0.5), [2, 8])
    np.testing.assert_array_equal(peaks_to_boundaries(p, 0.4), [2, 6, 8])
    np.testing.assert_array_equal(peaks_to_boundaries(p, 0.95), [])
    # threshold is inclusive
    np.testing.assert_array_equal(peaks_to_boundaries(p, 0.6), [2, 8])
    assert peaks_to_boundaries(p, 0.5).dtype == np.int64


def test_peaks_min_distance_keeps_the_highest():
    p = np.zeros(30)
    p[[5, 8, 10, 20]] = [0.7, 0.9, 0.8, 0.6]
    np.testing.assert_array_equal(peaks_to_boundaries(p, 0.5, min_distance=1), [5, 8, 10, 20])
    # 8 is the highest: 5 and 10 lie within 4 samples of it and are suppressed
    np.testing.assert_array_equal(peaks_to_boundaries(p, 0.5, min_distance=4), [8, 20])
    # exactly min_distance apart is allowed (suppression is for "closer than")
    np.testing.assert_array_equal(peaks_to_boundaries(p, 0.5, min_distance=3), [5, 8, 20])
    # a suppressed peak does not suppress others in turn
    q = np.zeros(30)
    q[[4, 7, 10]] = [0.8, 0.9, 0.85]
    np.testing.assert_array_equal(peaks_to_boundaries(q, 0.5, min_distance=3), [4, 7, 10])
    np.testing.assert_array_equal(peaks_to_boundaries(q, 0.5, min_distance=4), [7])
    with pytest.raises(ValueError, match="min_distance"):
        peaks_to_boundaries(q, 0.5, min_distance=0)
    with pytest.raises(ValueError, match="min_distance"):
        peaks_to_boundaries(q, 0.5, min_distance=2.5)


def test_peaks_plateau_counts_once_at_its_middle():
    p = np.array([0, 0.8, 0.8, 0.8, 0.1, 0.7, 0.7, 0.0])
    np.testing.assert_array_equal(peaks_to_boundaries(p, 0.5), [2, 5])
    # a shoulder (plateau then further rise) is not a peak
    q = np.array([0, 0.6, 0.6, 0.9, 0.0])
    np.testing.assert_array_equal(peaks_to_boundaries(q, 0.5), [3])


def test_peaks_edges_are_never_returned():
    p = np.array([0.9, 0.1, 0.1, 0.8, 0.1, 0.95])
    np.testing.assert_array_equal(peaks_to_boundaries(p, 0.5), [3])
    # a plateau touching an edge is not a peak
    q = np.array([0.9, 0.9, 0.1, 0.1, 0.9, 0.9])
    np.testing.assert_array_equal(peaks_to_boundaries(q, 0.5), [])
    for n in range(3, 30):
        rng = np.random.default_rng(n)
        b = peaks_to_boundaries(rng.random(n), 0.0, min_distance=int(rng.integers(1, 4)))
        assert np.all((b > 0) & (b < n)) and np.all(np.diff(b) > 0)


def test_peaks_empty_and_constant():
    for p in ([], [0.9], [0.1, 0.9], np.full(10, 0.7), np.zeros(5)):
        out = peaks_to_boundaries(np.asarray(p, dtype=float), 0.5)
        assert out.shape == (0,) and out.dtype == np.int64


def test_resample_keeps_duration():
    x = ramp(2.0, 0.01)
    y = resample(x, 0.01, 0.005)
    assert len(y) == 401
    np.testing.assert_allclose(y[::2], x, atol=1e-12)


# ----------------------------------------------------------------- fitting
def test_fit_stores_dt_and_dofs():
    seg = LevelSegmenter().fit([ramp()], dt=0.01)
    assert seg.is_fitted and seg.dt_ == 0.01 and seg.n_dofs_ == 2 and seg.n_fit_ == 1
    assert LevelSegmenter().fit([ramp()]).dt_ is None


def test_dt_from_a_segmentation_dataset():
    X = [ramp(3.0), ramp(2.0)]
    ds = SegmentationDataset.from_trajectories(X, [[100], [50, 150]], dt=0.01)
    seg = LevelSegmenter().fit(ds)
    assert seg.dt_ == 0.01
    pred = seg.predict(ds)
    assert [p.tolist() for p in pred] == [[100, 200, 300], [100, 200]]
    # the same dt given again is fine, a contradicting one is an error
    LevelSegmenter().fit(ds, dt=0.01)
    with pytest.raises(ValueError, match="contradicts"):
        LevelSegmenter().fit(ds, dt=0.02)
    with pytest.raises(ValueError, match="no view 'joint'"):
        seg._unpack(ds, None, view="joint")
    # a supervised segmenter gets the data set's boundaries and labels
    sup = NeedsBoundaries().fit(ds)
    assert sup.seen_ == [[100], [50, 150]]
    assert sup.labels_seen_ == [["s0", "s1"], ["s0", "s1", "s2"]]


def test_supervised_needs_boundaries():
    X = [ramp()]
    with pytest.raises(ValueError, match="supervised"):
        NeedsBoundaries().fit(X, dt=0.01)
    NeedsBoundaries().fit(X, [[10, 20]], dt=0.01)
    # unsupervised: boundaries are optional
    LevelSegmenter().fit(X, dt=0.01)


def test_boundary_and_label_count_errors():
    X = [ramp(), ramp()]
    seg = NeedsBoundaries()
    with pytest.raises(ValueError, match="one array per trajectory"):
        seg.fit(X, [[10]], dt=0.01)
    with pytest.raises(ValueError, match="sorted and unique"):
        seg.fit(X, [[20, 10], [5]], dt=0.01)
    with pytest.raises(ValueError, match="interior"):
        seg.fit(X, [[0, 10], [5]], dt=0.01)
    with pytest.raises(ValueError, match=r"labels\[1\] must hold len\(boundaries\[1\]\) \+ 1 = 2"):
        seg.fit(X, [[10], [5]], [["a", "b"], ["a", "b", "c"]], dt=0.01)
    with pytest.raises(ValueError, match="one list per trajectory"):
        seg.fit(X, [[10], [5]], [["a", "b"]], dt=0.01)
    with pytest.raises(ValueError, match="labels need boundaries"):
        LevelSegmenter().fit(X, labels=[["a"], ["b"]], dt=0.01)
    seg.fit(X, [[10], [5]], [["a", "b"], [1, 2]], dt=0.01)
    assert seg.labels_seen_ == [["a", "b"], ["1", "2"]]


def test_bad_input_errors():
    seg = LevelSegmenter().fit([ramp()], dt=0.01)
    with pytest.raises(ValueError, match="2 DoFs"):
        seg.predict([ramp(dofs=3)])
    bad = ramp()
    bad[5, 1] = np.nan
    with pytest.raises(ValueError, match="finite"):
        seg.predict([bad])
    with pytest.raises(ValueError, match="empty list"):
        seg.predict([])
    with pytest.raises(ValueError, match="at least 3 steps"):
        seg.predict([ramp()[:2]])
    with pytest.raises(ValueError, match="wrap it in a list"):
        seg.predict(ramp())
    with pytest.raises(ValueError, match="dt must be a positive"):
        seg.predict([ramp()], dt=-1.0)


def test_not_fitted():
    seg = LevelSegmenter()
    assert not seg.is_fitted
    for call in (seg.predict, seg.predict_proba, seg.predict_labels):
        with pytest.raises(NotFittedError, match="not fitted"):
            call([ramp()])
    with pytest.raises(NotFittedError):
        seg.save("never.npz")


# --------------------------------------------------------------- resampling
def test_predict_at_another_dt_maps_boundaries_back():
    seg = LevelSegmenter().fit([ramp(dt=0.01)], dt=0.01)
    assert seg.predict([ramp(dt=0.01)])[0].tolist() == [100, 200, 300]
    # the same movement sampled twice as fast: indices double
    fine = seg.predict([ramp(dt=0.005)], dt=0.005)[0]
    np.testing.assert_allclose(fine, [200, 400, 600], atol=1)
    # and half as fast: indices halve
    coarse = seg.predict([ramp(dt=0.02)], dt=0.02)[0]
    np.testing.assert_allclose(coarse, [50, 100, 150], atol=1)
    for b, t in ((fine, len(ramp(dt=0.005))), (coarse, len(ramp(dt=0.02)))):
        assert b.dtype == np.int64 and np.all((b > 0) & (b < t))


def test_predict_proba_at_another_dt_is_on_the_input_grid():
    seg = LevelSegmenter().fit([ramp(dt=0.01)], dt=0.01)
    x = ramp(3.5, dt=0.005)
    p = seg.predict_proba([x], dt=0.005)[0]
    assert p.shape == (len(x),)
    # the bump around t = 1 s lies at input index 200, not elsewhere
    assert abs(int(np.argmax(p[:300])) - 200) <= 1
    np.testing.assert_allclose(peaks_to_boundaries(p, 0.5), [200, 400, 600], atol=1)


def test_predict_labels_at_another_dt_match_the_boundaries():
    seg = LevelSegmenter(step=0.02).fit([ramp(dt=0.01)], dt=0.01)
    for dt in (0.01, 0.005, 0.02, 0.05):
        x = ramp(dt=dt)
        b = seg.predict([x], dt=dt)[0]
        lab = seg.predict_labels([x], dt=dt)[0]
        assert len(lab) == len(b) + 1, dt
    # at 0.05 s the 0.02 s levels are closer than a sample: boundaries merge
    assert len(seg.predict([ramp(dt=0.05)], dt=0.05)[0]) < 150


def test_too_short_after_resampling_is_refused():
    seg = LevelSegmenter().fit([ramp(dt=0.01)], dt=0.01)
    with pytest.raises(ValueError, match="after resampling"):
        seg.predict([ramp(0.004, dt=0.001)], dt=0.001)


def test_fitted_without_dt_works_in_samples():
    seg = LevelSegmenter().fit([ramp()])
    # no rate to compare with: the input is used as it is
    assert seg.predict([ramp()], dt=0.5)[0].tolist() == [100, 200, 300]


# ------------------------------------------------- fit_recordings' rate
class RateSpy(LevelSegmenter):
    """A LevelSegmenter that keeps what fit saw (lengths, boundaries, labels)."""

    def _fit(self, X, boundaries, labels, dt):
        super()._fit(X, boundaries, labels, dt)
        self.lengths_ = [len(x) for x in X]
        self.seen_ = [np.asarray(b).tolist() for b in boundaries or []]
        self.labels_seen_ = labels


class DataRateSpy(RateSpy):
    fit_rate = "data"


def oversampled_set(dt=0.001, duration=19.9, n=3, folder_dt="same"):
    """Recordings of a slow movement at 1 kHz: a ramp (DoF 0, t seconds) and a
    0.5 Hz sine; boundaries every 2 s, where the ramp reaches each multiple of 2."""
    from probseg.recordings import Recording, RecordingSet

    recs = []
    for i in range(n):
        t = np.arange(int(round(duration / dt)) + 1) * dt
        x = np.stack([t, np.sin(2 * np.pi * 0.5 * t + i)], axis=1)
        b = np.arange(int(round(2 / dt)), len(t), int(round(2 / dt)))
        labels = [f"p{k % 2}" for k in range(len(b) + 1)]
        recs.append(Recording.from_boundaries(f"r{i}", x, b, labels))
    return RecordingSet(recs, dt if folder_dt == "same" else folder_dt)


def test_fit_recordings_fits_at_the_movement_rate():
    from probseg.signal import movement_dt

    rs = oversampled_set()
    est = movement_dt([r.data for r in rs.recordings], rs.dt, [r.boundaries for r in rs.recordings])
    # the sine asks for 0.5 s, the median segment (2 s, 40 samples) for 0.05 s
    assert est == pytest.approx(0.05)
    seg = RateSpy(step=2.0).fit_recordings(rs)
    assert seg.dt_ == pytest.approx(0.05)  # a whole multiple (50) of the data's period
    assert seg.lengths_ == [399] * 3
    assert seg.seen_[0] == [40 * k for k in range(1, 10)]  # round(b * 0.001 / 0.05)
    assert seg.labels_seen_[0] == rs.recordings[0].labels
    # predicting a recording at its own rate maps the boundaries back onto its indices
    x = rs.recordings[0].data
    assert seg.predict([x], dt=rs.dt)[0].tolist() == rs.recordings[0].boundaries.tolist()
    ref = RateSpy(step=2.0).fit([r.data for r in rs.recordings], dt=rs.dt)
    assert seg.predict([x], dt=rs.dt)[0].tolist() == ref.predict([x], dt=rs.dt)[0].tolist()


def test_fit_recordings_at_the_data_rate_when_asked():
    rs = oversampled_set(duration=4.0, n=1)
    # a class that opts out, an instance setting, and a period of its own
    assert DataRateSpy(step=2.0).fit_recordings(rs).lengths_ == [4001]
    spy = RateSpy(step=2.0)
    spy.fit_rate = "data"
    assert spy.fit_recordings(rs).dt_ == pytest.approx(0.001)
    spy.fit_rate = 0.01
    fitted = spy.fit_recordings(rs)
    assert fitted.dt_ == pytest.approx(0.01) and fitted.lengths_ == [401]
    spy.fit_rate = 0.0005  # finer than the data: the data's rate
    assert spy.fit_recordings(rs).lengths_ == [4001]
    for bad in ("fast", -1.0, True, float("nan")):
        spy.fit_rate = bad
        with pytest.raises(ValueError, match="fit_rate"):
            spy.fit_recordings(rs)


def test_fit_recordings_keeps_data_at_the_rate_of_the_movement():
    # a movement that fills the band (white noise) is left at its rate
    from probseg.recordings import Recording, RecordingSet

    x = np.random.default_rng(0).standard_normal((2000, 2))
    rs = RecordingSet([Recording.from_boundaries("n", x, [1000])], 0.01)
    seg = RateSpy().fit_recordings(rs)
    assert seg.dt_ == 0.01 and seg.lengths_ == [2000]


def test_fit_recordings_without_dt_leaves_the_recordings_as_they_are():
    rs = oversampled_set(duration=4.0, n=2, folder_dt=None)
    assert rs.dt is None
    seg = RateSpy(step=2000.0).fit_recordings(rs)
    assert seg.dt_ is None and seg.lengths_ == [4001, 4001]
    # an assumed dt (the benchmark's effective one) is used, the samples are kept
    seg = RateSpy(step=2.0).fit_recordings(rs, dt=0.001)
    assert seg.dt_ == 0.001 and seg.lengths_ == [4001, 4001]


def test_fit_recordings_resamples_each_recording_from_its_own_rate():
    from probseg.recordings import Recording, RecordingSet

    rs = oversampled_set(n=2)
    r = rs.recordings[1]
    half = Recording.from_boundaries(r.name, r.data[::2], r.boundaries // 2, r.labels, dt=0.002)
    mixed = RecordingSet([rs.recordings[0], half], 0.001)
    seg = RateSpy(step=2.0).fit_recordings(mixed)
    assert seg.dt_ == pytest.approx(0.05) and seg.lengths_ == [399, 399]
    assert seg.seen_[0] == seg.seen_[1]


# ---------------------------------------------------------------- registry
def test_registry_and_specs(monkeypatch):
    monkeypatch.setattr(base, "_REGISTRY", dict(base._registry()))
    with pytest.raises(KeyError, match="unknown segmenter 'nope'"):
        segmenter_class("nope")
    with pytest.raises(KeyError, match="cannot import module"):
        segmenter_class("no_such_module_xyz:Thing")
    with pytest.raises(KeyError, match="has no 'Nothing'"):
        segmenter_class("probseg.segmenters.base:Nothing")
    with pytest.raises(KeyError, match="not a Segmenter subclass"):
        segmenter_class("probseg.segmenters.base:NotFittedError")
    spec = f"{__name__}:LevelSegmenter"
    assert segmenter_class(spec) is LevelSegmenter
    assert get_segmenter(spec, step=2.0).step == 2.0
    base.register("level")(LevelSegmenter)
    assert "level" in base.available_segmenters()
    assert get_segmenter("level").get_params() == {"step": 1.0, "width_s": 0.05}
    # a registered module that does not exist (yet) is not available
    base._REGISTRY["ghost"] = "no_such_pkg_xyz.sub:Ghost"
    assert "ghost" not in base.available_segmenters()


def test_params():
    seg = LevelSegmenter(step=0.5)
    assert seg.get_params() == {"step": 0.5, "width_s": 0.05}
    assert seg.set_params(step=2.0) is seg and seg.step == 2.0
    with pytest.raises(ValueError, match="no setting 'stride'"):
        seg.set_params(stride=1)
    assert repr(seg) == "LevelSegmenter(step=2.0, width_s=0.05)"


# -------------------------------------------------------------- persistence
def test_save_load(tmp_path, monkeypatch):
    monkeypatch.setattr(base, "_REGISTRY", dict(base._registry()))
    seg = LevelSegmenter(step=0.5).fit([ramp(), ramp(2.0)], dt=0.01)
    path = tmp_path / "m.npz"
    seg.save(path)
    # not registered: only the class's own load opens it
    with pytest.raises(ValueError, match="not a registered segmenter"):
        Segmenter.load(path)
    again = LevelSegmenter.load(path)
    assert again.get_params() == seg.get_params() and again.dt_ == 0.01
    np.testing.assert_array_equal(again.predict([ramp()])[0], seg.predict([ramp()])[0])
    base.register("level")(LevelSegmenter)
    assert isinstance(Segmenter.load(path), LevelSegmenter)
    with pytest.raises(ValueError, match="not a"):
        NeedsBoundaries.load(path)
    # foreign, corrupt and missing files
    ds = SegmentationDataset.from_trajectories([ramp()], dt=0.01)
    ds.save(tmp_path / "data.npz")
    with pytest.raises(ValueError, match="SegmentationDataset"):
        Segmenter.load(tmp_path / "data.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip file at all")
    with pytest.raises(ValueError, match="corrupt"):
        Segmenter.load(tmp_path / "junk.npz")
    with pytest.raises(ValueError, match="does not exist"):
        Segmenter.load(tmp_path / "missing.npz")


# ------------------------------------------------------------- load errors
def test_load_of_a_missing_file_is_a_file_not_found_error_naming_it(tmp_path):
    path = tmp_path / "models" / "absent.npz"
    with pytest.raises(FileNotFoundError, match=r"absent\.npz: file does not exist") as info:
        Segmenter.load(path)
    assert str(path) in str(info.value)
    # still a ValueError as well, for callers that caught that before
    assert isinstance(info.value, ValueError)
    with pytest.raises(FileNotFoundError, match="absent.npz"):
        LevelSegmenter.load(path)


def test_load_of_random_bytes_says_it_is_not_a_probseg_file(tmp_path):
    rnd = tmp_path / "random.npz"
    rnd.write_bytes(np.random.default_rng(0).bytes(2048))
    for loader in (Segmenter, LevelSegmenter):
        with pytest.raises(ValueError, match=r"random\.npz: not a probseg file") as info:
            loader.load(rnd)
        msg = str(info.value)
        assert "corrupt or foreign" in msg and "pickle" not in msg
    # a zip archive with a pickled object array: no advice to load it unsafely
    obj = tmp_path / "objects.npz"
    np.savez(obj, __meta__=np.array([{"format": "probseg.Segmenter"}], dtype=object))
    with pytest.raises(ValueError, match=r"objects\.npz: not a probseg file") as info:
        Segmenter.load(obj)
    assert "allow_pickle" not in str(info.value)
    # a single .npy array, an empty file and a folder
    np.save(tmp_path / "one.npy", np.zeros(3))
    with pytest.raises(ValueError, match=r"one\.npy: not a probseg file.*single \.npy"):
        Segmenter.load(tmp_path / "one.npy")
    (tmp_path / "empty.npz").write_bytes(b"")
    with pytest.raises(ValueError, match=r"empty\.npz: not a probseg file.*empty"):
        Segmenter.load(tmp_path / "empty.npz")
    (tmp_path / "dir.npz").mkdir()
    with pytest.raises(IsADirectoryError, match=r"dir\.npz: is a folder"):
        Segmenter.load(tmp_path / "dir.npz")
