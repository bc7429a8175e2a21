"""Reports of a comparison: the console table, ``compare.csv``, ``compare.md`` and plots."""

from __future__ import annotations

import csv
import json
import math
import os
import platform
import sys
from pathlib import Path

import numpy as np

from benchmarks.compare.scoring import CSV_COLUMNS, Result


def _fmt(v, digits=3):
    """A table cell: ``–`` for a missing value or NaN, floats to ``digits`` digits."""
    if v is None or v == "":
        return "–"
    if isinstance(v, float):
        if math.isnan(v):
            return "–"
        return f"{v:.{digits}f}"
    return str(v)


def _interval(lo, hi) -> str:
    """``[lo, hi]`` of an interval, ``–`` when missing."""
    if lo in (None, "") or hi in (None, ""):
        return "–"
    return f"[{_fmt(float(lo), 2)}, {_fmt(float(hi), 2)}]"


def summary_rows(rows) -> list[dict]:
    """The rows that summarise a run: for a segmenter run with several seeds its
    ``seed = "mean"`` rows (the single seeds' rows stay in the CSV only)."""
    with_mean = {
        (r["train_set"], r["test_set"], r["segmenter"]) for r in rows if r.get("seed") == "mean"
    }
    return [
        r
        for r in rows
        if r.get("seed") == "mean"
        or (r["train_set"], r["test_set"], r["segmenter"]) not in with_mean
    ]


def headline_table(rows) -> tuple[list[str], list[list[str]]]:
    """Rows of the headline table: one per segmenter, training set and test set.

    A segmenter run with several seeds shows its summary over seeds (the
    mean, the range over seeds, the bootstrap interval of the mean); the
    rows of the single seeds stay in the CSV.
    """
    groups: dict = {}
    for r in summary_rows(rows):
        groups.setdefault((r["train_set"], r["test_set"], r["segmenter"]), []).append(r)
    header = ["segmenter", "train", "test", "P", "R", "F", "F 95% CI", "F over seeds"]
    header += ["F at other margins", "fit [s]", "predict [ms/traj]", "n_prim", "ARI"]
    out = []
    for (train, test, seg), rs in groups.items():
        head = next(r for r in rs if r["headline"])
        by = "; ".join(
            (f"{r['margin_s']} s" if r["margin_s"] != "" else f"{r['margin_samples']} samples")
            + f": {_fmt(r['f'], 2)}"
            for r in rs
            if not r["headline"]
        )
        pred = head["predict_s_per_traj"]
        n_seeds = head.get("n_seeds") or 1
        seeds = (
            f"{_fmt(float(head['f_seed_min']), 2)}–{_fmt(float(head['f_seed_max']), 2)} "
            f"({n_seeds} seeds)"
            if n_seeds not in ("", 1) and head.get("f_seed_min") not in (None, "")
            else "–"
        )
        out.append(
            [
                seg,
                train,
                test,
                _fmt(head["precision"]),
                _fmt(head["recall"]),
                _fmt(head["f"]),
                _interval(head.get("f_lo"), head.get("f_hi")),
                seeds,
                by,
                _fmt(head["fit_s"], 2),
                _fmt(None if pred in (None, "") else 1000 * pred, 2),
                _fmt(head["n_primitives"], 1)
                if isinstance(head["n_primitives"], float)
                else _fmt(head["n_primitives"]),
                _fmt(head["label_ari"]),
            ]
        )
    return header, out


def print_table(header, body) -> None:
    """Print the table with aligned columns."""
    widths = [max([len(h)] + [len(r[i]) for r in body]) for i, h in enumerate(header)]
    line = "  ".join(h.ljust(w) for h, w in zip(header, widths, strict=True))
    print(line)
    print("-" * len(line))
    for r in body:
        print("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)))


def write_csv(rows, path: Path) -> None:
    """``compare.csv``: every row with the columns of :data:`CSV_COLUMNS` (None as empty)."""
    import io

    from probseg._io import atomic_write_text

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_COLUMNS, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in CSV_COLUMNS})
    atomic_write_text(path, buf.getvalue())


