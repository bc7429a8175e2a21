"""Labelled recordings in memory: :class:`Recording` and :class:`RecordingSet`.

A :class:`Recording` is one long ``(T, D)`` trajectory with labelled segments
``(start, end, label)``: ``end`` is exclusive and the segments are sorted and
**tile the whole recording without gaps or overlaps** (the first starts at 0,
each starts where the previous ends, the last ends at ``T``). Gaps are
refused because every sample must belong to a segment for the boundaries (the
segment starts other than 0) and the labels (one per segment) to follow the
conventions of :class:`~probseg.data.SegmentationDataset`. Two adjacent
segments may carry the same label; their shared start still counts as a
boundary.

A :class:`RecordingSet` is a folder's worth of recordings with the same
columns, their sampling period(s), the DoF names and the folder's metadata;
it yields cross-validation folds by group and converts to a data set. The
folder format itself is read and written by :mod:`probseg.recordings`, which
re-exports every name of this module.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from probseg._validation import (
    as_boundaries,
    as_trajectory,
    check_dt,
    default_labels,
    normalise_meta,
)
from probseg.data import SegmentationDataset
from probseg.signal import resample

__all__ = [
    "Recording",
    "RecordingSet",
    "check_segments",
    "segments_from_boundaries",
    "resample_recordings",
]


# --------------------------------------------------------------------------- #
# segments
# --------------------------------------------------------------------------- #
def _as_index(value, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise ValueError(f"{what} must be an integer sample index; got {value!r}")
    return int(value)


def check_segments(segments, n_steps: int | None, where: str) -> list[tuple[int, int, str]]:
    """Validate segments ``(start, end, label)`` that tile ``0..n_steps``.

    ``where`` names the recording or file in error messages. With
    ``n_steps=None`` the end of the last segment is not checked.
    """
    if isinstance(segments, dict | str) or not isinstance(segments, Sequence):
        raise ValueError(f"{where}: segments must be a list of (start, end, label) entries")
    if len(segments) == 0:
        raise ValueError(f"{where}: there must be at least one segment")
    out: list[tuple[int, int, str]] = []
    for i, seg in enumerate(segments):
        if isinstance(seg, dict):
            missing = [k for k in ("start", "end", "label") if k not in seg]
            if missing:
                raise ValueError(f"{where}: segment {i} lacks {missing} (it has {sorted(seg)})")
            start, end, label = seg["start"], seg["end"], seg["label"]
        elif isinstance(seg, Sequence) and not isinstance(seg, str) and len(seg) == 3:
            start, end, label = seg
        else:
            raise ValueError(f"{where}: segment {i} must be (start, end, label); got {seg!r}")
        start = _as_index(start, f"{where}: segment {i} start")
        end = _as_index(end, f"{where}: segment {i} end")
        if not isinstance(label, str) or not label:
            raise ValueError(
                f"{where}: segment {i} has no label (labels must be non-empty strings; "
                f"got {label!r})"
            )
        if end <= start:
            raise ValueError(
                f"{where}: segment {i} is empty or reversed: start {start}, end {end} "
                "(end is exclusive and must exceed start)"
            )
        if i == 0:
            if start != 0:
                raise ValueError(
                    f"{where}: the first segment must start at 0; it starts at {start} "
                    "(segments must cover every sample, gaps are not allowed)"
                )
        else:
            prev_start, prev_end, _ = out[-1]
            if start < prev_start:
                raise ValueError(
                    f"{where}: segments are not sorted: segment {i} starts at {start}, "
                    f"before segment {i - 1} ({prev_start})"
                )
            if start < prev_end:
                raise ValueError(
                    f"{where}: segments {i - 1} [{prev_start}, {prev_end}) and {i} "
                    f"[{start}, {end}) overlap"
                )
            if start > prev_end:
                raise ValueError(
                    f"{where}: gap between segment {i - 1} (ends at {prev_end}) and segment {i} "
                    f"(starts at {start}); segments must cover every sample"
                )
        out.append((start, end, label))
    if n_steps is not None and out[-1][1] != n_steps:
        last = out[-1][1]
        if last > n_steps:
            raise ValueError(
                f"{where}: the last segment ends at {last}, beyond the recording's "
                f"{n_steps} samples"
            )
        raise ValueError(
            f"{where}: the last segment ends at {last} but the recording has {n_steps} samples; "
            "segments must cover every sample"
        )
    return out


def segments_from_boundaries(
    boundaries, n_steps: int, labels: Sequence[str] | None = None
) -> list[tuple[int, int, str]]:
    """Turn interior boundaries into segments.

    Parameters
    ----------
    boundaries : array-like of int, shape (n_boundaries,)
        Interior boundaries ``0 < b < n_steps``, sorted and unique.
    n_steps : int
        Length ``T`` of the recording.
    labels : list of str, optional
        ``n_boundaries + 1`` labels; default ``"s0", "s1", ...``.

    Returns
    -------
    list of (start, end, label)
        End exclusive; they tile ``0..n_steps``.
    """
    n_steps = _as_index(n_steps, "n_steps")
    if n_steps < 1:
        raise ValueError(f"n_steps must be at least 1; got {n_steps}")
    b = as_boundaries(boundaries, n_steps)
    if labels is None:
        labels = default_labels(b.size)
    elif isinstance(labels, str):
        raise ValueError("labels must be a list of strings, not one string")
    labels = list(labels)
    if len(labels) != b.size + 1:
        raise ValueError(
            f"labels must have len(boundaries) + 1 = {b.size + 1} entries; got {len(labels)}"
        )
    edges = [0, *b.tolist(), n_steps]
    return [(edges[i], edges[i + 1], labels[i]) for i in range(len(labels))]


# --------------------------------------------------------------------------- #
# Recording / RecordingSet
# --------------------------------------------------------------------------- #
def _check_name(name, what: str = "recording name") -> str:
    if not isinstance(name, str) or not name or name.strip() != name:
        raise ValueError(
            f"{what} must be a non-empty string without surrounding spaces; got {name!r}"
        )
    if any(c in name for c in "/\\\0") or name in (".", ".."):
        raise ValueError(f"{what} must be usable as a file name; got {name!r}")
    return name


@dataclass
class Recording:
    """One long recording with labelled segments.

    Attributes
    ----------
    name : str
        The file stem (``run_01`` for ``run_01.csv``).
    data : ndarray of float64, shape (T, D)
    segments : list of (start, end, label)
        End exclusive, sorted, tiling ``0..T`` without gaps.
    dt : float or None
        This recording's sampling period. In a loaded :class:`RecordingSet`
        it is the effective one (the per-recording override, else the
        folder's); ``None`` in a set means the folder's ``dt``.
    group : str or None
        Cross-validation group.
    """

    name: str
    data: np.ndarray
    segments: list[tuple[int, int, str]]
    dt: float | None = None
    group: str | None = None

    def __post_init__(self) -> None:
        self.name = _check_name(self.name)
        self.data = as_trajectory(self.data, f"recording {self.name!r} data")
        self.segments = check_segments(
            self.segments, self.data.shape[0], f"recording {self.name!r}"
        )
        self.dt = check_dt(self.dt, f"recording {self.name!r} dt")
        if self.group is not None and (not isinstance(self.group, str) or not self.group):
            raise ValueError(
                f"recording {self.name!r} group must be a non-empty string or None; "
                f"got {self.group!r}"
            )

    @classmethod
    def from_boundaries(
        cls,
        name: str,
        data,
        boundaries,
        labels: Sequence[str] | None = None,
        dt: float | None = None,
        group: str | None = None,
    ) -> Recording:
        """Build a recording from interior boundaries and per-segment labels."""
        data = as_trajectory(data, f"recording {name!r} data")
        segments = segments_from_boundaries(boundaries, data.shape[0], labels)
        return cls(name, data, segments, dt, group)

    @property
    def n_steps(self) -> int:
        """Number of samples ``T``."""
        return int(self.data.shape[0])

    @property
    def boundaries(self) -> np.ndarray:
        """Interior boundaries: the segment starts other than 0, ``(n_segments - 1,)`` int64."""
        return np.array([s for s, _, _ in self.segments[1:]], dtype=np.int64)

    @property
    def labels(self) -> list[str]:
        """One label per segment."""
        return [lab for _, _, lab in self.segments]


@dataclass
class RecordingSet:
    """A folder of labelled recordings (the folder format: :mod:`probseg.recordings`).

    Attributes
    ----------
    recordings : list of Recording
        All with the same number of columns, unique names.
    dt : float or None
        The folder's sampling period (``None``: times in samples).
    space : str
        ``"cartesian"``, ``"joint"``, ...: the view name of the data.
    dof_names : list of str
        One per column (default ``"d0", "d1", ...``).
    robot, source, licence : str or None
    path : Path or None
        Folder the set was loaded from.
    extra : dict
        Other keys of ``meta.json``, kept on a round trip.
    """

    recordings: list[Recording]
    dt: float | None = None
    space: str = "cartesian"
    dof_names: list[str] | None = None
    robot: str | None = None
    source: str | None = None
    licence: str | None = None
    path: Path | None = None
    extra: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.recordings = list(self.recordings)
        if not self.recordings:
            raise ValueError("a RecordingSet needs at least one recording")
        for i, r in enumerate(self.recordings):
            if not isinstance(r, Recording):
                raise ValueError(f"recordings[{i}] is a {type(r).__name__}, not a Recording")
        names = [r.name for r in self.recordings]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"recording names must be unique; repeated: {dup}")
        d = self.recordings[0].data.shape[1]
        for r in self.recordings:
            if r.data.shape[1] != d:
                raise ValueError(
                    f"all recordings must have the same number of columns; "
                    f"{self.recordings[0].name!r} has {d}, {r.name!r} has {r.data.shape[1]}"
                )
        self.dt = check_dt(self.dt, "RecordingSet dt")
        if not isinstance(self.space, str) or not self.space:
            raise ValueError(f"space must be a non-empty string; got {self.space!r}")
        if self.dof_names is None:
            self.dof_names = [f"d{i}" for i in range(d)]
        if isinstance(self.dof_names, str):
            raise ValueError("dof_names must be a list of strings, not one string")
        self.dof_names = list(self.dof_names)
        if len(self.dof_names) != d or not all(isinstance(s, str) and s for s in self.dof_names):
            raise ValueError(
                f"dof_names must be {d} non-empty strings (one per column); got {self.dof_names!r}"
            )
        if len(set(self.dof_names)) != d:
            raise ValueError(f"dof_names must be unique; got {self.dof_names}")
        for key in ("robot", "source", "licence"):
            v = getattr(self, key)
            if v is not None and not isinstance(v, str):
                raise ValueError(f"{key} must be a string or None; got {v!r}")
        if self.path is not None:
            self.path = Path(self.path)
        self.extra = normalise_meta(self.extra, "extra")

    # -- access ------------------------------------------------------------ #
    def __len__(self) -> int:
        return len(self.recordings)

    def __iter__(self) -> Iterator[Recording]:
        return iter(self.recordings)

    def __getitem__(self, key) -> Recording:
        """A recording by position or by name."""
        if isinstance(key, str):
            for r in self.recordings:
                if r.name == key:
                    return r
            raise KeyError(f"no recording named {key!r}; recordings: {self.names}")
        return self.recordings[key]

    @property
    def names(self) -> list[str]:
        return [r.name for r in self.recordings]

    def dt_of(self, recording: Recording | int | str) -> float | None:
        """Effective ``dt`` of a recording: its own, else the folder's."""
        r = recording if isinstance(recording, Recording) else self[recording]
        return r.dt if r.dt is not None else self.dt

    def subset(self, indices) -> RecordingSet:
        """The recordings at ``indices`` (e.g. one side of a fold), same folder metadata."""
        idx = np.asarray(indices, dtype=np.int64).reshape(-1)
        return RecordingSet(
            [self.recordings[i] for i in idx],
            self.dt,
            self.space,
            self.dof_names,
            self.robot,
            self.source,
            self.licence,
            self.path,
            self.extra,
        )

    # -- cross-validation ---------------------------------------------------- #
    def groups(self, group_by: str | None = None) -> list[str]:
        """The cross-validation group of every recording.

        Parameters
        ----------
        group_by : str, optional
            A regular expression searched in each recording's name (its file
            stem): the group is the first capture group when the pattern has
            one, else the whole match. A name it does not match is an error.
            Without it: each recording's ``group``, or its own name when it
            has none (one recording at a time).

        Returns
        -------
        list of str, length n_recordings
        """
        if group_by is None:
            return [r.group if r.group is not None else r.name for r in self.recordings]
        try:
            pattern = re.compile(group_by)
        except re.error as exc:
            raise ValueError(
                f"group_by {group_by!r} is not a valid regular expression: {exc}"
            ) from None
        out = []
        for r in self.recordings:
            m = pattern.search(r.name)
            if m is None:
                raise ValueError(f"group_by {group_by!r} does not match recording name {r.name!r}")
            g = m.group(1) if pattern.groups and m.group(1) is not None else m.group(0)
            out.append(g)
        return out

    def folds(self, group_by: str | None = None) -> list[tuple[np.ndarray, np.ndarray]]:
        """Leave-one-group-out folds.

        Parameters
        ----------
        group_by : str, optional
            See :meth:`groups`.

        Returns
        -------
        list of (train_indices, test_indices)
            One fold per group, in order of first appearance; each an int64
            array of recording indices. Every recording is tested exactly
            once, and a group is never split between train and test.

        Raises
        ------
        ValueError
            With fewer than two groups (no training data would be left).
        """
        groups = self.groups(group_by)
        order = list(dict.fromkeys(groups))
        if len(order) < 2:
            raise ValueError(
                f"cross-validation needs at least two groups; all {len(groups)} recordings "
                f"are in group {order[0]!r}"
            )
        g = np.array(groups, dtype=object)
        folds = []
        for name in order:
            test = np.flatnonzero(g == name).astype(np.int64)
            train = np.flatnonzero(g != name).astype(np.int64)
            folds.append((train, test))
        return folds

    # -- conversion ---------------------------------------------------------- #
    def to_dataset(self, view: str | None = None) -> SegmentationDataset:
        """The recordings as a float64 :class:`~probseg.data.SegmentationDataset`.

        Parameters
        ----------
        view : str, optional
            View name of the data (default: :attr:`space`).

        Returns
        -------
        SegmentationDataset
            One task per recording, named after it, boundaries at the
            segment starts. Its ``dt`` is the folder's. The effective ``dt``
            and the group of every recording are in
            ``meta["recordings"][name]``; ``meta["dt_per_recording"]`` is True
            when some recording's ``dt`` differs from the folder's (the data
            are not resampled).
        """
        view = self.space if view is None else view
        per = {}
        varies = False
        for r in self.recordings:
            dt = self.dt_of(r)
            per[r.name] = {"dt": dt, "group": r.group}
            if (dt is None) != (self.dt is None) or (
                dt is not None and not math.isclose(dt, self.dt, rel_tol=1e-12)
            ):
                varies = True
        meta = {
            "space": self.space,
            "robot": self.robot,
            "source": self.source,
            "licence": self.licence,
            "folder": None if self.path is None else str(self.path),
            "dt_per_recording": varies,
            "recordings": per,
        }
        if self.extra:
            meta["folder_meta"] = self.extra
        tasks = [({view: r.data}, r.boundaries, r.labels) for r in self.recordings]
        return SegmentationDataset.from_tasks(
            tasks,
            {view: self.dof_names},
            self.dt,
            meta,
            dtype=np.float64,
            names=self.names,
        )


def resample_recordings(recset, indices=None):
    """Recordings (``indices``, default all) at the folder's ``dt``.

    A recording with its own ``dt`` in ``meta.json`` is resampled linearly to
    the folder's rate and its segment ends mapped to the nearest sample (a
    segment that vanishes is dropped). Data without ``dt`` are returned as
    they are.

    Returns
    -------
    RecordingSet
        Every recording at ``recset.dt``.
    """
    idx = range(len(recset)) if indices is None else [int(i) for i in indices]
    recs = []
    for i in idx:
        r = recset.recordings[i]
        dt_r = recset.dt_of(r)
        if recset.dt is None or dt_r is None or math.isclose(dt_r, recset.dt, rel_tol=1e-9):
            recs.append(Recording(r.name, r.data, r.segments, None, r.group))
            continue
        data = resample(r.data, dt_r, recset.dt)
        t = len(data)
        edges, labels = [0], []
        for _s, end, lab in r.segments:
            e = min(t, int(round(end * dt_r / recset.dt)))
            if e > edges[-1]:
                edges.append(e)
                labels.append(lab)
        if edges[-1] != t:
            edges[-1] = t
        segments = [(edges[k], edges[k + 1], labels[k]) for k in range(len(labels))]
        recs.append(Recording(r.name, data, segments, None, r.group))
    return RecordingSet(
        recs,
        recset.dt,
        recset.space,
        recset.dof_names,
        recset.robot,
        recset.source,
        recset.licence,
        recset.path,
        recset.extra,
    )
