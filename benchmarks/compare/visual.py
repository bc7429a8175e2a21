"""The visual report of a comparison: ``OUT/report.html`` with its figures in ``OUT/report/``.

:func:`write_report` writes one static HTML page (no server, no JavaScript)
that shows, beside the numbers of ``compare.md``:

* the headline table (:func:`benchmarks.compare.report.headline_table`);
* per test set, F against the margin for every segmenter with its 95 %
  bootstrap interval as a band (the intervals of ``result.curves``; a curve
  stored without them gets them from the segmenter's trace, over the test
  trajectories);
* per test set, one figure per drawn trajectory
  (:func:`probseg.plotting.plot_segmentation`): the signals with the true
  segments, one row of boundaries per segmenter (its F on that trajectory at
  the headline margin in the row's name) and the boundary probabilities of
  the segmenters that have them. At most ``max_per_set`` trajectories per
  test set are drawn, evenly spaced over the set (:func:`pick_indices`), so
  the same run draws the same ones.

A segmenter without a trace in ``result.traces`` (it failed, or its runner
keeps none) has no row; the page and the figure say so. Figure files have
names made of the test set and the trajectory index
(``report/SET-traj0007.png``, ``report/SET-f_vs_margin.png``); PNG files in
``report/`` that the run did not write (from an earlier, larger run) are
removed, so the folder holds what the page links. Every file is written
atomically.
"""

from __future__ import annotations

import html
import re
from pathlib import Path

import numpy as np

from benchmarks.compare.report import headline_table
from benchmarks.compare.scoring import HEADLINE_MARGIN_S, Margins, Result, curve_of

#: the page and the folder of its figures, inside the output folder
REPORT_FILE = "report.html"
FIGURE_DIR = "report"
#: resolution of the figures
DPI = 90

_STYLE = """
body { font-family: sans-serif; margin: 1.5em auto; max-width: 1100px; color: #222; }
table { border-collapse: collapse; font-size: 0.85em; margin: 0.8em 0; }
th, td { border: 1px solid #bbb; padding: 0.2em 0.5em; text-align: left; }
th { background: #eee; }
img { max-width: 100%; border: 1px solid #ddd; }
figure { margin: 1.2em 0; }
figcaption { font-size: 0.85em; color: #444; }
.note { font-size: 0.85em; color: #555; }
"""


def pick_indices(n: int, k: int) -> list[int]:
    """``k`` of the indices ``0 .. n - 1``, evenly spaced (all of them when ``n <= k``)."""
    if n <= k:
        return list(range(n))
    if k <= 0:
        return []
    return [int(i) for i in np.round(np.linspace(0, n - 1, k)).astype(np.int64)]


def _slugs(names) -> dict[str, str]:
    """A file-name-safe, distinct slug per name (a suffix where two would collide)."""
    out: dict[str, str] = {}
    used: set[str] = set()
    for name in names:
        base = re.sub(r"[^A-Za-z0-9_.-]+", "_", str(name)).strip("._") or "set"
        slug, k = base, 2
        while slug in used:
            slug, k = f"{base}-{k}", k + 1
        used.add(slug)
        out[name] = slug
    return out


def _test_set_names(result: Result) -> list[str]:
    """Test sets in the order they ran: those with data first, then any only scored."""
    names = list(result.test_sets)
    names += [r["test_set"] for r in result.rows]
    names += [key[1] for key in result.curves]
    return list(dict.fromkeys(names))


def _segmenters_of(result: Result, test: str) -> list[str]:
    """Segmenters scored on ``test`` (rows first, then those with only a trace)."""
    names = [r["segmenter"] for r in result.rows if r["test_set"] == test]
    names += [seg for (ts, seg) in result.traces if ts == test]
    return list(dict.fromkeys(names))


