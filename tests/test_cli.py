"""End to end: the generate and library commands, and the benchmark programs at a tiny size."""

import json
import subprocess
import sys

import numpy as np
import pytest

from probseg.cli import main
from probseg.data import SegmentationDataset


def test_generate_sandwich_end_to_end(tmp_path, capsys):
    out = tmp_path / "train.npz"
    rc = main(
        [
            "generate",
            "--library",
            "sandwich",
            "--n",
            "12",
            "--seed",
            "4",
            "--out",
            str(out),
            "--no-progress",
        ]
    )
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["n_tasks"] == 12
    ds = SegmentationDataset.load(out)
    assert len(ds) == 12 and ds.view_names == ["joint", "cartesian"]
    assert ds.dof_names["joint"][0] == "panda_joint1" and ds.dt == 0.01
    assert ds.meta["robot"] == "panda" and ds.meta["seed"] == 4
    # Cartesian view is the Panda's FK of the joint view (float32 storage)
    from probseg.kinematics import load_kinematics

    kin = load_kinematics("panda")
    task = ds[0]
    np.testing.assert_allclose(
        kin.forward_reference(task["joint"].astype(np.float64)), task["cartesian"], atol=1e-5
    )
    # hand positions stay above the table and in front of the robot
    x = ds.view_array("cartesian")
    assert x[:, 2].min() > -0.01 and x[:, 0].min() > 0.2


def test_generate_is_reproducible_across_worker_counts(tmp_path):
    args = ["generate", "--library", "sandwich", "--n", "300", "--seed", "1", "--no-progress"]
    assert main(args + ["--out", str(tmp_path / "a.npz"), "--workers", "1"]) == 0
    assert main(args + ["--out", str(tmp_path / "b.npz"), "--workers", "2"]) == 0
    a = SegmentationDataset.load(tmp_path / "a.npz")
    b = SegmentationDataset.load(tmp_path / "b.npz")
    for view in ("joint", "cartesian"):
        np.testing.assert_array_equal(a.view_array(view), b.view_array(view))
    assert a.labels == b.labels


def test_generate_bad_library_is_a_clear_error(tmp_path, capsys):
    rc = main(["generate", "--library", "nowhere", "--n", "2", "--out", str(tmp_path / "x.npz")])
    assert rc == 2
    assert "unknown library 'nowhere'" in capsys.readouterr().err


def test_library_command_saves(tmp_path, capsys):
    out = tmp_path / "lib.npz"
    assert main(["library", "--library", "sandwich", "--out", str(out)]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["n_primitives"] == 14
    from probseg.library import PrimitiveLibrary

    assert PrimitiveLibrary.load(out).names == summary["names"]


def test_python_dash_m_entry_point(tmp_path):
    out = tmp_path / "t.npz"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "probseg",
            "generate",
            "--n",
            "3",
            "--out",
            str(out),
            "--no-progress",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert len(SegmentationDataset.load(out)) == 3


def test_perf_benchmark_runs_tiny():
    from benchmarks import perf

    fk = perf.bench_fk(n=3000, n_ref=300, repeats=1)
    assert fk["fk_max_abs_error_m"] < 1e-9 and fk["fk_ours_configs_per_s"] > 0
    pr = perf.bench_promp(m=200, m_ref=4, repeats=1)
    assert pr["promp_ours_us_per_primitive"] > 0 and pr["promp_speedup"] > 0
    assert perf.peer_pipeline_seconds_per_task(n_tasks=2) > 0


@pytest.mark.parametrize("regime", ["rest", "blend"])
def test_compare_preview_runs_tiny(tmp_path, regime):
    from benchmarks import compare

    assert (
        compare.main(["--preview", "--n-train", "4", "--regime", regime, "--out", str(tmp_path)])
        == 0
    )
    assert (tmp_path / "dataset_preview.png").stat().st_size > 10_000
    summary = json.loads((tmp_path / "dataset_summary.json").read_text())
    assert summary["dataset"]["n_tasks"] == 4


# --------------------------------------------------------------------------- --out checked first
def test_generate_checks_out_before_generating(tmp_path, capsys, monkeypatch):
    import probseg.stitch

    def no_generation(*args, **kwargs):
        raise AssertionError("generated although --out cannot be written")

    monkeypatch.setattr(probseg.stitch, "stitch", no_generation)
    (tmp_path / "plain").write_text("a file")
    (tmp_path / "folder").mkdir()
    for out, why in (
        (tmp_path / "plain" / "x.npz", "plain is a file, not a folder"),
        (tmp_path / "plain" / "a" / "b" / "x.npz", "plain is a file, not a folder"),
        (tmp_path / "folder", "is a folder"),
    ):
        rc = main(["generate", "--n", "2", "--out", str(out), "--no-progress"])
        assert rc == 2
        err = capsys.readouterr().err
        assert f"{out}: " in err and why in err and "Errno" not in err
    # refused before the library is even looked up
    rc = main(["generate", "--library", "nowhere", "--n", "2", "--out", str(tmp_path / "folder")])
    assert rc == 2 and "unknown library" not in capsys.readouterr().err


def test_generate_into_a_missing_folder_creates_it(tmp_path, capsys):
    out = tmp_path / "missing_dir" / "x.npz"
    assert main(["generate", "--n", "2", "--out", str(out), "--no-progress"]) == 0
    capsys.readouterr()
    assert len(SegmentationDataset.load(out)) == 2


def test_library_and_fit_check_out_first(tmp_path, capsys):
    (tmp_path / "plain").write_text("a file")
    bad = tmp_path / "plain" / "lib.npz"
    assert main(["library", "--library", "nowhere", "--out", str(bad)]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and "unknown library" not in err
    rc = main(["fit", "--segmenter", "nope", "--data", "none.npz", "--out", str(tmp_path)])
    assert rc == 2
    err = capsys.readouterr().err
    assert f"{tmp_path}: is a folder" in err and "unknown segmenter" not in err
