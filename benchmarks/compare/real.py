"""Comparison on labelled recordings: leave-one-group-out cross-validation.

A labelled-recordings folder (:mod:`probseg.recordings`) holds ``meta.json``
(the sampling period ``dt``, the DoF names and, optionally, a
cross-validation group and an own ``dt`` per recording) and, for every
recording ``NAME``, ``NAME.csv`` (a header row of DoF names, one row per
sample) and ``NAME.segments.json`` (its labelled segments, which tile the
recording). :func:`run_real` holds out the groups one at a time, fits every
segmenter on the other recordings of each fold and scores the held-out
predictions of all folds together; :func:`run_real_folders` does so for
several folders with one list of jobs.

Every (folder, segmenter, seed, fold) is one job (:class:`FoldJob`, run by
:func:`fold_job`), a pure function of the folder's path, the segmenter, the
seed and the fold's indices that returns plain predictions, labels and times.
The jobs run on the executor of ``--executor``
(:mod:`benchmarks.compare.executor`); their results are merged in the order
of folders, segmenters, seeds and folds, whatever order they finished in.
Finished folds are logged to :data:`FOLDS_LOG` as they arrive, so an
interrupted comparison resumes.
"""

from __future__ import annotations

import base64
import contextlib
import functools
import hashlib
import json
import socket
import time
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from benchmarks.compare import fitting
from benchmarks.compare.data import TestSet, library_name
from benchmarks.compare.executor import open_executor
from benchmarks.compare.fitting import describe_failure, fit_timed, set_show_tracebacks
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


def nan_of(args) -> tuple:
    """``(mode, max_gap_s)`` of ``--nan``/``--max-gap-s`` (the missing-samples policy)."""
    mode = getattr(args, "nan", None) or "raise"
    gap = getattr(args, "max_gap_s", None)
    if mode == "raise" and gap is not None:
        raise ValueError("--max-gap-s needs --nan interpolate")
    return (mode, gap)


def load_folder(folder: str, nan: tuple = ("raise", None)):
    """The :class:`~probseg.recording_set.RecordingSet` of ``folder``, read once per process.

    The cache is keyed by the names, sizes and modification times of the
    folder's files, so a changed folder is read again.

    Raises
    ------
    FileNotFoundError
        Naming the folder and this host (a Dask worker must reach the data at
        the same path as the machine that starts the comparison).
    """
    path = Path(folder)
    if not path.is_dir():
        raise FileNotFoundError(
            f"--real {folder}: no such folder on {socket.gethostname()} (every Dask worker "
            "must reach the data at the same path)"
        )
    stamp = tuple(sorted((p.name, p.stat().st_size, p.stat().st_mtime_ns) for p in path.iterdir()))
    return _load_folder(str(path), stamp, tuple(nan))


@functools.lru_cache(maxsize=8)
def _load_folder(folder: str, stamp: tuple, nan: tuple):
    from probseg.recordings import load_recordings

    return load_recordings(folder, nan=nan[0], max_gap_s=nan[1])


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


def _append_line(path: Path, line: str) -> None:
    """Append one line; a line cut by an interruption is ended first, not continued."""
    with open(path, "ab+") as fh:
        fh.seek(0, 2)
        cut = False
        if fh.tell() > 0:
            fh.seek(-1, 2)
            cut = fh.read(1) != b"\n"
        fh.write((b"\n" if cut else b"") + line.encode() + b"\n")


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
            # only where it is not the default, so earlier logs stay valid
            **({"nan": list(nan_of(args))} if nan_of(args) != ("raise", None) else {}),
            **({"unlabelled": True} if getattr(args, "unlabelled", False) else {}),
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


def encode_proba(p) -> str:
    """A boundary-probability trace as base64 of little-endian float32 (for the fold log)."""
    return base64.b64encode(np.asarray(p, dtype="<f4").tobytes()).decode("ascii")


def decode_proba(text: str) -> np.ndarray:
    """The float32 array of :func:`encode_proba`."""
    return np.frombuffer(base64.b64decode(text), dtype="<f4").astype(np.float32)


