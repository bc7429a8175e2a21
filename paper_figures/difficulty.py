"""The difficulty axis: F of every default segmenter as the sensor noise grows.

On clean generated tasks the paper's Table 1 saturates (F near 1 for the
neural detector); the methods part when the data get harder. This script runs
``python -m benchmarks.compare`` once per noise level, on sandwich tasks of
both boundary regimes (``rest`` and ``blend``), with Gaussian Cartesian sensor
noise of ``--noise-mm`` millimetres standard deviation (``benchmarks.compare
--noise`` takes metres: 3 mm is ``--noise 0.003``), and gathers the headline
scores (precision, recall and F at ±0.1 s, the 95 % bootstrap interval of F
over the test tasks, fit and predict times) into one table and one figure.

Data generation, the data-set cache, the seeds (training set ``2 * seed``,
test set ``2 * seed + 1``), the segmenters' settings and the scoring are those
of ``benchmarks.compare``; nothing is refitted or rescored here.

Every noise level keeps its own folder ``OUT/noise_<mm>mm`` with the
harness's outputs (``compare.csv``, ``compare.md``,
``compare_f_vs_margin.png``), its console output (``compare.log``) and the
settings it was run with (``level.json``). A rerun takes a level whose
``compare.csv`` exists from there instead of fitting again, so an interrupted
run resumes; ``--fresh`` recomputes every level. A level folder written with
other settings (sizes, seed, segmenters, ``--param``) is refused rather than
mixed in.

Outputs in ``--out`` (default ``results/difficulty``):

``difficulty.csv``
    One row per regime, noise level and segmenter: ``regime, noise_mm,
    segmenter, precision, recall, f, f_lo, f_hi, fit_s, predict_ms_per_traj,
    n_train, n_test, error``.
``difficulty.md``
    The settings, the F table (segmenters x noise, one block per regime) and
    the full table.
``difficulty.png``
    F against the noise, one line per segmenter with its bootstrap interval,
    one panel per regime.

Usage::

    python -m paper_figures.difficulty [--n-train 100] [--n-test 40] [--noise-mm 0,1,3,10]
        [--segmenters default] [--seed 0] [--param [SEG.]KEY=VALUE] [--fresh]
"""

from __future__ import annotations

import os

for _k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_k, "1")

import argparse  # noqa: E402
import contextlib  # noqa: E402
import csv  # noqa: E402
import io  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

#: the boundary regimes, in the order of the tables and panels
REGIMES = ("rest", "blend")
#: the noise levels of the default run, in millimetres (standard deviation)
DEFAULT_NOISE_MM = "0,1,3,10"
#: the library of the tasks
LIBRARY = "sandwich"
#: files of one noise level's folder
LEVEL_CSV = "compare.csv"
LEVEL_SETTINGS = "level.json"
LEVEL_LOG = "compare.log"
#: size of difficulty.png: inches and dots per inch (1320 x 480 pixels)
FIGSIZE = (11.0, 4.0)
DPI = 120
#: columns of difficulty.csv
COLUMNS = [
    "regime",
    "noise_mm",
    "segmenter",
    "precision",
    "recall",
    "f",
    "f_lo",
    "f_hi",
    "fit_s",
    "predict_ms_per_traj",
    "n_train",
    "n_test",
    "error",
]


def parse_noise_mm(text: str) -> list[float]:
    """``"0,1,3,10"`` -> ``[0.0, 1.0, 3.0, 10.0]``: distinct finite values >= 0, sorted.

    Raises ``ValueError`` naming ``--noise-mm`` for an empty list, a value
    that is not a number, a negative or non-finite value, or a repeated one.
    """
    items = [t.strip() for t in str(text).split(",") if t.strip()]
    if not items:
        raise ValueError(f"--noise-mm {text!r}: expected comma-separated noise levels in mm")
    values = []
    for t in items:
        try:
            v = float(t)
        except ValueError:
            raise ValueError(f"--noise-mm {text!r}: {t!r} is not a number") from None
        if not math.isfinite(v) or v < 0:
            raise ValueError(
                f"--noise-mm {text!r}: {t!r} is not a noise level; expected a finite "
                "standard deviation >= 0 mm"
            )
        values.append(v)
    if len(set(values)) != len(values):
        raise ValueError(f"--noise-mm {text!r}: a level is repeated; give each level once")
    return sorted(values)


