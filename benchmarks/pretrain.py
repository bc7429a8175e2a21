"""Train the pretrained general boundary detector shipped with probseg.

    python -m benchmarks.pretrain --n-tasks N --epochs E --seed S --out PATH

Generates :func:`probseg.corpus.general_corpus` (``N`` tasks, seed ``S``;
1 to 20 channels, random and built-in libraries, see :mod:`probseg.corpus`),
trains ``NeuralSegmenter(features="general", ...)`` on it (the CPU, or a GPU
when present: ``--device auto``), with a tqdm bar, resumable from the
per-epoch checkpoint ``PATH.ckpt`` (``--checkpoint``), prints the corpus
and training times and the validation F, and writes the model to ``PATH``
(``Segmenter.save``: an ``.npz`` without pickle).

The shipped ``probseg/segmenters/neural/pretrained/general.npz`` was written
with the defaults here (:data:`SETTINGS`, chosen on synthetic data only,
before any real recording was scored) on the two-core CPU of the
development machine:

    OMP_NUM_THREADS=1 python -m benchmarks.pretrain --n-tasks 800 --epochs 8 \
        --seed 0 --threads 2 --out probseg/segmenters/neural/pretrained/general.npz

(training time and validation F in ``docs/measured/pretrained/README.md``).
``--corpus activity`` trains the activity detector instead
(``pretrained/activity.npz``): :func:`probseg.activity_corpus.activity_corpus`,
``features="activity"`` at a model rate of 0.1 s (:data:`ACTIVITY_SETTINGS`).
``--builtin-fraction 0`` trains on random libraries only: a detector that has
never seen a task of the built-in libraries (the sandwich scene, LASA), for
measuring on them without that overlap.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from probseg.activity_corpus import activity_corpus
from probseg.corpus import CorpusConfig, general_corpus
from probseg.segmenters.neural import NeuralSegmenter

#: the detector's settings (``--width`` and ``--depth`` change the two sizes)
SETTINGS = {
    "features": "general",
    "position_columns": None,
    "arch": "tcn",
    "width": 32,
    "depth": 6,
    "kernel": 5,
    "model_dt": 0.02,
    "batch_size": 32,
    "lr": 3e-3,
    "patience": 4,
    "val_fraction": 0.1,
    "margin_s": 0.25,
}
#: the defaults of the command line (the shipped model's)
DEFAULT_N_TASKS, DEFAULT_EPOCHS = 800, 8
#: ``--corpus activity``: the activity detector's settings (the others as above).
#: The model runs at 0.1 s, so its receptive field (253 steps) spans 25 s,
#: several activities; its inputs are computed at the corpus' 0.02 s
ACTIVITY_SETTINGS = {"features": "activity", "model_dt": 0.1}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n-tasks", type=int, default=DEFAULT_N_TASKS, help="corpus tasks")
    ap.add_argument("--epochs", type=int, default=DEFAULT_EPOCHS)
    ap.add_argument("--seed", type=int, default=0, help="seed of the corpus and the training")
    ap.add_argument("--out", type=Path, required=True, help="model file to write (.npz)")
    ap.add_argument("--checkpoint", type=Path, help="per-epoch checkpoint (default OUT.ckpt)")
    ap.add_argument("--device", default="auto", help="cpu, cuda or auto (a GPU when present)")
    ap.add_argument("--threads", type=int, default=None, help="torch threads")
    ap.add_argument("--width", type=int, default=SETTINGS["width"])
    ap.add_argument("--depth", type=int, default=SETTINGS["depth"])
    ap.add_argument(
        "--builtin-fraction",
        type=float,
        default=CorpusConfig.builtin_fraction,
        help="share of corpus tasks from the built-in libraries (0: random libraries only, "
        "a detector that has never seen the sandwich or LASA primitives)",
    )
    ap.add_argument(
        "--blend-share",
        type=float,
        default=CorpusConfig.blend_share,
        help="share of random-library tasks whose neighbours overlap (blended boundaries)",
    )
    ap.add_argument(
        "--corpus",
        choices=("general", "activity"),
        default="general",
        help="general: probseg.corpus.general_corpus (movements); activity: "
        "probseg.activity_corpus.activity_corpus (activities), with ACTIVITY_SETTINGS",
    )
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    if args.n_tasks < 2 or args.epochs < 1:
        ap.error("--n-tasks must be >= 2 and --epochs >= 1")
    if not 0.0 <= args.builtin_fraction <= 1.0 or not 0.0 <= args.blend_share <= 1.0:
        ap.error("--builtin-fraction and --blend-share must be in [0, 1]")
    ckpt = args.checkpoint or args.out.with_name(args.out.name + ".ckpt")
    t0 = time.perf_counter()
    config = CorpusConfig(
        builtin_fraction=float(args.builtin_fraction), blend_share=float(args.blend_share)
    )
    if args.corpus == "activity":
        X, B, _ = activity_corpus(args.n_tasks, seed=args.seed)
    else:
        X, B, _ = general_corpus(args.n_tasks, seed=args.seed, config=config)
    t_corpus = time.perf_counter() - t0
    n_steps = sum(len(x) for x in X)
    print(
        f"corpus: {len(X)} tasks, {n_steps} steps, channels {min(x.shape[1] for x in X)}-"
        f"{max(x.shape[1] for x in X)}, {t_corpus:.1f} s",
        flush=True,
    )
    settings = SETTINGS | {"width": args.width, "depth": args.depth}
    if args.corpus == "activity":
        settings |= ACTIVITY_SETTINGS
    seg = NeuralSegmenter(
        **settings,
        epochs=args.epochs,
        seed=args.seed,
        device=args.device,
        threads=args.threads,
        checkpoint=str(ckpt),
        progress=not args.no_progress,
    )
    t1 = time.perf_counter()
    seg.fit(X, B, dt=0.02)
    t_train = time.perf_counter() - t1
    epochs_run = len(seg.history_)
    print(
        f"training: {t_train:.1f} s ({epochs_run} epochs), validation F "
        f"{seg.val_f_:.3f} at {seg.margin_s} s (threshold {seg.threshold_}, "
        f"min distance {seg.min_distance_} steps)",
        flush=True,
    )
    # the file is settings and weights; the checkpoint path is not part of the model
    seg.set_params(checkpoint=None, progress=False, device="cpu", threads=None)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    seg.save(args.out)
    size = args.out.stat().st_size
    print(f"wrote {args.out} ({size / 1e3:.0f} kB)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
