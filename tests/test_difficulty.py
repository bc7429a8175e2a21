"""paper_figures.difficulty end to end at a tiny size: rows, files, resuming, bad input."""

from __future__ import annotations

import csv
import itertools
import json

import pytest

from paper_figures import difficulty

SEGS = ("uniform", "zvc")
LEVELS = (0.0, 10.0)


def _argv(out, cache, *extra):
    return [
        "--segmenters",
        ",".join(SEGS),
        "--n-train",
        "8",
        "--n-test",
        "4",
        "--noise-mm",
        "0,10",
        "--out",
        str(out),
        "--cache",
        str(cache),
        "--no-progress",
        *extra,
    ]


def _scores(path):
    """The columns of difficulty.csv that do not depend on timing."""
    keep = ("regime", "noise_mm", "segmenter", "precision", "recall", "f", "f_lo", "f_hi")
    return [tuple(r[k] for k in keep) for r in _rows(path)]


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    base = tmp_path_factory.mktemp("difficulty")
    out, cache = base / "out", base / "cache"
    assert difficulty.main(_argv(out, cache)) == 0
    return out, cache


def test_one_row_per_regime_level_and_segmenter(run):
    out, _ = run
    with open(out / "difficulty.csv", newline="") as fh:
        assert next(csv.reader(fh)) == difficulty.COLUMNS
    rows = _rows(out / "difficulty.csv")
    keys = [(r["regime"], float(r["noise_mm"]), r["segmenter"]) for r in rows]
    assert sorted(keys) == sorted(itertools.product(("rest", "blend"), LEVELS, SEGS))
    for r in rows:
        p, rec, f = float(r["precision"]), float(r["recall"]), float(r["f"])
        assert 0.0 <= p <= 1.0 and 0.0 <= rec <= 1.0
        assert f == pytest.approx(2 * p * rec / (p + rec) if p + rec else 0.0, abs=1e-9)
        assert float(r["f_lo"]) <= f <= float(r["f_hi"])
        assert float(r["fit_s"]) >= 0 and float(r["predict_ms_per_traj"]) >= 0
        assert (r["n_train"], r["n_test"], r["error"]) == ("8", "4", "")


def test_rows_are_the_harness_headline_rows(run):
    out, _ = run
    ours = {
        (r["regime"], float(r["noise_mm"]), r["segmenter"]): r
        for r in _rows(out / "difficulty.csv")
    }
    for mm in LEVELS:
        level = out / difficulty.level_name(mm)
        # the harness's own report says which noise (in metres) it was given
        assert f"noise {mm / 1000}" in (level / "compare.md").read_text()
        assert json.loads((level / "level.json").read_text())["settings"]["noise_m"] == mm / 1000
        head = [r for r in _rows(level / "compare.csv") if r["headline"] == "True"]
        assert len(head) == 2 * len(SEGS)
        for h in head:
            assert h["train_set"] == h["test_set"]
            r = ours[(h["test_set"].split("-")[1], mm, h["segmenter"])]
            for a, b in (("f", "f"), ("f_lo", "f_lo"), ("precision", "precision")):
                assert float(r[a]) == float(h[b])
            assert float(r["predict_ms_per_traj"]) == pytest.approx(
                1000 * float(h["predict_s_per_traj"])
            )


def test_markdown_and_figure(run):
    out, _ = run
    md = (out / "difficulty.md").read_text()
    assert "`rest`:" in md and "`blend`:" in md
    assert "| segmenter | 0 mm | 10 mm |" in md
    assert md.count("| rest | ") == len(LEVELS) * len(SEGS)
    import matplotlib.image as mpimg

    img = mpimg.imread(out / "difficulty.png")
    w, h = (round(v * difficulty.DPI) for v in difficulty.FIGSIZE)
    assert img.shape[:2] == (h, w) and w > h >= 300
    assert float(img[..., :3].std()) > 0.05  # not a blank canvas


def test_rerun_reuses_levels_and_fresh_recomputes(run, capsys):
    out, cache = run
    csvs = [out / difficulty.level_name(mm) / "compare.csv" for mm in LEVELS]
    before = [p.stat().st_mtime_ns for p in csvs]
    table = (out / "difficulty.csv").read_text()
    scores = _scores(out / "difficulty.csv")
    capsys.readouterr()
    assert difficulty.main(_argv(out, cache)) == 0
    said = capsys.readouterr().out
    assert said.count("mm: reused") == len(LEVELS) and "fitted and scored" not in said
    assert [p.stat().st_mtime_ns for p in csvs] == before
    assert (out / "difficulty.csv").read_text() == table
    # --fresh fits again: new files, the same scores (fixed seeds)
    assert difficulty.main(_argv(out, cache, "--fresh")) == 0
    said = capsys.readouterr().out
    assert said.count("mm: fitted and scored") == len(LEVELS) and "mm: reused" not in said
    assert all(p.stat().st_mtime_ns > t for p, t in zip(csvs, before, strict=True))
    assert _scores(out / "difficulty.csv") == scores


def test_a_level_run_with_other_settings_is_refused(run, capsys):
    out, cache = run
    argv = _argv(out, cache)
    argv[argv.index("--n-test") + 1] = "5"
    capsys.readouterr()
    assert difficulty.main(argv) == 2
    err = capsys.readouterr().err
    assert difficulty.level_name(0.0) in err and "n_test" in err and "--fresh" in err


@pytest.mark.parametrize(
    "option, value, words",
    [
        ("--noise-mm", "0,-1", ["--noise-mm", "'-1'", ">= 0"]),
        ("--noise-mm", "", ["--noise-mm", "expected comma-separated"]),
        ("--noise-mm", "1,x", ["--noise-mm", "'x' is not a number"]),
        ("--noise-mm", "1,1.0", ["--noise-mm", "repeated"]),
        ("--noise-mm", "nan", ["--noise-mm", "finite"]),
        ("--segmenters", "", ["selects no segmenter"]),
        ("--segmenters", "uniform,nosuch", ["--segmenters", "unknown segmenter 'nosuch'"]),
        ("--n-test", "0", ["--n-test 0", ">= 1"]),
        ("--param", "nosuch=1", ["--param", "'nosuch'"]),
    ],
)
def test_bad_input_is_named_before_any_work(tmp_path, capsys, option, value, words):
    argv = _argv(tmp_path / "out", tmp_path / "cache")
    if option in argv:
        argv[argv.index(option) + 1] = value
    else:
        argv += [option, value]
    assert difficulty.main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("paper_figures.difficulty: error:")
    for w in words:
        assert w in err
    assert not (tmp_path / "out").exists() and not (tmp_path / "cache").exists()


def test_parse_noise_mm_sorts_and_reads_floats():
    assert difficulty.parse_noise_mm(" 10, 0,3 ,1") == [0.0, 1.0, 3.0, 10.0]
    assert difficulty.parse_noise_mm("0.5") == [0.5]
    assert difficulty.level_name(0.5) == "noise_0.5mm"
    assert difficulty.level_name(3.0) == "noise_3mm"
