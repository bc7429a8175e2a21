"""``python -m benchmarks.compare`` end to end at a tiny size.

Generated data (both regimes, the data-set cache), saved test data, labelled
recordings by cross-validation (groups, one recording at a time, --group-by,
per-recording dt, data without dt, the trains_on_stitched hook), module:Class
segmenters and the clear errors.
"""

from __future__ import annotations

import csv
import json
import textwrap

import numpy as np
import pytest

from benchmarks import compare
from probseg.recordings import Recording, load_recordings, save_recordings
from probseg.stitch import StitchConfig, stitch

REQUIRED = {
    "segmenter",
    "test_set",
    "margin_s",
    "margin_samples",
    "precision",
    "recall",
    "f",
    "fit_s",
    "predict_s_per_traj",
    "n_primitives",
    "label_ari",
}


def read_rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def toy_library_file(toy_library, tmp_path_factory):
    path = tmp_path_factory.mktemp("lib") / "toy.npz"
    toy_library.save(path)
    return path


@pytest.fixture(scope="module")
def spy_module(tmp_path_factory):
    """A module with two logging segmenters, one trained on stitched tasks."""
    folder = tmp_path_factory.mktemp("spymod")
    (folder / "compare_spies.py").write_text(
        textwrap.dedent(
            """
            import json
            import numpy as np
            from probseg.segmenters.base import Segmenter

            class Spy(Segmenter):
                has_labels = True
                fit_rate = "data"  # fitted at the folder's rate, as the checks below expect

                def __init__(self, log=None, n_segments=3):
                    self.log = log
                    self.n_segments = n_segments

                def _fit(self, X, boundaries, labels, dt):
                    self.n_primitives_ = 2
                    if self.log:
                        with open(self.log, "a") as fh:
                            fh.write(json.dumps({"n": len(X), "dt": dt,
                                                 "T": [len(x) for x in X],
                                                 "b": boundaries is not None}) + "\\n")

                def _predict(self, X, dt):
                    k = self.n_segments
                    return [np.arange(1, k) * len(x) // k for x in X]

                def _predict_labels(self, X, dt):
                    return [[f"p{i % 2}" for i in range(self.n_segments)] for _ in X]

            class StitchedSpy(Spy):
                trains_on_stitched = True

                def _fit(self, X, boundaries, labels, dt):
                    super()._fit(X, boundaries, labels, dt)
                    self.synthetic_val_f_ = 0.875

            class SeededSpy(Spy):
                def __init__(self, seed=0):
                    super().__init__(None, 3 + seed)
                    self.seed = seed

            class LabelledSpy(Spy):
                supervised = True
            """
        )
    )
    return folder


def make_recordings(toy_library, path, n=6, groups=True, dt=0.01, own_dt=None, names=None):
    ds = stitch(toy_library, n, seed=5, config=StitchConfig(n_primitives=(3, 4)), dtype=np.float64)
    recs = []
    for i, task in enumerate(ds):
        rdt = own_dt if (own_dt is not None and i == 0) else None
        group = f"g{i // 2}" if groups else None
        name = names[i] if names else f"run_{i:02d}"
        recs.append(
            Recording.from_boundaries(
                name, task["cartesian"], task.boundaries, task.labels, rdt, group
            )
        )
    save_recordings(path, recs, dt=dt, dof_names=["x", "y", "z"])
    return path


