"""Atomic, pickle-free file helpers shared by every saved object of probseg.

Files are ``.npz`` archives holding plain numeric arrays plus one JSON
document stored as a ``uint8`` array under the key ``__meta__``. The JSON
carries a ``format`` tag and a ``schema_version`` that loaders check, so a
foreign or outdated file gives a clear error instead of wrong data.

Every writer of probseg goes through :func:`atomic_writer`: it creates the
missing parent folders, refuses a target that cannot be written (a folder, or
a path below a regular file) before anything is written, and replaces the
file atomically. Every ``.npz`` reader goes through :func:`read_npz`, whose
errors name the file: :class:`MissingFileError` for a missing file, and a
``ValueError`` saying the file is not a probseg file (corrupt or foreign) for
anything that is not a readable archive of plain arrays.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np

__all__ = [
    "MissingFileError",
    "atomic_writer",
    "atomic_write_bytes",
    "atomic_write_text",
    "check_writable",
    "save_npz",
    "load_npz",
    "read_npz",
    "write_npz",
]

META_KEY = "__meta__"

_ZIP_MAGIC = (b"PK\x03\x04", b"PK\x05\x06")
_NPY_MAGIC = b"\x93NUMPY"


class MissingFileError(FileNotFoundError, ValueError):
    """A file to load does not exist.

    A ``FileNotFoundError``; also a ``ValueError``, which the loaders raised
    for a missing file before, so existing handlers keep working.
    """


def _fsync_dir(directory: Path) -> None:
    """Flush a directory entry to disk (best effort; a no-op where unsupported)."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def check_writable(path) -> Path:
    """Check, without writing anything, that a file can be written at ``path``.

    The missing parent folders are allowed (:func:`atomic_writer` creates
    them); refused are a ``path`` that is a folder, a path below an existing
    regular file, and a path whose nearest existing folder is not writable.

    Returns
    -------
    Path
        ``path`` as a ``Path``.

    Raises
    ------
    IsADirectoryError, NotADirectoryError, PermissionError
        With a message that names ``path``.
    """
    path = Path(path)
    if path.is_dir():
        raise IsADirectoryError(
            errno.EISDIR, f"{path}: is a folder; give the name of a file to write"
        )
    ancestor = path.parent
    while not ancestor.exists() and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    if ancestor.exists() and not ancestor.is_dir():
        raise NotADirectoryError(
            errno.ENOTDIR, f"{path}: cannot write here, {ancestor} is a file, not a folder"
        )
    if ancestor.is_dir() and not os.access(ancestor, os.W_OK | os.X_OK):
        raise PermissionError(
            errno.EACCES, f"{path}: cannot write here, the folder {ancestor} is not writable"
        )
    return path


def _cannot_write(path: Path, exc: OSError) -> OSError:
    """The error of a failed write, naming the user's ``path`` (not a temporary file)."""
    reason = exc.strerror or str(exc)
    return OSError(exc.errno, f"{path}: cannot write the file ({reason})")


@contextlib.contextmanager
def atomic_writer(path) -> Iterator:
    """Open a binary file that replaces ``path`` atomically when the block ends.

    ``path`` is checked first (:func:`check_writable`) and its missing parent
    folders are created. The data go to a temporary file in the same folder,
    which is flushed, fsynced and renamed onto ``path`` with
    :func:`os.replace`. When the block raises, the temporary file is removed
    and ``path`` is left untouched.

    Raises
    ------
    OSError
        When ``path`` cannot be written; the message names ``path``.
    """
    path = check_writable(path)
    directory = path.parent
    try:
        mode = path.stat().st_mode & 0o777
    except OSError:
        mode = 0o644
    try:
        directory.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=directory)
    except OSError as exc:
        raise _cannot_write(path, exc) from None
    try:
        with os.fdopen(fd, "wb") as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    _fsync_dir(directory)


