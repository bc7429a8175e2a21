"""Fitting and predicting one segmenter, timed, with its failures caught.

A segmenter that fails does not end the comparison: :func:`fit_timed` and the
callers of :func:`predict_timed` turn the exception into a one-line ``error``
(:func:`describe_failure`), and the run goes on without that segmenter.
"""

from __future__ import annotations

import sys
import time
import traceback

from benchmarks.compare.data import TestSet

#: trajectories per predict call (for the progress bar)
PREDICT_CHUNK = 10

#: print full tracebacks of failing segmenters (``--traceback``)
SHOW_TRACEBACKS = False


def set_show_tracebacks(show: bool) -> None:
    """Whether :func:`describe_failure` prints the traceback of the failure."""
    global SHOW_TRACEBACKS
    SHOW_TRACEBACKS = bool(show)


def progress_bar(iterable=None, **kwargs):
    """A tqdm bar on stderr that disappears when done."""
    from tqdm import tqdm

    kwargs.setdefault("leave", False)
    kwargs.setdefault("file", sys.stderr)
    return tqdm(iterable, **kwargs)


def describe_failure(exc: BaseException) -> str:
    """One line naming a segmenter's failure (the run goes on without it)."""
    if SHOW_TRACEBACKS:
        traceback.print_exc(file=sys.stderr)
    msg = f"{type(exc).__name__}: {exc}".splitlines()[0][:300]
    if "no dt" in msg:
        msg += " (for data without dt, give such settings in samples: --param SEG.KEY=VALUE)"
    return msg


def n_primitives_of(model):
    """Primitives a fitted model knows: ``n_primitives_``, its ``library_`` or its ``classes_``."""
    n = getattr(model, "n_primitives_", None)
    if n is None:
        n = getattr(getattr(model, "library_", None), "n_primitives", None)
    if n is None and getattr(model, "has_labels", False) and getattr(model, "classes_", None):
        n = len(model.classes_)
    return None if n is None else int(n)


def fit_timed(entry, fit):
    """Build, fit (timed) and describe a model; errors become an ``error`` entry.

    ``fit(model)`` fits the model built by ``entry``; returns the model and
    a dict with ``fit_s`` and ``n_primitives``, or with ``error``.
    """
    info: dict = {}
    model = None
    try:
        model = entry.make()
        t0 = time.perf_counter()
        fit(model)
        info["fit_s"] = time.perf_counter() - t0
        info["n_primitives"] = n_primitives_of(model)
        syn = getattr(model, "synthetic_val_f_", None)
        if syn is not None:  # F on the stitched validation tasks (sim-to-real gap)
            info["synthetic_val_f"] = float(syn)
    except Exception as exc:
        info["error"] = f"fit: {describe_failure(exc)}"
    return model, info


def predict_timed(model, ts: TestSet, progress: bool, desc: str):
    """Predict a test set in chunks (progress bar); returns (pred, seconds)."""
    pred: list = []
    total = 0.0
    n = len(ts.X)
    with progress_bar(total=n, desc=desc, unit="traj", disable=not progress) as bar:
        for lo in range(0, n, PREDICT_CHUNK):
            hi = min(n, lo + PREDICT_CHUNK)
            dts = {ts.dt_of(i) for i in range(lo, hi)}
            if len(dts) == 1:
                t0 = time.perf_counter()
                pred += model.predict(ts.X[lo:hi], dt=dts.pop())
                total += time.perf_counter() - t0
            else:
                for i in range(lo, hi):
                    t0 = time.perf_counter()
                    pred += model.predict([ts.X[i]], dt=ts.dt_of(i))
                    total += time.perf_counter() - t0
            bar.update(hi - lo)
    return pred, total


def predict_labels_of(model, ts: TestSet):
    """Segment labels of every test trajectory, or None for a model without labels."""
    if not getattr(model, "has_labels", False):
        return None
    out = []
    for i, x in enumerate(ts.X):
        out += model.predict_labels([x], dt=ts.dt_of(i))
    return out


def proba_of(model, ts: TestSet) -> list:
    """``model.predict_proba`` of every test trajectory, float32 (the report's traces)."""
    import numpy as np

    out = []
    for i, x in enumerate(ts.X):
        out += [np.asarray(p, dtype=np.float32) for p in model.predict_proba([x], dt=ts.dt_of(i))]
    return out


def predict_outputs(model, ts: TestSet, want_proba: bool, progress: bool = False) -> dict:
    """Everything a fitted model says about one test set, as plain values.

    Returns ``{"pred", "predict_s", "labels", "proba", "notes"}`` (``proba``
    only with ``want_proba`` and a model with ``has_proba``, else None), or
    ``{"error"}`` when predicting failed. A failing ``predict_proba`` costs
    the trace only (a note), not the scores.
    """
    try:
        pred, secs = predict_timed(model, ts, progress, f"{type(model).__name__} on {ts.name}")
        labels = predict_labels_of(model, ts)
    except Exception as exc:  # one broken segmenter must not end the run
        return {"error": f"predict: {describe_failure(exc)}"}
    out = {"pred": pred, "predict_s": secs, "labels": labels, "proba": None, "notes": []}
    if want_proba and getattr(model, "has_proba", False):
        try:
            out["proba"] = proba_of(model, ts)
        except Exception as exc:
            out["notes"].append(f"{ts.name}: predict_proba: {describe_failure(exc)}")
    return out
