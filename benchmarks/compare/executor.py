"""Where the jobs of a comparison run: in order in this process, or on Dask.

A comparison is a list of independent jobs (one per fold x segmenter x seed
on labelled recordings, one per regime x segmenter on generated data). Each
job is a pure function of picklable inputs that returns plain results; the
caller merges the results in a fixed order, so where the jobs ran does not
change the tables. :func:`open_executor` turns ``--executor`` into one of

* :class:`SerialExecutor` (the default): calls the function on every job in
  order, in this process;
* :class:`DaskExecutor`: submits every job to a Dask cluster, either a
  scheduler that is already running (``tcp://HOST:PORT``) or a
  ``distributed.LocalCluster`` of N single-threaded worker processes started
  for this run (``local:N``), and yields the results as they finish.

Dask rather than Ray: it is pure Python (it pip-installs in seconds), runs a
local cluster of processes without a daemon, and its futures map one-to-one
onto our independent jobs.

Both limit every job to one BLAS/OpenMP/torch thread on the workers (two
workers on two cores must not oversubscribe them) and show one progress bar
over the finished jobs.
"""

from __future__ import annotations

import logging
import os
import re
import sys
import warnings
from collections.abc import Callable, Iterator, Sequence

from benchmarks.compare.fitting import progress_bar

#: seconds to wait for a scheduler (and its first worker) before giving up
CONNECT_TIMEOUT_S = 10.0

_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
_ADDRESS = re.compile(r"^[a-z][a-z0-9+.-]*://[^\s/]+$")
_LOCAL = re.compile(r"^local:(-?\d+)$")
_EXPECTED = (
    "expected tcp://HOST:PORT (a running Dask scheduler), local:N (a local cluster of "
    "N >= 1 worker processes) or serial"
)


def parse_executor(text: str | None) -> tuple[str, object]:
    """``--executor`` -> ``("serial", None)``, ``("local", N)`` or ``("address", ADDRESS)``.

    Raises
    ------
    ValueError
        Naming ``text`` and the accepted forms, for ``local:0`` or anything
        that is neither ``serial``, ``local:N`` nor a scheduler address.
    """
    if text is None or text.strip() in ("", "serial"):
        return "serial", None
    spec = text.strip()
    m = _LOCAL.match(spec)
    if m:
        n = int(m.group(1))
        if n < 1:
            raise ValueError(f"--executor {text!r}: a local cluster needs at least one worker")
        return "local", n
    if _ADDRESS.match(spec):
        return "address", spec
    raise ValueError(f"--executor {text!r}: {_EXPECTED}")


def open_executor(text: str | None, progress: bool = True, timeout: float | None = None):
    """The executor named by ``--executor`` (see :func:`parse_executor`); close it after use.

    ``progress`` shows a bar over finished jobs; ``timeout`` (default
    :data:`CONNECT_TIMEOUT_S`) bounds the wait for a scheduler at an address
    and for its first worker.
    """
    timeout = CONNECT_TIMEOUT_S if timeout is None else float(timeout)
    kind, value = parse_executor(text)
    if kind == "serial":
        return SerialExecutor(progress)
    if kind == "local":
        return DaskExecutor(n_workers=int(value), progress=progress, timeout=timeout)
    return DaskExecutor(address=str(value), progress=progress, timeout=timeout)


