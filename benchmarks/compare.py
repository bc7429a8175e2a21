"""``python -m benchmarks.compare``: every segmenter on the same data, one table.

What it does
------------
1. **Data.** From a primitive library (``--library``, default ``sandwich``) it
   stitches a training set of ``--n-train`` tasks and a test set of
   ``--n-test`` tasks for every boundary regime of ``--regime`` (``rest``,
   ``blend`` or ``both``; test sets are named ``LIBRARY-REGIME``, e.g.
   ``sandwich-rest``), with Cartesian sensor noise ``--noise``. The training
   set uses the stitch seed ``2 * seed`` and the test set ``2 * seed + 1``, so
   they never share tasks. Every set is cached in ``--cache``
   (default ``data_cache/``) under a name holding a hash of the library, the
   size, the seed, the regime, the noise, the other generator settings and
   the probseg version (and of the generator's source files); a later run
   with the same settings loads it.
2. **Segmenters.** Every selected segmenter (``--segmenters``: registered
   names, ``module:Class`` paths, or the groups ``default``, ``all`` and
   ``ruptures`` = kernelcpd,pelt) is built with its default settings (plus
   ``--param``), fitted on the training set of a regime and timed with
   ``time.perf_counter``. The default set is every registered segmenter that
   can be imported and does not declare ``slow = True`` (ClaSP does: it runs
   when named).
3. **Scores.** The test sets are predicted (timed, per trajectory) and scored
   with :mod:`probseg.metrics`: micro-averaged precision, recall and
   neighbourhood F at the headline margin ``--margin`` (0.1 s, the headline
   everywhere in probseg) and at 0.05, 0.25 and 0.5 s, plus, where a
   segmenter provides them, its number of primitives (``n_primitives_``) and
   the adjusted Rand index of its segment labels (``label_ari``).

Other test data
---------------
``--test-data PATH`` (repeatable) scores any saved
:class:`~probseg.data.SegmentationDataset` with the models trained on the
generated training set(s); ``--n-test 0`` leaves the generated test sets out.

``--real PATH`` (repeatable) runs a folder of labelled recordings
(DESIGN.md format, e.g. ``../shared/data/kuka_recordings/wiping``) by
leave-one-group-out cross-validation instead of the generated data: the
groups of ``meta.json`` are held out together, one recording at a time when
no groups are given, or the groups come from ``--group-by REGEX`` on the file
names. In every fold each segmenter gets the training recordings only
(resampled to the folder's ``dt`` where a recording has its own rate) through
``Segmenter.fit_recordings``: classic detectors tune their settings on them,
the EM learner fits on them, and a segmenter that declares
``trains_on_stitched = True`` (the neural detector) trains on
tasks stitched from a library of their labelled segments (``--stitched-n``,
default the segmenter's own setting, e.g. ``neural.stitched_n``),
with the options of its ``transfer`` setting (:mod:`probseg.transfer`).
Every test recording is predicted at its own ``dt``; scores are
micro-averaged over the test recordings of all folds, each with its own
``dt``. ``fit_s`` is the mean time per fold (library and stitching
included).

Margins
-------
Data with a ``dt``: margins in seconds, converted per trajectory as
``floor(seconds / dt + 1e-9)`` samples. Data without a ``dt`` (the grating
recordings): margins in samples, by default 2 % (the headline) and 4 % of
the median ground-truth segment length of that data set (rounded, at least
one sample); ``--margin-samples K`` sets the headline instead.

Outputs (in ``--out``, default ``results/``)
--------------------------------------------
``compare.csv``
    Long form, one row per segmenter, training set, test set and margin:
    ``segmenter, spec, train_set, test_set, n_test, margin_s, margin_samples,
    headline, precision, recall, f, tp, fp, fn, macro_f, fit_s,
    predict_s_per_traj, n_primitives, label_ari, error``.
``compare.md``
    The settings (threads included) and the table at the headline margin.
``compare_f_vs_margin.png``
    F against the margin for every segmenter, one panel per test set.
``real_folds.jsonl``
    ``--real``: one line per finished (segmenter, folder, fold) with its
    predictions and times. A rerun with the same data, segmenter settings
    and code (a hash of the ``probseg`` and ``baselines`` sources) takes
    those folds from it, so a long comparison that was interrupted resumes;
    ``--fresh`` fits every fold again.
``dataset_summary.json``, ``dataset_preview.png``
    The first training set and a plot of a few of its tasks. ``--preview``
    writes only these (no comparison).
"""

from __future__ import annotations

import os

for _k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_k, "1")

import argparse  # noqa: E402
import csv  # noqa: E402
import functools  # noqa: E402
import hashlib  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import re  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import traceback  # noqa: E402
import warnings  # noqa: E402
from dataclasses import asdict, dataclass, field  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from probseg.signal import median_segment_length  # noqa: E402

