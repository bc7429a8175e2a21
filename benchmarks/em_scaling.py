"""How the EM / HSMM library learner scales, and what it finds on the sandwich scene.

For each training size ``n`` (default 50, 100, 200, 400 tasks), tasks are
stitched from the built-in sandwich library (``probseg.stitch.stitch(lib, n,
seed=seed)``, ``--regime`` rest (default) or blend, 14 primitives) and
:class:`probseg.segmenters.em_hsmm.EMHSMMSegmenter` is fitted on their Cartesian view
without boundaries. It is then scored on held-out tasks (a different seed):

* ``fit_s``: wall time of ``fit`` (one BLAS thread per process; ``--jobs``
  worker processes, one per basis size of the segmenter's grid, default 2:
  the two cores of the reference machine);
* ``F``, ``P``, ``R``: neighbourhood F-score of the Viterbi boundaries at the
  0.1 s margin (micro-averaged);
* ``K``: number of primitives the model chose (truth: 14);
* ``ARI``: adjusted Rand index of the per-sample primitive labels
  (:func:`probseg.metrics.label_scores`);
* ``zvc_F``: the zero-velocity baseline (``zvc``) under the same protocol
  (fitted on the same training trajectories without boundaries, so with its
  default settings, untuned).

The last line gives the growth exponent of the fit time, the slope of
``log(fit_s)`` over ``log(n)``.

Usage::

    python -m benchmarks.em_scaling [--sizes 50,100,200,400] [--n-test 100] [--seed 0]
                                    [--regime rest|blend] [--restarts 3] [--jobs 2]
                                    [--csv out.csv] [--plain]

``--plain`` fits with plain EM steps in the final runs (``accelerate=False``,
the setting before over-relaxed steps became the default), for a before /
after comparison; ``final_it`` is the number of iterations of the last run
(the refinement on all tasks) and ``conv`` whether it converged within
``n_iter``.

``--tiny`` runs a few tasks with tiny settings (used by the tests).
"""

from __future__ import annotations

import os

for _k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_k, "1")

import argparse  # noqa: E402
import csv  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402

TINY = {
    "init_primitives": 10,
    "init_trajectories": 5,
    "n_basis": 8,
    "max_span": 5,
    "n_iter": 3,
    "tol": 1e-2,
    "n_restarts": 1,
    "move_iter": 1,
    "max_moves": 1,
}


def run(
    sizes,
    n_test: int,
    seed: int,
    restarts: int | None,
    jobs: int = 1,
    tiny: bool = False,
    out=print,
    regime: str = "rest",
    accelerate: bool = True,
):
    """Fit and score at every size; returns one dict per size."""
    from threadpoolctl import threadpool_limits

    from probseg.library import load_library
    from probseg.metrics import f_score, label_scores
    from probseg.segmenters.base import get_segmenter
    from probseg.segmenters.em_hsmm import EMHSMMSegmenter
    from probseg.stitch import StitchConfig, stitch

    lib = load_library("sandwich")
    cfg = StitchConfig(regime=regime)
    test = stitch(lib, n_test, seed=seed + 1000, dtype=np.float64, config=cfg)
    lengths = [len(x) for x in test.trajectories("cartesian")]
    params = dict(TINY) if tiny else {}
    if restarts is not None:
        params["n_restarts"] = int(restarts)
    params["n_jobs"] = int(jobs)
    params["accelerate"] = bool(accelerate)
    rows = []
    out(
        f"sandwich, {regime} regime, Cartesian view, {lib.n_primitives} true primitives; "
        f"held-out: {n_test} tasks; n_jobs={jobs}, one BLAS/torch thread per process; "
        f"seed {seed}; accelerate={bool(accelerate)}"
    )
    out(
        f"{'n':>5} {'fit_s':>8} {'K':>3} {'F':>6} {'P':>6} {'R':>6} {'ARI':>6} {'zvc_F':>6} "
        f"{'final_it':>8} {'conv':>5}"
    )
    with threadpool_limits(1):
        for n in sizes:
            train = stitch(lib, int(n), seed=seed, dtype=np.float64, config=cfg)
            seg = EMHSMMSegmenter(seed=seed, **params)
            t0 = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # non-convergence of tiny settings
                seg.fit(train)
            fit_s = time.perf_counter() - t0
            pred = seg.predict(test)
            labels = seg.predict_labels(test)
            f = f_score(test.boundaries, pred, margin_s=0.1, dt=test.dt)
            ari = label_scores(test.boundaries, test.labels, pred, labels, lengths).ari
            zvc = get_segmenter("zvc").fit(train.trajectories("cartesian"), dt=train.dt)
            fz = f_score(test.boundaries, zvc.predict(test), margin_s=0.1, dt=test.dt)
            row = {
                "regime": regime,
                "n_train": int(n),
                "fit_s": fit_s,
                "K": int(seg.n_primitives_),
                "F": f.f,
                "P": f.precision,
                "R": f.recall,
                "ARI": ari,
                "zvc_F": fz.f,
                "final_iterations": int(seg.search_log_[-1]["iterations"]),
                "final_converged": bool(seg.search_log_[-1]["converged"]),
            }
            rows.append(row)
            out(
                f"{n:>5} {fit_s:>8.1f} {row['K']:>3} {f.f:>6.3f} {f.precision:>6.3f} "
                f"{f.recall:>6.3f} {ari:>6.3f} {fz.f:>6.3f} {row['final_iterations']:>8} "
                f"{'yes' if row['final_converged'] else 'no':>5}"
            )
    if len(rows) > 1:
        slope = np.polyfit(
            np.log([r["n_train"] for r in rows]), np.log([r["fit_s"] for r in rows]), 1
        )[0]
        out(f"fit time grows as n^{slope:.2f}")
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", default="50,100,200,400", help="training sizes, comma-separated")
    ap.add_argument("--n-test", type=int, default=100, help="held-out tasks")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--regime", choices=["rest", "blend"], default="rest")
    ap.add_argument("--restarts", type=int, default=None, help="n_restarts of the segmenter")
    ap.add_argument(
        "--jobs", type=int, default=2, help="n_jobs of the segmenter (worker processes)"
    )
    ap.add_argument("--csv", default=None, help="also write the rows to this CSV file")
    ap.add_argument("--tiny", action="store_true", help="tiny settings (smoke test)")
    ap.add_argument(
        "--plain", action="store_true", help="plain EM steps in the final runs (accelerate=False)"
    )
    args = ap.parse_args(argv)
    sizes = [int(s) for s in args.sizes.split(",") if s.strip()]
    if not sizes or min(sizes) < 1:
        ap.error("--sizes must list positive integers")
    rows = run(
        sizes,
        args.n_test,
        args.seed,
        args.restarts,
        args.jobs,
        tiny=args.tiny,
        regime=args.regime,
        accelerate=not args.plain,
    )
    if args.csv:
        with open(args.csv, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
