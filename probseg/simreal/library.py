"""A primitive library from the labelled segments of a fold's training recordings."""

from __future__ import annotations

import warnings

import numpy as np

from ..library import PrimitiveLibrary
from .statistics import RecordingStatistics, trim_rests

__all__ = ["AUTO_BASIS_RANGE", "AUTO_SAMPLES_PER_BASIS", "auto_n_basis", "fold_library"]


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


def fold_library(
    recordings,
    indices,
    stats: RecordingStatistics,
    rest: bool,
    n_basis,
    dt,
    sequences_given,
    columns: int | None = None,
) -> PrimitiveLibrary:
    """A library of the labelled segments of some recordings (a fold's training side).

    Parameters
    ----------
    recordings : RecordingSet
    indices : sequence of int
        The recordings whose segments are demonstrations.
    stats : RecordingStatistics
        Of the same recordings (``n_basis="auto"`` reads the durations).
    rest : bool
        Cut the rests off the first and last segment of every recording.
    n_basis : int, dict or "auto"
        Basis functions per ProMP (one for all, one per label, or scaled with
        each label's median segment length by :func:`auto_n_basis`).
    dt : float or None
    sequences_given : bool
        The tasks will follow the recordings' label sequences: every
        transition is allowed. Otherwise the graph is built from the
        segments' ends; when a label has no successor, every transition is
        allowed, with a warning.
    columns : int, optional
        Position columns (rests are measured on them).

    Labels with fewer than two segments long enough for their basis are left
    out with a warning.
    """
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