#: headline margin in seconds (the one of the paper and of every probseg report)
HEADLINE_MARGIN_S = 0.1
#: further margins reported beside the headline
EXTRA_MARGINS_S = (0.05, 0.25, 0.5)
#: margins of the F-against-margin plot
CURVE_MARGINS_S = tuple(round(0.02 * k, 2) for k in range(26))
#: margins for data without dt: fractions of the median segment length
NO_DT_FRACTIONS = (0.02, 0.04)
#: default sizes: the default run (uniform, zvc, kernelcpd, pelt, both regimes)
#: stays within about 5 minutes on 2 cores
DEFAULT_N_TRAIN = 500
DEFAULT_N_TEST = 200
#: trajectories per predict call (for the progress bar)
PREDICT_CHUNK = 10
GROUPS = {"ruptures": ("kernelcpd", "pelt")}

CSV_COLUMNS = [
    "segmenter",
    "spec",
    "train_set",
    "test_set",
    "n_test",
    "margin_s",
    "margin_samples",
    "headline",
    "precision",
    "recall",
    "f",
    "tp",
    "fp",
    "fn",
    "macro_f",
    "fit_s",
    "predict_s_per_traj",
    "n_primitives",
    "label_ari",
    "error",
]


# ------------------------------------------------------------------ progress
def _bar(iterable=None, **kwargs):
    from tqdm import tqdm

    kwargs.setdefault("leave", False)
    kwargs.setdefault("file", sys.stderr)
    return tqdm(iterable, **kwargs)


# ------------------------------------------------------------- segmenters
@dataclass
class Entry:
    """One segmenter of the comparison."""

    name: str  # as shown in the tables
    spec: str  # registered name or module:Class
    params: dict = field(default_factory=dict)

    @property
    def cls(self):
        from probseg.segmenters.base import segmenter_class

        return segmenter_class(self.spec)

    def make(self):
        return self.cls(**self.params)


def default_segmenters() -> list[str]:
    """Registered segmenters that can be imported and are not ``slow``."""
    from probseg.segmenters.base import available_segmenters, segmenter_class

    out = []
    for name in available_segmenters():
        try:
            cls = segmenter_class(name)
        except KeyError as exc:
            warnings.warn(f"segmenter {name!r} left out of the default set: {exc}", stacklevel=2)
            continue
        if not getattr(cls, "slow", False):
            out.append(name)
    return out


def resolve_segmenters(text: str | None) -> list[str]:
    """Expand ``--segmenters`` into a list of specs (names or ``module:Class``)."""
    from probseg.segmenters.base import available_segmenters

    if text is None:
        text = "default"
    specs: list[str] = []
    for item in (s.strip() for s in text.split(",")):
        if not item:
            continue
        if item == "default":
            specs += default_segmenters()
        elif item == "all":
            specs += available_segmenters()
        elif item in GROUPS:
            specs += list(GROUPS[item])
        else:
            specs.append(item)
    out = list(dict.fromkeys(specs))
    if not out:
        raise ValueError("--segmenters selects no segmenter")
    return out


def parse_params(items, specs: list[str]) -> dict[str, dict]:
    """``--param [SEGMENTER.]KEY=VALUE``: settings per segmenter (VALUE parsed as JSON)."""
    from probseg.segmenters.base import segmenter_class

    out: dict[str, dict] = {s: {} for s in specs}
    for item in items or []:
        lhs, eq, raw = item.partition("=")
        if not eq or not lhs:
            raise ValueError(f"--param {item!r}: expected [SEGMENTER.]KEY=VALUE")
        try:
            value = json.loads(raw)
        except json.JSONDecodeError:
            value = raw
        target, dot, key = lhs.rpartition(".")
        if not dot:
            targets = [s for s in specs if key in segmenter_class(s)._param_names()]
            if not targets:
                raise ValueError(f"--param {item!r}: no selected segmenter has a setting {key!r}")
        elif target not in out:
            raise ValueError(f"--param {item!r}: {target!r} is not among {specs}")
        else:
            targets = [target]
        for t in targets:
            names = segmenter_class(t)._param_names()
            if key not in names:
                raise ValueError(f"--param {item!r}: {t} has no setting {key!r}; it has {names}")
            out[t][key] = value
    return out


# ------------------------------------------------------------------- data
def library_id(spec: str) -> str:
    """What identifies a library spec for the cache: the name, or the files' stamps."""
    path = Path(spec)
    if path.is_file():
        st = path.stat()
        return f"{path.resolve()}:{st.st_size}:{st.st_mtime_ns}"
    if path.is_dir():
        stamps = sorted(
            f"{p.relative_to(path)}:{p.stat().st_size}:{p.stat().st_mtime_ns}"
            for p in path.rglob("*")
            if p.is_file()
        )
        return f"{path.resolve()}:" + hashlib.sha256("\n".join(stamps).encode()).hexdigest()
    return spec


def library_name(spec: str) -> str:
    path = Path(spec)
    name = path.stem if path.suffix == ".npz" else path.name
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name) or "library"