def _margins_of(result: Result, test: str, ts):
    """The margins of ``test``: ``result.margins``, else rebuilt from its headline row.

    The headline row names the margin the run was scored at (seconds, or
    samples for data without ``dt``); without rows the default headline is used.
    """
    if test in result.margins:
        return result.margins[test]
    if ts is None:
        return None
    head = next((r for r in result.rows if r["test_set"] == test and r["headline"]), None)
    if head is not None and ts.has_dt and head.get("margin_s") not in (None, ""):
        return Margins.for_set(ts, float(head["margin_s"]), None)
    if head is not None and not ts.has_dt and head.get("margin_samples") not in (None, ""):
        return Margins.for_set(ts, HEADLINE_MARGIN_S, int(head["margin_samples"]))
    return Margins.for_set(ts, HEADLINE_MARGIN_S, None)


def _checked_trace(result: Result, test: str, seg: str, n_traj: int):
    """``(pred, proba, problem)``: the trace of ``seg`` on ``test``, or why it is not drawn."""
    trace = result.traces.get((test, seg))
    if trace is None:
        return None, None, "no trace"
    pred = trace.get("pred")
    if pred is None or len(pred) != n_traj:
        got = "none" if pred is None else len(pred)
        return None, None, f"trace holds {got} predictions for {n_traj} trajectories"
    proba = trace.get("proba")
    if proba is not None and len(proba) != n_traj:
        proba = None
    return pred, proba, None


def _trajectory_f(ts, i: int, pred, margins) -> float | None:
    """F of one trajectory at the headline margin (None when it cannot be scored)."""
    from probseg.metrics import f_score

    if margins is None:
        return None
    try:
        sc = f_score([ts.boundaries[i]], [pred], **margins.kwargs(margins.headline, ts.dt_of(i)))
    except ValueError:
        return None
    return float(sc.f)


def _margin_text(margins) -> str:
    if margins is None:
        return ""
    unit = "s" if margins.in_seconds else "samples"
    return f"{margins.headline} {unit}"


def _trajectory_figure(result: Result, ts, i: int, segs, margins, path: Path) -> list[str]:
    """Draw trajectory ``i`` of ``ts`` to ``path``; returns the notes of the figure."""
    from probseg._validation import as_boundaries
    from probseg.plotting import plot_segmentation, save_png

    x = np.asarray(ts.X[i])
    n_steps = len(x)
    rows, proba, scores, notes = {}, {}, {}, []
    for seg in segs:
        pred, prob, problem = _checked_trace(result, ts.name, seg, len(ts.X))
        if problem is not None:
            notes.append(f"{seg}: {problem}")
            continue
        try:
            b = as_boundaries(pred[i], n_steps, f"{seg} trajectory {i}")
        except ValueError as exc:
            notes.append(f"{seg}: not drawn ({exc})")
            continue
        f = _trajectory_f(ts, i, b, margins)
        if f is not None:
            scores[seg] = f"F {f:.2f}"
        rows[seg] = b
        if prob is not None:
            p = np.asarray(prob[i], dtype=np.float64).reshape(-1)
            if p.shape == (n_steps,):
                proba[seg] = p
            else:
                notes.append(f"{seg}: probability of {p.size} steps for {n_steps}; not drawn")
    labels = ts.labels[i] if ts.labels is not None else None
    if labels is not None and len(labels) != len(ts.boundaries[i]) + 1:
        labels = None
    names = getattr(ts, "names", None)
    what = names[i] if names is not None and len(names) == len(ts.X) else f"trajectory {i}"
    if margins is not None and rows:
        notes.append(f"F per trajectory at the headline margin {_margin_text(margins)}")
    fig = plot_segmentation(
        x, dt=ts.dt_of(i), truth=ts.boundaries[i], labels=labels, rows=rows, proba=proba,
        title=f"{ts.name}: {what}", notes=notes, row_notes=scores,
        channel_names=_channels_of(ts, x.shape[1]),
    )  # fmt: skip
    save_png(fig, path, dpi=DPI)
    return notes