def test_compare_generated_both_regimes_and_cache(tmp_path, capsys):
    out, cache = tmp_path / "res", tmp_path / "cache"
    args = ["--segmenters", "uniform,zvc,kernelcpd", "--n-train", "20", "--n-test", "10"]
    args += ["--out", str(out), "--cache", str(cache), "--no-progress"]
    assert compare.main(args) == 0
    rows = read_rows(out / "compare.csv")
    assert REQUIRED <= set(rows[0])
    # one row per segmenter, test set and margin
    assert len(rows) == 3 * 2 * 4
    assert {r["test_set"] for r in rows} == {"sandwich-rest", "sandwich-blend"}
    assert {r["segmenter"] for r in rows} == {"uniform", "zvc", "kernelcpd"}
    assert {float(r["margin_s"]) for r in rows} == {0.05, 0.1, 0.25, 0.5}
    assert {r["margin_samples"] for r in rows if r["margin_s"] == "0.1"} == {"10"}
    head = [r for r in rows if r["headline"] == "True"]
    assert len(head) == 6 and all(float(r["margin_s"]) == 0.1 for r in head)
    for r in rows:
        assert r["error"] == "", r["error"]
        assert 0.0 <= float(r["f"]) <= 1.0 and float(r["fit_s"]) >= 0.0
        assert float(r["predict_s_per_traj"]) > 0.0 and r["n_test"] == "10"
    # F cannot drop with a wider margin
    for seg in ("uniform", "zvc", "kernelcpd"):
        for ts in ("sandwich-rest", "sandwich-blend"):
            fs = [
                float(r["f"])
                for r in sorted(rows, key=lambda r: float(r["margin_s"]))
                if r["segmenter"] == seg and r["test_set"] == ts
            ]
            assert fs == sorted(fs)
    md = (out / "compare.md").read_text()
    assert "OMP_NUM_THREADS=" in md and "| zvc | sandwich-blend | sandwich-blend |" in md
    assert (out / "compare_f_vs_margin.png").stat().st_size > 10_000
    assert (out / "dataset_preview.png").is_file()
    printed = capsys.readouterr().out
    assert "kernelcpd" in printed and "sandwich-rest" in printed
    # the data sets are cached by settings; a second run loads them and agrees
    assert len(list(cache.glob("sandwich-*.npz"))) == 4
    assert compare.main(args) == 0
    assert md.count("from the cache") == 0
    assert (out / "compare.md").read_text().count("from the cache") == 4
    again = read_rows(out / "compare.csv")
    assert [r["f"] for r in again] == [r["f"] for r in rows]
    # another seed is another file
    assert compare.main(args + ["--seed", "3", "--regime", "rest"]) == 0
    assert len(list(cache.glob("sandwich-*.npz"))) == 6


def test_compare_test_data_and_module_class(tmp_path, toy_library, toy_library_file, spy_module,
                                            monkeypatch):  # fmt: skip
    monkeypatch.syspath_prepend(str(spy_module))
    extra = stitch(toy_library, 5, seed=9, config=StitchConfig(regime="blend"))
    extra.save(tmp_path / "held_out.npz")
    log = tmp_path / "fit.log"
    args = ["--library", str(toy_library_file), "--segmenters", "uniform,compare_spies:Spy"]
    args += ["--n-train", "8", "--n-test", "0", "--regime", "rest", "--no-cache"]
    args += ["--test-data", str(tmp_path / "held_out.npz"), "--out", str(tmp_path / "res")]
    args += ["--param", f"compare_spies:Spy.log={json.dumps(str(log))}", "--no-progress"]
    assert compare.main(args) == 0
    rows = read_rows(tmp_path / "res" / "compare.csv")
    assert {r["test_set"] for r in rows} == {"held_out"}
    assert {r["train_set"] for r in rows} == {"toy-rest"}
    assert {r["segmenter"] for r in rows} == {"uniform", "compare_spies:Spy"}
    spy = [r for r in rows if r["segmenter"] == "compare_spies:Spy"]
    assert {r["n_primitives"] for r in spy} == {"2"}
    assert all(r["label_ari"] != "" for r in spy)
    assert all(r["label_ari"] == "" for r in rows if r["segmenter"] == "uniform")
    fits = [json.loads(line) for line in log.read_text().splitlines()]
    assert fits == [{"n": 8, "dt": 0.01, "T": fits[0]["T"], "b": True}]


