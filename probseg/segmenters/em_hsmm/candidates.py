"""Candidate cut points: a generous superset of the segment boundaries.

Lioutikov et al. (2017) restrict the boundaries of their segmentation to a
set of candidates found by a cheap heuristic, so that the sum over all
segmentations is exact and fast. The lattice stays exact whatever the
candidates are; they only decide which segmentations exist. Sources (the
``candidates`` setting of :class:`~probseg.segmenters.em_hsmm.EMHSMMSegmenter`):

``"speed"`` (the default)
    Local minima of the smoothed speed (after Fod, Matarić & Jenkins 2002),
    with a deliberately generous threshold, optionally joined by the
    zero-velocity crossings of the single DoFs:

    1. velocity: derivative of a Gaussian-smoothed trajectory
       (``scipy.ndimage.gaussian_filter1d(order=1)``, ``smooth`` samples; 0
       means central differences);
    2. speed ``v(t)`` (Euclidean norm over the DoFs), normalised by its 95th
       percentile over the trajectory, ``s(t) = v(t) / q``;
    3. candidates: local minima of ``s`` (a plateau counts once, at its
       middle) with ``s <= threshold``, ranked from the lowest speed up; with
       ``crossings=True`` also every sample where the velocity of at least one
       DoF changes sign.

    Where consecutive primitives blend without a pause the speed does not
    drop at the boundary, and this source misses it.
``"kinematic"``
    The speed minima and three more ranked lists, from the same smoothed
    velocity ``v`` and acceleration ``a`` (second derivative of the Gaussian),
    at samples that move (``s >= 0.02``): the local minima and the local
    maxima of ``|a|`` (at a blended boundary the braking of one primitive and
    the start of the next cancel: ``|a|`` has a minimum there), and the peaks
    of the direction change rate ``|a_perp| / (|v| + 0.05 q)`` (``a_perp`` the
    part of ``a`` normal to ``v``: the curvature times the speed, bounded at
    low speed). Each list is ranked by the prominence of its extrema
    (:func:`scipy.signal.peak_prominences`).
``"grid"``
    Every ``spacing`` samples, ranked coarse to fine (the multiples of the
    largest power of two first), so that a cap leaves a coarser regular
    grid. A segment spans at most ``max_span`` gaps of the lattice, so dense
    sources need ``max_span * spacing`` at least the longest segment (and a
    ``max_duration`` keeps the lattice small).
a model file
    The path of a saved probseg segmenter with ``predict_proba`` (for example
    a :class:`~probseg.segmenters.neural.NeuralSegmenter` trained on stitched
    tasks): the peaks of its boundary probability at or above
    ``proposal_threshold``, ranked by probability. The hybrid of the two
    methods (the network proposes, the exact E-step decides) is
    ``["speed", "model.npz"]``: these peaks plus the speed minima. The model
    file alone gives the peaks only: on blended boundaries the EM objective
    prefers cuts at the speed minima, about 0.3 s before the boundaries,
    whenever they are on the lattice (``docs/measured/em-hsmm``).
``"pretrained"``
    The model source with the detector shipped with the package
    (:meth:`NeuralSegmenter.pretrained <probseg.segmenters.neural.NeuralSegmenter.pretrained>`,
    trained on synthetic tasks only): a model file that needs no training.
a list
    The union of several sources, at most one model file among them.

The union: cuts closer than ``spacing`` samples to either end are dropped;
the lists are interleaved by rank (the first of every list, in the order the
sources are given, then the second of every list, ...) and accepted in that
order, each suppressing any later one within ``spacing`` samples, until
``max_candidates`` are kept. Cuts that must be on the lattice (``forced``:
the training boundaries of the semi-supervised fit) are accepted before all
others, whatever the spacing and the cap.

A trajectory that never moves (``q = 0``) has no candidates from the
movement sources: it is one segment (the grid still cuts it).
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.signal import find_peaks

from probseg.signal import normalised_speed, peaks_to_boundaries, select_spaced, velocity

__all__ = [
    "SOURCES",
    "CandidateSources",
    "candidate_cuts",
    "grid_points",
    "kinematic_extrema",
    "load_proposal",
    "parse_sources",
    "proba_peaks",
    "PRETRAINED",
    "proposal_from_bytes",
    "read_proposal",
    "select_cuts",
    "sources_of",
    "speed_minima",
]

#: the named candidate sources (anything else in ``candidates`` is a model file)
SOURCES = ("speed", "kinematic", "grid")
#: the name of the detector shipped with the package as a model source (``candidates="pretrained"``)
PRETRAINED = "pretrained"
#: normalised speed under which a sample counts as at rest (kinematic source)
MOVING = 0.02
#: speed (fraction of ``q``) added to the denominator of the direction change rate
DIRECTION_FLOOR = 0.05

_EMPTY = np.zeros(0, dtype=np.int64)


# ------------------------------------------------------------------ sources
def speed_minima(x: np.ndarray, threshold: float, smooth: float, crossings=False) -> np.ndarray:
    """Speed minima (and crossings) of one trajectory, ranked from the lowest speed up.

    Parameters
    ----------
    x : ndarray, shape (T, D)
    threshold : float
        Speed threshold as a fraction of the trajectory's speed scale.
    smooth : float
        Gaussian smoothing of the velocity, standard deviation in samples.
    crossings : bool
        Add the zero-velocity crossings of single DoFs.

    Returns
    -------
    ndarray of int64
        Sample indices, highest priority first.
    """
    s = normalised_speed(x, smooth)
    if len(x) < 3 or not np.isfinite(s).all():
        return _EMPTY
    cand = peaks_to_boundaries(-s, threshold=-float(threshold), min_distance=1)
    if crossings:
        v = velocity(x, smooth)
        flips = np.flatnonzero(np.any(v[1:] * v[:-1] < 0, axis=1)) + 1
        cand = np.union1d(cand, flips)
    return cand[np.argsort(s[cand], kind="stable")].astype(np.int64)


def _acceleration(x: np.ndarray, sigma: float) -> np.ndarray:
    if sigma > 0:
        return gaussian_filter1d(x, sigma, axis=0, order=2, mode="nearest")
    return np.gradient(np.gradient(x, axis=0), axis=0)


def _ranked_peaks(f: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """Local maxima of ``f`` where ``keep``, ranked by prominence (largest first)."""
    peaks, props = find_peaks(f, prominence=(None, None))
    ok = keep[peaks]
    peaks, prom = peaks[ok], props["prominences"][ok]
    return peaks[np.argsort(-prom, kind="stable")].astype(np.int64)


def kinematic_extrema(x: np.ndarray, threshold: float, smooth: float, crossings=False) -> list:
    """The ranked lists of the ``"kinematic"`` source (see the module docstring).

    Returns
    -------
    list of ndarray of int64
        Speed minima, minima of ``|a|``, maxima of ``|a|``, peaks of the
        direction change rate; each highest priority first.
    """
    x = np.asarray(x, dtype=np.float64)
    out = [speed_minima(x, threshold, smooth, crossings)]
    if len(x) < 3:
        return out + [_EMPTY] * 3
    v = velocity(x, smooth)
    sp = np.linalg.norm(v, axis=1)
    q = float(np.percentile(sp, 95.0))
    if not q > 0:
        return out + [_EMPTY] * 3
    a = _acceleration(x, smooth)
    acc = np.linalg.norm(a, axis=1) / q
    moving = sp / q >= MOVING
    u = v / np.maximum(sp, 1e-300)[:, None]
    a_perp = a - np.sum(a * u, axis=1)[:, None] * u
    rate = np.linalg.norm(a_perp, axis=1) / (sp + DIRECTION_FLOOR * q)
    out.append(_ranked_peaks(-acc, moving))
    out.append(_ranked_peaks(acc, moving))
    out.append(_ranked_peaks(rate, moving))
    return out


def grid_points(t: int, spacing: int) -> np.ndarray:
    """Every ``spacing`` samples of ``(0, t)``, ranked coarse to fine.

    Point ``i * spacing`` ranks by the largest power of two dividing ``i``
    (larger first), then from left to right.
    """
    spacing = max(1, int(spacing))
    i = np.arange(1, (int(t) - 1) // spacing + 1, dtype=np.int64)
    if len(i) == 0:
        return _EMPTY
    twos = (i & -i).astype(np.int64)  # the largest power of two dividing i
    order = np.lexsort((i, -twos))
    return (i[order] * spacing).astype(np.int64)


def proba_peaks(proba: np.ndarray, threshold: float) -> np.ndarray:
    """Peaks of a boundary probability at or above ``threshold``, most probable first."""
    p = np.asarray(proba, dtype=np.float64).reshape(-1)
    cand = peaks_to_boundaries(p, threshold=float(threshold), min_distance=1)
    return cand[np.argsort(-p[cand], kind="stable")].astype(np.int64)


# -------------------------------------------------------------------- union
def select_cuts(
    ranked: list,
    t: int,
    spacing: int,
    max_candidates: int,
    forced: np.ndarray | None = None,
) -> np.ndarray:
    """The union of ranked candidate lists (see the module docstring).

    Parameters
    ----------
    ranked : list of ndarray of int
        Candidate lists, each highest priority first.
    t : int
        Length of the trajectory.
    spacing : int
        Minimum distance between two accepted candidates and to the ends.
    max_candidates : int
        Cap on the candidates (forced ones included; all forced ones are kept).
    forced : ndarray of int, optional
        Interior cuts accepted first, exempt from the spacing and the cap.

    Returns
    -------
    ndarray of int64
        Sorted interior cuts.
    """
    lists = [np.asarray(r, dtype=np.int64) for r in ranked]
    lists = [r[(r >= spacing) & (r <= t - spacing)] for r in lists]
    taken = [] if forced is None else sorted({int(c) for c in forced if 0 < c < t})
    cap = max(int(max_candidates), len(taken))
    depth = max((len(r) for r in lists), default=0)
    # interleaved by rank: every list's first, then every list's second, ...
    flat = np.array(
        [int(r[rank]) for rank in range(depth) for r in lists if rank < len(r)], dtype=np.int64
    )
    return select_spaced(flat, np.arange(len(flat)), spacing, cap, accepted=taken)


def candidate_cuts(
    x: np.ndarray,
    threshold: float,
    spacing: int,
    smooth: float,
    max_candidates: int,
    crossings: bool = False,
) -> np.ndarray:
    """Candidate boundaries of one trajectory from the speed source alone.

    Parameters
    ----------
    x : ndarray, shape (T, D)
    threshold : float
        Speed threshold as a fraction of the trajectory's speed scale.
    spacing : int
        Minimum distance in samples between two candidates and to the ends.
    smooth : float
        Gaussian smoothing of the velocity, standard deviation in samples.
    max_candidates : int
        Cap on the number of candidates.
    crossings : bool
        Add the zero-velocity crossings of single DoFs.

    Returns
    -------
    ndarray of int64, shape (n_candidates,)
        Sorted interior indices ``spacing <= c <= T - spacing``.
    """
    ranked = speed_minima(x, threshold, smooth, crossings)
    return select_cuts([ranked], len(x), spacing, max_candidates)


# ---------------------------------------------------------------- settings
def parse_sources(spec) -> tuple[list[str], str | None]:
    """The named sources and the model file of a ``candidates`` setting.

    Returns
    -------
    names : list of str
        Named sources (:data:`SOURCES`), in the order given, without repeats.
    model : str or None
        The path of the model file, if one is named.

    Raises
    ------
    ValueError
        An empty list, an entry that is neither a source name nor a path to
        a ``.npz`` file or an existing file, or more than one model file.
    """
    items = [spec] if isinstance(spec, str | os.PathLike) else spec
    if not isinstance(items, list | tuple) or len(items) == 0:
        raise ValueError(
            f"candidates must be a source name {SOURCES}, the path of a saved model file, "
            f"or a non-empty list of them; got {spec!r}"
        )
    names: list[str] = []
    models: list[str] = []
    for item in items:
        if not isinstance(item, str):
            # settings are saved as JSON: a path object would not survive save()
            raise ValueError(f"candidates: {item!r} is not a source name or a path given as a str")
        text = item
        if text in SOURCES:
            if text not in names:
                names.append(text)
        elif text == PRETRAINED or text.endswith(".npz") or Path(text).is_file():
            if text not in models:
                models.append(text)
        else:
            raise ValueError(
                f"candidates: unknown source {text!r}; expected one of {', '.join(SOURCES)}, "
                f"{PRETRAINED!r} (the shipped detector), a list of them, or the path of a "
                "saved probseg model file (.npz) with predict_proba"
            )
    if len(models) > 1:
        raise ValueError(f"candidates: at most one model file; got {models}")
    return names, (models[0] if models else None)


def _check_proposal(seg, name: str, setting: str = "candidates"):
    if not getattr(seg, "has_proba", False):
        raise ValueError(
            f"{setting}: model file {name} holds a {type(seg).__name__}, which has no "
            "predict_proba; the model source needs a boundary probability"
        )
    return seg


def load_proposal(path) -> tuple[object, bytes]:
    """A saved segmenter with ``predict_proba`` and the bytes of its file.

    Raises
    ------
    ValueError
        The file does not exist (a :class:`~probseg._io.MissingFileError`),
        is not a saved probseg segmenter, or its segmenter has no
        ``predict_proba``; the message names the file.
    """
    from probseg._io import MissingFileError
    from probseg.segmenters.base import Segmenter

    if str(path) == PRETRAINED:
        return _load_pretrained()
    path = Path(path)
    if not path.is_file():
        raise MissingFileError(f"candidates: model file {path} does not exist")
    blob = path.read_bytes()
    try:
        seg = Segmenter.load(path)
    except ValueError as exc:
        raise ValueError(f"candidates: model file {path} cannot be used: {exc}") from None
    return _check_proposal(seg, str(path)), blob


def _load_pretrained() -> tuple[object, bytes]:
    """The detector shipped with the package (``candidates="pretrained"``) and its bytes."""
    from importlib import resources

    from probseg.segmenters.base import Segmenter

    res = resources.files("probseg.segmenters.neural.pretrained").joinpath("general.npz")
    if not res.is_file():
        raise ValueError(
            f"candidates={PRETRAINED!r}: the shipped detector is missing from this "
            f"installation ({res}); write it with python -m benchmarks.pretrain"
        )
    with resources.as_file(res) as path:
        blob = Path(path).read_bytes()
        seg = Segmenter.load(path)
    return _check_proposal(seg, PRETRAINED), blob


def proposal_from_bytes(blob: bytes, name: str = "stored proposal model", setting="candidates"):
    """The segmenter of a model file's bytes (kept inside a saved EM model).

    ``setting`` names the setting the file came from in the errors.
    """
    from probseg.segmenters.base import Segmenter

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "proposal.npz"
        path.write_bytes(bytes(blob))
        try:
            seg = Segmenter.load(path)
        except ValueError as exc:
            raise ValueError(f"{setting}: model file {name} cannot be used: {exc}") from None
    return _check_proposal(seg, name, setting)


def digest(blob: bytes) -> str:
    """SHA-256 of a model file's bytes (recorded beside them)."""
    return hashlib.sha256(bytes(blob)).hexdigest()