def _channels_of(ts, n_columns: int):
    """The test set's column names where it has one per column, else None."""
    channels = getattr(ts, "channels", None)
    return list(channels) if channels is not None and len(channels) == n_columns else None


def _curves_of(result: Result, test: str, ts) -> list[tuple[str, dict]]:
    """``[(training set, {segmenter: (x, f, lo, hi)})]`` of ``test``, intervals filled in.

    A curve stored as ``(x, f)`` gets its interval from the segmenter's trace
    (a bootstrap over the test trajectories, :func:`curve_of`); without a
    trace it is drawn without one. A test set without stored curves but with
    traces gets its curves from them.
    """
    margins = _margins_of(result, test, ts)
    panels = []
    for (train, name, _in_s), lines in result.curves.items():
        if name != test:
            continue
        filled = {}
        for seg, curve in lines.items():
            if len(curve) == 2 and ts is not None and margins is not None:
                pred, _p, problem = _checked_trace(result, test, seg, len(ts.X))
                if problem is None:
                    x, f, lo, hi = curve_of(ts, [list(pred)], margins)
                    if list(x) == list(curve[0]):
                        curve = (x, curve[1], lo, hi)
            filled[seg] = curve
        panels.append((train, filled))
    if not panels and ts is not None and margins is not None:
        lines = {}
        for seg in _segmenters_of(result, test):
            pred, _p, problem = _checked_trace(result, test, seg, len(ts.X))
            if problem is None:
                lines[seg] = curve_of(ts, [list(pred)], margins)
        if lines:
            panels.append(("", lines))
    return panels


def _curve_figure(test: str, panels, margins, path: Path) -> None:
    """F against the margin, one panel per training set, intervals as bands."""
    from matplotlib.figure import Figure

    from probseg.plotting import save_png

    n = len(panels)
    fig = Figure(figsize=(5.2 * n, 3.8), layout="constrained")
    axes = fig.subplots(1, n, squeeze=False)[0]
    in_s = margins.in_seconds if margins is not None else True
    for ax, (train, lines) in zip(axes, panels, strict=True):
        for k, (seg, curve) in enumerate(lines.items()):
            x, f = np.asarray(curve[0], dtype=float), np.asarray(curve[1], dtype=float)
            colour = f"C{k % 10}"
            ax.plot(x, f, marker=".", ms=3, color=colour, label=seg)
            if len(curve) == 4:
                lo = np.asarray(curve[2], dtype=float)
                hi = np.asarray(curve[3], dtype=float)
                ax.fill_between(x, lo, hi, color=colour, alpha=0.18, lw=0)
        if margins is not None:
            ax.axvline(margins.headline, color="grey", lw=0.8, ls="--")
        ax.set_xlabel("margin [s]" if in_s else "margin [samples]")
        ax.set_ylabel("F")
        ax.set_ylim(0, 1.02)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
        trained = f" (trained on {train})" if train and not train.startswith(test) else ""
        ax.set_title(f"{test}{trained}", fontsize=9)
    save_png(fig, path, dpi=DPI)


def _table_html(header, body) -> str:
    e = html.escape
    head = "".join(f"<th>{e(str(h))}</th>" for h in header)
    rows = "".join("<tr>" + "".join(f"<td>{e(str(c))}</td>" for c in r) + "</tr>" for r in body)
    return f"<table>\n<thead><tr>{head}</tr></thead>\n<tbody>{rows}</tbody>\n</table>"


def _img_html(rel: str, alt: str, caption: str | None = None) -> str:
    e = html.escape
    img = f'<a href="{e(rel)}"><img src="{e(rel)}" alt="{e(alt)}"></a>'
    cap = f"<figcaption>{e(caption)}</figcaption>" if caption else ""
    return f"<figure>{img}{cap}</figure>"


