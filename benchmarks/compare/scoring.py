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
    "seed",
    "n_seeds",
    "f_lo",
    "f_hi",
    "f_seed_min",
    "f_seed_max",
    "synthetic_val_f",
]

#: resamples and coverage of the bootstrap interval of every F (over test
#: trajectories, or over the held-out groups of a cross-validation)
BOOTSTRAP_N = 2000
BOOTSTRAP_LEVEL = 0.95


@dataclass
class Margins:
    """Margins of one test set: seconds (with dt) or samples (without)."""

    values: list  # seconds or samples
    headline: float | int
    in_seconds: bool
    curve: list
    #: data without dt: samples of each fraction of NO_DT_FRACTIONS
    fractions: dict = field(default_factory=dict)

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
        return cls(
            vals, head, False, list(range(0, top + 1)), dict(zip(NO_DT_FRACTIONS, fr, strict=True))
        )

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
    margins: dict = field(default_factory=dict)  # test set -> Margins
    #: test set name -> TestSet (the data the visual report draws)
    test_sets: dict = field(default_factory=dict)
    #: (test set name, segmenter name) -> {"pred": [array per trajectory],
    #: "proba": [array per trajectory] or None}; the first seed's run
    traces: dict = field(default_factory=dict)

    def add_curve(self, train_set, test_set, name, xy, in_seconds):
        self.curves.setdefault((train_set, test_set, in_seconds), {})[name] = xy


def score_rows(
    entry, train_set, ts: TestSet, pred, pred_labels, margins, info, groups=None, seed=None
) -> list[dict]:
    """Long-form rows (one per margin) of one segmenter on one test set.

    ``f_lo``/``f_hi`` bound F by a percentile bootstrap over the test
    trajectories, or over ``groups`` (one key per trajectory: recordings
    held out together are drawn together); ``seed`` is the segmenter's seed
    when the comparison runs several.
    """
    return seed_rows(entry, train_set, ts, [pred], [pred_labels], margins, info, groups, [seed])


def seed_rows(
    entry, train_set, ts: TestSet, preds, labels, margins, info, groups=None, seeds=(None,)
) -> list[dict]:
    """Rows (one per margin) of one segmenter run with one or several seeds.

    With several seeds the row holds the mean over seeds of P, R, F (micro
    over the test set), of TP, FP, FN and of the label ARI; ``f_seed_min``
    and ``f_seed_max`` the range of F over seeds; and the bootstrap interval
    of the mean F (every resample scores all seeds on the same drawn units).
    """
    from probseg.metrics import bootstrap_f_interval, f_score, label_scores

    aris = []
    for lab, pred in zip(labels, preds, strict=True):
        if lab is None:
            continue
        try:
            aris.append(
                label_scores(ts.boundaries, ts.labels, pred, lab, [len(x) for x in ts.X]).ari
            )
        except ValueError as exc:
            info.setdefault("error", f"labels: {exc}")
    ari = float(sum(aris) / len(aris)) if aris else None
    several = len(preds) > 1
    rows = []
    for m in margins.values:
        scores = [f_score(ts.boundaries, pred, **margins.kwargs(m, ts.dt)) for pred in preds]
        per = [sc.per_trajectory for sc in scores]
        lo, hi = bootstrap_f_interval(
            [p.tp for p in per],
            [p.fp for p in per],
            [p.fn for p in per],
            groups,
            n_boot=BOOTSTRAP_N,
            level=BOOTSTRAP_LEVEL,
        )
        fs = [sc.f for sc in scores]

        def mean(attr, scores=scores):
            vals = [getattr(sc, attr) for sc in scores]
            return float(sum(vals) / len(vals)) if several else vals[0]

        rows.append(
            {
                **_row_head(entry, train_set, ts, margins, m),
                "margin_samples": scores[0].margin if scores[0].margin is not None else "",
                "precision": mean("precision"),
                "recall": mean("recall"),
                "f": mean("f"),
                "tp": mean("tp"),
                "fp": mean("fp"),
                "fn": mean("fn"),
                "macro_f": mean("macro_f"),
                "fit_s": info.get("fit_s"),
                "predict_s_per_traj": info.get("predict_s_per_traj"),
                "n_primitives": info.get("n_primitives"),
                "label_ari": ari,
                "error": info.get("error", ""),
                "seed": "mean" if several else ("" if seeds[0] is None else seeds[0]),
                "n_seeds": len(preds),
                "f_lo": lo,
                "f_hi": hi,
                "f_seed_min": min(fs) if several else "",
                "f_seed_max": max(fs) if several else "",
                "synthetic_val_f": info.get("synthetic_val_f"),
            }
        )
    return rows


def _row_head(entry, train_set, ts: TestSet, margins, m) -> dict:
    """The columns that name a row: segmenter, sets, margin."""
    return {
        "segmenter": entry.name,
        "spec": entry.spec,
        "train_set": train_set,
        "test_set": ts.name,
        "n_test": len(ts.X),
        "margin_s": m if margins.in_seconds else "",
        "headline": m == margins.headline,
    }


def error_rows(entry, train_set, ts: TestSet, margins, info) -> list[dict]:
    """Rows (one per margin) of a segmenter that failed on a test set: NaN scores."""
    rows = []
    for m in margins.values:
        rows.append(
            {
                **{c: "" for c in CSV_COLUMNS},
                **_row_head(entry, train_set, ts, margins, m),
                "margin_samples": "" if margins.in_seconds else m,
                "precision": math.nan,
                "recall": math.nan,
                "f": math.nan,
                "fit_s": info.get("fit_s", ""),
                "error": info["error"],
            }
        )
    return rows


def curve_of(ts: TestSet, preds, margins: Margins, groups=None):
    """F against the margins of the plot, with its bootstrap interval.

    ``preds``: the predictions of one run, or a list of runs (seeds) whose F
    is averaged. Returns ``(margins, f, f_lo, f_hi)``.
    """
    from probseg.metrics import bootstrap_f_interval, f_score

    runs = preds if preds and isinstance(preds[0], list) else [preds]
    f, lo, hi = [], [], []
    for m in margins.curve:
        kw = {"margin_s": float(m), "dt": ts.dt} if margins.in_seconds else {"margin": int(m)}
        scores = [f_score(ts.boundaries, p, **kw) for p in runs]
        per = [sc.per_trajectory for sc in scores]
        a, b = bootstrap_f_interval(
            [p.tp for p in per],
            [p.fp for p in per],
            [p.fn for p in per],
            groups,
            n_boot=BOOTSTRAP_N // 4,
            level=BOOTSTRAP_LEVEL,
        )
        f.append(float(sum(sc.f for sc in scores) / len(scores)))
        lo.append(a)
        hi.append(b)
    return list(margins.curve), f, lo, hi
