"""Stitched tasks that follow the statistics of some labelled recordings.

:func:`stitch_like` builds a library from the training recordings' labelled
segments (:func:`probseg.simreal.library.fold_library`), plans tasks (either
Algorithm 1's random walk, or :class:`RecordingPlanner`: the recordings' own
label sequences and durations), renders the plans with
:class:`probseg.stitch.Renderer`, and finally puts rests back at the ends and
augments (:func:`add_rests`, :func:`probseg.simreal.augment.augment`). The
options are named in :data:`STITCH_OPTIONS` (see the package docstring).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..library import PrimitiveLibrary
from ..planning import EndpointLaws, plan_sequence
from ..stitch import Renderer, StitchConfig, stitch
from .augment import AugmentConfig, augment
from .library import fold_library
from .splice import SPLICE_SHARE, splice_tasks
from .statistics import RecordingStatistics, log_normal, moving_durations, recording_statistics

__all__ = [
    "STATS_MAX_FACTOR",
    "STITCH_OPTIONS",
    "TEMPLATE_SEGMENT_SIGMA",
    "TEMPLATE_TEMPO_SIGMA",
    "RecordingPlanner",
    "StitchLikeResult",
    "add_rests",
    "parse_options",
    "stitch_like",
]

#: options of :func:`stitch_like` (see the package docstring)
STITCH_OPTIONS = ("stats", "template", "smooth", "rest", "augment", "splice")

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


def parse_options(text, allowed=STITCH_OPTIONS, what: str = "stitch option") -> tuple[str, ...]:
    """``"stats,rest"`` / ``"all"`` / ``"none"`` / a sequence -> option tuple in ``allowed`` order.

    ``"all"`` adds every option of ``allowed``; an option outside ``allowed``
    is a ValueError that names it (``what`` opens the message).
    """
    if text is None:
        return ()
    if isinstance(text, str):
        items = [s.strip() for s in text.split(",") if s.strip()]
    else:
        items = [str(s).strip() for s in text]
    out: set[str] = set()
    for it in items:
        if it == "all":
            out |= set(allowed)
        elif it == "none":
            continue
        elif it in allowed:
            out.add(it)
        else:
            raise ValueError(
                f"{what} {it!r} is unknown; expected a comma-separated subset of "
                f"{tuple(allowed)}, 'all' or 'none'"
            )
    return tuple(o for o in allowed if o in out)


@dataclass
class StitchLikeResult:
    """Output of :func:`stitch_like`: trajectories, boundaries and labels."""

    X: list[np.ndarray]
    boundaries: list[np.ndarray]
    labels: list[list[str]]
    library: object
    stats: RecordingStatistics
    notes: list[str] = field(default_factory=list)


class RecordingPlanner:
    """Task plans that follow the label sequences and durations of recordings.

    ``stats``: a label sequence of one training recording, drawn at random,
    and for every segment a duration from a log-normal fitted to that
    label's segment durations, between the ProMP's basis size and
    :data:`STATS_MAX_FACTOR` times the longest seen.

    ``template``: the label sequence *and* the segment durations of one
    training recording, stretched by a random tempo and jittered per segment
    (:data:`TEMPLATE_TEMPO_SIGMA`, :data:`TEMPLATE_SEGMENT_SIGMA`), so the
    durations keep their correlations and their place in the task. A
    segment too short for its ProMP becomes a hold of its own length; a
    segment whose label is not in the library (seen too rarely) is left out,
    as in ``stats``, and its neighbours meet.

    Parameters
    ----------
    library : PrimitiveLibrary
    sequences : list of list of str
        Label sequences of the recordings (``stats``).
    moving : dict
        :func:`probseg.simreal.statistics.moving_durations` of the recordings.
    template : bool
    smooth : bool
        Plans with continuous junction velocities (:class:`probseg.planning.TaskPlan`).
    velocity_columns : int, optional
    """

    def __init__(
        self,
        library: PrimitiveLibrary,
        sequences,
        moving: dict,
        template: bool = False,
        smooth: bool = False,
        velocity_columns: int | None = None,
    ) -> None:
        self.library = library
        self.laws = EndpointLaws(library)
        known = set(library.names)
        seqs = [[s for s in q if s in known] for q in sequences]
        self.sequences = [q for q in seqs if q]
        if not self.sequences:
            raise ValueError("no training recording has a label that made it into the library")
        self.durations = moving["durations"]
        # a label that did not make it into the library (too few segments) is left
        # out of a template, as it is of the sequences: its neighbours then meet
        self.templates = []
        for q, dur in moving["per_recording"]:
            keep = [(lab, d) for lab, d in zip(q, dur, strict=True) if lab in known]
            if keep:
                self.templates.append(([lab for lab, _ in keep], [d for _, d in keep]))
        self.template = bool(template)
        self.smooth = bool(smooth)
        self.velocity_columns = velocity_columns

    def _stats_durations(self, rng) -> tuple[list[str], list[int], list[bool]]:
        lib = self.library
        q = self.sequences[int(rng.integers(len(self.sequences)))]
        durs = []
        for lab in q:
            seen = self.durations[lab]
            mu, sig = log_normal(seen)
            lo = max(lib.n_basis_of(lab), 2)
            hi = max(lo, int(STATS_MAX_FACTOR * float(np.max(seen))))
            d_ = int(round(np.exp(mu + sig * rng.standard_normal())))
            durs.append(min(hi, max(lo, d_)))
        return list(q), durs, [False] * len(q)

    def _template_durations(self, rng) -> tuple[list[str], list[int], list[bool]]:
        lib = self.library
        q, base = self.templates[int(rng.integers(len(self.templates)))]
        tempo = TEMPLATE_TEMPO_SIGMA * rng.standard_normal()
        durs, holds = [], []
        for lab, d0 in zip(q, base, strict=True):
            if d0 < max(lib.n_basis_of(lab), 2):
                # too short for the ProMP (e.g. a last phase of a few samples): a hold
                durs.append(max(1, int(round(d0 * np.exp(tempo)))))
                holds.append(True)
                continue
            sig = min(TEMPLATE_SEGMENT_SIGMA, log_normal(self.durations[lab])[1])
            d = d0 * np.exp(tempo + sig * rng.standard_normal())
            durs.append(max(int(round(d)), lib.n_basis_of(lab), 2))
            holds.append(False)
        return list(q), durs, holds

    def plan(self, rng: np.random.Generator):
        """One task plan (sequence, durations, holds and junctions from ``rng``)."""
        if self.template:
            q, durs, holds = self._template_durations(rng)
        else:
            q, durs, holds = self._stats_durations(rng)
        seq = [self.library.index(s) for s in q]
        return plan_sequence(self.laws, seq, durs, rng, holds, self.smooth, self.velocity_columns)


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
        Subset of :data:`STITCH_OPTIONS` (see the package docstring).
        Without ``stats`` the tasks follow Algorithm 1 (graph walk of 3-5
        primitives, uniform durations).
    n_basis : int or "auto"
        Basis functions per ProMP; ``"auto"`` scales them with each label's
        median segment length (:func:`probseg.simreal.library.auto_n_basis`).
    dt : float, optional
        Sampling period to assume (for recordings without one).
    augment_config : AugmentConfig, optional
        Default: :meth:`AugmentConfig.for_space` of the recordings' space
        with the noise measured in them: for Cartesian recordings the
        Cartesian defaults; for joint recordings no rotation or tilt and an
        offset scaled by every column's spread. Whatever the config, joint
        recordings are never rotated or tilted (:func:`augment`, ``space``).
    position_columns : int, optional
        The recordings' first columns are positions and the rest extra
        signals, such as a measured force, that the ProMPs carry as further
        DoFs. Default: every column is a position.

    The tasks are in the recordings' own space, columns and units: the
    library of their segments is stitched without forward kinematics (a
    library of joint recordings has no robot, and its tasks stay joint
    angles; see :meth:`probseg.library.PrimitiveLibrary.kinematics`).
    """
    opts = set(parse_options(options))
    idx = list(range(len(recordings))) if indices is None else [int(i) for i in indices]
    if not idx:
        raise ValueError("stitch_like needs at least one training recording; indices is empty")
    if int(n_tasks) != n_tasks or n_tasks < 1:
        raise ValueError(f"n_tasks must be a positive integer; got {n_tasks}")
    dt = recordings.dt if dt is None else float(dt)
    stats = recording_statistics(recordings, idx, position_columns)
    lib = fold_library(
        recordings, idx, stats, "rest" in opts, n_basis, dt, "stats" in opts, position_columns
    )
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 7]))
    notes = []
    n_splice = int(round(SPLICE_SHARE * int(n_tasks))) if "splice" in opts else 0
    n_promp = int(n_tasks) - n_splice
    if n_promp == 0:
        X, B, L = [], [], []
    elif "stats" in opts:
        planner = RecordingPlanner(
            lib,
            stats.sequences,
            moving_durations(recordings, idx, "rest" in opts, position_columns),
            template="template" in opts,
            smooth="smooth" in opts,
            velocity_columns=position_columns,
        )
        renderer = Renderer(lib, StitchConfig(regime="rest").validate(lib))
        plan_rng = np.random.default_rng(np.random.SeedSequence([int(seed), 11]))
        X, B, L = [], [], []
        for _ in range(n_promp):
            tasks, bounds, labels = renderer.render([planner.plan(plan_rng)], plan_rng)
            # the recordings' own space: no kinematics (a float64 copy)
            X.append(np.array(tasks[0], dtype=np.float64))
            B.append(bounds[0])
            L.append(labels[0])
    else:
        ds = stitch(lib, n_promp, seed=int(seed), config=StitchConfig(regime="rest"))
        X = [np.asarray(x, dtype=np.float64) for x in ds.trajectories(lib.space)]
        B = [np.asarray(b, dtype=np.int64) for b in ds.boundaries]
        L = [list(lab) for lab in ds.labels]
    if n_splice:
        splice_rng = np.random.default_rng(np.random.SeedSequence([int(seed), 13]))
        Xs, Bs, Ls = splice_tasks(recordings, idx, n_splice, splice_rng, dt)
        X, B, L = X + Xs, B + Bs, L + Ls
    if "rest" in opts:
        X, B = add_rests(X, B, stats, rng)
    if "augment" in opts:
        acfg = augment_config or AugmentConfig.for_space(
            stats.space, stats.noise_level, stats.spread
        )
        out = [
            augment(x, b, acfg, rng, position_columns, stats.space)
            for x, b in zip(X, B, strict=True)
        ]
        X = [o[0] for o in out]
        B = [o[1] for o in out]
        if augment_config is None and not np.any(np.asarray(stats.noise_level) > 0):
            notes.append(
                "fewer than 20 rest samples in every training recording: no sensor noise "
                "measured, and none added by the augmentation"
            )
    elif stats.noise > 0:
        notes.append("no augmentation: stitched tasks carry no sensor noise")
    return StitchLikeResult(X, B, L, lib, stats, notes)


def add_rests(X, B, stats: RecordingStatistics, rng):
    """Rests of the recordings' lengths at the start and end, with their noise.

    Every task gets a head and a tail rest of a length drawn from the
    recordings' rests, scaled by a factor uniform in [0.6, 1.4]; the rest
    samples carry the sensor noise measured in the recordings.
    """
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