def write_md(args, argv, header, body, result: Result, seconds: float, path: Path) -> None:
    """``compare.md``: the command, settings, threads, notes, the headline table, errors."""
    import probseg
    from probseg._io import atomic_write_text

    threads = f"OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', 'unset')}"
    if "torch" in sys.modules:
        threads += f", torch threads {sys.modules['torch'].get_num_threads()}"
    no_dt = (
        f"{args.margin_samples} samples"
        if args.margin_samples is not None
        else "2 % of the median segment length"
    )
    lines = [
        "# Segmenter comparison",
        "",
        f"- command: `{' '.join(['python -m benchmarks.compare', *argv])}`",
        f"- headline margin: {args.margin} s (data without dt: {no_dt}); P, R and F at "
        "the headline, F at the other margins beside them",
        f"- threads: {threads}, {os.cpu_count()} CPU cores visible, "
        f"Python {platform.python_version()}, probseg {probseg.__version__}",
        f"- total time: {seconds:.1f} s",
    ]
    if not args.real:
        lines.insert(
            3,
            f"- data: library {args.library}, {args.n_train} training and {args.n_test} test "
            f"tasks per regime ({args.regime}), seed {args.seed}, noise {args.noise}",
        )
    lines += [f"- {n}" for n in result.notes]
    lines += ["", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in body]
    if result.errors:
        lines += ["", "## Errors", ""] + [f"- {e}" for e in result.errors]
    atomic_write_text(path, "\n".join(lines) + "\n")


def plot_curves(result: Result, path: Path, headline_s: float) -> None:
    """F against the margin for every segmenter, one panel per training and test set."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = list(result.curves.items())
    if not panels:
        return
    n = len(panels)
    cols = min(n, 3)
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(4.6 * cols, 3.6 * rows), squeeze=False)
    for ax, ((train, test, in_s), lines) in zip(axes.flat, panels, strict=False):
        for name, curve in lines.items():
            x, f = curve[0], curve[1]
            (line,) = ax.plot(x, f, marker=".", ms=3, label=name)
            if len(curve) == 4:  # the bootstrap interval as a band
                ax.fill_between(x, curve[2], curve[3], color=line.get_color(), alpha=0.15, lw=0)
        if in_s:
            ax.axvline(headline_s, color="grey", lw=0.8, ls="--")
        ax.set_xlabel("margin [s]" if in_s else "margin [samples]")
        ax.set_ylabel("F")
        ax.set_ylim(0, 1.02)
        ax.set_title(test if train.startswith(test) else f"{test} (trained on {train})", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_tasks(dataset, path: Path, n: int = 3) -> None:
    """Plot the first ``n`` tasks' Cartesian coordinates and speed with their boundaries."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = min(n, len(dataset))
    fig, axes = plt.subplots(2, n, figsize=(5 * n, 5), squeeze=False, sharex="col")
    dt = dataset.dt or 1.0
    view = "cartesian" if "cartesian" in dataset.view_names else dataset.default_view
    for j in range(n):
        task = dataset[j]
        x = task[view].astype(np.float64)
        t = np.arange(len(x)) * dt
        for c, name in enumerate(dataset.dof_names[view]):
            axes[0, j].plot(t, x[:, c], label=name)
        speed = np.r_[0.0, np.linalg.norm(np.diff(x, axis=0), axis=1) / dt]
        axes[1, j].plot(t, speed, color="k", lw=1)
        for ax in axes[:, j]:
            for b in task.boundaries:
                ax.axvline(b * dt, color="tab:red", lw=0.8, ls="--")
        axes[0, j].set_title(" / ".join(task.labels), fontsize=7)
        axes[1, j].set_xlabel("time [s]" if dataset.dt else "sample")
    axes[0, 0].set_ylabel("position")
    axes[1, 0].set_ylabel("speed")
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_preview(ds, out: Path, library_summary: dict | None = None, seconds=None) -> None:
    """``dataset_summary.json`` and ``dataset_preview.png`` of a data set in ``out``."""
    summary = {"dataset": ds.summary()}
    if library_summary is not None:
        summary["library"] = library_summary
    if seconds is not None:
        summary["seconds"] = round(seconds, 3)
    out.mkdir(parents=True, exist_ok=True)
    (out / "dataset_summary.json").write_text(json.dumps(summary, indent=1, default=str))
    plot_tasks(ds, out / "dataset_preview.png")