@dataclass(frozen=True)
class FoldJob:
    """One fold of one segmenter setting (one seed) on one folder: picklable inputs only."""

    folder: str  # absolute path of the labelled-recordings folder
    name: str  # the folder's short name (notes)
    entry: object  # segmenters.Entry, with the seed in its params
    k: int
    train_idx: tuple
    test_idx: tuple
    eff_dt: float | None  # data without dt: the time unit every segmenter runs with
    stitched_n: int | None
    want_proba: bool  # compute predict_proba for the report's traces
    show_tracebacks: bool = False
    nan: tuple = ("raise", None)  # the missing-samples policy of the folder (probseg.gaps)
    unlabelled: bool = False  # fit without the training recordings' boundaries and labels


def fold_job(job: FoldJob) -> dict:
    """Fit ``job.entry`` on the fold's training recordings and predict its test recordings.

    Returns the fold's line of :data:`FOLDS_LOG` without its key: ``pred``
    and ``labels`` (test index as a string -> boundaries / segment labels),
    ``proba`` (-> :func:`encode_proba`, or None), ``fit_s``,
    ``n_primitives``, ``synthetic_val_f``, ``predict_s``; plus ``notes``
    (warnings of the fit) and, when the segmenter failed, ``error``.
    """
    from probseg.recordings import resample_recordings

    set_show_tracebacks(job.show_tracebacks)
    recset = load_folder(job.folder, job.nan)
    entry, k = job.entry, job.k
    train = resample_recordings(recset, job.train_idx)
    notes: list[str] = []

    def fit(model):
        # every segmenter sees the fold's training recordings only;
        # NeuralSegmenter.fit_recordings stitches its training tasks
        # from a library of their segments (probseg.simreal)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            kw = {"unlabelled": True} if job.unlabelled else {}
            model.fit_recordings(train, dt=job.eff_dt, n_stitched=job.stitched_n, **kw)
        for w in caught:  # short segments and rare labels, once each
            note = f"{job.name} fold {k}: {w.message}"
            if note not in notes:
                notes.append(note)

    model, finfo = fit_timed(entry, fit)
    if "error" in finfo:
        return {"error": f"fold {k}: {finfo['error']}", "notes": notes}
    out: dict = {
        "pred": {},
        "labels": {} if getattr(model, "has_labels", False) else None,
        "proba": None,
        "fit_s": finfo["fit_s"],
        "n_primitives": finfo.get("n_primitives"),
        "synthetic_val_f": finfo.get("synthetic_val_f"),
        "predict_s": 0.0,
        "notes": notes,
    }
    dts = {i: recset.dt_of(i) if job.eff_dt is None else job.eff_dt for i in job.test_idx}
    try:
        for i in job.test_idx:
            x = recset.recordings[i].data
            t0 = time.perf_counter()
            out["pred"][str(i)] = np.asarray(model.predict([x], dt=dts[i])[0]).tolist()
            out["predict_s"] += time.perf_counter() - t0
            if out["labels"] is not None:
                lab = model.predict_labels([x], dt=dts[i])[0]
                # a learned library names its primitives anew in every
                # fold; a supervised segmenter uses the recordings' labels
                shared = getattr(model, "supervised", False)
                out["labels"][str(i)] = list(lab) if shared else [f"fold{k}:{s}" for s in lab]
    except Exception as exc:
        out["error"] = f"fold {k}: predict: {describe_failure(exc)}"
        return out
    if job.want_proba and getattr(model, "has_proba", False):
        try:  # for the report only: a failure costs the trace, not the scores
            out["proba"] = {
                str(i): encode_proba(model.predict_proba([recset.recordings[i].data], dt=dts[i])[0])
                for i in job.test_idx
            }
        except Exception as exc:
            notes.append(f"{job.name} fold {k}: {entry.name} predict_proba: {exc}"[:300])
    return out