class SerialExecutor:
    """Runs every job in order in this process."""

    description = "serial"

    def __init__(self, progress: bool = True):
        self.progress = progress

    def share(self, value):
        """``value`` itself (a Dask executor sends it to the workers once)."""
        return value

    def run(
        self, fn: Callable, jobs: Sequence[tuple], desc: str = "jobs"
    ) -> Iterator[tuple[int, object]]:
        """``(i, fn(*jobs[i]))`` for every job (a tuple of arguments), in order."""
        with progress_bar(total=len(jobs), desc=desc, unit="job", disable=not self.progress) as bar:
            for i, job in enumerate(jobs):
                out = fn(*job)
                bar.update(1)
                yield i, out

    def close(self) -> None:
        """Nothing to release."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def one_thread() -> None:
    """Limit this process to one BLAS, OpenMP and torch thread.

    The environment variables reach the libraries loaded later, threadpoolctl
    the ones loaded already, and torch is told directly once it is imported.
    """
    for k in _THREAD_VARS:
        os.environ[k] = "1"
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1)
    torch = sys.modules.get("torch")
    if torch is not None and torch.get_num_threads() != 1:
        torch.set_num_threads(1)


def thread_counts() -> dict:
    """Threads this process would use: ``{"torch", "blas_openmp", "env"}`` (imports torch).

    ``blas_openmp`` is the largest pool threadpoolctl sees, ``env`` the
    thread variables; on a worker of :class:`DaskExecutor` all are one.
    """
    import torch
    from threadpoolctl import threadpool_info

    pools = [int(p.get("num_threads", 1)) for p in threadpool_info()]
    return {
        "torch": int(torch.get_num_threads()),
        "blas_openmp": max(pools, default=1),
        "env": {k: os.environ.get(k) for k in _THREAD_VARS},
    }


def _job(fn, *args):
    # runs on a worker: a library imported by the previous job may have
    # started its own thread pool
    one_thread()
    return fn(*args)


def _one_thread_plugin():
    from distributed import WorkerPlugin

    class OneThread(WorkerPlugin):
        """Every worker, present or joining later, starts with one thread per library."""

        def setup(self, worker):
            one_thread()

    return OneThread()


class DaskExecutor:
    """Runs the jobs on a Dask cluster: at ``address``, or a local one of ``n_workers``.

    The local cluster has ``n_workers`` worker processes of one thread each
    and no dashboard; it is shut down by :meth:`close`.

    Raises
    ------
    ValueError
        When no scheduler answers at ``address`` within ``timeout`` seconds,
        or it has no worker after as long.
    """

    def __init__(
        self,
        address: str | None = None,
        n_workers: int | None = None,
        progress: bool = True,
        timeout: float = CONNECT_TIMEOUT_S,
    ):
        from distributed import Client, LocalCluster

        self.progress = progress
        self.cluster = None
        if address is None:
            if not n_workers or n_workers < 1:
                raise ValueError(f"--executor local:{n_workers}: expected at least one worker")
            with warnings.catch_warnings():
                # the scheduler's small HTTP server moves to a free port when
                # another cluster on this machine holds the default one
                warnings.filterwarnings("ignore", message="Port .* is already in use")
                self.cluster = LocalCluster(
                    n_workers=int(n_workers),
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=None,
                    silence_logs=logging.ERROR,
                    env=dict.fromkeys(_THREAD_VARS, "1"),
                )
            self.description = f"local:{n_workers}"
            self.client = Client(self.cluster, set_as_default=False)
        else:
            self.description = address
            try:
                self.client = Client(address, timeout=timeout, set_as_default=False)
            except (OSError, TimeoutError) as exc:
                raise ValueError(
                    f"--executor {address}: no Dask scheduler answered within {timeout:g} s "
                    f"(start one with `dask scheduler`; {type(exc).__name__}: {exc})"
                ) from None
            try:
                self.client.wait_for_workers(1, timeout=timeout)
            except (OSError, TimeoutError):
                self.client.close()
                raise ValueError(
                    f"--executor {address}: the scheduler has no worker after {timeout:g} s "
                    f"(start them with `dask worker {address}`)"
                ) from None
        self.client.register_plugin(_one_thread_plugin(), name="probseg-one-thread")

    def share(self, value):
        """``value`` sent to the cluster once: a handle to pass among a job's arguments."""
        [future] = self.client.scatter([value], hash=False)
        return future

    def run(
        self, fn: Callable, jobs: Sequence[tuple], desc: str = "jobs"
    ) -> Iterator[tuple[int, object]]:
        """``(i, fn(*jobs[i]))`` for every job (a tuple of arguments), in the order they finish.

        Handles of :meth:`share` among the arguments stand for their values.

        An exception raised by a job (not a segmenter's failure, which the
        jobs catch themselves) cancels the others and is raised here.
        """
        from distributed import as_completed

        futures = [self.client.submit(_job, fn, *job, pure=False) for job in jobs]
        index = {f.key: i for i, f in enumerate(futures)}
        try:
            with progress_bar(
                total=len(jobs), desc=desc, unit="job", disable=not self.progress
            ) as bar:
                for fut in as_completed(futures, loop=self.client.loop):
                    out = fut.result()
                    bar.update(1)
                    yield index[fut.key], out
        finally:
            self.client.cancel([f for f in futures if not f.done()])

    def close(self) -> None:
        """Disconnect; shut the local cluster down."""
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
