"""The comparison's jobs on Dask: the same tables as the serial run.

A local cluster of two single-threaded worker processes runs the jobs of a
tiny generated comparison and of a tiny labelled-recordings folder; every
non-timing column, the traces of the report and the notes must equal those
of the serial run, and the per-fold resume log must work across executors.
Also: the accepted ``--executor`` forms, the error for an address where no
scheduler answers, and the one-thread limit of the workers.
"""

from __future__ import annotations

import csv
import json
import os
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from benchmarks import compare
from benchmarks.compare import executor as ex_mod
from benchmarks.compare.cli import build_parser
from benchmarks.compare.executor import (
    DaskExecutor,
    SerialExecutor,
    open_executor,
    parse_executor,
    thread_counts,
)
from benchmarks.compare.real import FoldJob, fold_job, run_real
from benchmarks.compare.scoring import Result
from benchmarks.compare.segmenters import Entry
from probseg.recordings import save_recordings

TIMING = ("fit_s", "predict_s_per_traj")
SEGMENTERS = [Entry("zvc", "zvc"), Entry("uniform", "uniform")]


def untimed(rows):
    return [{k: v for k, v in r.items() if k not in TIMING} for r in rows]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def cluster():
    with DaskExecutor(n_workers=2, progress=False) as ex:
        yield ex


@pytest.fixture(scope="module")
def folder(recset, tmp_path_factory):
    return save_recordings(tmp_path_factory.mktemp("rec") / "wipe", recset)


@pytest.fixture(scope="module")
def library_file(toy_library, tmp_path_factory):
    path = tmp_path_factory.mktemp("lib") / "toy.npz"
    toy_library.save(path)
    return path


def args_of(argv):
    return build_parser().parse_args(argv + ["--no-progress"])


def assert_same_traces(a: Result, b: Result):
    assert a.traces.keys() == b.traces.keys()
    for key, ta in a.traces.items():
        tb = b.traces[key]
        assert all(np.array_equal(p, q) for p, q in zip(ta["pred"], tb["pred"], strict=True))
        if ta["proba"] is None:
            assert tb["proba"] is None
        else:
            assert all(np.array_equal(p, q) for p, q in zip(ta["proba"], tb["proba"], strict=True))


def test_executor_forms_and_clear_errors():
    assert parse_executor(None) == ("serial", None)
    assert parse_executor("serial") == ("serial", None)
    assert parse_executor("local:3") == ("local", 3)
    assert parse_executor("tcp://10.0.0.5:8786") == ("address", "tcp://10.0.0.5:8786")
    for bad in ("local:0", "local:-2", "local:two", "cluster", "tcp://", "10.0.0.5:8786"):
        with pytest.raises(ValueError, match="--executor") as info:
            parse_executor(bad)
        assert repr(bad) in str(info.value)
    assert isinstance(open_executor(None), SerialExecutor)
    # serial: in order, in this process
    assert list(SerialExecutor(False).run(divmod, [(7, 2), (9, 4)])) == [(0, (3, 1)), (1, (2, 1))]


def test_unreachable_address_names_it_within_the_timeout(tmp_path, monkeypatch, capsys):
    address = f"tcp://127.0.0.1:{free_port()}"
    t0 = time.perf_counter()
    with pytest.raises(ValueError, match="no Dask scheduler answered within 2 s") as info:
        open_executor(address, progress=False, timeout=2)
    assert address in str(info.value)
    assert time.perf_counter() - t0 < 10
    # through the command line: exit status 2 and the address on stderr
    monkeypatch.setattr(ex_mod, "CONNECT_TIMEOUT_S", 1.0)
    argv = ["--segmenters", "uniform", "--n-train", "2", "--n-test", "1", "--no-cache"]
    argv += ["--out", str(tmp_path), "--no-progress", "--no-report"]
    assert compare.main(argv + ["--executor", address]) == 2
    err = capsys.readouterr().err
    assert address in err and "no Dask scheduler answered within 1 s" in err
    assert compare.main(argv + ["--executor", "local:0"]) == 2
    assert "'local:0': a local cluster needs at least one worker" in capsys.readouterr().err
    assert not (tmp_path / "compare.csv").exists()


