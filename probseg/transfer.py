"""From labelled recordings to stitched training data that look like them.

A detector trained on StitchMP tasks meets real recordings that differ from
ProMP samples: the recordings follow one task structure (reach, work,
retract), rest before and after moving, carry sensor noise and are performed
at another speed each time. This module builds, from the *training*
recordings of a fold only, stitched tasks that follow their statistics, plus
the augmentations that cover what the library cannot:

``stats``
    Label sequences drawn from the training recordings' own sequences and
    durations from a log-normal fitted to each label's segment durations,
    capped at ``STATS_MAX_FACTOR`` times the longest (instead of Algorithm
    1's random walk and uniform durations).
``template``
    (with ``stats``) the label sequence *and* the segment durations of one
    training recording, drawn at random, stretched by a random tempo and
    jittered per segment, instead of independent log-normal durations per
    label: durations keep their correlations and their place in the task (a
    label that is long as the first phase and a few samples long as the last
    keeps both). A segment too short for its ProMP (a last phase of a few
    samples) is a hold of its own length at the previous segment's end.
``smooth``
    (with ``stats``) every primitive but the first is conditioned on the
    velocity at which the previous one ended, besides the junction
    positions, so the stitched task is continuous in velocity as a real
    movement is; with junction positions alone the speed jumps at every
    boundary, a cue that real recordings never show.
``rest``
    Rests cut off the demonstrations before the ProMPs are fitted, and rests
    with the recordings' durations and measured sensor noise put back at the
    task's start and end, so a rest looks like a resting hand and not like
    the flat start of a ProMP mean.
``augment``
    A smooth random time warp, a global speed factor, amplitude scaling per
    axis, a rotation about the last axis (vertical for x y z) and a tilt
    about a horizontal one (the same movement on a tilted surface), an
    offset of the workspace and white noise at the level measured in the
    recordings.
``decode``
    (used by the neural detector) boundaries decoded from the per-step label
    probabilities under the label sequences of the training recordings
    (:func:`probseg.segmenters.neural.decode_sequences`), instead of peaks of
    the boundary probability above a threshold; with a log-normal prior on
    every segment's length, fitted per sequence and position on the same
    recordings (``duration_prior``, ``decode_scale`` of the detector).

:func:`recording_statistics` measures what the options use;
:func:`stitch_like` generates the tasks; :func:`augment` is applied to any
labelled trajectories (also to the recordings themselves when a detector is
fine-tuned on them).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np

from .signal import moving_average, speed

__all__ = [
    "TRANSFER_OPTIONS",
    "AugmentConfig",
    "RecordingStatistics",
    "StitchLikeResult",
    "augment",
    "auto_n_basis",
    "parse_transfer",
    "recording_statistics",
    "stitch_like",
    "trim_rests",
]

#: named options of the recordings pipeline (see the module docstring and
#: :class:`probseg.segmenters.neural.NeuralSegmenter`)
TRANSFER_OPTIONS = (
    "stats",
    "template",
    "smooth",
    "rest",
    "augment",
    "calibrate",
    "finetune",
    "decode",
)


def parse_transfer(text) -> tuple[str, ...]:
    """``"stats,rest"`` / ``"all"`` / ``"none"`` / a sequence -> sorted option tuple."""
    if text is None:
        return ()
    if isinstance(text, str):
        items = [s.strip() for s in text.split(",") if s.strip()]
    else:
        items = [str(s).strip() for s in text]
    out: set[str] = set()
    for it in items:
        if it == "all":
            out |= set(TRANSFER_OPTIONS)
        elif it == "none":
            continue
        elif it in TRANSFER_OPTIONS:
            out.add(it)
        else:
            raise ValueError(
                f"transfer option {it!r} is unknown; expected a comma-separated subset of "
                f"{TRANSFER_OPTIONS}, 'all' or 'none'"
            )
    return tuple(o for o in TRANSFER_OPTIONS if o in out)


# ------------------------------------------------------------------- rests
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


# -------------------------------------------------------------- statistics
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
        beside the positions (their units differ); None otherwise, and then
        ``noise`` applies to every column.
    """

    sequences: list[list[str]]
    durations: dict[str, np.ndarray]
    head_rests: np.ndarray
    tail_rests: np.ndarray
    noise: float
    speed_p95: float
    dt: float | None = None
    noise_columns: np.ndarray | None = None

    @property
    def noise_level(self):
        """The noise to add to every sample: ``noise_columns`` or ``noise``."""
        return self.noise if self.noise_columns is None else self.noise_columns

    def log_normal(self, label: str) -> tuple[float, float]:
        """``(mu, sigma)`` of the log duration of ``label`` (sigma floored at 0.1)."""
        return _log_normal(self.durations[label])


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
        noise per column. Default: every column is a position.
    """
    recs = recordings.recordings
    idx = range(len(recs)) if indices is None else [int(i) for i in indices]
    if len(idx) == 0:
        raise ValueError("recording_statistics needs at least one recording; indices is empty")
    seqs, durs, heads, tails, resid, p95 = [], {}, [], [], [], []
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
        if mask.sum() >= 20:
            # successive differences inside rests: 2 sigma^2 for white noise, and
            # a slow drift barely moves their median absolute deviation
            m2 = mask[1:] & mask[:-1]
            resid.append(np.diff(x, axis=0)[m2])
        p95.append(np.percentile(speed(x, columns=position_columns), 95))
    d = recs[idx[0]].data.shape[1]
    pc = d if position_columns is None else int(position_columns)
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
        per_col if pc < d else None,
    )


# ------------------------------------------------------------ augmentation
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
        ``±rotation_deg``; only for three or more axes.
    tilt_deg : float
        Rotation about a random horizontal axis, uniform in ``±tilt_deg``:
        the same movement on a tilted surface (three axes only).
    offset : float
        Standard deviation of a constant shift of every axis (data units).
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

    def validate(self) -> AugmentConfig:
        if not (np.isfinite(self.warp) and self.warp >= 0):
            raise ValueError(f"warp must be >= 0; got {self.warp}")
        for name in ("speed", "amplitude"):
            lo, hi = getattr(self, name)
            if not (0 < lo <= hi):
                raise ValueError(f"{name} must satisfy 0 < min <= max; got {(lo, hi)}")
        for name in ("rotation_deg", "tilt_deg", "offset", "noise"):
            v = np.asarray(getattr(self, name), dtype=np.float64)
            if v.ndim > (1 if name == "noise" else 0) or not (
                np.all(np.isfinite(v)) and np.all(v >= 0)
            ):
                raise ValueError(f"{name} must be >= 0 (noise: one or one per column); got {v}")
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

    Returns
    -------
    (ndarray of shape (T', D), ndarray of int)
        The variant and its boundaries; segments keep their order and count
        (a boundary the warp would merge with its neighbour is kept one
        sample apart).
    """
    cfg.validate()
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
    centre = y.mean(axis=0)
    y = (y - centre) * rng.uniform(cfg.amplitude[0], cfg.amplitude[1], d)
    if p >= 3 and cfg.rotation_deg > 0:
        a = np.deg2rad(rng.uniform(-cfg.rotation_deg, cfg.rotation_deg))
        c, s = np.cos(a), np.sin(a)
        y[:, :2] = y[:, :2] @ np.array([[c, s], [-s, c]])
    if p == 3 and cfg.tilt_deg > 0:
        phi = rng.uniform(0, 2 * np.pi)
        axis = np.array([np.cos(phi), np.sin(phi), 0.0])
        y[:, :3] = (
            y[:, :3] @ _rotation(axis, np.deg2rad(rng.uniform(-cfg.tilt_deg, cfg.tilt_deg))).T
        )
    shift = cfg.offset * rng.standard_normal(d)
    shift[p:] = 0.0
    y = y + centre + shift
    if np.any(noise > 0):
        y = y + noise * rng.standard_normal(y.shape)
    return y, np.unique(nb)


