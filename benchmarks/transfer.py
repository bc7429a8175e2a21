"""Synthetic-to-real ablation of the neural detector on labelled recordings.

    python -m benchmarks.transfer --real ../shared/data/kuka_recordings/wiping \
        --real ../shared/data/kuka_recordings/grating

For every variant (a feature set and a subset of the ``transfer`` options of
:class:`probseg.segmenters.neural.NeuralSegmenter`, see
:mod:`probseg.simreal`) and every leave-one-group-out fold of each
recordings folder, the detector is trained with ``fit_recordings`` on the
fold's training recordings only and scored on the held-out group. Beside the
real F-score the table gives the two synthetic figures that measure the gap:

* ``syn val F``: F on the stitched validation split the training used;
* ``syn test F``: F on 100 new tasks stitched from the same training
  recordings with the same options and another seed (the library's own
  held-out tasks).

Margins as in ``benchmarks.compare``: 0.1 s (headline) and 0.25 s for data
with a rate; 2 % and 4 % of the median segment length, in samples, without.
For data without a rate every detector runs at the effective rate that makes
the headline margin 0.1 s (as ``benchmarks.compare`` does).

Ensemble rows (``ENSEMBLES``: ``default x3``, ``mix3``) train several networks
per fold and average their probabilities before decoding
(``NeuralSegmenter(ensemble=...)``); ``mix3`` averages the three candidates
that ``--select`` chooses between, so it needs no inner folds.

``--select A,B,...`` adds a row ``select(A|B|...)`` that picks one of the
variants per fold without looking at the held-out group: every candidate is
also trained and scored by leave-one-group-out inside the fold's training
groups, and the fold takes the candidate with the best inner F (pooled over
the inner folds, averaged over the reported margins; a tie goes to the
first named). Its real F is then that of the chosen candidate's ordinary
run on the fold. A fold whose training side has one group cannot be split
and takes the first candidate.

Each finished (variant, folder, fold) is appended to ``OUT/transfer_runs.jsonl``
at once (inner runs of ``--select`` too, marked ``"role": "inner"``), and a
rerun with the same settings skips what is there, so an interrupted run
resumes. One torch / BLAS thread.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from probseg.simreal import STITCH_OPTIONS  # the options that shape the stitched tasks

VARIANTS = {
    # name: (features, transfer options)
    "paper": ("kinematic", "none"),
    "stats": ("kinematic", "stats"),
    "stats+rest": ("kinematic", "stats,rest"),
    "stats+augment": ("kinematic", "stats,augment"),
    "stats+speed": ("speed", "stats"),
    "stats+calibrate": ("kinematic", "stats,calibrate"),
    "stats+finetune": ("kinematic", "stats,finetune"),
    "stats+decode": ("kinematic", "stats,decode"),
    "all-decode": ("speed", "stats,rest,augment,calibrate,finetune"),
    "all-finetune": ("speed", "stats,rest,augment,decode"),
    "all": ("speed", "stats,rest,augment,finetune,decode"),
    "all+template": ("speed", "stats,template,rest,augment,finetune,decode"),
    "all+smooth": ("speed", "stats,smooth,rest,augment,finetune,decode"),
    "all+periodic": ("periodic", "stats,rest,augment,finetune,decode"),
    "all+template+smooth": ("speed", "stats,template,smooth,rest,augment,finetune,decode"),
    "all+template+smooth+periodic": (
        "periodic",
        "stats,template,smooth,rest,augment,finetune,decode",
    ),
    "all+template+smooth+periodic-decode": (
        "periodic",
        "stats,template,smooth,rest,augment,calibrate,finetune",
    ),
}

#: ensembles (see ``NeuralSegmenter(ensemble=...)``): name -> member settings;
#: members get the seeds ``seed, seed + 1, ...``, and the synthetic test tasks
#: are stitched with member 0's options
ENSEMBLES = {
    # the library default, three seeds
    "ens3": [{}, {}, {}],
    # the three candidates of --select, one seed each, averaged instead of chosen
    "mix3": [
        {"features": VARIANTS[v][0], "transfer": VARIANTS[v][1]}
        for v in ("all+template+smooth+periodic", "all+template+smooth", "all")
    ],
}
for _name, _members in ENSEMBLES.items():
    _m0 = {"features": "periodic", "transfer": VARIANTS["all+template+smooth+periodic"][1]}
    _m0.update(_members[0])
    VARIANTS[_name] = (_m0["features"], _m0["transfer"])


def _margins(recset):
    from probseg.signal import median_segment_length

    if recset.dt is not None:
        return {"in_seconds": True, "values": [0.1, 0.25], "eff_dt": None}
    med = median_segment_length(
        [r.boundaries for r in recset.recordings], [r.n_steps for r in recset.recordings]
    )
    vals = [max(1, int(round(f * med))) for f in (0.02, 0.04)]
    return {"in_seconds": False, "values": vals, "eff_dt": 0.1 / vals[0]}


def _scores(truth, pred, margins, dts):
    from probseg.metrics import f_score

    out = {}
    for m in margins["values"]:
        if margins["in_seconds"]:
            s = f_score(truth, pred, margin_s=m, dt=dts)
            out[f"{m:g} s"] = (s.f, s.tp, s.fp, s.fn)
        else:
            s = f_score(truth, pred, margin=m)
            out[f"{m} samples"] = (s.f, s.tp, s.fp, s.fn)
    return out


def run_fold(
    variant, folder, recset, fold, train_idx, test_idx, margins, params, seed, synthetic=True
):
    from probseg.recordings import resample_recordings
    from probseg.segmenters.neural import POSITION_COLUMNS, NeuralSegmenter, parse_transfer
    from probseg.simreal import stitch_like

    feats, transfer = VARIANTS[variant]
    train = resample_recordings(recset, train_idx)
    ens = {"ensemble": ENSEMBLES[variant]} if variant in ENSEMBLES else {}
    model = NeuralSegmenter(
        features=feats, transfer=transfer, threads=1, seed=seed, **params, **ens
    )
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model.fit_recordings(train, dt=margins["eff_dt"])
        fit_s = time.perf_counter() - t0
        syn_dt = train.dt if train.dt is not None else margins["eff_dt"]
        syn_test = None
        if synthetic:
            # the library's own held-out tasks: same training recordings, same options
            opts = [o for o in parse_transfer(transfer) if o in STITCH_OPTIONS]
            syn = stitch_like(
                train,
                n_tasks=100,
                seed=seed + 12345,
                options=opts,
                dt=syn_dt,
                position_columns=POSITION_COLUMNS,
            )
            # same margins: seconds, or samples of stitched tasks at the same rate
            syn_test = _scores(
                syn.boundaries,
                model.predict(syn.X, dt=syn_dt),
                margins,
                syn_dt if margins["in_seconds"] else None,
            )
    dts = [recset.dt_of(i) if margins["eff_dt"] is None else margins["eff_dt"] for i in test_idx]
    pred = [
        model.predict([recset.recordings[i].data], dt=d)[0]
        for i, d in zip(test_idx, dts, strict=True)
    ]
    truth = [recset.recordings[i].boundaries for i in test_idx]
    return {
        "variant": variant,
        "folder": folder,
        "fold": fold,
        "test": [recset.recordings[i].name for i in test_idx],
        "fit_s": fit_s,
        "syn_val_f": float(model.synthetic_val_f_),
        "syn_test": syn_test,
        "real": _scores(truth, pred, margins, dts if margins["in_seconds"] else None),
        "pred": [p.tolist() for p in pred],
        "threshold": float(model.threshold_),
        "min_distance": int(model.min_distance_),
    }


def _pool(rows, key):
    """Micro F over folds from (f, tp, fp, fn) tuples."""
    tp = sum(r[key][1] for r in rows)
    fp = sum(r[key][2] for r in rows)
    fn = sum(r[key][3] for r in rows)
    p = tp / (tp + fp) if tp + fp else 1.0
    r = tp / (tp + fn) if tp + fn else 1.0
    return 2 * p * r / (p + r) if p + r else 0.0


def inner_folds(recset, train_idx) -> list[tuple[np.ndarray, np.ndarray]]:
    """Leave-one-group-out folds inside ``train_idx``, as indices into ``recset``."""
    train_idx = np.asarray(train_idx, dtype=np.int64)
    sub = recset.subset(train_idx)
    try:
        folds = sub.folds()
    except ValueError:  # one group: it cannot be split
        return []
    return [(train_idx[a], train_idx[b]) for a, b in folds]


def select(runs, folder, fold, candidates) -> tuple[str, dict]:
    """The candidate with the best inner F on ``fold``'s training groups, and the scores."""
    inner = [
        r for r in runs if r.get("role") == "inner" and r["folder"] == folder and r["outer"] == fold
    ]
    scores = {}
    for v in candidates:
        vr = [r for r in inner if r["variant"] == v]
        if vr:
            keys = list(vr[0]["real"].keys())
            scores[v] = float(
                np.mean([_pool([{"x": r["real"][k]} for r in vr], "x") for k in keys])
            )
    if not scores:
        return candidates[0], scores
    best = max(scores.values())
    return next(v for v in candidates if scores.get(v) == best), scores


