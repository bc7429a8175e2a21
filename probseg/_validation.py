"""Input checks shared by every public function of probseg.

Each check raises ``ValueError`` (``KeyError`` for unknown names) with a
message that names the argument and states what was expected, so that bad
input never turns into silently wrong output.
"""

from __future__ import annotations

import json
import math
import numbers
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

__all__ = [
    "as_trajectory",
    "as_trajectory_list",
    "as_boundaries",
    "check_finite",
    "seconds_to_samples",
    "as_rng",
    "n_steps_per_trajectory",
    "check_dt",
    "default_labels",
    "normalise_meta",
]


def check_finite(array: np.ndarray, name: str) -> np.ndarray:
    """Raise ``ValueError`` when ``array`` holds NaN or infinite values."""
    if not np.all(np.isfinite(array)):
        bad = np.argwhere(~np.isfinite(array))
        first = tuple(int(i) for i in bad[0])
        raise ValueError(
            f"{name} must hold finite values only; found {len(bad)} NaN/inf "
            f"entries, the first at index {first}"
        )
    return array


def as_trajectory(
    x,
    name: str = "trajectory",
    n_dofs: int | None = None,
    min_steps: int = 1,
    dtype=np.float64,
) -> np.ndarray:
    """Validate one trajectory and return it as a ``(T, D)`` float array.

    Parameters
    ----------
    x : array-like, shape (T, D)
        The trajectory. A 1-D array is rejected (ambiguous between one DoF
        and one step).
    name : str
        The argument's name, used in error messages.
    n_dofs : int, optional
        Required number of DoFs ``D``.
    min_steps : int
        Required minimum number of steps ``T``.
    """
    try:
        arr = np.asarray(x, dtype=dtype)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a numeric array of shape (T, D): {exc}") from None
    if arr.ndim != 2:
        raise ValueError(
            f"{name} must have shape (T, D) (2 dimensions); got {arr.ndim} dimension(s) "
            f"with shape {arr.shape}"
        )
    if n_dofs is not None and arr.shape[1] != n_dofs:
        raise ValueError(f"{name} must have {n_dofs} DoFs (columns); got {arr.shape[1]}")
    if arr.shape[0] < min_steps:
        raise ValueError(f"{name} must have at least {min_steps} steps; got {arr.shape[0]}")
    check_finite(arr, name)
    return arr


def as_trajectory_list(
    X,
    name: str = "X",
    n_dofs: int | None = None,
    min_steps: int = 1,
    dtype=np.float64,
) -> list[np.ndarray]:
    """Validate a list of ``(T_i, D)`` trajectories sharing one DoF count."""
    if isinstance(X, np.ndarray) and X.ndim == 2:
        raise ValueError(
            f"{name} must be a list of (T, D) arrays; got one 2-D array (wrap it in a list)"
        )
    if not isinstance(X, Sequence | np.ndarray):
        raise ValueError(f"{name} must be a list of (T, D) arrays; got {type(X).__name__}")
    if len(X) == 0:
        raise ValueError(f"{name} must hold at least one trajectory; got an empty list")
    out = [
        as_trajectory(x, f"{name}[{i}]", n_dofs=n_dofs, min_steps=min_steps, dtype=dtype)
        for i, x in enumerate(X)
    ]
    d = out[0].shape[1]
    for i, x in enumerate(out):
        if x.shape[1] != d:
            raise ValueError(
                f"{name}: all trajectories must have the same number of DoFs; "
                f"{name}[0] has {d}, {name}[{i}] has {x.shape[1]}"
            )
    return out


def as_boundaries(b, n_steps: int, name: str = "boundaries") -> np.ndarray:
    """Validate interior boundaries ``0 < b < T``: sorted, unique integers.

    Returns an ``int64`` array of shape ``(n_boundaries,)``.
    """
    arr = np.asarray(b)
    if arr.size == 0:
        return np.zeros(0, dtype=np.int64)
    if arr.ndim != 1:
        raise ValueError(f"{name} must be a 1-D array of indices; got shape {arr.shape}")
    if not np.issubdtype(arr.dtype, np.integer):
        if not np.issubdtype(arr.dtype, np.floating) or not np.all(arr == np.round(arr)):
            raise ValueError(f"{name} must hold integer sample indices; got dtype {arr.dtype}")
    arr = arr.astype(np.int64)
    if np.any(np.diff(arr) <= 0):
        raise ValueError(f"{name} must be sorted and unique; got {arr.tolist()}")
    if arr[0] <= 0 or arr[-1] >= n_steps:
        raise ValueError(f"{name} must be interior indices 0 < b < T={n_steps}; got {arr.tolist()}")
    return arr


def seconds_to_samples(seconds: float, dt: float | None, name: str = "setting") -> int:
    """Convert a duration in seconds to samples: ``floor(seconds / dt + 1e-9)``."""
    if dt is None:
        raise ValueError(
            f"{name} is given in seconds but the data have no dt; give it in samples instead"
        )
    if not np.isfinite(dt) or dt <= 0:
        raise ValueError(f"dt must be a positive finite number of seconds; got {dt}")
    return int(np.floor(seconds / dt + 1e-9))


def as_rng(seed) -> np.random.Generator:
    """Return a ``numpy.random.Generator`` from a seed, a Generator or None."""
    if isinstance(seed, np.random.Generator):
        return seed
    return np.random.default_rng(seed)


def n_steps_per_trajectory(n_steps, n_traj: int) -> np.ndarray | None:
    """Trajectory lengths as ``(n_traj,)`` int64: one int for all, one per trajectory, or None."""
    if n_steps is None:
        return None
    if np.ndim(n_steps) == 0:
        if isinstance(n_steps, bool | np.bool_) or not isinstance(n_steps, numbers.Integral):
            raise ValueError(f"n_steps must be an int or one int per trajectory; got {n_steps!r}")
        return np.full(n_traj, int(n_steps), dtype=np.int64)
    arr = np.asarray(n_steps)
    if arr.ndim != 1 or len(arr) != n_traj or not np.issubdtype(arr.dtype, np.integer):
        raise ValueError(
            f"n_steps must be an int or one int per trajectory ({n_traj}); got {n_steps!r}"
        )
    return arr.astype(np.int64)


def _json_default(obj):
    """Turn numpy scalars and arrays into plain JSON types."""
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"object of type {type(obj).__name__} is not JSON serialisable")


def normalise_meta(meta, name: str = "meta") -> dict:
    """Return ``meta`` as plain JSON types (a deep copy), or raise ``ValueError``."""
    if meta is None:
        return {}
    if not isinstance(meta, Mapping):
        raise ValueError(f"{name} must be a dict; got {type(meta).__name__}")
    try:
        text = json.dumps(dict(meta), default=_json_default, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be JSON-serialisable (finite numbers only): {exc}") from None
    return json.loads(text)


def check_dt(dt, name: str = "dt") -> float | None:
    """Validate a sampling period: ``None`` (samples) or a positive finite float."""
    if dt is None:
        return None
    if isinstance(dt, bool):
        raise ValueError(f"{name} must be a positive number of seconds or None; got {dt!r}")
    try:
        value = float(dt)
    except (TypeError, ValueError):
        raise ValueError(
            f"{name} must be a positive number of seconds or None; got {dt!r}"
        ) from None
    if not math.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a positive finite number of seconds or None; got {dt!r}")
    return value


def default_labels(n_boundaries: int) -> list[str]:
    """Labels ``"s0", "s1", ...`` for ``n_boundaries + 1`` segments of unknown primitives."""
    return [f"s{i}" for i in range(n_boundaries + 1)]
