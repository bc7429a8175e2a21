"""Channel-count-invariant input features and the pretrained general detector's file.

A boundary detector that is to segment recordings it was never trained on,
of any number of channels in any units, cannot read the columns one by one.
:func:`general_features` turns a trajectory of ``D`` columns, whatever ``D``,
their order, units or scale, into :data:`GENERAL_CHANNELS` channels:

* every column is standardised by its own spread, floored at
  :data:`NOISE_FLOOR` times its sensor noise (estimated from third
  differences), so that a still, noisy column is not blown up to unit
  spread, and an exactly constant column drops out;
* from the standardised velocity ``v`` (``D'`` columns that are not
  constant): the log of the speed ``|v| / sqrt(D')`` (standard deviations
  per second) and the speed itself; the speed relative to
  its 95th percentile, the log of that ratio, its running mean over 0.5 s and,
  as the local activity, over 2 s; the speed relative to its running maximum
  over 1 s (dips between two strokes that join with continuous velocity);
  the acceleration norm relative to its 95th percentile and its log; two
  direction-change scores, ``(1 - cos) / 2`` of the angle between the
  velocity ``l`` steps before and after every step (``l`` of 0.1 and 0.3 s);
  and the periodicity score and best period of :func:`~.inputs.periodicity`
  over all velocity columns.

Permuting the columns, scaling one, adding a constant one or repeating the
whole set gives the same channels (up to floating-point rounding), so one
network serves 1 to 20 channels. :func:`features` and :func:`n_features`
extend :func:`.inputs.features` and :func:`.inputs.n_features` with this set,
``"general"`` (the detector's ``features="general"``).

The detector trained on :func:`probseg.corpus.general_corpus` with these
features ships with the package (``pretrained/general.npz``, written by
``python -m benchmarks.pretrain``); :func:`pretrained_path` finds it with
:mod:`importlib.resources`, and :meth:`NeuralSegmenter.pretrained` loads it.
"""

from __future__ import annotations

from importlib import resources

import numpy as np
from scipy.ndimage import maximum_filter1d

from . import inputs
from .activity import activity_features
from .inputs import (
    NOISE_FLOOR,
    PERIODIC_LAGS_S,
    PERIODIC_WINDOW_S,
    periodicity,
    standardised_input,
)

__all__ = [
    "GENERAL_CHANNELS",
    "NOISE_FLOOR",
    "PRETRAINED",
    "features",
    "general_features",
    "n_features",
    "pretrained_path",
    "warm_start_state",
]

#: channels of :func:`general_features`, whatever the number of columns
GENERAL_CHANNELS = 13
#: shipped pretrained detectors: name -> file inside the package
PRETRAINED = {"general": "general.npz", "activity": "activity.npz"}
#: direction-change lags (seconds)
_TURN_LAGS_S = (0.1, 0.3)