def run_real(
    args, path: str, entries, result: Result, out: Path | None = None, executor=None
) -> None:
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

    The folds run on ``executor`` (see :mod:`benchmarks.compare.executor`),
    by default the one ``args.executor`` names (serial without it).
    ``result.test_sets`` gets the folder's recordings and ``result.traces``
    the first seed's predictions (and ``predict_proba``, float32, of
    segmenters with ``has_proba``) of every segmenter that did not fail.
    """
    run_real_folders([(args, path)], entries, result, out, executor)


def run_real_folders(runs, entries, result: Result, out: Path | None = None, executor=None):
    """:func:`run_real` on several folders, ``runs`` = ``[(args, path), ...]``, with one job list.

    The folders' rows, notes and errors come in the order of ``runs``.
    ``executor`` None opens (and closes) the one the first ``args.executor``
    names.
    """
    if not runs:
        return
    first = runs[0][0]
    progress = not first.no_progress
    log = None if out is None else out / FOLDS_LOG
    done = {} if log is None or getattr(first, "fresh", False) else _read_folds(log)
    with contextlib.ExitStack() as stack:
        if executor is None:
            spec = getattr(first, "executor", None)
            executor = stack.enter_context(open_executor(spec, progress))
        plans = [_plan_folder(a, p, entries, done) for a, p in runs]
        jobs = [(job,) for plan in plans for _key, job in plan.pending]
        keys = [key for plan in plans for key, _job in plan.pending]
        finished: dict[str, dict] = {}
        desc = f"folds ({plans[0].name})" if len(plans) == 1 else f"folds ({len(plans)} folders)"
        for i, res in executor.run(fold_job, jobs, desc=desc):
            finished[keys[i]] = res
            if log is not None and "error" not in res:  # as it arrives: an interruption keeps it
                rec = {"key": keys[i], **{k: v for k, v in res.items() if k != "notes"}}
                _append_line(log, json.dumps(rec, default=float))
    for plan in plans:
        _merge_folder(plan, entries, finished, result, log)


@dataclass
class _FolderPlan:
    """One folder of a comparison: its data, folds and which folds still have to run."""

    args: object
    folder: Path
    name: str
    n: int
    ts: TestSet
    folds: list
    groups: list
    margins: Margins
    train_set: str
    eff_dt: float | None
    notes: list
    #: per entry, per seed: the fold keys, and the runs' seeds
    keys: list = field(default_factory=list)
    seeds: list = field(default_factory=list)
    reused: dict = field(default_factory=dict)  # key -> record taken from the log
    pending: list = field(default_factory=list)  # (key, FoldJob)


def _plan_folder(args, path, entries, done) -> _FolderPlan:
    """Load a folder, build its test set and margins, and list the folds left to run."""
    folder = require_folder(path)
    recset = load_folder(str(folder.resolve()), nan_of(args))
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
        names=list(recset.names),
        channels=list(recset.dof_names),
    )
    margins = Margins.for_set(ts, args.margin, args.margin_samples)
    notes = [
        f"{name}: {n} recordings, {len(folds)} leave-one-group-out folds, dt "
        + ("none (margins in samples)" if recset.dt is None else f"{recset.dt:.4g} s")
    ]
    # Data without dt: segmenters' settings in seconds need a time unit. The
    # headline margin defines it (margin_samples samples stand for the margin in
    # seconds), so every segmenter runs with the same effective dt; scores stay
    # in samples.
    eff_dt = None
    if recset.dt is None:
        eff_dt = args.margin / margins.headline
        notes.append(
            f"{name}: no dt; segmenters ran with an effective dt of {eff_dt:.4g} s "
            f"(margin {args.margin} s = {margins.headline} samples)"
        )
    plan = _FolderPlan(
        args,
        folder,
        name,
        n,
        ts,
        folds,
        [str(g) for g in recset.groups(args.group_by)],
        margins,
        f"{name} ({len(folds)} folds)",
        eff_dt,
        notes,
    )
    for entry in entries:
        seeds = seeds_for(entry, getattr(args, "seeds", None))
        stitched = bool(getattr(entry.cls, "trains_on_stitched", False))
        # the report draws the first seed's run, with its boundary probability
        proba = bool(getattr(entry.cls, "has_proba", False))
        plan.seeds.append(seeds)
        per_seed = []
        for s, seed in enumerate(seeds):
            run_entry = (
                entry if seed is None else replace(entry, params={**entry.params, "seed": seed})
            )
            keys = []
            for k, (train_idx, test_idx) in enumerate(folds):
                test_names = [recset.recordings[i].name for i in test_idx]
                key = _fold_key(args, folder, run_entry, k, test_names, eff_dt, stitched)
                keys.append(key)
                want_proba = s == 0 and proba
                rec = done.get(key)
                if rec is not None and (rec.get("proba") is not None or not want_proba):
                    plan.reused[key] = rec
                    continue
                job = FoldJob(
                    str(folder.resolve()),
                    name,
                    run_entry,
                    k,
                    tuple(int(i) for i in train_idx),
                    tuple(int(i) for i in test_idx),
                    eff_dt,
                    args.stitched_n if stitched else None,
                    want_proba,
                    fitting.SHOW_TRACEBACKS,
                    nan_of(args),
                    bool(getattr(args, "unlabelled", False)),
                )
                plan.pending.append((key, job))
            per_seed.append(keys)
        plan.keys.append(per_seed)
    return plan


def _merge_folder(plan: _FolderPlan, entries, finished, result: Result, log) -> None:
    """Rows, curves, traces and notes of one folder, in the order of entries, seeds, folds."""
    name, n, ts, margins, train_set = plan.name, plan.n, plan.ts, plan.margins, plan.train_set
    result.margins[name] = margins
    result.test_sets[name] = ts
    result.notes += plan.notes
    for entry, seeds, keys in zip(entries, plan.seeds, plan.keys, strict=True):
        runs = [_assemble_run(plan, entry, ks, finished, result) for ks in keys]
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
                    plan.groups,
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
            plan.groups,
            seeds,
        )
        preds = [r["pred"] for r in runs]
        result.add_curve(
            train_set,
            name,
            entry.name,
            curve_of(ts, preds if len(preds) > 1 else preds[0], margins, plan.groups),
            margins.in_seconds,
        )
        result.traces[(name, entry.name)] = {"pred": runs[0]["pred"], "proba": runs[0]["proba"]}
    used = sum(1 for per_seed in plan.keys for ks in per_seed for k in ks if k in plan.reused)
    if used:
        result.notes.append(
            f"{name}: {used} fold(s) taken from {log} (an earlier run with the same data, "
            "settings and code; --fresh fits them again)"
        )


def _assemble_run(plan: _FolderPlan, entry, keys, finished, result: Result) -> dict:
    """The folds of one segmenter setting (one seed), in fold order, up to the first failure.

    Returns ``{"pred", "labels", "proba", "info"}``; ``info`` holds the fit
    times, primitive counts, predict time and, on failure, ``error``.
    """
    pred: list = [None] * plan.n
    labels: list | None = [None] * plan.n if getattr(entry.cls, "has_labels", False) else None
    proba: list | None = [None] * plan.n
    info: dict = {"fit_times": [], "n_prims": [], "predict_s": 0.0, "synthetic": []}
    for key, (_train_idx, test_idx) in zip(keys, plan.folds, strict=True):
        rec = plan.reused.get(key) or finished[key]
        for note in rec.get("notes", []):
            if note not in result.notes:
                result.notes.append(note)
        if rec.get("fit_s") is not None:
            info["fit_times"].append(rec["fit_s"])
        if rec.get("n_primitives") is not None:
            info["n_prims"].append(rec["n_primitives"])
        if rec.get("synthetic_val_f") is not None:
            info["synthetic"].append(rec["synthetic_val_f"])
        info["predict_s"] += rec.get("predict_s", 0.0)
        if "error" in rec:
            info["error"] = rec["error"]
            break
        for i in test_idx:
            pred[i] = np.asarray(rec["pred"][str(i)], dtype=np.int64)
            if labels is not None:
                labels[i] = rec["labels"][str(i)]
            if proba is not None:
                p = (rec.get("proba") or {}).get(str(i))
                proba[i] = None if p is None else decode_proba(p)
    if proba is not None and any(p is None for p in proba):
        proba = None
    return {"pred": pred, "labels": labels, "proba": proba, "info": info}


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
