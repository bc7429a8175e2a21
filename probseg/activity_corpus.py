"""A synthetic corpus of *activities*: recordings cut where one activity gives way to another.

:mod:`probseg.corpus` makes tasks of single movements (ProMP strokes) and
marks a boundary at the end of each. Many real recordings are labelled at a
coarser grain: a person does jumping jacks, then squats, then stands; a
robot wipes to and fro, then lifts. A segment there repeats a movement, or
holds a posture, for as long as it lasts, and the dips between its strokes
are not boundaries. :func:`activity_corpus` makes labelled recordings of
that kind, deliberately varied, for a detector meant for activities it has
never seen:

* 1 to 20 channels of any scale and offset, 2 to 8 activities each of 1.5
  to 20 s (log-uniform);
* an activity is **periodic** (a stroke repeated at 0.3 to 3 Hz on a random
  subset of the channels, with harmonics, a wandering phase, a slow change
  of amplitude and now and then a brief pause), a **hold** (a posture with a
  slow drift) or a **reach** (one slow movement to a new posture over the
  whole segment);
* at a boundary some channels change posture, or none does and only the
  movement changes (its rate, its amplitude, which channels move); the two
  activities are cross-faded over 0.1 to 1 s, the boundary at the middle;
* sensor noise from none to a tenth of a channel's spread.

All of it is drawn from one seed; the same seed gives the same corpus.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ACTIVITY_KINDS", "ActivityConfig", "activity_corpus", "activity_task"]

#: the kinds of activity, in the order of :attr:`ActivityConfig.kind_probs`
ACTIVITY_KINDS = ("periodic", "hold", "reach")


@dataclass
class ActivityConfig:
    """Ranges of :func:`activity_corpus` (ranges inclusive, drawn uniformly unless said).

    Attributes
    ----------
    dt : float
        Sampling period (seconds).
    channels, segments : (int, int)
        Channels and activities of a recording.
    duration_s : (float, float)
        Duration of an activity (seconds, log-uniform).
    transition_s : (float, float)
        Width of the cross-fade between two activities (seconds).
    frequency_hz : (float, float)
        Rate of a periodic activity (log-uniform).
    kind_probs : (float, float, float)
        Probabilities of a periodic activity, a hold and a reach.
    posture_change : float
        Chance that a channel takes a new posture at a boundary.
    same_posture : float
        Chance that no channel changes posture at a boundary (only the
        movement changes).
    pause_prob : float
        Chance that a periodic activity has a brief pause (not a boundary).
    noise_free : float
        Share of recordings without sensor noise; the others get noise of
        a log-uniform 0.001 to 0.1 of each channel's spread.
    """

    dt: float = 0.02
    channels: tuple[int, int] = (1, 20)
    segments: tuple[int, int] = (2, 8)
    duration_s: tuple[float, float] = (1.5, 20.0)
    transition_s: tuple[float, float] = (0.1, 1.0)
    frequency_hz: tuple[float, float] = (0.3, 3.0)
    kind_probs: tuple[float, float, float] = (0.6, 0.2, 0.2)
    posture_change: float = 0.5
    same_posture: float = 0.3
    pause_prob: float = 0.2
    noise_free: float = 0.25

    def validate(self) -> ActivityConfig:
        if not self.dt > 0:
            raise ValueError(f"dt must be > 0; got {self.dt}")
        for name in ("channels", "segments"):
            lo, hi = getattr(self, name)
            if not 1 <= lo <= hi:
                raise ValueError(f"{name} must be 1 <= lo <= hi; got {(lo, hi)}")
        if self.segments[0] < 2:
            raise ValueError(f"segments must start at 2 or more; got {self.segments}")
        for name in ("duration_s", "transition_s", "frequency_hz"):
            lo, hi = getattr(self, name)
            if not 0 < lo <= hi:
                raise ValueError(f"{name} must be 0 < lo <= hi; got {(lo, hi)}")
        if self.transition_s[1] > self.duration_s[0] / 1.5:
            raise ValueError(
                "transition_s must end at two thirds of the shortest duration or less, so that "
                f"two cross-fades never overlap; got {self.transition_s} for {self.duration_s}"
            )
        p = np.asarray(self.kind_probs, dtype=float)
        if p.shape != (3,) or np.any(p < 0) or not np.isclose(p.sum(), 1.0):
            raise ValueError(f"kind_probs must be three probabilities summing to 1; got {p}")
        for name in ("posture_change", "same_posture", "pause_prob", "noise_free"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"{name} must be in [0, 1]; got {v}")
        return self


def _log_uniform(rng, lo: float, hi: float, size=None):
    return np.exp(rng.uniform(np.log(lo), np.log(hi), size=size))


def _smoothstep(u: np.ndarray) -> np.ndarray:
    u = np.clip(u, 0.0, 1.0)
    return u * u * (3.0 - 2.0 * u)


def _min_jerk(u: np.ndarray) -> np.ndarray:
    u = np.clip(u, 0.0, 1.0)
    return u**3 * (10.0 - 15.0 * u + 6.0 * u * u)


def _activity(rng, kind: str, t: np.ndarray, start: float, end: float, p0, p1, cfg):
    """One activity's signal over all times ``t`` (seconds): shape (T, D).

    ``p0``: the posture it starts from (the previous one), ``p1``: its own.
    """
    d = len(p1)
    n = len(t)
    if kind == "hold":
        drift = np.cumsum(rng.normal(0.0, 1.0, size=(n, d)), axis=0)
        drift -= drift.mean(axis=0)
        drift *= 0.03 / (drift.std(axis=0) + 1e-12)
        k = max(1, int(round(1.0 / cfg.dt)))
        kernel = np.ones(k) / k
        drift = np.stack([np.convolve(drift[:, j], kernel, mode="same") for j in range(d)], 1)
        return p1 + drift
    if kind == "reach":
        u = _min_jerk((t - start) / max(end - start, cfg.dt))
        return p0 + (p1 - p0) * u[:, None]
    # periodic
    f = _log_uniform(rng, *cfg.frequency_hz)
    moving = rng.random(d) < rng.uniform(0.3, 1.0)
    if not moving.any():
        moving[rng.integers(d)] = True
    amp = moving * np.abs(rng.normal(0.0, 1.0, size=d)) * rng.uniform(0.2, 1.5)
    phase = rng.uniform(0.0, 2 * np.pi, size=d)
    walk = np.cumsum(rng.normal(0.0, 0.3 * np.sqrt(cfg.dt), size=n))
    theta = 2 * np.pi * f * t + walk
    h = rng.uniform(0.0, 0.5)
    psi = rng.uniform(0.0, 2 * np.pi)
    wave = np.sin(theta[:, None] + phase) + h * np.sin(2 * theta[:, None] + 2 * phase + psi)
    mod = 1.0 + 0.2 * np.sin(2 * np.pi * t / rng.uniform(3.0, 10.0) + rng.uniform(0, 6.3))
    if rng.random() < cfg.pause_prob and end - start > 3.0:
        c = rng.uniform(start + 1.0, end - 1.0)
        w = rng.uniform(0.3, 1.0)
        mod = mod * (1.0 - 0.8 * np.exp(-0.5 * ((t - c) / (w / 2)) ** 2))
    return p1 + amp * wave * mod[:, None]


def activity_task(rng: np.random.Generator, cfg: ActivityConfig):
    """One recording: ``(x (T, D), boundaries, kinds)`` (module docstring)."""
    d = int(rng.integers(cfg.channels[0], cfg.channels[1] + 1))
    n_seg = int(rng.integers(cfg.segments[0], cfg.segments[1] + 1))
    durations = _log_uniform(rng, *cfg.duration_s, size=n_seg)
    edges = np.concatenate([[0.0], np.cumsum(durations)])
    n = int(round(edges[-1] / cfg.dt))
    t = np.arange(n) * cfg.dt
    kinds, postures = [], []
    p = rng.normal(0.0, 1.0, size=d)
    prev_kind = None
    for _ in range(n_seg):
        probs = np.asarray(cfg.kind_probs, dtype=float)
        if prev_kind == "hold":  # two holds in a row would need a posture change
            probs[ACTIVITY_KINDS.index("hold")] = 0.0
            probs = probs / probs.sum()
        kind = ACTIVITY_KINDS[int(rng.choice(3, p=probs))]
        new = p.copy()
        if kind in ("hold", "reach") or rng.random() >= cfg.same_posture or prev_kind is None:
            change = rng.random(d) < cfg.posture_change
            if not change.any():
                change[rng.integers(d)] = True
            new[change] = rng.normal(0.0, 1.0, size=int(change.sum()))
        kinds.append(kind)
        postures.append((p, new))
        p = new
        prev_kind = kind
    signals = [
        _activity(rng, kind, t, edges[i], edges[i + 1], p0, p1, cfg)
        for i, (kind, (p0, p1)) in enumerate(zip(kinds, postures, strict=True))
    ]
    # cross-fades centred on the boundaries
    alphas = []
    for b in edges[1:-1]:
        tau = rng.uniform(*cfg.transition_s)
        alphas.append(_smoothstep((t - (b - tau / 2)) / tau))
    x = np.zeros((n, d))
    for i, s in enumerate(signals):
        w = np.ones(n)
        if i > 0:
            w = w * alphas[i - 1]
        if i < n_seg - 1:
            w = w * (1.0 - alphas[i])
        x += w[:, None] * s
    scale = _log_uniform(rng, 0.1, 10.0, size=d)
    x = x * scale + rng.normal(0.0, 5.0, size=d) * scale
    if rng.random() >= cfg.noise_free:
        level = _log_uniform(rng, 1e-3, 0.1)
        x = x + rng.normal(0.0, 1.0, size=x.shape) * level * x.std(axis=0)
    bounds = np.unique(np.clip(np.rint(edges[1:-1] / cfg.dt).astype(np.int64), 1, n - 1))
    return x, bounds, kinds


def activity_corpus(n_tasks: int, seed: int = 0, config: ActivityConfig | None = None):
    """``n_tasks`` recordings of activities: ``(X, boundaries, kinds)`` lists (module docstring).

    Raises
    ------
    ValueError
        ``n_tasks < 1`` or a setting of ``config`` out of range.
    """
    if int(n_tasks) != n_tasks or n_tasks < 1:
        raise ValueError(f"n_tasks must be a positive integer; got {n_tasks!r}")
    cfg = (config or ActivityConfig()).validate()
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 71]))
    X, B, K = [], [], []
    for _ in range(int(n_tasks)):
        x, b, k = activity_task(rng, cfg)
        X.append(x)
        B.append(b)
        K.append(k)
    return X, B, K