def _cells(rows, keys) -> list[str]:
    """syn val F, syn test and real F per margin, the gap and the fit time of some runs."""
    syn = [_pool([{"x": r["syn_test"][k]} for r in rows], "x") for k in keys]
    real = [_pool([{"x": r["real"][k]} for r in rows], "x") for k in keys]
    out = [f"{np.mean([r['syn_val_f'] for r in rows]):.3f}"]
    out += [f"{x:.3f}" for x in syn] + [f"{x:.3f}" for x in real]
    return out + [f"{syn[0] - real[0]:+.3f}", f"{np.mean([r['fit_s'] for r in rows]):.0f}"]


def _describe(members) -> str:
    """An ensemble's members, as the table's transfer cell."""
    named = []
    for m in members:
        v = next(
            (
                k
                for k, fv in VARIANTS.items()
                if k not in ENSEMBLES
                and fv
                == (
                    m.get("features", "periodic"),
                    m.get("transfer", VARIANTS["all+template+smooth+periodic"][1]),
                )
            ),
            str(m),
        )
        named.append(v)
    return "mean of " + " + ".join(named)


def table(runs, folders, variants, candidates=()) -> list[str]:
    lines = []
    all_runs = runs
    runs = [r for r in runs if r.get("role") != "inner"]
    for folder in folders:
        fr = [r for r in runs if r["folder"] == folder]
        if not fr:
            continue
        keys = list(fr[0]["real"].keys())
        lines.append(f"\n### {folder}\n")
        head = ["variant", "features", "transfer", "syn val F"]
        head += [f"syn test F@{k}" for k in keys] + [f"real F@{k}" for k in keys]
        head += ["gap (syn test - real) @" + keys[0], "fit [s/fold]"]
        lines.append("| " + " | ".join(head) + " |")
        lines.append("|" + "---|" * len(head))
        for v in variants:
            vr = [r for r in fr if r["variant"] == v]
            if not vr:
                continue
            if v in ENSEMBLES:
                row = [v, "ensemble", _describe(ENSEMBLES[v]), *_cells(vr, keys)]
            else:
                row = [v, VARIANTS[v][0], VARIANTS[v][1], *_cells(vr, keys)]
            lines.append("| " + " | ".join(row) + " |")
        if candidates:
            lines += _select_rows(all_runs, fr, folder, keys, candidates)
    return lines