# ----------------------------------------------------------------- stitching
#: ``n_basis="auto"``: one basis function per this many samples of a label's
#: median segment, clipped to AUTO_BASIS_RANGE (a periodic primitive with
#: several cycles needs several basis functions per cycle)
AUTO_SAMPLES_PER_BASIS = 12
AUTO_BASIS_RANGE = (20, 80)


def auto_n_basis(durations: dict[str, np.ndarray]) -> dict[str, int]:
    """Basis count per label for ``n_basis="auto"`` (see :data:`AUTO_SAMPLES_PER_BASIS`)."""
    lo, hi = AUTO_BASIS_RANGE
    return {
        k: int(np.clip(round(np.median(v) / AUTO_SAMPLES_PER_BASIS), lo, hi))
        for k, v in durations.items()
    }


def _library(
    recordings,
    indices,
    stats: RecordingStatistics,
    rest: bool,
    n_basis,
    dt,
    sequences_given,
    columns: int | None = None,
):
    from .library import PrimitiveLibrary

    if n_basis == "auto":
        n_basis = auto_n_basis(stats.durations)
    elif isinstance(n_basis, str) or int(n_basis) != n_basis or n_basis < 2:
        raise ValueError(f"n_basis must be an integer >= 2 or 'auto'; got {n_basis!r}")
    nb_of = (lambda lab: n_basis[lab]) if isinstance(n_basis, dict) else (lambda lab: n_basis)
    recs = recordings.recordings
    demos: dict[str, list[np.ndarray]] = {}
    for i in indices:
        r = recs[i]
        n_seg = len(r.segments)
        for j, (s, e, lab) in enumerate(r.segments):
            seg = np.asarray(r.data[s:e], dtype=np.float64)
            if rest and (j == 0 or j == n_seg - 1):
                h, t = trim_rests(seg, min_keep=max(nb_of(lab), len(seg) // 3), columns=columns)
                if j == 0 and h:
                    seg = seg[h:]
                if j == n_seg - 1 and t:
                    seg = seg[: len(seg) - t]
            if len(seg) < nb_of(lab):
                continue  # reported below when a label ends up with too few
            demos.setdefault(lab, []).append(seg)
    for lab in [k for k, v in demos.items() if len(v) < 2]:
        warnings.warn(
            f"label {lab!r} has {len(demos[lab])} usable training segment(s) (at least 2 "
            f"of {nb_of(lab)}+ samples are needed); it is left out of the library",
            stacklevel=3,
        )
        del demos[lab]
    if not demos:
        raise ValueError(
            "no label of the training recordings has two segments long enough for a ProMP "
            f"(n_basis={n_basis}); no library can be built"
        )
    if isinstance(n_basis, dict):
        n_basis = {k: v for k, v in n_basis.items() if k in demos}

    def build(threshold):
        return PrimitiveLibrary(
            demos,
            space=recordings.space,
            dof_names=recordings.dof_names,
            dt=dt,
            n_basis=n_basis,
            threshold=threshold,
            source="training recordings",
        )

    ends = np.array([d[-1] for v in demos.values() for d in v])
    starts = np.array([d[0] for v in demos.values() for d in v])
    everything = 1.0 + 2.0 * float(np.linalg.norm(ends[:, None] - starts[None], axis=-1).max())
    if sequences_given:
        # the sequences come from the recordings: the graph is not walked
        return build(everything)
    try:
        return build(None)
    except ValueError as exc:
        if "no successor" not in str(exc):
            raise
        warnings.warn(
            f"{exc}; every transition is allowed instead (the last phase of a recording "
            "has no natural successor)",
            stacklevel=3,
        )
        return build(everything)


@dataclass
class StitchLikeResult:
    """Output of :func:`stitch_like`: trajectories, boundaries and labels."""

    X: list[np.ndarray]
    boundaries: list[np.ndarray]
    labels: list[list[str]]
    library: object
    stats: RecordingStatistics
    notes: list[str] = field(default_factory=list)


def stitch_like(
    recordings,
    indices=None,
    n_tasks: int = 400,
    seed: int = 0,
    options=("stats", "rest", "augment"),
    n_basis: int | str = "auto",
    dt: float | None = None,
    augment_config: AugmentConfig | None = None,
    position_columns: int | None = None,
) -> StitchLikeResult:
    """Stitched tasks from a library of some recordings' labelled segments.

    Parameters
    ----------
    recordings : RecordingSet
        All at one rate (see :func:`probseg.recordings.resample_recordings`).
    indices : sequence of int, optional
        The training recordings (default all). Nothing else is looked at.
    n_tasks : int
    seed : int
    options : str or sequence
        Subset of ``stats``, ``rest``, ``augment`` (see the module docstring;
        other options of :data:`TRANSFER_OPTIONS` are ignored here). Without
        ``stats`` the tasks follow Algorithm 1 (graph walk of 3-5
        primitives, uniform durations).
    n_basis : int or "auto"
        Basis functions per ProMP; ``"auto"`` scales them with each label's
        median segment length (:func:`auto_n_basis`).
    dt : float, optional
        Sampling period to assume (for recordings without one).
    augment_config : AugmentConfig, optional
        Default: :class:`AugmentConfig` with the noise measured in the
        recordings.
    position_columns : int, optional
        The recordings' first columns are positions and the rest extra
        signals, such as a measured force, that the ProMPs carry as further
        DoFs (see :func:`recording_statistics` and :func:`augment`).
        Default: every column is a position.
    """
    from .stitch import StitchConfig, stitch

    opts = set(parse_transfer(options))
    idx = list(range(len(recordings))) if indices is None else [int(i) for i in indices]
    if not idx:
        raise ValueError("stitch_like needs at least one training recording; indices is empty")
    if int(n_tasks) != n_tasks or n_tasks < 1:
        raise ValueError(f"n_tasks must be a positive integer; got {n_tasks}")
    dt = recordings.dt if dt is None else float(dt)
    stats = recording_statistics(recordings, idx, position_columns)
    lib = _library(
        recordings, idx, stats, "rest" in opts, n_basis, dt, "stats" in opts, position_columns
    )
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 7]))
    notes = []
    if "stats" in opts:
        known = set(lib.names)
        seqs = [[s for s in q if s in known] for q in stats.sequences]
        seqs = [q for q in seqs if q]
        if not seqs:
            raise ValueError("no training recording has a label that made it into the library")
        X, B, L = [], [], []
        # tasks one plan at a time through the generator's own sampler, with the
        # sequence and durations fixed here
        from .stitch import _Model

        cfg = StitchConfig(regime="rest").validate(lib)
        model = _Model(lib, cfg)
        plan_rng = np.random.default_rng(np.random.SeedSequence([int(seed), 11]))
        moving = _moving_durations(recordings, idx, "rest" in opts, position_columns)
        templates = [
            (q, dur) for q, dur in moving["per_recording"] if all(lab in known for lab in q)
        ]
        if "template" in opts and not templates:
            raise ValueError(
                "option 'template' needs a training recording whose labels are all in the "
                "library; none is"
            )
        for _ in range(int(n_tasks)):
            if "template" in opts:
                q, durs = _template_durations(templates, moving["durations"], lib, plan_rng)
            else:
                q = seqs[int(plan_rng.integers(len(seqs)))]
                durs = []
                for lab in q:
                    seen = moving["durations"][lab]
                    mu, sig = _log_normal(seen)
                    lo = max(lib.n_basis_of(lab), 2)
                    hi = max(lo, int(STATS_MAX_FACTOR * float(np.max(seen))))
                    d_ = int(round(np.exp(mu + sig * plan_rng.standard_normal())))
                    durs.append(min(hi, max(lo, d_)))
            if "smooth" in opts:
                x, b = _sample_task_smooth(
                    model, lib, [lib.index(s) for s in q], durs, plan_rng, position_columns
                )
            else:
                x, b = _with_holds(
                    lambda sq, du: _sample_task(model, lib, sq, du, plan_rng),
                    [lib.index(s) for s in q],
                    durs,
                )
            X.append(x)
            B.append(b)
            L.append(list(q))
    else:
        ds = stitch(lib, int(n_tasks), seed=int(seed), config=StitchConfig(regime="rest"))
        view = "cartesian"
        X = [np.asarray(ds[i][view], dtype=np.float64) for i in range(len(ds))]
        B = [np.asarray(b, dtype=np.int64) for b in ds.boundaries]
        L = [list(lab) for lab in ds.labels]
    if "rest" in opts:
        X, B = _add_rests(X, B, stats, rng)
    if "augment" in opts:
        acfg = augment_config or AugmentConfig(noise=stats.noise_level)
        out = [augment(x, b, acfg, rng, position_columns) for x, b in zip(X, B, strict=True)]
        X = [o[0] for o in out]
        B = [o[1] for o in out]
    elif stats.noise > 0:
        notes.append("no augmentation: stitched tasks carry no sensor noise")
    return StitchLikeResult(X, B, L, lib, stats, notes)


