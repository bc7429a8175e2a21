"""Comparison on generated data: a stitched training and test set per regime.

Every segmenter is fitted on the training set of a regime and scored on its
test set and on the ``--test-data`` sets. Every (regime, segmenter) is one
job (:class:`FitJob`, run by :func:`fit_predict_job` on the executor of
``--executor``, :mod:`benchmarks.compare.executor`): the data sets are sent
to the workers once per regime, and the results are merged in the order of
regimes and segmenters, whatever order they finished in.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass
from pathlib import Path

from benchmarks.compare import fitting
from benchmarks.compare.data import TestSet, generated_set, library_name, regimes_of
from benchmarks.compare.executor import open_executor
from benchmarks.compare.fitting import fit_timed, predict_outputs, set_show_tracebacks
from benchmarks.compare.scoring import Margins, Result, curve_of, error_rows, score_rows


@dataclass(frozen=True)
class FitJob:
    """One segmenter on one regime: picklable inputs (the data travel beside it)."""

    entry: object  # segmenters.Entry
    train_set: str
    want_proba: bool  # predict_proba for the report's traces
    show_tracebacks: bool = False


def fit_predict_job(job: FitJob, train, tests) -> dict:
    """Fit ``job.entry`` on the data set ``train`` and predict every TestSet of ``tests``.

    Returns ``{"info": {"fit_s", "n_primitives", ...} or {"error"}, "tests":
    [predict_outputs per test set]}`` (``tests`` empty when the fit failed).
    """
    set_show_tracebacks(job.show_tracebacks)
    model, info = fit_timed(job.entry, lambda m: m.fit(train))
    if "error" in info:
        return {"info": info, "tests": []}
    return {"info": info, "tests": [predict_outputs(model, ts, job.want_proba) for ts in tests]}


def add_trained_rows(entry, info, train_set, tests, outs, margins_of, result: Result) -> None:
    """Rows, curves and traces of one fitted segmenter on every test set.

    ``outs``: :func:`~benchmarks.compare.fitting.predict_outputs` per test
    set (ignored when ``info`` holds the fit's ``error``). A test set scored
    by the models of several regimes keeps the first regime's trace.
    """
    if "error" in info:
        result.errors.append(f"{entry.name} on {train_set}: {info['error']}")
    for i, ts in enumerate(tests):
        margins = margins_of[ts.name]
        if "error" in info:
            result.rows += error_rows(entry, train_set, ts, margins, info)
            continue
        out = outs[i]
        if "error" in out:
            err = {**info, "error": out["error"]}
            result.errors.append(f"{entry.name} on {ts.name}: {err['error']}")
            result.rows += error_rows(entry, train_set, ts, margins, err)
            continue
        for note in out["notes"]:
            result.notes.append(f"{entry.name} on {note}")
        row_info = {**info, "predict_s_per_traj": out["predict_s"] / max(1, len(ts.X))}
        result.rows += score_rows(
            entry, train_set, ts, out["pred"], out["labels"], margins, row_info
        )
        result.add_curve(
            train_set, ts.name, entry.name, curve_of(ts, out["pred"], margins), margins.in_seconds
        )
        result.traces.setdefault(
            (ts.name, entry.name), {"pred": out["pred"], "proba": out["proba"]}
        )


def run_on_trained(entry, model, info, train_set, tests, margins_of, result, progress):
    """Score one fitted model on every test set (in this process)."""
    want = bool(getattr(model, "has_proba", False))
    outs = [] if "error" in info else [predict_outputs(model, ts, want, progress) for ts in tests]
    add_trained_rows(entry, info, train_set, tests, outs, margins_of, result)


def run_generated(args, entries, result: Result, out: Path, executor=None) -> dict:
    """Generated training and test sets per regime (+ --test-data).

    The fits run on ``executor``, by default the one ``args.executor`` names
    (serial without it). ``result.test_sets`` gets every test set and
    ``result.traces`` every segmenter's predictions on it (and its
    ``predict_proba``, float32, where it has one).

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
    summary = {}
    progress = not args.no_progress
    with contextlib.ExitStack() as stack:
        if executor is None:
            spec = getattr(args, "executor", None)
            executor = stack.enter_context(open_executor(spec, progress))
        extra = []
        for p in args.test_data or []:
            path = Path(p)
            if not path.is_file():
                raise FileNotFoundError(f"--test-data {p}: no such file")
            extra.append(TestSet.from_dataset(path.stem, SegmentationDataset.load(path)))
        regimes, jobs = [], []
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
            for ts in tests:
                result.test_sets.setdefault(ts.name, ts)
            margins_of = {
                ts.name: Margins.for_set(ts, args.margin, args.margin_samples) for ts in tests
            }
            train_set = f"{lname}-{regime}"
            regimes.append((train_set, tests, margins_of))
            data = (executor.share(train), executor.share(tests))
            for entry in entries:
                proba = bool(getattr(entry.cls, "has_proba", False))
                jobs.append((FitJob(entry, train_set, proba, fitting.SHOW_TRACEBACKS), *data))
        done: dict[int, dict] = dict(executor.run(fit_predict_job, jobs, desc="fits"))
    k = 0
    for train_set, tests, margins_of in regimes:
        for entry in entries:
            res = done[k]
            add_trained_rows(entry, res["info"], train_set, tests, res["tests"], margins_of, result)
            k += 1
    return summary
