"""C3D motion-capture files: marker positions, read with the ``c3d`` package.

A C3D file stores, for every frame at the point rate ``POINT:RATE``, the 3-D
position of every marker (``POINT:LABELS``) and a residual: a negative
residual marks the sample invalid (the marker was not seen). The ``c3d``
package reports such samples, and samples with non-finite coordinates, with
a residual of -1; :func:`read_c3d` turns every one of them into NaN, so a
gap stays visible (:mod:`probseg.gaps` decides later what to do with it).

Positions are returned in the file's units (``POINT:UNITS``, usually
``"mm"``), unscaled beyond the file's own ``POINT:SCALE``.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from .names import chosen_names

__all__ = ["read_c3d", "c3d_info", "AXES"]

#: the column suffixes of one marker
AXES = ("x", "y", "z")


def _open_error(path: Path, exc: Exception) -> ValueError:
    return ValueError(
        f"{path}: not a readable C3D file (corrupt, truncated or another format: "
        f"{type(exc).__name__}: {exc})"
    )


def _read_file(path) -> tuple[Path, bytes]:
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: C3D file does not exist")
    if path.is_dir():
        raise ValueError(f"{path}: is a folder, not a C3D file")
    raw = path.read_bytes()
    if len(raw) < 512:
        raise ValueError(
            f"{path}: not a readable C3D file ({len(raw)} bytes, shorter than the 512-byte header)"
        )
    return path, raw


def _reader(path: Path, raw: bytes):
    import io

    import c3d

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "no analog data" and similar notes
            return c3d.Reader(io.BytesIO(raw))
    except Exception as exc:  # the package raises many types on foreign bytes
        raise _open_error(path, exc) from None


def _labels(path: Path, reader) -> list[str]:
    """Every point label, ``POINT:LABELS`` then ``LABELS2``, ``LABELS3``... (over 255)."""
    labels: list[str] = []
    try:
        for key in ["POINT:LABELS"] + [f"POINT:LABELS{k}" for k in range(2, 100)]:
            param = reader.get(key)
            if param is None:
                if key != "POINT:LABELS":
                    break
                continue
            labels.extend(str(s).strip() for s in np.ravel(param.string_array))
    except Exception as exc:
        raise _open_error(path, exc) from None
    n = int(reader.point_used)
    if len(labels) < n:
        raise ValueError(
            f"{path}: the file has {n} points but only {len(labels)} POINT:LABELS; "
            "markers cannot be named"
        )
    return labels[:n]


def c3d_info(path) -> dict:
    """The header facts of a C3D file, without reading its frames.

    Returns
    -------
    dict
        ``{"rate": float (Hz), "labels": list of str, "units": str,
        "n_frames": int, "first_frame": int}``.
    """
    path, raw = _read_file(path)
    reader = _reader(path, raw)
    return _info(path, reader)


def _info(path: Path, reader) -> dict:
    try:
        rate = float(reader.point_rate)
        n_frames = int(reader.frame_count)
        first = int(reader.first_frame)
        units_param = reader.get("POINT:UNITS")
        units = units_param.string_value.strip() if units_param is not None else ""
    except Exception as exc:
        raise _open_error(path, exc) from None
    if not np.isfinite(rate) or rate <= 0:
        raise ValueError(f"{path}: the point rate (POINT:RATE) is {rate}, not a positive number")
    if n_frames < 1:
        raise ValueError(f"{path}: the C3D file holds no frames (frame count {n_frames})")
    return {
        "rate": rate,
        "labels": _labels(path, reader),
        "units": units,
        "n_frames": n_frames,
        "first_frame": first,
    }


def _select(path: Path, labels: list[str], markers) -> list[int]:
    """Indices of the chosen markers (all by default), with clear errors."""
    if markers is None:
        bad = sorted({s for s in labels if not s or labels.count(s) > 1})
        if bad:
            raise ValueError(
                f"{path}: the marker labels are not unique or some are empty ({bad!r}); "
                "choose the markers to read by name (markers=[...])"
            )
        return list(range(len(labels)))
    markers = chosen_names(markers, "markers", "marker")
    out = []
    for m in markers:
        hits = [i for i, s in enumerate(labels) if s == m]
        if not hits:  # "Subject:LASI" answers to "LASI"
            hits = [i for i, s in enumerate(labels) if ":" in s and s.rsplit(":", 1)[1] == m]
        if not hits:
            raise ValueError(
                f"{path}: no marker {m!r}; the file has {len(labels)} marker(s): {labels}"
            )
        if len(hits) > 1:
            raise ValueError(
                f"{path}: marker {m!r} is ambiguous: it matches {[labels[i] for i in hits]}"
            )
        out.append(hits[0])
    return out


def read_c3d(path, markers=None) -> tuple[np.ndarray, list[str], float]:
    """Read the 3-D positions of markers from a C3D file.

    Parameters
    ----------
    path : str or Path
    markers : list of str, optional
        The markers to read, by label, in this order (default: every marker
        of the file, in the file's order). A label ``Subject:NAME`` is also
        found by ``NAME`` when that is unambiguous.

    Returns
    -------
    data : ndarray of float64, shape (T, 3 * n_markers)
        ``x, y, z`` of every marker per frame, in the file's units. Samples
        the file marks invalid (residual < 0, which the ``c3d`` package also
        sets for non-finite coordinates) are NaN in all three columns.
    columns : list of str
        ``NAME_x, NAME_y, NAME_z`` per marker (``NAME`` as asked for).
    dt : float
        ``1 / POINT:RATE`` seconds.

    Raises
    ------
    FileNotFoundError
        The file does not exist.
    ValueError
        Not a readable C3D file, a truncated one (fewer frames than its
        header promises), a zero rate, or an unknown or ambiguous marker (the
        message names the file and lists the markers it has).
    """
    path, raw = _read_file(path)
    reader = _reader(path, raw)
    info = _info(path, reader)
    labels = info["labels"]
    idx = _select(path, labels, markers)
    names = [labels[i] for i in idx] if markers is None else list(markers)
    n = info["n_frames"]
    out = np.full((n, 3 * len(idx)), np.nan)
    got = 0
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # an early end is checked below
            for k, (_frame, points, _analog) in enumerate(reader.read_frames(copy=False)):
                if k >= n:
                    break
                sel = points[idx]
                xyz = sel[:, :3].astype(np.float64)
                xyz[sel[:, 3] < 0] = np.nan
                out[k] = xyz.reshape(-1)
                got = k + 1
    except Exception as exc:
        raise _open_error(path, exc) from None
    if got < n:
        raise ValueError(
            f"{path}: truncated C3D file: its header promises {n} frames, the data hold {got}"
        )
    columns = [f"{m}_{a}" for m in names for a in AXES]
    return out, columns, 1.0 / info["rate"]
