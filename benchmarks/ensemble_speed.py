"""Training time of a NeuralSegmenter ensemble with its members in one process or several.

Usage::

    python -m benchmarks.ensemble_speed --real results/wiping_force \
        [--members 3] [--jobs 1,2] [--stitched-n 100] [--epochs 5] [--repeats 1]

``fit_recordings`` on all recordings but the first, for every ``n_jobs`` of
``--jobs`` (each member one torch thread), in the order given and then
again in reverse per repeat, so that a machine that slows down in the
middle does not favour one setting. Prints the median fit time per setting,
its ratio to the first, and whether the models predict the same boundaries
and probabilities on the first recording (they must: ``n_jobs`` does not
change the result with one thread per member).
"""

from __future__ import annotations

import os

for _k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_k, "1")

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402


def main(argv=None) -> int:
    from probseg.recordings import load_recordings, resample_recordings
    from probseg.segmenters.neural import NeuralSegmenter

    ap = argparse.ArgumentParser(prog="python -m benchmarks.ensemble_speed", description=__doc__)
    ap.add_argument("--real", required=True, metavar="PATH", help="a labelled-recordings folder")
    ap.add_argument("--members", type=int, default=3)
    ap.add_argument("--jobs", default="1,2", help="comma-separated n_jobs values")
    ap.add_argument("--stitched-n", type=int, default=100)
    ap.add_argument("--epochs", type=int, default=5)
    ap.add_argument("--repeats", type=int, default=1)
    args = ap.parse_args(argv)
    jobs = [int(j) for j in args.jobs.split(",") if j.strip()]
    rec = resample_recordings(load_recordings(args.real))
    if len(rec) < 2:
        print("benchmarks.ensemble_speed: --real needs at least two recordings")
        return 2
    train = list(range(1, len(rec)))
    x = rec.recordings[0].data
    times: dict[int, list[float]] = {j: [] for j in jobs}
    outputs: dict[int, tuple] = {}
    for r in range(args.repeats):
        for j in jobs if r % 2 == 0 else jobs[::-1]:
            model = NeuralSegmenter(
                ensemble=args.members,
                n_jobs=j,
                threads=1,
                stitched_n=args.stitched_n,
                epochs=args.epochs,
                finetune_epochs=max(1, args.epochs // 3),
            )
            t0 = time.perf_counter()
            model.fit_recordings(rec, train)
            times[j].append(time.perf_counter() - t0)
            outputs[j] = (model.predict([x], dt=rec.dt)[0], model.predict_proba([x], dt=rec.dt)[0])
    print(
        f"ensemble of {args.members}, {len(train)} training recordings of {args.real}, "
        f"stitched_n={args.stitched_n}, epochs={args.epochs}, one torch thread per member, "
        f"{os.cpu_count()} CPUs visible, {args.repeats} repeat(s)"
    )
    ref = float(np.median(times[jobs[0]]))
    for j in jobs:
        med = float(np.median(times[j]))
        same_b = np.array_equal(outputs[j][0], outputs[jobs[0]][0])
        same_p = np.array_equal(outputs[j][1], outputs[jobs[0]][1])
        print(
            f"n_jobs={j}: fit {med:.1f} s (median), {ref / med:.2f}x the speed of "
            f"n_jobs={jobs[0]}; same boundaries: {same_b}, same probabilities: {same_p}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
