"""Tests of probseg.recordings: the labelled-recordings folder format."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from probseg.data import SegmentationDataset
from probseg.recordings import (
    Recording,
    RecordingSet,
    load_recordings,
    read_segments,
    save_recordings,
    segments_from_boundaries,
    write_segments,
)

REPO_ROOT = Path(__file__).resolve().parents[1]


def _write_folder(root: Path, meta: dict, recs: dict[str, tuple[np.ndarray, list]]) -> Path:
    """Write a folder by hand (independently of save_recordings)."""
    root.mkdir(parents=True, exist_ok=True)
    (root / "meta.json").write_text(json.dumps(meta))
    for name, (data, segments) in recs.items():
        lines = [",".join(meta["dof_names"])]
        lines += [",".join(repr(float(v)) for v in row) for row in data]
        (root / f"{name}.csv").write_text("\n".join(lines) + "\n")
        (root / f"{name}.segments.json").write_text(
            json.dumps([{"start": s, "end": e, "label": lab} for s, e, lab in segments])
        )
    return root


def _small_folder(root: Path) -> Path:
    rng = np.random.default_rng(0)
    meta = {
        "dt": 0.01,
        "space": "cartesian",
        "dof_names": ["x", "y", "z"],
        "source": "unit test",
        "licence": "CC0",
        "robot": None,
        "recordings": {
            "subj1_run1": {"group": "subject1", "dt": 0.02},
            "subj1_run2": {"group": "subject1"},
            "subj2_run1": {"group": "subject2"},
        },
    }
    recs = {
        "subj1_run1": (rng.normal(size=(20, 3)), [(0, 8, "reach"), (8, 20, "place")]),
        "subj1_run2": (rng.normal(size=(15, 3)), [(0, 15, "reach")]),
        "subj2_run1": (
            rng.normal(size=(30, 3)),
            [(0, 10, "reach"), (10, 12, "reach"), (12, 30, "place")],
        ),
    }
    return _write_folder(root, meta, recs)


def test_load_small_folder(tmp_path):
    folder = _small_folder(tmp_path / "recs")
    rs = load_recordings(folder)
    assert isinstance(rs, RecordingSet)
    assert rs.names == ["subj1_run1", "subj1_run2", "subj2_run1"]
    assert rs.dt == 0.01 and rs.space == "cartesian" and rs.dof_names == ["x", "y", "z"]
    assert rs.source == "unit test" and rs.licence == "CC0" and rs.robot is None
    assert rs.path == folder
    r0, r1, r2 = rs
    assert r0.dt == 0.02  # per-recording override
    assert r1.dt == 0.01 and r2.dt == 0.01  # the folder's
    assert r0.data.shape == (20, 3) and r0.data.dtype == np.float64
    np.testing.assert_array_equal(r0.boundaries, [8])
    assert r0.labels == ["reach", "place"]
    assert r1.boundaries.size == 0 and r1.labels == ["reach"]
    # adjacent segments with the same label: the start still counts as a boundary
    np.testing.assert_array_equal(r2.boundaries, [10, 12])
    assert r2.labels == ["reach", "reach", "place"]
    assert rs.groups() == ["subject1", "subject1", "subject2"]
    assert rs["subj2_run1"] is r2


def test_folds_hold_out_whole_groups(tmp_path):
    rs = load_recordings(_small_folder(tmp_path / "recs"))
    folds = rs.folds()
    assert len(folds) == 2
    tested = np.concatenate([test for _, test in folds])
    assert sorted(tested.tolist()) == [0, 1, 2]  # every recording tested once
    groups = rs.groups()
    for train, test in folds:
        assert set(train.tolist()).isdisjoint(test.tolist())
        assert sorted(train.tolist() + test.tolist()) == [0, 1, 2]
        assert {groups[i] for i in test}.isdisjoint({groups[i] for i in train})
    np.testing.assert_array_equal(folds[0][1], [0, 1])


def test_folds_without_groups_leave_one_out(tmp_path):
    rng = np.random.default_rng(1)
    meta = {"dt": None, "space": "joint", "dof_names": ["q1", "q2"]}
    recs = {f"r{i}": (rng.normal(size=(6, 2)), [(0, 3, "a"), (3, 6, "b")]) for i in range(4)}
    rs = load_recordings(_write_folder(tmp_path / "f", meta, recs))
    assert rs.dt is None and all(r.dt is None for r in rs)
    folds = rs.folds()
    assert len(folds) == 4
    assert [t.tolist() for _, t in folds] == [[0], [1], [2], [3]]


def test_group_by_regex(tmp_path):
    rs = load_recordings(_small_folder(tmp_path / "recs"))
    # capture group: the subject
    assert rs.groups(r"(subj\d+)_") == ["subj1", "subj1", "subj2"]
    # no capture group: the whole match
    assert rs.groups(r"run\d") == ["run1", "run2", "run1"]
    folds = rs.folds(r"run\d")
    assert [t.tolist() for _, t in folds] == [[0, 2], [1]]
    with pytest.raises(ValueError, match="does not match"):
        rs.groups(r"^nomatch")
    with pytest.raises(ValueError, match="regular expression"):
        rs.groups(r"(unclosed")
    single = rs.subset([0, 1])
    with pytest.raises(ValueError, match="at least two groups"):
        single.folds()


def test_to_dataset(tmp_path):
    rs = load_recordings(_small_folder(tmp_path / "recs"))
    ds = rs.to_dataset()
    assert isinstance(ds, SegmentationDataset)
    assert len(ds) == 3 and ds.view_names == ["cartesian"]
    assert ds.dt == 0.01
    assert ds.dof_names == {"cartesian": ["x", "y", "z"]}
    assert ds.names == rs.names
    np.testing.assert_array_equal(ds.trajectories()[2], rs[2].data)
    np.testing.assert_array_equal(ds.boundaries[2], [10, 12])
    assert ds.labels[0] == ["reach", "place"]
    assert ds.meta["dt_per_recording"] is True
    assert ds.meta["recordings"]["subj1_run1"] == {"dt": 0.02, "group": "subject1"}
    assert ds.meta["source"] == "unit test"
    ds.save(tmp_path / "ds.npz")
    assert SegmentationDataset.load(tmp_path / "ds.npz").meta == ds.meta
    assert rs.to_dataset(view="task_space").view_names == ["task_space"]


def test_write_segments_round_trip(tmp_path):
    path = write_segments(tmp_path / "run_01", [4, 9], ["a", "b", "a"], n_steps=12)
    assert path == tmp_path / "run_01.segments.json"
    assert read_segments(path, 12) == [(0, 4, "a"), (4, 9, "b"), (9, 12, "a")]
    entries = json.loads(path.read_text())
    assert entries[1] == {"start": 4, "end": 9, "label": "b"}
    # default labels, explicit file name
    p2 = write_segments(tmp_path / "x.segments.json", np.array([2]), n_steps=5)
    assert read_segments(p2) == [(0, 2, "s0"), (2, 5, "s1")]
    # n_steps counted from the sibling CSV
    (tmp_path / "run_02.csv").write_text("x,y\n1,2\n3,4\n5,6\n")
    p3 = write_segments(tmp_path / "run_02.csv", [1])
    assert read_segments(p3, 3) == [(0, 1, "s0"), (1, 3, "s1")]
    with pytest.raises(ValueError, match="n_steps"):
        write_segments(tmp_path / "orphan", [1])
    with pytest.raises(ValueError, match="interior"):
        write_segments(tmp_path / "run_03", [12], n_steps=12)
    with pytest.raises(ValueError, match="labels"):
        write_segments(tmp_path / "run_03", [3], ["only one"], n_steps=12)
    assert not (tmp_path / "run_03.segments.json").exists()


def test_save_recordings_round_trip(tmp_path):
    rs = load_recordings(_small_folder(tmp_path / "recs"))
    out = save_recordings(tmp_path / "copy", rs)
    back = load_recordings(out)
    assert back.names == rs.names
    assert back.dt == rs.dt and back.space == rs.space and back.dof_names == rs.dof_names
    assert back.source == rs.source and back.licence == rs.licence
    for a, b in zip(rs, back, strict=True):
        np.testing.assert_array_equal(a.data, b.data)  # exact float round trip
        assert a.segments == b.segments and a.dt == b.dt and a.group == b.group
    meta = json.loads((out / "meta.json").read_text())
    assert meta["recordings"]["subj1_run1"] == {"dt": 0.02, "group": "subject1"}
    assert "dt" not in meta["recordings"]["subj1_run2"]
    # a second save into the same folder needs overwrite=True
    with pytest.raises(ValueError, match="overwrite"):
        save_recordings(out, rs)
    save_recordings(out, rs, overwrite=True)
    # stale recordings would be loaded back: refused, never deleted
    with pytest.raises(ValueError, match="not in the new set"):
        save_recordings(out, rs.subset([0]), overwrite=True)
    assert (out / "subj2_run1.csv").exists()


def test_save_list_of_recordings(tmp_path):
    rng = np.random.default_rng(2)
    recs = [
        Recording.from_boundaries("a", rng.normal(size=(10, 2)), [5], ["p", "q"], dt=0.1),
        Recording.from_boundaries("b", rng.normal(size=(7, 2)), [], None, dt=0.1, group="g"),
    ]
    with pytest.raises(ValueError, match="dof_names"):
        save_recordings(tmp_path / "f", recs)
    out = save_recordings(tmp_path / "f", recs, dof_names=["u", "v"], space="joint")
    back = load_recordings(out)
    assert back.dt == 0.1 and back.space == "joint" and back.dof_names == ["u", "v"]
    assert back["b"].labels == ["s0"] and back["b"].group == "g"
    assert back.groups() == ["a", "g"]
    recs[1].dt = 0.2
    with pytest.raises(ValueError, match="different dt"):
        save_recordings(tmp_path / "g", recs, dof_names=["u", "v"])


# --------------------------------------------------------------------------- #
# errors
# --------------------------------------------------------------------------- #
def test_absent_path(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_recordings(tmp_path / "nowhere")


def test_missing_meta_json(tmp_path):
    (tmp_path / "f").mkdir()
    (tmp_path / "f" / "a.csv").write_text("x\n1\n")
    with pytest.raises(ValueError, match="not a labelled-recordings folder"):
        load_recordings(tmp_path / "f")


def _meta3():
    return {"dt": 0.01, "space": "cartesian", "dof_names": ["x", "y", "z"]}


def test_csv_header_mismatch(tmp_path):
    folder = _write_folder(tmp_path / "f", _meta3(), {"a": (np.zeros((4, 3)), [(0, 4, "p")])})
    (folder / "a.csv").write_text("x,y\n1,2\n1,2\n1,2\n1,2\n")
    with pytest.raises(ValueError, match=r"a\.csv.*2 column.*dof_names"):
        load_recordings(folder)


def test_recordings_with_different_column_counts(tmp_path):
    folder = _write_folder(
        tmp_path / "f",
        _meta3(),
        {"a": (np.zeros((4, 3)), [(0, 4, "p")]), "b": (np.zeros((4, 3)), [(0, 4, "p")])},
    )
    (folder / "b.csv").write_text("x,y,z,w\n" + "1,2,3,4\n" * 4)
    with pytest.raises(ValueError, match=r"b\.csv.*4 column"):
        load_recordings(folder)
    (folder / "b.csv").write_text("x,y,z\n1,2,3\n1,2\n1,2,3\n1,2,3\n")
    with pytest.raises(ValueError, match=r"b\.csv"):
        load_recordings(folder)


def test_nan_in_csv_names_file_and_row(tmp_path):
    data = np.zeros((6, 3))
    data[3, 1] = np.nan
    folder = _write_folder(tmp_path / "f", _meta3(), {"run": (data, [(0, 6, "p")])})
    with pytest.raises(ValueError, match=r"run\.csv.*sample 3 \(line 5.*'y'"):
        load_recordings(folder)


@pytest.mark.parametrize(
    ("segments", "match"),
    [
        ([(0, 6, "a"), (4, 10, "b")], "overlap"),
        ([(0, 4, "a"), (6, 10, "b")], "gap"),
        ([(4, 10, "b"), (0, 4, "a")], "start at 0"),
        ([(0, 5, "a"), (5, 10, "b"), (2, 3, "c")], "not sorted"),
        ([(0, 4, "a"), (4, 8, "b")], "covers?|cover every sample"),
        ([(0, 4, "a"), (4, 12, "b")], "beyond"),
        ([(0, 4, "a"), (4, 4, "b"), (4, 10, "c")], "empty"),
    ],
)
def test_bad_segments(tmp_path, segments, match):
    folder = _write_folder(tmp_path / "f", _meta3(), {"r": (np.zeros((10, 3)), segments)})
    with pytest.raises(ValueError, match=match):
        load_recordings(folder)


def test_labels_missing(tmp_path):
    folder = _write_folder(tmp_path / "f", _meta3(), {"r": (np.zeros((10, 3)), [(0, 10, "a")])})
    (folder / "r.segments.json").write_text(json.dumps([{"start": 0, "end": 10}]))
    with pytest.raises(ValueError, match=r"r\.segments\.json.*label"):
        load_recordings(folder)
    (folder / "r.segments.json").write_text(json.dumps([{"start": 0, "end": 10, "label": ""}]))
    with pytest.raises(ValueError, match="no label"):
        load_recordings(folder)
    (folder / "r.segments.json").unlink()
    with pytest.raises(ValueError, match=r"labels missing.*r\.segments\.json"):
        load_recordings(folder)


def test_bad_meta(tmp_path):
    folder = _write_folder(tmp_path / "f", _meta3(), {"r": (np.zeros((4, 3)), [(0, 4, "a")])})
    meta = _meta3()
    del meta["dt"]
    (folder / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="lacks 'dt'"):
        load_recordings(folder)
    meta = _meta3() | {"recordings": {"ghost": {"group": "g"}}}
    (folder / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="ghost"):
        load_recordings(folder)
    meta = _meta3() | {"recordings": {"r": {"grp": "g"}}}
    (folder / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="unknown keys"):
        load_recordings(folder)
    meta = _meta3() | {"recordings": {"r": {"dt": -1}}}
    (folder / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="dt"):
        load_recordings(folder)
    (folder / "meta.json").write_text("{not json")
    with pytest.raises(ValueError, match="meta.json.*JSON"):
        load_recordings(folder)


def test_recording_validation():
    with pytest.raises(ValueError, match="overlap"):
        Recording("r", np.zeros((10, 2)), [(0, 6, "a"), (5, 10, "b")])
    with pytest.raises(ValueError, match="finite"):
        Recording("r", np.full((3, 2), np.nan), [(0, 3, "a")])
    with pytest.raises(ValueError, match="file name"):
        Recording("a/b", np.zeros((3, 2)), [(0, 3, "a")])
    with pytest.raises(ValueError, match="same number of columns"):
        RecordingSet(
            [
                Recording("a", np.zeros((3, 2)), [(0, 3, "a")]),
                Recording("b", np.zeros((3, 3)), [(0, 3, "a")]),
            ]
        )
    assert segments_from_boundaries([2, 5], 8, ["a", "b", "c"]) == [
        (0, 2, "a"),
        (2, 5, "b"),
        (5, 8, "c"),
    ]


# --------------------------------------------------------------------------- #
# the real example folders (optional; the suite never needs them)
# --------------------------------------------------------------------------- #
def _kuka_root() -> Path | None:
    candidates = []
    if os.environ.get("PROBSEG_SHARED_DATA"):
        base = Path(os.environ["PROBSEG_SHARED_DATA"])
        candidates += [base / "kuka_recordings", base]
    candidates.append(REPO_ROOT.parent / "shared" / "data" / "kuka_recordings")
    for c in candidates:
        if (c / "wiping" / "meta.json").is_file() and (c / "grating" / "meta.json").is_file():
            return c
    return None


@pytest.mark.skipif(_kuka_root() is None, reason="shared kuka_recordings folder not available")
def test_real_kuka_recordings():
    root = _kuka_root()
    wiping = load_recordings(root / "wiping")
    assert len(wiping) == 4
    assert wiping.dof_names == ["x", "y", "z"]
    assert all(0.0098 <= r.dt <= 0.0126 for r in wiping)
    assert any(r.dt != wiping.dt for r in wiping)
    assert min(e - s for r in wiping for s, e, _ in r.segments) == 7  # the short last phase
    assert len(wiping.folds()) == 4
    ds = wiping.to_dataset()
    assert ds.dt == wiping.dt and ds.meta["dt_per_recording"] is True
    grating = load_recordings(root / "grating")
    assert len(grating) == 12
    assert grating.dt is None
    assert len(set(grating.groups())) == 3
    folds = grating.folds()
    assert len(folds) == 3 and all(t.size == 4 for _, t in folds)
    assert all(len(r.labels) == 3 for r in grating)


def test_resample_recordings_brings_every_recording_to_the_folder_rate():
    import probseg.cli
    from probseg.recordings import resample_recordings

    t_fast = np.arange(0, 2.0, 0.01)
    t_slow = np.arange(0, 2.0, 0.02)
    fast = Recording.from_boundaries(
        "fast", np.stack([t_fast, t_fast**2, 0 * t_fast], 1), [100], ["a", "b"], group="g0"
    )
    slow = Recording.from_boundaries(
        "slow",
        np.stack([t_slow, t_slow**2, 0 * t_slow], 1),
        [50],
        ["a", "b"],
        dt=0.02,
        group="g1",
    )
    rs = RecordingSet([fast, slow], 0.01, "cartesian", ["x", "y", "z"])
    out = resample_recordings(rs)
    assert probseg.cli.resample_recordings is resample_recordings  # still importable there
    assert [r.name for r in out] == ["fast", "slow"] and out.dt == 0.01
    np.testing.assert_array_equal(out.recordings[0].data, fast.data)
    got = out.recordings[1]
    assert got.dt is None and got.group == "g1" and got.labels == ["a", "b"]
    # linear resampling of the slow recording onto the 0.01 s grid: 99 * 2 + 1 samples
    assert len(got.data) == 2 * (len(t_slow) - 1) + 1
    np.testing.assert_allclose(got.data[:, 0], np.arange(len(got.data)) * 0.01, atol=1e-12)
    assert got.boundaries.tolist() == [100]  # sample 50 at 0.02 s is sample 100 at 0.01 s
    sub = resample_recordings(rs, [1])
    assert [r.name for r in sub] == ["slow"]


# --------------------------------------------------------------------------- #
# writers create parent folders, and refuse unwritable paths naming them
# --------------------------------------------------------------------------- #
def test_writers_create_missing_parent_folders(tmp_path):
    path = write_segments(tmp_path / "a" / "b" / "run_01", [4], ["p", "q"], n_steps=10)
    assert path == tmp_path / "a" / "b" / "run_01.segments.json"
    assert read_segments(path, 10) == [(0, 4, "p"), (4, 10, "q")]
    rs = load_recordings(_small_folder(tmp_path / "recs"))
    out = save_recordings(tmp_path / "x" / "y" / "copy", rs)
    assert load_recordings(out).names == rs.names


def test_writers_refuse_a_path_below_a_file(tmp_path):
    (tmp_path / "plain").write_text("not a folder")
    with pytest.raises(NotADirectoryError, match="plain"):
        write_segments(tmp_path / "plain" / "run_01", [4], n_steps=10)
    rs = load_recordings(_small_folder(tmp_path / "recs"))
    with pytest.raises(NotADirectoryError, match=r"plain.*is a file, not a folder"):
        save_recordings(tmp_path / "plain" / "sub" / "copy", rs)
    (tmp_path / "d" / "run_02.segments.json").mkdir(parents=True)
    with pytest.raises(IsADirectoryError, match="run_02.segments.json"):
        write_segments(tmp_path / "d" / "run_02", [4], n_steps=10)
    leftovers = [p.name for p in (tmp_path / "d").iterdir()]
    assert leftovers == ["run_02.segments.json"]  # no temporary file left behind