@dataclass
class CandidateSources:
    """Resolved candidate settings of one segmenter (samples, not seconds).

    Attributes
    ----------
    names : list of str
        Named sources.
    threshold, spacing, smooth, max_candidates, crossings
        As in :func:`candidate_cuts`.
    columns : int or None
        Only the first this many columns give the candidates.
    proposal : Segmenter or None
        The model of the model-file source.
    proposal_threshold : float
        Lowest peak of its boundary probability that is a candidate.
    """

    names: list
    threshold: float
    spacing: int
    smooth: float
    max_candidates: int
    crossings: bool = False
    columns: int | None = None
    proposal: object | None = None
    proposal_threshold: float = 0.05
    proposal_name: str = field(default="")

    def ranked(self, x: np.ndarray, proba: np.ndarray | None = None) -> list:
        """The ranked lists of every source for one trajectory (columns already cut)."""
        th, sm, cr = self.threshold, self.smooth, self.crossings
        out: list = []
        for name in self.names:
            if name == "speed":
                out.append(speed_minima(x, th, sm, cr))
            elif name == "kinematic":
                out.extend(kinematic_extrema(x, th, sm, cr))
            else:
                out.append(grid_points(len(x), self.spacing))
        if proba is not None:
            out.append(proba_peaks(proba, self.proposal_threshold))
        return out

    def candidate_columns(self, X: list) -> list:
        """The columns of every trajectory that give the candidates (``columns``, or all)."""
        c = self.columns
        if c is not None and c > X[0].shape[1]:
            raise ValueError(
                f"candidate_columns={c} but the trajectories have {X[0].shape[1]} columns"
            )
        return [x if c is None else x[:, :c] for x in X]

    def cuts(self, X: list, dt: float | None = None, forced: list | None = None) -> list:
        """Candidate cuts of every trajectory of ``X`` (list of ``(T, D)`` arrays).

        ``dt`` is the data's sampling period (for the model file's
        ``predict_proba``); ``forced`` one array of cuts per trajectory that
        must be on the lattice.
        """
        Xc = self.candidate_columns(X)
        probas = [None] * len(Xc)
        if self.proposal is not None:
            seg = self.proposal
            want = getattr(seg, "n_dofs_", None)
            if not getattr(seg, "any_dofs", False) and want is not None and want != Xc[0].shape[1]:
                raise ValueError(
                    f"candidates: model file {self.proposal_name} was fitted on {want} DoFs, "
                    f"the candidate columns have {Xc[0].shape[1]}"
                )
            probas = seg.predict_proba(Xc, dt=dt)
        out = []
        for i, (x, p) in enumerate(zip(Xc, probas, strict=True)):
            f = None if forced is None else forced[i]
            out.append(select_cuts(self.ranked(x, p), len(x), self.spacing, self.max_candidates, f))
        return out


