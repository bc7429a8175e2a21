"""Comparison on labelled recordings: leave-one-group-out cross-validation.

A labelled-recordings folder (:mod:`probseg.recordings`) holds ``meta.json``
(the sampling period ``dt``, the DoF names and, optionally, a
cross-validation group and an own ``dt`` per recording) and, for every
recording ``NAME``, ``NAME.csv`` (a header row of DoF names, one row per
sample) and ``NAME.segments.json`` (its labelled segments, which tile the
recording). :func:`run_real` holds out the groups one at a time, fits every
segmenter on the other recordings of each fold and scores the held-out
predictions of all folds together. Finished folds are logged to
:data:`FOLDS_LOG` so an interrupted comparison resumes.
"""

from __future__ import annotations

import functools
import hashlib
import json
import time
import warnings
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from benchmarks.compare.data import TestSet, library_name
from benchmarks.compare.fitting import describe_failure, fit_timed, progress_bar
from benchmarks.compare.scoring import (
    Margins,
    Result,
    curve_of,
    error_rows,
    score_rows,
    seed_rows,
)

#: file in ``--out`` with one line per finished (segmenter, folder, fold)
FOLDS_LOG = "real_folds.jsonl"


def require_folder(path) -> Path:
    """``path`` as a Path; FileNotFoundError naming ``--real`` when it does not exist."""
    folder = Path(path)
    if not folder.exists():
        raise FileNotFoundError(
            f"--real {path}: no such folder (expected a labelled-recordings folder: "
            "meta.json, and NAME.csv with NAME.segments.json for every recording)"
        )
    return folder


def _read_folds(path: Path) -> dict[str, dict]:
    """Finished folds of earlier runs, by key; lines cut by an interruption are skipped."""
    done: dict[str, dict] = {}
    if not path.exists():
        return done
    for line in path.read_text().splitlines():
        try:
            rec = json.loads(line)
            done[rec["key"]] = rec
        except (json.JSONDecodeError, KeyError, TypeError):
            continue
    return done


def _fold_key(args, folder: Path, entry, k, test_names, eff_dt, stitched) -> str:
    """What a fold's result depends on: data, segmenter, settings, fold."""
    return json.dumps(
        {
            "folder": str(folder.resolve()),
            "spec": entry.spec,
            "params": entry.params,
            "fold": k,
            "test": list(test_names),
            "group_by": args.group_by,
            "eff_dt": eff_dt,
            "stitched_n": args.stitched_n if stitched else None,
            "code": segmenter_code_id(entry.cls),
        },
        sort_keys=True,
        default=str,
    )


@functools.cache
def segmenter_code_id(cls) -> str:
    """Hash of the library's sources and of the segmenter's own module.

    A fold logged by other code is fitted again: every ``.py`` file of the
    ``probseg`` and ``baselines`` packages, and the file of ``cls``, enter.
    """
    import inspect

    import probseg

    roots = [Path(probseg.__file__).parent, Path(__file__).resolve().parents[2] / "baselines"]
    files = sorted(p for r in roots if r.is_dir() for p in r.rglob("*.py"))
    own = inspect.getsourcefile(cls)
    if own:
        files.append(Path(own))
    h = hashlib.sha256()
    for path in files:
        h.update(path.name.encode() + b"\0" + path.read_bytes())
    return h.hexdigest()[:16]


