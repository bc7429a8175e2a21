"""Candidate sources of the EM/HSMM learner on the sandwich scene, rest and blend regimes.

For each boundary regime (``rest``, ``blend``), ``--n-train`` training and
``--n-test`` test tasks are stitched from the built-in sandwich library by the
data code of ``benchmarks.compare`` (:func:`benchmarks.compare.data.generated_set`,
seeds ``2 * seed`` and ``2 * seed + 1`` as there, no cache), Cartesian view.

1. **Proposal model.** A :class:`~probseg.segmenters.neural.NeuralSegmenter`
   with its default settings but ``epochs=--neural-epochs`` is trained on the
   regime's training tasks and saved to ``OUT/neural-REGIME.npz``; its fit
   time and its own F are printed.
2. **(a) Lattice recall.** For every source (``speed``, ``kinematic``,
   ``grid``, ``model``: the saved file, ``speed+model``: the hybrid), the
   candidate cuts of the test tasks at the settings the EM runs use
   (:data:`SOURCES`): ``recall`` is the fraction of true boundaries with a
   candidate within ±0.1 s, ``cand/s`` the candidates per second of movement.
3. **(b) EM.** For each of ``--em-sources``,
   :class:`~probseg.segmenters.em_hsmm.EMHSMMSegmenter` is fitted without
   boundaries on the first ``--em-train`` training tasks (``n_basis=15``, one
   restart, otherwise the default search; :data:`EM_SETTINGS`), and scored on
   the test tasks: F at ±0.1 s and ±0.5 s, the number of primitives ``K``
   (truth: 14) and the fit time. ``labels`` is the semi-supervised fit
   (``init="labels"`` on the same tasks, with their boundaries and labels,
   model-file candidates). ``pretrained`` takes its candidates from the
   detector shipped with the package (trained on synthetic tasks only, not
   on these), and ``pretrained-start`` also starts the unsupervised search
   from that detector's segmentation (``init="proposal"``); neither reads a
   label of the training tasks.

Usage::

    python -m benchmarks.em_candidates [--n-train 200] [--n-test 100] [--em-train 100]
        [--em-sources speed,kinematic,model,speed+model,labels] [--seed 0]
        [--out results/em-candidates] [--csv FILE]

Set ``OMP_NUM_THREADS=1`` (the module does so when it is unset). ``--tiny``
runs a few tasks with tiny settings (used by the tests).
"""

from __future__ import annotations

import os

for _k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_k, "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

#: settings of every source (the model file is filled in per regime)
DENSE = {"max_span": 20, "max_candidates": 80, "max_duration_s": 2.5}
SOURCES = {
    "speed": {"candidates": "speed"},
    "kinematic": {"candidates": "kinematic", **DENSE},
    "grid": {"candidates": "grid", **DENSE},
    "model": {"candidates": "MODEL"},
    "speed+model": {"candidates": ["speed", "MODEL"]},
    "labels": {"candidates": "MODEL", "init": "labels"},
    "pretrained": {"candidates": "pretrained"},
    "pretrained-start": {"candidates": "pretrained", "init": "proposal"},
}
#: sources whose test lattice is another source's (no row of their own in part (a))
SAME_LATTICE = ("labels", "pretrained-start")
#: the EM search settings of part (b) (beside those of the source)
EM_SETTINGS = {"n_basis": 15, "n_restarts": 1}
TINY_EM = {
    "init_primitives": 10,
    "init_trajectories": 5,
    "n_basis": 8,
    "n_iter": 3,
    "tol": 1e-2,
    "n_restarts": 1,
    "move_iter": 1,
    "max_moves": 1,
}
MARGIN_S = 0.1


def _settings(source: str, model_path: Path) -> dict:
    spec = dict(SOURCES[source])
    c = spec["candidates"]
    if c == "MODEL":
        spec["candidates"] = str(model_path)
    elif isinstance(c, list):
        spec["candidates"] = [str(model_path) if v == "MODEL" else v for v in c]
    return spec