def _running_mean(a: np.ndarray, w: int) -> np.ndarray:
    """Centred running mean over ``w`` samples, the ends padded with the edge values."""
    if w <= 1 or len(a) < 2:
        return a
    c = np.cumsum(np.pad(a, (w // 2 + 1, w - 1 - w // 2), mode="edge"))
    return (c[w:] - c[:-w])[: len(a)] / w


def _relative(a: np.ndarray) -> np.ndarray:
    """``a`` over its 95th percentile (zeros when that is 0)."""
    top = float(np.percentile(a, 95)) if len(a) else 0.0
    return a / top if top > 0 else np.zeros_like(a)


def _turn(v: np.ndarray, lag: int, floor: float) -> np.ndarray:
    """``(1 - cos) / 2`` of the angle between ``v[t - lag]`` and ``v[t + lag]`` (edges clamped).

    ``floor`` is added to the product of the norms, so that at rest (both
    velocities near zero) the score tends to 1/2, neither straight nor turning.
    """
    t = len(v)
    idx = np.arange(t)
    a = v[np.clip(idx - lag, 0, t - 1)]
    b = v[np.clip(idx + lag, 0, t - 1)]
    na, nb = np.linalg.norm(a, axis=1), np.linalg.norm(b, axis=1)
    cos = (a * b).sum(axis=1) / (na * nb + floor)
    return 0.5 * (1.0 - cos)


def general_features(x: np.ndarray, dt: float, window: int | None = None) -> np.ndarray:
    """The :data:`GENERAL_CHANNELS` channel-count-invariant channels of one trajectory.

    Parameters
    ----------
    x : ndarray, shape (T, D)
        Any ``D >= 1`` columns (positions, joint angles, signals), any units.
    dt : float
        Sampling period (seconds), or 1 when ``window`` is given.
    window : int, optional
        Samples standing for 0.5 s when the data have no rate (then every
        duration is read in samples: 0.5 s = ``window`` steps).

    Returns
    -------
    ndarray, shape (T, GENERAL_CHANNELS), float32
        See the module docstring for the channels, in that order.
    """
    z, per_s = standardised_input(x, dt, window)
    t, d = z.shape
    v = np.gradient(z, dt, axis=0) if t > 1 else np.zeros_like(z)
    a = np.gradient(v, dt, axis=0) if t > 1 else np.zeros_like(z)
    speed = np.linalg.norm(v, axis=1) / np.sqrt(d)
    acc = np.linalg.norm(a, axis=1) / np.sqrt(d)
    rel, rel_acc = _relative(speed), _relative(acc)
    top = float(np.percentile(speed, 95)) if t else 0.0
    floor = (0.05 * top) ** 2 * d + 1e-12
    w_half = max(1, int(round(0.5 * per_s)))
    local_max = maximum_filter1d(rel, size=max(1, int(round(1.0 * per_s))), mode="nearest")
    lags = (PERIODIC_LAGS_S[0] * per_s, PERIODIC_LAGS_S[1] * per_s)
    per = periodicity(v, max(3, int(round(PERIODIC_WINDOW_S * per_s))), lags)
    channels = [
        np.log(np.maximum(speed, 1e-3)),
        np.minimum(speed, 1e3),
        rel,
        np.log(np.maximum(rel, 1e-3)),
        _running_mean(rel, w_half),
        _running_mean(rel, 4 * w_half),
        rel / np.maximum(local_max, 1e-3),
        rel_acc,
        np.log(np.maximum(rel_acc, 1e-3)),
        *(_turn(v, max(1, int(round(s * per_s))), floor) for s in _TURN_LAGS_S),
        per[:, 0],
        per[:, 1],
    ]
    return np.stack(channels, axis=1).astype(np.float32)


def features(x, dt, kind="kinematic", window=None, signals="components", positions=3):
    """:func:`.inputs.features`, and with ``kind="general"`` :func:`general_features`
    or ``kind="activity"`` :func:`.activity.activity_features` (which read every
    column alike: ``signals`` and ``positions`` do not apply)."""
    if kind == "general":
        return general_features(x, dt, window)
    if kind == "activity":
        return activity_features(x, dt, window)
    return inputs.features(x, dt, kind, window, signals, positions)


def n_features(kind, n_extra=0, signals="components", positions=3) -> int:
    """:func:`.inputs.n_features`, and :data:`GENERAL_CHANNELS` for ``"general"``."""
    if kind == "general":
        return GENERAL_CHANNELS
    if kind == "activity":
        return inputs.FEATURE_SETS["activity"]
    return inputs.n_features(kind, n_extra, signals, positions)


def pretrained_path(name: str = "general"):
    """The shipped model file of the pretrained detector ``name`` (a Traversable).

    Raises
    ------
    ValueError
        ``name`` is not one of :data:`PRETRAINED`, or its file is missing from
        the installation.
    """
    if name not in PRETRAINED:
        raise ValueError(f"no pretrained detector {name!r}; shipped: {sorted(PRETRAINED)}")
    path = resources.files(__package__).joinpath("pretrained", PRETRAINED[name])
    if not path.is_file():
        raise ValueError(
            f"the pretrained detector {name!r} is missing from this installation ({path}); "
            "write it with python -m benchmarks.pretrain"
        )
    return path


def warm_start_state(seg) -> dict | None:
    """What a fit with ``warm_start=True`` starts from: ``seg``'s network and inputs.

    None when ``warm_start`` is off or ``seg`` has no network yet (a fresh
    fit). Otherwise the network itself (trained further in place), the
    feature standardisation and the classes (a network without a label head
    stays one: labels given to the fit are then not learned).
    """
    if not getattr(seg, "warm_start", False) or getattr(seg, "net_", None) is None:
        return None
    if getattr(seg, "members_", None):
        raise ValueError("warm_start continues one network; this model is an ensemble")
    return {
        "net": seg.net_,
        "feat_mean_": seg.feat_mean_,
        "feat_std_": seg.feat_std_,
        "classes_": list(seg.classes_),
        "features_": seg.features_,
    }
