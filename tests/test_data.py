"""Tests of probseg.data: SegmentationDataset, its validation and its .npz format."""

from __future__ import annotations

import json
import os
import zipfile

import numpy as np
import pytest

import probseg.dataset_format as format_mod
from probseg.data import FORMAT_TAG, SCHEMA_VERSION, SegmentationDataset, Task


def _make(n=5, seed=0, dtype=np.float32, with_joint=True):
    rng = np.random.default_rng(seed)
    tasks = []
    for i in range(n):
        T = int(rng.integers(8, 30))
        views = {"cartesian": rng.normal(size=(T, 3))}
        if with_joint:
            views["joint"] = rng.normal(size=(T, 7))
        b = np.sort(rng.choice(np.arange(1, T), size=i % 3, replace=False))
        labels = [f"p{int(k)}" for k in rng.integers(0, 4, size=b.size + 1)]
        tasks.append(Task(views, b, labels, name=f"task{i}"))
    dof = {"cartesian": ["x", "y", "z"]}
    if with_joint:
        dof["joint"] = [f"q{k}" for k in range(1, 8)]
    meta = {"robot": "panda", "seed": np.int64(3), "settings": {"noise": 0.01, "n": (1, 2)}}
    return SegmentationDataset.from_tasks(tasks, dof, 0.01, meta, dtype=dtype), tasks


def _assert_same(a: SegmentationDataset, b: SegmentationDataset) -> None:
    assert len(a) == len(b)
    assert a.view_names == b.view_names
    for v in a.view_names:
        assert a.view_array(v).dtype == b.view_array(v).dtype
        np.testing.assert_array_equal(a.view_array(v), b.view_array(v))
    np.testing.assert_array_equal(a.offsets, b.offsets)
    for x, y in zip(a.boundaries, b.boundaries, strict=True):
        assert y.dtype == np.int64
        np.testing.assert_array_equal(x, y)
    assert a.labels == b.labels
    assert a.dof_names == b.dof_names
    assert a.dt == b.dt
    assert a.meta == b.meta
    assert a.names == b.names


# --------------------------------------------------------------------------- #
# construction and access
# --------------------------------------------------------------------------- #
def test_from_tasks_basic_access():
    ds, tasks = _make()
    assert len(ds) == 5
    assert ds.view_names == ["cartesian", "joint"]
    assert ds.default_view == "cartesian"
    assert ds.dtype == np.float32
    np.testing.assert_array_equal(ds.lengths, [t.n_steps for t in tasks])
    assert ds.lengths.dtype == np.int64
    trajs = ds.trajectories()
    assert [t.shape for t in trajs] == [(t.n_steps, 3) for t in tasks]
    np.testing.assert_allclose(trajs[2], tasks[2]["cartesian"].astype(np.float32))
    assert ds.meta["seed"] == 3 and ds.meta["settings"]["n"] == [1, 2]
    assert ds.names == [f"task{i}" for i in range(5)]
    t = ds[1]
    assert isinstance(t, Task)
    assert t["joint"].shape == (tasks[1].n_steps, 7)
    np.testing.assert_array_equal(t.boundaries, tasks[1].boundaries)
    assert t.labels == tasks[1].labels
    assert ds[-1].name == "task4"
    assert [x.name for x in ds] == ds.names
    with pytest.raises(IndexError):
        ds[5]
    with pytest.raises(KeyError, match="unknown view"):
        ds.trajectories("polar")


def test_trajectories_are_views_not_copies():
    ds, _ = _make()
    buf = ds.view_array("cartesian")
    for t in ds.trajectories("cartesian"):
        assert np.shares_memory(t, buf)
    assert np.shares_memory(ds[2]["joint"], ds.view_array("joint"))


def test_constructor_does_not_copy_float_buffers():
    X = np.zeros((10, 2), dtype=np.float32)
    ds = SegmentationDataset({"joint": X}, [0, 4, 10], [[2], []], None, None, None)
    assert ds.view_array("joint") is X
    assert ds.default_view == "joint"
    assert ds.labels == [["s0", "s1"], ["s0"]]
    assert ds.dof_names == {"joint": ["d0", "d1"]}


