"""Labelled recordings: the folder format, read and written.

A folder of long recordings with labelled segments::

    recordings/
      meta.json             {"dt": 0.01, "space": "cartesian", "dof_names": ["x", "y", "z"],
                             "robot": null, "source": "...", "licence": "...",
                             "recordings": {"run_01": {"dt": 0.0102, "group": "subject1"}}}
      run_01.csv            header row of DoF names, one row per sample
      run_01.segments.json  [{"start": 0, "end": 224, "label": "reach"}, ...]

Rules enforced by :func:`load_recordings` (and by :class:`Recording`):

- ``meta.json`` must give ``dt`` (seconds, or ``null``: times in samples),
  ``space`` and ``dof_names``; ``robot``, ``source``, ``licence`` and
  ``recordings`` are optional, other keys are kept in ``RecordingSet.extra``.
- ``recordings`` maps a recording's name (its file stem) to ``{"dt": ...,
  "group": ...}``: the ``dt`` overrides the folder's for that recording, the
  ``group`` names its cross-validation group. Other keys are refused.
- Every ``NAME.csv`` has a header row that equals ``dof_names`` and one row
  of finite numbers per sample, and a ``NAME.segments.json`` beside it.
- Segments are ``[start, end)`` (end exclusive), sorted, and **tile the whole
  recording without gaps or overlaps**: the first starts at 0, each starts
  where the previous ends, the last ends at ``T``. Gaps are refused because
  every sample must belong to a segment for the boundaries (the segment
  starts other than 0) and the labels (one per segment) to follow the
  conventions of :class:`~probseg.data.SegmentationDataset`. Two adjacent
  segments may carry the same label; their shared start still counts as a
  boundary.

The in-memory types :class:`Recording` and :class:`RecordingSet` (and
:func:`segments_from_boundaries`, :func:`resample_recordings`) live in
:mod:`probseg.recording_set` and are importable from here.
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from probseg._io import atomic_writer, check_writable
from probseg._validation import check_dt
from probseg.recording_set import (
    Recording,
    RecordingSet,
    check_segments,
    resample_recordings,
    segments_from_boundaries,
)

__all__ = [
    "Recording",
    "RecordingSet",
    "load_recordings",
    "save_recordings",
    "read_segments",
    "write_segments",
    "segments_from_boundaries",
    "resample_recordings",
]

META_FILE = "meta.json"
SEGMENTS_SUFFIX = ".segments.json"
_KNOWN_META = ("dt", "space", "dof_names", "robot", "source", "licence", "recordings")
_RECORDING_KEYS = ("dt", "group")


class _Unset:
    def __repr__(self) -> str:
        return "<unset>"


_UNSET = _Unset()


# --------------------------------------------------------------------------- #
# segments files
# --------------------------------------------------------------------------- #
def read_segments(path, n_steps: int | None = None) -> list[tuple[int, int, str]]:
    """Read a ``NAME.segments.json`` file.

    Parameters
    ----------
    path : str or Path
    n_steps : int, optional
        Length of the recording; when given, the segments must end there.

    Returns
    -------
    list of (start, end, label)
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"segments file {path} does not exist")
    try:
        entries = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: not valid JSON: {exc}") from None
    if not isinstance(entries, list):
        raise ValueError(f"{path}: must hold a JSON list of {{start, end, label}} objects")
    for i, e in enumerate(entries):
        if not isinstance(e, dict):
            raise ValueError(f"{path}: segment {i} must be an object {{start, end, label}}")
    return check_segments(entries, n_steps, str(path))


def _segments_json(segments: list[tuple[int, int, str]]) -> bytes:
    items = [
        json.dumps({"start": s, "end": e, "label": lab}, ensure_ascii=False)
        for s, e, lab in segments
    ]
    return ("[\n" + ",\n".join(f"  {it}" for it in items) + "\n]\n").encode("utf-8")


def _segments_path(path) -> Path:
    path = Path(path)
    if path.name.endswith(SEGMENTS_SUFFIX):
        return path
    if path.suffix == ".csv":
        path = path.with_suffix("")
    return path.with_name(path.name + SEGMENTS_SUFFIX)