def generator_code_id() -> str:
    """Hash of the sources that make a stitched data set (a code change is a cache miss)."""
    import probseg

    root = Path(probseg.__file__).parent
    files = ["library.py", "promp.py", "stitch.py", "kinematics.py", "data.py"]
    files += sorted(str(p.relative_to(root)) for p in (root / "scenes").glob("*.py"))
    h = hashlib.sha256()
    for name in files:
        path = root / name
        if path.is_file():
            h.update(name.encode() + b"\0" + path.read_bytes())
    return h.hexdigest()[:16]


def cache_path(cache_dir: Path, lib_spec: str, n: int, seed: int, config) -> Path:
    """File of a generated data set in the cache, named by a hash of its settings.

    The key holds the library (a built-in name, or a file's or folder's path,
    size and modification time), ``n``, the stitch ``seed``, the regime, the
    noise, every other generator setting, the probseg version and a hash of
    the generator's source files.
    """
    import probseg

    key = {
        "code": generator_code_id(),
        "library": library_id(lib_spec),
        "n": int(n),
        "seed": int(seed),
        "regime": config.regime,
        "noise": float(config.noise),
        "config": asdict(config),
        "probseg": probseg.__version__,
    }
    digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]
    return cache_dir / f"{library_name(lib_spec)}-{config.regime}-n{n}-s{seed}-{digest}.npz"


def generated_set(lib_loader, lib_spec, n, seed, config, cache_dir, progress, workers=1):
    """Load a stitched data set from the cache, or generate (and cache) it."""
    from probseg.data import SegmentationDataset
    from probseg.stitch import stitch

    path = None if cache_dir is None else cache_path(cache_dir, lib_spec, n, seed, config)
    if path is not None and path.is_file():
        try:
            ds = SegmentationDataset.load(path)
            if len(ds) == n:
                return ds, True
        except ValueError as exc:
            print(f"cache file {path} unreadable ({exc}); generating again", file=sys.stderr)
    ds = stitch(lib_loader(), n, seed=seed, config=config, progress=progress, workers=workers)
    ds.meta["library_spec"] = str(lib_spec)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        ds.save(path)
    return ds, False


@dataclass
class TestSet:
    """Test trajectories with their truth; ``dt`` one value, one per trajectory, or None."""

    name: str
    X: list
    boundaries: list
    labels: list
    dt: float | list | None

    @property
    def has_dt(self) -> bool:
        return self.dt is not None

    @classmethod
    def from_dataset(cls, name: str, ds, view: str = "cartesian") -> TestSet:
        v = view if view in ds.view_names else ds.default_view
        return cls(name, ds.trajectories(v), ds.boundaries, ds.labels, ds.dt)

    def dt_of(self, i: int):
        return self.dt[i] if isinstance(self.dt, list) else self.dt


@dataclass
class Margins:
    """Margins of one test set: seconds (with dt) or samples (without)."""

    values: list  # seconds or samples
    headline: float | int
    in_seconds: bool
    curve: list

    @classmethod
    def for_set(cls, ts: TestSet, margin_s: float, margin_samples: int | None) -> Margins:
        if ts.has_dt:
            vals = sorted({float(margin_s), *EXTRA_MARGINS_S})
            curve = sorted({*CURVE_MARGINS_S, *vals})
            return cls(vals, float(margin_s), True, curve)
        med = median_segment_length(ts.boundaries, [len(x) for x in ts.X])
        fr = [max(1, int(round(f * med))) for f in NO_DT_FRACTIONS]
        head = int(margin_samples) if margin_samples is not None else fr[0]
        vals = sorted({head, *fr})
        top = max(max(vals) * 2, 5)
        return cls(vals, head, False, list(range(0, top + 1)))

    def kwargs(self, value, dt) -> dict:
        if self.in_seconds:
            return {"margin_s": float(value), "dt": dt}
        return {"margin": int(value)}


# ---------------------------------------------------------------- scoring
def score_rows(entry, train_set, ts: TestSet, pred, pred_labels, margins, info) -> list[dict]:
    """Long-form rows (one per margin) of one segmenter on one test set."""
    from probseg.metrics import f_score, label_scores

    ari = None
    if pred_labels is not None:
        try:
            ari = label_scores(
                ts.boundaries, ts.labels, pred, pred_labels, [len(x) for x in ts.X]
            ).ari
        except ValueError as exc:
            info.setdefault("error", f"labels: {exc}")
    rows = []
    for m in margins.values:
        s = f_score(ts.boundaries, pred, **margins.kwargs(m, ts.dt))
        rows.append(
            {
                "segmenter": entry.name,
                "spec": entry.spec,
                "train_set": train_set,
                "test_set": ts.name,
                "n_test": len(ts.X),
                "margin_s": m if margins.in_seconds else "",
                "margin_samples": s.margin if s.margin is not None else "",
                "headline": m == margins.headline,
                "precision": s.precision,
                "recall": s.recall,
                "f": s.f,
                "tp": s.tp,
                "fp": s.fp,
                "fn": s.fn,
                "macro_f": s.macro_f,
                "fit_s": info.get("fit_s"),
                "predict_s_per_traj": info.get("predict_s_per_traj"),
                "n_primitives": info.get("n_primitives"),
                "label_ari": ari,
                "error": info.get("error", ""),
            }
        )
    return rows


