"""The closed loop with no label anywhere: demonstrations to a library to a detector.

Unlabelled demonstrations -> EM/HSMM library (:class:`EMHSMMSegmenter`, fitted
without boundaries, :meth:`~EMHSMMSegmenter.to_library`) -> StitchMP tasks of
that library (:func:`probseg.stitch.stitch`) -> a neural boundary detector
trained on them (:class:`NeuralSegmenter`, default settings) -> segments of
held-out demonstrations. No boundary or label of the demonstrations is used
at any step; the labels of the stitched tasks are the learned primitives'.

For each boundary regime of the sandwich scene (``rest``, ``blend``),
``--n-train`` training and ``--n-test`` test tasks are stitched from the
built-in sandwich library by the data code of ``benchmarks.compare``
(:func:`benchmarks.compare.data.generated_set`, seeds ``2 * seed`` and
``2 * seed + 1`` as there), Cartesian view; the training tasks play the
unlabelled demonstrations. The learned library's tasks are stitched in both
regimes (half each, ``--n-stitched`` in all): the regime of a user's
demonstrations is not known in advance.

Rows per regime, F at ±0.1 s (and ±0.5 s) on the test tasks, micro-averaged:

* ``closed_loop``: the loop's detector (its defaults: two rounds, the
  detector trained on the learned library's tasks and on the demonstrations
  cut by the EM stage; :class:`~probseg.segmenters.closed_loop.ClosedLoopSegmenter`);
* ``loop_round1_stitched``: the loop as it was before those defaults, in the
  same run: a detector trained on the stitched tasks of the first round's
  library alone (the same EM fit, library and tasks);
* ``em_hsmm``: the EM learner's own Viterbi boundaries (unsupervised), of the
  last round; ``em_hsmm_round1``: of the first (with one round, the same);
* ``zvc``: the zero-velocity detector with its default settings (unsupervised);
* ``neural_supervised``: the neural detector trained on the labelled training
  tasks (the paper's route, which uses the labels), for reference.

``K`` is the number of learned primitives (truth: 14). Times are wall-clock
seconds on this machine with one BLAS / torch thread; the ``closed_loop`` row's
is the whole chain (:class:`probseg.segmenters.closed_loop.ClosedLoopSegmenter`:
EM, library, stitching, detector), so the ``em_hsmm`` row, the same EM fit,
has none of its own.

Usage::

    python -m benchmarks.closed_loop [--n-train 200] [--n-test 100] [--n-stitched 400]
        [--regime rest|blend|both] [--seed 0] [--em KEY=VALUE ...] [--csv FILE]
        [--rounds 2] [--no-self-train]

``--em KEY=VALUE`` (repeatable) sets an EM/HSMM setting of the loop's first
stage (the value read as JSON where it parses, else as a string), e.g.
``--em init=proposal --em candidates=pretrained``: the EM learner started from
the segmentation of the detector shipped with the package (trained on
synthetic tasks only; still no label of the demonstrations).

``--tiny`` runs a few tasks with tiny settings (used by the tests).
"""

from __future__ import annotations

import os

for _k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_k, "1")

import argparse  # noqa: E402
import csv  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

#: settings of the tiny smoke run (tests)
TINY_EM = {
    "n_basis": 6,
    "init_primitives": 12,
    "n_restarts": 1,
    "max_moves": 2,
    "move_iter": 2,
    "n_iter": 5,
    "tol": 1e-2,
}
TINY_NEURAL = {"epochs": 2, "width": 8, "depth": 2}