def write_segments(path, boundaries, labels=None, n_steps: int | None = None) -> Path:
    """Write a ``NAME.segments.json`` file atomically.

    Parameters
    ----------
    path : str or Path
        The segments file, or the recording's stem or CSV (``run_01`` or
        ``run_01.csv`` become ``run_01.segments.json``). Missing parent
        folders are created.
    boundaries : array-like of int, shape (n_boundaries,)
        Interior boundaries ``0 < b < n_steps``.
    labels : list of str, optional
        ``n_boundaries + 1`` labels; default ``"s0", "s1", ...`` (segment
        numbers: the primitives are unknown).
    n_steps : int, optional
        Length of the recording (the last segment's end). When omitted, the
        data rows of the sibling ``NAME.csv`` are counted; without that file
        it is an error.

    Returns
    -------
    Path
        The file written.
    """
    target = _segments_path(path)
    if n_steps is None:
        csv_path = target.with_name(target.name[: -len(SEGMENTS_SUFFIX)] + ".csv")
        if not csv_path.exists():
            raise ValueError(
                f"write_segments needs n_steps (the recording's length): no {csv_path} to count"
            )
        with open(csv_path, encoding="utf-8") as fh:
            n_steps = sum(1 for line in fh if line.strip()) - 1
    segments = segments_from_boundaries(boundaries, n_steps, labels)
    with atomic_writer(target) as fh:
        fh.write(_segments_json(segments))
    return target


# --------------------------------------------------------------------------- #
# reading
# --------------------------------------------------------------------------- #
def _read_csv(path: Path, dof_names: list[str], policy=None, dt=None) -> np.ndarray:
    """Read one recording CSV, checking its header against ``dof_names``."""
    text = path.read_text(encoding="utf-8")
    lines = text.splitlines()
    if not lines or not lines[0].strip():
        raise ValueError(f"{path}: empty file (expected a header row of DoF names)")
    header = [h.strip() for h in next(csv.reader([lines[0]]))]
    if header != dof_names:
        raise ValueError(
            f"{path}: header has {len(header)} column(s) {header} but meta.json dof_names "
            f"has {len(dof_names)}: {dof_names}"
        )
    body = "\n".join(lines[1:])
    if not body.strip():
        raise ValueError(f"{path}: no samples below the header")
    try:
        data = np.loadtxt(io.StringIO(body), delimiter=",", dtype=np.float64, ndmin=2)
    except ValueError as exc:
        raise ValueError(
            f"{path}: could not read the samples (rows counted from the first sample "
            f"below the header): {exc}"
        ) from None
    if data.shape[1] != len(dof_names):
        raise ValueError(
            f"{path}: rows have {data.shape[1]} values but the header names "
            f"{len(dof_names)} columns"
        )
    if policy is not None and policy.mode != "raise":
        return policy.apply(data, dt=dt, name=str(path), columns=dof_names)
    bad = ~np.isfinite(data)
    if bad.any():
        r, c = (int(v) for v in np.argwhere(bad)[0])
        raise ValueError(
            f"{path}: non-finite value {data[r, c]} (NaN/inf) at sample {r} "
            f"(line {r + 2} of the file), column {dof_names[c]!r}; "
            f"{int(bad.any(axis=1).sum())} row(s) affected; load with nan='interpolate' "
            "to fill short gaps (probseg.gaps)"
        )
    return data


