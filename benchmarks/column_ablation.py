"""F of a labelled segmenter on subsets of a folder's columns, leave one recording out.

Usage::

    python -m benchmarks.column_ablation FOLDER --segmenter em_changepoint
        --columns 'all=.' --columns 'pos=_(x|y|z)$' [--dt 0.0625] [--margin 8]
        [--param emission_weight=0.3]

Each ``--columns NAME=REGEX`` keeps the columns whose names match the
regular expression (``re.search``). For every subset and every recording
held out, the segmenter is fitted with labels on the other recordings and
scored on the held-out one (F within ``--margin`` samples); the program
prints the F of each fold, the micro-averaged F of the subset, the boundaries
predicted against the true ones, and the fit and predict time. ``--dt``
gives a folder without a sampling rate a time unit (as ``benchmarks.compare``
does with its effective dt); the default is the folder's own ``dt``.
A diagnostic: it says which columns a segmenter cannot use, not how well it
segments (that is ``benchmarks.compare``).
"""

from __future__ import annotations

import os

for _k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_k, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import re  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402


def column_subsets(names: list[str], specs: list[str]) -> dict[str, list[int]]:
    """``NAME=REGEX`` specs -> the indices of the matching columns, in order."""
    out: dict[str, list[int]] = {}
    for spec in specs:
        name, sep, pattern = spec.partition("=")
        if not sep or not name:
            raise ValueError(f"--columns expects NAME=REGEX; got {spec!r}")
        keep = [i for i, n in enumerate(names) if re.search(pattern, n)]
        if not keep:
            raise ValueError(f"--columns {spec!r} matches none of the columns {names}")
        out[name] = keep
    return out


def ablation(recset, subsets, segmenter, params, dt, margin) -> list[dict]:
    """One row per subset: per-fold F, micro F, counts and times (leave one recording out)."""
    from probseg.metrics import f_score
    from probseg.segmenters.base import get_segmenter

    recs = recset.recordings
    if len(recs) < 2:
        raise ValueError(
            f"leave one recording out needs two recordings; the folder has {len(recs)}"
        )
    rows = []
    for name, keep in subsets.items():
        per_fold, trues, preds, fit_s, pred_s = [], [], [], 0.0, 0.0
        for held in range(len(recs)):
            train = [i for i in range(len(recs)) if i != held]
            model = get_segmenter(segmenter, **params)
            t0 = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                model.fit(
                    [recs[i].data[:, keep] for i in train],
                    [recs[i].boundaries for i in train],
                    [recs[i].labels for i in train],
                    dt=dt,
                )
            t1 = time.perf_counter()
            pred = np.asarray(model.predict([recs[held].data[:, keep]], dt=dt)[0])
            pred_s += time.perf_counter() - t1
            fit_s += t1 - t0
            true = recs[held].boundaries
            per_fold.append(float(f_score([true], [pred], margin=margin).f))
            trues.append(true)
            preds.append(pred)
        rows.append(
            {
                "columns": name,
                "n_columns": len(keep),
                "f": float(f_score(trues, preds, margin=margin).f),
                "f_per_fold": per_fold,
                "predicted": int(sum(len(p) for p in preds)),
                "true": int(sum(len(t) for t in trues)),
                "fit_s": round(fit_s, 1),
                "predict_s": round(pred_s, 1),
            }
        )
        print(json.dumps(rows[-1]), flush=True)
    return rows


def main(argv=None) -> int:
    from probseg.cli import parse_settings
    from probseg.recordings import load_recordings

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("folder")
    ap.add_argument("--segmenter", default="em_changepoint")
    ap.add_argument("--columns", action="append", default=[], metavar="NAME=REGEX")
    ap.add_argument("--dt", type=float, default=None)
    ap.add_argument("--margin", type=int, default=8, help="samples (default 8)")
    ap.add_argument("--param", action="append", default=[], metavar="KEY=VALUE")
    args = ap.parse_args(argv)
    recset = load_recordings(args.folder)
    dt = args.dt if args.dt is not None else recset.dt
    subsets = column_subsets(list(recset.dof_names), args.columns or ["all=."])
    print(
        f"{args.folder}: {len(recset)} recordings, {args.segmenter}, dt {dt}, "
        f"margin {args.margin} samples, OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS')}"
    )
    ablation(recset, subsets, args.segmenter, parse_settings(args.param), dt, args.margin)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