def test_from_trajectories_defaults_and_dtype():
    X = [np.ones((5, 2)), np.zeros((3, 2))]
    ds = SegmentationDataset.from_trajectories(X, [[2], []], [["a", "b"], ["c"]], dt=0.1)
    assert ds.view_names == ["cartesian"]
    assert ds.dtype == np.float64
    assert ds.labels == [["a", "b"], ["c"]]
    ds32 = SegmentationDataset.from_trajectories(X, dtype=np.float32, view="joint")
    assert ds32.dtype == np.float32
    assert [b.size for b in ds32.boundaries] == [0, 0]
    assert ds32.labels == [["s0"], ["s0"]]
    with pytest.raises(ValueError, match="wrap it in a list"):
        SegmentationDataset.from_trajectories(np.ones((5, 2)))


def test_slicing_and_index_arrays():
    ds, tasks = _make(n=6)
    sub = ds[1:4]
    assert len(sub) == 3
    assert sub.names == ["task1", "task2", "task3"]
    assert np.shares_memory(sub.view_array("cartesian"), ds.view_array("cartesian"))
    assert sub.offsets[0] == 0
    np.testing.assert_array_equal(sub.trajectories()[0], ds.trajectories()[1])
    for idx in ([4, 0, 4], np.array([5, 2]), np.array([True, False, True, False, False, True])):
        s = ds[idx]
        sel = np.arange(6)[np.asarray(idx)]
        assert s.names == [f"task{i}" for i in sel]
        for j, i in enumerate(sel):
            np.testing.assert_array_equal(s.trajectories("joint")[j], ds.trajectories("joint")[i])
            np.testing.assert_array_equal(s.boundaries[j], ds.boundaries[i])
            assert s.labels[j] == ds.labels[i]
    assert len(ds[::2]) == 3 and ds[::2].names == ["task0", "task2", "task4"]
    assert len(ds[3:1]) == 0
    assert len(ds[[]]) == 0
    assert ds[[]].summary()["n_tasks"] == 0


def test_boundaries_are_read_only():
    ds, _ = _make()
    b = ds.boundaries[2]
    with pytest.raises(ValueError):
        b[...] = 0


def test_concatenate_and_summary():
    a, _ = _make(n=3, seed=1)
    b, _ = _make(n=2, seed=2)
    c = SegmentationDataset.concatenate([a, b])
    assert len(c) == 5
    assert c.names == a.names + b.names
    np.testing.assert_array_equal(c.trajectories()[3], b.trajectories()[0])
    assert c.labels == a.labels + b.labels
    s = c.summary()
    assert s["n_tasks"] == 5
    assert s["n_steps"] == int(a.lengths.sum() + b.lengths.sum())
    assert s["views"] == {"cartesian": 3, "joint": 7}
    assert s["dt"] == 0.01
    assert sum(s["label_counts"].values()) == sum(len(x) for x in c.labels)
    assert s["boundaries_per_task"] == pytest.approx(sum(x.size for x in c.boundaries) / 5)
    json.dumps(s)
    other_dt = SegmentationDataset.from_trajectories([np.ones((4, 3))], dt=0.02)
    with pytest.raises(ValueError, match="views|dt"):
        SegmentationDataset.concatenate([a, other_dt])


# --------------------------------------------------------------------------- #
# validation
# --------------------------------------------------------------------------- #
def _one(boundaries=([3], []), labels=(["a", "b"], ["c"]), values=None, offsets=(0, 6, 10)):
    values = np.zeros((10, 2)) if values is None else values
    return SegmentationDataset(
        {"cartesian": values}, list(offsets), list(boundaries), list(labels), None, 0.01
    )