def error_rows(entry, train_set, ts: TestSet, margins, info) -> list[dict]:
    rows = []
    for m in margins.values:
        rows.append(
            {
                **{c: "" for c in CSV_COLUMNS},
                "segmenter": entry.name,
                "spec": entry.spec,
                "train_set": train_set,
                "test_set": ts.name,
                "n_test": len(ts.X),
                "margin_s": m if margins.in_seconds else "",
                "margin_samples": "" if margins.in_seconds else m,
                "headline": m == margins.headline,
                "precision": math.nan,
                "recall": math.nan,
                "f": math.nan,
                "fit_s": info.get("fit_s", ""),
                "error": info["error"],
            }
        )
    return rows


def curve_of(ts: TestSet, pred, margins: Margins):
    from probseg.metrics import f_score_curve

    if margins.in_seconds:
        c = f_score_curve(ts.boundaries, pred, margins_s=margins.curve, dt=ts.dt)
    else:
        c = f_score_curve(ts.boundaries, pred, margins=margins.curve)
    return list(margins.curve), c.f.tolist()


def n_primitives_of(model):
    """Primitives a fitted model knows: ``n_primitives_``, its ``library_`` or its ``classes_``."""
    n = getattr(model, "n_primitives_", None)
    if n is None:
        n = getattr(getattr(model, "library_", None), "n_primitives", None)
    if n is None and getattr(model, "has_labels", False) and getattr(model, "classes_", None):
        n = len(model.classes_)
    return None if n is None else int(n)


#: print full tracebacks of failing segmenters (--traceback)
SHOW_TRACEBACKS = False


def _describe(exc: BaseException) -> str:
    """One line naming a segmenter's failure (the run goes on without it)."""
    if SHOW_TRACEBACKS:
        traceback.print_exc(file=sys.stderr)
    msg = f"{type(exc).__name__}: {exc}".splitlines()[0][:300]
    if "no dt" in msg:
        msg += " (for data without dt, give such settings in samples: --param SEG.KEY=VALUE)"
    return msg


def predict_timed(model, ts: TestSet, progress: bool, desc: str):
    """Predict a test set in chunks (progress bar); returns (pred, seconds)."""
    pred: list = []
    total = 0.0
    n = len(ts.X)
    with _bar(total=n, desc=desc, unit="traj", disable=not progress) as bar:
        for lo in range(0, n, PREDICT_CHUNK):
            hi = min(n, lo + PREDICT_CHUNK)
            dts = {ts.dt_of(i) for i in range(lo, hi)}
            if len(dts) == 1:
                t0 = time.perf_counter()
                pred += model.predict(ts.X[lo:hi], dt=dts.pop())
                total += time.perf_counter() - t0
            else:
                for i in range(lo, hi):
                    t0 = time.perf_counter()
                    pred += model.predict([ts.X[i]], dt=ts.dt_of(i))
                    total += time.perf_counter() - t0
            bar.update(hi - lo)
    return pred, total


def predict_labels_of(model, ts: TestSet):
    if not getattr(model, "has_labels", False):
        return None
    out = []
    for i, x in enumerate(ts.X):
        out += model.predict_labels([x], dt=ts.dt_of(i))
    return out


# ----------------------------------------------------------- generated runs
@dataclass
class Result:
    rows: list = field(default_factory=list)
    curves: dict = field(default_factory=dict)  # (train_set, test_set) -> {segmenter: (x, f)}
    errors: list = field(default_factory=list)
    notes: list = field(default_factory=list)

    def add_curve(self, train_set, test_set, name, xy, in_seconds):
        self.curves.setdefault((train_set, test_set, in_seconds), {})[name] = xy


def run_on_trained(entry, model, info, train_set, tests, margins_of, result, progress):
    """Score one fitted model on every test set."""
    for ts in tests:
        margins = margins_of[ts.name]
        if "error" in info:
            result.rows += error_rows(entry, train_set, ts, margins, info)
            continue
        try:
            pred, secs = predict_timed(model, ts, progress, f"{entry.name} on {ts.name}")
            labels = predict_labels_of(model, ts)
        except Exception as exc:  # one broken segmenter must not end the run
            err = {**info, "error": f"predict: {_describe(exc)}"}
            result.errors.append(f"{entry.name} on {ts.name}: {err['error']}")
            result.rows += error_rows(entry, train_set, ts, margins, err)
            continue
        row_info = {**info, "predict_s_per_traj": secs / max(1, len(ts.X))}
        result.rows += score_rows(entry, train_set, ts, pred, labels, margins, row_info)
        result.add_curve(
            train_set, ts.name, entry.name, curve_of(ts, pred, margins), margins.in_seconds
        )