def resolve(segmenters: str | None, params: list[str] | None) -> list[str]:
    """The segmenter specs of ``--segmenters`` (default: the default set of
    ``benchmarks.compare``), checked to import, with ``--param`` checked too.

    Raises ``ValueError`` naming ``--segmenters`` (or ``--param``).
    """
    from benchmarks.compare.segmenters import Entry, parse_params, resolve_segmenters

    specs = resolve_segmenters(segmenters)  # ValueError on an empty selection
    for s in specs:
        try:
            Entry(s, s).cls  # noqa: B018 - fail here, not in the middle of a level
        except KeyError as exc:
            msg = exc.args[0] if exc.args else s
            raise ValueError(f"--segmenters {segmenters!r}: {msg}") from None
    parse_params(params, specs)
    return specs


def level_name(mm: float) -> str:
    """The folder of one noise level: ``noise_3mm``, ``noise_0.5mm``."""
    return f"noise_{mm:g}mm"


def level_settings(mm: float, args, specs: list[str]) -> dict:
    """What a level's results depend on; a reused level must have been run with these."""
    return {
        "library": LIBRARY,
        "regime": "both",
        "noise_mm": mm,
        "noise_m": mm / 1000.0,
        "n_train": args.n_train,
        "n_test": args.n_test,
        "seed": args.seed,
        "segmenters": list(specs),
        "params": list(args.param or []),
    }


def compare_argv(settings: dict, folder: Path, args) -> list[str]:
    """The arguments of ``benchmarks.compare`` for one level."""
    argv = [
        "--library",
        settings["library"],
        "--regime",
        settings["regime"],
        "--noise",
        repr(settings["noise_m"]),
        "--n-train",
        str(settings["n_train"]),
        "--n-test",
        str(settings["n_test"]),
        "--seed",
        str(settings["seed"]),
        "--segmenters",
        ",".join(settings["segmenters"]),
        "--out",
        str(folder),
        "--cache",
        str(args.cache),
    ]
    for p in settings["params"]:
        argv += ["--param", p]
    if args.no_progress:
        argv.append("--no-progress")
    return argv


def _read_settings(path: Path) -> dict | None:
    try:
        meta = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    return meta if isinstance(meta, dict) else None


def run_level(mm: float, args, specs: list[str], say) -> dict:
    """Run (or reuse) one noise level; returns its ``level.json`` document.

    The document holds ``settings``, ``seconds`` (wall time of the harness),
    ``finished`` (a timestamp) and ``reused`` (True when taken from an
    earlier run).
    """
    from benchmarks.compare import cli as compare_cli
    from probseg._io import atomic_write_text

    folder = Path(args.out) / level_name(mm)
    csv_path, meta_path = folder / LEVEL_CSV, folder / LEVEL_SETTINGS
    settings = level_settings(mm, args, specs)
    if csv_path.exists() and not args.fresh:
        meta = _read_settings(meta_path)
        if meta is None or meta.get("settings") != settings:
            old = (meta or {}).get("settings") or {}
            diff = sorted(k for k in settings if old.get(k) != settings[k])
            raise ValueError(
                f"{folder}: holds a run with other settings "
                f"({', '.join(diff) if old else f'no readable {LEVEL_SETTINGS}'}); "
                "give --fresh to recompute it, or choose another --out"
            )
        say(f"noise {mm:g} mm: reused {csv_path} (finished {meta.get('finished', '?')})")
        return {**meta, "reused": True}
    # a level counts as done once compare.csv exists: drop an old one before
    # the new settings are written, so an interrupted rerun is never mixed up
    csv_path.unlink(missing_ok=True)
    folder.mkdir(parents=True, exist_ok=True)
    atomic_write_text(meta_path, json.dumps({"settings": settings}, indent=1) + "\n")
    argv = compare_argv(settings, folder, args)
    say(f"noise {mm:g} mm: python -m benchmarks.compare {' '.join(argv)}")
    t0 = time.perf_counter()
    with open(folder / LEVEL_LOG, "w") as log, contextlib.redirect_stdout(log):
        rc = compare_cli.main(argv)
    seconds = time.perf_counter() - t0
    if rc != 0 or not csv_path.exists():
        raise RuntimeError(
            f"benchmarks.compare stopped with status {rc} at noise {mm:g} mm "
            f"(its message is above; its output is in {folder / LEVEL_LOG})"
        )
    meta = {
        "settings": settings,
        "seconds": round(seconds, 3),
        "finished": time.strftime("%Y-%m-%d %H:%M:%S"),
    }
    atomic_write_text(meta_path, json.dumps(meta, indent=1) + "\n")
    say(f"noise {mm:g} mm: fitted and scored in {seconds:.1f} s")
    return {**meta, "reused": False}


