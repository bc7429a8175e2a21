"""``python -m probseg fit`` and ``python -m probseg segment`` end to end."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from probseg.cli import main
from probseg.data import SegmentationDataset
from probseg.recordings import Recording, load_recordings, read_segments, save_recordings
from probseg.segmenters.base import Segmenter
from probseg.stitch import StitchConfig, stitch


@pytest.fixture(scope="module")
def data(toy_library, tmp_path_factory):
    """A training set, a recordings folder (one recording with its own dt) and a zvc model."""
    root = tmp_path_factory.mktemp("cli_segment")
    cfg = StitchConfig(regime="rest", n_primitives=(3, 4))
    train = stitch(toy_library, 12, seed=1, config=cfg, dtype=np.float64)
    train.save(root / "train.npz")
    test = stitch(toy_library, 3, seed=2, config=cfg, dtype=np.float64)
    recs = [
        Recording.from_boundaries(
            f"run_{i}", t["cartesian"], t.boundaries, t.labels, 0.0125 if i == 1 else None
        )
        for i, t in enumerate(test)
    ]
    save_recordings(root / "recs", recs, dt=0.01, dof_names=["x", "y", "z"])
    model = root / "zvc.npz"
    assert main(["fit", "--segmenter", "zvc", "--data", str(root / "train.npz"),
                 "--out", str(model)]) == 0  # fmt: skip
    return root, test, model


def test_fit_writes_a_model(data, capsys, tmp_path):
    root, _, _ = data
    out = tmp_path / "m.npz"
    args = ["fit", "--segmenter", "zvc", "--data", str(root / "train.npz"), "--out", str(out)]
    assert main(args + ["--param", "smooth_s=0.05", "--param", "mode=speed"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["segmenter"] == "baselines.zvc:ZeroVelocitySegmenter" and info["dt"] == 0.01
    assert info["params"]["smooth_s"] == 0.05 and info["params"]["mode"] == "speed"
    seg = Segmenter.load(out)
    assert seg.smooth_s == 0.05 and seg.dt_ == 0.01 and seg.n_dofs_ == 3
    # from a recordings folder too (its recordings resampled to the folder's dt)
    assert main(["fit", "--segmenter", "uniform", "--data", str(root / "recs"), "--out",
                 str(tmp_path / "u.npz"), "--param", "fit_rate=data"]) == 0  # fmt: skip
    assert "3 recordings" in json.loads(capsys.readouterr().out)["data"]
    assert Segmenter.load(tmp_path / "u.npz").dt_ == 0.01
    # by default at the scale of the movement: a whole multiple of the folder's dt
    assert main(["fit", "--segmenter", "uniform", "--data", str(root / "recs"), "--out",
                 str(tmp_path / "m.npz")]) == 0  # fmt: skip
    capsys.readouterr()
    k = Segmenter.load(tmp_path / "m.npz").dt_ / 0.01
    assert k >= 1 and abs(k - round(k)) < 1e-9


@pytest.mark.filterwarnings("ignore:label .* left out of the library")
def test_fit_on_a_recordings_folder_runs_the_recordings_pipeline(data, capsys, tmp_path):
    root, _, _ = data
    out = tmp_path / "nn.npz"
    args = ["fit", "--segmenter", "neural", "--data", str(root / "recs"), "--out", str(out)]
    args += ["--stitched-n", "6", "--param", "width=8", "--param", "depth=2"]
    args += ["--param", "epochs=1", "--param", "finetune_epochs=1", "--param", "threads=1"]
    assert main(args) == 0
    info = json.loads(capsys.readouterr().out)
    assert "fit_recordings" in info["data"]
    seg = Segmenter.load(out)
    # trained on stitched tasks (its synthetic validation F), decoding under the
    # recordings' label sequences
    assert 0.0 <= seg.synthetic_val_f_ <= 1.0 and seg.grammar_ is not None
    assert seg.features_ == "periodic" and seg.dt_ == 0.01
    bad = ["fit", "--segmenter", "zvc", "--data", str(root / "train.npz"), "--out", str(out)]
    assert main(bad + ["--stitched-n", "5"]) == 2
    assert "--stitched-n applies to a recordings folder" in capsys.readouterr().err


def test_segment_recordings_folder_round_trip(data, tmp_path, capsys):
    root, test, model = data
    out = tmp_path / "pred"
    assert main(["segment", "--model", str(model), str(root / "recs"), "--out", str(out)]) == 0
    info = json.loads(capsys.readouterr().out)
    assert [o["name"] for o in info["outputs"]] == ["run_0", "run_1", "run_2"]
    # the output is a recordings folder again: same data, predicted segments
    pred = load_recordings(out)
    orig = load_recordings(root / "recs")
    assert pred.names == orig.names and pred.dt == orig.dt
    seg = Segmenter.load(model)
    for p, o in zip(pred, orig, strict=True):
        np.testing.assert_array_equal(p.data, o.data)
        assert p.dt == o.dt  # the per-recording dt survives
        expect = seg.predict([o.data], dt=orig.dt_of(o))[0]
        np.testing.assert_array_equal(p.boundaries, expect)
        assert p.labels == [f"s{k}" for k in range(len(expect) + 1)]  # zvc names no primitives
    # the easy sample: zvc finds the stops
    from probseg.metrics import f_score

    truth = [o.boundaries for o in orig]
    assert f_score(truth, [p.boundaries for p in pred], margin=10).f > 0.8
    # writing again needs --overwrite; the input folder itself is refused
    args = ["segment", "--model", str(model), str(root / "recs"), "--out", str(out)]
    assert main(args) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert main(args + ["--overwrite"]) == 0
    assert main(["segment", "--model", str(model), str(root / "recs"), "--out",
                 str(root / "recs")]) == 2  # fmt: skip
    assert "ground-truth" in capsys.readouterr().err
    # files of other recordings in the output folder would not load back
    stale = tmp_path / "stale"
    stale.mkdir()
    (stale / "other.csv").write_text("x,y,z\n0,0,0\n")
    assert main(["segment", "--model", str(model), str(root / "recs"), "--out", str(stale)]) == 2
    assert "other.csv" in capsys.readouterr().err and not (stale / "meta.json").exists()
    # default output folder: FOLDER-segmented beside the input
    assert main(["segment", "--model", str(model), str(root / "recs")]) == 0
    assert load_recordings(root / "recs-segmented").names == orig.names


def test_segment_single_files(data, tmp_path, capsys):
    _, test, model = data
    seg = Segmenter.load(model)
    x = np.asarray(test[0]["cartesian"], dtype=np.float64)
    expect = seg.predict([x])[0]
    csv_path = tmp_path / "one.csv"
    lines = ["x,y,z"] + [",".join(repr(v) for v in row) for row in x.tolist()]
    csv_path.write_text("\n".join(lines) + "\n")
    assert main(["segment", "--model", str(model), str(csv_path)]) == 0
    segs = read_segments(tmp_path / "one.segments.json", n_steps=len(x))
    np.testing.assert_array_equal([s for s, _, _ in segs[1:]], expect)
    assert json.loads(capsys.readouterr().out)["outputs"][0]["dt"] == 0.01  # the model's
    # an existing segments file is not replaced silently
    assert main(["segment", "--model", str(model), str(csv_path)]) == 2
    assert "exists" in capsys.readouterr().err
    # .npy and .npz, into --out
    np.save(tmp_path / "two.npy", x)
    np.savez(tmp_path / "three.npz", data=x)
    for name in ("two.npy", "three.npz"):
        assert main(["segment", "--model", str(model), str(tmp_path / name), "--out",
                     str(tmp_path / "o")]) == 0  # fmt: skip
        stem = name.split(".")[0]
        got = read_segments(tmp_path / "o" / f"{stem}.segments.json", n_steps=len(x))
        np.testing.assert_array_equal([s for s, _, _ in got[1:]], expect)
    # --dt: the same movement at twice the rate gives indices twice as large
    fine = np.stack(
        [np.interp(np.arange(2 * len(x) - 1) / 2, np.arange(len(x)), c) for c in x.T], 1
    )
    np.save(tmp_path / "fine.npy", fine)
    assert main(["segment", "--model", str(model), str(tmp_path / "fine.npy"), "--dt", "0.005",
                 "--out", str(tmp_path / "o")]) == 0  # fmt: skip
    got = read_segments(tmp_path / "o" / "fine.segments.json", n_steps=len(fine))
    np.testing.assert_allclose([s for s, _, _ in got[1:]], 2 * expect, atol=2)


def test_segment_a_data_set(data, tmp_path):
    root, test, model = data
    test.save(tmp_path / "test.npz")
    assert main(["segment", "--model", str(model), str(tmp_path / "test.npz")]) == 0
    pred = SegmentationDataset.load(tmp_path / "test.segmented.npz")
    seg = Segmenter.load(model)
    assert len(pred) == len(test) and pred.dt == test.dt
    for a, b in zip(pred.boundaries, seg.predict(test), strict=True):
        np.testing.assert_array_equal(a, b)


def test_segment_writes_predicted_labels(data, tmp_path, monkeypatch, capsys):
    root, _, _ = data
    (tmp_path / "cli_label_spy.py").write_text(
        textwrap.dedent(
            """
            import numpy as np
            from probseg.segmenters.base import Segmenter

            class Thirds(Segmenter):
                has_labels = True

                def __init__(self):
                    pass

                def _fit(self, X, boundaries, labels, dt):
                    self.names_ = sorted({s for lab in labels for s in lab})

                def _predict(self, X, dt):
                    return [np.array([len(x) // 3, 2 * len(x) // 3]) for x in X]

                def _predict_labels(self, X, dt):
                    return [self.names_[:3] for _ in X]
            """
        )
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    model = tmp_path / "thirds.npz"
    assert main(["fit", "--segmenter", "cli_label_spy:Thirds", "--data", str(root / "train.npz"),
                 "--out", str(model)]) == 0  # fmt: skip
    args = ["segment", "--model", str(model), str(root / "recs"), "--out", str(tmp_path / "p")]
    # not registered: loading needs the class named
    assert main(args) == 2
    assert "not a registered segmenter" in capsys.readouterr().err
    assert main(args + ["--class", "cli_label_spy:Thirds"]) == 0
    for rec in load_recordings(tmp_path / "p"):
        assert rec.labels == ["ab", "ba", "bc"]


def test_segment_clear_errors(data, tmp_path, capsys):
    root, _, model = data
    assert main(["segment", "--model", str(tmp_path / "no.npz"), str(root / "recs")]) == 2
    assert "no such file" in capsys.readouterr().err
    assert main(["segment", "--model", str(model), str(tmp_path / "nothing.csv")]) == 2
    assert "no such file or folder" in capsys.readouterr().err
    (tmp_path / "x.txt").write_text("1,2,3\n")
    assert main(["segment", "--model", str(model), str(tmp_path / "x.txt")]) == 2
    assert "unknown input type" in capsys.readouterr().err
    # a trajectory with another DoF count than the model's
    np.save(tmp_path / "two_dofs.npy", np.zeros((50, 2)))
    assert main(["segment", "--model", str(model), str(tmp_path / "two_dofs.npy")]) == 2
    err = capsys.readouterr().err
    assert "3 DoFs" in err and "two_dofs.npy" in err
    # a data set is not a model
    assert main(["segment", "--model", str(root / "train.npz"), str(root / "recs")]) == 2
    assert "not a saved segmenter" in capsys.readouterr().err
    # fit errors
    assert main(["fit", "--segmenter", "nope", "--data", str(root / "train.npz"), "--out",
                 str(tmp_path / "m.npz")]) == 2  # fmt: skip
    assert "unknown segmenter 'nope'" in capsys.readouterr().err
    assert main(["fit", "--segmenter", "zvc", "--data", str(root / "train.npz"), "--out",
                 str(tmp_path / "m.npz"), "--param", "nothing"]) == 2  # fmt: skip
    assert "KEY=VALUE" in capsys.readouterr().err
    assert main(["fit", "--segmenter", "zvc", "--data", str(tmp_path / "none.npz"), "--out",
                 str(tmp_path / "m.npz")]) == 2  # fmt: skip
    assert "no such file" in capsys.readouterr().err


def test_python_dash_m_segment(data, tmp_path):
    root, _, model = data
    proc = subprocess.run(
        [sys.executable, "-m", "probseg", "segment", "--model", str(model), str(root / "recs"),
         "--out", str(tmp_path / "p")],
        capture_output=True,
        text=True,
        timeout=120,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert len(json.loads(proc.stdout)["outputs"]) == 3


def test_segment_a_csv_of_the_wrong_width_names_the_file_and_the_counts(data, tmp_path, capsys):
    _, _, model = data  # fitted on 3 columns (x, y, z)
    for cols in (["x", "y"], ["x", "y", "z", "w"]):
        csv_path = tmp_path / f"width{len(cols)}.csv"
        rows = [",".join(cols)] + [",".join(["0.5"] * len(cols))] * 40
        csv_path.write_text("\n".join(rows) + "\n")
        assert main(["segment", "--model", str(model), str(csv_path)]) == 2
        err = capsys.readouterr().err
        assert str(csv_path) in err
        assert "expected 3 columns" in err and f"found {len(cols)}" in err
        assert not (tmp_path / f"width{len(cols)}.segments.json").exists()


def test_segment_a_recordings_folder_of_the_wrong_width(data, tmp_path, capsys):
    _, _, model = data
    rec = Recording.from_boundaries("wide", np.zeros((60, 2)), [30], ["a", "b"])
    save_recordings(tmp_path / "recs2", [rec], dt=0.01, dof_names=["u", "v"])
    out = tmp_path / "pred"
    args = ["segment", "--model", str(model), str(tmp_path / "recs2"), "--out", str(out)]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert str(tmp_path / "recs2" / "wide.csv") in err
    assert "expected 3 columns" in err and "found 2" in err
    assert not out.exists()  # refused before anything is written


def test_segment_a_data_set_of_the_wrong_width(data, tmp_path, capsys):
    _, _, model = data
    ds = SegmentationDataset.from_trajectories([np.zeros((50, 5))], dt=0.01)
    ds.save(tmp_path / "five.npz")
    assert main(["segment", "--model", str(model), str(tmp_path / "five.npz")]) == 2
    err = capsys.readouterr().err
    assert "five.npz" in err and "expected 3 columns" in err and "found 5" in err


def test_segment_a_corrupt_trajectory_file(data, tmp_path, capsys):
    _, _, model = data
    for name in ("junk.npz", "junk.npy"):
        (tmp_path / name).write_bytes(np.random.default_rng(3).bytes(512))
        assert main(["segment", "--model", str(model), str(tmp_path / name)]) == 2
        err = capsys.readouterr().err
        assert name in err and "corrupt or foreign" in err and "allow_pickle" not in err