def run_real(args, path: str, entries, result: Result, out: Path | None = None) -> None:
    """Leave-one-group-out cross-validation on a labelled-recordings folder.

    Every F carries a 95 % percentile-bootstrap interval over the held-out
    groups (``f_lo``, ``f_hi``). With ``args.seeds``, every segmenter that has
    a ``seed`` setting runs once per seed: rows per seed, and a summary row
    (``seed = "mean"``) with the mean over seeds, their range and the
    bootstrap interval of the mean.

    With ``out``, every finished fold is appended to ``out/real_folds.jsonl``
    (predictions, labels, times), and a rerun with the same data, segmenter,
    settings and fold takes it from there instead of fitting again, so an
    interrupted comparison resumes (``--fresh`` ignores the file).
    """
    from probseg.recordings import load_recordings

    folder = require_folder(path)
    recset = load_recordings(folder)
    folds = recset.folds(args.group_by)
    name = library_name(str(folder))
    n = len(recset)
    dts = [recset.dt_of(i) for i in range(n)]
    ts = TestSet(
        name,
        [r.data for r in recset.recordings],
        [r.boundaries for r in recset.recordings],
        [r.labels for r in recset.recordings],
        None if recset.dt is None else dts,
    )
    margins = Margins.for_set(ts, args.margin, args.margin_samples)
    result.margins[name] = margins
    train_set = f"{name} ({len(folds)} folds)"
    result.notes.append(
        f"{name}: {n} recordings, {len(folds)} leave-one-group-out folds, dt "
        + ("none (margins in samples)" if recset.dt is None else f"{recset.dt:.4g} s")
    )
    # Data without dt: segmenters' settings in seconds need a time unit. The
    # headline margin defines it (margin_samples samples stand for the margin in
    # seconds), so every segmenter runs with the same effective dt; scores stay
    # in samples.
    eff_dt = None
    if recset.dt is None:
        eff_dt = args.margin / margins.headline
        result.notes.append(
            f"{name}: no dt; segmenters ran with an effective dt of {eff_dt:.4g} s "
            f"(margin {args.margin} s = {margins.headline} samples)"
        )
    progress = not args.no_progress
    log = None if out is None else out / FOLDS_LOG
    done = {} if log is None or getattr(args, "fresh", False) else _read_folds(log)
    groups = [str(g) for g in recset.groups(args.group_by)]
    ctx = _FoldContext(args, folder, recset, folds, ts, eff_dt, name, result, log, done)
    for entry in progress_bar(
        entries, desc=f"segmenters ({name})", unit="seg", disable=not progress
    ):
        seeds = seeds_for(entry, getattr(args, "seeds", None))
        runs = []
        for seed in seeds:
            run_entry = (
                entry if seed is None else replace(entry, params={**entry.params, "seed": seed})
            )
            runs.append(_run_folds(ctx, run_entry, progress))
        failed = [r for r in runs if "error" in r["info"]]
        if failed:
            info = failed[0]["info"]
            info["fit_s"] = float(np.mean(info["fit_times"])) if info["fit_times"] else ""
            result.errors.append(f"{entry.name} on {name}: {info['error']}")
            result.rows += error_rows(entry, train_set, ts, margins, info)
            continue
        for run, seed in zip(runs, seeds, strict=True):
            if len(seeds) > 1:  # one row set per seed beside the summary over seeds
                result.rows += score_rows(
                    entry,
                    train_set,
                    ts,
                    run["pred"],
                    run["labels"],
                    margins,
                    _run_info(run, n),
                    groups,
                    seed,
                )
        info = _run_info(runs[0], n) if len(runs) == 1 else _mean_info(runs, n)
        result.rows += seed_rows(
            entry,
            train_set,
            ts,
            [r["pred"] for r in runs],
            [r["labels"] for r in runs],
            margins,
            info,
            groups,
            seeds,
        )
        preds = [r["pred"] for r in runs]
        result.add_curve(
            train_set,
            name,
            entry.name,
            curve_of(ts, preds if len(preds) > 1 else preds[0], margins, groups),
            margins.in_seconds,
        )
    if ctx.reused:
        result.notes.append(
            f"{name}: {ctx.reused} fold(s) taken from {log} (an earlier run with the same data, "
            "settings and code; --fresh fits them again)"
        )


def seeds_for(entry, seeds) -> list:
    """The seeds a segmenter runs with: ``seeds`` when it has a ``seed`` setting, else one run.

    A ``seed`` given with ``--param`` wins over ``--seeds`` (one run).
    """
    import inspect

    if not seeds or "seed" in entry.params:
        return [None]
    if "seed" not in inspect.signature(entry.cls.__init__).parameters:
        return [None]
    return [int(s) for s in seeds]


def _run_info(run, n) -> dict:
    syn = run["info"]["synthetic"]
    return {
        "synthetic_val_f": float(np.mean(syn)) if syn else None,
        "fit_s": float(np.mean(run["info"]["fit_times"])),
        "predict_s_per_traj": run["info"]["predict_s"] / n,
        "n_primitives": (
            float(np.mean(run["info"]["n_prims"])) if run["info"]["n_prims"] else None
        ),
    }


def _mean_info(runs, n) -> dict:
    infos = [_run_info(r, n) for r in runs]
    prims = [i["n_primitives"] for i in infos if i["n_primitives"] is not None]
    syn = [i["synthetic_val_f"] for i in infos if i["synthetic_val_f"] is not None]
    return {
        "synthetic_val_f": float(np.mean(syn)) if syn else None,
        "fit_s": float(np.mean([i["fit_s"] for i in infos])),
        "predict_s_per_traj": float(np.mean([i["predict_s_per_traj"] for i in infos])),
        "n_primitives": float(np.mean(prims)) if prims else None,
    }


