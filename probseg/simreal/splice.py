"""Training tasks spliced from the recordings' own labelled segments (option ``splice``).

A ProMP of a labelled segment is a smooth mean with a Gaussian spread: it
holds one movement well, but not a segment that is itself many movements (an
activity of a person, a stretch of repeated strokes), whose repetitions,
rhythm and texture the ProMP's few basis functions average away. Stitched
tasks of such segments are then far easier than the recordings (the stitched
validation F is near 1 where the real one is not), and a detector trained on
them learns the stitching's cues, not the recordings'.

``splice`` makes part of the training tasks from the segments themselves. A
task takes the number of segments of one training recording, drawn at
random; each of its segments is a labelled segment of the training
recordings, drawn uniformly from those whose label differs from the
previous segment's (a boundary is a change of label), stretched by a random
tempo (:data:`SPLICE_TEMPO_SIGMA` for the task and again per segment). Where
two segments meet, the later one is bent over its first
:data:`JUNCTION_S` seconds by a cubic Hermite correction that starts at the
previous segment's extrapolated next sample and velocity and fades out with
zero slope: the task is continuous in position and velocity, so the
junction itself is no cue, and after the junction the segment is the
recording's own (its posture included). The boundaries are the junctions,
exact by construction. Nothing but the training recordings is read.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "JUNCTION_S",
    "JUNCTION_SAMPLES",
    "SPLICE_SHARE",
    "SPLICE_TEMPO_SIGMA",
    "junction",
    "segment_pool",
    "splice_tasks",
]

#: share of :func:`~probseg.simreal.stitch_like`'s tasks that are spliced with ``splice``
SPLICE_SHARE = 0.5
#: spread of the log tempo of a spliced task, and again of each of its segments
SPLICE_TEMPO_SIGMA = 0.15
#: seconds over which a spliced segment is bent onto its predecessor's end
JUNCTION_S = 0.5
#: the same in samples, for recordings without a sampling period
JUNCTION_SAMPLES = 8
#: samples of the end of a segment that give its last velocity
_VELOCITY_SAMPLES = 3


def segment_pool(recordings, indices) -> list[tuple[str, np.ndarray]]:
    """``(label, samples)`` of every labelled segment of the recordings at ``indices``.

    Segments of fewer than two samples are left out (they have no velocity).
    """
    pool = []
    for i in indices:
        r = recordings.recordings[int(i)]
        x = np.asarray(r.data, dtype=np.float64)
        for s, e, lab in r.segments:
            if e - s >= 2:
                pool.append((str(lab), x[s:e]))
    return pool


def _stretch(x: np.ndarray, factor: float) -> np.ndarray:
    """``x`` resampled to ``round(len(x) * factor)`` samples (at least 2), linearly."""
    n = max(2, int(round(len(x) * factor)))
    src = np.linspace(0.0, len(x) - 1.0, n)
    grid = np.arange(len(x))
    return np.stack([np.interp(src, grid, x[:, j]) for j in range(x.shape[1])], axis=1)


def _end_velocity(x: np.ndarray) -> np.ndarray:
    """Mean velocity per sample over the last :data:`_VELOCITY_SAMPLES` steps of ``x``."""
    k = min(_VELOCITY_SAMPLES, len(x) - 1)
    return (x[-1] - x[-1 - k]) / k


def _start_velocity(x: np.ndarray) -> np.ndarray:
    """Mean velocity per sample over the first :data:`_VELOCITY_SAMPLES` steps of ``x``."""
    k = min(_VELOCITY_SAMPLES, len(x) - 1)
    return (x[k] - x[0]) / k


def junction(prev: np.ndarray, seg: np.ndarray, width: int) -> np.ndarray:
    """``seg`` bent over its first ``width`` samples to continue ``prev`` smoothly.

    The correction ``c(u) = h00(u) c0 + h10(u) width m0`` (cubic Hermite, ``u
    = t / width``) makes the first sample the extrapolation of ``prev``'s end
    (``c0``) and the first velocity ``prev``'s last one (``m0``); it is zero
    with zero slope from sample ``width`` on, where ``seg`` is unchanged.
    """
    w = int(min(max(width, 1), len(seg)))
    v_prev = _end_velocity(prev)
    c0 = prev[-1] + v_prev - seg[0]
    m0 = v_prev - _start_velocity(seg)
    u = np.arange(w)[:, None] / w
    h00 = 2 * u**3 - 3 * u**2 + 1
    h10 = u**3 - 2 * u**2 + u
    out = seg.copy()
    out[:w] += h00 * c0 + h10 * w * m0
    return out


def splice_tasks(recordings, indices, n_tasks: int, rng: np.random.Generator, dt=None):
    """``n_tasks`` tasks spliced from the labelled segments at ``indices`` (module docstring).

    Returns
    -------
    X : list of ndarray
    B : list of ndarray of int64
        Interior boundaries (the junctions).
    L : list of list of str
        The segments' labels.
    """
    idx = [int(i) for i in indices]
    pool = segment_pool(recordings, idx)
    if not pool:
        raise ValueError("splice needs labelled segments of at least 2 samples; there are none")
    counts = [len(recordings.recordings[i].segments) for i in idx]
    labels = np.array([lab for lab, _ in pool])
    width = JUNCTION_SAMPLES if dt is None else max(2, int(round(JUNCTION_S / float(dt))))
    X, B, L = [], [], []
    for _ in range(int(n_tasks)):
        k = int(counts[int(rng.integers(len(counts)))])
        tempo = SPLICE_TEMPO_SIGMA * rng.standard_normal()
        parts, labs = [], []
        for j in range(k):
            allowed = np.flatnonzero(labels != labs[-1]) if labs else np.arange(len(pool))
            if len(allowed) == 0:  # one label only: a boundary between two of its segments
                allowed = np.arange(len(pool))
            lab, seg = pool[int(allowed[int(rng.integers(len(allowed)))])]
            f = np.exp(tempo + SPLICE_TEMPO_SIGMA * rng.standard_normal())
            seg = _stretch(seg, f)
            if j > 0:
                seg = junction(parts[-1], seg, min(width, len(seg) // 2 or 1))
            parts.append(seg)
            labs.append(lab)
        lengths = np.array([len(p) for p in parts])
        X.append(np.concatenate(parts))
        B.append(np.cumsum(lengths)[:-1].astype(np.int64))
        L.append(labs)
    return X, B, L
