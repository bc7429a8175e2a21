"""The ``.npz`` file format of :class:`~probseg.data.SegmentationDataset`.

A data set file is an uncompressed (or, on request, deflated) ``.npz``
archive that holds no pickled object, so that it loads with
``np.load(path, allow_pickle=False)``:

===================  ==========================================================
key                  content
===================  ==========================================================
``format``           0-d unicode array ``"probseg.SegmentationDataset"``
``schema_version``   0-d int64 array (:data:`SCHEMA_VERSION`)
``header``           uint8 array: UTF-8 JSON with ``view_names``,
                     ``dof_names``, ``dt``, ``meta``, ``label_vocab``, ``names``
``offsets``          ``(n + 1,)`` int64 task row offsets
``view_<k>``         ``(sum T_i, D)`` float buffer of the k-th view of
                     ``header["view_names"]``
``boundaries``       ``(sum n_b_i,)`` int64, all tasks' boundaries concatenated
``boundary_offsets`` ``(n + 1,)`` int64 offsets into ``boundaries``
``label_codes``      ``(sum (n_b_i + 1),)`` int32 codes into ``label_vocab``
``label_offsets``    ``(n + 1,)`` int64 offsets into ``label_codes``
===================  ==========================================================

:func:`write_dataset` encodes a data set's parts and writes them atomically;
:func:`read_dataset` reads a file, checks the tag, the schema version and the
layout, and returns the parts as the keyword arguments of the
``SegmentationDataset`` constructor, which validates the content.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import numpy as np

from probseg._io import atomic_writer, read_npz, write_npz

__all__ = ["SCHEMA_VERSION", "FORMAT_TAG", "write_dataset", "read_dataset"]

#: Version of the ``.npz`` layout written by :func:`write_dataset`.
SCHEMA_VERSION = 1
#: Format tag stored in every dataset file.
FORMAT_TAG = "probseg.SegmentationDataset"

_KIND = "probseg SegmentationDataset"


def write_dataset(
    path,
    views: Mapping[str, np.ndarray],
    offsets: np.ndarray,
    boundaries: np.ndarray,
    boundary_offsets: np.ndarray,
    labels: Sequence[Sequence[str]],
    dof_names: Mapping[str, Sequence[str]],
    dt: float | None,
    meta: dict,
    names: Sequence[str] | None,
    compress: bool = False,
) -> Path:
    """Write a data set's parts to ``path`` atomically (parent folders are created).

    Parameters
    ----------
    path : str or Path
        Used as given (no suffix is added).
    views : dict of str to ndarray, each of shape (sum T_i, D_view)
    offsets : ndarray of int64, shape (n + 1,)
    boundaries : ndarray of int64, shape (sum n_b_i,)
        All tasks' boundaries concatenated.
    boundary_offsets : ndarray of int64, shape (n + 1,)
    labels : list of list of str
        ``n_b_i + 1`` labels per task.
    dof_names, dt, meta, names
        As stored by the data set (plain JSON types).
    compress : bool
        Deflate the archive.

    Returns
    -------
    Path
    """
    path = Path(path)
    vocab: dict[str, int] = {}
    codes = np.fromiter(
        (vocab.setdefault(s, len(vocab)) for lab in labels for s in lab),
        dtype=np.int32,
    )
    label_offsets = boundary_offsets + np.arange(len(offsets), dtype=np.int64)
    view_names = list(views)
    header = {
        "view_names": view_names,
        "dof_names": dof_names,
        "dt": dt,
        "meta": meta,
        "label_vocab": list(vocab),
        "names": names,
    }
    arrays = {
        "format": np.array(FORMAT_TAG),
        "schema_version": np.array(SCHEMA_VERSION, dtype=np.int64),
        "header": np.frombuffer(
            json.dumps(header, allow_nan=False).encode("utf-8"), dtype=np.uint8
        ),
        "offsets": offsets,
        "boundaries": boundaries,
        "boundary_offsets": boundary_offsets,
        "label_codes": codes,
        "label_offsets": label_offsets,
    }
    for k, v in enumerate(view_names):
        arrays[f"view_{k}"] = views[v]
    with atomic_writer(path) as fh:
        write_npz(fh, arrays, compress)
    return path


def read_dataset(path, factory: Callable | None = None):
    """Read a data set file written by :func:`write_dataset`.

    Parameters
    ----------
    path : str or Path
    factory : callable, optional
        Called with the parts as keyword arguments (the
        ``SegmentationDataset`` class); its ``ValueError``, ``KeyError`` and
        ``TypeError`` are reported as invalid content of ``path``.

    Returns
    -------
    dict or the factory's result
        Without ``factory``: ``views``, ``offsets``, ``boundaries`` (one
        array per task), ``labels``, ``dof_names``, ``dt``, ``meta`` and
        ``names``, the keyword arguments of the ``SegmentationDataset``
        constructor.

    Raises
    ------
    FileNotFoundError
        When ``path`` does not exist (:class:`probseg._io.MissingFileError`).
    ValueError
        When the file is not a probseg data set (not an ``.npz`` archive,
        corrupt, truncated, a wrong or missing format tag), has another
        schema version, or its content is inconsistent. Every message names
        the path.
    """
    path = Path(path)
    raw = read_npz(path, _KIND)
    if "format" not in raw:
        raise ValueError(f"{path} is not a {_KIND} (no format tag)")
    tag = raw["format"]
    if tag.dtype.kind != "U" or tag.shape != () or str(tag) != FORMAT_TAG:
        raise ValueError(f"{path} is not a {_KIND} (format tag {tag!r}, expected {FORMAT_TAG!r})")
    try:
        version = int(raw["schema_version"])
    except (KeyError, TypeError, ValueError):
        raise ValueError(f"{path}: missing or invalid schema_version") from None
    if version != SCHEMA_VERSION:
        raise ValueError(
            f"{path} has schema version {version}; this probseg reads schema version "
            f"{SCHEMA_VERSION}"
        )
    try:
        parts = _decode(raw)
        return parts if factory is None else factory(**parts)
    except (KeyError, ValueError, TypeError) as exc:
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        raise ValueError(f"{path}: invalid SegmentationDataset content: {msg}") from None


def _decode(raw: dict) -> dict:
    required = [
        "header",
        "offsets",
        "boundaries",
        "boundary_offsets",
        "label_codes",
        "label_offsets",
    ]
    missing = [k for k in required if k not in raw]
    if missing:
        raise ValueError(f"missing arrays {missing}")
    hdr_arr = raw["header"]
    if hdr_arr.dtype != np.uint8 or hdr_arr.ndim != 1:
        raise ValueError("header must be a 1-D uint8 array of UTF-8 JSON")
    header = json.loads(hdr_arr.tobytes().decode("utf-8"))
    if not isinstance(header, dict):
        raise ValueError("header must be a JSON object")
    for k in ("view_names", "dof_names", "dt", "meta", "label_vocab", "names"):
        if k not in header:
            raise ValueError(f"header lacks {k!r}")
    view_names = header["view_names"]
    if not isinstance(view_names, list) or not view_names:
        raise ValueError("header view_names must be a non-empty list")
    views = {}
    for k, v in enumerate(view_names):
        key = f"view_{k}"
        if key not in raw:
            raise ValueError(f"missing array {key!r} of view {v!r}")
        views[v] = raw[key]
    offsets = raw["offsets"]
    n = int(offsets.size) - 1
    b_flat, b_off = raw["boundaries"], raw["boundary_offsets"]
    codes, l_off = raw["label_codes"], raw["label_offsets"]
    for name, arr in (("boundaries", b_flat), ("label_codes", codes)):
        if arr.ndim != 1 or not np.issubdtype(arr.dtype, np.integer):
            raise ValueError(f"{name} must be a 1-D integer array")
    for name, arr, total in (
        ("boundary_offsets", b_off, b_flat.size),
        ("label_offsets", l_off, codes.size),
    ):
        if (
            arr.shape != (n + 1,)
            or not np.issubdtype(arr.dtype, np.integer)
            or arr[0] != 0
            or arr[-1] != total
            or np.any(np.diff(arr) < 0)
        ):
            raise ValueError(f"{name} must be {n + 1} non-decreasing offsets from 0 to {total}")
    vocab = header["label_vocab"]
    if not isinstance(vocab, list) or not all(isinstance(s, str) for s in vocab):
        raise ValueError("label_vocab must be a list of strings")
    if codes.size and (codes.min() < 0 or codes.max() >= len(vocab)):
        raise ValueError("label_codes out of range of label_vocab")
    vocab_arr = np.array(vocab, dtype=object)
    return {
        "views": views,
        "offsets": offsets,
        "boundaries": [b_flat[b_off[i] : b_off[i + 1]] for i in range(n)],
        "labels": [vocab_arr[codes[l_off[i] : l_off[i + 1]]].tolist() for i in range(n)],
        "dof_names": header["dof_names"],
        "dt": header["dt"],
        "meta": header["meta"],
        "names": header["names"],
    }