def sources_for(settings: dict, dt: float):
    """The candidate sources an EMHSMMSegmenter with ``settings`` uses on data at ``dt``."""
    from probseg.segmenters.em_hsmm import EMHSMMSegmenter
    from probseg.segmenters.em_hsmm.candidates import CandidateSources, parse_sources, read_proposal

    p = EMHSMMSegmenter(**settings).get_params()
    names, model = parse_sources(p["candidates"])
    prop = read_proposal(p["candidates"])[0]
    return CandidateSources(
        names,
        float(p["candidate_threshold"]),
        max(1, int(np.floor(p["candidate_spacing_s"] / dt + 1e-9))),
        float(p["smooth_s"]) / dt,
        int(p["max_candidates"]),
        bool(p["crossings"]),
        p["candidate_columns"],
        prop,
        float(p["proposal_threshold"]),
        model or "",
    )


def lattice_recall(cuts, ds, margin: int) -> tuple[float, float]:
    """Recall of the true boundaries among the cuts (within ``margin``) and cuts per second."""
    hit = total = 0
    for c, b in zip(cuts, ds.boundaries, strict=True):
        for v in b:
            total += 1
            hit += bool(len(c)) and int(np.min(np.abs(c - v))) <= margin
    seconds = sum(len(x) for x in ds.trajectories("cartesian")) * ds.dt
    return hit / max(total, 1), sum(len(c) for c in cuts) / seconds


def _data(regime: str, n_train: int, n_test: int, seed: int, lib_loader):
    from benchmarks.compare.data import generated_set
    from probseg.stitch import StitchConfig

    cfg = StitchConfig(regime=regime)
    train, _ = generated_set(lib_loader, "sandwich", n_train, 2 * seed, cfg, None, False)
    test, _ = generated_set(lib_loader, "sandwich", n_test, 2 * seed + 1, cfg, None, False)
    return train, test