def _num(v) -> float:
    """A CSV cell as a float (NaN for an empty cell)."""
    return float(v) if v not in (None, "") else math.nan


def read_level(mm: float, out: Path, specs: list[str], n_train: int, n_test: int) -> list[dict]:
    """The headline rows of one level's ``compare.csv``, one per regime and segmenter.

    Raises ``ValueError`` naming the file when a (regime, segmenter) row is
    missing or repeated.
    """
    path = out / level_name(mm) / LEVEL_CSV
    with open(path, newline="") as fh:
        found = [r for r in csv.DictReader(fh) if r.get("headline") == "True"]
    rows = []
    for regime in REGIMES:
        name = f"{LIBRARY}-{regime}"
        for seg in specs:
            hits = [
                r
                for r in found
                if r["segmenter"] == seg and r["train_set"] == name and r["test_set"] == name
            ]
            if len(hits) != 1:
                raise ValueError(
                    f"{path}: expected one headline row of {seg} on {name}, found {len(hits)}; "
                    "give --fresh to recompute this level"
                )
            r = hits[0]
            pred = _num(r["predict_s_per_traj"])
            rows.append(
                {
                    "regime": regime,
                    "noise_mm": mm,
                    "segmenter": seg,
                    "precision": _num(r["precision"]),
                    "recall": _num(r["recall"]),
                    "f": _num(r["f"]),
                    "f_lo": _num(r["f_lo"]),
                    "f_hi": _num(r["f_hi"]),
                    "fit_s": _num(r["fit_s"]),
                    "predict_ms_per_traj": 1000.0 * pred,
                    "n_train": n_train,
                    "n_test": n_test,
                    "error": r.get("error", ""),
                }
            )
    return rows


def _cell(v, digits=3) -> str:
    if isinstance(v, float):
        return "–" if math.isnan(v) else f"{v:.{digits}f}"
    return str(v) if v not in (None, "") else "–"


def write_csv(rows: list[dict], path: Path) -> None:
    """``difficulty.csv`` with the columns of :data:`COLUMNS` (NaN as an empty cell)."""
    from probseg._io import atomic_write_text

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow(
            {k: "" if isinstance(r[k], float) and math.isnan(r[k]) else r[k] for k in COLUMNS}
        )
    atomic_write_text(path, buf.getvalue())


