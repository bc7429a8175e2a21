"""Synthetic labelled recordings shared by the recordings-pipeline tests."""

from __future__ import annotations

import numpy as np

from probseg.recordings import Recording

DT = 0.02


def min_jerk_xyz(a, b, n):
    s = np.linspace(0.0, 1.0, n)[:, None]
    return a + (b - a) * (10 * s**3 - 15 * s**4 + 6 * s**5)


def make_recording(i, rng, noise=1e-4, head=30, tail=20, extra_label=None, park=None):
    """Rest, reach, oscillation, retract, rest: three labels like a wiping task."""
    home = np.array([0.5, 0.0, 0.4]) + 0.01 * rng.standard_normal(3)
    table = np.array([0.6, 0.1, 0.1]) + 0.01 * rng.standard_normal(3)
    n_osc = int(rng.integers(100, 140))
    t = np.arange(n_osc) * DT
    f = rng.uniform(0.9, 1.1)
    osc = table + 0.05 * np.stack(
        [np.sin(2 * np.pi * f * t), 1 - np.cos(2 * np.pi * f * t), 0 * t], axis=1
    )
    reach = min_jerk_xyz(home, table, int(rng.integers(50, 70)))
    end = home if park is None else home + np.asarray(park)
    back = min_jerk_xyz(osc[-1], end, int(rng.integers(50, 70)))
    parts = [np.repeat(home[None], head, 0), reach, osc, back, np.repeat(end[None], tail, 0)]
    x = np.concatenate(parts)
    x = x + noise * rng.standard_normal(x.shape)
    b = [head + len(reach), head + len(reach) + n_osc]
    labels = ["reach", "wipe", "retract"]
    if extra_label is not None:
        b.append(len(x) - tail)
        labels.append(extra_label)
    return Recording.from_boundaries(f"rec{i}", x, b, labels, group=f"g{i}")


def with_force(rec, rng, level=20.0, noise=0.05):
    """The recording plus one force column: ``level`` while wiping, ramps of 10 samples."""
    n = rec.n_steps
    b = rec.boundaries
    f = np.zeros(n)
    f[b[0] : b[1]] = level
    f = np.convolve(np.pad(f, 5, mode="edge"), np.ones(11) / 11, mode="valid")
    f = f + noise * rng.standard_normal(n)
    return Recording(rec.name, np.hstack([rec.data, f[:, None]]), rec.segments, group=rec.group)
