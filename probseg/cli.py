"""Command-line interface: ``python -m probseg <command>``.

Commands
--------
generate
    Stitch tasks from a primitive library and save a ``SegmentationDataset``::

        python -m probseg generate --library sandwich --n 10000 --seed 0 --out train.npz

library
    Build a library from any spec and save it (``.npz``), or print its summary.

fit
    Fit a segmenter (a registered name or ``module:Class``) on a saved data set
    or a folder of labelled recordings and save the model::

        python -m probseg fit --segmenter zvc --data train.npz --out zvc.npz --param smooth_s=0.03

segment
    Apply a saved segmenter to a trajectory file (CSV with a header row of DoF
    names, ``.npy``, ``.npz`` holding one array), a folder of labelled
    recordings or a saved data set, and write the predicted segments as
    ``NAME.segments.json`` files of the labelled-recordings format (a JSON
    list of ``{"start", "end", "label"}`` objects that tile the recording,
    ``end`` exclusive; see :mod:`probseg.recordings`)::

        python -m probseg segment --model zvc.npz run_01.csv            # run_01.segments.json
        python -m probseg segment --model zvc.npz recordings/ --out pred/

    A file ``NAME.csv`` gets ``NAME.segments.json`` (beside it, or in
    ``--out``). A recordings folder gives a recordings folder (``--out``,
    default ``FOLDER-segmented`` beside it): its ``meta.json`` and CSVs
    copied and one predicted ``NAME.segments.json`` per recording, so the
    result loads with :func:`probseg.recordings.load_recordings` like the
    input. A data set gives ``STEM.segmented.npz`` with the predicted
    boundaries. Labels are the segmenter's where it predicts them
    (``has_labels``), else ``s0``, ``s1``, ... The sampling period is
    ``--dt``, else the input's (recordings, data sets), else the model's.
    The input must have as many columns as the model was fitted on; the
    error names the file and both counts.

Every ``--out`` file path (generate, library, fit) is checked before the work
starts: a folder, a path below a regular file or an unwritable folder is
refused at once, with a message that names it. Missing parent folders are
created.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

from ._io import check_writable, read_npz
from .recordings import resample_recordings  # noqa: F401 - public here before


def _add_generate(sub) -> None:
    p = sub.add_parser("generate", help="stitch tasks from a primitive library")
    p.add_argument(
        "--library",
        default="sandwich",
        help="built-in name (sandwich, lasa), library .npz, folder of labelled "
        "recordings or folder of demonstrations",
    )
    p.add_argument("--n", type=int, required=True, help="number of tasks")
    p.add_argument("--seed", type=int, default=0, help="seed of the tasks")
    p.add_argument("--library-seed", type=int, default=0, help="seed of a built-in scene")
    p.add_argument("--out", required=True, help="output .npz path")
    p.add_argument("--workers", type=int, default=1, help="worker processes")
    p.add_argument("--regime", choices=["rest", "blend"], default="rest")
    p.add_argument("--n-primitives", type=int, nargs=2, default=(3, 5), metavar=("MIN", "MAX"))
    p.add_argument("--dt", type=float, default=None, help="output sampling period (s)")
    p.add_argument("--noise", type=float, default=0.0, help="Cartesian sensor noise std")
    p.add_argument("--float64", action="store_true", help="store float64 instead of float32")
    p.add_argument("--no-progress", action="store_true")


def _add_library(sub) -> None:
    p = sub.add_parser("library", help="build a primitive library and save or describe it")
    p.add_argument("--library", default="sandwich")
    p.add_argument("--library-seed", type=int, default=0)
    p.add_argument("--out", default=None, help="save the library here (.npz)")


def _add_fit(sub) -> None:
    p = sub.add_parser("fit", help="fit a segmenter and save the model")
    p.add_argument("--segmenter", required=True, help="registered name or module:Class")
    p.add_argument(
        "--data", required=True, help="a saved data set (.npz) or a folder of labelled recordings"
    )
    p.add_argument("--out", required=True, help="model file to write (.npz)")
    p.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a setting of the segmenter (VALUE parsed as JSON, else a string); repeatable",
    )
    p.add_argument("--view", default=None, help="view of the data set (default: the segmenter's)")
    p.add_argument(
        "--stitched-n",
        type=int,
        default=None,
        help="recordings folder: tasks to stitch for segmenters that train on stitched tasks "
        "(default: the segmenter's own setting)",
    )
    _add_nan(p)


def _add_nan(p) -> None:
    p.add_argument(
        "--nan",
        choices=["raise", "interpolate"],
        default=None,
        help="missing samples (probseg.gaps): refuse them (default) or interpolate gaps "
        "up to --max-gap-s",
    )
    p.add_argument(
        "--max-gap-s", type=float, default=None, help="longest gap --nan interpolate fills (s)"
    )


def _nan_kwargs(args) -> dict:
    if args.nan is None:
        if args.max_gap_s is not None:
            raise ValueError("--max-gap-s needs --nan interpolate")
        return {}
    return {"nan": args.nan, "max_gap_s": args.max_gap_s}


def _add_segment(sub) -> None:
    p = sub.add_parser("segment", help="apply a saved segmenter to trajectories")
    p.add_argument("input", help="trajectory file (.csv/.npy/.npz), recordings folder or data set")
    p.add_argument("--model", required=True, help="saved segmenter (.npz, from probseg fit)")
    p.add_argument("--out", default=None, help="output folder")
    p.add_argument("--dt", type=float, default=None, help="sampling period of the input (s)")
    p.add_argument("--view", default=None, help="view of a data set input")
    p.add_argument(
        "--class",
        dest="cls",
        default=None,
        metavar="MODULE:CLASS",
        help="load a model of an unregistered segmenter class",
    )
    p.add_argument(
        "--overwrite", action="store_true", help="replace existing segments files or folders"
    )
    _add_nan(p)


def parse_settings(items) -> dict:
    """``KEY=VALUE`` strings to a dict; values are JSON where they parse, else strings."""
    out = {}
    for item in items or []:
        key, eq, raw = item.partition("=")
        if not eq or not key.strip():
            raise ValueError(f"--param {item!r}: expected KEY=VALUE")
        try:
            out[key.strip()] = json.loads(raw)
        except json.JSONDecodeError:
            out[key.strip()] = raw
    return out


def _load_training_data(path: str, view: str | None):
    """(X, boundaries, labels, dt, description) from a saved data set."""
    from .data import SegmentationDataset

    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"--data {path}: no such file or folder")
    ds = SegmentationDataset.load(p)
    v = view or ("cartesian" if "cartesian" in ds.view_names else ds.default_view)
    if v not in ds.view_names:
        raise ValueError(f"--view {v!r}: the data set has views {ds.view_names}")
    return ds.trajectories(v), ds.boundaries, ds.labels, ds.dt, f"{len(ds)} tasks, view {v}"


def _cmd_fit(args) -> int:
    from .recordings import load_recordings
    from .segmenters.base import get_segmenter

    check_writable(args.out)
    params = parse_settings(args.param)
    seg = get_segmenter(args.segmenter, **params)
    nan = _nan_kwargs(args)
    if nan:
        seg.set_nan_policy(**nan)
    if Path(args.data).is_dir():
        # the recordings pipeline: a segmenter that trains on stitched tasks
        # (the neural detector) stitches them from a library of the
        # recordings' segments; the others fit on the recordings themselves
        rs = resample_recordings(load_recordings(args.data, **nan))
        dt, what = rs.dt, f"{len(rs)} recordings"
        t0 = time.perf_counter()
        seg.fit_recordings(rs, n_stitched=args.stitched_n)
        if getattr(seg, "trains_on_stitched", False):
            what += " (fit_recordings: trained on tasks stitched from their segments)"
    else:
        if args.stitched_n is not None:
            raise ValueError("--stitched-n applies to a recordings folder, not to a data set")
        X, bounds, labels, dt, what = _load_training_data(args.data, args.view)
        t0 = time.perf_counter()
        seg.fit(X, bounds, labels, dt=dt)
    seconds = time.perf_counter() - t0
    seg.save(args.out)
    print(
        json.dumps(
            {
                "segmenter": f"{type(seg).__module__}:{type(seg).__qualname__}",
                "params": seg.get_params(),
                "data": f"{args.data} ({what})",
                "dt": dt,
                "fit_seconds": round(seconds, 3),
                "model": str(args.out),
            },
            indent=1,
            default=str,
        )
    )
    return 0


def read_trajectory_file(path: Path):
    """``(data, column names or None)`` of a CSV (header row of DoF names), .npy or
    one-array .npz trajectory file, unchecked (see :func:`_read_trajectory`)."""
    import csv

    import numpy as np

    header = None

    if path.suffix == ".npy":
        try:
            data = np.load(path, allow_pickle=False)
        except (ValueError, OSError, EOFError):
            raise ValueError(
                f"{path}: not a trajectory file (corrupt or foreign: not a plain .npy array)"
            ) from None
    elif path.suffix == ".npz":
        arrays = read_npz(path, "trajectory file")
        keys = list(arrays)
        key = "data" if "data" in keys else keys[0] if len(keys) == 1 else None
        if key is None:
            raise ValueError(
                f"{path}: an .npz trajectory must hold one array (or one named 'data'); "
                f"found {keys}"
            )
        data = arrays[key]
    elif path.suffix == ".csv":
        with open(path, encoding="utf-8") as fh:
            header = next(csv.reader([fh.readline()]), [])
        if not header or not all(h.strip() for h in header):
            raise ValueError(f"{path}: the first row must name the DoFs (a header row)")
        try:
            data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2, dtype=np.float64)
        except ValueError as exc:
            raise ValueError(
                f"{path}: could not read the samples below the header: {exc}"
            ) from None
        if data.size and data.shape[1] != len(header):
            raise ValueError(
                f"{path}: rows have {data.shape[1]} values but the header names {len(header)}"
            )
    else:
        raise ValueError(
            f"{path}: unknown input type {path.suffix!r}; give a .csv (header row of DoF "
            "names), .npy or .npz trajectory, a folder of labelled recordings or a data set"
        )
    return data, (None if header is None else [h.strip() for h in header])


def _read_trajectory(path: Path, nan=None, dt=None):
    """A checked ``(T, D)`` trajectory of a file, with the missing-samples policy ``nan``."""
    from ._validation import as_trajectory

    data, _ = read_trajectory_file(path)
    if nan:
        from .gaps import apply_nan_policy

        data = apply_nan_policy(data, dt=dt, name=str(path), **nan)
    return as_trajectory(data, str(path))


def _is_dataset_file(path: Path) -> bool:
    import numpy as np

    from .dataset_format import FORMAT_TAG

    if path.suffix != ".npz":
        return False
    try:
        with np.load(path, allow_pickle=False) as npz:
            return "format" in npz.files and str(npz["format"]) == FORMAT_TAG
    except Exception:  # unreadable: not a data set (read_npz reports why)
        return False


def _check_width(model, n_columns: int, where) -> None:
    """Refuse input whose column count is not the one the model was fitted on."""
    expected = getattr(model, "n_dofs_", None)
    if expected is not None and int(n_columns) != int(expected):
        raise ValueError(
            f"{where}: expected {expected} columns (the model was fitted on {expected} DoFs), "
            f"found {n_columns}"
        )


def _predict_one(model, X, dt):
    bounds = model.predict(X, dt=dt)
    labels = model.predict_labels(X, dt=dt) if model.has_labels else [None] * len(X)
    return bounds, labels


def _cmd_segment(args) -> int:
    from .data import SegmentationDataset
    from .recordings import META_FILE, SEGMENTS_SUFFIX, load_recordings, write_segments
    from .segmenters.base import Segmenter, segmenter_class

    model_path = Path(args.model)
    if not model_path.is_file():
        raise FileNotFoundError(f"--model {args.model}: no such file")
    loader = Segmenter if args.cls is None else segmenter_class(args.cls)
    model = loader.load(model_path)
    nan = _nan_kwargs(args)
    if nan:
        model.set_nan_policy(**nan)
    src = Path(args.input)
    if not src.exists():
        raise FileNotFoundError(f"input {args.input}: no such file or folder")
    written = []
    if src.is_dir():
        recset = load_recordings(src, **nan)
        out = Path(args.out) if args.out else src.parent / f"{src.name}-segmented"
        if out.resolve() == src.resolve():
            raise ValueError(
                f"--out {out} is the input folder: its ground-truth segments would be "
                "replaced; choose another folder"
            )
        if (out / META_FILE).exists() and not args.overwrite:
            raise ValueError(f"{out} already holds a {META_FILE}; pass --overwrite to replace it")
        # files of recordings the input does not have would not load back
        stale = sorted(
            f.name
            for f in [*out.glob("*.csv"), *out.glob("*" + SEGMENTS_SUFFIX)]
            if (f.stem if f.suffix == ".csv" else f.name[: -len(SEGMENTS_SUFFIX)])
            not in recset.names
        )
        if stale:
            raise ValueError(f"{out} holds files of other recordings: {stale}; remove them first")
        for rec in recset.recordings:
            _check_width(model, rec.data.shape[1], src / f"{rec.name}.csv")
        out.mkdir(parents=True, exist_ok=True)
        shutil.copy2(src / META_FILE, out / META_FILE)
        for i, rec in enumerate(recset.recordings):
            dt = args.dt if args.dt is not None else recset.dt_of(i)
            bounds, labels = _predict_one(model, [rec.data], dt)
            shutil.copy2(src / f"{rec.name}.csv", out / f"{rec.name}.csv")
            path = write_segments(out / rec.name, bounds[0], labels[0], n_steps=rec.n_steps)
            written.append(_entry(rec.name, rec.n_steps, bounds[0], labels[0], path, dt))
    elif _is_dataset_file(src):
        ds = SegmentationDataset.load(src)
        if args.dt is not None and ds.dt is not None and abs(args.dt - ds.dt) > 1e-12 * ds.dt:
            raise ValueError(f"--dt {args.dt} contradicts the data set's dt={ds.dt}")
        dt = ds.dt if ds.dt is not None else args.dt
        view = args.view or getattr(model, "view", None) or model.default_view
        if view not in ds.view_names:
            view = ds.default_view
        X = ds.trajectories(view)
        _check_width(model, ds.n_dofs(view), f"{src} (view {view!r})")
        bounds, labels = _predict_one(model, X, dt)
        labels = None if labels[0] is None else labels
        out_dir = Path(args.out) if args.out else src.parent
        out_dir.mkdir(parents=True, exist_ok=True)
        path = out_dir / f"{src.stem}.segmented.npz"
        if path.exists() and not args.overwrite:
            raise ValueError(f"{path} exists; pass --overwrite to replace it")
        meta = {"source": str(src), "segmenter": str(model_path), "dt_assumed": dt}
        pred = SegmentationDataset.from_trajectories(
            X, bounds, labels, view=view, dof_names=ds.dof_names[view], dt=dt, meta=meta,
            names=ds.names,
        )  # fmt: skip
        pred.save(path)
        written.append({"name": src.stem, "n_tasks": len(X), "file": str(path), "dt": dt})
    else:
        dt = args.dt if args.dt is not None else model.dt_
        x = _read_trajectory(src, nan, dt)
        _check_width(model, x.shape[1], src)
        bounds, labels = _predict_one(model, [x], dt)
        out_dir = Path(args.out) if args.out else src.parent
        out_dir.mkdir(parents=True, exist_ok=True)
        target = out_dir / f"{src.stem}{SEGMENTS_SUFFIX}"
        if target.exists() and not args.overwrite:
            raise ValueError(
                f"{target} exists (ground truth?); pass --overwrite or choose another --out"
            )
        path = write_segments(target, bounds[0], labels[0], n_steps=len(x))
        written.append(_entry(src.stem, len(x), bounds[0], labels[0], path, dt))
    print(json.dumps({"model": str(model_path), "outputs": written}, indent=1, default=str))
    return 0


def _entry(name, n_steps, bounds, labels, path, dt) -> dict:
    return {
        "name": name,
        "n_steps": int(n_steps),
        "n_boundaries": int(len(bounds)),
        "labels": labels is not None,
        "file": str(path),
        "dt": dt,
    }


def _cmd_generate(args) -> int:
    import numpy as np

    from .library import load_library
    from .stitch import StitchConfig, stitch

    check_writable(args.out)  # before the (long) generation
    t0 = time.perf_counter()
    lib = load_library(args.library, seed=args.library_seed)
    cfg = StitchConfig(
        n_primitives=tuple(args.n_primitives), dt=args.dt, regime=args.regime, noise=args.noise
    )
    ds = stitch(
        lib,
        args.n,
        seed=args.seed,
        config=cfg,
        workers=args.workers,
        dtype=np.float64 if args.float64 else np.float32,
        progress=not args.no_progress,
    )
    ds.meta["library_spec"] = str(args.library)
    ds.save(args.out)
    summary = ds.summary()
    summary["seconds"] = round(time.perf_counter() - t0, 3)
    print(json.dumps(summary, indent=1, default=str))
    return 0


def _cmd_library(args) -> int:
    from .library import load_library

    if args.out:
        check_writable(args.out)
    lib = load_library(args.library, seed=args.library_seed)
    if args.out:
        lib.save(args.out)
    print(json.dumps(lib.summary(), indent=1, default=str))
    return 0


def _message(exc: Exception) -> str:
    """The text of an error for the command line (no ``[Errno n]`` prefix)."""
    if isinstance(exc, KeyError) and exc.args:
        return str(exc.args[0])
    if isinstance(exc, OSError) and exc.strerror:
        return f"{exc.filename}: {exc.strerror}" if exc.filename else exc.strerror
    return str(exc)


#: commands that live in their own modules: each has ``add_parser(sub)`` and
#: ``run(args) -> int``
_COMMAND_MODULES = {"import": "probseg.mocap.cli", "plot": "probseg.cli_plot"}


def _command_module(name: str):
    import importlib

    module = _COMMAND_MODULES[name]
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as exc:
        if exc.name is not None and module.startswith(exc.name):
            return None  # not part of this installation
        raise


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    parser = argparse.ArgumentParser(prog="probseg", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    _add_generate(sub)
    _add_library(sub)
    _add_fit(sub)
    _add_segment(sub)
    commands = {
        "generate": _cmd_generate,
        "library": _cmd_library,
        "fit": _cmd_fit,
        "segment": _cmd_segment,
    }
    for name in _COMMAND_MODULES:
        mod = _command_module(name)
        if mod is not None:
            mod.add_parser(sub)
            commands[name] = mod.run
    args = parser.parse_args(argv)
    try:
        if args.command in commands:
            return commands[args.command](args)
    except (ValueError, KeyError, OSError) as exc:
        print(f"probseg {args.command}: error: {_message(exc)}", file=sys.stderr)
        return 2
    parser.error(f"unknown command {args.command}")
    return 2