def markdown(rows: list[dict], levels: list[float], specs: list[str], head: list[str]) -> str:
    """``difficulty.md``: ``head`` (settings lines), the F table and the full table."""
    by = {(r["regime"], r["noise_mm"], r["segmenter"]): r for r in rows}
    lines = ["# Difficulty: F against Cartesian sensor noise", "", *head, ""]
    lines += ["## F at ±0.1 s [95 % bootstrap interval]", ""]
    for regime in REGIMES:
        cols = [f"{mm:g} mm" for mm in levels]
        lines += [f"`{regime}`:", "", "| segmenter | " + " | ".join(cols) + " |"]
        lines.append("|---|" + "---|" * len(cols))
        for seg in specs:
            cells = []
            for mm in levels:
                r = by[(regime, mm, seg)]
                cells.append(
                    f"{_cell(r['f'])} [{_cell(r['f_lo'], 2)}, {_cell(r['f_hi'], 2)}]"
                    if not math.isnan(r["f"])
                    else "error"
                )
            lines.append(f"| {seg} | " + " | ".join(cells) + " |")
        lines.append("")
    lines += ["## Every score", ""]
    header = ["regime", "noise [mm]", "segmenter", "P", "R", "F", "F 95% CI"]
    header += ["fit [s]", "predict [ms/traj]"]
    lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for r in rows:
        ci = f"[{_cell(r['f_lo'], 2)}, {_cell(r['f_hi'], 2)}]"
        cells = [r["regime"], f"{r['noise_mm']:g}", r["segmenter"], _cell(r["precision"])]
        cells += [_cell(r["recall"]), _cell(r["f"]), ci, _cell(r["fit_s"], 2)]
        cells.append(_cell(r["predict_ms_per_traj"], 2))
        lines.append("| " + " | ".join(cells) + " |")
    errors = [r for r in rows if r["error"]]
    if errors:
        lines += ["", "## Errors", ""]
        lines += [
            f"- {r['segmenter']}, {r['regime']}, {r['noise_mm']:g} mm: {r['error']}" for r in errors
        ]
    return "\n".join(lines) + "\n"


