"""Channel-count-invariant features of *activity changes*, for a detector at the activity scale.

The ``"general"`` channels of :mod:`.general` describe the movement at each
step (speed, its dips, turns): what a detector of the ends of strokes needs.
Many recordings are cut where one activity gives way to another (a person
jogs, then squats), and a segment repeats strokes for as long as it lasts;
there every dip between two strokes looks like a boundary to those channels.
:func:`activity_features` describes instead how the recording *before* a
step differs from the recording *after* it, over windows of several seconds,
so that a network reads a change of activity directly, whatever the number
of columns, their order, units or scale:

* ``z``: the columns standardised as in :func:`.inputs.standardised_columns`
  (``D'`` of them); ``v``: their velocity after a Gaussian smoothing of
  :data:`SMOOTH_S`; ``s = |v| / sqrt(D')``, the speed;
* two channels of the level of activity: ``log`` of the running mean of ``s``
  over 0.5 s and over 2 s;
* for every half-window ``W`` of :data:`WINDOWS_S`, three two-sided
  contrasts of the ``W`` seconds before and after the step:

  - posture: ``|mean z (before) - mean z (after)| / sqrt(D')``;
  - activity: ``|mean log s (before) - mean log s (after)|``;
  - which columns move: ``|m_b - m_a| / (|m_b| + |m_a|)`` with ``m`` the mean
    of ``|v|`` per column over the window (0 when neither moves);

* the periodicity score of :func:`~.inputs.periodicity` over all velocity
  columns (a repeated stroke against a single reach).

The windows are clamped at the ends of the recording (a shorter window on
the side that runs out). The channels are computed at the recording's own
rate, where a fast oscillation is still resolved, and then brought to the
model's rate by :func:`probseg.segmenters.base.resample` (they are smooth
over the smallest window).
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter1d

from ...signal import resample
from .inputs import PERIODIC_LAGS_S, PERIODIC_WINDOW_S, periodicity, standardised_input

__all__ = [
    "ACTIVITY_CHANNELS",
    "FINEST_DT",
    "SMOOTH_S",
    "WINDOWS_S",
    "activity_at_rate",
    "activity_features",
]

#: half-windows (seconds) of the two-sided contrasts
WINDOWS_S = (0.5, 1.0, 2.0, 4.0)
#: sigma (seconds) of the Gaussian smoothing before the velocity
SMOOTH_S = 0.05
#: channels of :func:`activity_features`, whatever the number of columns
ACTIVITY_CHANNELS = 2 + 3 * len(WINDOWS_S) + 1


def _window_means(c: np.ndarray, w: int):
    """Means over the ``w`` steps before and after every step, from cumulative sums ``c``.

    ``c`` has a leading zero row (shape (T + 1, ...)); the windows are clamped
    at the ends (at least one step each).
    """
    t = len(c) - 1
    idx = np.arange(t)
    lo = np.maximum(idx - w, 0)
    hi = np.minimum(idx + w, t)
    before_n = np.maximum(idx - lo, 1)
    after_n = np.maximum(hi - idx, 1)
    # at step 0 there is no "before": use the first step itself
    b_lo = np.where(idx - lo > 0, lo, 0)
    b_hi = np.where(idx - lo > 0, idx, 1)
    shape = (-1,) + (1,) * (c.ndim - 1)
    before = (c[b_hi] - c[b_lo]) / before_n.reshape(shape)
    after = (c[hi] - c[idx]) / after_n.reshape(shape)
    return before, after


def _cumsum0(a: np.ndarray) -> np.ndarray:
    return np.concatenate([np.zeros((1, *a.shape[1:])), np.cumsum(a, axis=0)])


def activity_features(x: np.ndarray, dt: float, window: int | None = None) -> np.ndarray:
    """The :data:`ACTIVITY_CHANNELS` channels of one trajectory (module docstring).

    Parameters
    ----------
    x : ndarray, shape (T, D)
        Any ``D >= 1`` columns, any units.
    dt : float
        Sampling period (seconds), or 1 when ``window`` is given.
    window : int, optional
        Samples standing for 0.5 s when the data have no rate.

    Returns
    -------
    ndarray, shape (T, ACTIVITY_CHANNELS), float32
    """
    z, per_s = standardised_input(x, dt, window)
    t, d = z.shape
    sigma = max(SMOOTH_S * per_s, 0.5)
    zs = gaussian_filter1d(z, sigma, axis=0, mode="nearest") if t > 1 else z
    v = np.gradient(zs, axis=0) * per_s if t > 1 else np.zeros_like(z)
    av = np.abs(v)
    speed = np.linalg.norm(v, axis=1) / np.sqrt(d)
    log_s = np.log(speed + 1e-3)
    channels = []
    c_s = _cumsum0(speed)
    for w_s in (0.5, 2.0):
        w = max(1, int(round(w_s * per_s / 2)))
        before, after = _window_means(c_s, w)
        channels.append(np.log(0.5 * (before + after) + 1e-3))
    c_z, c_log, c_av = _cumsum0(z), _cumsum0(log_s), _cumsum0(av)
    for w_s in WINDOWS_S:
        w = max(1, int(round(w_s * per_s)))
        zb, za = _window_means(c_z, w)
        channels.append(np.linalg.norm(zb - za, axis=1) / np.sqrt(d))
        lb, la = _window_means(c_log, w)
        channels.append(np.abs(lb - la))
        mb, ma = _window_means(c_av, w)
        den = np.linalg.norm(mb, axis=1) + np.linalg.norm(ma, axis=1)
        channels.append(np.where(den > 1e-9, np.linalg.norm(mb - ma, axis=1) / (den + 1e-12), 0.0))
    lags = (PERIODIC_LAGS_S[0] * per_s, PERIODIC_LAGS_S[1] * per_s)
    per = periodicity(v, max(3, int(round(PERIODIC_WINDOW_S * per_s))), lags)
    channels.append(per[:, 0])
    return np.stack(channels, axis=1).astype(np.float32)


#: the finest period the channels are computed at (a faster recording is
#: resampled to it first: an oscillation of the body is far slower)
FINEST_DT = 0.02


def activity_at_rate(x: np.ndarray, dt: float | None, model_dt: float | None, window=None):
    """:func:`activity_features` of ``x`` (period ``dt``) on the model's grid (period ``model_dt``).

    The channels are computed at ``dt`` (or at :data:`FINEST_DT` when ``dt``
    is finer) and interpolated onto the samples that
    :func:`probseg.signal.resample` from ``dt`` to ``model_dt`` would give,
    so that the output has the same length as the resampled trajectory.
    Without a rate (``dt`` or ``model_dt`` None) the channels are those of
    ``x`` itself, with ``window`` samples standing for 0.5 s.
    """
    x = np.asarray(x, dtype=np.float64)
    if dt is None or model_dt is None:
        return activity_features(x, 1.0, window=window or 25)
    n_out = int(np.floor((len(x) - 1) * dt / model_dt + 1e-9)) + 1
    fine = dt
    if dt < FINEST_DT and not np.isclose(dt, FINEST_DT):
        x = resample(x, dt, FINEST_DT)
        fine = FINEST_DT
    f = activity_features(x, fine)
    if np.isclose(fine, model_dt) and len(f) == n_out:
        return f
    src = np.arange(len(f)) * fine
    dst = np.arange(n_out) * model_dt
    return np.stack([np.interp(dst, src, f[:, j]) for j in range(f.shape[1])], axis=1).astype(
        np.float32
    )