def test_validation_errors():
    _one()  # valid
    with pytest.raises(ValueError, match="sorted"):
        _one(boundaries=([4, 2], []), labels=(["a", "b", "c"], ["d"]))
    with pytest.raises(ValueError, match="interior"):
        _one(boundaries=([6], []))
    with pytest.raises(ValueError, match="interior"):
        _one(boundaries=([0], []))
    with pytest.raises(ValueError, match="len\\(boundaries\\[0\\]\\) \\+ 1"):
        _one(labels=(["a"], ["c"]))
    bad = np.zeros((10, 2))
    bad[7, 1] = np.nan
    with pytest.raises(ValueError, match="task 1 at step 1"):
        _one(values=bad)
    with pytest.raises(ValueError, match="offsets must start at 0"):
        _one(offsets=(1, 6, 10))
    with pytest.raises(ValueError, match="strictly increasing"):
        _one(offsets=(0, 6, 6))
    with pytest.raises(ValueError, match="rows"):
        _one(offsets=(0, 6, 9))
    with pytest.raises(ValueError, match="same rows|rows"):
        SegmentationDataset(
            {"cartesian": np.zeros((10, 3)), "joint": np.zeros((9, 7))},
            [0, 10],
            [[]],
            None,
            None,
            None,
        )
    with pytest.raises(ValueError, match="2 names but the view has 3"):
        SegmentationDataset({"c": np.zeros((4, 3))}, [0, 4], [[]], None, {"c": ["a", "b"]}, None)
    with pytest.raises(ValueError, match="dt"):
        SegmentationDataset({"c": np.zeros((4, 3))}, [0, 4], [[]], None, None, -1.0)
    with pytest.raises(ValueError, match="JSON"):
        SegmentationDataset(
            {"c": np.zeros((4, 3))}, [0, 4], [[]], None, None, None, {"f": object()}
        )


def test_from_tasks_mismatched_views():
    t0 = ({"cartesian": np.zeros((5, 3)), "joint": np.zeros((5, 7))}, [2], ["a", "b"])
    t1 = ({"cartesian": np.zeros((5, 3))}, [], ["a"])
    with pytest.raises(ValueError, match="views"):
        SegmentationDataset.from_tasks([t0, t1])
    t2 = ({"cartesian": np.zeros((5, 3)), "joint": np.zeros((4, 7))}, [], ["a"])
    with pytest.raises(ValueError, match="same number of steps"):
        SegmentationDataset.from_tasks([t2])
    t3 = ({"cartesian": np.zeros((5, 4)), "joint": np.zeros((5, 7))}, [], ["a"])
    with pytest.raises(ValueError, match="columns"):
        SegmentationDataset.from_tasks([t0, t3])


# --------------------------------------------------------------------------- #
# persistence
# --------------------------------------------------------------------------- #
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("compress", [False, True])
def test_save_load_round_trip(tmp_path, dtype, compress):
    ds, _ = _make(dtype=dtype)
    path = ds.save(tmp_path / "ds.npz", compress=compress)
    assert path == tmp_path / "ds.npz"
    back = SegmentationDataset.load(path)
    _assert_same(ds, back)
    assert back.dtype == dtype


def test_round_trip_without_dt_names_and_odd_labels(tmp_path):
    X = [np.arange(12.0).reshape(6, 2), np.ones((3, 2))]
    labels = [["réach ✓", ""], ['with, comma "quoted"']]
    ds = SegmentationDataset.from_trajectories(X, [[2], []], labels, view="joint")
    ds.save(tmp_path / "d.npz")
    back = SegmentationDataset.load(tmp_path / "d.npz")
    _assert_same(ds, back)
    assert back.dt is None and back.names is None


def test_file_is_pickle_free_and_tagged(tmp_path):
    ds, _ = _make()
    ds.save(tmp_path / "ds.npz")
    with np.load(tmp_path / "ds.npz", allow_pickle=False) as npz:
        arrays = {k: npz[k] for k in npz.files}
    assert str(arrays["format"]) == FORMAT_TAG
    assert int(arrays["schema_version"]) == SCHEMA_VERSION
    assert all(a.dtype != object for a in arrays.values())
    header = json.loads(arrays["header"].tobytes().decode())
    assert header["view_names"] == ["cartesian", "joint"]


def test_atomic_save_keeps_old_file_when_writing_fails(tmp_path, monkeypatch):
    old, _ = _make(n=2, seed=5)
    path = tmp_path / "ds.npz"
    old.save(path)
    before = path.read_bytes()

    def broken(fh, arrays, compress):
        fh.write(b"PK\x03\x04 partial garbage")
        raise OSError("disk full")

    monkeypatch.setattr(format_mod, "write_npz", broken)
    new, _ = _make(n=4, seed=6)
    with pytest.raises(OSError, match="disk full"):
        new.save(path)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds.npz"]  # no temp file left
    monkeypatch.undo()
    _assert_same(old, SegmentationDataset.load(path))


