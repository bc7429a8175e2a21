"""Stitched training data that look like given labelled recordings.

A detector trained on StitchMP tasks meets real recordings that differ from
ProMP samples: the recordings follow one task structure (reach, work,
retract), rest before and after moving, carry sensor noise and are performed
at another speed each time. This package builds, from the *training*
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
    recordings. Rotation and tilt are for Cartesian recordings only: joint
    recordings (a person's joint angles) are never rotated, and their
    offset is a fraction of every column's spread
    (:meth:`AugmentConfig.for_space`).

``splice``
    Half of the tasks (:data:`~probseg.simreal.splice.SPLICE_SHARE`) made of
    the training recordings' own labelled segments in new orders, at new
    tempi, joined continuously in position and velocity
    (:mod:`.splice`): for segments that are many movements each (a
    person's activities, repeated strokes), which a ProMP averages away.

Any recordings go through: Cartesian positions (then, with
``position_columns``, extra signals such as a force) or joint angles with or
without a robot. The tasks are stitched in the recordings' own space, with
no forward kinematics.

Modules: :mod:`.statistics` measures what the options use
(:func:`recording_statistics`); :mod:`.library` builds the fold's primitive
library; :mod:`.tasks` plans (:class:`RecordingPlanner`) and renders
the tasks (:func:`stitch_like`); :mod:`.splice` joins the recordings' own
segments (``splice``); :mod:`.augment` changes any labelled trajectory (also
the recordings themselves, when a detector is fine-tuned on them).
"""

from .augment import RELATIVE_OFFSET, SPATIAL_SPACES, AugmentConfig, augment
from .library import AUTO_BASIS_RANGE, AUTO_SAMPLES_PER_BASIS, auto_n_basis, fold_library
from .splice import JUNCTION_S, SPLICE_SHARE, junction, splice_tasks
from .statistics import (
    RecordingStatistics,
    log_normal,
    moving_durations,
    recording_statistics,
    rest_mask,
    trim_rests,
)
from .tasks import (
    STITCH_OPTIONS,
    RecordingPlanner,
    StitchLikeResult,
    add_rests,
    parse_options,
    stitch_like,
)

__all__ = [
    "AUTO_BASIS_RANGE",
    "AUTO_SAMPLES_PER_BASIS",
    "RELATIVE_OFFSET",
    "SPATIAL_SPACES",
    "STITCH_OPTIONS",
    "JUNCTION_S",
    "SPLICE_SHARE",
    "AugmentConfig",
    "RecordingPlanner",
    "RecordingStatistics",
    "StitchLikeResult",
    "add_rests",
    "augment",
    "auto_n_basis",
    "fold_library",
    "junction",
    "log_normal",
    "moving_durations",
    "parse_options",
    "recording_statistics",
    "rest_mask",
    "splice_tasks",
    "stitch_like",
    "trim_rests",
]