#: the suite table's margin for data without dt: this fraction of the median segment
SUITE_NO_DT_FRACTION = 0.04


def suite_table(result: Result, margin_s: float) -> tuple[list[str], list[list[str]]]:
    """Folders x segmenters: F [95 % CI] at ``margin_s`` (data without dt: at 4 % of the
    median segment, with the 2 % figure beside it)."""
    segs = list(dict.fromkeys(r["segmenter"] for r in result.rows))
    sets = list(dict.fromkeys(r["test_set"] for r in result.rows))
    header = ["folder", "margin", *segs]
    summary = summary_rows(result.rows)
    body = []
    for ts in sets:
        m = result.margins.get(ts)
        if m is not None and not m.in_seconds:
            want = m.fractions.get(SUITE_NO_DT_FRACTION)
            also = m.fractions.get(0.02)
            label = f"4 % = {want} samples"
        else:
            want, also, label = margin_s, None, f"{margin_s} s"
        cells = []
        for seg in segs:
            rs = [r for r in summary if r["test_set"] == ts and r["segmenter"] == seg]
            key = "margin_s" if m is None or m.in_seconds else "margin_samples"
            hit = [r for r in rs if r[key] != "" and float(r[key]) == float(want)]
            if not hit:
                cells.append("–")
                continue
            r = hit[0]
            cell = f"{_fmt(r['f'], 3)} {_interval(r.get('f_lo'), r.get('f_hi'))}"
            if also is not None:
                low = [x for x in rs if x[key] != "" and float(x[key]) == float(also)]
                if low:
                    cell += f" (2 %: {_fmt(low[0]['f'], 3)})"
            if r.get("n_seeds") not in (None, "", 1):
                cell += f", {r['n_seeds']} seeds"
            cells.append(cell)
        body.append([ts, label, *cells])
    return header, body


def gap_table(result: Result) -> tuple[list[str], list[list[str]]]:
    """The sim-to-real gap: F on the stitched validation tasks (at the segmenter's own
    margin, its ``synthetic_val_f_``) beside F on the held-out recordings (headline
    margin), for every segmenter that reports one."""
    header = ["folder", "segmenter", "stitched validation F", "real F", "gap"]
    body = []
    for r in summary_rows(result.rows):
        syn = r.get("synthetic_val_f")
        if not r["headline"] or syn in (None, ""):
            continue
        f = r["f"]
        gap = float(syn) - float(f) if not math.isnan(float(f)) else math.nan
        body.append([r["test_set"], r["segmenter"], _fmt(float(syn)), _fmt(f), _fmt(gap)])
    return header, body


def write_suite(result: Result, margin_s: float, argv, seconds: float, path: Path) -> None:
    """``suite.md``: the folders x segmenters table of ``--real-suite``."""
    from probseg._io import atomic_write_text

    header, body = suite_table(result, margin_s)
    lines = [
        "# Real-recordings suite",
        "",
        f"- command: `{' '.join(['python -m benchmarks.compare', *argv])}`",
        "- leave-one-group-out per folder; F with its 95 % percentile-bootstrap interval "
        "over the held-out groups; several seeds: the mean over seeds",
        f"- total time: {seconds:.1f} s",
        "",
        "| " + " | ".join(header) + " |",
        "|" + "---|" * len(header),
    ]
    lines += ["| " + " | ".join(r) + " |" for r in body]
    g_header, g_body = gap_table(result)
    if g_body:
        lines += [
            "",
            "## Stitched validation F (the segmenter's own margin) beside real F (headline)",
            "",
            "| " + " | ".join(g_header) + " |",
            "|" + "---|" * len(g_header),
        ]
        lines += ["| " + " | ".join(r) + " |" for r in g_body]
    atomic_write_text(path, "\n".join(lines) + "\n")