def _log_normal(d: np.ndarray) -> tuple[float, float]:
    """``(mu, sigma)`` of log durations (sigma floored at 0.1; 0.2 for one value)."""
    d = np.log(np.maximum(np.asarray(d, dtype=np.float64), 2.0))
    sig = float(d.std(ddof=1)) if len(d) > 1 else 0.2
    return float(d.mean()), max(sig, 0.1)


def _moving_durations(recordings, indices, rest: bool, columns: int | None = None) -> dict:
    """Segment durations without the rests that ``rest`` cuts off and puts back.

    With ``rest`` the first segment loses the recording's head rest and the
    last its tail rest (the rests are added again by :func:`_add_rests`), so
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


#: ``stats``: a drawn segment is at most this many times the longest segment of
#: its label in the recordings (a label that is long in one place and a few
#: samples long in another has a wide log-normal, whose tail would otherwise
#: give tasks of tens of thousands of samples)
STATS_MAX_FACTOR = 2.0

#: ``template``: spread of the log tempo of a whole task and of the log
#: duration of each of its segments (the per-segment spread is capped by the
#: label's own spread in the recordings)
TEMPLATE_TEMPO_SIGMA = 0.15
TEMPLATE_SEGMENT_SIGMA = 0.15


def _template_durations(templates, durations, lib, rng) -> tuple[list[str], list[int]]:
    """Sequence and durations of one training recording, stretched and jittered."""
    q, base = templates[int(rng.integers(len(templates)))]
    tempo = TEMPLATE_TEMPO_SIGMA * rng.standard_normal()
    out = []
    for lab, d0 in zip(q, base, strict=True):
        if d0 < max(lib.n_basis_of(lab), 2):
            # too short for the ProMP (e.g. a last phase of a few samples): a hold
            out.append(-max(1, int(round(d0 * np.exp(tempo)))))
            continue
        sig = min(TEMPLATE_SEGMENT_SIGMA, _log_normal(durations[lab])[1])
        d = d0 * np.exp(tempo + sig * rng.standard_normal())
        out.append(max(int(round(d)), lib.n_basis_of(lab), 2))
    return list(q), out


def _with_holds(sample, seq: list[int], durs: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """A task from ``sample(seq, durs)`` with every negative duration a hold.

    The pieces of non-negative duration are sampled as one task; a hold of
    ``-d`` samples then repeats the sample before it (the task's first
    sample when it comes first), which keeps the position continuous.
    """
    keep = [i for i, d in enumerate(durs) if d >= 0]
    if len(keep) == len(durs):
        return sample(seq, durs)
    if not keep:
        raise ValueError("a stitched task needs at least one segment that is not a hold")
    x, b = sample([seq[i] for i in keep], [durs[i] for i in keep])
    edges = np.concatenate([[0], b, [len(x)]]).astype(np.int64)
    pieces, j = [], 0
    for d in durs:
        if d >= 0:
            pieces.append(x[edges[j] : edges[j + 1]])
            j += 1
        else:
            base = pieces[-1][-1] if pieces else x[0]
            pieces.append(np.repeat(base[None], -int(d), axis=0))
    bounds = np.cumsum([len(p) for p in pieces])[:-1].astype(np.int64)
    return np.concatenate(pieces, axis=0), bounds


def _sample_task(model, lib, seq: list[int], durs: list[int], rng):
    """One task with a fixed primitive sequence and durations (rest regime)."""
    k_seq = np.asarray(seq)
    steps = np.asarray(durs, dtype=np.int64)
    n = len(seq)
    # junction laws of every pair, also for pairs the graph would not join
    starts, ends = _junction_points(model, seq, rng)
    plan = {
        "seqs": [k_seq],
        "steps": [steps],
        "overlaps": [np.ones(n - 1, dtype=np.int64)],
        "all_seq": k_seq,
        "all_steps": steps,
        "starts": starts,
        "ends": ends,
        "n_per": np.array([n]),
    }
    pieces = model.sample_pieces(plan, rng)
    tasks, bounds, _ = model.assemble(plan, pieces)
    kin = lib.kinematics()
    return np.asarray(kin.forward(tasks[0]), dtype=np.float64), bounds[0]


def _junction_points(model, seq: list[int], rng):
    """Start and end position of every piece: the generator's junction laws."""
    k_seq = np.asarray(seq)
    n = len(seq)
    d = model.start_mean.shape[1]
    eps = rng.standard_normal((n + 1, d))
    starts = np.empty((n, d))
    ends = np.empty((n, d))
    starts[0] = model.start_mean[k_seq[0]] + model.start_chol[k_seq[0]] @ eps[0]
    for i in range(1, n):
        a, b = k_seq[i - 1], k_seq[i]
        pe = np.linalg.inv(model.end_chol[a] @ model.end_chol[a].T)
        ps = np.linalg.inv(model.start_chol[b] @ model.start_chol[b].T)
        cov = np.linalg.inv(pe + ps)
        cov = 0.5 * (cov + cov.T)
        mean = cov @ (pe @ model.end_mean[a] + ps @ model.start_mean[b])
        starts[i] = mean + np.linalg.cholesky(cov) @ eps[i]
        ends[i - 1] = starts[i]
    ends[-1] = model.end_mean[k_seq[-1]] + model.end_chol[k_seq[-1]] @ eps[n]
    return starts, ends