def run(args, out=print) -> list[dict]:
    """Parts 1-3 of the module docstring for every regime; returns one row per result."""
    import torch
    from threadpoolctl import threadpool_limits
    from tqdm import tqdm

    from probseg.library import load_library
    from probseg.metrics import f_score
    from probseg.segmenters.em_hsmm import EMHSMMSegmenter
    from probseg.segmenters.neural import NeuralSegmenter

    torch.set_num_threads(1)
    lib_cache: dict = {}

    def lib_loader():
        if "lib" not in lib_cache:
            lib_cache["lib"] = load_library("sandwich")
        return lib_cache["lib"]

    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    em_extra = dict(TINY_EM) if args.tiny else dict(EM_SETTINGS)
    neural_kw = NeuralSegmenter._get_test_params() if args.tiny else {}
    neural_kw = {**neural_kw, "epochs": int(args.neural_epochs), "seed": int(args.seed)}
    em_sources = [s for s in args.em_sources.split(",") if s]
    rows: list[dict] = []
    steps = len(args.regimes) * (2 + len(SOURCES) - len(SAME_LATTICE) + len(em_sources))
    bar = tqdm(total=steps, desc="em_candidates", unit="step", disable=args.no_progress)
    with threadpool_limits(1):
        for regime in args.regimes:
            train, test = _data(regime, args.n_train, args.n_test, args.seed, lib_loader)
            margin = int(np.floor(MARGIN_S / test.dt + 1e-9))
            out(f"\n## {regime}: {len(train)} training, {len(test)} test tasks, dt {test.dt}")
            bar.update()
            t0 = time.perf_counter()
            neural = NeuralSegmenter(**neural_kw).fit(train)
            fit_s = time.perf_counter() - t0
            model_path = out_dir / f"neural-{regime}.npz"
            neural.save(model_path)
            f = f_score(test.boundaries, neural.predict(test), margin_s=MARGIN_S, dt=test.dt)
            out(f"neural proposal model: fit {fit_s:.1f} s, F {f.f:.3f} ({model_path})")
            rows.append({"regime": regime, "part": "neural", "F": f.f, "fit_s": fit_s})
            bar.update()
            out(f"(a) lattice recall within ±{MARGIN_S} s on the test tasks")
            out(f"{'source':<16} {'recall':>7} {'cand/s':>7}")
            for source in SOURCES:
                if source in SAME_LATTICE:
                    continue
                src = sources_for(_settings(source, model_path), test.dt)
                cuts = src.cuts(test.trajectories("cartesian"), test.dt)
                rec, per_s = lattice_recall(cuts, test, margin)
                out(f"{source:<16} {rec:>7.3f} {per_s:>7.2f}")
                rows.append(
                    {
                        "regime": regime,
                        "part": "recall",
                        "source": source,
                        "recall": rec,
                        "cand_per_s": per_s,
                    }
                )
                bar.update()
            out(f"(b) EM on {min(args.em_train, len(train))} training tasks: {em_extra}")
            out(f"{'source':<16} {'F@0.1s':>7} {'F@0.5s':>7} {'K':>3} {'fit_s':>7}")
            sub = train[: min(args.em_train, len(train))]
            for source in em_sources:
                seg = EMHSMMSegmenter(**{**_settings(source, model_path), **em_extra})
                t0 = time.perf_counter()
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")  # a capped EM run warns; K and F tell
                    seg.fit(sub)
                fit_s = time.perf_counter() - t0
                pred = seg.predict(test)
                f1 = f_score(test.boundaries, pred, margin_s=MARGIN_S, dt=test.dt).f
                f5 = f_score(test.boundaries, pred, margin_s=0.5, dt=test.dt).f
                k = int(seg.n_primitives_)
                out(f"{source:<16} {f1:>7.3f} {f5:>7.3f} {k:>3} {fit_s:>7.1f}")
                rows.append(
                    {
                        "regime": regime,
                        "part": "em",
                        "source": source,
                        "F": f1,
                        "F_0.5": f5,
                        "K": k,
                        "fit_s": fit_s,
                    }
                )
                bar.update()
    bar.close()
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n-train", type=int, default=200, help="training tasks per regime")
    ap.add_argument("--n-test", type=int, default=100, help="test tasks per regime")
    ap.add_argument("--em-train", type=int, default=100, help="training tasks of the EM fits")
    ap.add_argument("--regimes", default="rest,blend", help="boundary regimes, comma-separated")
    ap.add_argument(
        "--em-sources",
        default="speed,kinematic,model,speed+model,labels",
        help=f"sources of part (b), comma-separated, from {', '.join(SOURCES)}",
    )
    ap.add_argument("--neural-epochs", type=int, default=10, help="epochs of the proposal model")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="results/em-candidates", help="folder of the saved models")
    ap.add_argument("--csv", default=None, help="also write the rows to this CSV file")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    ap.add_argument("--tiny", action="store_true", help="tiny settings (smoke test)")
    args = ap.parse_args(argv)
    args.regimes = [r for r in args.regimes.split(",") if r]
    for r in args.regimes:
        if r not in ("rest", "blend"):
            ap.error(f"--regimes: unknown regime {r!r}; expected rest, blend")
    for s in args.em_sources.split(","):
        if s and s not in SOURCES:
            ap.error(f"--em-sources: unknown source {s!r}; expected one of {', '.join(SOURCES)}")
    if min(args.n_train, args.n_test, args.em_train) < 1:
        ap.error("--n-train, --n-test and --em-train must be >= 1")
    t0 = time.perf_counter()
    rows = run(args)
    print(f"\ntotal {time.perf_counter() - t0:.1f} s")
    if args.csv:
        from probseg._io import atomic_write_text

        keys = sorted({k for r in rows for k in r})
        lines = [",".join(keys)] + [",".join(str(r.get(k, "")) for k in keys) for r in rows]
        atomic_write_text(args.csv, "\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
