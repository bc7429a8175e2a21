"""Segment labels of a motion-capture file, from a CSV or a JSON file.

Two formats, found beside the recording (``walk.c3d`` has ``walk.segments.csv``
or ``walk.segments.json``) or given by path:

CSV
    one ``start,end,label`` row per segment, an optional header row
    ``start,end,label``; blank lines and lines starting with ``#`` are skipped,
    a label holding a comma is quoted (``"reach, left"``).
JSON
    the segments format of :mod:`probseg.recordings`:
    ``[{"start": 0, "end": 120, "label": "reach"}, ...]``.

Times are sample indices of the recording (its first frame is 0; for an AMC
file whose frames are numbered from 1, frame ``k`` is sample ``k - 1``), or,
with ``units="seconds"``, seconds from the first sample, turned into the
nearest sample (``round(t / dt)``: label times written by other tools are
rounded decimals, so the nearest sample is meant, not the one below). ``end``
is exclusive: in seconds, the last segment ends at the recording's duration
``T * dt``. The segments must tile the recording (the first starts at 0, each
where the previous ends, the last at ``T``), as
:func:`probseg.recording_set.check_segments` demands.
"""

from __future__ import annotations

import csv
import io
import json
import math
import numbers
from pathlib import Path

from probseg.recording_set import check_segments

__all__ = ["LABEL_SUFFIXES", "LABEL_UNITS", "find_labels", "read_labels"]

#: file-name endings of the label files looked for beside a recording
LABEL_SUFFIXES = (".segments.csv", ".segments.json")
LABEL_UNITS = ("samples", "seconds")


def find_labels(path) -> Path | None:
    """The label file beside the recording ``path``, or None when there is none.

    ``DIR/NAME.EXT`` is labelled by ``DIR/NAME.segments.csv`` or
    ``DIR/NAME.segments.json``; having both is an error (which one is meant?).
    """
    path = Path(path)
    stem = path.name[: -len(path.suffix)] if path.suffix else path.name
    found = [path.with_name(stem + s) for s in LABEL_SUFFIXES]
    found = [p for p in found if p.is_file()]
    if len(found) > 1:
        raise ValueError(
            f"{path}: two label files beside it, {found[0].name} and {found[1].name}; "
            "keep one or give the labels' path explicitly"
        )
    return found[0] if found else None


def _time(value, units: str, dt: float | None, where: str) -> int:
    if units == "samples":
        if isinstance(value, bool) or not isinstance(value, numbers.Integral):
            raise ValueError(f"{where} must be a whole sample index; got {value!r}")
        return int(value)
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise ValueError(f"{where} must be a finite number of seconds; got {value!r}")
    return int(round(float(value) / dt))


def _csv_entries(path: Path, text: str) -> list[tuple[int, list[str]]]:
    rows = []
    for no, row in enumerate(csv.reader(io.StringIO(text)), 1):
        cells = [c.strip() for c in row]
        if not any(cells) or cells[0].startswith("#"):
            continue
        if not rows and [c.lower() for c in cells] == ["start", "end", "label"]:
            continue  # the header row
        if len(cells) != 3:
            raise ValueError(
                f"{path}: line {no}: expected 3 values start,end,label; got {len(cells)}: {row}"
            )
        rows.append((no, cells))
    return rows


def _number(text: str, units: str):
    """A CSV cell as int (samples) or float (seconds); the text itself when it is neither."""
    try:
        return int(text) if units == "samples" else float(text)
    except ValueError:
        return text


def read_labels(path, n_steps: int, dt: float | None = None, units: str = "samples"):
    """Read the segments of one recording from a CSV or JSON label file.

    Parameters
    ----------
    path : str or Path
        ``.csv`` or ``.json`` (see the module docstring for both formats).
    n_steps : int
        The recording's number of samples ``T``: the segments must tile
        ``0..T``.
    dt : float, optional
        Seconds per sample; needed for ``units="seconds"``.
    units : {"samples", "seconds"}

    Returns
    -------
    list of (start, end, label)
        In samples, end exclusive, tiling the recording.

    Raises
    ------
    FileNotFoundError
        The file does not exist.
    ValueError
        A malformed file or segments that do not tile the recording; the
        message names the file (and the line of a bad CSV row).
    """
    path = Path(path)
    if units not in LABEL_UNITS:
        raise ValueError(f"label units must be one of {LABEL_UNITS}; got {units!r}")
    if units == "seconds" and dt is None:
        raise ValueError(f"{path}: label times in seconds need the recording's dt")
    if not path.is_file():
        raise FileNotFoundError(f"{path}: label file does not exist")
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError:
        raise ValueError(f"{path}: label file is not UTF-8 text") from None
    entries = []
    if path.suffix.lower() == ".json":
        try:
            items = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path}: not valid JSON: {exc}") from None
        if not isinstance(items, list) or not all(isinstance(e, dict) for e in items):
            raise ValueError(f"{path}: must hold a JSON list of {{start, end, label}} objects")
        for i, e in enumerate(items):
            missing = [k for k in ("start", "end", "label") if k not in e]
            if missing:
                raise ValueError(f"{path}: segment {i} lacks {missing}")
            entries.append((f"segment {i}", e["start"], e["end"], e["label"]))
    elif path.suffix.lower() == ".csv":
        for no, (start, end, label) in _csv_entries(path, text):
            entries.append((f"line {no}", _number(start, units), _number(end, units), label))
    else:
        raise ValueError(f"{path}: label files are .csv or .json; got {path.suffix!r}")
    if not entries:
        raise ValueError(f"{path}: holds no segments")
    segments = [
        (_time(s, units, dt, f"{path}: {w} start"), _time(e, units, dt, f"{path}: {w} end"), lab)
        for w, s, e, lab in entries
    ]
    try:
        return check_segments(segments, n_steps, str(path))
    except ValueError as exc:
        hint = ""
        if units == "seconds":
            hint = (
                f" (times in seconds were rounded to samples at dt = {dt:.6g} s; the "
                f"recording lasts {n_steps * dt:.6g} s = {n_steps} samples)"
            )
        raise ValueError(f"{exc}{hint}") from None