def test_compare_real_recordings(tmp_path, toy_library, spy_module, monkeypatch):
    monkeypatch.syspath_prepend(str(spy_module))
    folder = make_recordings(toy_library, tmp_path / "recs", own_dt=0.02)
    logs = {k: tmp_path / f"{k}.log" for k in ("plain", "stitched")}
    args = ["--real", str(folder), "--out", str(tmp_path / "res"), "--no-progress"]
    args += ["--segmenters", "uniform,zvc,compare_spies:Spy,compare_spies:StitchedSpy"]
    args += ["--param", f"compare_spies:Spy.log={json.dumps(str(logs['plain']))}"]
    args += ["--param", f"compare_spies:StitchedSpy.log={json.dumps(str(logs['stitched']))}"]
    args += ["--stitched-n", "7"]
    assert compare.main(args) == 0
    rows = read_rows(tmp_path / "res" / "compare.csv")
    assert {r["test_set"] for r in rows} == {"recs"}
    assert {r["train_set"] for r in rows} == {"recs (3 folds)"}
    assert all(r["n_test"] == "6" and r["error"] == "" for r in rows)
    # margin_samples is empty: the recordings do not all have the same dt
    head = [r for r in rows if r["headline"] == "True"]
    assert len(head) == 4 and {r["margin_samples"] for r in head} == {""}
    # plain segmenters fit on the 4 training recordings of each fold, at the folder's dt
    plain = [json.loads(line) for line in logs["plain"].read_text().splitlines()]
    assert [p["n"] for p in plain] == [4, 4, 4] and {p["dt"] for p in plain} == {0.01}
    # run_00 (dt 0.02) is resampled to the folder's rate when it is trained on
    lengths = {r.name: len(r.data) for r in load_recordings(folder)}
    assert plain[1]["T"][0] == 2 * (lengths["run_00"] - 1) + 1
    # the hook: trained on 7 tasks stitched from a library of the training segments
    stitched = [json.loads(line) for line in logs["stitched"].read_text().splitlines()]
    assert [p["n"] for p in stitched] == [7, 7, 7] and {p["dt"] for p in stitched} == {0.01}
    # without --stitched-n the segmenter's own default is used (200 for this class)
    logs["stitched"].unlink()
    args2 = ["--real", str(folder), "--out", str(tmp_path / "res2"), "--no-progress"]
    args2 += ["--segmenters", "compare_spies:StitchedSpy"]
    args2 += ["--param", f"compare_spies:StitchedSpy.log={json.dumps(str(logs['stitched']))}"]
    assert compare.main(args2) == 0
    stitched = [json.loads(line) for line in logs["stitched"].read_text().splitlines()]
    assert [p["n"] for p in stitched] == [200, 200, 200]
    md = (tmp_path / "res" / "compare.md").read_text()
    assert "6 recordings, 3 leave-one-group-out folds" in md