def load_recordings(path, nan: str = "raise", max_gap=None, max_gap_s=None) -> RecordingSet:
    """Read a folder of labelled recordings.

    Parameters
    ----------
    path : str or Path
        The folder (it holds ``meta.json``).
    nan, max_gap, max_gap_s
        The missing-samples policy (:mod:`probseg.gaps`): ``"raise"`` (the
        default) refuses a CSV holding NaN/inf; ``"interpolate"`` fills gaps
        up to ``max_gap`` samples or ``max_gap_s`` seconds (default
        :data:`probseg.gaps.DEFAULT_MAX_GAP_S`) and refuses longer ones.

    Returns
    -------
    RecordingSet
        Recordings in file-name order; each ``Recording.dt`` is the
        effective one (the override from ``meta.json`` else the folder's).

    Raises
    ------
    FileNotFoundError
        When ``path`` does not exist.
    ValueError
        When it is not a labelled-recordings folder (no ``meta.json``), or
        ``meta.json``, a CSV or a segments file breaks the format; the
        message names the file (and for bad values the row).
    """
    from .gaps import NanPolicy

    policy = NanPolicy(nan, max_gap, max_gap_s)
    folder = Path(path)
    if not folder.exists():
        raise FileNotFoundError(f"labelled-recordings folder {folder} does not exist")
    if not folder.is_dir():
        raise ValueError(f"{folder} is not a labelled-recordings folder: it is not a directory")
    meta_path = folder / META_FILE
    if not meta_path.is_file():
        raise ValueError(f"{folder} is not a labelled-recordings folder: it has no {META_FILE}")
    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{meta_path}: not valid JSON: {exc}") from None
    if not isinstance(meta, dict):
        raise ValueError(f"{meta_path}: must hold a JSON object")
    for key in ("dt", "space", "dof_names"):
        if key not in meta:
            raise ValueError(
                f"{meta_path}: lacks {key!r} (dt: seconds per sample or null for samples; "
                "space: e.g. 'cartesian'; dof_names: one name per CSV column)"
            )
    try:
        folder_dt = check_dt(meta["dt"], "dt")
    except ValueError as exc:
        raise ValueError(f"{meta_path}: {exc}") from None
    dof_names = meta["dof_names"]
    if (
        not isinstance(dof_names, list)
        or not dof_names
        or not all(isinstance(s, str) and s for s in dof_names)
    ):
        raise ValueError(f"{meta_path}: dof_names must be a non-empty list of strings")
    per = meta.get("recordings") or {}
    if not isinstance(per, dict):
        raise ValueError(f"{meta_path}: 'recordings' must be an object keyed by recording name")

    csv_files = sorted(p for p in folder.glob("*.csv") if p.is_file())
    if not csv_files:
        raise ValueError(f"{folder}: holds no recordings (no .csv files)")
    stems = {p.stem for p in csv_files}
    for seg in sorted(folder.glob("*" + SEGMENTS_SUFFIX)):
        stem = seg.name[: -len(SEGMENTS_SUFFIX)]
        if stem not in stems:
            raise ValueError(f"{seg}: segments file without a recording {stem}.csv")
    unknown = sorted(set(per) - stems)
    if unknown:
        raise ValueError(f"{meta_path}: 'recordings' names recordings without a CSV: {unknown}")

    recordings = []
    for csv_path in csv_files:
        name = csv_path.stem
        entry = per.get(name) or {}
        if not isinstance(entry, dict):
            raise ValueError(f"{meta_path}: recordings[{name!r}] must be an object")
        extra_keys = sorted(set(entry) - set(_RECORDING_KEYS))
        if extra_keys:
            raise ValueError(
                f"{meta_path}: recordings[{name!r}] has unknown keys {extra_keys} "
                f"(known: {list(_RECORDING_KEYS)})"
            )
        try:
            dt = check_dt(entry["dt"], f"recordings[{name!r}].dt") if "dt" in entry else folder_dt
        except ValueError as exc:
            raise ValueError(f"{meta_path}: {exc}") from None
        group = entry.get("group")
        if group is not None and (not isinstance(group, str) or not group):
            raise ValueError(f"{meta_path}: recordings[{name!r}].group must be a non-empty string")
        data = _read_csv(csv_path, dof_names, policy, dt)
        seg_path = folder / (name + SEGMENTS_SUFFIX)
        if not seg_path.is_file():
            raise ValueError(
                f"{csv_path}: labels missing: no segments file {seg_path.name} beside it"
            )
        segments = read_segments(seg_path, data.shape[0])
        recordings.append(Recording(name, data, segments, dt, group))

    def _opt_str(key):
        v = meta.get(key)
        if v is not None and not isinstance(v, str):
            raise ValueError(f"{meta_path}: {key!r} must be a string or null")
        return v

    space = meta["space"]
    if not isinstance(space, str) or not space:
        raise ValueError(f"{meta_path}: space must be a non-empty string")
    return RecordingSet(
        recordings,
        folder_dt,
        space,
        dof_names,
        _opt_str("robot"),
        _opt_str("source"),
        _opt_str("licence"),
        folder,
        {k: v for k, v in meta.items() if k not in _KNOWN_META},
    )


# --------------------------------------------------------------------------- #
# writing
# --------------------------------------------------------------------------- #
def _csv_bytes(data: np.ndarray, dof_names: list[str]) -> bytes:
    lines = [",".join(dof_names)]
    lines.extend(",".join(repr(v) for v in row) for row in data.tolist())
    return ("\n".join(lines) + "\n").encode("utf-8")