def test_atomic_save_new_path_leaves_nothing_on_failure(tmp_path, monkeypatch):
    def broken(fh, arrays, compress):
        fh.write(b"xx")
        raise KeyboardInterrupt

    monkeypatch.setattr(format_mod, "write_npz", broken)
    ds, _ = _make(n=2)
    with pytest.raises(KeyboardInterrupt):
        ds.save(tmp_path / "new.npz")
    assert list(tmp_path.iterdir()) == []


def test_load_truncated_file(tmp_path):
    ds, _ = _make(n=4)
    path = ds.save(tmp_path / "ds.npz")
    raw = path.read_bytes()
    for cut in (len(raw) // 2, len(raw) - 10, 30):
        bad = tmp_path / f"cut{cut}.npz"
        bad.write_bytes(raw[:cut])
        with pytest.raises(ValueError, match=str(bad.name)):
            SegmentationDataset.load(bad)


def test_load_corrupted_bytes(tmp_path):
    ds, _ = _make(n=4, dtype=np.float64)
    path = ds.save(tmp_path / "ds.npz")
    raw = bytearray(path.read_bytes())
    mid = len(raw) // 2
    raw[mid : mid + 64] = bytes(64)  # zero a block inside a member: CRC mismatch
    bad = tmp_path / "flipped.npz"
    bad.write_bytes(bytes(raw))
    with pytest.raises(ValueError, match="flipped.npz"):
        SegmentationDataset.load(bad)


def test_load_random_and_empty_bytes(tmp_path):
    rnd = tmp_path / "random.npz"
    rnd.write_bytes(np.random.default_rng(0).bytes(1000))
    with pytest.raises(ValueError, match="random.npz.*not a probseg SegmentationDataset"):
        SegmentationDataset.load(rnd)
    empty = tmp_path / "empty.npz"
    empty.write_bytes(b"")
    with pytest.raises(ValueError, match="empty.npz"):
        SegmentationDataset.load(empty)
    npy = tmp_path / "single.npy"
    np.save(npy, np.zeros(3))
    with pytest.raises(ValueError, match="not a probseg SegmentationDataset"):
        SegmentationDataset.load(npy)


def test_load_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.npz"):
        SegmentationDataset.load(tmp_path / "nope.npz")


def test_load_foreign_npz(tmp_path):
    path = tmp_path / "foreign.npz"
    np.savez(path, X=np.zeros((3, 2)), y=np.arange(3))
    with pytest.raises(ValueError, match="not a probseg SegmentationDataset"):
        SegmentationDataset.load(path)
    path2 = tmp_path / "tagged.npz"
    np.savez(path2, format=np.array("something.else"), schema_version=np.array(1))
    with pytest.raises(ValueError, match="not a probseg SegmentationDataset"):
        SegmentationDataset.load(path2)


def _rewrite(src, dst, **changes):
    with np.load(src, allow_pickle=False) as npz:
        arrays = {k: npz[k] for k in npz.files}
    arrays.update(changes)
    np.savez(dst, **arrays)


def test_load_wrong_schema_version(tmp_path):
    ds, _ = _make(n=2)
    src = ds.save(tmp_path / "ds.npz")
    dst = tmp_path / "v99.npz"
    _rewrite(src, dst, schema_version=np.array(99))
    with pytest.raises(ValueError, match=r"schema version 99.*schema version 1"):
        SegmentationDataset.load(dst)


def test_load_revalidates_content(tmp_path):
    ds = SegmentationDataset.from_trajectories(
        [np.zeros((6, 2)), np.zeros((4, 2))], [[3], [1, 2]], [["a", "b"], ["a", "b", "c"]]
    )
    src = ds.save(tmp_path / "ds.npz")
    out_of_range = tmp_path / "range.npz"
    _rewrite(src, out_of_range, boundaries=np.array([3, 1, 9], dtype=np.int64))
    with pytest.raises(ValueError, match=r"range.npz.*boundaries\[1\]"):
        SegmentationDataset.load(out_of_range)
    nan = tmp_path / "nan.npz"
    v = np.zeros((10, 2))
    v[2, 0] = np.nan
    _rewrite(src, nan, view_0=v)
    with pytest.raises(ValueError, match="nan.npz.*finite"):
        SegmentationDataset.load(nan)
    short = tmp_path / "short.npz"
    _rewrite(src, short, view_0=np.zeros((9, 2)))
    with pytest.raises(ValueError, match="short.npz.*rows"):
        SegmentationDataset.load(short)
    codes = tmp_path / "codes.npz"
    _rewrite(src, codes, label_codes=np.array([0, 1, 0, 1, 7], dtype=np.int32))
    with pytest.raises(ValueError, match="codes.npz.*label_codes"):
        SegmentationDataset.load(codes)
    with zipfile.ZipFile(src) as z:
        assert not any(n.endswith(".pkl") for n in z.namelist())


def test_large_float32_dataset_is_not_copied_needlessly():
    # 2,000 tasks x 600 steps x 10 columns: the constructor keeps the buffer,
    # slices share it, and trajectories() are views.
    n, T, D = 2000, 600, 10
    buf = np.zeros((n * T, D), dtype=np.float32)
    offsets = np.arange(0, n * T + 1, T, dtype=np.int64)
    ds = SegmentationDataset({"cartesian": buf}, offsets, [np.array([300])] * n, None, None, 0.01)
    assert ds.view_array() is buf
    assert np.shares_memory(ds[100:200].view_array(), buf)
    assert all(np.shares_memory(t, buf) for t in ds.trajectories()[:10])


# --------------------------------------------------------------------------- save paths
def test_save_creates_missing_parent_folders(tmp_path):
    ds, _ = _make(n=3)
    path = ds.save(tmp_path / "missing_dir" / "deeper" / "x.npz")
    assert path == tmp_path / "missing_dir" / "deeper" / "x.npz"
    _assert_same(ds, SegmentationDataset.load(path))


def test_save_refuses_unwritable_paths_naming_them(tmp_path):
    ds, _ = _make(n=2)
    (tmp_path / "plain").write_text("a file, not a folder")
    target = tmp_path / "plain" / "x.npz"
    with pytest.raises(NotADirectoryError, match=r"plain/x\.npz.*plain is a file"):
        ds.save(target)
    (tmp_path / "folder.npz").mkdir()
    with pytest.raises(IsADirectoryError, match=r"folder\.npz: is a folder"):
        ds.save(tmp_path / "folder.npz")
    # the message names the user's path, never a hidden temporary file
    for bad in (target, tmp_path / "folder.npz"):
        with pytest.raises(OSError) as info:
            ds.save(bad)
        assert ".tmp" not in str(info.value) and str(bad) in str(info.value)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["folder.npz", "plain"]
    assert list((tmp_path / "folder.npz").iterdir()) == []


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write into read-only folders")
def test_save_into_a_read_only_folder_names_the_path(tmp_path):
    ds, _ = _make(n=2)
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        with pytest.raises(PermissionError, match=r"ro/x\.npz"):
            ds.save(ro / "x.npz")
    finally:
        ro.chmod(0o700)


# --------------------------------------------------------------------------- load errors
def test_load_errors_name_the_file_and_never_suggest_pickle(tmp_path):
    rnd = tmp_path / "random.npz"
    rnd.write_bytes(np.random.default_rng(1).bytes(4096))
    with pytest.raises(ValueError, match=r"random\.npz: not a probseg SegmentationDataset") as info:
        SegmentationDataset.load(rnd)
    assert "corrupt or foreign" in str(info.value) and "pickle" not in str(info.value)
    # an archive with a pickled object array (numpy would advise allow_pickle)
    obj = tmp_path / "objects.npz"
    np.savez(obj, format=np.array(FORMAT_TAG), header=np.array([{"a": 1}], dtype=object))
    with pytest.raises(
        ValueError, match=r"objects\.npz: not a probseg SegmentationDataset"
    ) as info:
        SegmentationDataset.load(obj)
    assert "allow_pickle" not in str(info.value)
    # a missing file is a FileNotFoundError naming it; a folder is refused as well
    with pytest.raises(FileNotFoundError, match=r"nope\.npz"):
        SegmentationDataset.load(tmp_path / "sub" / "nope.npz")
    with pytest.raises(IsADirectoryError, match=str(tmp_path.name)):
        SegmentationDataset.load(tmp_path)
