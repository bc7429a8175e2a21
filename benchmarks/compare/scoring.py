"""Scores of a comparison: the margins of a test set and the long-form rows.

Data with a ``dt`` is scored at margins in seconds, data without one at
margins in samples derived from its median ground-truth segment length
(:meth:`Margins.for_set`). Every (segmenter, training set, test set, margin)
is one row with the columns :data:`CSV_COLUMNS`; :class:`Result` collects
the rows, the F-against-margin curves, the errors and the notes of a run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from benchmarks.compare.data import TestSet
from probseg.signal import median_segment_length

#: headline margin in seconds (the headline of every probseg report)
HEADLINE_MARGIN_S = 0.1
#: further margins reported beside the headline
EXTRA_MARGINS_S = (0.05, 0.25, 0.5)
#: margins of the F-against-margin plot
CURVE_MARGINS_S = tuple(round(0.02 * k, 2) for k in range(26))
#: margins for data without dt: fractions of the median segment length
NO_DT_FRACTIONS = (0.02, 0.04)

CSV_COLUMNS = [
    "segmenter",
    "spec",
    "train_set",
    "test_set",
    "n_test",
    "margin_s",
    "margin_samples",
    "headline",
    "precision",
    "recall",
    "f",
    "tp",
    "fp",
    "fn",
    "macro_f",
    "fit_s",
    "predict_s_per_traj",
    "n_primitives",
    "label_ari",
    "error",
]


@dataclass
class Margins:
    """Margins of one test set: seconds (with dt) or samples (without)."""

    values: list  # seconds or samples
    headline: float | int
    in_seconds: bool
    curve: list

    @classmethod
    def for_set(cls, ts: TestSet, margin_s: float, margin_samples: int | None) -> Margins:
        """The margins of ``ts``: ``margin_s`` and the extra ones, or samples.

        Without a ``dt``: 2 % and 4 % of the median segment length (rounded,
        at least one sample), the headline ``margin_samples`` where given,
        else the 2 % one.
        """
        if ts.has_dt:
            vals = sorted({float(margin_s), *EXTRA_MARGINS_S})
            curve = sorted({*CURVE_MARGINS_S, *vals})
            return cls(vals, float(margin_s), True, curve)
        med = median_segment_length(ts.boundaries, [len(x) for x in ts.X])
        fr = [max(1, int(round(f * med))) for f in NO_DT_FRACTIONS]
        head = int(margin_samples) if margin_samples is not None else fr[0]
        vals = sorted({head, *fr})
        top = max(max(vals) * 2, 5)
        return cls(vals, head, False, list(range(0, top + 1)))

    def kwargs(self, value, dt) -> dict:
        """Keyword arguments of :func:`probseg.metrics.f_score` for one margin."""
        if self.in_seconds:
            return {"margin_s": float(value), "dt": dt}
        return {"margin": int(value)}


@dataclass
class Result:
    """What a comparison run collects: rows, curves, errors and notes."""

    rows: list = field(default_factory=list)
    curves: dict = field(default_factory=dict)  # (train_set, test_set) -> {segmenter: (x, f)}
    errors: list = field(default_factory=list)
    notes: list = field(default_factory=list)

    def add_curve(self, train_set, test_set, name, xy, in_seconds):
        self.curves.setdefault((train_set, test_set, in_seconds), {})[name] = xy


def score_rows(entry, train_set, ts: TestSet, pred, pred_labels, margins, info) -> list[dict]:
    """Long-form rows (one per margin) of one segmenter on one test set."""
    from probseg.metrics import f_score, label_scores

    ari = None
    if pred_labels is not None:
        try:
            ari = label_scores(
                ts.boundaries, ts.labels, pred, pred_labels, [len(x) for x in ts.X]
            ).ari
        except ValueError as exc:
            info.setdefault("error", f"labels: {exc}")
    rows = []
    for m in margins.values:
        s = f_score(ts.boundaries, pred, **margins.kwargs(m, ts.dt))
        rows.append(
            {
                "segmenter": entry.name,
                "spec": entry.spec,
                "train_set": train_set,
                "test_set": ts.name,
                "n_test": len(ts.X),
                "margin_s": m if margins.in_seconds else "",
                "margin_samples": s.margin if s.margin is not None else "",
                "headline": m == margins.headline,
                "precision": s.precision,
                "recall": s.recall,
                "f": s.f,
                "tp": s.tp,
                "fp": s.fp,
                "fn": s.fn,
                "macro_f": s.macro_f,
                "fit_s": info.get("fit_s"),
                "predict_s_per_traj": info.get("predict_s_per_traj"),
                "n_primitives": info.get("n_primitives"),
                "label_ari": ari,
                "error": info.get("error", ""),
            }
        )
    return rows


def error_rows(entry, train_set, ts: TestSet, margins, info) -> list[dict]:
    """Rows (one per margin) of a segmenter that failed on a test set: NaN scores."""
    rows = []
    for m in margins.values:
        rows.append(
            {
                **{c: "" for c in CSV_COLUMNS},
                "segmenter": entry.name,
                "spec": entry.spec,
                "train_set": train_set,
                "test_set": ts.name,
                "n_test": len(ts.X),
                "margin_s": m if margins.in_seconds else "",
                "margin_samples": "" if margins.in_seconds else m,
                "headline": m == margins.headline,
                "precision": math.nan,
                "recall": math.nan,
                "f": math.nan,
                "fit_s": info.get("fit_s", ""),
                "error": info["error"],
            }
        )
    return rows


def curve_of(ts: TestSet, pred, margins: Margins):
    """F against the margins of the plot: ``(margins, f)``."""
    from probseg.metrics import f_score_curve

    if margins.in_seconds:
        c = f_score_curve(ts.boundaries, pred, margins_s=margins.curve, dt=ts.dt)
    else:
        c = f_score_curve(ts.boundaries, pred, margins=margins.curve)
    return list(margins.curve), c.f.tolist()