def _select_rows(all_runs, fr, folder, keys, candidates) -> list[str]:
    chosen, notes = [], []
    for k in sorted({r["fold"] for r in fr}):
        v, scores = select(all_runs, folder, k, candidates)
        row = next((r for r in fr if r["variant"] == v and r["fold"] == k), None)
        if row is None:
            continue
        chosen.append(row)
        sc = (
            ", ".join(f"{c} {scores[c]:.3f}" for c in candidates if c in scores) or "no inner folds"
        )
        notes.append(f"fold {k}: {v} (inner F: {sc})")
    if not chosen:
        return []
    row = [f"select({'|'.join(candidates)})", "per fold", "chosen on the training groups"]
    row += _cells(chosen, keys)
    return ["| " + " | ".join(row) + " |", "", *[f"- {n}" for n in notes]]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.transfer", description=__doc__)
    ap.add_argument("--real", action="append", required=True, metavar="PATH")
    ap.add_argument("--variants", default=",".join(VARIANTS), help="comma-separated")
    ap.add_argument("--stitched-n", type=int, default=400)
    ap.add_argument("--epochs", type=int, default=30)
    ap.add_argument("--finetune-epochs", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--param",
        action="append",
        metavar="KEY=VALUE",
        help="another NeuralSegmenter setting for every variant (VALUE as JSON); repeatable",
    )
    ap.add_argument("--out", default="results/transfer")
    ap.add_argument("--fresh", action="store_true", help="ignore earlier runs in OUT")
    ap.add_argument(
        "--select",
        default="",
        metavar="A,B",
        help="variants to choose from per fold by inner cross-validation on the training groups",
    )
    args = ap.parse_args(argv)
    import torch
    from tqdm import tqdm

    from probseg.recordings import load_recordings

    torch.set_num_threads(1)
    variants = [v.strip() for v in args.variants.split(",") if v.strip()]
    candidates = [v.strip() for v in args.select.split(",") if v.strip()]
    variants += [v for v in candidates if v not in variants]
    for v in variants:
        if v not in VARIANTS:
            print(
                f"benchmarks.transfer: unknown variant {v!r}; known: {list(VARIANTS)}",
                file=sys.stderr,
            )
            return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    log = out / "transfer_runs.jsonl"
    params = {
        "stitched_n": args.stitched_n,
        "epochs": args.epochs,
        "finetune_epochs": args.finetune_epochs,
    }
    from probseg.segmenters.neural import NeuralSegmenter

    for item in args.param or []:
        key, eq, raw = item.partition("=")
        if not eq or key not in NeuralSegmenter._param_names() or key in ("features", "transfer"):
            print(
                f"benchmarks.transfer: --param {item!r}: expected KEY=VALUE with KEY a "
                "NeuralSegmenter setting other than features/transfer",
                file=sys.stderr,
            )
            return 2
        try:
            params[key] = json.loads(raw)
        except json.JSONDecodeError:
            params[key] = raw
    setting = json.dumps({**params, "seed": args.seed}, sort_keys=True, default=str)
    runs = []
    if log.exists() and not args.fresh:
        for line in log.read_text().splitlines():
            try:
                r = json.loads(line)
            except json.JSONDecodeError:
                continue  # a line cut by an interruption
            if r.get("setting") == setting:
                runs.append(r)
    done = {(r["variant"], r["folder"], r["fold"], r.get("inner")) for r in runs}
    folders = []
    jobs = []
    for path in args.real:
        if not Path(path).is_dir():
            print(f"benchmarks.transfer: --real {path}: no such folder", file=sys.stderr)
            return 2
        recset = load_recordings(path)
        name = Path(path).name
        folders.append(name)
        margins = _margins(recset)
        for v in variants:
            for k, (tr, te) in enumerate(recset.folds()):
                if (v, name, k, None) not in done:
                    jobs.append((v, name, recset, k, tr, te, margins, None))
                if v not in candidates:
                    continue
                for j, (itr, ite) in enumerate(inner_folds(recset, tr)):
                    if (v, name, k, j) not in done:
                        jobs.append((v, name, recset, k, itr, ite, margins, j))
    t0 = time.perf_counter()
    for v, name, recset, k, tr, te, margins, j in tqdm(jobs, desc="variant x fold", unit="fold"):
        r = run_fold(v, name, recset, k, tr, te, margins, params, args.seed, synthetic=j is None)
        if j is not None:
            r.update(role="inner", outer=k, inner=j)
        r["setting"] = setting
        runs.append(r)
        with open(log, "a") as fh:
            fh.write(json.dumps(r) + "\n")
    cmd = argv if argv is not None else sys.argv[1:]
    lines = [
        "# Synthetic-to-real ablation of the neural detector",
        "",
        f"- command: `python -m benchmarks.transfer {' '.join(cmd)}`",
        f"- settings: {setting}; torch threads 1, "
        f"OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS')}",
        f"- this run: {len(jobs)} folds trained in {time.perf_counter() - t0:.0f} s "
        f"({len(runs) - len(jobs)} taken from {log})",
        "- F pooled (micro) over the held-out groups of all folds; syn val F: mean over folds",
    ]
    lines += table(runs, folders, variants, candidates)
    text = "\n".join(lines) + "\n"
    (out / "transfer.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