def test_workers_run_one_thread_each(cluster):
    per_worker = cluster.client.run(thread_counts)
    assert len(per_worker) == 2
    for counts in [*per_worker.values(), *(c for _i, c in cluster.run(thread_counts, [(), ()]))]:
        assert counts["torch"] == 1 and counts["blas_openmp"] == 1
        assert set(counts["env"].values()) == {"1"}


def test_one_thread_limits_libraries_loaded_before():
    code = (
        "import json, numpy, torch\n"
        "from benchmarks.compare.executor import one_thread, thread_counts\n"
        "before = thread_counts()\n"
        "one_thread()\n"
        "print(json.dumps([before, thread_counts()]))\n"
    )
    threads = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
    env = {**os.environ, **dict.fromkeys(threads, "2")}
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    )
    before, after = json.loads(out.stdout.strip().splitlines()[-1])
    assert before["torch"] == 2 and before["blas_openmp"] == 2  # the limit has work to do
    assert after["torch"] == 1 and after["blas_openmp"] == 1


def test_generated_comparison_same_rows_on_dask(cluster, library_file, tmp_path):
    from probseg.data import SegmentationDataset
    from probseg.library import load_library
    from probseg.segmenters.base import get_segmenter
    from probseg.stitch import StitchConfig, stitch

    argv = ["--library", str(library_file), "--n-train", "6", "--n-test", "4"]
    argv += ["--regime", "both", "--no-cache", "--out", str(tmp_path)]
    saved = stitch(load_library(str(library_file)), 3, seed=11, config=StitchConfig())
    saved.save(tmp_path / "extra.npz")
    argv += ["--test-data", str(tmp_path / "extra.npz")]
    serial, dask = Result(), Result()
    summary = compare.run_generated(args_of(argv), SEGMENTERS, serial, tmp_path)
    compare.run_generated(args_of(argv), SEGMENTERS, dask, tmp_path, executor=cluster)
    assert len(serial.rows) == 2 * 2 * 2 * 4  # regimes x segmenters x test sets x margins
    assert untimed(dask.rows) == untimed(serial.rows)
    assert dask.notes == serial.notes and dask.errors == serial.errors == []
    assert_same_traces(serial, dask)
    names = ["toy-rest", "extra", "toy-blend"]
    assert sorted(serial.test_sets) == sorted(names)
    assert set(serial.traces) == {(t, e.name) for t in names for e in SEGMENTERS}
    # the trace is what the model fitted here predicts (the first regime's for "extra")
    zvc = get_segmenter("zvc").fit(summary["train"])
    ts = serial.test_sets["extra"]
    loaded = SegmentationDataset.load(tmp_path / "extra.npz").boundaries
    assert all(np.array_equal(a, b) for a, b in zip(ts.boundaries, loaded, strict=True))
    trace = serial.traces[("extra", "zvc")]
    want = zvc.predict(ts.X, dt=ts.dt)
    assert all(np.array_equal(p, q) for p, q in zip(trace["pred"], want, strict=True))
    proba = zvc.predict_proba(ts.X, dt=ts.dt)
    assert all(p.dtype == np.float32 for p in trace["proba"])
    assert all(
        np.array_equal(p, q.astype(np.float32)) for p, q in zip(trace["proba"], proba, strict=True)
    )
    assert serial.traces[("extra", "uniform")]["proba"] is None