def save_recordings(
    path,
    recordings: RecordingSet | Sequence[Recording],
    *,
    dt=_UNSET,
    space: str | None = None,
    dof_names: Sequence[str] | None = None,
    robot: str | None = None,
    source: str | None = None,
    licence: str | None = None,
    overwrite: bool = False,
) -> Path:
    """Write recordings as a labelled-recordings folder.

    Every file is written atomically (temporary file, fsync, rename), the
    CSVs and segments files first and ``meta.json`` last; the folder as a
    whole is not replaced atomically.

    Parameters
    ----------
    path : str or Path
        The folder; created (with its missing parents) when absent.
    recordings : RecordingSet or list of Recording
        A set supplies the defaults of the folder's fields below.
    dt : float or None, optional
        The folder's ``dt`` (``None``: samples). Default: the set's; for a
        list, the recordings' common ``dt`` (an error when they differ).
        A recording whose ``dt`` differs from it gets a per-recording entry.
    space : str, optional
        Default: the set's, else ``"cartesian"``.
    dof_names : list of str, optional
        Column names; default: the set's. Required for a list of recordings.
        Names may not contain commas, quotes or line breaks.
    robot, source, licence : str, optional
        Default: the set's.
    overwrite : bool
        Allow writing into a folder that already has a ``meta.json``.
        Recording files in it that are not part of the new set are never
        deleted: they make it an error (the folder would not load back).

    Returns
    -------
    Path
        The folder.
    """
    folder = Path(path)
    if isinstance(recordings, RecordingSet):
        rs = recordings
        kwargs = {
            "dt": rs.dt if dt is _UNSET else dt,
            "space": space or rs.space,
            "dof_names": list(dof_names) if dof_names is not None else rs.dof_names,
            "robot": robot if robot is not None else rs.robot,
            "source": source if source is not None else rs.source,
            "licence": licence if licence is not None else rs.licence,
            "extra": rs.extra,
        }
        recs = rs.recordings
    else:
        recs = list(recordings)
        if dof_names is None:
            raise ValueError("save_recordings needs dof_names for a list of recordings")
        if dt is _UNSET:
            dts = {r.dt for r in recs}
            if len(dts) > 1:
                raise ValueError(
                    f"the recordings have different dt {sorted(dts, key=str)}; give the folder's dt"
                )
            dt = dts.pop() if dts else None
        kwargs = {
            "dt": dt,
            "space": space or "cartesian",
            "dof_names": list(dof_names),
            "robot": robot,
            "source": source,
            "licence": licence,
            "extra": {},
        }
    rs = RecordingSet(recs, **kwargs)  # validates everything
    for n in rs.dof_names:
        if any(c in n for c in ',"\r\n'):
            raise ValueError(f"DoF name {n!r} may not contain commas, quotes or line breaks")

    if folder.exists() and not folder.is_dir():
        raise ValueError(f"{folder} exists and is not a directory")
    if (folder / META_FILE).exists():
        if not overwrite:
            raise ValueError(
                f"{folder} already holds a {META_FILE}; pass overwrite=True to write over it"
            )
        keep = set(rs.names)
        stale = sorted(
            p.name
            for p in list(folder.glob("*.csv")) + list(folder.glob("*" + SEGMENTS_SUFFIX))
            if (p.stem if p.suffix == ".csv" else p.name[: -len(SEGMENTS_SUFFIX)]) not in keep
        )
        if stale:
            raise ValueError(
                f"{folder} holds recording files that are not in the new set: {stale}; "
                "remove them first (they would be loaded back)"
            )
    # refused at once when the folder cannot be written (it lies below a regular
    # file, for instance); the writes below create it and its missing parents
    check_writable(folder / META_FILE)

    per = {}
    for r in rs.recordings:
        entry = {}
        r_dt = rs.dt_of(r)
        if (r_dt is None) != (rs.dt is None) or (r_dt is not None and r_dt != rs.dt):
            entry["dt"] = r_dt
        if r.group is not None:
            entry["group"] = r.group
        if entry:
            per[r.name] = entry
        with atomic_writer(folder / f"{r.name}.csv") as fh:
            fh.write(_csv_bytes(r.data, rs.dof_names))
        with atomic_writer(folder / f"{r.name}{SEGMENTS_SUFFIX}") as fh:
            fh.write(_segments_json(r.segments))

    meta = {
        "dt": rs.dt,
        "space": rs.space,
        "dof_names": rs.dof_names,
        "robot": rs.robot,
        "source": rs.source,
        "licence": rs.licence,
    }
    if per:
        meta["recordings"] = per
    for k, v in rs.extra.items():
        if k not in meta and k != "recordings":
            meta[k] = v
    text = json.dumps(meta, indent=1, ensure_ascii=False, allow_nan=False) + "\n"
    with atomic_writer(folder / META_FILE) as fh:
        fh.write(text.encode("utf-8"))
    return folder