def fit_timed(entry, fit):
    """Build, fit (timed) and describe a model; errors become an ``error`` entry."""
    info: dict = {}
    model = None
    try:
        model = entry.make()
        t0 = time.perf_counter()
        fit(model)
        info["fit_s"] = time.perf_counter() - t0
        info["n_primitives"] = n_primitives_of(model)
    except Exception as exc:
        info["error"] = f"fit: {_describe(exc)}"
    return model, info


def run_generated(args, entries, result: Result, out: Path) -> dict:
    """Generated training and test sets per regime (+ --test-data)."""
    from probseg.data import SegmentationDataset
    from probseg.library import load_library
    from probseg.stitch import StitchConfig

    cache_dir = None if args.no_cache else Path(args.cache)
    lib_cache: dict = {}

    def lib_loader():
        if "lib" not in lib_cache:
            lib_cache["lib"] = load_library(args.library)
        return lib_cache["lib"]

    lname = library_name(args.library)
    extra = []
    for p in args.test_data or []:
        path = Path(p)
        if not path.is_file():
            raise FileNotFoundError(f"--test-data {p}: no such file")
        extra.append(TestSet.from_dataset(path.stem, SegmentationDataset.load(path)))
    summary = {}
    progress = not args.no_progress
    for regime in regimes_of(args.regime):
        cfg = StitchConfig(regime=regime, noise=args.noise)
        train, hit = generated_set(
            lib_loader,
            args.library,
            args.n_train,
            2 * args.seed,
            cfg,
            cache_dir,
            progress,
            args.workers,
        )
        result.notes.append(
            f"training set {lname}-{regime}: {len(train)} tasks"
            + (" (from the cache)" if hit else "")
        )
        tests = list(extra)
        if args.n_test > 0:
            test, hit = generated_set(
                lib_loader,
                args.library,
                args.n_test,
                2 * args.seed + 1,
                cfg,
                cache_dir,
                progress,
                args.workers,
            )
            result.notes.append(
                f"test set {lname}-{regime}: {len(test)} tasks"
                + (" (from the cache)" if hit else "")
            )
            tests.insert(0, TestSet.from_dataset(f"{lname}-{regime}", test))
        if not summary:
            summary = {"train": train}
        margins_of = {
            ts.name: Margins.for_set(ts, args.margin, args.margin_samples) for ts in tests
        }
        train_set = f"{lname}-{regime}"
        for entry in _bar(entries, desc=f"segmenters ({regime})", unit="seg", disable=not progress):
            model, info = fit_timed(entry, lambda m, tr=train: m.fit(tr))
            if "error" in info:
                result.errors.append(f"{entry.name} on {train_set}: {info['error']}")
            run_on_trained(entry, model, info, train_set, tests, margins_of, result, progress)
    return summary


def regimes_of(text: str) -> list[str]:
    return ["rest", "blend"] if text == "both" else [text]


# ------------------------------------------------------------- real data
#: file in ``--out`` with one line per finished (segmenter, folder, fold)
FOLDS_LOG = "real_folds.jsonl"


def _read_folds(path: Path) -> dict[str, dict]:
    """Finished folds of earlier runs, by key; lines cut by an interruption are skipped."""
    done: dict[str, dict] = {}
    if not path.exists():
        return done
    for line in path.read_text().splitlines():
        try:
            rec = json.loads(line)
            done[rec["key"]] = rec
        except (json.JSONDecodeError, KeyError, TypeError):
            continue
    return done


def _fold_key(args, folder: Path, entry, k, test_names, eff_dt, stitched) -> str:
    """What a fold's result depends on: data, segmenter, settings, fold."""
    return json.dumps(
        {
            "folder": str(folder.resolve()),
            "spec": entry.spec,
            "params": entry.params,
            "fold": k,
            "test": list(test_names),
            "group_by": args.group_by,
            "eff_dt": eff_dt,
            "stitched_n": args.stitched_n if stitched else None,
            "code": segmenter_code_id(entry.cls),
        },
        sort_keys=True,
        default=str,
    )


@functools.cache
def segmenter_code_id(cls) -> str:
    """Hash of the library's sources and of the segmenter's own module.

    A fold logged by other code is fitted again: every ``.py`` file of the
    ``probseg`` and ``baselines`` packages, and the file of ``cls``, enter.
    """
    import inspect

    import probseg

    roots = [Path(probseg.__file__).parent, Path(__file__).resolve().parents[1] / "baselines"]
    files = sorted(p for r in roots if r.is_dir() for p in r.rglob("*.py"))
    own = inspect.getsourcefile(cls)
    if own:
        files.append(Path(own))
    h = hashlib.sha256()
    for path in files:
        h.update(path.name.encode() + b"\0" + path.read_bytes())
    return h.hexdigest()[:16]


