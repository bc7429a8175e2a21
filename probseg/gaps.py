"""Missing samples: one policy for every segmenter and every reader.

Motion capture drops markers: a recording then holds NaN where a marker was
not seen. probseg never segments through a gap silently. The policy is

``nan="raise"`` (the default)
    any NaN or infinite value is refused with an error that names the input,
    the column and the first sample of the first gap;
``nan="interpolate"``
    every gap (a run of non-finite samples in one column) up to ``max_gap``
    samples (or ``max_gap_s`` seconds, with ``dt``) is filled linearly between
    the finite samples on either side; a gap at the start or the end of a
    recording takes the nearest finite value. A longer gap, or a column with
    no finite sample at all, is refused with an error that names it: a long
    stretch of invented data is not a measurement.

The readers of :mod:`probseg.mocap` return NaN where samples are missing and
apply the policy the user chose; :class:`~probseg.segmenters.base.Segmenter`
applies the policy of its ``nan_policy`` attribute to every trajectory it is
given (:meth:`~probseg.segmenters.base.Segmenter.set_nan_policy`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = [
    "NAN_MODES",
    "DEFAULT_MAX_GAP_S",
    "NanPolicy",
    "gap_runs",
    "fill_gaps",
    "apply_nan_policy",
]

NAN_MODES = ("raise", "interpolate")
#: the longest gap ``nan="interpolate"`` fills when no limit is given (seconds)
DEFAULT_MAX_GAP_S = 0.1


def gap_runs(x) -> list[tuple[int, int, int]]:
    """Runs of non-finite samples: ``(column, start, length)``, by column then time.

    ``x`` is ``(T,)`` or ``(T, D)``; a 1-D input is column 0.
    """
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2:
        raise ValueError(f"expected a (T,) or (T, D) array; got shape {arr.shape}")
    bad = ~np.isfinite(arr)
    runs = []
    for j in np.flatnonzero(bad.any(axis=0)):
        edges = np.diff(np.concatenate([[0], bad[:, j].astype(np.int8), [0]]))
        starts = np.flatnonzero(edges == 1)
        ends = np.flatnonzero(edges == -1)
        runs += [(int(j), int(s), int(e - s)) for s, e in zip(starts, ends, strict=True)]
    return runs


def _column_name(j: int, columns) -> str:
    if columns is not None and j < len(columns):
        return f"column {j} ({columns[j]!r})"
    return f"column {j}"


def _describe(run, columns, dt) -> str:
    j, start, length = run
    where = f"sample {start}" + (f" ({start * dt:.4g} s)" if dt else "")
    span = f"{length} sample(s)" + (f" ({length * dt:.4g} s)" if dt else "")
    return f"{_column_name(j, columns)} from {where}, {span}"


def fill_gaps(x, max_gap: int, name: str = "X", columns=None, dt=None) -> np.ndarray:
    """Fill the gaps of ``x`` up to ``max_gap`` samples long by linear interpolation.

    Edge gaps take the nearest finite value. Returns a new float64 array of
    the same shape; raises ``ValueError`` naming ``name`` and the gap when a gap
    is longer than ``max_gap`` or a column has no finite sample.
    """
    arr = np.array(x, dtype=np.float64)
    squeeze = arr.ndim == 1
    if squeeze:
        arr = arr[:, None]
    if arr.ndim != 2:
        raise ValueError(f"{name} must be a (T,) or (T, D) array; got shape {arr.shape}")
    if int(max_gap) != max_gap or max_gap < 0:
        raise ValueError(f"max_gap must be a non-negative whole number of samples; got {max_gap}")
    runs = gap_runs(arr)
    n = len(arr)
    for run in runs:
        j, start, length = run
        if length == n:
            raise ValueError(f"{name}: {_column_name(j, columns)} has no finite sample")
        if length > max_gap:
            limit = f"{int(max_gap)} sample(s)" + (f" ({max_gap * dt:.4g} s)" if dt else "")
            raise ValueError(
                f"{name}: a gap of {_describe(run, columns, dt)} is longer than the "
                f"interpolation limit of {limit}; cut the recording there or raise the limit"
            )
    for j in {r[0] for r in runs}:
        col = arr[:, j]
        ok = np.isfinite(col)
        t = np.arange(n)
        col[~ok] = np.interp(t[~ok], t[ok], col[ok])  # np.interp holds the edge values
    return arr[:, 0] if squeeze else arr


@dataclass(frozen=True)
class NanPolicy:
    """What to do with missing (non-finite) samples; see the module docstring."""

    mode: str = "raise"
    max_gap: int | None = None  # samples
    max_gap_s: float | None = None  # seconds (needs dt)

    def __post_init__(self):
        if self.mode not in NAN_MODES:
            raise ValueError(f"nan must be one of {NAN_MODES}; got {self.mode!r}")
        if self.max_gap is not None and self.max_gap_s is not None:
            raise ValueError("give max_gap (samples) or max_gap_s (seconds), not both")
        if self.max_gap is not None and (int(self.max_gap) != self.max_gap or self.max_gap < 0):
            raise ValueError(f"max_gap must be a non-negative whole number; got {self.max_gap}")
        if self.max_gap_s is not None and not (
            math.isfinite(self.max_gap_s) and self.max_gap_s >= 0
        ):
            raise ValueError(f"max_gap_s must be a non-negative number; got {self.max_gap_s}")

    def limit(self, dt: float | None) -> int:
        """The longest gap filled, in samples, at sampling period ``dt``."""
        if self.max_gap is not None:
            return int(self.max_gap)
        seconds = DEFAULT_MAX_GAP_S if self.max_gap_s is None else self.max_gap_s
        if dt is None:
            if self.max_gap_s is not None:
                raise ValueError("max_gap_s needs the sampling period dt; give max_gap in samples")
            return 0
        return int(math.floor(seconds / dt + 1e-9))

    def to_json(self) -> dict:
        return {"mode": self.mode, "max_gap": self.max_gap, "max_gap_s": self.max_gap_s}

    @classmethod
    def from_json(cls, d) -> NanPolicy:
        if not isinstance(d, dict) or "mode" not in d:
            raise ValueError(f"a NaN policy must be a dict with 'mode'; got {d!r}")
        return cls(d["mode"], d.get("max_gap"), d.get("max_gap_s"))

    def apply(self, x, dt=None, name: str = "X", columns=None) -> np.ndarray:
        """``x`` as float64 with the policy applied (raises on refused input)."""
        arr = np.asarray(x, dtype=np.float64)
        if arr.size and np.all(np.isfinite(arr)):
            return arr
        if self.mode == "raise":
            runs = gap_runs(arr)
            if not runs:  # an empty array
                return arr
            raise ValueError(
                f"{name} holds missing (NaN/inf) samples: {len(runs)} gap(s), the first in "
                f"{_describe(runs[0], columns, dt)}; fill them first or use "
                "nan='interpolate' (see probseg.gaps)"
            )
        return fill_gaps(arr, self.limit(dt), name, columns, dt)


def apply_nan_policy(
    x, nan: str = "raise", max_gap=None, max_gap_s=None, dt=None, name: str = "X", columns=None
) -> np.ndarray:
    """Apply the policy ``nan`` (``"raise"`` or ``"interpolate"``) to ``x``.

    ``max_gap`` (samples) or ``max_gap_s`` (seconds, with ``dt``) bounds the
    gaps ``"interpolate"`` fills; the default is :data:`DEFAULT_MAX_GAP_S`
    seconds with ``dt``, no gap at all without it.
    """
    return NanPolicy(nan, max_gap, max_gap_s).apply(x, dt=dt, name=name, columns=columns)
