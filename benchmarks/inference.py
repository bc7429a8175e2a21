"""Inference speed of the neural detector: a saved model on many short tasks, or long recordings.

Usage::

    python -m benchmarks.inference --model results/table1/models/neural-rest-n10000.npz
        [--data results/table1/data/sandwich-rest-n1000-seed31.npz] [--threads 1,2]

    python -m benchmarks.inference --long 120 [--threads 1] [--repeats 5]

With ``--model``: batched ``predict`` throughput (trajectories per second,
median of repeats) for each torch thread count, and the time KernelCPD (rbf
kernel, fixed penalty, C implementation) takes for one trajectory of the
same set.

With ``--long S`` and no ``--model``: a small seeded ``NeuralSegmenter`` is
fitted through ``fit_recordings`` (default transfer options, ``decode``
included, so the decoder runs under the training recordings' label
sequences with the duration prior) on synthetic wiping recordings at
dt = 0.01 s: rest, reach, wipe (a circular oscillation), retract, repeated
over the recording. The training set holds three recordings of each test
length, so every test recording's label sequence is in the grammar. Then
``predict`` is timed on one new recording of 10 s, 30 s, 60 s ... up to
``S`` seconds, one at a time: the features, the network's forward pass and
the decoding separately and the whole ``predict`` (median of ``--repeats``).
With ``--model`` and ``--long`` the saved model is timed on the same
recordings instead (it must read x y z only).
"""

from __future__ import annotations

import os

for _k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_k, "1")

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

#: sampling period of the synthetic long recordings (seconds)
LONG_DT = 0.01
#: mean length of one rest-reach-wipe-retract cycle of a long recording (seconds)
CYCLE_S = 5.0
#: lengths (seconds) at which ``--long`` times ``predict`` (those up to its value)
LONG_LENGTHS = (10, 30, 60, 120)


def _min_jerk(a, b, n):
    s = np.linspace(0.0, 1.0, n)[:, None]
    return a + (b - a) * (10 * s**3 - 15 * s**4 + 6 * s**5)


def cyclic_recording(name: str, seconds: float, rng, dt: float = LONG_DT, group=None):
    """A synthetic wiping recording of ``seconds``: repeated rest-reach, wipe, retract.

    ``max(1, round(seconds / CYCLE_S))`` cycles; in each the arm rests at
    home (part of the ``reach`` segment), reaches the table, wipes a circle
    about once a second (``wipe``) and goes back home (``retract``). The
    phase lengths are drawn at random and then scaled together so that the
    recording is ``seconds`` long.
    """
    from probseg.recordings import Recording

    n_total = int(round(seconds / dt))
    n_cycles = max(1, int(round(seconds / CYCLE_S)))
    per_s = 0.01 / dt  # the phase lengths below are in 0.01 s steps
    raw = rng.uniform([40, 90, 200, 90], [60, 110, 300, 110], size=(n_cycles, 4)) * per_s
    raw *= n_total / raw.sum()
    lengths = np.maximum(np.rint(raw).astype(np.int64), 8)
    lengths[-1, -1] += n_total - lengths.sum()
    home = np.array([0.5, 0.0, 0.4]) + 0.01 * rng.standard_normal(3)
    parts, bounds, labels = [], [], []
    n = 0
    for rest, reach, wipe, back in lengths:
        table = np.array([0.6, 0.1, 0.1]) + 0.02 * rng.standard_normal(3)
        t = np.arange(wipe) * dt
        f = rng.uniform(0.9, 1.1)
        osc = table + 0.05 * np.stack(
            [np.sin(2 * np.pi * f * t), 1 - np.cos(2 * np.pi * f * t), 0 * t], axis=1
        )
        end = home + 0.01 * rng.standard_normal(3)
        parts += [
            np.repeat(home[None], rest, 0),
            _min_jerk(home, table, reach),
            osc,
            _min_jerk(osc[-1], end, back),
        ]
        if n:
            bounds.append(n)
        bounds += [n + rest + reach, n + rest + reach + wipe]
        labels += ["reach", "wipe", "retract"]
        n += rest + reach + wipe + back
        home = end
    x = np.concatenate(parts)
    x = x + 1e-4 * rng.standard_normal(x.shape)
    return Recording.from_boundaries(name, x, bounds, labels, group=group)


def long_recordings(lengths, per_length: int, seed: int, dt: float = LONG_DT):
    """``per_length`` cyclic recordings of every length (seconds), as a RecordingSet."""
    from probseg.recordings import RecordingSet

    rng = np.random.default_rng(seed)
    recs = [
        cyclic_recording(f"s{int(s)}r{i}", s, rng, dt, group=f"s{int(s)}r{i}")
        for s in lengths
        for i in range(per_length)
    ]
    return RecordingSet(recs, dt, "cartesian", ["x", "y", "z"])


def long_model(lengths, seed: int, stitched_n: int, epochs: int, threads: int):
    """A seeded NeuralSegmenter (default network) briefly fitted on three cyclic
    recordings per length."""
    from probseg.segmenters.neural import NeuralSegmenter

    train = long_recordings(lengths, 3, seed)
    seg = NeuralSegmenter(
        epochs=epochs,
        patience=epochs,
        stitched_n=stitched_n,
        finetune_epochs=max(1, epochs // 2),
        threads=threads,
        seed=seed,
    )
    return seg.fit_recordings(train)


def _median_time(fn, repeats: int) -> tuple[float, object]:
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times)), out


