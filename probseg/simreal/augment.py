"""Random variants of labelled trajectories: time warp, speed, amplitude, rotation, tilt,
offset and sensor noise, with the boundaries carried along.

Rotation and tilt are spatial transforms of Cartesian positions (the same
movement in a turned workspace, on a tilted surface). For data in another
space, such as a person's joint angles, they would make a different movement
(turning two joint angles into each other is no movement anybody makes):
:func:`augment` never applies them unless ``space`` is ``"cartesian"``, and
:meth:`AugmentConfig.for_space` gives the defaults of a space, with the
offset in that space's units.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..library import SPACES

__all__ = ["RELATIVE_OFFSET", "SPATIAL_SPACES", "AugmentConfig", "augment"]

#: spaces whose position columns :func:`augment` may rotate and tilt
SPATIAL_SPACES = ("cartesian",)

#: :meth:`AugmentConfig.for_space` outside Cartesian space: the standard
#: deviation of the offset is this fraction of every column's spread in the
#: recordings (0.02 m, the Cartesian default, means nothing in degrees or in
#: standardised units); a small shift of the posture, not tuned on any result
RELATIVE_OFFSET = 0.1


@dataclass
class AugmentConfig:
    """Random changes applied to a labelled trajectory (see :func:`augment`).

    Attributes
    ----------
    warp : float
        Strength of the smooth time warp: the log of the local playback rate
        is a smooth random curve with this standard deviation.
    speed : (float, float)
        Global playback-speed factor, drawn log-uniformly (``> 1`` shortens).
    amplitude : (float, float)
        Scale of each axis about the trajectory's mean, drawn uniformly.
    rotation_deg : float
        Rotation about the last axis (the vertical of x y z), uniform in
        ``±rotation_deg``; only for three or more axes, and for Cartesian
        positions only (see :func:`augment`, ``space``).
    tilt_deg : float
        Rotation about a random horizontal axis, uniform in ``±tilt_deg``:
        the same movement on a tilted surface (three Cartesian axes only).
    offset : float or ndarray
        Standard deviation of a constant shift of every position column
        (data units), one for all columns or one per column.
    noise : float or ndarray
        Standard deviation of white noise added to every sample (data
        units), one for all columns or one per column.
    """

    warp: float = 0.15
    speed: tuple[float, float] = (0.8, 1.25)
    amplitude: tuple[float, float] = (0.85, 1.15)
    rotation_deg: float = 10.0
    tilt_deg: float = 30.0
    offset: float = 0.02
    noise: float | np.ndarray = 0.0

    @classmethod
    def for_space(cls, space: str, noise=0.0, spread=None) -> AugmentConfig:
        """The default changes for data in ``space``, with ``noise`` as measured.

        ``"cartesian"``: the defaults above (metres), exactly. Any other space
        (joint angles in degrees, standardised channels): no rotation and no
        tilt, and an offset of :data:`RELATIVE_OFFSET` times ``spread``, every
        column's standard deviation in the recordings (no offset when
        ``spread`` is None).
        """
        if space in SPATIAL_SPACES:
            return cls(noise=noise)
        offset = 0.0 if spread is None else RELATIVE_OFFSET * np.asarray(spread, dtype=np.float64)
        return cls(rotation_deg=0.0, tilt_deg=0.0, offset=offset, noise=noise)

    def validate(self) -> AugmentConfig:
        if not (np.isfinite(self.warp) and self.warp >= 0):
            raise ValueError(f"warp must be >= 0; got {self.warp}")
        for name in ("speed", "amplitude"):
            lo, hi = getattr(self, name)
            if not (0 < lo <= hi):
                raise ValueError(f"{name} must satisfy 0 < min <= max; got {(lo, hi)}")
        for name in ("rotation_deg", "tilt_deg", "offset", "noise"):
            v = np.asarray(getattr(self, name), dtype=np.float64)
            if v.ndim > (1 if name in ("offset", "noise") else 0) or not (
                np.all(np.isfinite(v)) and np.all(v >= 0)
            ):
                raise ValueError(
                    f"{name} must be >= 0 (offset, noise: one or one per column); got {v}"
                )
        return self


def _time_map(n: int, cfg: AugmentConfig, rng) -> np.ndarray:
    """New time of every original sample (monotone, starts at 0)."""
    speed = float(np.exp(rng.uniform(np.log(cfg.speed[0]), np.log(cfg.speed[1]))))
    if cfg.warp > 0 and n > 2:
        # smooth log-rate: a few random Fourier components
        t = np.linspace(0.0, 1.0, n - 1)
        k = np.arange(1, 5)
        a = rng.standard_normal(len(k)) / np.sqrt(len(k))
        ph = rng.uniform(0, 2 * np.pi, len(k))
        waves = np.sin(np.pi * k[None, :] * t[:, None] + ph)
        lograte = cfg.warp * (a[None, :] * waves).sum(axis=1)
    else:
        lograte = np.zeros(max(n - 1, 0))
    step = np.exp(lograte) / speed
    return np.concatenate([[0.0], np.cumsum(step)])


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation matrix about a unit ``axis`` (Rodrigues)."""
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


