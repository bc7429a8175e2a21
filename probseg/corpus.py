"""A deliberately varied synthetic corpus of labelled movements.

A boundary detector meant for movements it has never seen is trained on
data that vary in everything a recording may vary in, so that what it
learns is where one movement ends and the next begins, not the look of one
library. :func:`general_corpus` mixes

* **random ProMP libraries** (:func:`random_library`): every primitive a
  smooth point-to-point movement between random end points with random
  bumps, some of them oscillations (strokes, circles) of a few cycles; 1 to
  20 channels;
* the **built-in libraries** (the sandwich scene in joint and Cartesian
  space, the LASA handwriting shapes), seen through random linear mixtures
  of their channels, so that their channel count and units vary too;

and tasks from **random task grammars**: random primitive sequences of 2 to
8 segments, meeting at rest or with continuous velocity
(:class:`probseg.planning.TaskPlan` ``smooth``), some with holds (pauses that
are segments of their own). Every task then gets rests of random length at
its start and end, a random tempo, time warp and amplitude per channel
(:func:`probseg.simreal.augment`), and sensor noise from none to heavy
(relative to each channel's spread).

All of it is drawn from one seed; the same seed gives the same corpus.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .library import PrimitiveLibrary, load_library
from .planning import EndpointLaws, plan_sequence
from .simreal.augment import AugmentConfig, augment
from .stitch import Renderer, StitchConfig, stitch

__all__ = ["CorpusConfig", "general_corpus", "random_library"]

#: overlap of two blended neighbours as a fraction of the shorter one (``blend_share``),
#: the range of StitchMP's ``blend`` regime
BLEND_OVERLAP = (0.2, 0.4)


@dataclass
class CorpusConfig:
    """Ranges of :func:`general_corpus` (every range inclusive, drawn uniformly).

    Attributes
    ----------
    dt : float
        Sampling period of the corpus (seconds).
    channels : (int, int)
        Channels of a task.
    primitives : (int, int)
        Primitives of a random library.
    segments : (int, int)
        Segments of a task.
    duration_s : (float, float)
        Mean duration of a primitive (seconds).
    rest_s : (float, float)
        Rest at the start and at the end of a task (seconds).
    noise : tuple of float
        Noise levels (standard deviation relative to each channel's spread),
        one drawn per task.
    builtin_fraction : float
        Share of tasks from the built-in libraries.
    smooth_fraction : float
        Share of tasks whose segments join with continuous velocity.
    hold_fraction : float
        Share of tasks with a hold between two segments.
    periodic_fraction : float
        Share of the primitives of a random library that oscillate.
    blend_share : float
        Share of the random-library tasks (those without velocity-continuous
        junctions and without a hold) whose neighbours overlap and add their
        displacements, as StitchMP's ``blend`` regime does (overlap 20-40 % of
        the shorter piece, the boundary at its middle). 0 (default) leaves the
        corpus of the shipped detector as it was; the built-in libraries
        bring blended sandwich tasks either way.
    """

    dt: float = 0.02
    channels: tuple[int, int] = (1, 20)
    primitives: tuple[int, int] = (3, 8)
    segments: tuple[int, int] = (2, 8)
    duration_s: tuple[float, float] = (0.5, 4.0)
    rest_s: tuple[float, float] = (0.0, 2.5)
    noise: tuple = (0.0, 0.002, 0.01, 0.03, 0.1)
    builtin_fraction: float = 0.3
    smooth_fraction: float = 0.5
    hold_fraction: float = 0.15
    periodic_fraction: float = 0.3
    blend_share: float = 0.0

    def validate(self) -> CorpusConfig:
        for name in ("channels", "primitives", "segments"):
            lo, hi = getattr(self, name)
            if int(lo) != lo or int(hi) != hi or not 1 <= lo <= hi:
                raise ValueError(f"{name} must be integers 1 <= min <= max; got {(lo, hi)}")
        for name in ("duration_s", "rest_s"):
            lo, hi = getattr(self, name)
            if not 0 <= lo <= hi:
                raise ValueError(f"{name} must satisfy 0 <= min <= max; got {(lo, hi)}")
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"dt must be a positive number of seconds; got {self.dt}")
        for name in (
            "builtin_fraction",
            "smooth_fraction",
            "hold_fraction",
            "periodic_fraction",
            "blend_share",
        ):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"{name} must lie in [0, 1]; got {v}")
        if not self.noise or any(not (np.isfinite(v) and v >= 0) for v in self.noise):
            raise ValueError(f"noise must list levels >= 0; got {self.noise}")
        return self


def _bump(z: np.ndarray, rng, n_dofs: int, scale: float) -> np.ndarray:
    """A smooth deviation that vanishes with zero slope at both ends, ``(len(z), D)``."""
    window = np.sin(np.pi * z)[:, None] ** 2
    centres = rng.uniform(0.2, 0.8, 3)
    width = rng.uniform(0.08, 0.25, 3)
    amp = scale * rng.standard_normal((3, n_dofs))
    shape = np.exp(-0.5 * ((z[:, None] - centres[None]) / width[None]) ** 2)
    return window * (shape @ amp)


def _oscillation(z: np.ndarray, rng, n_dofs: int, scale: float) -> np.ndarray:
    """A few cycles of a stroke or a circle in random directions, faded in and out."""
    cycles = rng.uniform(2.0, 6.0)
    window = np.sin(np.pi * z)[:, None] ** 0.5
    a, b = rng.standard_normal(n_dofs), rng.standard_normal(n_dofs)
    phase = 2 * np.pi * cycles * z[:, None]
    return scale * window * (np.sin(phase) * a + (rng.random() < 0.5) * np.cos(phase) * b)


def random_library(
    rng: np.random.Generator,
    n_dofs: int,
    n_primitives: int,
    dt: float,
    duration_s=(0.5, 4.0),
    periodic_fraction: float = 0.3,
    n_demos: int = 6,
) -> PrimitiveLibrary:
    """A library of random smooth primitives in ``n_dofs`` channels (Cartesian-like space).

    Every primitive moves between two random points (a minimum-jerk path,
    about unit distance), with random bumps or, for a share
    ``periodic_fraction`` of the primitives, an oscillation of a few cycles
    on top; its demonstrations vary the end points, the bumps' size and the
    duration (a factor in [0.8, 1.25] around a mean drawn in ``duration_s``).
    """
    demos: dict[str, list[np.ndarray]] = {}
    for k in range(int(n_primitives)):
        a = rng.standard_normal(n_dofs)
        step = rng.standard_normal(n_dofs)
        b = a + step / max(np.linalg.norm(step), 1e-9) * rng.uniform(0.3, 1.5)
        mean_n = max(12, int(rng.uniform(*duration_s) / dt))
        periodic = rng.random() < periodic_fraction
        seed_shape = int(rng.integers(2**31))
        out = []
        for _ in range(n_demos):
            n = max(12, int(round(mean_n * rng.uniform(0.8, 1.25))))
            z = np.linspace(0.0, 1.0, n)
            s = (10 * z**3 - 15 * z**4 + 6 * z**5)[:, None]
            a_i = a + 0.03 * rng.standard_normal(n_dofs)
            b_i = b + 0.03 * rng.standard_normal(n_dofs)
            shape_rng = np.random.default_rng(seed_shape)  # the same shape in every demo
            size = 1.0 + 0.1 * rng.standard_normal()
            if periodic:
                dev = _oscillation(z, shape_rng, n_dofs, 0.3 * size)
            else:
                dev = _bump(z, shape_rng, n_dofs, 0.25 * size)
            out.append(a_i + (b_i - a_i) * s + dev)
        demos[f"r{k}"] = out
    n_basis = {k: int(np.clip(np.median([len(d) for d in v]) / 6, 8, 30)) for k, v in demos.items()}
    names = [f"c{j}" for j in range(n_dofs)]
    return PrimitiveLibrary(
        demos,
        "cartesian",
        names,
        dt=dt,
        n_basis=n_basis,
        threshold=1e6,  # every transition: the grammar is drawn separately
        source="probseg.corpus.random_library",
    )


def _random_plan(lib, laws, cfg: CorpusConfig, rng):
    n = int(rng.integers(cfg.segments[0], cfg.segments[1] + 1))
    seq = [int(rng.integers(lib.n_primitives)) for _ in range(n)]
    durs, holds = [], []
    for k in seq:
        seen = lib.durations(lib.names[k])
        durs.append(
            int(max(lib.n_basis_of(lib.names[k]), rng.choice(seen) * rng.uniform(0.8, 1.2)))
        )
        holds.append(False)
    if n >= 3 and rng.random() < cfg.hold_fraction:
        i = int(rng.integers(1, n - 1))
        holds[i] = True
        durs[i] = max(2, int(rng.uniform(0.2, 1.5) / cfg.dt))
    smooth = rng.random() < cfg.smooth_fraction
    plan = plan_sequence(laws, seq, durs, rng, holds, smooth)
    # drawn only when asked for, so that the default corpus keeps its random stream
    if cfg.blend_share > 0 and n > 1 and not smooth and not any(holds):
        if rng.random() < cfg.blend_share:
            d = plan.durations
            f = rng.uniform(*BLEND_OVERLAP, size=n - 1)
            plan.overlaps = np.maximum(1, np.floor(f * np.minimum(d[:-1], d[1:]))).astype(np.int64)
    return plan


def _with_rests(x, b, cfg: CorpusConfig, rng):
    h = int(rng.uniform(*cfg.rest_s) / cfg.dt)
    t = int(rng.uniform(*cfg.rest_s) / cfg.dt)
    y = np.concatenate([np.repeat(x[:1], h, axis=0), x, np.repeat(x[-1:], t, axis=0)])
    return y, np.asarray(b, dtype=np.int64) + h


def _finish(x, b, cfg: CorpusConfig, rng, n_channels: int):
    """Mix the channels to ``n_channels``, add rests, augment and add noise."""
    d = x.shape[1]
    if n_channels != d or rng.random() < 0.5:
        mix = rng.standard_normal((d, n_channels)) / np.sqrt(d)
        x = x @ mix
    x, b = _with_rests(x, b, cfg, rng)
    spread = x.std(axis=0) + 1e-9
    x = (x - x.mean(axis=0)) / spread.mean() * rng.uniform(0.2, 5.0)
    acfg = AugmentConfig(
        warp=0.15,
        speed=(0.7, 1.4),
        amplitude=(0.7, 1.4),
        rotation_deg=0.0,
        tilt_deg=0.0,
        offset=0.0,
    )
    x, b = augment(x, b, acfg, rng)
    level = float(rng.choice(np.asarray(cfg.noise, dtype=np.float64)))
    if level > 0:
        x = x + level * (x.std(axis=0) + 1e-9) * rng.standard_normal(x.shape)
    return x, b


def general_corpus(n_tasks: int, seed: int = 0, config: CorpusConfig | None = None):
    """``n_tasks`` varied labelled tasks at ``config.dt``.

    Returns
    -------
    X : list of ndarray, shape (T_i, D_i)
        ``D_i`` varies between tasks (``config.channels``).
    boundaries : list of ndarray of int64
    sources : list of str
        Where each task comes from (``"random"``, ``"sandwich-joint"``, ...).
    """
    cfg = (config or CorpusConfig()).validate()
    if int(n_tasks) != n_tasks or n_tasks < 1:
        raise ValueError(f"n_tasks must be a positive integer; got {n_tasks}")
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 2027]))
    n_builtin = int(round(cfg.builtin_fraction * n_tasks))
    X, B, S = [], [], []
    # the built-in libraries, stitched by Algorithm 1 at the corpus rate
    builtin = []
    if n_builtin:
        for name, regime in (("sandwich", "rest"), ("sandwich", "blend"), ("lasa", "rest")):
            lib = load_library(name, seed=int(rng.integers(1000)))
            ds = stitch(
                lib,
                max(1, n_builtin // 3 + 1),
                seed=int(rng.integers(2**31)),
                config=StitchConfig(regime=regime, dt=cfg.dt),
                dtype=np.float64,
            )
            for view in ds.view_names:
                for x, b in zip(ds.trajectories(view), ds.boundaries, strict=True):
                    builtin.append((np.asarray(x, dtype=np.float64), b, f"{name}-{view}"))
        order = rng.permutation(len(builtin))[:n_builtin]
        for i in order:
            x, b, src = builtin[int(i)]
            c = int(rng.integers(cfg.channels[0], cfg.channels[1] + 1))
            x, b = _finish(x, b, cfg, rng, c)
            X.append(x)
            B.append(b)
            S.append(src)
    # random libraries, a few tasks each
    while len(X) < n_tasks:
        c = int(rng.integers(cfg.channels[0], cfg.channels[1] + 1))
        k = int(rng.integers(cfg.primitives[0], cfg.primitives[1] + 1))
        lib = random_library(rng, c, k, cfg.dt, cfg.duration_s, cfg.periodic_fraction)
        laws = EndpointLaws(lib)
        renderer = Renderer(lib, StitchConfig().validate(lib))
        for _ in range(min(8, n_tasks - len(X))):
            plan = _random_plan(lib, laws, cfg, rng)
            (x,), (b,), _ = renderer.render([plan], rng)
            x, b = _finish(x, b, cfg, rng, c)
            X.append(x)
            B.append(b)
            S.append("random")
    order = rng.permutation(len(X))
    return [X[i] for i in order], [B[i] for i in order], [S[i] for i in order]
