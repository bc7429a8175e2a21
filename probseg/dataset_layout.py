"""The concatenated storage layout of a :class:`~probseg.data.SegmentationDataset`, checked.

A data set of ``n`` tasks stores every view as one ``(sum T_i, D_view)``
floating buffer and the rows of task ``i`` as ``offsets[i]:offsets[i + 1]``;
the boundaries of all tasks are concatenated into one int64 array with their
own ``(n + 1,)`` offsets, and each task has ``n_b_i + 1`` labels (one per
segment). :func:`check_layout` validates the constructor's arguments against
these rules and returns them in that form (:class:`Layout`); every error
names the argument, the task and, for non-finite values, the step and column.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from probseg._validation import as_boundaries, check_dt, default_labels, normalise_meta

__all__ = ["Layout", "check_layout", "as_float_buffer"]

# Elements checked for finiteness at a time (bounds the temporary bool array).
_FINITE_CHUNK = 1 << 22


# --------------------------------------------------------------------------- #
# helpers
# --------------------------------------------------------------------------- #
def _default_dof_names(n_columns: int) -> list[str]:
    """DoF names ``"d0", "d1", ...`` for a view without names."""
    return [f"d{i}" for i in range(n_columns)]


def as_float_buffer(x, name: str) -> np.ndarray:
    """Return ``x`` as a 2-D floating array, without copying a floating input."""
    arr = np.asarray(x)
    if not np.issubdtype(arr.dtype, np.floating):
        if arr.dtype == object or not (
            np.issubdtype(arr.dtype, np.integer) or arr.dtype == np.bool_
        ):
            raise ValueError(f"{name} must be a numeric float array; got dtype {arr.dtype}")
        arr = arr.astype(np.float64)
    if arr.ndim != 2:
        raise ValueError(
            f"{name} must have shape (T, D) (2 dimensions); got {arr.ndim} dimension(s) "
            f"with shape {arr.shape}"
        )
    return arr


def _check_finite_rows(arr: np.ndarray, offsets: np.ndarray, name: str) -> None:
    """Raise ``ValueError`` naming task and step of the first NaN/inf entry."""
    if arr.size == 0:
        return
    rows_per_chunk = max(1, _FINITE_CHUNK // max(1, arr.shape[1]))
    for start in range(0, arr.shape[0], rows_per_chunk):
        block = arr[start : start + rows_per_chunk]
        ok = np.isfinite(block)
        if not ok.all():
            r, c = np.argwhere(~ok)[0]
            row = start + int(r)
            task = int(np.searchsorted(offsets, row, side="right")) - 1
            raise ValueError(
                f"{name} must hold finite values only; found NaN/inf in task {task} "
                f"at step {row - int(offsets[task])}, column {int(c)} (buffer row {row})"
            )


@dataclass(frozen=True)
class Layout:
    """Checked parts of a data set.

    Attributes
    ----------
    views : dict of str to ndarray, each of shape (sum T_i, D_view)
        Floating buffers (floating inputs are not copied).
    offsets : ndarray of int64, shape (n + 1,)
        Read-only row offsets.
    b_flat : ndarray of int64, shape (sum n_b_i,)
        All boundaries concatenated, read-only.
    b_offsets : ndarray of int64, shape (n + 1,)
        Read-only offsets into ``b_flat``.
    labels : list of list of str
        ``n_b_i + 1`` labels per task.
    dof_names : dict of str to list of str
        One name per column of every view.
    dt : float or None
    meta : dict
        Plain JSON types.
    names : list of str or None
    """

    views: dict[str, np.ndarray]
    offsets: np.ndarray
    b_flat: np.ndarray
    b_offsets: np.ndarray
    labels: list[list[str]]
    dof_names: dict[str, list[str]]
    dt: float | None
    meta: dict
    names: list[str] | None


def check_layout(views, offsets, boundaries, labels, dof_names, dt, meta, names) -> Layout:
    """Validate a data set's parts (see :class:`~probseg.data.SegmentationDataset`).

    Raises
    ------
    ValueError
        On any inconsistency: offsets, view row counts, NaN/inf values,
        boundaries, label counts, DoF name counts, ``dt``, ``meta``, names.
    """
    # offsets
    off = np.asarray(offsets)
    if off.ndim != 1 or off.size == 0:
        raise ValueError(f"offsets must be a 1-D array of n + 1 row offsets; got shape {off.shape}")
    if not np.issubdtype(off.dtype, np.integer):
        raise ValueError(f"offsets must hold integers; got dtype {off.dtype}")
    off = off.astype(np.int64, copy=True)
    if off[0] != 0:
        raise ValueError(f"offsets must start at 0; got {int(off[0])}")
    if off.size > 1 and np.any(np.diff(off) <= 0):
        i = int(np.argmax(np.diff(off) <= 0))
        raise ValueError(
            f"offsets must be strictly increasing (every task needs at least one step); "
            f"offsets[{i}]={int(off[i])}, offsets[{i + 1}]={int(off[i + 1])}"
        )
    off.setflags(write=False)
    n = off.size - 1
    n_rows = int(off[-1])

    # views
    if not isinstance(views, Mapping) or len(views) == 0:
        raise ValueError("views must be a non-empty dict of view name -> (sum T, D) array")
    checked_views: dict[str, np.ndarray] = {}
    for vname, arr in views.items():
        if not isinstance(vname, str) or not vname:
            raise ValueError(f"view names must be non-empty strings; got {vname!r}")
        a = as_float_buffer(arr, f"views[{vname!r}]")
        if a.shape[0] != n_rows:
            raise ValueError(
                f"views[{vname!r}] has {a.shape[0]} rows but offsets[-1] is {n_rows}; "
                "every view must have one row per step of every task"
            )
        _check_finite_rows(a, off, f"views[{vname!r}]")
        checked_views[vname] = a

    # dof names
    if dof_names is None:
        dof_names = {}
    elif not isinstance(dof_names, Mapping):
        raise ValueError(
            f"dof_names must be a dict of view name -> list of names; got "
            f"{type(dof_names).__name__}"
        )
    unknown = set(dof_names) - set(checked_views)
    if unknown:
        raise ValueError(
            f"dof_names names views {sorted(unknown)} that the dataset does not have "
            f"(views: {list(checked_views)})"
        )
    checked_dofs: dict[str, list[str]] = {}
    for vname, arr in checked_views.items():
        if vname not in dof_names or dof_names[vname] is None:
            checked_dofs[vname] = _default_dof_names(arr.shape[1])
            continue
        dn = dof_names[vname]
        if isinstance(dn, str):
            raise ValueError(f"dof_names[{vname!r}] must be a list of strings, not one string")
        dn = list(dn)
        if not all(isinstance(s, str) for s in dn):
            raise ValueError(f"dof_names[{vname!r}] must hold strings; got {dn!r}")
        if len(dn) != arr.shape[1]:
            raise ValueError(
                f"dof_names[{vname!r}] has {len(dn)} names but the view has {arr.shape[1]} columns"
            )
        if len(set(dn)) != len(dn):
            raise ValueError(f"dof_names[{vname!r}] must be unique; got {dn}")
        checked_dofs[vname] = dn

    # boundaries
    if isinstance(boundaries, np.ndarray) and boundaries.dtype != object:
        raise ValueError("boundaries must be a list of 1-D arrays, one per task")
    boundaries = list(boundaries)
    if len(boundaries) != n:
        raise ValueError(f"boundaries must have one entry per task ({n}); got {len(boundaries)}")
    lengths = np.diff(off)
    checked_b = [
        as_boundaries(b, int(lengths[i]), name=f"boundaries[{i}]") for i, b in enumerate(boundaries)
    ]
    counts = np.fromiter((b.size for b in checked_b), dtype=np.int64, count=n)
    b_off = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(counts, out=b_off[1:])
    b_flat = np.concatenate(checked_b) if n else np.zeros(0, dtype=np.int64)
    b_flat = b_flat.astype(np.int64, copy=False)
    b_flat.setflags(write=False)
    b_off.setflags(write=False)

    # labels
    if labels is None:
        checked_labels = [default_labels(int(c)) for c in counts]
    else:
        if isinstance(labels, str):
            raise ValueError("labels must be a list of label lists, one per task")
        labels = list(labels)
        if len(labels) != n:
            raise ValueError(f"labels must have one entry per task ({n}); got {len(labels)}")
        checked_labels = []
        for i, lab in enumerate(labels):
            if lab is None:
                checked_labels.append(default_labels(int(counts[i])))
                continue
            if isinstance(lab, str):
                raise ValueError(f"labels[{i}] must be a list of strings, not one string")
            lab = list(lab)
            if len(lab) != counts[i] + 1:
                raise ValueError(
                    f"labels[{i}] must have len(boundaries[{i}]) + 1 = {int(counts[i]) + 1} "
                    f"entries (one per segment); got {len(lab)}"
                )
            for s in lab:
                if not isinstance(s, str | np.str_):
                    raise ValueError(f"labels[{i}] must hold strings; got {s!r}")
            checked_labels.append([str(s) for s in lab])

    # names
    if names is not None:
        if isinstance(names, str):
            raise ValueError("names must be a list of strings, one per task")
        names = [str(s) if isinstance(s, np.str_) else s for s in names]
        if len(names) != n or not all(isinstance(s, str) for s in names):
            raise ValueError(f"names must be a list of {n} strings (one per task)")

    return Layout(
        views=checked_views,
        offsets=off,
        b_flat=b_flat,
        b_offsets=b_off,
        labels=checked_labels,
        dof_names=checked_dofs,
        dt=check_dt(dt),
        meta=normalise_meta(meta),
        names=names,
    )