def _sample_task_smooth(model, lib, seq: list[int], durs: list[int], rng, columns=None):
    """One task whose pieces join with continuous position *and* velocity.

    Piece ``i`` is its ProMP conditioned on its junction positions (as in
    Algorithm 1) and on a start velocity equal to the end velocity of piece
    ``i - 1`` (per sample); the first piece starts and the last ends at zero
    velocity. A negative duration is a hold
    of that many samples at the previous piece's end. With ``columns`` the
    velocities are those of the first ``columns`` DoFs (the positions) only:
    an extra signal such as a contact force is continuous at a junction but
    its rate may jump there, as it does when a tool touches a surface.
    """
    from .promp import ViaPoint, safe_cholesky

    starts, ends = _junction_points(model, seq, rng)
    kin = lib.kinematics()
    pieces: list[np.ndarray] = []
    bounds: list[int] = []
    vel = None
    pos = 0
    for i, (k, n) in enumerate(zip(seq, durs, strict=True)):
        if i > 0:
            bounds.append(pos)
        if n < 0:
            base = pieces[-1][-1] if pieces else starts[i]
            pieces.append(np.repeat(base[None], -n, axis=0))
            pos += -n
            vel = np.zeros_like(base)
            continue
        promp = model.samplers[k].promp
        vias = [ViaPoint(0.0, starts[i], 1e-8), ViaPoint(1.0, ends[i], 1e-8)]
        # a later piece starts one sample after the previous one's last
        # sample: it is drawn with n + 1 samples and its first one dropped
        m = n if not pieces else n + 1
        # per-sample velocity: d/dz divided by the samples per unit phase; a
        # task starts from rest and comes to rest at its end
        dofs = None if columns is None else tuple(range(int(columns)))
        v0 = np.zeros(starts.shape[1]) if vel is None else vel
        v0 = v0 if dofs is None else v0[list(dofs)]
        vias.append(ViaPoint(0.0, v0, 1e-10, "velocity", float(m - 1), dofs))
        if i == len(seq) - 1:
            vias.append(ViaPoint(1.0, np.zeros_like(v0), 1e-10, "velocity", float(m - 1), dofs))
        c = promp.condition(vias)
        chol = safe_cholesky(c.sigma_w_, "conditioned sigma_w", 1e-10)
        w = c.mu_w_ + chol @ rng.standard_normal(c.mu_w_.size)
        y = promp.basis(promp.phase(m)) @ w.reshape(promp.n_dofs, promp.n_basis).T
        if pieces:
            # displacements add, so the task is continuous in position
            y = (y - y[0] + pieces[-1][-1])[1:]
        pieces.append(y)
        vel = y[-1] - y[-2]
        pos += n
    q = np.concatenate(pieces, axis=0)
    return np.asarray(kin.forward(q), dtype=np.float64), np.asarray(bounds, dtype=np.int64)


def _add_rests(X, B, stats: RecordingStatistics, rng):
    """Rests of the recordings' lengths at the start and end, with their noise."""
    out_x, out_b = [], []
    for x, b in zip(X, B, strict=True):
        h = int(stats.head_rests[rng.integers(len(stats.head_rests))])
        t = int(stats.tail_rests[rng.integers(len(stats.tail_rests))])
        h = int(round(h * rng.uniform(0.6, 1.4)))
        t = int(round(t * rng.uniform(0.6, 1.4)))
        parts = [np.repeat(x[:1], h, axis=0), x, np.repeat(x[-1:], t, axis=0)]
        y = np.concatenate(parts, axis=0)
        if np.any(np.asarray(stats.noise_level) > 0) and (h or t):
            m = np.zeros(len(y), dtype=bool)
            m[:h] = True
            m[len(y) - t :] = True
            y[m] += stats.noise_level * rng.standard_normal((int(m.sum()), y.shape[1]))
        out_x.append(y)
        out_b.append(np.asarray(b, dtype=np.int64) + h)
    return out_x, out_b