def write_report(result: Result, out_dir, max_per_set: int = 6) -> Path:
    """Write ``out_dir/report.html`` and its figures in ``out_dir/report/``.

    Parameters
    ----------
    result : Result
        A finished comparison: its rows, curves, margins, test sets and traces.
    out_dir : str or Path
        The output folder of the comparison.
    max_per_set : int
        Trajectories drawn per test set at most (evenly spaced; 0: none).

    Returns
    -------
    Path
        The page.
    """
    from probseg._io import atomic_write_text

    if isinstance(max_per_set, bool) or int(max_per_set) != max_per_set or max_per_set < 0:
        raise ValueError(f"max_per_set must be an integer >= 0; got {max_per_set!r}")
    out_dir = Path(out_dir)
    fig_dir = out_dir / FIGURE_DIR
    fig_dir.mkdir(parents=True, exist_ok=True)
    e = html.escape
    tests = _test_set_names(result)
    slugs = _slugs(tests)
    written: set[str] = set()
    sections = []
    for test in tests:
        ts = result.test_sets.get(test)
        margins = _margins_of(result, test, ts)
        segs = _segmenters_of(result, test)
        part = [f'<h2 id="{e(slugs[test])}">{e(test)}</h2>']
        panels = _curves_of(result, test, ts)
        if panels:
            name = f"{slugs[test]}-f_vs_margin.png"
            _curve_figure(test, panels, margins, fig_dir / name)
            written.add(name)
            part.append(
                '<p class="note">F against the margin; the bands are 95 % bootstrap '
                "intervals (over the held-out groups of a cross-validation, else over the "
                "test trajectories); the dashed line is the headline margin.</p>"
            )
            part.append(_img_html(f"{FIGURE_DIR}/{name}", f"F against margin on {test}"))
        if ts is None:
            part.append('<p class="note">No trajectories of this test set were kept.</p>')
            sections.append("\n".join(part))
            continue
        untraced = [s for s in segs if (test, s) not in result.traces]
        if untraced:
            part.append(
                f'<p class="note">Without a trace (not drawn): {e(", ".join(untraced))}.</p>'
            )
        picked = pick_indices(len(ts.X), int(max_per_set))
        part.append(
            f'<p class="note">{len(picked)} of {len(ts.X)} trajectories drawn, evenly spaced '
            "over the set.</p>"
        )
        for i in picked:
            name = f"{slugs[test]}-traj{i:04d}.png"
            _trajectory_figure(result, ts, i, segs, margins, fig_dir / name)
            written.add(name)
            n_true = len(ts.boundaries[i])
            caption = f"{test}, trajectory {i}: {len(ts.X[i])} samples, {n_true} true boundaries"
            part.append(_img_html(f"{FIGURE_DIR}/{name}", f"{test} trajectory {i}", caption))
        sections.append("\n".join(part))
    for stale in fig_dir.glob("*.png"):
        if stale.name not in written:
            stale.unlink()

    header, body = headline_table(result.rows)
    lines = [
        "<!DOCTYPE html>",
        '<html lang="en">',
        '<head><meta charset="utf-8"><title>Segmenter comparison</title>',
        f"<style>{_STYLE}</style></head>",
        "<body>",
        "<h1>Segmenter comparison</h1>",
    ]
    if result.notes:
        lines.append("<ul>" + "".join(f"<li>{e(str(n))}</li>" for n in result.notes) + "</ul>")
    lines.append("<h2>Headline</h2>")
    lines.append(_table_html(header, body) if body else "<p>No scores.</p>")
    if result.errors:
        lines.append("<h2>Errors</h2>")
        lines.append("<ul>" + "".join(f"<li>{e(str(x))}</li>" for x in result.errors) + "</ul>")
    if tests:
        toc = "".join(f'<li><a href="#{e(slugs[t])}">{e(t)}</a></li>' for t in tests)
        lines.append(f"<h2>Test sets</h2><ul>{toc}</ul>")
    lines += sections
    lines += ["</body>", "</html>"]
    path = out_dir / REPORT_FILE
    atomic_write_text(path, "\n".join(lines) + "\n")
    return path