def run_real(args, path: str, entries, result: Result, out: Path | None = None) -> None:
    """Leave-one-group-out cross-validation on a labelled-recordings folder.

    With ``out``, every finished fold is appended to ``out/real_folds.jsonl``
    (predictions, labels, times), and a rerun with the same data, segmenter,
    settings and fold takes it from there instead of fitting again, so an
    interrupted comparison resumes (``--fresh`` ignores the file).
    """
    from probseg.recordings import load_recordings, resample_recordings

    folder = Path(path)
    if not folder.exists():
        raise FileNotFoundError(
            f"--real {path}: no such folder (a labelled-recordings folder as in DESIGN.md, "
            "e.g. ../shared/data/kuka_recordings/wiping)"
        )
    recset = load_recordings(folder)
    folds = recset.folds(args.group_by)
    name = library_name(str(folder))
    n = len(recset)
    dts = [recset.dt_of(i) for i in range(n)]
    ts = TestSet(
        name,
        [r.data for r in recset.recordings],
        [r.boundaries for r in recset.recordings],
        [r.labels for r in recset.recordings],
        None if recset.dt is None else dts,
    )
    margins = Margins.for_set(ts, args.margin, args.margin_samples)
    train_set = f"{name} ({len(folds)} folds)"
    result.notes.append(
        f"{name}: {n} recordings, {len(folds)} leave-one-group-out folds, dt "
        + ("none (margins in samples)" if recset.dt is None else f"{recset.dt:.4g} s")
    )
    # Data without dt: segmenters' settings in seconds need a time unit. The
    # headline margin defines it (margin_samples samples stand for the margin in
    # seconds), so every segmenter runs with the same effective dt; scores stay
    # in samples.
    eff_dt = None
    if recset.dt is None:
        eff_dt = args.margin / margins.headline
        result.notes.append(
            f"{name}: no dt; segmenters ran with an effective dt of {eff_dt:.4g} s "
            f"(margin {args.margin} s = {margins.headline} samples)"
        )
    progress = not args.no_progress
    log = None if out is None else out / FOLDS_LOG
    done = {} if log is None or getattr(args, "fresh", False) else _read_folds(log)
    reused = 0
    for entry in _bar(entries, desc=f"segmenters ({name})", unit="seg", disable=not progress):
        cls = entry.cls
        stitched = bool(getattr(cls, "trains_on_stitched", False))
        pred: list = [None] * n
        labels: list | None = [None] * n if getattr(cls, "has_labels", False) else None
        fit_times, n_prims, predict_s = [], [], 0.0
        info: dict = {}
        for k, (train_idx, test_idx) in enumerate(
            _bar(folds, desc=f"{entry.name} folds", unit="fold", disable=not progress)
        ):
            key = _fold_key(
                args,
                folder,
                entry,
                k,
                [recset.recordings[i].name for i in test_idx],
                eff_dt,
                stitched,
            )
            if key in done:
                rec = done[key]
                for i in test_idx:
                    pred[i] = np.asarray(rec["pred"][str(i)], dtype=np.int64)
                    if labels is not None:
                        labels[i] = rec["labels"][str(i)]
                fit_times.append(rec["fit_s"])
                if rec.get("n_primitives") is not None:
                    n_prims.append(rec["n_primitives"])
                predict_s += rec["predict_s"]
                reused += 1
                continue
            fold_predict_s = predict_s
            train = resample_recordings(recset, train_idx)

            def fit(model, train=train, k=k, stitched=stitched):
                # every segmenter sees the fold's training recordings only;
                # NeuralSegmenter.fit_recordings stitches its training tasks
                # from a library of their segments (probseg.transfer)
                with warnings.catch_warnings(record=True) as caught:
                    warnings.simplefilter("always")
                    model.fit_recordings(
                        train, dt=eff_dt, n_stitched=args.stitched_n if stitched else None
                    )
                for w in caught:  # short segments and rare labels, once each
                    note = f"{name} fold {k}: {w.message}"
                    if note not in result.notes:
                        result.notes.append(note)

            model, finfo = fit_timed(entry, fit)
            if "error" in finfo:
                info["error"] = f"fold {k}: {finfo['error']}"
                break
            fit_times.append(finfo["fit_s"])
            if finfo.get("n_primitives") is not None:
                n_prims.append(finfo["n_primitives"])
            try:
                for i in test_idx:
                    t0 = time.perf_counter()
                    dt_i = ts.dt_of(i) if eff_dt is None else eff_dt
                    pred[i] = model.predict([ts.X[i]], dt=dt_i)[0]
                    predict_s += time.perf_counter() - t0
                    if labels is not None:
                        lab = model.predict_labels([ts.X[i]], dt=dt_i)[0]
                        # a learned library names its primitives anew in every
                        # fold; a supervised segmenter uses the recordings' labels
                        shared = getattr(model, "supervised", False)
                        labels[i] = list(lab) if shared else [f"fold{k}:{s}" for s in lab]
            except Exception as exc:
                info["error"] = f"fold {k}: predict: {_describe(exc)}"
                break
            if log is not None:
                rec = {
                    "key": key,
                    "pred": {str(i): np.asarray(pred[i]).tolist() for i in test_idx},
                    "labels": {str(i): labels[i] for i in test_idx} if labels else None,
                    "fit_s": finfo["fit_s"],
                    "n_primitives": finfo.get("n_primitives"),
                    "predict_s": predict_s - fold_predict_s,
                }
                with open(log, "a") as fh:
                    fh.write(json.dumps(rec, default=float) + "\n")
        if "error" in info:
            info["fit_s"] = float(np.mean(fit_times)) if fit_times else ""
            result.errors.append(f"{entry.name} on {name}: {info['error']}")
            result.rows += error_rows(entry, train_set, ts, margins, info)
            continue
        info["fit_s"] = float(np.mean(fit_times))
        info["predict_s_per_traj"] = predict_s / n
        info["n_primitives"] = float(np.mean(n_prims)) if n_prims else None
        result.rows += score_rows(entry, train_set, ts, pred, labels, margins, info)
        result.add_curve(
            train_set, name, entry.name, curve_of(ts, pred, margins), margins.in_seconds
        )
    if reused:
        result.notes.append(
            f"{name}: {reused} fold(s) taken from {log} (an earlier run with the same data, "
            "settings and code; --fresh fits them again)"
        )


