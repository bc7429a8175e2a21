"""``python -m probseg plot``: draw a recording with a saved model's boundaries.

The figure is :func:`probseg.plotting.plot_segmentation`; this module reads the
input (a trajectory file, or a recording of a labelled-recordings folder), loads
the model and writes the PNG. Like :mod:`probseg.cli` it is a command module:
it may import the segmenters, which the core never does.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ._io import check_writable
from ._validation import as_trajectory
from .plotting import plot_segmentation, save_png


# ------------------------------------------------------------------ command line
def add_parser(sub) -> None:
    """The ``plot`` subcommand of ``python -m probseg``."""
    p = sub.add_parser(
        "plot",
        help="draw a recording with a saved model's boundaries (PNG)",
        description="Draw a recording, its true segments where known and the boundaries "
        "(and boundary probability) of a saved model.",
    )
    p.add_argument(
        "recording",
        nargs="?",
        default=None,
        help="trajectory file (.csv with a header row, .npy, one-array .npz); a "
        "NAME.segments.json beside it is drawn as the truth",
    )
    p.add_argument("--model", required=True, help="saved segmenter (.npz, from probseg fit)")
    p.add_argument("--folder", default=None, help="a folder of labelled recordings")
    p.add_argument("--name", default=None, help="with --folder: the recording to draw")
    p.add_argument("--out", default=None, help="PNG to write (default: NAME.segmentation.png here)")
    p.add_argument("--dt", type=float, default=None, help="sampling period of the input (s)")
    p.add_argument("--max-channels", type=int, default=8, help="channels drawn at most")


def _read_trajectory(path: Path):
    """``(x, channel names or None)`` of a trajectory file (the reader of ``probseg segment``)."""
    from .cli import read_trajectory_file

    data, names = read_trajectory_file(path)
    return as_trajectory(data, str(path), min_steps=2), names


def _load_model(path: Path):
    """A saved segmenter (a command module may reach the segmenters; the core may not)."""
    from .segmenters.base import Segmenter

    return Segmenter.load(path)


def _input_of(args):
    """``(name, x, dt, truth, labels, channel names, source)`` of the input to draw."""
    from .recordings import load_recordings, read_segments

    if (args.recording is None) == (args.folder is None):
        raise ValueError("give a RECORDING file or --folder FOLDER --name NAME (one of them)")
    if args.folder is not None:
        if args.name is None:
            raise ValueError(f"--folder {args.folder}: name the recording to draw with --name")
        if not Path(args.folder).is_dir():
            raise FileNotFoundError(f"--folder {args.folder}: no such folder")
        recset = load_recordings(args.folder)
        if args.name not in recset.names:
            raise ValueError(
                f"--name {args.name!r}: no such recording in {args.folder}; "
                f"recordings: {recset.names}"
            )
        rec = recset[args.name]
        dt = args.dt if args.dt is not None else recset.dt_of(rec)
        source = Path(args.folder) / f"{rec.name}.csv"
        return rec.name, rec.data, dt, rec.boundaries, rec.labels, recset.dof_names, source
    if args.name is not None:
        raise ValueError("--name applies to a recording of --folder")
    path = Path(args.recording)
    if not path.is_file():
        raise FileNotFoundError(f"recording {args.recording}: no such file")
    x, names = _read_trajectory(path)
    truth = labels = None
    seg_file = path.with_name(f"{path.stem}.segments.json")
    if seg_file.is_file():
        segments = read_segments(seg_file, n_steps=len(x))
        truth = np.array([s for s, _e, _lab in segments[1:]], dtype=np.int64)
        labels = [lab for _s, _e, lab in segments]
    return path.stem, x, args.dt, truth, labels, names, path


def run(args) -> int:
    """``python -m probseg plot``: draw the input with the model's boundaries; returns 0."""
    model_path = Path(args.model)
    if not model_path.is_file():
        raise FileNotFoundError(f"--model {args.model}: no such file")
    if args.max_channels < 1:
        raise ValueError(f"--max-channels must be >= 1; got {args.max_channels}")
    if args.out is not None:
        check_writable(args.out)
    name, x, dt, truth, labels, channel_names, source = _input_of(args)
    out = check_writable(args.out if args.out is not None else f"{name}.segmentation.png")
    model = _load_model(model_path)
    expected = getattr(model, "n_dofs_", None)
    if not getattr(model, "any_dofs", False) and expected is not None:
        if x.shape[1] != int(expected):
            raise ValueError(
                f"{source}: expected {expected} columns (the model {model_path} was fitted on "
                f"{expected} DoFs), found {x.shape[1]}"
            )
    if dt is None:
        dt = getattr(model, "dt_", None)
    pred = model.predict([x], dt=dt)[0]
    proba = {model_path.stem: model.predict_proba([x], dt=dt)[0]} if model.has_proba else None
    fig = plot_segmentation(
        x,
        dt=dt,
        truth=truth,
        labels=labels,
        rows={model_path.stem: pred},
        proba=proba,
        title=f"{name}: {type(model).__name__} ({model_path.name})",
        max_channels=args.max_channels,
        channel_names=channel_names,
        notes=None if truth is not None else ["no truth known for this recording"],
    )
    save_png(fig, out)
    print(
        json.dumps(
            {
                "figure": str(out),
                "recording": str(source),
                "model": str(model_path),
                "dt": dt,
                "n_boundaries": int(len(pred)),
                "truth": truth is not None,
                "proba": proba is not None,
            },
            indent=1,
        )
    )
    return 0