def augment(
    x: np.ndarray,
    boundaries: np.ndarray,
    cfg: AugmentConfig,
    rng: np.random.Generator,
    position_columns: int | None = None,
    space: str = "cartesian",
) -> tuple[np.ndarray, np.ndarray]:
    """One random variant of a labelled trajectory.

    Parameters
    ----------
    x : ndarray, shape (T, D)
    boundaries : ndarray of int
        Interior boundaries of ``x``.
    cfg : AugmentConfig
    rng : numpy Generator
    position_columns : int, optional
        The first columns are positions, the rest extra signals (a force):
        rotations, tilt and offset move the positions only; time warp,
        amplitude and noise apply to every column. Default: all positions.
    space : str
        Space of the positions (a recording set's ``space``). Rotation and
        tilt turn Cartesian positions only: for any other space (``"joint"``)
        they are never applied, whatever ``cfg`` says, since a rotation of
        joint angles is not the same movement; the other changes are.

    Returns
    -------
    (ndarray of shape (T', D), ndarray of int)
        The variant and its boundaries; segments keep their order and count
        (a boundary the warp would merge with its neighbour is kept one
        sample apart).
    """
    cfg.validate()
    if space not in SPACES:
        raise ValueError(f"space must be one of {SPACES}; got {space!r}")
    x = np.asarray(x, dtype=np.float64)
    b = np.asarray(boundaries, dtype=np.int64)
    n, d = x.shape
    tm = _time_map(n, cfg, rng)
    m = max(2, int(np.floor(tm[-1])) + 1)
    grid = np.arange(m, dtype=np.float64)
    y = np.stack([np.interp(grid, tm, x[:, j]) for j in range(d)], axis=1)
    nb = np.rint(np.interp(b.astype(np.float64), np.arange(n), tm)).astype(np.int64)
    for i in range(1, len(nb)):  # keep every segment at least one sample long
        nb[i] = max(nb[i], nb[i - 1] + 1)
    nb = np.clip(nb, 1, m - 1)
    p = d if position_columns is None else int(position_columns)
    if not 0 <= p <= d:
        raise ValueError(f"position_columns must lie in 0..{d} (x has {d} columns); got {p}")
    noise = np.asarray(cfg.noise, dtype=np.float64)
    if noise.ndim == 1 and len(noise) != d:
        raise ValueError(f"cfg.noise has {len(noise)} values; x has {d} columns")
    offset = np.asarray(cfg.offset, dtype=np.float64)
    if offset.ndim == 1 and len(offset) != d:
        raise ValueError(f"cfg.offset has {len(offset)} values; x has {d} columns")
    spatial = space in SPATIAL_SPACES
    centre = y.mean(axis=0)
    y = (y - centre) * rng.uniform(cfg.amplitude[0], cfg.amplitude[1], d)
    if spatial and p >= 3 and cfg.rotation_deg > 0:
        a = np.deg2rad(rng.uniform(-cfg.rotation_deg, cfg.rotation_deg))
        c, s = np.cos(a), np.sin(a)
        y[:, :2] = y[:, :2] @ np.array([[c, s], [-s, c]])
    if spatial and p == 3 and cfg.tilt_deg > 0:
        phi = rng.uniform(0, 2 * np.pi)
        axis = np.array([np.cos(phi), np.sin(phi), 0.0])
        y[:, :3] = (
            y[:, :3] @ _rotation(axis, np.deg2rad(rng.uniform(-cfg.tilt_deg, cfg.tilt_deg))).T
        )
    shift = offset * rng.standard_normal(d)
    shift[p:] = 0.0
    y = y + centre + shift
    if np.any(noise > 0):
        y = y + noise * rng.standard_normal(y.shape)
    return y, np.unique(nb)