def run_regime(
    regime: str,
    n_train: int,
    n_test: int,
    n_stitched: int,
    seed: int,
    tiny=False,
    em=None,
    rounds: int = 2,
    self_train: bool = True,
):
    """The rows of one regime (see the module docstring)."""
    from benchmarks.compare.data import generated_set
    from probseg.library import load_library
    from probseg.metrics import f_score
    from probseg.segmenters.base import get_segmenter
    from probseg.segmenters.closed_loop import ClosedLoopSegmenter
    from probseg.segmenters.neural import NeuralSegmenter
    from probseg.stitch import StitchConfig

    def loader():
        return load_library("sandwich")

    cfg = StitchConfig(regime=regime)
    train, _ = generated_set(loader, "sandwich", n_train, 2 * seed, cfg, None, False)
    test, _ = generated_set(loader, "sandwich", n_test, 2 * seed + 1, cfg, None, False)
    Xtr = train.trajectories("cartesian")

    def score(seg, t_fit, **extra):
        pred = seg.predict(test)
        f1 = f_score(test.boundaries, pred, margin_s=0.1, dt=test.dt)
        f5 = f_score(test.boundaries, pred, margin_s=0.5, dt=test.dt)
        return {
            "regime": regime,
            "F": f1.f,
            "P": f1.precision,
            "R": f1.recall,
            "F_0.5s": f5.f,
            "fit_s": t_fit,
            **extra,
        }

    rows = []
    neural_kw = dict(TINY_NEURAL if tiny else {})
    em_kw = {**(TINY_EM if tiny else {}), **(em or {})}
    loop = ClosedLoopSegmenter(
        em=em_kw or None,
        detector=neural_kw or None,
        n_stitched=n_stitched,
        library_demos=10,
        self_train=self_train,
        rounds=rounds,
        seed=seed,
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # non-convergence of tiny settings
        t0 = time.perf_counter()
        loop.fit(Xtr, dt=train.dt)
        t_loop = time.perf_counter() - t0
    k = int(loop.n_primitives_)
    first = loop.em_stages[0]
    k1 = int(first.n_primitives_)
    rows.append(score(first, float("nan"), method="em_hsmm_round1", K=k1))
    rows.append(score(loop.em_segmenter, float("nan"), method="em_hsmm", K=k))
    rows.append(score(loop, t_loop, method="closed_loop", K=k))
    # the previous loop: the first round's library, its stitched tasks alone
    t0 = time.perf_counter()
    lib1 = first.to_library(n_demos=10, seed=seed)
    old = NeuralSegmenter(**neural_kw, seed=seed).fit(loop.stitched_tasks(lib1))
    rows.append(score(old, time.perf_counter() - t0, method="loop_round1_stitched", K=k1))
    t0 = time.perf_counter()
    zvc = get_segmenter("zvc").fit(Xtr, dt=train.dt)
    rows.append(score(zvc, time.perf_counter() - t0, method="zvc"))
    t0 = time.perf_counter()
    sup = NeuralSegmenter(**neural_kw, seed=seed).fit(train)
    rows.append(score(sup, time.perf_counter() - t0, method="neural_supervised"))
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n-train", type=int, default=200, help="unlabelled training tasks")
    ap.add_argument("--n-test", type=int, default=100, help="held-out tasks")
    ap.add_argument(
        "--n-stitched", type=int, default=400, help="tasks stitched from the learned library"
    )
    ap.add_argument("--regime", choices=["rest", "blend", "both"], default="both")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--csv", default=None, help="also write the rows to this CSV file")
    ap.add_argument("--tiny", action="store_true", help="tiny settings (smoke test)")
    ap.add_argument("--rounds", type=int, default=2, help="EM -> detector rounds of the loop")
    ap.add_argument(
        "--no-self-train",
        action="store_true",
        help="train the loop's detector on the stitched tasks only",
    )
    ap.add_argument(
        "--em", action="append", default=[], metavar="KEY=VALUE", help="an EM/HSMM setting"
    )
    args = ap.parse_args(argv)
    em = {}
    for item in args.em:
        key, sep, text = item.partition("=")
        if not sep or not key:
            ap.error(f"--em expects KEY=VALUE; got {item!r}")
        try:
            em[key] = json.loads(text)
        except json.JSONDecodeError:
            em[key] = text
    if min(args.n_train, args.n_test, args.n_stitched) < 2:
        ap.error("--n-train, --n-test and --n-stitched must be >= 2")
    if args.rounds < 1:
        ap.error("--rounds must be >= 1")
    regimes = ["rest", "blend"] if args.regime == "both" else [args.regime]
    import torch

    torch.set_num_threads(1)
    rows = []
    cols = ("F", "P", "R")
    print(
        f"{'regime':<6} {'method':<20} "
        + " ".join(f"{c:>6}" for c in cols)
        + f" {'F@0.5s':>7} {'K':>3} {'fit_s':>7}"
    )
    print(f"loop: rounds {args.rounds}, self_train {not args.no_self_train}; threads 1")
    for regime in regimes:
        for row in run_regime(
            regime,
            args.n_train,
            args.n_test,
            args.n_stitched,
            args.seed,
            args.tiny,
            em,
            rounds=args.rounds,
            self_train=not args.no_self_train,
        ):
            rows.append(row)
            k = row.get("K", "")
            print(
                f"{regime:<6} {row['method']:<20} {row['F']:>6.3f} {row['P']:>6.3f} "
                f"{row['R']:>6.3f} {row['F_0.5s']:>7.3f} {k!s:>3} {row['fit_s']:>7.1f}",
                flush=True,
            )
    if args.csv:
        keys = sorted({k for r in rows for k in r})
        with open(args.csv, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=keys)
            w.writeheader()
            w.writerows(rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
