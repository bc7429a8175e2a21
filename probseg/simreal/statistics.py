"""What labelled recordings look like: rests, sensor noise, speeds, durations.

:func:`recording_statistics` measures, on the training recordings of a fold,
what the stitched look-alike tasks of :func:`probseg.simreal.stitch_like`
follow: the label sequences, the segment durations per label, the rests at
the start and end of every recording, the sensor noise in those rests and
the speed scale.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..signal import moving_average, speed

__all__ = [
    "RecordingStatistics",
    "log_normal",
    "moving_durations",
    "recording_statistics",
    "rest_mask",
    "trim_rests",
]


def rest_mask(
    x: np.ndarray, rel: float = 0.05, smooth: int = 9, columns: int | None = None
) -> np.ndarray:
    """Samples at rest: smoothed speed below ``rel`` x the 95th-percentile speed.

    ``columns``: the speed is that of the first ``columns`` columns (the
    positions, when extra signals such as a force follow them); default all.
    """
    x = np.asarray(x, dtype=np.float64)
    s = moving_average(speed(x, columns=columns), smooth)  # columns=None: every column
    top = np.percentile(s, 95) if len(s) else 0.0
    if top <= 0:
        return np.ones(len(s), dtype=bool)
    return s < rel * top


def trim_rests(
    x: np.ndarray, min_keep: int, rel: float = 0.05, columns: int | None = None
) -> tuple[int, int]:
    """``(head, tail)``: rest samples at the start and end of ``x``.

    At least ``min_keep`` samples are left in between; ``columns`` as for
    :func:`rest_mask`.
    """
    m = rest_mask(x, rel, columns=columns)
    n = len(x)
    head = int(np.argmin(m)) if not m.all() else n
    tail = int(np.argmin(m[::-1])) if not m.all() else n
    if n - head - tail < min_keep:
        excess = min_keep - (n - head - tail)
        cut_h = min(head, (excess + 1) // 2)
        cut_t = min(tail, excess - cut_h)
        head, tail = head - cut_h, tail - cut_t
        if n - head - tail < min_keep:
            head = max(0, n - tail - min_keep)
    return max(0, head), max(0, tail)


@dataclass
class RecordingStatistics:
    """What the training recordings of a fold look like.

    Attributes
    ----------
    sequences : list of list of str
        Label sequence of every recording.
    durations : dict of str to ndarray
        Segment durations per label (samples at ``dt``).
    head_rests, tail_rests : ndarray
        Rest samples at the start / end of every recording.
    noise : float
        Sensor noise (standard deviation per axis) measured in the rests,
        from the median absolute deviation of successive differences (robust
        to the slow drift of a hand coming to rest); the mean over the
        position columns.
    speed_p95 : float
        95th-percentile speed (units per sample).
    dt : float or None
    noise_columns : ndarray or None
        The same noise per column, when the recordings carry extra signals
        beside the positions, or are not Cartesian (joint angles: every
        joint has its own noise); None for Cartesian positions alone, and
        then ``noise`` applies to every column.
    spread : ndarray or None
        Standard deviation of every column over all samples of the
        recordings (data units; the scale of a non-Cartesian offset, see
        :meth:`probseg.simreal.AugmentConfig.for_space`).
    space : str
        Space of the recordings (``"cartesian"`` or ``"joint"``).
    """

    sequences: list[list[str]]
    durations: dict[str, np.ndarray]
    head_rests: np.ndarray
    tail_rests: np.ndarray
    noise: float
    speed_p95: float
    dt: float | None = None
    noise_columns: np.ndarray | None = None
    spread: np.ndarray | None = None
    space: str = "cartesian"

    @property
    def noise_level(self):
        """The noise to add to every sample: ``noise_columns`` or ``noise``."""
        return self.noise if self.noise_columns is None else self.noise_columns

    def log_normal(self, label: str) -> tuple[float, float]:
        """``(mu, sigma)`` of the log duration of ``label`` (sigma floored at 0.1)."""
        return log_normal(self.durations[label])


def recording_statistics(
    recordings, indices=None, position_columns: int | None = None
) -> RecordingStatistics:
    """Measure :class:`RecordingStatistics` on some recordings (a fold's training side).

    Parameters
    ----------
    recordings : RecordingSet
    indices : sequence of int, optional
        Default all.
    position_columns : int, optional
        The first columns are positions and the rest extra signals (a
        force): rests and speeds are measured on the positions, and the
        noise per column. Default: every column is a position. The noise
        is also measured per column when the recordings are not Cartesian.
    """
    recs = recordings.recordings
    idx = range(len(recs)) if indices is None else [int(i) for i in indices]
    if len(idx) == 0:
        raise ValueError("recording_statistics needs at least one recording; indices is empty")
    seqs, durs, heads, tails, resid, p95, every = [], {}, [], [], [], [], []
    for i in idx:
        r = recs[i]
        seqs.append([lab for _s, _e, lab in r.segments])
        for s, e, lab in r.segments:
            durs.setdefault(lab, []).append(e - s)
        h, t = trim_rests(r.data, min_keep=min(len(r.data), 8), columns=position_columns)
        heads.append(h)
        tails.append(t)
        mask = rest_mask(r.data, columns=position_columns)
        x = np.asarray(r.data, dtype=np.float64)
        every.append(x)
        if mask.sum() >= 20:
            # successive differences inside rests: 2 sigma^2 for white noise, and
            # a slow drift barely moves their median absolute deviation
            m2 = mask[1:] & mask[:-1]
            resid.append(np.diff(x, axis=0)[m2])
        p95.append(np.percentile(speed(x, columns=position_columns), 95))
    d = recs[idx[0]].data.shape[1]
    pc = d if position_columns is None else int(position_columns)
    space = getattr(recordings, "space", "cartesian")
    noise, per_col = 0.0, np.zeros(d)
    if resid:
        dif = np.concatenate(resid)
        mad = np.median(np.abs(dif - np.median(dif, axis=0)), axis=0)
        per_col = 1.4826 * mad / np.sqrt(2.0)
        noise = float(np.mean(per_col[:pc]))
    return RecordingStatistics(
        seqs,
        {k: np.asarray(v, dtype=np.float64) for k, v in durs.items()},
        np.asarray(heads, dtype=np.int64),
        np.asarray(tails, dtype=np.int64),
        noise,
        float(np.median(p95)),
        recordings.dt,
        per_col if pc < d or space != "cartesian" else None,
        np.concatenate(every).std(axis=0),
        space,
    )


def log_normal(d: np.ndarray) -> tuple[float, float]:
    """``(mu, sigma)`` of log durations (sigma floored at 0.1; 0.2 for one value)."""
    d = np.log(np.maximum(np.asarray(d, dtype=np.float64), 2.0))
    sig = float(d.std(ddof=1)) if len(d) > 1 else 0.2
    return float(d.mean()), max(sig, 0.1)


def moving_durations(recordings, indices, rest: bool, columns: int | None = None) -> dict:
    """Segment durations without the rests that ``rest`` cuts off and puts back.

    With ``rest`` the first segment loses the recording's head rest and the
    last its tail rest (the rests are added again by :func:`probseg.simreal.tasks.add_rests`), so
    a stitched task is not longer than its recordings by one rest at each
    end.
    """
    per, durs = [], {}
    for i in indices:
        r = recordings.recordings[i]
        q = [lab for _s, _e, lab in r.segments]
        d = [float(e - s) for s, e, _lab in r.segments]
        if rest:
            h, t = trim_rests(r.data, min_keep=min(len(r.data), 8), columns=columns)
            d[0] = max(0.0, d[0] - h)
            d[-1] = max(0.0, d[-1] - t)
        per.append((q, d))
        for lab, v in zip(q, d, strict=True):
            durs.setdefault(lab, []).append(v)
    return {"per_recording": per, "durations": {k: np.asarray(v) for k, v in durs.items()}}