@dataclass
class _FoldContext:
    """What every fold of one folder shares."""

    args: object
    folder: Path
    recset: object
    folds: list
    ts: TestSet
    eff_dt: float | None
    name: str
    result: Result
    log: Path | None
    done: dict
    reused: int = 0


def _run_folds(ctx: _FoldContext, entry, progress: bool) -> dict:
    """Fit and predict every fold for one segmenter setting (one seed).

    Returns ``{"pred", "labels", "info"}``; ``info`` holds the fit times,
    primitive counts, predict time and, on failure, ``error``.
    """
    from probseg.recordings import resample_recordings

    args, recset, ts, eff_dt, name = ctx.args, ctx.recset, ctx.ts, ctx.eff_dt, ctx.name
    n = len(recset)
    cls = entry.cls
    stitched = bool(getattr(cls, "trains_on_stitched", False))
    pred: list = [None] * n
    labels: list | None = [None] * n if getattr(cls, "has_labels", False) else None
    info: dict = {"fit_times": [], "n_prims": [], "predict_s": 0.0, "synthetic": []}
    for k, (train_idx, test_idx) in enumerate(
        progress_bar(ctx.folds, desc=f"{entry.name} folds", unit="fold", disable=not progress)
    ):
        key = _fold_key(
            args,
            ctx.folder,
            entry,
            k,
            [recset.recordings[i].name for i in test_idx],
            eff_dt,
            stitched,
        )
        if key in ctx.done:
            rec = ctx.done[key]
            for i in test_idx:
                pred[i] = np.asarray(rec["pred"][str(i)], dtype=np.int64)
                if labels is not None:
                    labels[i] = rec["labels"][str(i)]
            info["fit_times"].append(rec["fit_s"])
            if rec.get("n_primitives") is not None:
                info["n_prims"].append(rec["n_primitives"])
            info["predict_s"] += rec["predict_s"]
            if rec.get("synthetic_val_f") is not None:
                info["synthetic"].append(rec["synthetic_val_f"])
            ctx.reused += 1
            continue
        fold_predict_s = info["predict_s"]
        train = resample_recordings(recset, train_idx)

        def fit(model, train=train, k=k, stitched=stitched):
            # every segmenter sees the fold's training recordings only;
            # NeuralSegmenter.fit_recordings stitches its training tasks
            # from a library of their segments (probseg.simreal)
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                model.fit_recordings(
                    train, dt=eff_dt, n_stitched=args.stitched_n if stitched else None
                )
            for w in caught:  # short segments and rare labels, once each
                note = f"{name} fold {k}: {w.message}"
                if note not in ctx.result.notes:
                    ctx.result.notes.append(note)

        model, finfo = fit_timed(entry, fit)
        if "error" in finfo:
            info["error"] = f"fold {k}: {finfo['error']}"
            break
        info["fit_times"].append(finfo["fit_s"])
        if finfo.get("n_primitives") is not None:
            info["n_prims"].append(finfo["n_primitives"])
        if finfo.get("synthetic_val_f") is not None:
            info["synthetic"].append(finfo["synthetic_val_f"])
        try:
            for i in test_idx:
                t0 = time.perf_counter()
                dt_i = ts.dt_of(i) if eff_dt is None else eff_dt
                pred[i] = model.predict([ts.X[i]], dt=dt_i)[0]
                info["predict_s"] += time.perf_counter() - t0
                if labels is not None:
                    lab = model.predict_labels([ts.X[i]], dt=dt_i)[0]
                    # a learned library names its primitives anew in every
                    # fold; a supervised segmenter uses the recordings' labels
                    shared = getattr(model, "supervised", False)
                    labels[i] = list(lab) if shared else [f"fold{k}:{s}" for s in lab]
        except Exception as exc:
            info["error"] = f"fold {k}: predict: {describe_failure(exc)}"
            break
        if ctx.log is not None:
            rec = {
                "key": key,
                "pred": {str(i): np.asarray(pred[i]).tolist() for i in test_idx},
                "labels": {str(i): labels[i] for i in test_idx} if labels else None,
                "fit_s": finfo["fit_s"],
                "n_primitives": finfo.get("n_primitives"),
                "synthetic_val_f": finfo.get("synthetic_val_f"),
                "predict_s": info["predict_s"] - fold_predict_s,
            }
            with open(ctx.log, "a") as fh:
                fh.write(json.dumps(rec, default=float) + "\n")
    return {"pred": pred, "labels": labels, "info": info}
