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
   when named) or ``composite = True`` (``closed_loop`` does: it fits the EM
   learner and a neural detector inside, so its row repeats their cost; it
   runs when named).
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

``--real PATH`` (repeatable) runs a folder of labelled recordings by
leave-one-group-out cross-validation instead of the generated data. Such a
folder (:mod:`probseg.recordings`) holds ``meta.json`` (the sampling period
``dt``, the DoF names and, optionally, a group and an own ``dt`` per
recording) and, for every recording ``NAME``, ``NAME.csv`` (a header row of
DoF names, one row per sample) and ``NAME.segments.json`` (its labelled
segments). The groups of ``meta.json`` are held out together, one recording
at a time when no groups are given, or the groups come from ``--group-by
REGEX`` on the file names. In every fold each segmenter gets the training
recordings only (resampled to the folder's ``dt`` where a recording has its
own rate) through ``Segmenter.fit_recordings``: classic detectors tune their
settings on them, the EM learner fits on them, and a segmenter that declares
``trains_on_stitched = True`` (the neural detector) trains on tasks stitched
from a library of their labelled segments (``--stitched-n``, default the
segmenter's own setting, e.g. ``neural.stitched_n``), with the options of
its ``transfer`` setting (:mod:`probseg.simreal`).
Every test recording is predicted at its own ``dt``; scores are
micro-averaged over the test recordings of all folds, each with its own
``dt``. ``fit_s`` is the mean time per fold (library and stitching
included).

``--real-suite ROOT`` runs every labelled-recordings folder under ``ROOT``
(every folder holding a ``meta.json``; folder names must differ) the same
way, with ``--suite-group-by NAME=REGEX`` for the folders whose groups come
from their file names, and writes ``suite.md``: one row per folder, one
column per segmenter, F at ``--margin`` (data without dt: at 4 % of the
median segment, the 2 % figure beside it) with its interval.

Uncertainty
-----------
Every F carries a 95 % percentile-bootstrap interval (``f_lo``, ``f_hi``;
2,000 resamples): over the test trajectories of generated data, over the
held-out groups of a cross-validation (recordings held out together are drawn
together). ``--seeds 0,1,2`` (``--real``, ``--real-suite``) runs every
segmenter that has a ``seed`` setting once per seed: a row set per seed and a
summary (``seed = "mean"``) with the mean over seeds, their range
(``f_seed_min``, ``f_seed_max``) and the bootstrap interval of the mean
(every resample scores all seeds on the same drawn groups). Segmenters
without a ``seed`` setting run once.

Where the jobs run
------------------
A comparison is a list of independent jobs: one per folder x segmenter x
seed x fold for ``--real`` and ``--real-suite`` (all folders in one list),
one per regime x segmenter (fit, then predict every test set) for generated
data. ``--executor`` says where they run:

``serial`` (the default)
    one after the other in this process;
``local:N``
    a ``distributed.LocalCluster`` of N worker processes with one thread
    each, started for the run and shut down after it (on two cores,
    ``--executor local:2``);
``tcp://HOST:8786``
    a running Dask cluster. Start ``dask scheduler`` on one machine and
    ``dask worker tcp://HOST:8786`` on every machine that should compute,
    each with the same probseg (and its ``bench`` extra) installed and the
    data (the ``--real`` folders) reachable at the same path; a worker that
    cannot read a folder ends the run with an error naming the folder and
    the host. An address where no scheduler answers within 10 s, or whose
    scheduler has no worker, is an error naming the address.

Every job is a pure function of picklable inputs (the folder's path or the
data, the segmenter and its settings, the seed, the fold's indices) that
returns plain predictions, labels and times; the results are merged in a
fixed order, so ``compare.csv`` and ``compare.md`` are the same under every
executor apart from the timing columns (and the command line). Workers run
one BLAS, OpenMP and torch thread each. Finished folds are written to
``real_folds.jsonl``
    ``--real``: one line per finished (segmenter, folder, fold) with its
    predictions, times and, for segmenters with ``predict_proba`` (first
    seed), the report's boundary probabilities (float32, base64). A rerun
    with the same data, segmenter settings and code (a hash of the
    ``probseg`` and ``baselines`` sources) takes those folds from it, so a
    long comparison that was interrupted resumes; ``--fresh`` fits every
    fold again.
``dataset_summary.json``, ``dataset_preview.png``
    The first training set and a plot of a few of its tasks. ``--preview``
    writes only these (no comparison).
"""

from __future__ import annotations

import os

# BLAS and OpenMP libraries read their thread counts when numpy is first
# imported: one thread each unless the caller chose, set before any module of
# the package imports numpy.
for _k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_k, "1")

# The modules, each importing only those listed before it:
#   segmenters  --segmenters and --param: which segmenters, with which settings
#   data        stitched training and test sets, their cache, TestSet
#   scoring     margins, the long-form rows, Result
#   fitting     fitting and predicting one segmenter, timed, failures caught
#   executor    where the jobs run: serial, or on Dask (--executor)
#   generated   the comparison on generated data
#   real        leave-one-group-out cross-validation on labelled recordings
#   report      console table, compare.csv, compare.md, plots
#   cli         the options and main
from benchmarks.compare import cli  # noqa: E402
from benchmarks.compare.cli import (  # noqa: E402
    DEFAULT_N_TEST,
    DEFAULT_N_TRAIN,
    FULL_N_TEST,
    FULL_N_TRAIN,
    preview,
)
from benchmarks.compare.data import (  # noqa: E402
    TestSet,
    cache_path,
    generated_set,
    generator_code_id,
    library_id,
    library_name,
    regimes_of,
)
from benchmarks.compare.executor import (  # noqa: E402
    DaskExecutor,
    SerialExecutor,
    open_executor,
    parse_executor,
)
from benchmarks.compare.fitting import (  # noqa: E402
    PREDICT_CHUNK,
    describe_failure,
    fit_timed,
    n_primitives_of,
    predict_labels_of,
    predict_timed,
)
from benchmarks.compare.generated import run_generated, run_on_trained  # noqa: E402
from benchmarks.compare.real import (  # noqa: E402
    FOLDS_LOG,
    run_real,
    run_real_folders,
    segmenter_code_id,
)
from benchmarks.compare.report import (  # noqa: E402
    headline_table,
    plot_curves,
    plot_tasks,
    print_table,
    write_csv,
    write_md,
    write_preview,
)
from benchmarks.compare.scoring import (  # noqa: E402
    CSV_COLUMNS,
    CURVE_MARGINS_S,
    EXTRA_MARGINS_S,
    HEADLINE_MARGIN_S,
    NO_DT_FRACTIONS,
    Margins,
    Result,
    curve_of,
    error_rows,
    score_rows,
)
from benchmarks.compare.segmenters import (  # noqa: E402
    GROUPS,
    Entry,
    default_segmenters,
    parse_params,
    resolve_segmenters,
)


def build_parser():
    """The command line, with this docstring as its ``--help`` description."""
    return cli.build_parser(__doc__)


def main(argv=None) -> int:
    """``python -m benchmarks.compare`` with the arguments ``argv`` (default ``sys.argv[1:]``).

    Returns the exit status: 0, or 2 for a usage error.
    """
    return cli.main(argv, description=__doc__)


__all__ = [
    "CSV_COLUMNS",
    "CURVE_MARGINS_S",
    "DaskExecutor",
    "DEFAULT_N_TEST",
    "DEFAULT_N_TRAIN",
    "FULL_N_TEST",
    "FULL_N_TRAIN",
    "EXTRA_MARGINS_S",
    "FOLDS_LOG",
    "GROUPS",
    "HEADLINE_MARGIN_S",
    "NO_DT_FRACTIONS",
    "PREDICT_CHUNK",
    "Entry",
    "Margins",
    "Result",
    "SerialExecutor",
    "TestSet",
    "build_parser",
    "cache_path",
    "curve_of",
    "default_segmenters",
    "describe_failure",
    "error_rows",
    "fit_timed",
    "generated_set",
    "generator_code_id",
    "headline_table",
    "library_id",
    "library_name",
    "main",
    "n_primitives_of",
    "open_executor",
    "parse_executor",
    "parse_params",
    "plot_curves",
    "plot_tasks",
    "predict_labels_of",
    "predict_timed",
    "preview",
    "print_table",
    "regimes_of",
    "resolve_segmenters",
    "run_generated",
    "run_on_trained",
    "run_real",
    "run_real_folders",
    "score_rows",
    "segmenter_code_id",
    "write_csv",
    "write_md",
    "write_preview",
]
