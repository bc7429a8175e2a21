"""The visual report of benchmarks.compare and ``python -m probseg plot``.

A comparison result is built by hand (two test sets, three segmenters: one
with a boundary probability, one without, one without a trace), the report
is written and read back with ``html.parser`` and matplotlib's PNG reader.
"""

from __future__ import annotations

import json
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from matplotlib.image import imread

from benchmarks.compare import cli as compare_cli
from benchmarks.compare.data import TestSet as CompareSet
from benchmarks.compare.scoring import (
    BOOTSTRAP_LEVEL,
    BOOTSTRAP_N,
    Margins,
    Result,
    curve_of,
    error_rows,
    score_rows,
)
from benchmarks.compare.visual import DPI, pick_indices, write_report
from probseg.cli import main as probseg_main
from probseg.metrics import bootstrap_f_interval, f_score
from probseg.plotting import plot_segmentation, save_png
from probseg.recordings import RecordingSet, save_recordings
from tests.recording_fixtures import DT, make_recording

ROOT = Path(__file__).resolve().parents[1]
ODD_NAME = "folder <two> & co"


class _Links(HTMLParser):
    """Every ``img src`` and ``a href`` of a page; fails on unbalanced tags."""

    def __init__(self):
        super().__init__()
        self.imgs, self.hrefs, self.open = [], [], []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "img":
            self.imgs.append(a["src"])
        elif tag == "a":
            self.hrefs.append(a["href"])
        if tag not in ("img", "meta", "br"):
            self.open.append(tag)

    def handle_endtag(self, tag):
        assert self.open and self.open[-1] == tag, f"</{tag}> closes {self.open[-1:]}"
        self.open.pop()


def _test_set(name, n, seed, dt_list=False):
    rng = np.random.default_rng(seed)
    recs = [make_recording(i, rng) for i in range(n)]
    dt = [DT] * n if dt_list else DT
    return CompareSet(name, [r.data for r in recs], [r.boundaries for r in recs],
                   [r.labels for r in recs], dt)  # fmt: skip