# ---------------------------------------------------------------- reports
def _fmt(v, digits=3):
    if v is None or v == "":
        return "–"
    if isinstance(v, float):
        if math.isnan(v):
            return "–"
        return f"{v:.{digits}f}"
    return str(v)


def headline_table(rows) -> tuple[list[str], list[list[str]]]:
    """Rows of the headline table: one per segmenter, training set and test set."""
    groups: dict = {}
    for r in rows:
        groups.setdefault((r["train_set"], r["test_set"], r["segmenter"]), []).append(r)
    header = ["segmenter", "train", "test", "P", "R", "F", "F at other margins", "fit [s]"]
    header += ["predict [ms/traj]", "n_prim", "ARI"]
    out = []
    for (train, test, seg), rs in groups.items():
        head = next(r for r in rs if r["headline"])
        by = "; ".join(
            (f"{r['margin_s']} s" if r["margin_s"] != "" else f"{r['margin_samples']} samples")
            + f": {_fmt(r['f'], 2)}"
            for r in rs
            if not r["headline"]
        )
        pred = head["predict_s_per_traj"]
        out.append(
            [
                seg,
                train,
                test,
                _fmt(head["precision"]),
                _fmt(head["recall"]),
                _fmt(head["f"]),
                by,
                _fmt(head["fit_s"], 2),
                _fmt(None if pred in (None, "") else 1000 * pred, 2),
                _fmt(head["n_primitives"], 1)
                if isinstance(head["n_primitives"], float)
                else _fmt(head["n_primitives"]),
                _fmt(head["label_ari"]),
            ]
        )
    return header, out


def print_table(header, body) -> None:
    widths = [max([len(h)] + [len(r[i]) for r in body]) for i, h in enumerate(header)]
    line = "  ".join(h.ljust(w) for h, w in zip(header, widths, strict=True))
    print(line)
    print("-" * len(line))
    for r in body:
        print("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)))


def write_csv(rows, path: Path) -> None:
    import io

    from probseg._io import atomic_write_text

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_COLUMNS, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in CSV_COLUMNS})
    atomic_write_text(path, buf.getvalue())


def write_md(args, argv, header, body, result: Result, seconds: float, path: Path) -> None:
    import probseg
    from probseg._io import atomic_write_text

    threads = f"OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', 'unset')}"
    if "torch" in sys.modules:
        threads += f", torch threads {sys.modules['torch'].get_num_threads()}"
    no_dt = (
        f"{args.margin_samples} samples"
        if args.margin_samples is not None
        else "2 % of the median segment length"
    )
    lines = [
        "# Segmenter comparison",
        "",
        f"- command: `{' '.join(['python -m benchmarks.compare', *argv])}`",
        f"- headline margin: {args.margin} s (data without dt: {no_dt}); P, R and F at "
        "the headline, F at the other margins beside them",
        f"- threads: {threads}, {os.cpu_count()} CPU cores visible, "
        f"Python {platform.python_version()}, probseg {probseg.__version__}",
        f"- total time: {seconds:.1f} s",
    ]
    if not args.real:
        lines.insert(
            3,
            f"- data: library {args.library}, {args.n_train} training and {args.n_test} test "
            f"tasks per regime ({args.regime}), seed {args.seed}, noise {args.noise}",
        )
    lines += [f"- {n}" for n in result.notes]
    lines += ["", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in body]
    if result.errors:
        lines += ["", "## Errors", ""] + [f"- {e}" for e in result.errors]
    atomic_write_text(path, "\n".join(lines) + "\n")


