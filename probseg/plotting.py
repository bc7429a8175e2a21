"""Figures of segmentations: a recording, its true segments and predicted boundaries.

:func:`plot_segmentation` draws one trajectory as a stack of panels that share
the time axis:

* the signals (the first ``max_channels`` columns), the true boundaries as
  dashed vertical lines and the true segments as shaded spans with their
  labels;
* one thin row per segmenter with its predicted boundaries as ticks (the
  true boundaries faint behind them, so a tick that misses shows at once);
* one panel per boundary-probability curve (``predict_proba``).

The figure is a plain :class:`matplotlib.figure.Figure` rendered with the Agg
canvas: nothing is shown on a display and pyplot's global state is not used.
matplotlib is imported inside the functions, so ``import probseg`` stays
light. :func:`save_png` writes a figure atomically.

The command ``python -m probseg plot`` (:mod:`probseg.cli_plot`) draws a
recording with the boundaries of a saved model::

    python -m probseg plot --model zvc.npz run_01.csv --out run_01.png
    python -m probseg plot --model zvc.npz --folder recordings/ --name run_01

A CSV/NPY/NPZ file is drawn with the truth of a ``NAME.segments.json``
beside it where there is one; a recording of a labelled-recordings folder
with its own segments. The model's ``predict_proba`` is drawn when it has one
(``has_proba``).
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from ._io import atomic_write_bytes
from ._validation import as_boundaries

__all__ = ["plot_segmentation", "save_png"]

#: heights (inches) of the panels of a segmentation figure
_SIGNAL_H, _ROW_H, _PROBA_H = 2.6, 0.34, 0.9
#: a segment narrower than this fraction of the recording gets no label text
_MIN_LABEL_FRACTION = 0.015


def _check_x(x) -> np.ndarray:
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2 or arr.shape[0] < 2 or arr.shape[1] < 1:
        raise ValueError(f"x must have shape (T, D) with T >= 2 and D >= 1; got {arr.shape}")
    return arr


def _check_dt(dt) -> float | None:
    if dt is None:
        return None
    try:
        value = float(dt)
    except (TypeError, ValueError):
        raise ValueError(f"dt must be a positive number of seconds or None; got {dt!r}") from None
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"dt must be a positive number of seconds or None; got {dt!r}")
    return value


def _label_colours(labels) -> dict:
    """One colour per distinct label, in sorted order (the same label, the same colour)."""
    from matplotlib import colormaps

    cmap = colormaps["tab20"]
    return {lab: cmap(k % 20) for k, lab in enumerate(sorted(set(labels)))}


def plot_segmentation(
    x,
    dt=None,
    truth=None,
    labels=None,
    rows=None,
    proba=None,
    title=None,
    fig=None,
    max_channels: int = 8,
    channel_names=None,
    notes=None,
    row_notes=None,
):
    """Draw one trajectory with its true segments and predicted boundaries.

    Parameters
    ----------
    x : array-like, shape (T, D) or (T,)
        The trajectory.
    dt : float, optional
        Sampling period in seconds; the time axis is in seconds, else in samples.
    truth : array-like of int, shape (n_b,), optional
        True interior boundaries ``0 < b < T``.
    labels : sequence of str, optional
        One label per true segment (``len(truth) + 1``); drawn as shaded spans.
    rows : dict of str to array-like of int, optional
        Predicted interior boundaries per segmenter, one row each, in order.
    proba : dict of str to array-like, shape (T,), optional
        Boundary probability per step, one panel each.
    title : str, optional
    fig : matplotlib.figure.Figure, optional
        An empty figure to draw into (its size is set); default a new one.
    max_channels : int
        At most this many columns are drawn (the first ones); the figure
        says so when there are more.
    channel_names : sequence of str, optional
        Names of the columns, for the legend.
    notes : sequence of str, optional
        Lines written under the panels (e.g. segmenters without a trace).
    row_notes : dict of str to str, optional
        A short text under a row's name (e.g. its F on this trajectory).

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    ValueError
        A bad shape, boundaries that are not sorted interior indices, a label
        count that does not match the boundaries, a probability curve of
        another length than ``x``; the message names the argument.
    """
    from matplotlib.figure import Figure
    from matplotlib.transforms import blended_transform_factory

    x = _check_x(x)
    dt = _check_dt(dt)
    n_steps, n_dofs = x.shape
    if int(max_channels) < 1:
        raise ValueError(f"max_channels must be >= 1; got {max_channels!r}")
    truth_b = None if truth is None else as_boundaries(truth, n_steps, "truth")
    if labels is not None:
        labels = [str(lab) for lab in labels]
        n_seg = (0 if truth_b is None else len(truth_b)) + 1
        if len(labels) != n_seg:
            raise ValueError(
                f"labels: expected one per true segment ({n_seg}, from {n_seg - 1} true "
                f"boundaries); got {len(labels)}"
            )
    row_b = {str(k): as_boundaries(v, n_steps, f"rows[{k!r}]") for k, v in dict(rows or {}).items()}
    curves = {}
    for k, v in dict(proba or {}).items():
        p = np.asarray(v, dtype=np.float64).reshape(-1)
        if p.shape != (n_steps,):
            raise ValueError(
                f"proba[{k!r}]: expected one value per step ({n_steps}); got shape {p.shape}"
            )
        curves[str(k)] = p
    if channel_names is not None and len(channel_names) != n_dofs:
        raise ValueError(f"channel_names: expected {n_dofs} names (one per column)")

    scale = dt if dt is not None else 1.0
    t = np.arange(n_steps) * scale
    n_drawn = min(n_dofs, int(max_channels))
    heights = [_SIGNAL_H] + [_ROW_H] * len(row_b) + [_PROBA_H] * len(curves)
    notes = list(notes or [])
    if n_drawn < n_dofs:
        notes.insert(0, f"{n_drawn} of {n_dofs} channels drawn (the first {n_drawn})")
    fig_h = sum(heights) + 0.9 + 0.18 * len(notes) + (0.3 if title else 0.0)
    if fig is None:
        fig = Figure(figsize=(11, fig_h), layout="constrained")
    else:
        if fig.axes:
            raise ValueError("fig: expected an empty figure to draw into")
        fig.set_size_inches(11, fig_h)
    axes = fig.subplots(len(heights), 1, sharex=True, squeeze=False, height_ratios=heights)[:, 0]

    ax = axes[0]
    names = list(channel_names) if channel_names is not None else [f"x{j}" for j in range(n_dofs)]
    for j in range(n_drawn):
        ax.plot(t, x[:, j], lw=0.9, label=str(names[j]))
    if labels is not None:
        starts = np.r_[0, truth_b if truth_b is not None else []].astype(np.int64)
        ends = np.r_[starts[1:], n_steps]
        colours = _label_colours(labels)
        along = blended_transform_factory(ax.transData, ax.transAxes)
        for s, e, lab in zip(starts, ends, labels, strict=True):
            ax.axvspan(s * scale, e * scale, color=colours[lab], alpha=0.18, lw=0)
            if (e - s) >= _MIN_LABEL_FRACTION * n_steps:
                ax.text(
                    (s + e) / 2 * scale, 0.97, lab, transform=along, ha="center", va="top",
                    fontsize=7, clip_on=True,
                )  # fmt: skip
    if truth_b is not None:
        for b in truth_b:
            ax.axvline(b * scale, color="k", lw=0.8, ls="--")
    ax.set_ylabel("signal")
    if n_drawn <= 10:
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0), frameon=False)
    ax.margins(x=0)
    if title:
        ax.set_title(str(title), fontsize=10)

    colours = [f"C{k % 10}" for k in range(len(row_b))]
    colour_of = dict(zip(row_b, colours, strict=True))
    for ax, (name, b) in zip(axes[1 : 1 + len(row_b)], row_b.items(), strict=True):
        if truth_b is not None:
            ax.vlines(truth_b * scale, 0, 1, color="0.75", lw=0.8)
        ax.vlines(b * scale, 0.1, 0.9, color=colour_of[name], lw=1.4)
        ax.set_ylim(0, 1)
        ax.set_yticks([])
        extra = (row_notes or {}).get(name)
        text = name if not extra else f"{name}\n{extra}"
        ax.set_ylabel(text, rotation=0, ha="right", va="center", fontsize=8)
    for k, (ax, (name, p)) in enumerate(zip(axes[1 + len(row_b) :], curves.items(), strict=True)):
        colour = colour_of.get(name, f"C{(len(row_b) + k) % 10}")
        if truth_b is not None:
            for b in truth_b:
                ax.axvline(b * scale, color="0.75", lw=0.8)
        ax.plot(t, p, color=colour, lw=0.9)
        top = float(np.max(p)) if p.size else 1.0
        ax.set_ylim(min(0.0, float(np.min(p))), max(1.0, top) * 1.05)
        ax.set_ylabel(f"P({name})", rotation=0, ha="right", va="center", fontsize=8)
    axes[-1].set_xlabel("time [s]" if dt is not None else "sample")
    axes[-1].set_xlim(t[0], t[-1])
    if notes:
        fig.supxlabel("\n".join(notes), fontsize=7, ha="left", x=0.01)
    return fig


def save_png(fig, path, dpi: int = 100) -> Path:
    """Render ``fig`` to PNG and write it to ``path`` atomically; returns the path."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    path = Path(path)
    atomic_write_bytes(path, buf.getvalue())
    return path