def read_proposal(spec) -> tuple[object | None, np.ndarray | None, str | None]:
    """The model of a ``candidates`` setting's model file, its bytes (uint8) and their hash.

    ``(None, None, None)`` when the setting names no model file.
    """
    _, model = parse_sources(spec)
    if model is None:
        return None, None, None
    seg, blob = load_proposal(model)
    return seg, np.frombuffer(blob, dtype=np.uint8).copy(), digest(blob)


def sources_of(seg) -> CandidateSources:
    """The candidate sources of a fitted (or fitting) EM/HSMM segmenter.

    The model file's segmenter is rebuilt from the bytes the segmenter holds
    (``proposal_model_``), never from the path, and cached on it.
    """
    names, model = parse_sources(seg.candidates)
    prop = None
    if model is not None:
        prop = getattr(seg, "_proposal", None)
        if prop is None:
            blob = getattr(seg, "proposal_model_", None)
            if blob is None:
                raise ValueError(
                    f"candidates names the model file {model} but this model holds no "
                    "proposal model; refit it"
                )
            prop = seg._proposal = proposal_from_bytes(np.asarray(blob).tobytes(), model)
    return CandidateSources(
        names,
        float(seg.candidate_threshold),
        int(seg.spacing_),
        float(seg.smooth_),
        int(seg.max_candidates),
        bool(seg.crossings),
        seg.candidate_columns,
        prop,
        float(seg.proposal_threshold),
        model or "",
    )