def plot_curves(result: Result, path: Path, headline_s: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = list(result.curves.items())
    if not panels:
        return
    n = len(panels)
    cols = min(n, 3)
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(4.6 * cols, 3.6 * rows), squeeze=False)
    for ax, ((train, test, in_s), lines) in zip(axes.flat, panels, strict=False):
        for name, (x, f) in lines.items():
            ax.plot(x, f, marker=".", ms=3, label=name)
        if in_s:
            ax.axvline(headline_s, color="grey", lw=0.8, ls="--")
        ax.set_xlabel("margin [s]" if in_s else "margin [samples]")
        ax.set_ylabel("F")
        ax.set_ylim(0, 1.02)
        ax.set_title(test if train.startswith(test) else f"{test} (trained on {train})", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_tasks(dataset, path: Path, n: int = 3) -> None:
    """Plot the first ``n`` tasks' Cartesian coordinates and speed with their boundaries."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = min(n, len(dataset))
    fig, axes = plt.subplots(2, n, figsize=(5 * n, 5), squeeze=False, sharex="col")
    dt = dataset.dt or 1.0
    view = "cartesian" if "cartesian" in dataset.view_names else dataset.default_view
    for j in range(n):
        task = dataset[j]
        x = task[view].astype(np.float64)
        t = np.arange(len(x)) * dt
        for c, name in enumerate(dataset.dof_names[view]):
            axes[0, j].plot(t, x[:, c], label=name)
        speed = np.r_[0.0, np.linalg.norm(np.diff(x, axis=0), axis=1) / dt]
        axes[1, j].plot(t, speed, color="k", lw=1)
        for ax in axes[:, j]:
            for b in task.boundaries:
                ax.axvline(b * dt, color="tab:red", lw=0.8, ls="--")
        axes[0, j].set_title(" / ".join(task.labels), fontsize=7)
        axes[1, j].set_xlabel("time [s]" if dataset.dt else "sample")
    axes[0, 0].set_ylabel("position")
    axes[1, 0].set_ylabel("speed")
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_preview(ds, out: Path, library_summary: dict | None = None, seconds=None) -> None:
    summary = {"dataset": ds.summary()}
    if library_summary is not None:
        summary["library"] = library_summary
    if seconds is not None:
        summary["seconds"] = round(seconds, 3)
    out.mkdir(parents=True, exist_ok=True)
    (out / "dataset_summary.json").write_text(json.dumps(summary, indent=1, default=str))
    plot_tasks(ds, out / "dataset_preview.png")


# ------------------------------------------------------------------- main
class _HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """The module docstring as it is, and defaults where they say something."""

    def _get_help_string(self, action):
        text = action.help or ""
        quiet = action.default is None or action.default is False
        if not quiet and action.default != argparse.SUPPRESS and "default" not in text:
            text += " (default: %(default)s)"
        return text


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m benchmarks.compare", description=__doc__, formatter_class=_HelpFormatter
    )
    ap.add_argument(
        "--segmenters",
        default=None,
        help="comma-separated registered names, module:Class paths or groups "
        "(default, all, ruptures); default: every importable segmenter that is not slow",
    )
    ap.add_argument(
        "--param",
        action="append",
        metavar="[SEG.]KEY=VALUE",
        help="a setting of a segmenter (VALUE as JSON, else a string); repeatable",
    )
    ap.add_argument("--library", default="sandwich", help="library spec (see load_library)")
    ap.add_argument(
        "--n-train", type=int, default=DEFAULT_N_TRAIN, help="training tasks per regime"
    )
    ap.add_argument(
        "--n-test", type=int, default=DEFAULT_N_TEST, help="test tasks per regime (0: none)"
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
    return ap


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    global SHOW_TRACEBACKS
    SHOW_TRACEBACKS = args.traceback
    out = Path(args.out)
    t_start = time.perf_counter()
    try:
        if args.n_train < 1 or args.n_test < 0:
            raise ValueError("--n-train must be >= 1 and --n-test >= 0")
        if args.preview:
            return _preview(args, out)
        specs = resolve_segmenters(args.segmenters)
        params = parse_params(args.param, specs)
        entries = [Entry(s, s, params[s]) for s in specs]
        for e in entries:
            e.cls  # noqa: B018 - fail early on an unknown name
        for p in args.real or []:
            if not Path(p).exists():
                raise FileNotFoundError(
                    f"--real {p}: no such folder (a labelled-recordings folder as in "
                    "DESIGN.md, e.g. ../shared/data/kuka_recordings/wiping)"
                )
        result = Result()
        out.mkdir(parents=True, exist_ok=True)
        if args.real:
            for p in args.real:
                run_real(args, p, entries, result, out)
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
    for e in result.errors:
        print(f"error: {e}", file=sys.stderr)
    print(
        f"\n{len(result.rows)} rows in {out / 'compare.csv'}; {out / 'compare.md'}; "
        f"{out / 'compare_f_vs_margin.png'} ({seconds:.1f} s, OMP_NUM_THREADS="
        f"{os.environ.get('OMP_NUM_THREADS')})"
    )
    return 0


def _preview(args, out: Path) -> int:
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


if __name__ == "__main__":
    raise SystemExit(main())