def atomic_write_bytes(path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (see :func:`atomic_writer`)."""
    with atomic_writer(path) as fh:
        fh.write(data)


def atomic_write_text(path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))


def write_npz(fh, arrays: dict[str, np.ndarray], compress: bool = False) -> None:
    """Write ``arrays`` into the open binary file ``fh`` as an ``.npz`` archive."""
    if compress:
        np.savez_compressed(fh, **arrays)
    else:
        np.savez(fh, **arrays)


def save_npz(path, arrays: dict[str, np.ndarray], meta: dict, compress: bool = False) -> None:
    """Save arrays and a JSON ``meta`` document atomically to ``path`` (.npz).

    ``meta`` must contain ``format`` and ``schema_version``.
    """
    if "format" not in meta or "schema_version" not in meta:
        raise ValueError("meta must contain 'format' and 'schema_version'")
    if META_KEY in arrays:
        raise ValueError(f"array name {META_KEY!r} is reserved")
    blob = np.frombuffer(json.dumps(meta, sort_keys=True).encode("utf-8"), dtype=np.uint8)
    payload = dict(arrays)
    payload[META_KEY] = blob
    with atomic_writer(path) as fh:
        write_npz(fh, payload, compress)


def _not_ours(path: Path, kind: str, reason: str) -> ValueError:
    return ValueError(f"{path}: not a {kind} (corrupt or foreign file: {reason})")


def read_npz(path, kind: str = "probseg file") -> dict[str, np.ndarray]:
    """Read every array of an ``.npz`` archive into memory, never unpickling.

    Parameters
    ----------
    path : str or Path
    kind : str
        What the file should be, for the messages (``"probseg file"``,
        ``"probseg SegmentationDataset"``).

    Returns
    -------
    dict of str to ndarray

    Raises
    ------
    MissingFileError
        The file does not exist.
    IsADirectoryError
        ``path`` is a folder.
    ValueError
        The file is not an ``.npz`` archive (empty, a single ``.npy`` array,
        other bytes), is damaged or truncated, or holds an entry that is not
        a plain array (pickled objects). The message names the file and says
        it is not a ``kind``.
    """
    path = Path(path)
    if not path.exists():
        raise MissingFileError(f"{path}: file does not exist")
    if path.is_dir():
        raise IsADirectoryError(errno.EISDIR, f"{path}: is a folder, not a {kind}")
    with open(path, "rb") as fh:
        head = fh.read(len(_NPY_MAGIC))
    if not head:
        raise _not_ours(path, kind, "the file is empty")
    if head.startswith(_NPY_MAGIC):
        raise _not_ours(path, kind, "it holds a single .npy array, not an .npz archive")
    if head[:4] not in _ZIP_MAGIC:
        raise _not_ours(path, kind, "it is not an .npz archive")
    try:
        npz = np.load(path, allow_pickle=False)
    except Exception as exc:  # every failure to open the archive: damaged or truncated
        raise _not_ours(
            path, kind, f"damaged or truncated archive: {type(exc).__name__}: {exc}"
        ) from None
    out = {}
    with npz:
        for key in npz.files:
            try:
                out[key] = npz[key]
            except ValueError:
                # numpy refuses object arrays (pickled data) and bad array headers
                raise _not_ours(
                    path, kind, f"entry {key!r} is not a plain array of numbers or text"
                ) from None
            except Exception as exc:  # CRC errors, truncated members, bad deflate data
                raise _not_ours(
                    path, kind, f"damaged or truncated archive: {type(exc).__name__}: {exc}"
                ) from None
    return out


def load_npz(path, expected_format: str, schema_version: int) -> tuple[dict[str, np.ndarray], dict]:
    """Load a file written by :func:`save_npz`, checking format and schema.

    Returns
    -------
    arrays : dict of str to ndarray
        Every array in the file (loaded into memory), without the metadata.
    meta : dict
        The JSON metadata.

    Raises
    ------
    MissingFileError
        The file does not exist (a ``FileNotFoundError``, and a
        ``ValueError``).
    ValueError
        The file is not a probseg file (not a valid archive, corrupt, no
        metadata), or of another format or schema version. Every message
        names the file.
    """
    path = Path(path)
    arrays = read_npz(path, "probseg file")
    if META_KEY not in arrays:
        raise ValueError(
            f"{path}: not a probseg file (no {META_KEY} entry); expected a {expected_format} file"
        )
    blob = arrays.pop(META_KEY)
    try:
        meta = json.loads(blob.tobytes().decode("utf-8"))
    except (ValueError, UnicodeDecodeError):
        raise ValueError(f"{path}: corrupt metadata (not UTF-8 JSON)") from None
    if not isinstance(meta, dict):
        raise ValueError(f"{path}: corrupt metadata (not a JSON object)")
    fmt = meta.get("format")
    if fmt != expected_format:
        raise ValueError(f"{path}: is a {fmt!r} file, expected {expected_format!r}")
    ver = meta.get("schema_version")
    if ver != schema_version:
        raise ValueError(
            f"{path}: schema version {ver} is not supported (this probseg reads "
            f"version {schema_version})"
        )
    return arrays, meta
