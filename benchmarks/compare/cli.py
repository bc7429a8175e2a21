"""The command line of ``python -m benchmarks.compare``: options and ``main``.

:func:`main` checks the options, runs the comparison on generated data
(:mod:`benchmarks.compare.generated`) or on labelled recordings
(:mod:`benchmarks.compare.real`) and writes the reports
(:mod:`benchmarks.compare.report`).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from benchmarks.compare.data import regimes_of
from benchmarks.compare.fitting import set_show_tracebacks
from benchmarks.compare.generated import run_generated
from benchmarks.compare.real import FOLDS_LOG, require_folder, run_real_folders
from benchmarks.compare.report import (
    headline_table,
    plot_curves,
    print_table,
    suite_table,
    write_csv,
    write_md,
    write_preview,
    write_suite,
)
from benchmarks.compare.scoring import HEADLINE_MARGIN_S, Result
from benchmarks.compare.segmenters import Entry, parse_params, resolve_segmenters
from benchmarks.compare.visual import write_report

#: default sizes of the generated training and test sets (tasks per regime): a run of every
#: default segmenter in both regimes within minutes on a 2-core CPU
DEFAULT_N_TRAIN = 200
DEFAULT_N_TEST = 100
#: the sizes of ``--full`` (the paper-scale comparison)
FULL_N_TRAIN = 500
FULL_N_TEST = 200


class _HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """The module docstring as it is, and defaults where they say something."""

    def _get_help_string(self, action):
        text = action.help or ""
        quiet = action.default is None or action.default is False
        if not quiet and action.default != argparse.SUPPRESS and "default" not in text:
            text += " (default: %(default)s)"
        return text


def build_parser(description: str | None = None) -> argparse.ArgumentParser:
    """The command line of ``python -m benchmarks.compare``; ``description`` heads ``--help``."""
    ap = argparse.ArgumentParser(
        prog="python -m benchmarks.compare",
        description=description,
        formatter_class=_HelpFormatter,
    )
    ap.add_argument(
        "--segmenters",
        default=None,
        help="comma-separated registered names, module:Class paths or groups "
        "(default, all, ruptures); default: every importable segmenter that is not slow "
        "or composite",
    )
    ap.add_argument(
        "--param",
        action="append",
        metavar="[SEG.]KEY=VALUE",
        help="a setting of a segmenter (VALUE as JSON, else a string); repeatable",
    )
    ap.add_argument("--library", default="sandwich", help="library spec (see load_library)")
    ap.add_argument(
        "--n-train",
        type=int,
        default=None,
        help=f"training tasks per regime (default: {DEFAULT_N_TRAIN}; --full: {FULL_N_TRAIN})",
    )
    ap.add_argument(
        "--n-test",
        type=int,
        default=None,
        help=f"test tasks per regime, 0: none (default: {DEFAULT_N_TEST}; --full: {FULL_N_TEST})",
    )
    ap.add_argument(
        "--full",
        action="store_true",
        help=f"the full-size comparison: {FULL_N_TRAIN} training and {FULL_N_TEST} test tasks "
        "per regime (--n-train / --n-test still win)",
    )
    ap.add_argument(
        "--regime", choices=["rest", "blend", "both"], default="both", help="boundary regime(s)"
    )
    ap.add_argument("--seed", type=int, default=0, help="seed of the data (train 2s, test 2s+1)")
    ap.add_argument("--noise", type=float, default=0.0, help="Cartesian sensor noise std")
    ap.add_argument("--margin", type=float, default=HEADLINE_MARGIN_S, help="headline margin [s]")
    ap.add_argument(
        "--margin-samples",
        type=int,
        default=None,
        help="headline margin in samples for data without dt (default: 2%% of the median "
        "segment length)",
    )
    ap.add_argument(
        "--test-data", action="append", metavar="PATH", help="a saved data set to score"
    )
    ap.add_argument(
        "--real", action="append", metavar="PATH", help="a labelled-recordings folder (CV)"
    )
    ap.add_argument("--group-by", default=None, metavar="REGEX", help="CV groups from file names")
    ap.add_argument(
        "--nan",
        choices=["raise", "interpolate"],
        default="raise",
        help="missing samples in --real folders (probseg.gaps): refuse them, or interpolate "
        "gaps up to --max-gap-s",
    )
    ap.add_argument(
        "--max-gap-s",
        type=float,
        default=None,
        help="with --nan interpolate: the longest gap filled (s; default 0.1)",
    )
    ap.add_argument(
        "--unlabelled",
        action="store_true",
        help="--real / --real-suite: fit every segmenter on the training recordings without "
        "their boundaries and labels (the unsupervised protocol: detectors that tune on labels "
        "keep their default settings; segmenters that need labels are refused)",
    )
    ap.add_argument(
        "--real-suite",
        default=None,
        metavar="ROOT",
        help="run every labelled-recordings folder under ROOT (a folder with a meta.json) and "
        "write OUT/suite.md: folders x segmenters, F at --margin (data without dt: at 4 %% "
        "of the median segment) with 95 %% intervals",
    )
    ap.add_argument(
        "--suite-group-by",
        action="append",
        default=None,
        metavar="FOLDER=REGEX",
        help="--real-suite: CV groups from file names for the folder of that name; repeatable",
    )
    ap.add_argument(
        "--seeds",
        default=None,
        metavar="S,S,...",
        help="--real and --real-suite: run every segmenter that has a seed setting once per "
        "seed and report the mean, the range over seeds and the interval of the mean",
    )
    ap.add_argument(
        "--stitched-n",
        type=int,
        default=None,
        help="tasks stitched per fold for segmenters with trains_on_stitched (--real); "
        "default: the segmenter's own setting (the neural detector's stitched_n)",
    )
    ap.add_argument("--out", default="results", help="output folder")
    ap.add_argument("--cache", default="data_cache", help="data-set cache folder")
    ap.add_argument("--no-cache", action="store_true", help="neither read nor write the cache")
    ap.add_argument("--workers", type=int, default=1, help="stitching worker processes")
    ap.add_argument(
        "--executor",
        default=None,
        metavar="ADDRESS",
        help="where the fit/predict jobs run: a Dask scheduler (tcp://HOST:8786), local:N "
        "(a local Dask cluster of N single-threaded processes) or serial (default)",
    )
    ap.add_argument("--no-progress", action="store_true", help="no progress bars")
    ap.add_argument(
        "--fresh",
        action="store_true",
        help=f"--real: fit every fold again instead of taking finished ones from OUT/{FOLDS_LOG}",
    )
    ap.add_argument(
        "--traceback", action="store_true", help="print the traceback of a failing segmenter"
    )
    ap.add_argument(
        "--preview", action="store_true", help="only write the data-set summary and preview plot"
    )
    ap.add_argument(
        "--no-report", action="store_true", help="no visual report (OUT/report.html and figures)"
    )
    ap.add_argument(
        "--report-max",
        type=int,
        default=6,
        metavar="N",
        help="visual report: trajectories drawn per test set at most (evenly spaced)",
    )
    return ap


def main(argv=None, description: str | None = None) -> int:
    """Run the comparison with the arguments ``argv`` (default ``sys.argv[1:]``).

    Returns the exit status: 0, or 2 for a usage error (printed to stderr).
    ``description`` heads ``--help``.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    args = resolve_sizes(build_parser(description).parse_args(argv))
    set_show_tracebacks(args.traceback)
    out = Path(args.out)
    t_start = time.perf_counter()
    try:
        if args.n_train < 1 or args.n_test < 0:
            raise ValueError("--n-train must be >= 1 and --n-test >= 0")
        if args.report_max < 0:
            raise ValueError(f"--report-max must be >= 0; got {args.report_max}")
        if args.preview:
            return preview(args, out)
        specs = resolve_segmenters(args.segmenters)
        params = parse_params(args.param, specs)
        entries = [Entry(s, s, params[s]) for s in specs]
        for e in entries:
            e.cls  # noqa: B018 - fail early on an unknown name
        args.seeds = parse_seeds(args.seeds)
        suite = suite_folders(args.real_suite) if args.real_suite else []
        if suite and args.real:
            raise ValueError("give --real or --real-suite, not both")
        suite_groups = parse_suite_groups(args.suite_group_by, suite)
        for p in args.real or []:
            require_folder(p)
        if args.unlabelled:
            need = [
                e.spec
                for e in entries
                if e.cls.supervised or getattr(e.cls, "trains_on_stitched", False)
            ]
            if need:
                raise ValueError(f"--unlabelled: {need} learn from labels; leave them out")
            if not (args.real or suite):
                raise ValueError("--unlabelled applies to --real and --real-suite")
        result = Result()
        out.mkdir(parents=True, exist_ok=True)
        if suite:  # one job list for all the folders
            runs = [
                (argparse.Namespace(**{**vars(args), "group_by": suite_groups.get(p.name)}), str(p))
                for p in suite
            ]
            run_real_folders(runs, entries, result, out)
        elif args.real:
            run_real_folders([(args, p) for p in args.real], entries, result, out)
        else:
            summary = run_generated(args, entries, result, out)
            if summary:
                write_preview(summary["train"], out)
    except (ValueError, KeyError, FileNotFoundError) as exc:
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        print(f"benchmarks.compare: error: {msg}", file=sys.stderr)
        return 2
    seconds = time.perf_counter() - t_start
    header, body = headline_table(result.rows)
    print()
    print_table(header, body)
    write_csv(result.rows, out / "compare.csv")
    write_md(args, argv, header, body, result, seconds, out / "compare.md")
    plot_curves(result, out / "compare_f_vs_margin.png", args.margin)
    if not args.no_report:
        print(f"visual report: {write_report(result, out, max_per_set=args.report_max)}")
    if args.real_suite:
        suite_header, suite_body = suite_table(result, args.margin)
        print()
        print_table(suite_header, suite_body)
        write_suite(result, args.margin, argv, seconds, out / "suite.md")
    for e in result.errors:
        print(f"error: {e}", file=sys.stderr)
    print(
        f"\n{len(result.rows)} rows in {out / 'compare.csv'}; {out / 'compare.md'}; "
        f"{out / 'compare_f_vs_margin.png'} ({seconds:.1f} s, OMP_NUM_THREADS="
        f"{os.environ.get('OMP_NUM_THREADS')})"
    )
    return 0