def time_long(seg, lengths, threads, repeats: int, seed: int) -> None:
    """Per-stage times of ``predict`` on one new cyclic recording of every length."""
    import torch

    from probseg.segmenters.neural.decoding import decode_outputs
    from probseg.segmenters.neural.networks import network_outputs

    rng = np.random.default_rng(seed + 1000)
    tests = [cyclic_recording(f"test{int(s)}", s, rng) for s in lengths]
    grammar = getattr(seg, "grammar_", None)
    if grammar:
        slots = sorted(len(q) for q in grammar["sequences"])
        print(
            f"grammar: {len(slots)} label sequences of {slots} segments, duration prior "
            f"{'on' if grammar.get('log_dur') else 'off'}; model_dt={seg.model_dt_}"
        )
    else:
        print("no grammar: boundaries are peaks of the boundary probability")
    print(
        f"torch {torch.__version__}, {os.cpu_count()} CPUs, load average "
        f"{os.getloadavg()[0]:.2f} at the start (other processes share the CPUs)"
    )
    print(
        "| torch threads | recording | model steps | features ms | forward ms | decode ms "
        "| predict ms |"
    )
    print("|---:|---:|---:|---:|---:|---:|---:|")
    net = seg.net_.eval()
    scale = seg._decode_scale() if grammar else None
    for th in threads:
        torch.set_num_threads(th)
        for rec in tests:
            x = rec.data
            seg.predict([x], dt=LONG_DT)  # warm-up
            t_f, feats = _median_time(lambda x=x: seg._standardised_features([x], LONG_DT), repeats)
            t_n, outs = _median_time(
                lambda f=feats: network_outputs(net, f, torch, torch.device("cpu")), repeats
            )
            if grammar:
                t_d, dec = _median_time(
                    lambda o=outs[0]: decode_outputs(o, grammar, seg.classes_, scale), repeats
                )
            else:
                t_d, dec = 0.0, None
            t_p, pred = _median_time(lambda x=x: seg.predict([x], dt=LONG_DT), repeats)
            if dec is not None:  # the stages are those of predict
                r = seg._model_steps_per_step(LONG_DT)
                b = np.unique(np.rint(dec[0] / r).astype(np.int64))
                assert np.array_equal(b[(b > 0) & (b < len(x))], pred[0])
            print(
                f"| {th} | {len(x) * LONG_DT:.0f} s | {len(feats[0])} | {1e3 * t_f:.1f} "
                f"| {1e3 * t_n:.1f} | {1e3 * t_d:.1f} | {1e3 * t_p:.1f} |"
            )
    print(f"(median of {repeats}; recordings at dt={LONG_DT}, one at a time)")


def short_tasks(args) -> int:
    """The batched throughput on many short tasks (the ``--model`` mode without ``--long``)."""
    import ruptures as rpt
    import torch

    from probseg.data import SegmentationDataset
    from probseg.library import load_library
    from probseg.segmenters.base import Segmenter
    from probseg.stitch import stitch

    seg = Segmenter.load(args.model)
    if args.data:
        ds = SegmentationDataset.load(args.data)
    else:
        ds = stitch(load_library("sandwich"), 1000, seed=31)
    X = ds.trajectories("cartesian")
    steps = float(np.mean([len(x) for x in X]))
    print(f"{len(X)} trajectories, mean {steps:.0f} steps at dt={ds.dt}; model {args.model}")
    for th in (int(t) for t in args.threads.split(",")):
        torch.set_num_threads(th)
        seg.predict(X[:20], dt=ds.dt)
        times = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            seg.predict(X, dt=ds.dt)
            times.append(time.perf_counter() - t0)
        med = float(np.median(times))
        print(
            f"torch threads {th}: {len(X) / med:,.0f} trajectories/s "
            f"({1e3 * med / len(X):.3f} ms each, median of {args.repeats})"
        )
    sig = np.asarray(X[0], dtype=np.float64)
    algo = rpt.KernelCPD(kernel="rbf", min_size=10)
    t_k = []
    for x in X[:50]:
        t0 = time.perf_counter()
        algo.fit(np.asarray(x, dtype=np.float64)).predict(pen=5.0)
        t_k.append(time.perf_counter() - t0)
    print(
        f"ruptures KernelCPD (rbf, pen 5): {1e3 * np.median(t_k):.2f} ms per trajectory "
        f"(median over 50; first has {len(sig)} steps)"
    )
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=None)
    ap.add_argument(
        "--data",
        default=None,
        help="a saved SegmentationDataset (default: 1,000 new sandwich tasks)",
    )
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument(
        "--long",
        type=float,
        default=None,
        metavar="S",
        help="time predict on single long recordings of 10 s, 30 s, ... up to S seconds",
    )
    ap.add_argument("--seed", type=int, default=0, help="--long: model and recordings")
    ap.add_argument("--stitched-n", type=int, default=60, help="--long: tasks to stitch")
    ap.add_argument("--epochs", type=int, default=4, help="--long: training epochs")
    args = ap.parse_args(argv)
    if args.long is None:
        if not args.model:
            ap.error("give --model, or --long to time long recordings")
        return short_tasks(args)
    lengths = [s for s in LONG_LENGTHS if s <= args.long] or [args.long]
    threads = [int(t) for t in args.threads.split(",")]
    t0 = time.perf_counter()
    if args.model:
        from probseg.segmenters.base import Segmenter

        seg = Segmenter.load(args.model)
        print(f"model {args.model}")
    else:
        seg = long_model(lengths, args.seed, args.stitched_n, args.epochs, threads[0])
        print(
            f"model: NeuralSegmenter(epochs={args.epochs}, "
            f"stitched_n={args.stitched_n}, seed={args.seed}), fit_recordings on 3 cyclic "
            f"recordings of each of {lengths} s (transfer={seg.transfer!r}), "
            f"{time.perf_counter() - t0:.0f} s"
        )
    time_long(seg, lengths, threads, args.repeats, args.seed)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