def plot(rows: list[dict], levels: list[float], specs: list[str], path: Path) -> None:
    """``difficulty.png``: F against the noise (symmetric-log axis), one panel per regime.

    The segmenters' markers are shifted sideways by a few points each, so
    that equal scores and their intervals stay visible.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.transforms import ScaledTranslation

    from probseg._io import atomic_write_bytes

    fig, axes = plt.subplots(
        1, len(REGIMES), figsize=FIGSIZE, sharey=True, squeeze=False, layout="constrained"
    )
    colors = plt.get_cmap("tab10").colors
    for ax, regime in zip(axes[0], REGIMES, strict=True):
        for k, seg in enumerate(specs):
            rs = sorted(
                (r for r in rows if r["regime"] == regime and r["segmenter"] == seg),
                key=lambda r: r["noise_mm"],
            )
            rs = [r for r in rs if not math.isnan(r["f"])]
            if not rs:
                continue
            x = [r["noise_mm"] for r in rs]
            f = [r["f"] for r in rs]
            lo = [max(0.0, r["f"] - r["f_lo"]) if not math.isnan(r["f_lo"]) else 0.0 for r in rs]
            hi = [max(0.0, r["f_hi"] - r["f"]) if not math.isnan(r["f_hi"]) else 0.0 for r in rs]
            shift = ScaledTranslation((k - (len(specs) - 1) / 2) * 3 / 72, 0, fig.dpi_scale_trans)
            ax.errorbar(
                x, f, yerr=[lo, hi], marker="o", ms=4, lw=1.3, capsize=2.5,
                color=colors[k % len(colors)], label=seg, transform=ax.transData + shift,
            )  # fmt: skip
        ax.set_xscale("symlog", linthresh=1.0)
        ax.set_xlim(min(levels) - 0.5, max(levels) * 1.5 if max(levels) > 0 else 0.5)
        ax.set_xticks(levels)
        ax.set_xticklabels([f"{mm:g}" for mm in levels])
        ax.xaxis.set_minor_locator(matplotlib.ticker.NullLocator())
        ax.set_xlabel("Cartesian sensor noise, std [mm] (symmetric log scale)")
        ax.set_ylim(-0.02, 1.04)
        ax.set_title(f"{LIBRARY} tasks, {regime} regime", fontsize=10)
        ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel("F at ±0.1 s, 95 % bootstrap interval")
    axes[0, -1].legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m paper_figures.difficulty",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--n-train", type=int, default=100, help="training tasks per regime and level")
    ap.add_argument("--n-test", type=int, default=40, help="test tasks per regime and level")
    ap.add_argument(
        "--noise-mm",
        default=DEFAULT_NOISE_MM,
        help="comma-separated noise levels, standard deviation in mm (default: %(default)s)",
    )
    ap.add_argument(
        "--segmenters",
        default=None,
        help="as in benchmarks.compare (names, module:Class, groups); default: its default set",
    )
    ap.add_argument("--seed", type=int, default=0, help="data seed (train 2s, test 2s+1)")
    ap.add_argument(
        "--param",
        action="append",
        metavar="[SEG.]KEY=VALUE",
        help="passed on to benchmarks.compare; repeatable",
    )
    ap.add_argument("--out", default="results/difficulty", help="output folder")
    ap.add_argument("--cache", default="data_cache", help="data-set cache of benchmarks.compare")
    ap.add_argument("--fresh", action="store_true", help="recompute levels that exist in --out")
    ap.add_argument("--no-progress", action="store_true", help="no progress bars")
    return ap


def main(argv=None) -> int:
    """Run the difficulty axis; returns 0, or 2 for bad input (printed to stderr)."""
    from tqdm import tqdm

    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    out = Path(args.out)
    t_start = time.perf_counter()

    def say(msg: str) -> None:
        tqdm.write(f"difficulty: {msg}", file=sys.stdout)

    try:
        if args.n_train < 1 or args.n_test < 1:
            raise ValueError(
                f"--n-train {args.n_train} / --n-test {args.n_test}: both must be >= 1"
            )
        levels = parse_noise_mm(args.noise_mm)
        specs = resolve(args.segmenters, args.param)
        metas = {}
        bar = tqdm(levels, desc="noise levels", unit="level", disable=args.no_progress)
        for mm in bar:
            bar.set_postfix_str(f"{mm:g} mm")
            metas[mm] = run_level(mm, args, specs, say)
        rows = []
        for mm in levels:
            rows += read_level(mm, out, specs, args.n_train, args.n_test)
    except (ValueError, KeyError, FileNotFoundError) as exc:
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        print(f"paper_figures.difficulty: error: {msg}", file=sys.stderr)
        return 2
    seconds = time.perf_counter() - t_start
    level_times = ", ".join(
        f"{mm:g} mm " + ("reused" if m["reused"] else f"{m['seconds']:.0f} s")
        for mm, m in metas.items()
    )
    head = [
        f"- command: `python -m paper_figures.difficulty {' '.join(argv)}`",
        f"- data: library {LIBRARY}, regimes {' and '.join(REGIMES)}, {args.n_train} training "
        f"and {args.n_test} test tasks per regime and noise level, seed {args.seed} "
        f"(training set {2 * args.seed}, test set {2 * args.seed + 1})",
        f"- noise: Gaussian, added to the Cartesian view, std {', '.join(f'{m:g}' for m in levels)}"
        " mm (`benchmarks.compare --noise` in metres)",
        f"- segmenters: {', '.join(specs)}" + (f"; --param {args.param}" if args.param else ""),
        f"- threads: OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', 'unset')}, "
        f"{os.cpu_count()} CPU cores visible",
        f"- time per level (benchmarks.compare): {level_times}; this run {seconds:.1f} s",
        f"- each level's own outputs: `{out}/noise_<mm>mm/` (compare.md, compare.csv)",
    ]
    out.mkdir(parents=True, exist_ok=True)
    write_csv(rows, out / "difficulty.csv")
    from probseg._io import atomic_write_text

    text = markdown(rows, levels, specs, head)
    atomic_write_text(out / "difficulty.md", text)
    plot(rows, levels, specs, out / "difficulty.png")
    print(text)
    print(
        f"wrote {out / 'difficulty.csv'}, {out / 'difficulty.md'} and "
        f"{out / 'difficulty.png'} ({seconds:.1f} s)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