def test_compare_real_label_names_per_fold(tmp_path, toy_library, spy_module, monkeypatch):
    """A learned library names its primitives anew in every fold; labels learned
    from the recordings keep the recordings' names across folds."""
    from probseg.metrics import label_scores

    monkeypatch.syspath_prepend(str(spy_module))
    folder = make_recordings(toy_library, tmp_path / "recs")
    args = ["--real", str(folder), "--out", str(tmp_path / "res"), "--no-progress"]
    args += ["--segmenters", "compare_spies:Spy,compare_spies:LabelledSpy"]
    assert compare.main(args) == 0
    rows = [r for r in read_rows(tmp_path / "res" / "compare.csv") if r["headline"] == "True"]
    got = {r["segmenter"]: float(r["label_ari"]) for r in rows}
    rs = load_recordings(folder)
    fold_of = {int(i): k for k, (_tr, te) in enumerate(rs.folds()) for i in te}
    tb = [r.boundaries for r in rs]
    tl = [r.labels for r in rs]
    pb = [np.arange(1, 3) * len(r.data) // 3 for r in rs]
    n = [len(r.data) for r in rs]
    shared = [["p0", "p1", "p0"] for _ in rs]
    per_fold = [[f"fold{fold_of[i]}:{s}" for s in q] for i, q in enumerate(shared)]
    want_shared = label_scores(tb, tl, pb, shared, n).ari
    want_fold = label_scores(tb, tl, pb, per_fold, n).ari
    assert abs(want_shared - want_fold) > 1e-3  # the two conventions differ here
    assert got["compare_spies:LabelledSpy"] == pytest.approx(want_shared, abs=1e-6)
    assert got["compare_spies:Spy"] == pytest.approx(want_fold, abs=1e-6)


def test_compare_real_one_at_a_time_and_no_dt(tmp_path, toy_library):
    folder = make_recordings(toy_library, tmp_path / "nodt", groups=False, dt=None)
    base = ["--segmenters", "uniform", "--out", str(tmp_path / "res"), "--no-progress"]
    assert compare.main(base + ["--real", str(folder)]) == 0
    rows = read_rows(tmp_path / "res" / "compare.csv")
    assert {r["train_set"] for r in rows} == {"nodt (6 folds)"}
    # no dt: margins in samples, 2 % (headline) and 4 % of the median segment length
    rs = load_recordings(folder)
    seg_len = np.median([e - s for r in rs for s, e, _ in r.segments])
    expect = sorted({max(1, round(0.02 * seg_len)), max(1, round(0.04 * seg_len))})
    assert [int(r["margin_samples"]) for r in rows] == expect
    assert all(r["margin_s"] == "" for r in rows)
    assert [r["headline"] for r in rows][0] == "True"
    assert "samples" in (tmp_path / "res" / "compare.md").read_text()
    assert compare.main(base + ["--real", str(folder), "--margin-samples", "3"]) == 0
    rows = read_rows(tmp_path / "res" / "compare.csv")
    assert [r["margin_samples"] for r in rows if r["headline"] == "True"] == ["3"]


def test_compare_group_by_makes_the_folds(tmp_path, toy_library, capsys):
    names = [f"{subject}_run{k}" for subject in ("anna", "ben") for k in range(3)]
    folder = make_recordings(toy_library, tmp_path / "gb", groups=True, names=names)
    args = ["--segmenters", "uniform", "--out", str(tmp_path / "res"), "--no-progress"]
    args += ["--real", str(folder)]
    assert compare.main(args) == 0  # the groups of meta.json: g0, g1, g2
    assert {r["train_set"] for r in read_rows(tmp_path / "res" / "compare.csv")} == {"gb (3 folds)"}
    assert compare.main(args + ["--group-by", r"^([a-z]+)_"]) == 0  # by subject
    assert {r["train_set"] for r in read_rows(tmp_path / "res" / "compare.csv")} == {"gb (2 folds)"}
    assert compare.main(args + ["--group-by", r"_run"]) == 2  # one group: nothing to train on
    assert "at least two groups" in capsys.readouterr().err


def test_compare_clear_errors(tmp_path, capsys):
    out = ["--out", str(tmp_path / "res"), "--no-progress"]
    assert compare.main(["--real", str(tmp_path / "nowhere")] + out) == 2
    err = capsys.readouterr().err
    assert "nowhere" in err and "no such folder" in err
    assert compare.main(["--segmenters", "nope"] + out) == 2
    assert "unknown segmenter 'nope'" in capsys.readouterr().err
    assert compare.main(["--segmenters", "uniform", "--param", "uniform.wrong=1"] + out) == 2
    assert "has no setting 'wrong'" in capsys.readouterr().err
    assert compare.main(["--test-data", str(tmp_path / "none.npz")] + out) == 2
    assert "no such file" in capsys.readouterr().err


def test_compare_segmenter_failure_is_reported_not_fatal(tmp_path, toy_library_file):
    # n_segments is an illegal setting: uniform's fit fails, zvc still runs
    args = ["--library", str(toy_library_file), "--segmenters", "uniform,zvc", "--no-cache"]
    args += ["--n-train", "6", "--n-test", "4", "--regime", "rest", "--no-progress"]
    args += ["--param", "uniform.n_segments=0", "--out", str(tmp_path / "res")]
    assert compare.main(args) == 0
    rows = read_rows(tmp_path / "res" / "compare.csv")
    bad = [r for r in rows if r["segmenter"] == "uniform"]
    assert bad and all("n_segments" in r["error"] for r in bad)
    assert all(r["error"] == "" for r in rows if r["segmenter"] == "zvc")
    assert "## Errors" in (tmp_path / "res" / "compare.md").read_text()


def test_compare_preview_only(tmp_path, toy_library_file):
    args = ["--preview", "--library", str(toy_library_file), "--n-train", "3", "--regime", "blend"]
    assert compare.main(args + ["--out", str(tmp_path), "--no-progress"]) == 0
    assert json.loads((tmp_path / "dataset_summary.json").read_text())["dataset"]["n_tasks"] == 3
    assert (tmp_path / "dataset_preview.png").is_file()
    assert not (tmp_path / "compare.csv").exists()


def test_default_segmenters_leave_out_slow_ones(monkeypatch):
    from probseg.segmenters import base

    names = compare.default_segmenters()
    assert {"uniform", "zvc"} <= set(names)
    for n in names:
        assert not getattr(base.segmenter_class(n), "slow", False)
    # a composite (it fits others inside) runs when named only
    assert "closed_loop" not in names and "em_hsmm" in names
    assert compare.resolve_segmenters("closed_loop") == ["closed_loop"]
    # a per-fold training job opts out (in_default_set = False); named, it runs
    assert "neural_finetuned" not in names and "neural_selftrained" not in names
    assert {"em_stationary", "em_changepoint", "neural_pretrained"} <= set(names)
    assert compare.resolve_segmenters("neural_finetuned") == ["neural_finetuned"]
    assert compare.resolve_segmenters("ruptures,zvc") == ["kernelcpd", "pelt", "zvc"]
    assert compare.resolve_segmenters("zvc,zvc") == ["zvc"]


def test_compare_real_resumes_finished_folds(tmp_path, toy_library, spy_module, monkeypatch):
    monkeypatch.syspath_prepend(str(spy_module))
    folder = make_recordings(toy_library, tmp_path / "recs")
    log = tmp_path / "spy.log"
    out = tmp_path / "res"
    args = ["--real", str(folder), "--out", str(out), "--no-progress"]
    args += ["--segmenters", "zvc,compare_spies:Spy"]
    args += ["--param", f"compare_spies:Spy.log={json.dumps(str(log))}"]

    def fits():
        return len(log.read_text().splitlines()) if log.exists() else 0

    assert compare.main(args) == 0
    first = read_rows(out / "compare.csv")
    assert fits() == 3
    folds = (out / compare.FOLDS_LOG).read_text().splitlines()
    assert len(folds) == 2 * 3  # two segmenters, three folds
    # a rerun fits nothing and reports the same rows
    assert compare.main(args) == 0
    assert fits() == 3
    again = read_rows(out / "compare.csv")
    drop = ("fit_s", "predict_s_per_traj")
    assert [{k: v for k, v in r.items() if k not in drop} for r in again] == [
        {k: v for k, v in r.items() if k not in drop} for r in first
    ]
    assert "6 fold(s) taken from" in (out / "compare.md").read_text()
    # a line cut by an interruption is skipped: that fold is fitted again
    (out / compare.FOLDS_LOG).write_text("\n".join(folds[:-1]) + "\n" + folds[-1][:20])
    assert compare.main(args) == 0
    assert fits() == 4
    # other settings are other folds; --fresh fits everything again
    assert compare.main(args + ["--param", "compare_spies:Spy.n_segments=2"]) == 0
    assert fits() == 7
    assert compare.main(args + ["--fresh"]) == 0
    assert fits() == 10


def test_compare_runs_as_a_module():
    """``python -m benchmarks.compare`` (the package's ``__main__``) with its full help."""
    import subprocess
    import sys
    from pathlib import Path

    root = Path(compare.__file__).resolve().parents[2]
    done = subprocess.run(
        [sys.executable, "-m", "benchmarks.compare", "--help"],
        cwd=root,
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert "--real PATH" in done.stdout and "--fresh" in done.stdout
    assert "leave-one-group-out" in done.stdout  # the package docstring


def test_compare_real_seeds_and_bootstrap_intervals(tmp_path, toy_library, spy_module, monkeypatch):
    from probseg.metrics import bootstrap_f_interval, f_score

    monkeypatch.syspath_prepend(str(spy_module))
    folder = make_recordings(toy_library, tmp_path / "recs")
    args = ["--real", str(folder), "--out", str(tmp_path / "res"), "--no-progress"]
    args += ["--segmenters", "uniform,compare_spies:SeededSpy", "--seeds", "0,1,2"]
    assert compare.main(args) == 0
    rows = [r for r in read_rows(tmp_path / "res" / "compare.csv") if r["headline"] == "True"]
    spy = {r["seed"]: r for r in rows if r["segmenter"] == "compare_spies:SeededSpy"}
    assert set(spy) == {"0", "1", "2", "mean"}
    fs = [float(spy[s]["f"]) for s in "012"]
    assert len(set(fs)) > 1  # the seeds really differ
    mean = spy["mean"]
    assert float(mean["f"]) == pytest.approx(np.mean(fs))
    assert float(mean["f_seed_min"]) == min(fs) and float(mean["f_seed_max"]) == max(fs)
    assert mean["n_seeds"] == "3"
    # a segmenter without a seed setting runs once
    uni = [r for r in rows if r["segmenter"] == "uniform"]
    assert len(uni) == 1 and uni[0]["n_seeds"] == "1" and uni[0]["seed"] == ""
    # the interval: a bootstrap over the held-out groups, of the mean over seeds
    rs = load_recordings(folder)
    tb = [r.boundaries for r in rs]
    margin = int(np.floor(0.1 / 0.01 + 1e-9))
    per = [
        f_score(tb, [np.arange(1, k) * len(r.data) // k for r in rs], margin=margin).per_trajectory
        for k in (3, 4, 5)
    ]
    want = bootstrap_f_interval(
        [p.tp for p in per], [p.fp for p in per], [p.fn for p in per], rs.groups(), n_boot=2000
    )
    assert (float(mean["f_lo"]), float(mean["f_hi"])) == pytest.approx(want)
    assert float(mean["f_lo"]) <= float(mean["f"]) <= float(mean["f_hi"])
    md = (tmp_path / "res" / "compare.md").read_text()
    assert "F 95% CI" in md and "(3 seeds)" in md
    # the per-seed rows stay out of the headline table: one line per segmenter
    assert md.count("| compare_spies:SeededSpy |") == 1
    assert compare.main(args[:-2] + ["--seeds", "1,x"]) == 2


def test_compare_real_suite_runs_every_folder(tmp_path, toy_library, capsys):
    root = tmp_path / "root"
    make_recordings(toy_library, root / "robot" / "wipe")
    names = [f"{subject}_run{k}" for subject in ("anna", "ben") for k in range(3)]
    make_recordings(toy_library, root / "people", groups=False, dt=None, names=names)
    out = tmp_path / "res"
    args = ["--real-suite", str(root), "--segmenters", "uniform,zvc", "--margin", "0.25"]
    args += ["--suite-group-by", r"people=^([a-z]+)_", "--out", str(out), "--no-progress"]
    assert compare.main(args) == 0
    rows = read_rows(out / "compare.csv")
    assert {(r["test_set"], r["train_set"]) for r in rows} == {
        ("people", "people (2 folds)"),
        ("wipe", "wipe (3 folds)"),
    }
    suite = (out / "suite.md").read_text()
    lines = [ln for ln in suite.splitlines() if ln.startswith("| ")]
    assert lines[0] == "| folder | margin | uniform | zvc |"
    people = next(ln for ln in lines if ln.startswith("| people |"))
    wipe = next(ln for ln in lines if ln.startswith("| wipe |"))
    assert "4 % = " in people and "(2 %: " in people  # no dt: 4 % of the median segment
    assert "0.25 s" in wipe and people.count("[") == 2 and wipe.count("[") == 2
    # the suite's cell is the compare.csv row at that margin
    want = next(
        r
        for r in rows
        if r["test_set"] == "wipe" and r["segmenter"] == "zvc" and r["margin_s"] == "0.25"
    )
    assert f"{float(want['f']):.3f} [" in wipe.split("|")[4]
    # errors: an empty root, an unknown folder, --real beside --real-suite
    (tmp_path / "empty").mkdir()
    base = ["--segmenters", "uniform", "--out", str(out), "--no-progress"]
    assert compare.main(base + ["--real-suite", str(tmp_path / "empty")]) == 2
    assert "no labelled-recordings folder" in capsys.readouterr().err
    bad = base + ["--real-suite", str(root), "--suite-group-by", "nope=x"]
    assert compare.main(bad) == 2
    assert "no folder 'nope'" in capsys.readouterr().err
    both = base + ["--real-suite", str(root), "--real", str(root / "people")]
    assert compare.main(both) == 2


def test_compare_real_suite_reports_the_sim_to_real_gap(
    tmp_path, toy_library, spy_module, monkeypatch
):
    monkeypatch.syspath_prepend(str(spy_module))
    root = tmp_path / "root"
    make_recordings(toy_library, root / "wipe")
    out = tmp_path / "res"
    args = ["--real-suite", str(root), "--segmenters", "uniform,compare_spies:StitchedSpy"]
    args += ["--stitched-n", "5", "--out", str(out), "--no-progress"]
    assert compare.main(args) == 0
    rows = read_rows(out / "compare.csv")
    spy = [r for r in rows if r["segmenter"] == "compare_spies:StitchedSpy"]
    assert {r["synthetic_val_f"] for r in spy} == {"0.875"}
    assert {r["synthetic_val_f"] for r in rows if r["segmenter"] == "uniform"} == {""}
    suite = (out / "suite.md").read_text()
    assert "Stitched validation F" in suite
    line = next(ln for ln in suite.splitlines() if ln.startswith("| wipe | compare_spies"))
    f = next(float(r["f"]) for r in spy if r["headline"] == "True")
    assert line == f"| wipe | compare_spies:StitchedSpy | 0.875 | {f:.3f} | {0.875 - f:.3f} |"


def test_default_sizes_are_the_quick_run_and_full_is_the_paper_scale():
    from benchmarks.compare.cli import build_parser, resolve_sizes

    ap = build_parser()
    quick = resolve_sizes(ap.parse_args([]))
    assert (quick.n_train, quick.n_test) == (200, 100)
    full = resolve_sizes(ap.parse_args(["--full"]))
    assert (full.n_train, full.n_test) == (500, 200)
    mixed = resolve_sizes(ap.parse_args(["--full", "--n-test", "7"]))
    assert (mixed.n_train, mixed.n_test) == (500, 7)


def test_compare_real_unlabelled_fits_without_boundaries(tmp_path, toy_library, spy_module,
                                                         monkeypatch, capsys):  # fmt: skip
    monkeypatch.syspath_prepend(str(spy_module))
    folder = make_recordings(toy_library, tmp_path / "recs", own_dt=0.02)
    log = tmp_path / "spy.log"
    base = ["--real", str(folder), "--no-progress", "--no-report"]
    spy = ["--segmenters", "zvc,compare_spies:Spy"]
    spy += ["--param", f"compare_spies:Spy.log={json.dumps(str(log))}"]
    assert compare.main(base + spy + ["--out", str(tmp_path / "a"), "--unlabelled"]) == 0
    calls = [json.loads(line) for line in log.read_text().splitlines()]
    assert len(calls) == 3 and not any(c["b"] for c in calls)  # no boundaries in any fold
    rows = read_rows(tmp_path / "a" / "compare.csv")
    assert rows and all(r["error"] == "" for r in rows)
    log.unlink()
    assert compare.main(base + spy + ["--out", str(tmp_path / "b")]) == 0
    assert all(json.loads(line)["b"] for line in log.read_text().splitlines())
    # segmenters that learn from labels are refused, naming them
    bad = ["--segmenters", "zvc,compare_spies:LabelledSpy", "--unlabelled", "--out", str(tmp_path)]
    assert compare.main(base + bad) == 2
    assert "compare_spies:LabelledSpy" in capsys.readouterr().err