def resolve_sizes(args: argparse.Namespace) -> argparse.Namespace:
    """``--n-train`` / ``--n-test`` where not given: the defaults, or those of ``--full``."""
    if args.n_train is None:
        args.n_train = FULL_N_TRAIN if args.full else DEFAULT_N_TRAIN
    if args.n_test is None:
        args.n_test = FULL_N_TEST if args.full else DEFAULT_N_TEST
    return args


def preview(args, out: Path) -> int:
    """``--preview``: stitch the first training set, write its summary and plot only."""
    from probseg.library import load_library
    from probseg.stitch import StitchConfig, stitch

    t0 = time.perf_counter()
    lib = load_library(args.library)
    regime = regimes_of(args.regime)[0]
    ds = stitch(
        lib,
        args.n_train,
        seed=args.seed,
        config=StitchConfig(regime=regime, noise=args.noise),
        progress=not args.no_progress,
    )
    write_preview(ds, out, lib.summary(), time.perf_counter() - t0)
    print(json.dumps(ds.summary(), indent=1, default=str))
    print(f"wrote {out / 'dataset_summary.json'} and {out / 'dataset_preview.png'}")
    return 0


def parse_seeds(text) -> list[int] | None:
    """``--seeds 0,1,2`` -> ``[0, 1, 2]`` (None when not given)."""
    if text is None:
        return None
    try:
        seeds = [int(t) for t in str(text).split(",") if t.strip()]
    except ValueError:
        raise ValueError(f"--seeds {text!r}: expected comma-separated integers") from None
    if not seeds or len(set(seeds)) != len(seeds):
        raise ValueError(f"--seeds {text!r}: expected distinct integers, at least one")
    return seeds


def suite_folders(root) -> list[Path]:
    """Every labelled-recordings folder (one with a ``meta.json``) under ``root``, sorted."""
    base = Path(root)
    if not base.is_dir():
        raise FileNotFoundError(f"--real-suite {root}: no such folder")
    found = sorted(p.parent for p in base.rglob("meta.json"))
    if not found:
        raise ValueError(
            f"--real-suite {root}: no labelled-recordings folder (a folder with meta.json) in it"
        )
    names = [p.name for p in found]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f"--real-suite {root}: several folders are named {dup}; names must differ")
    return found


def parse_suite_groups(items, folders) -> dict[str, str]:
    """``--suite-group-by FOLDER=REGEX`` -> ``{FOLDER: REGEX}``, checked against the suite."""
    out: dict[str, str] = {}
    names = {p.name for p in folders}
    for item in items or []:
        name, eq, regex = item.partition("=")
        if not eq or not name or not regex:
            raise ValueError(f"--suite-group-by {item!r}: expected FOLDER=REGEX")
        if folders and name not in names:
            raise ValueError(f"--suite-group-by {item!r}: no folder {name!r} in the suite")
        out[name] = regex
    return out
