"""The working rate of the EM/HSMM learner: the movement's scale, not the sensor's.

The learner models every ``k``-th sample of a trajectory, ``x[::k]`` (the
*working signal*, sampling period ``k dt``). Its cost grows with the number of
distinct segment lengths (one posterior-precision factor per length and
primitive, :mod:`.scoring`) and with the samples of each segment, so a
recording at 120 Hz whose movements live below 10 Hz is learned at the cost
of its movement, not of its sensor.

* ``downsample="auto"`` (default): ``k = floor(dt_move / dt)`` with
  ``dt_move`` the scale of the movement (:func:`probseg.signal.movement_dt`
  of the training trajectories), at most so large that the shortest allowed
  segment (``min_duration``) keeps ``MIN_SEGMENT_SAMPLES`` (5) working
  samples, and at least 1.
* ``downsample=int``: that ``k`` (1 keeps every sample).

Candidate cuts are found on the full-rate trajectory (their smoothing and
spacing are those of the data), then placed on the working grid (cut ``c`` at
working sample ``floor(c / k + 1/2)``; of several cuts on one working sample the
first is kept). Boundaries are reported at the full-rate position of the cut
each came from, so the candidates' resolution is kept. Durations, the
duration limits and the duration model of the learned primitives are in
working samples (``working_dt_ = k dt``).
"""

from __future__ import annotations

import numpy as np

__all__ = ["MIN_SEGMENT_SAMPLES", "working_step", "to_working", "WorkingGrid"]

#: the shortest allowed segment keeps at least this many working samples under "auto"
MIN_SEGMENT_SAMPLES = 5


def check_downsample(value) -> None:
    """``"auto"`` or an integer >= 1."""
    if isinstance(value, str):
        if value != "auto":
            raise ValueError(f"downsample must be 'auto' or an integer >= 1; got {value!r}")
        return
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise ValueError(f"downsample must be 'auto' or an integer >= 1; got {value!r}")


def working_step(setting, X, dt, min_duration: int) -> int:
    """The step ``k`` of the working signal (see the module docstring)."""
    check_downsample(setting)
    if setting != "auto":
        return int(setting)
    from probseg.signal import movement_dt

    base = 1.0 if dt is None else float(dt)
    k_move = int(np.floor(movement_dt(X, base) / base + 1e-9))
    k_seg = int(min_duration) // MIN_SEGMENT_SAMPLES
    return max(1, min(k_move, k_seg))


class WorkingGrid:
    """Trajectories and cuts on the working grid, with the way back to the data's samples.

    Attributes
    ----------
    step : int
    X : list of ndarray
        The working signals ``x[::step]``.
    cuts : list of ndarray of int64
        Interior cuts on the working grid (sorted, unique).
    origin : list of ndarray of int64
        ``origin[n][w]``: the full-rate sample of working sample ``w`` of
        trajectory ``n`` (the cut's own position where a cut lies there,
        else ``w * step``), length ``len(X[n]) + 1``.
    """

    def __init__(self, X, cuts, step: int):
        self.step = int(step)
        k = self.step
        self.X = [np.ascontiguousarray(x[::k]) for x in X]
        self.cuts, self.origin = [], []
        for x, xw, c in zip(X, self.X, cuts, strict=True):
            n = len(xw)
            c = np.asarray(c, dtype=np.int64)
            w = np.floor(c / k + 0.5).astype(np.int64)  # half up
            inside = (w > 0) & (w < n)
            w, c = w[inside], c[inside]
            w, first = np.unique(w, return_index=True)
            origin = np.minimum(np.arange(n + 1, dtype=np.int64) * k, len(x))
            origin[w] = c[first]
            self.cuts.append(w)
            self.origin.append(origin)

    def boundaries(self, n: int, working) -> np.ndarray:
        """Full-rate positions of working boundaries of trajectory ``n``."""
        return self.origin[n][np.asarray(working, dtype=np.int64)]


def to_working(X, cuts, step: int) -> WorkingGrid:
    """:class:`WorkingGrid` of trajectories ``X`` with their full-rate ``cuts``."""
    return WorkingGrid(X, cuts, step)


def working_durations(min_dur: int, max_dur: int, step: int, no_limit: int) -> tuple[int, int]:
    """Duration limits (full-rate samples) on the working grid."""
    lo = max(1, int(round(min_dur / step)))
    hi = no_limit if max_dur >= no_limit else max(lo, int(np.ceil(max_dur / step)))
    return lo, hi
