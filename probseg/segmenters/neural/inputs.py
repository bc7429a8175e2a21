"""Input features of the neural detector: kinematics, speed channels, periodicity, signals.

Every trajectory enters the network as per-step channels computed from its
``P`` position columns, the first ones, and any extra signals after them (a
measured force, a gripper opening). The positions are Cartesian x y z
(``P = POSITION_COLUMNS = 3``) or, for joint data, any number of joint
angles read as they are (no forward kinematics); :func:`position_columns_of`
resolves the detector's ``position_columns`` setting:

* ``"kinematic"``: position relative to the mean, velocity, acceleration
  (``P`` channels each), speed (one: the norm of the velocity over the
  ``P`` columns);
* ``"speed"``: those and three channels that expose the speed whatever its
  scale (relative to the trajectory's 95th percentile, its log, a running
  mean);
* ``"motion"``: the ``"speed"`` channels without the position;
* ``"periodic"``: the ``"speed"`` channels and :func:`periodicity`, a local
  autocorrelation score of the velocity (over all ``P`` velocity columns)
  that tells a repeated stroke or circle from a single reach.

:data:`FEATURE_SETS` counts the channels for ``P = 3``; :func:`n_features`
for any ``P``: ``3P + 1`` (kinematic), ``3P + 4`` (speed), ``2P + 4``
(motion), ``3P + 6`` (periodic), plus two per extra signal.

Each extra signal adds its value and its rate of change, or, with
``signals="norm"``, each 3-vector its norm and the norm's rate of change.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "FEATURE_SETS",
    "NOISE_FLOOR",
    "PERIODIC_LAGS_S",
    "PERIODIC_WINDOW_S",
    "POSITION_COLUMNS",
    "SIGNAL_MODES",
    "features",
    "n_features",
    "periodicity",
    "position_columns_of",
    "standardised_columns",
    "standardised_input",
]


#: channels of every feature set for the three position columns alone
#: (``"general"`` and ``"activity"``: the channel-count-invariant sets of
#: :mod:`.general` and :mod:`.activity`, 13 and 15 channels
#: for any number of columns, computed by :func:`.general.features`)
FEATURE_SETS = {
    "kinematic": 10,
    "speed": 13,
    "motion": 10,
    "periodic": 15,
    "general": 13,
    "activity": 15,
}
#: the first columns of a Cartesian trajectory are its x y z positions; any
#: further columns are extra signals (a force, a gripper opening), see
#: :func:`features` and :func:`position_columns_of`
POSITION_COLUMNS = 3
#: channels per position column of every feature set (the rest are one each)
_PER_POSITION = {"kinematic": 3, "speed": 3, "motion": 2, "periodic": 3}


def position_columns_of(setting, n_columns: int, space: str = "cartesian") -> int:
    """How many leading columns of data in ``space`` the neural detector reads as positions.

    Parameters
    ----------
    setting : "auto", None or int
        ``"auto"``: :data:`POSITION_COLUMNS` (x y z, then extra signals) for
        Cartesian data; every column for joint data (joint angles of a
        person or a robot, read as they are: no forward kinematics). None:
        every column. An integer ``P >= 1``: the first ``P`` columns, the
        rest extra signals.
    n_columns : int
        Columns of the data.
    space : {"cartesian", "joint"}

    Raises
    ------
    ValueError
        An unknown setting, or data with fewer columns than the setting
        reads as positions (the message names both).
    """
    n = int(n_columns)
    bad = f"position_columns must be 'auto', None or a positive integer; got {setting!r}"
    if isinstance(setting, str) and setting != "auto":
        raise ValueError(bad)
    if setting is None or (setting == "auto" and space != "cartesian"):
        if n < 1:
            raise ValueError("the data have no columns; at least one position is needed")
        return n
    if setting == "auto":
        if n < POSITION_COLUMNS:
            raise ValueError(
                f"NeuralSegmenter reads Cartesian positions ({POSITION_COLUMNS} columns, then "
                f"optional extra signals such as a force) with position_columns='auto' on "
                f"{space} data (and on the arrays given to fit); the data have {n} column(s). "
                f"For data that are not x y z (joint angles) give position_columns=None "
                f"(every column a position) or their number"
            )
        return POSITION_COLUMNS
    if isinstance(setting, bool) or not isinstance(setting, (int, np.integer)) or setting < 1:
        raise ValueError(bad)
    if n < int(setting):
        raise ValueError(
            f"position_columns={int(setting)} reads the first {int(setting)} columns as "
            f"positions; the data have {n} column(s)"
        )
    return int(setting)


#: a column's scale is at least this many times its estimated sensor noise (the
#: velocity of noise of deviation ``s`` is about ``0.7 s / dt``, 35 s per second at
#: 0.02 s: the floor keeps a still, noisy column's below 0.4 spreads per second)
NOISE_FLOOR = 100.0


def standardised_input(x, dt: float, window: int | None = None):
    """``(z, per_s)``: :func:`standardised_columns` of a checked ``(T, D)`` trajectory
    and its steps per second (``window`` samples standing for 0.5 s when given)."""
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] < 1:
        raise ValueError(f"x must have shape (T, D) with D >= 1; got {x.shape}")
    per_s = 1.0 / dt if window is None else window / 0.5
    return standardised_columns(x), per_s


def standardised_columns(x: np.ndarray) -> np.ndarray:
    """The non-constant columns of ``x``, each minus its mean over its floored scale.

    The scale is the larger of the column's standard deviation and
    :data:`NOISE_FLOOR` times its noise, the median absolute third difference
    over ``0.6745 sqrt(20)`` (white noise of deviation ``s`` has third
    differences of deviation ``sqrt(20) s``; a smooth movement has small ones). Columns
    whose spread is within rounding of their magnitude are left out; at least
    one (zero) column is returned.
    """
    x = np.asarray(x, dtype=np.float64)
    xc = x - x.mean(axis=0, keepdims=True)
    std = xc.std(axis=0)
    if len(x) > 3:
        # white noise of deviation s gives third differences of deviation sqrt(20) s;
        # the median leaves out the few steps where the movement itself bends
        noise = np.median(np.abs(np.diff(x, 3, axis=0)), axis=0) / (0.6745 * np.sqrt(20.0))
    else:
        noise = np.zeros(x.shape[1])
    still = std <= 1e-9 * (np.abs(x).max(axis=0) + 1e-300)
    scale = np.maximum(std, NOISE_FLOOR * noise)
    keep = ~still
    if not keep.any():
        return np.zeros((len(x), 1))
    return xc[:, keep] / scale[keep]


#: ``"periodic"`` features: window and lags of the local autocorrelation (seconds)
PERIODIC_WINDOW_S = 4.0
PERIODIC_LAGS_S = (0.3, 3.0)


def _moving_mean(a: np.ndarray, w: int) -> np.ndarray:
    """Running mean of ``a`` over ``w`` samples, the ends padded with the edge values."""
    if w <= 1 or len(a) < 2:
        return a
    c = np.cumsum(np.pad(a, (w // 2 + 1, w - 1 - w // 2), mode="edge"))
    return (c[w:] - c[:-w])[: len(a)] / w


def periodicity(v: np.ndarray, window: int, lags: tuple[int, int], stride: int = 1) -> np.ndarray:
    """How much the movement around every step repeats itself, and at what lag.

    ``r_l(t)`` is the normalised correlation of the velocity with itself ``l``
    steps later, over the pairs whose midpoint lies within ``window`` steps
    centred on ``t``. A repeated stroke or circle correlates at its period
    ``l`` and anti-correlates at half of it, which a single reach (its
    velocity keeps one direction) never does, so the score is ``max_l
    min(r_l, -r_{l/2})`` over ``l`` in ``lags``: near 1 inside an
    oscillation, at most 0 in a reach or a rest.

    Parameters
    ----------
    v : ndarray, shape (T, D)
        Velocity.
    window : int
        Steps of the centred window.
    lags : (int, int)
        Smallest and largest period tried, in steps.
    stride : int
        Evaluate the score exactly at every ``stride``-th step (and the last
        one) and interpolate linearly in between (the best period: the one of
        the nearest evaluated step). The score is a mean over ``window``
        steps, so a stride well below the window changes it little and cuts
        the cost by about ``stride``.

    Returns
    -------
    ndarray, shape (T, 2)
        The score and the best period over ``lags[1]`` (0 where no lag fits).
    """
    t = len(v)
    lo, hi = max(2, int(lags[0])), max(2, int(lags[1]))
    out = np.zeros((t, 2))
    if t < lo + 2:
        return out
    if int(stride) != stride or stride < 1:
        raise ValueError(f"stride must be a positive integer; got {stride}")
    grid = np.arange(0, t, int(stride))
    if grid[-1] != t - 1:
        grid = np.append(grid, t - 1)
    cols = [np.ascontiguousarray(v[:, j]) for j in range(v.shape[1])]
    ce = np.concatenate([[0.0], np.cumsum((v * v).sum(axis=1))])
    half_w = window // 2
    regular = int(stride) == 1

    def at(a, off):
        """``a[clip(grid + off, 0, len(a) - 1)]``, by slices on the unit grid."""
        if not regular:
            return a[np.clip(grid + off, 0, len(a) - 1)]
        out = np.empty(t)
        i0 = min(max(-off, 0), t)
        i1 = min(max(len(a) - off, i0), t)
        out[:i0] = a[0]
        out[i0:i1] = a[i0 + off : i1 + off]
        out[i1:] = a[-1]
        return out

    def corr(lag):
        n = t - lag
        prod = cols[0][:n] * cols[0][lag:]
        for c in cols[1:]:
            prod += c[:n] * c[lag:]
        cp = np.empty(n + 1)
        cp[0] = 0.0
        np.cumsum(prod, out=cp[1:])
        # pairs (tau, tau + lag) with midpoint tau + lag / 2 in [t - w/2, t + w/2]:
        # tau from clip(g - b, 0, n) to clip(g + a, 0, n), a + b = 2 half_w + 1 > 0
        a, b = half_w - lag // 2 + 1, half_w + lag // 2
        r = at(cp, a)
        r -= at(cp, -b)
        e0, e1 = ce[: n + 1], ce[lag:]
        den = at(e0, a)
        den -= at(e0, -b)
        den *= at(e1, a) - at(e1, -b)
        np.sqrt(np.maximum(den, 1e-300, out=den), out=den)
        r /= den
        # the window holds at least one pair where -a < g < n + b
        if regular:
            r[: max(0, min(t, 1 - a))] = 0.0
            r[max(0, n + b) :] = 0.0
        else:
            r[(grid <= -a) | (grid >= n + b)] = 0.0
        r[~(den > 1e-150)] = 0.0
        return r

    cache: dict[int, np.ndarray] = {}
    best = np.full(len(grid), -np.inf)
    arg = np.zeros(len(grid))
    for lag in range(lo, min(hi, t - 2) + 1):
        half = max(1, lag // 2)
        for q in (lag, half):
            if q not in cache:
                cache[q] = corr(q)
        score = np.negative(cache[half])
        np.minimum(cache[lag], score, out=score)
        better = score > best
        np.copyto(best, score, where=better)
        np.copyto(arg, lag, where=better)
    found = np.isfinite(best)
    best = np.where(found, best, 0.0)
    arg = np.where(found, arg / hi, 0.0)
    if len(grid) == t:
        out[:, 0], out[:, 1] = best, arg
        return out
    steps = np.arange(t)
    out[:, 0] = np.interp(steps, grid, best)
    nearest = np.clip(np.searchsorted(grid, steps - int(stride) / 2.0), 0, len(grid) - 1)
    out[:, 1] = arg[nearest]
    return out


#: how :func:`features` reads the columns after the positions
SIGNAL_MODES = ("components", "norm")


def features(
    x: np.ndarray,
    dt: float,
    kind: str = "kinematic",
    window: int | None = None,
    signals: str = "components",
    positions: int = POSITION_COLUMNS,
) -> np.ndarray:
    """Per-step features of one trajectory.

    Parameters
    ----------
    x : ndarray, shape (T, P + E)
        ``P = positions`` position columns (Cartesian x y z, or joint
        angles), then ``E >= 0`` extra signals (a measured force, a gripper
        opening), read as ``signals`` says.
    dt : float
    kind : {"kinematic", "speed", "motion", "periodic"}
        ``"kinematic"``: position minus its mean (P), velocity (P),
        acceleration (P), speed (1, the norm of the velocity). ``"speed"`` adds three channels that
        expose the speed whatever its scale: the speed divided by the
        trajectory's 95th-percentile speed, the log of that ratio (floored
        at 1e-3) and its running mean over ``window`` samples (default
        0.5 s), which stays high through an oscillation and drops in a rest.
        ``"motion"``: the ``"speed"`` channels without the position, so the
        input does not change when the workspace moves. ``"periodic"``: the
        ``"speed"`` channels and the two of :func:`periodicity` (window
        ``PERIODIC_WINDOW_S``, periods ``PERIODIC_LAGS_S``), which tell a
        repeated stroke or circle from a single reach.
    window : int, optional
        Samples of the running mean (``"speed"`` and ``"motion"``).
    signals : {"components", "norm"}
        ``"components"``: every extra column adds two channels, its value and
        its rate of change, after the position features. ``"norm"``: the
        extra columns are 3-vectors (a force, a torque; ``E`` a multiple of
        3), and each adds the norm and the norm's rate of change. The norm
        does not change when the vector turns, as when the same tool presses
        on a tilted surface, just as the speed does not when the workspace
        turns.
    positions : int
        ``P``, the leading columns that are positions (default 3, x y z).

    Returns
    -------
    ndarray, shape (T, n_features(kind, E, signals, P)), float32
    """
    if kind not in _PER_POSITION:
        raise ValueError(
            f"features must be one of {tuple(_PER_POSITION)} here; got {kind!r}"
            + (" (computed by .general.features)" if kind in ("general", "activity") else "")
        )
    p = _checked_positions(positions)
    x = np.asarray(x)
    if x.ndim != 2 or x.shape[1] < p:
        what = "Cartesian positions first" if p == POSITION_COLUMNS else "positions first"
        raise ValueError(f"x must have shape (T, {p} + n_extra): {what}; got {x.shape}")
    x, extra = x[:, :p], x[:, p:]
    extra = _signal_values(extra, signals)
    pos = x - x.mean(axis=0, keepdims=True)
    vel = np.gradient(x, dt, axis=0) if len(x) > 1 else np.zeros_like(x)
    acc = np.gradient(vel, dt, axis=0) if len(x) > 1 else np.zeros_like(x)
    speed = np.linalg.norm(vel, axis=1, keepdims=True)
    parts = [pos, vel, acc, speed] if kind != "motion" else [vel, acc, speed]
    if kind in ("speed", "motion", "periodic"):
        top = float(np.percentile(speed, 95)) if len(speed) else 0.0
        rel = speed / top if top > 0 else np.zeros_like(speed)
        w = int(window) if window is not None else max(1, int(round(0.5 / dt)))
        parts += [rel, np.log(np.maximum(rel, 1e-3)), _moving_mean(rel[:, 0], w)[:, None]]
    if kind == "periodic":
        # window and lags in seconds; steps when ``window`` is given (no dt)
        per_s = 1.0 / dt if window is None else w / 0.5
        lags = (PERIODIC_LAGS_S[0] * per_s, PERIODIC_LAGS_S[1] * per_s)
        parts.append(periodicity(vel, max(3, int(round(PERIODIC_WINDOW_S * per_s))), lags))
    if extra.shape[1]:
        rate = np.gradient(extra, dt, axis=0) if len(x) > 1 else np.zeros_like(extra)
        parts += [extra, rate]
    return np.concatenate(parts, axis=1).astype(np.float32)


def _signal_values(extra: np.ndarray, signals: str) -> np.ndarray:
    """The extra columns as :func:`features` reads them (see ``signals`` there)."""
    if signals not in SIGNAL_MODES:
        raise ValueError(f"signals must be one of {SIGNAL_MODES}; got {signals!r}")
    if signals == "components" or extra.shape[1] == 0:
        return extra
    if extra.shape[1] % 3:
        raise ValueError(
            f'signals="norm" reads the columns after the positions as 3-vectors; there are '
            f"{extra.shape[1]}, not a multiple of 3"
        )
    return np.linalg.norm(extra.reshape(len(extra), -1, 3), axis=2)


def _checked_positions(positions) -> int:
    """``positions`` as a positive int (ValueError otherwise)."""
    if isinstance(positions, bool) or not isinstance(positions, (int, np.integer)) or positions < 1:
        raise ValueError(f"positions must be a positive integer; got {positions!r}")
    return int(positions)


def n_features(
    kind: str, n_extra: int = 0, signals: str = "components", positions: int = POSITION_COLUMNS
) -> int:
    """Channels of :func:`features` for ``positions`` position columns and ``n_extra``
    signals beside them: ``FEATURE_SETS[kind]`` for three positions, and
    ``3P + 1``, ``3P + 4``, ``2P + 4``, ``3P + 6`` for ``P`` (kinematic, speed,
    motion, periodic), plus two per signal (per 3-vector with ``"norm"``)."""
    if kind not in _PER_POSITION:
        raise ValueError(
            f"features must be one of {tuple(_PER_POSITION)} here; got {kind!r}"
            + (" (computed by .general.features)" if kind in ("general", "activity") else "")
        )
    if signals not in SIGNAL_MODES:
        raise ValueError(f"signals must be one of {SIGNAL_MODES}; got {signals!r}")
    p = _checked_positions(positions)
    n = int(n_extra) if signals == "components" else int(n_extra) // 3
    return FEATURE_SETS[kind] + _PER_POSITION[kind] * (p - POSITION_COLUMNS) + 2 * n
