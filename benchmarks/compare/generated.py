"""Comparison on generated data: a stitched training and test set per regime.

Every segmenter is fitted on the training set of a regime and scored on its
test set and on the ``--test-data`` sets.
"""

from __future__ import annotations

from pathlib import Path

from benchmarks.compare.data import TestSet, generated_set, library_name, regimes_of
from benchmarks.compare.fitting import (
    describe_failure,
    fit_timed,
    predict_labels_of,
    predict_timed,
    progress_bar,
)
from benchmarks.compare.scoring import Margins, Result, curve_of, error_rows, score_rows


def run_on_trained(entry, model, info, train_set, tests, margins_of, result, progress):
    """Score one fitted model on every test set."""
    for ts in tests:
        margins = margins_of[ts.name]
        if "error" in info:
            result.rows += error_rows(entry, train_set, ts, margins, info)
            continue
        try:
            pred, secs = predict_timed(model, ts, progress, f"{entry.name} on {ts.name}")
            labels = predict_labels_of(model, ts)
        except Exception as exc:  # one broken segmenter must not end the run
            err = {**info, "error": f"predict: {describe_failure(exc)}"}
            result.errors.append(f"{entry.name} on {ts.name}: {err['error']}")
            result.rows += error_rows(entry, train_set, ts, margins, err)
            continue
        row_info = {**info, "predict_s_per_traj": secs / max(1, len(ts.X))}
        result.rows += score_rows(entry, train_set, ts, pred, labels, margins, row_info)
        result.add_curve(
            train_set, ts.name, entry.name, curve_of(ts, pred, margins), margins.in_seconds
        )


def run_generated(args, entries, result: Result, out: Path) -> dict:
    """Generated training and test sets per regime (+ --test-data).

    Returns ``{"train": the first training set}`` (empty when no regime ran).
    """
    from probseg.data import SegmentationDataset
    from probseg.library import load_library
    from probseg.stitch import StitchConfig

    cache_dir = None if args.no_cache else Path(args.cache)
    lib_cache: dict = {}

    def lib_loader():
        if "lib" not in lib_cache:
            lib_cache["lib"] = load_library(args.library)
        return lib_cache["lib"]

    lname = library_name(args.library)
    extra = []
    for p in args.test_data or []:
        path = Path(p)
        if not path.is_file():
            raise FileNotFoundError(f"--test-data {p}: no such file")
        extra.append(TestSet.from_dataset(path.stem, SegmentationDataset.load(path)))
    summary = {}
    progress = not args.no_progress
    for regime in regimes_of(args.regime):
        cfg = StitchConfig(regime=regime, noise=args.noise)
        train, hit = generated_set(
            lib_loader,
            args.library,
            args.n_train,
            2 * args.seed,
            cfg,
            cache_dir,
            progress,
            args.workers,
        )
        result.notes.append(
            f"training set {lname}-{regime}: {len(train)} tasks"
            + (" (from the cache)" if hit else "")
        )
        tests = list(extra)
        if args.n_test > 0:
            test, hit = generated_set(
                lib_loader,
                args.library,
                args.n_test,
                2 * args.seed + 1,
                cfg,
                cache_dir,
                progress,
                args.workers,
            )
            result.notes.append(
                f"test set {lname}-{regime}: {len(test)} tasks"
                + (" (from the cache)" if hit else "")
            )
            tests.insert(0, TestSet.from_dataset(f"{lname}-{regime}", test))
        if not summary:
            summary = {"train": train}
        margins_of = {
            ts.name: Margins.for_set(ts, args.margin, args.margin_samples) for ts in tests
        }
        train_set = f"{lname}-{regime}"
        for entry in progress_bar(
            entries, desc=f"segmenters ({regime})", unit="seg", disable=not progress
        ):
            model, info = fit_timed(entry, lambda m, tr=train: m.fit(tr))
            if "error" in info:
                result.errors.append(f"{entry.name} on {train_set}: {info['error']}")
            run_on_trained(entry, model, info, train_set, tests, margins_of, result, progress)
    return summary