def test_real_folder_same_rows_on_dask_and_traces(cluster, folder, recset, tmp_path):
    from probseg.recordings import resample_recordings
    from probseg.segmenters.base import get_segmenter

    args = args_of(["--real", str(folder)])
    serial, dask = Result(), Result()
    run_real(args, str(folder), SEGMENTERS, serial)
    run_real(args, str(folder), SEGMENTERS, dask, executor=cluster)
    assert len(serial.rows) == 2 * 4 and all(r["error"] == "" for r in serial.rows)
    assert untimed(dask.rows) == untimed(serial.rows)
    assert dask.notes == serial.notes
    assert_same_traces(serial, dask)
    ts = serial.test_sets["wipe"]
    assert [len(x) for x in ts.X] == [r.n_steps for r in recset]
    # the trace of each recording is the prediction of the model of its fold
    trace = serial.traces[("wipe", "zvc")]
    for train_idx, test_idx in recset.folds():
        model = get_segmenter("zvc").fit_recordings(resample_recordings(recset, train_idx))
        for i in test_idx:
            x = recset.recordings[i].data
            assert np.array_equal(trace["pred"][i], model.predict([x], dt=recset.dt)[0])
            p = model.predict_proba([x], dt=recset.dt)[0].astype(np.float32)
            assert trace["proba"][i].dtype == np.float32 and np.array_equal(trace["proba"][i], p)
    assert serial.traces[("wipe", "uniform")]["proba"] is None


def test_resume_log_under_the_executor(cluster, folder, tmp_path):
    out = tmp_path / "res"
    out.mkdir()
    log = out / compare.FOLDS_LOG
    args = args_of(["--real", str(folder)])
    first = Result()
    run_real(args, str(folder), SEGMENTERS, first, out)  # serial writes the log
    lines = log.read_text().splitlines()
    assert len(lines) == 2 * 4  # segmenters x folds
    again = Result()
    run_real(args, str(folder), SEGMENTERS, again, out, executor=cluster)
    assert log.read_text().splitlines() == lines  # nothing fitted again
    assert untimed(again.rows) == untimed(first.rows)
    assert any("8 fold(s) taken from" in n for n in again.notes)
    assert_same_traces(first, again)  # the probabilities come back from the log too
    # a line cut by an interruption: that one fold runs again, on the cluster
    log.write_text("\n".join(lines[:-1]) + "\n" + lines[-1][:20])
    third = Result()
    run_real(args, str(folder), SEGMENTERS, third, out, executor=cluster)
    new = log.read_text().splitlines()[len(lines) :]
    assert len(new) == 1 and json.loads(new[0])["key"] == json.loads(lines[-1])["key"]
    assert untimed(third.rows) == untimed(first.rows)
    assert any("7 fold(s) taken from" in n for n in third.notes)


def test_command_line_local_cluster_matches_serial(folder, tmp_path):
    def run(extra, name):
        argv = ["--real", str(folder), "--segmenters", "zvc,uniform", "--no-progress"]
        argv += ["--no-report", "--out", str(tmp_path / name), *extra]
        assert compare.main(argv) == 0
        with open(tmp_path / name / "compare.csv", newline="") as fh:
            rows = untimed(csv.DictReader(fh))
        md = (tmp_path / name / "compare.md").read_text().splitlines()
        return rows, [line for line in md if "command:" not in line and "time:" not in line]

    def without_times(md):
        head = next(line for line in md if line.startswith("| segmenter"))
        drop = [i for i, c in enumerate(head.split("|")) if "[s]" in c or "[ms/traj]" in c]
        assert len(drop) == 2
        return [[c for i, c in enumerate(r.split("|")) if i not in drop] for r in md]

    rows_s, md_s = run([], "serial")
    rows_d, md_d = run(["--executor", "local:2"], "local")
    assert rows_d == rows_s and len(rows_s) == 8
    assert without_times(md_d) == without_times(md_s)


def test_a_folder_a_worker_cannot_reach_is_named(tmp_path):
    job = FoldJob(str(tmp_path / "gone"), "gone", SEGMENTERS[0], 0, (1,), (0,), None, None, False)
    with pytest.raises(FileNotFoundError, match="gone: no such folder on"):
        fold_job(job)
