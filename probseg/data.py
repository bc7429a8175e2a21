"""Ragged labelled tasks: :class:`SegmentationDataset` and :class:`Task`.

A dataset holds ``n`` tasks (trajectories of different lengths). Every task
has one or more *views* of the same movement (``"joint"``, ``"cartesian"``,
...), each a ``(T_i, D_view)`` float array, its interior boundaries
``0 < b < T_i`` (``b`` is the first sample of a new segment; 0 and ``T_i``
are never listed, sorted and unique) and one label per segment.

Storage is concatenated, never padded: each view is one ``(sum T_i, D_view)``
buffer and ``offsets`` (``(n + 1,)``, int64) gives the rows of every task, so
that ``trajectories()`` returns views into the buffer without a copy. The
floating dtype of the buffers is kept as given (``float32`` halves the memory
of large generated datasets).

The checks of the constructor are those of :mod:`probseg.dataset_layout`;
``save`` / ``load`` use the pickle-free ``.npz`` format of
:mod:`probseg.dataset_format` (whose ``FORMAT_TAG`` and ``SCHEMA_VERSION``
are importable from here too).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from probseg.dataset_format import FORMAT_TAG, SCHEMA_VERSION, read_dataset, write_dataset
from probseg.dataset_layout import as_float_buffer, check_layout

__all__ = ["SCHEMA_VERSION", "FORMAT_TAG", "Task", "SegmentationDataset"]


# --------------------------------------------------------------------------- #
# Task
# --------------------------------------------------------------------------- #
@dataclass(frozen=False)
class Task:
    """One labelled task: all views of one movement, its boundaries and labels.

    Attributes
    ----------
    views : dict of str to ndarray, each of shape (T, D_view)
        View name (``"joint"``, ``"cartesian"``, ...) to trajectory. All views
        have the same number of steps ``T``.
    boundaries : ndarray of int64, shape (n_boundaries,)
        Interior boundaries ``0 < b < T``, sorted and unique.
    labels : list of str, length n_boundaries + 1
        One primitive name per segment.
    name : str, optional
        The task's name (a recording's name, for instance).
    """

    views: dict[str, np.ndarray]
    boundaries: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    labels: list[str] | None = None
    name: str | None = None

    def __getitem__(self, view: str) -> np.ndarray:
        """Return the ``(T, D_view)`` trajectory of ``view``."""
        try:
            return self.views[view]
        except KeyError:
            raise KeyError(
                f"unknown view {view!r}; this task has views {sorted(self.views)}"
            ) from None

    @property
    def n_steps(self) -> int:
        """Number of time steps ``T``."""
        return int(next(iter(self.views.values())).shape[0])

    @property
    def view_names(self) -> list[str]:
        return list(self.views)


# --------------------------------------------------------------------------- #
# SegmentationDataset
# --------------------------------------------------------------------------- #
class SegmentationDataset:
    """Ragged collection of labelled tasks, each with one or more views.

    Parameters
    ----------
    views : dict of str to ndarray, each of shape (sum T_i, D_view)
        Every view's trajectories concatenated along the time axis. The
        floating dtype is kept (integers become float64); floating arrays are
        not copied.
    offsets : array-like of int, shape (n + 1,)
        Row offsets: task ``i`` is ``views[v][offsets[i]:offsets[i + 1]]``.
        Starts at 0, strictly increasing (every task has a step), ends at the
        number of rows.
    boundaries : list of array-like of int, length n
        Interior boundaries of each task, ``0 < b < T_i``, sorted and unique.
    labels : list of list of str, length n, or None
        ``len(boundaries[i]) + 1`` labels per task. ``None`` gives the
        placeholder labels ``"s0", "s1", ...`` (segment numbers).
    dof_names : dict of str to list of str, or None
        DoF names of every view (one per column). ``None`` gives
        ``"d0", "d1", ...``.
    dt : float or None
        Sampling period in seconds; ``None`` means times are in samples.
    meta : dict, optional
        Free-form JSON-serialisable description (robot, frame, library, seed,
        generator settings, ...). Normalised to plain JSON types (numpy
        scalars become Python numbers, tuples become lists).
    names : list of str, optional
        One name per task (for instance the recordings' names).

    Raises
    ------
    ValueError
        On any inconsistency: offsets, view row counts, NaN/inf values,
        boundaries, label counts, DoF name counts, ``dt``, ``meta``.
    """

    def __init__(
        self,
        views: Mapping[str, np.ndarray],
        offsets,
        boundaries: Sequence,
        labels: Sequence[Sequence[str]] | None,
        dof_names: Mapping[str, Sequence[str]] | None,
        dt: float | None,
        meta: dict | None = None,
        *,
        names: Sequence[str] | None = None,
    ) -> None:
        self._init_checked(views, offsets, boundaries, labels, dof_names, dt, meta, names)

    # -- construction ------------------------------------------------------ #
    def _init_checked(self, views, offsets, boundaries, labels, dof_names, dt, meta, names):
        parts = check_layout(views, offsets, boundaries, labels, dof_names, dt, meta, names)
        self._views = parts.views
        self._offsets = parts.offsets
        self._b_flat = parts.b_flat
        self._b_offsets = parts.b_offsets
        self._labels = parts.labels
        self._dof_names = parts.dof_names
        self._dt = parts.dt
        self._meta = parts.meta
        self._names = parts.names

    @classmethod
    def from_tasks(
        cls,
        tasks: Sequence,
        dof_names: Mapping[str, Sequence[str]] | None = None,
        dt: float | None = None,
        meta: dict | None = None,
        dtype=np.float32,
        *,
        names: Sequence[str] | None = None,
    ) -> SegmentationDataset:
        """Build a dataset from individual tasks.

        Parameters
        ----------
        tasks : list of Task or of tuples ``(views, boundaries[, labels])``
            ``views`` maps view names to ``(T_i, D_view)`` arrays; every task
            has the same views with the same column counts.
        dof_names, dt, meta, names
            As in the constructor. Task names (``Task.name``) are used when
            ``names`` is not given and every task has one.
        dtype : numpy floating dtype or None
            Storage dtype of the view buffers (default float32). ``None``
            keeps the inputs' common floating dtype.

        Returns
        -------
        SegmentationDataset
        """
        tasks = list(tasks)
        norm: list[tuple[dict, object, object, str | None]] = []
        for i, t in enumerate(tasks):
            if isinstance(t, Task):
                norm.append((t.views, t.boundaries, t.labels, t.name))
            elif isinstance(t, tuple | list) and len(t) in (2, 3):
                norm.append((t[0], t[1], t[2] if len(t) == 3 else None, None))
            else:
                raise ValueError(
                    f"tasks[{i}] must be a Task or a tuple (views, boundaries[, labels])"
                )
        if not norm:
            raise ValueError("tasks must hold at least one task")
        first_views = norm[0][0]
        if not isinstance(first_views, Mapping) or not first_views:
            raise ValueError(
                "tasks[0]: views must be a non-empty dict of view name -> (T, D) array"
            )
        view_names = list(first_views)
        arrays: dict[str, list[np.ndarray]] = {v: [] for v in view_names}
        lengths = np.zeros(len(norm), dtype=np.int64)
        for i, (views, _, _, _) in enumerate(norm):
            if not isinstance(views, Mapping) or set(views) != set(view_names):
                got = sorted(views) if isinstance(views, Mapping) else type(views).__name__
                raise ValueError(f"tasks[{i}] has views {got}; tasks[0] has {sorted(view_names)}")
            t_len = None
            for v in view_names:
                a = as_float_buffer(views[v], f"tasks[{i}][{v!r}]")
                if t_len is None:
                    t_len = a.shape[0]
                elif a.shape[0] != t_len:
                    raise ValueError(
                        f"tasks[{i}]: all views must have the same number of steps; "
                        f"{view_names[0]!r} has {t_len}, {v!r} has {a.shape[0]}"
                    )
                if arrays[v] and a.shape[1] != arrays[v][0].shape[1]:
                    raise ValueError(
                        f"tasks[{i}][{v!r}] has {a.shape[1]} columns; tasks[0] has "
                        f"{arrays[v][0].shape[1]}"
                    )
                arrays[v].append(a)
            if t_len == 0:
                raise ValueError(f"tasks[{i}] has no steps")
            lengths[i] = t_len
        offsets = np.zeros(len(norm) + 1, dtype=np.int64)
        np.cumsum(lengths, out=offsets[1:])
        buffers = {
            v: _concat_rows(arrays[v], offsets, dtype, f"tasks[*][{v!r}]") for v in view_names
        }
        if names is None and all(t[3] is not None for t in norm):
            names = [t[3] for t in norm]
        return cls(
            buffers,
            offsets,
            [t[1] if t[1] is not None else np.zeros(0, dtype=np.int64) for t in norm],
            [t[2] for t in norm],
            dof_names,
            dt,
            meta,
            names=names,
        )

    @classmethod
    def from_trajectories(
        cls,
        X: Sequence,
        boundaries: Sequence | None = None,
        labels: Sequence[Sequence[str]] | None = None,
        view: str = "cartesian",
        dof_names: Sequence[str] | None = None,
        dt: float | None = None,
        meta: dict | None = None,
        *,
        names: Sequence[str] | None = None,
        dtype=None,
    ) -> SegmentationDataset:
        """Build a one-view dataset from a list of trajectories.

        Parameters
        ----------
        X : list of ndarray, each of shape (T_i, D)
        boundaries : list of array-like of int, optional
            Interior boundaries per trajectory; ``None`` gives every
            trajectory no boundary (a single segment).
        labels : list of list of str, optional
            ``None`` gives the placeholder labels ``"s0", "s1", ...``.
        view : str
            Name of the view (default ``"cartesian"``).
        dof_names : list of str, optional
            One name per column (default ``"d0", "d1", ...``).
        dt, meta, names
            As in the constructor.
        dtype : numpy floating dtype, optional
            Storage dtype; by default the inputs' common floating dtype.

        Returns
        -------
        SegmentationDataset
        """
        if isinstance(X, np.ndarray) and X.ndim == 2:
            raise ValueError(
                "X must be a list of (T, D) arrays; got one 2-D array (wrap it in a list)"
            )
        X = list(X)
        if not X:
            raise ValueError("X must hold at least one trajectory; got an empty list")
        if boundaries is None:
            boundaries = [None] * len(X)
        else:
            boundaries = list(boundaries)
            if len(boundaries) != len(X):
                raise ValueError(
                    f"boundaries must have one entry per trajectory ({len(X)}); "
                    f"got {len(boundaries)}"
                )
        if labels is None:
            labels = [None] * len(X)
        else:
            labels = list(labels)
            if len(labels) != len(X):
                raise ValueError(
                    f"labels must have one entry per trajectory ({len(X)}); got {len(labels)}"
                )
        tasks = [({view: x}, b, lab) for x, b, lab in zip(X, boundaries, labels, strict=True)]
        dn = None if dof_names is None else {view: dof_names}
        return cls.from_tasks(tasks, dn, dt, meta, dtype=dtype, names=names)

    # -- access ------------------------------------------------------------ #
    def __len__(self) -> int:
        return int(self._offsets.size - 1)

    def __iter__(self) -> Iterator[Task]:
        for i in range(len(self)):
            yield self._task(i)

    def _task(self, i: int) -> Task:
        lo, hi = int(self._offsets[i]), int(self._offsets[i + 1])
        return Task(
            views={v: a[lo:hi] for v, a in self._views.items()},
            boundaries=self._b_flat[self._b_offsets[i] : self._b_offsets[i + 1]],
            labels=list(self._labels[i]),
            name=None if self._names is None else self._names[i],
        )

    def __getitem__(self, key):
        """Task ``i`` (an int) or a subset (a slice, an index array or a boolean mask).

        A slice with step 1 shares the view buffers (no copy); other subsets
        gather the rows of the selected tasks into new buffers.
        """
        n = len(self)
        if isinstance(key, int | np.integer) and not isinstance(key, bool):
            i = int(key)
            if i < -n or i >= n:
                raise IndexError(f"task index {i} out of range for a dataset of {n} tasks")
            return self._task(i % n)
        if isinstance(key, slice):
            start, stop, step = key.indices(n)
            if step == 1:
                stop = max(start, stop)
                return self._contiguous_subset(start, stop)
            idx = np.arange(start, stop, step, dtype=np.int64)
        else:
            arr = np.asarray(key)
            if arr.dtype == np.bool_:
                if arr.shape != (n,):
                    raise IndexError(f"a boolean mask must have shape ({n},); got {arr.shape}")
                idx = np.flatnonzero(arr)
            elif np.issubdtype(arr.dtype, np.integer) or arr.size == 0:
                if arr.ndim != 1:
                    raise IndexError(f"an index array must be 1-D; got shape {arr.shape}")
                idx = arr.astype(np.int64)
                if idx.size and (idx.min() < -n or idx.max() >= n):
                    raise IndexError(f"task indices out of range for a dataset of {n} tasks")
                idx = idx % n if n else idx
            else:
                raise TypeError(
                    "dataset indices must be int, slice, int array or bool mask; "
                    f"got {type(key).__name__}"
                )
        return self._gather(idx)

    def _contiguous_subset(self, start: int, stop: int) -> SegmentationDataset:
        lo, hi = int(self._offsets[start]), int(self._offsets[stop])
        return self._new(
            {v: a[lo:hi] for v, a in self._views.items()},
            self._offsets[start : stop + 1] - lo,
            [self._b_flat[self._b_offsets[i] : self._b_offsets[i + 1]] for i in range(start, stop)],
            self._labels[start:stop],
            None if self._names is None else self._names[start:stop],
        )

    def _gather(self, idx: np.ndarray) -> SegmentationDataset:
        lengths = np.diff(self._offsets)[idx]
        new_off = np.zeros(idx.size + 1, dtype=np.int64)
        np.cumsum(lengths, out=new_off[1:])
        rows = np.arange(int(new_off[-1]), dtype=np.int64) - np.repeat(
            new_off[:-1] - self._offsets[idx], lengths
        )
        return self._new(
            {v: a[rows] for v, a in self._views.items()},
            new_off,
            [self._b_flat[self._b_offsets[i] : self._b_offsets[i + 1]] for i in idx],
            [self._labels[i] for i in idx],
            None if self._names is None else [self._names[i] for i in idx],
        )

    def _new(self, views, offsets, boundaries, labels, names) -> SegmentationDataset:
        return type(self)(
            views,
            offsets,
            boundaries,
            labels,
            self._dof_names,
            self._dt,
            self._meta,
            names=names,
        )

    def trajectories(self, view: str | None = None) -> list[np.ndarray]:
        """Return the trajectories of one view.

        Parameters
        ----------
        view : str, optional
            View name; default :attr:`default_view`.

        Returns
        -------
        list of ndarray, each of shape (T_i, D_view)
            Views into the dataset's buffer (no copy): writing into them
            changes the dataset.
        """
        buf = self._view(view)
        off = self._offsets
        return [buf[off[i] : off[i + 1]] for i in range(len(self))]

    def view_array(self, view: str | None = None) -> np.ndarray:
        """Return the concatenated ``(sum T_i, D_view)`` buffer of one view (no copy)."""
        return self._view(view)

    def _view(self, view: str | None) -> np.ndarray:
        if view is None:
            view = self.default_view
        try:
            return self._views[view]
        except KeyError:
            raise KeyError(
                f"unknown view {view!r}; this dataset has views {self.view_names}"
            ) from None

    @property
    def view_names(self) -> list[str]:
        """Names of the views, in storage order."""
        return list(self._views)

    @property
    def default_view(self) -> str:
        """``"cartesian"`` when the dataset has it, else the first view."""
        return "cartesian" if "cartesian" in self._views else next(iter(self._views))

    @property
    def offsets(self) -> np.ndarray:
        """``(n + 1,)`` int64 row offsets of the tasks (read-only)."""
        return self._offsets

    @property
    def lengths(self) -> np.ndarray:
        """``(n,)`` int64 number of steps of every task."""
        return np.diff(self._offsets)

    @property
    def boundaries(self) -> list[np.ndarray]:
        """Interior boundaries of every task: list of read-only ``(n_b_i,)`` int64 arrays."""
        f, o = self._b_flat, self._b_offsets
        return [f[o[i] : o[i + 1]] for i in range(len(self))]

    @property
    def labels(self) -> list[list[str]]:
        """Labels of every task, ``len(boundaries[i]) + 1`` each (a copy)."""
        return [list(lab) for lab in self._labels]

    @property
    def names(self) -> list[str] | None:
        """Task names, or ``None`` when the tasks are unnamed."""
        return None if self._names is None else list(self._names)

    @property
    def dof_names(self) -> dict[str, list[str]]:
        """DoF names of every view (a copy)."""
        return {v: list(d) for v, d in self._dof_names.items()}

    @property
    def dt(self) -> float | None:
        """Sampling period in seconds, or ``None`` (times in samples)."""
        return self._dt

    @property
    def meta(self) -> dict:
        """Free-form JSON description of the dataset (a copy)."""
        return json.loads(json.dumps(self._meta))

    @property
    def dtype(self) -> np.dtype:
        """Floating dtype of the default view's buffer."""
        return self._view(None).dtype

    def n_dofs(self, view: str | None = None) -> int:
        """Number of columns of a view."""
        return int(self._view(view).shape[1])

    def __repr__(self) -> str:
        views = ", ".join(f"{v}: {a.shape[1]} {a.dtype}" for v, a in self._views.items())
        return (
            f"SegmentationDataset({len(self)} tasks, {int(self._offsets[-1])} steps, "
            f"views {{{views}}}, dt={self._dt})"
        )

    def summary(self) -> dict:
        """Describe the dataset.

        Returns
        -------
        dict
            ``n_tasks``, ``n_steps`` (total), ``mean_length``, ``min_length``,
            ``max_length``, ``n_boundaries`` (total), ``boundaries_per_task``
            (mean), ``label_counts`` (segments per label), ``dt``, ``views``
            (name -> number of DoFs), ``dof_names``, ``dtype``.
        """
        n = len(self)
        lengths = self.lengths
        counts: dict[str, int] = {}
        for lab in self._labels:
            for s in lab:
                counts[s] = counts.get(s, 0) + 1
        return {
            "n_tasks": n,
            "n_steps": int(self._offsets[-1]),
            "mean_length": float(lengths.mean()) if n else 0.0,
            "min_length": int(lengths.min()) if n else 0,
            "max_length": int(lengths.max()) if n else 0,
            "n_boundaries": int(self._b_flat.size),
            "boundaries_per_task": float(self._b_flat.size / n) if n else 0.0,
            "label_counts": dict(sorted(counts.items())),
            "dt": self._dt,
            "views": {v: int(a.shape[1]) for v, a in self._views.items()},
            "dof_names": self.dof_names,
            "dtype": str(self.dtype),
        }

    # -- combining ----------------------------------------------------------- #
    @staticmethod
    def concatenate(datasets: Sequence[SegmentationDataset]) -> SegmentationDataset:
        """Join datasets task-wise.

        All datasets need the same views, DoF names and ``dt`` (equal to a
        relative 1e-9). The buffers take the common floating dtype. ``meta``
        is kept when all are equal, else it becomes ``{"parts": [meta, ...]}``.
        Task names are kept only when every dataset has them.

        Returns
        -------
        SegmentationDataset
        """
        datasets = list(datasets)
        if not datasets:
            raise ValueError("concatenate needs at least one dataset")
        for i, d in enumerate(datasets):
            if not isinstance(d, SegmentationDataset):
                raise ValueError(
                    f"datasets[{i}] is a {type(d).__name__}, not a SegmentationDataset"
                )
        first = datasets[0]
        for i, d in enumerate(datasets[1:], start=1):
            if d.view_names != first.view_names:
                raise ValueError(
                    f"datasets[{i}] has views {d.view_names}; datasets[0] has {first.view_names}"
                )
            if d._dof_names != first._dof_names:
                raise ValueError(f"datasets[{i}] has other DoF names than datasets[0]")
            if (d.dt is None) != (first.dt is None) or (
                d.dt is not None and not math.isclose(d.dt, first.dt, rel_tol=1e-9)
            ):
                raise ValueError(f"datasets[{i}] has dt={d.dt}; datasets[0] has dt={first.dt}")
        lengths = np.concatenate([d.lengths for d in datasets])
        offsets = np.zeros(lengths.size + 1, dtype=np.int64)
        np.cumsum(lengths, out=offsets[1:])
        views = {}
        for v in first.view_names:
            dtype = np.result_type(*[d._views[v].dtype for d in datasets])
            views[v] = np.concatenate([d._views[v] for d in datasets], axis=0).astype(
                dtype, copy=False
            )
        metas = [d._meta for d in datasets]
        meta = metas[0] if all(m == metas[0] for m in metas) else {"parts": metas}
        names = None
        if all(d._names is not None for d in datasets):
            names = [s for d in datasets for s in d._names]
        return SegmentationDataset(
            views,
            offsets,
            [b for d in datasets for b in d.boundaries],
            [lab for d in datasets for lab in d._labels],
            first._dof_names,
            first.dt,
            meta,
            names=names,
        )

    # -- persistence --------------------------------------------------------- #
    def save(self, path, compress: bool = False) -> Path:
        """Write the dataset to ``path`` as a pickle-free ``.npz`` file, atomically.

        The archive is written to a temporary file in the same directory,
        fsynced and renamed onto ``path``: a failed write leaves any previous
        file intact. Missing parent folders are created. ``path`` is used as
        given (no suffix is added). The layout is described in
        :mod:`probseg.dataset_format`.

        Parameters
        ----------
        path : str or Path
        compress : bool
            Deflate the archive (smaller, slower to write and read).

        Returns
        -------
        Path
            The path written.

        Raises
        ------
        OSError
            When ``path`` cannot be written (it is a folder, lies below a
            regular file, or its folder is not writable); the message names
            ``path``.
        """
        return write_dataset(
            path,
            self._views,
            self._offsets,
            self._b_flat,
            self._b_offsets,
            self._labels,
            self._dof_names,
            self._dt,
            self._meta,
            self._names,
            compress=compress,
        )

    @classmethod
    def load(cls, path) -> SegmentationDataset:
        """Read a dataset written by :meth:`save`, validating everything.

        Raises
        ------
        FileNotFoundError
            When ``path`` does not exist.
        ValueError
            When the file is not a probseg dataset (not an ``.npz`` archive,
            corrupt or truncated, a wrong or missing format tag), has another
            schema version, or its content is inconsistent. Every message
            names the path.
        """
        return read_dataset(path, factory=cls)


def _concat_rows(arrays: list[np.ndarray], offsets: np.ndarray, dtype, name: str) -> np.ndarray:
    """Concatenate ``(T_i, D)`` arrays into one preallocated ``(sum T_i, D)`` buffer."""
    if dtype is None:
        dtype = np.result_type(*[a.dtype for a in arrays])
    dtype = np.dtype(dtype)
    if not np.issubdtype(dtype, np.floating):
        raise ValueError(f"dtype must be a floating dtype; got {dtype}")
    out = np.empty((int(offsets[-1]), arrays[0].shape[1]), dtype=dtype)
    with np.errstate(over="ignore"):
        for i, a in enumerate(arrays):
            out[offsets[i] : offsets[i + 1]] = a
    return out