def _pred(ts, shift):
    """Predictions near the truth: every boundary moved by ``shift`` samples, an extra one
    in every other trajectory (so the trajectories' F differ)."""
    out = []
    for i, (x, b) in enumerate(zip(ts.X, ts.boundaries, strict=True)):
        extra = [len(x) // 2] if i % 2 == 0 else []
        p = np.unique(np.clip(np.r_[b + shift, extra], 1, len(x) - 1))
        out.append(p.astype(np.int64))
    return out


def _proba(ts, pred):
    return [np.exp(-0.5 * ((np.arange(len(x))[:, None] - p[None]) / 3.0) ** 2).max(axis=1)
            for x, p in zip(ts.X, pred, strict=True)]  # fmt: skip


@pytest.fixture(scope="module")
def result():
    res = Result()
    sets = [_test_set("gen-rest", 5, 0), _test_set(ODD_NAME, 3, 1, dt_list=True)]
    for ts in sets:
        res.test_sets[ts.name] = ts
        margins = Margins.for_set(ts, 0.1, None)
        res.margins[ts.name] = margins
        for k, (seg, shift) in enumerate([("zvc", 2), ("kernelcpd", 9)]):
            entry = SimpleNamespace(name=seg, spec=seg)
            pred = _pred(ts, shift)
            res.rows += score_rows(entry, "train", ts, pred, None, margins, {"fit_s": 0.1})
            curve = curve_of(ts, pred, margins)
            # kernelcpd's curve is stored without its interval: the report adds it
            res.add_curve("train", ts.name, seg, curve if k == 0 else curve[:2], True)
            res.traces[(ts.name, seg)] = {
                "pred": pred,
                "proba": _proba(ts, pred) if seg == "zvc" else None,
            }
        entry = SimpleNamespace(name="pelt", spec="pelt")
        res.rows += error_rows(entry, "train", ts, margins, {"error": "fit: boom"})
        res.errors.append(f"pelt on {ts.name}: fit: boom")
    res.notes.append("a hand-made result")
    return res


@pytest.fixture(scope="module")
def report(result, tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    (out / "report").mkdir()
    (out / "report" / "stale-traj9999.png").write_bytes(b"not from this run")
    path = write_report(result, out, max_per_set=2)
    return out, path


def test_pick_indices_are_evenly_spaced_and_capped():
    assert pick_indices(5, 2) == [0, 4]
    assert pick_indices(10, 4) == [0, 3, 6, 9]
    assert pick_indices(3, 6) == [0, 1, 2]
    assert pick_indices(7, 0) == []


def test_the_page_parses_and_links_exactly_the_figures_written(report):
    out, path = report
    assert path == out / "report.html"
    page = path.read_text(encoding="utf-8")
    parser = _Links()
    parser.feed(page)
    parser.close()
    assert parser.open == []
    on_disk = {f"report/{p.name}" for p in (out / "report").glob("*.png")}
    assert set(parser.imgs) == on_disk
    assert {h for h in parser.hrefs if not h.startswith("#")} == on_disk
    assert "report/stale-traj9999.png" not in on_disk  # an earlier run's figure is gone
    assert "<script" not in page
    for src in parser.imgs:
        assert not Path(src).is_absolute() and (out / src).is_file()


def test_one_figure_per_drawn_trajectory_and_one_curve_figure_per_set(report):
    out, _ = report
    names = sorted(p.name for p in (out / "report").glob("*.png"))
    odd = "folder_two_co"
    assert names == sorted(
        [
            "gen-rest-f_vs_margin.png",
            "gen-rest-traj0000.png",
            "gen-rest-traj0004.png",
            f"{odd}-f_vs_margin.png",
            f"{odd}-traj0000.png",
            f"{odd}-traj0002.png",
        ]
    )


def test_figures_are_real_pngs_of_the_expected_size(report):
    out, _ = report
    for p in (out / "report").glob("*.png"):
        assert p.stat().st_size > 10_000, p
        img = imread(p)
        assert img.ndim == 3 and img.shape[2] in (3, 4)
        if "traj" in p.name:
            assert img.shape[1] == 11 * DPI
            # signal, two rows of boundaries and one probability panel
            assert 400 < img.shape[0] < 700, (p.name, img.shape)
        else:
            assert img.shape[1] == round(5.2 * DPI)


def test_the_page_holds_the_escaped_table_and_notes_the_missing_trace(report, result):
    _, path = report
    page = path.read_text(encoding="utf-8")
    assert "folder &lt;two&gt; &amp; co" in page and "<two>" not in page
    assert "Without a trace (not drawn): pelt." in page
    assert "pelt on gen-rest: fit: boom" in page
    assert page.count("<tr>") == 1 + 3 * 2  # header, three segmenters on two test sets
    f = next(r["f"] for r in result.rows if r["segmenter"] == "zvc" and r["headline"])
    assert f"<td>{f:.3f}</td>" in page
    assert "2 of 5 trajectories drawn" in page and "2 of 3 trajectories drawn" in page


def test_the_report_is_deterministic(result, report, tmp_path):
    again = write_report(result, tmp_path, max_per_set=2)
    assert again.read_text() == report[1].read_text()


def test_intervals_are_filled_in_from_the_trace(result):
    from benchmarks.compare.visual import _curves_of

    ts = result.test_sets["gen-rest"]
    margins = result.margins["gen-rest"]
    ((train, lines),) = _curves_of(result, "gen-rest", ts)
    x, f, lo, hi = lines["kernelcpd"]
    k = list(x).index(0.25)
    per = f_score(ts.boundaries, result.traces[("gen-rest", "kernelcpd")]["pred"],
                  margin_s=0.25, dt=DT).per_trajectory  # fmt: skip
    want = bootstrap_f_interval(per.tp, per.fp, per.fn, n_boot=BOOTSTRAP_N // 4,
                                level=BOOTSTRAP_LEVEL)  # fmt: skip
    assert (lo[k], hi[k]) == pytest.approx(want)
    assert lo[k] <= f[k] <= hi[k] and hi[k] > lo[k]
    assert train == "train" and margins.in_seconds


def test_no_trajectory_figures_with_max_zero_and_bad_max(result, tmp_path):
    write_report(result, tmp_path, max_per_set=0)
    assert sorted(p.name for p in (tmp_path / "report").glob("*.png")) == [
        "folder_two_co-f_vs_margin.png",
        "gen-rest-f_vs_margin.png",
    ]
    with pytest.raises(ValueError, match="max_per_set"):
        write_report(result, tmp_path, max_per_set=-1)


def test_an_empty_result_gives_a_page_without_figures(tmp_path):
    path = write_report(Result(), tmp_path)
    assert "No scores." in path.read_text() and not list((tmp_path / "report").glob("*.png"))


def test_compare_report_flags(capsys):
    args = compare_cli.build_parser().parse_args([])
    assert args.report_max == 6 and args.no_report is False
    args = compare_cli.build_parser().parse_args(["--no-report", "--report-max", "3"])
    assert args.report_max == 3 and args.no_report is True
    assert compare_cli.main(["--report-max", "-1"]) == 2
    assert "--report-max must be >= 0" in capsys.readouterr().err


# ------------------------------------------------------------------ plot_segmentation
def test_plot_segmentation_panels_channels_and_bad_input(tmp_path):
    rng = np.random.default_rng(0)
    x = rng.standard_normal((200, 12))
    fig = plot_segmentation(x, dt=0.01, truth=[50, 120], labels=["a", "b", "a"],
                            rows={"s1": [48], "s2": []}, proba={"s1": np.zeros(200)})  # fmt: skip
    axes = fig.axes
    assert len(axes) == 4  # signal, two rows, one probability
    signal_lines = [ln for ln in axes[0].lines if len(ln.get_xdata()) == 200]
    assert len(signal_lines) == 8
    from matplotlib.text import Text

    assert any("8 of 12 channels drawn" in t.get_text() for t in fig.findobj(Text))
    assert axes[-1].get_xlabel() == "time [s]"
    # the row's ticks sit at the predicted boundary in seconds, the truth faint behind
    truth_ticks, ticks = (c.get_segments() for c in axes[1].collections)
    assert [seg[0][0] for seg in ticks] == [pytest.approx(0.48)]
    assert [seg[0][0] for seg in truth_ticks] == [pytest.approx(0.5), pytest.approx(1.2)]
    assert save_png(fig, tmp_path / "f.png") == tmp_path / "f.png"
    assert imread(tmp_path / "f.png").shape[1] == 1100
    assert [p.name for p in tmp_path.iterdir()] == ["f.png"]  # no temporary file left
    assert plot_segmentation(x[:, :2]).axes[-1].get_xlabel() == "sample"
    with pytest.raises(ValueError, match="labels"):
        plot_segmentation(x, truth=[50], labels=["a"])
    with pytest.raises(ValueError, match=r"proba\['s'\]"):
        plot_segmentation(x, proba={"s": np.zeros(10)})
    with pytest.raises(ValueError, match=r"rows\['s'\]"):
        plot_segmentation(x, rows={"s": [0, 300]})
    with pytest.raises(ValueError, match="dt"):
        plot_segmentation(x, dt=-1)


def test_importing_plotting_does_not_import_matplotlib():
    code = "import sys, probseg.plotting; print('matplotlib' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert out.stdout.strip() == "False", out.stderr


# ------------------------------------------------------------------ python -m probseg plot
@pytest.fixture(scope="module")
def folder_and_model(tmp_path_factory):
    from probseg.segmenters import get_segmenter

    base = tmp_path_factory.mktemp("plotcli")
    rng = np.random.default_rng(3)
    recs = [make_recording(i, rng) for i in range(3)]
    folder = base / "recs"
    save_recordings(folder, RecordingSet(recs, dt=DT, dof_names=["x", "y", "z"]))
    seg = get_segmenter("zvc", min_segment_samples=5, smooth_samples=2.0, tune=False)
    seg.fit([r.data for r in recs], [r.boundaries for r in recs], dt=DT)
    model = base / "zvc.npz"
    seg.save(model)
    return folder, model, recs


def test_plot_command_on_a_folder_recording(folder_and_model, tmp_path, capsys):
    folder, model, _ = folder_and_model
    png = tmp_path / "fig.png"
    argv = ["plot", "--model", str(model), "--folder", str(folder), "--name", "rec1"]
    assert probseg_main([*argv, "--out", str(png)]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["truth"] is True and info["proba"] is True and info["dt"] == DT
    img = imread(png)
    assert png.stat().st_size > 20_000 and img.shape[1] == 1100


def test_plot_command_on_a_csv_file_with_its_segments(folder_and_model, tmp_path, capsys):
    folder, model, recs = folder_and_model
    csv = folder / "rec0.csv"
    assert probseg_main(["plot", "--model", str(model), str(csv), "--out",
                         str(tmp_path / "a.png")]) == 0  # fmt: skip
    assert json.loads(capsys.readouterr().out)["truth"] is True
    bare = tmp_path / "bare.csv"
    bare.write_text(csv.read_text())
    assert probseg_main(["plot", "--model", str(model), str(bare), "--out",
                         str(tmp_path / "b.png")]) == 0  # fmt: skip
    assert json.loads(capsys.readouterr().out)["truth"] is False
    assert imread(tmp_path / "b.png").shape[1] == 1100


def test_plot_command_bad_input(folder_and_model, tmp_path, capsys):
    folder, model, recs = folder_and_model
    out = ["--out", str(tmp_path / "x.png")]
    rc = probseg_main(["plot", "--model", str(model), "--folder", str(folder), "--name",
                       "nope", *out])  # fmt: skip
    err = capsys.readouterr().err
    assert rc == 2 and "--name 'nope'" in err and "rec0" in err
    two = tmp_path / "two.csv"
    two.write_text("x,y\n" + "\n".join(f"{a},{b}" for a, b in recs[0].data[:, :2]) + "\n")
    assert probseg_main(["plot", "--model", str(model), str(two), *out]) == 2
    err = capsys.readouterr().err
    assert "expected 3 columns" in err and "found 2" in err and "two.csv" in err
    assert probseg_main(["plot", "--model", str(tmp_path / "none.npz"), str(two), *out]) == 2
    assert "--model" in capsys.readouterr().err
    assert probseg_main(["plot", "--model", str(model), *out]) == 2
    assert "RECORDING" in capsys.readouterr().err
    assert not (tmp_path / "x.png").exists()


def test_margins_come_from_the_headline_rows_when_the_result_lacks_them():
    from benchmarks.compare.visual import _margins_of

    ts = _test_set("t", 2, 5)
    want = Margins.for_set(ts, 0.25, None)  # a run scored at 0.25 s, margins not kept
    res = Result(test_sets={"t": ts})
    entry = SimpleNamespace(name="s", spec="s")
    res.rows += score_rows(entry, "train", ts, _pred(ts, 1), None, want, {})
    got = _margins_of(res, "t", ts)
    assert (got.headline, got.values, got.curve) == (0.25, want.values, want.curve)
    assert _margins_of(Result(test_sets={"t": ts}), "t", ts).headline == 0.1
