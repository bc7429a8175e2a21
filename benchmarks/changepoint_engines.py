"""The change-point HSMM's two engines, and duration laws only the Pyro one fits.

For every labelled-recordings folder given (``--real PATH``, repeatable; or
``--planted N`` generated recordings of five changes of mean each), the
unsupervised change-point HSMM (``em_changepoint``, ``init="none"``: one
state, no label read) is fitted on all of the folder's recordings, once per
row:

* ``closed_form``: the closed-form EM (the default engine);
* ``pyro``: the same model written as a Pyro program, fitted by MAP
  (:mod:`probseg.segmenters.em_hsmm.changepoint_pyro`), from the same start;
* ``pyro`` with ``duration="gamma"`` and ``"negbinomial"``: modified models
  that only the Pyro route fits.

Columns: ``objective/bin`` (the log joint per bin at the end: for the
log-normal rows the same function, so the gap between the two engines is
how far each stopped from the maximum), ``fit_s`` (one torch and one BLAS
thread), ``iters`` (EM iterations, or L-BFGS iterations), ``agree`` (F between
this row's boundaries and the closed-form row's, within one bin: 1.0 when
the engines find the same segmentation) and ``F`` against the folder's
labelled boundaries within ``--margin`` seconds (``--margin-samples`` for
a folder without ``dt``). The fit sees no label, so ``F`` is transductive
(the recordings it was fitted on), not the held-out figure of
``benchmarks.compare --real --unlabelled``.

Usage::

    python -m benchmarks.changepoint_engines --real PATH [--real PATH ...]
        [--durations lognormal,gamma,negbinomial] [--margin 0.25] [--planted 0]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from probseg.metrics import f_score
from probseg.recordings import load_recordings
from probseg.segmenters.em_hsmm.changepoint import ChangepointHSMMSegmenter


def _planted(n: int, seed: int = 0):
    """``n`` recordings of five segments at fresh random levels (dt 0.01 s)."""
    from scipy.ndimage import gaussian_filter1d

    rng = np.random.default_rng(seed)
    X, B = [], []
    for _ in range(n):
        parts, bounds, t = [], [], 0
        for _ in range(5):
            m = int(rng.integers(100, 200))
            level = rng.normal(0.0, 1.0, size=2)
            parts.append(level + 0.02 * rng.standard_normal((m, 2)))
            t += m
            bounds.append(t)
        X.append(gaussian_filter1d(np.concatenate(parts), 5.0, axis=0, mode="nearest"))
        B.append(np.array(bounds[:-1]))
    return X, B, 0.01


def _margin(X, B, dt, margin: float) -> int:
    """``margin`` seconds in samples; without ``dt``, 4 % of the median labelled segment."""
    if dt:
        return max(1, int(round(margin / dt)))
    lengths = [np.diff(np.concatenate([[0], b, [len(x)]])) for x, b in zip(X, B, strict=True)]
    return max(1, int(0.04 * np.median(np.concatenate(lengths))))


def _rows(name, X, B, dt, durations, margin):
    m = _margin(X, B, dt, margin)
    out, ref = [], None
    specs = [("closed_form", "lognormal")] + [("pyro", d) for d in durations]
    for engine, duration in specs:
        seg = ChangepointHSMMSegmenter(init="none", engine=engine, duration=duration)
        t0 = time.perf_counter()
        seg.fit(X, dt=dt)
        fit_s = time.perf_counter() - t0
        pred = seg.predict(X, dt=dt)
        if ref is None:
            ref = pred
        one_bin = seg.bin_samples_
        agree = f_score(ref, pred, one_bin).f
        n_bins = sum(len(x) // seg.bin_samples_ for x in X)
        if engine == "closed_form":
            iters = len(seg.history_) - 1
        else:
            iters = seg.lbfgs_iterations_
        out.append(
            {
                "folder": name,
                "engine": engine,
                "duration": duration,
                "objective/bin": seg.history_[-1] / n_bins,
                "fit_s": fit_s,
                "iters": iters,
                "agree": agree,
                "F": f_score(B, pred, m).f,
                "n_boundaries": int(sum(len(p) for p in pred)),
                "n_true": int(sum(len(b) for b in B)),
            }
        )
        print(_line(out[-1]), flush=True)
    return out


def _line(r) -> str:
    it = r["iters"]
    return (
        f"{r['folder']:<14} {r['engine']:<12} {r['duration']:<12} "
        f"{r['objective/bin']:>14.6f} {r['fit_s']:>8.1f} {it!s:>10} "
        f"{r['agree']:>6.3f} {r['F']:>6.3f} {r['n_boundaries']:>5d}/{r['n_true']:<5d}"
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.changepoint_engines")
    ap.add_argument("--real", action="append", default=[], help="a labelled-recordings folder")
    ap.add_argument("--planted", type=int, default=0, help="generated recordings (0: none)")
    ap.add_argument("--durations", default="lognormal,gamma,negbinomial")
    ap.add_argument("--margin", type=float, default=0.25, help="seconds (folders with dt)")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    import torch

    torch.set_num_threads(args.threads)
    os.environ.setdefault("OMP_NUM_THREADS", str(args.threads))
    if not args.real and not args.planted:
        ap.error("give --real PATH or --planted N")
    durations = [d for d in args.durations.split(",") if d]
    print(f"threads: {args.threads} (torch), OMP_NUM_THREADS={os.environ['OMP_NUM_THREADS']}")
    print(
        f"{'folder':<14} {'engine':<12} {'duration':<12} {'objective/bin':>14} {'fit_s':>8} "
        f"{'iters':>10} {'agree':>6} {'F':>6} {'pred/true':>11}"
    )
    if args.planted:
        X, B, dt = _planted(args.planted)
        _rows("planted", X, B, dt, durations, args.margin)
    for path in args.real:
        rs = load_recordings(path)
        X = [r.data for r in rs.recordings]
        B = [r.boundaries for r in rs.recordings]
        dt = rs.dt
        _rows(os.path.basename(os.path.normpath(path)), X, B, dt, durations, args.margin)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
