"""The ProMP library of a bin-feature HSMM's segmentation: ``to_library``.

``em_stationary`` and ``em_changepoint`` model bins of a recording, not the
trajectory inside a segment, so unlike ``em_hsmm`` they hold no ProMPs of
their own. Their states are still the primitives of the demonstrations (a
training label each, or the states that EM found without labels), and their
segmentation cuts a demonstration into them. :func:`segmentation_library`
turns that segmentation into a :class:`~probseg.library.PrimitiveLibrary`:

1. the fitted model cuts the given recordings (its Viterbi segmentation) and
   names every segment by its state (``predict`` and ``predict_labels``);
2. every state becomes a primitive, and every one of its segments a
   demonstration; its ProMP is fitted to them by ridge regression
   (:func:`probseg.library.library_from_recordings`: segments shorter than
   ``n_basis`` samples are skipped, states with fewer than ``min_demos``
   segments are left out, each with a warning);
3. the transition graph is the library's own (end-to-start distances of the
   demonstrations); where a state only ends recordings (a last phase) and
   so has no successor under the automatic threshold, the threshold is
   raised to the least value that gives every primitive one, with a
   warning (as ``em_hsmm``'s ``to_library`` does);
4. the model's own first-state and transition probabilities (and, for
   its log-normal durations, their parameters in bins of ``bin_samples``
   samples) are kept in ``settings["segmentation"]``.

The library is one of real segments, at the recordings' rate; StitchMP
(:func:`probseg.stitch.stitch`) samples new tasks from it, and its ProMPs can
be conditioned and sampled like those of any library. From a model fitted
without labels, no label is used anywhere.
"""

from __future__ import annotations

import json
import warnings

import numpy as np

__all__ = ["segmentation_library"]


def _recordings_of(seg, X, dt, space, dof_names, robot):
    """``X`` (a RecordingSet or a list of arrays) as names, data, one rate and the set's fields."""
    from ...recording_set import Recording, RecordingSet, resample_recordings

    if isinstance(X, RecordingSet):
        if space is not None or dof_names is not None or robot is not None:
            raise ValueError(
                "space, dof_names and robot come from the RecordingSet; give them only with "
                "a list of arrays"
            )
        rates = {X.dt_of(r) for r in X.recordings}
        if len(rates) > 1:  # one library rate: the fitted model's (as fit_recordings does)
            if seg.dt_ is None:
                raise ValueError(
                    f"the recordings have several rates ({sorted(rates, key=str)}) and the "
                    "model has none to bring them to; resample them first "
                    "(probseg.recording_set.resample_recordings)"
                )
            src = [Recording(r.name, r.data, r.segments, X.dt_of(r)) for r in X.recordings]
            X = resample_recordings(RecordingSet(src, seg.dt_, X.space, X.dof_names, X.robot))
            rates = {seg.dt_}
        recs = X.recordings
        dt_use = rates.pop()
        dt_use = dt if dt_use is None else dt_use
        return [r.name for r in recs], [r.data for r in recs], dt_use, X.space, X.dof_names, X.robot
    d = int(seg.n_dofs_)
    names = list(dof_names) if dof_names is not None else [f"dof{i}" for i in range(d)]
    if len(names) != d:
        raise ValueError(f"dof_names must name the {d} columns of X; got {len(names)} names")
    dt_use = dt if dt is not None else seg.dt_
    return None, X, dt_use, space or "cartesian", names, robot  # X is checked by the caller


def segmentation_library(
    seg,
    X,
    dt=None,
    *,
    space: str | None = None,
    dof_names=None,
    robot: str | None = None,
    n_basis: int = 20,
    min_demos: int = 2,
    **library_kwargs,
):
    """The library of ``seg``'s segmentation of ``X`` (module docstring).

    Parameters
    ----------
    seg : StationaryHSMMSegmenter or ChangepointHSMMSegmenter
        Fitted.
    X : RecordingSet or list of ndarray (T_i, D)
        The demonstrations to cut (typically the training recordings). A
        RecordingSet gives its rate, space, column names and robot.
    dt : float, optional
        Sampling period of ``X`` (default: the set's, else the fitted one).
    space, dof_names, robot : optional
        For a list of arrays: the library's space (default ``"cartesian"``),
        column names (default ``dof0, dof1, ...``) and kinematics spec.
    n_basis : int
        Basis functions per ProMP; shorter segments are skipped.
    min_demos : int
        Fewest segments a state needs to become a primitive (>= 2).
    **library_kwargs
        Further :class:`~probseg.library.PrimitiveLibrary` settings
        (``threshold``, ``threshold_factor``, ``promp_kwargs``, ...).

    Raises
    ------
    ValueError
        ``X`` has another column count (``NotFittedError`` before a fit); ``min_demos``
        or ``n_basis`` out of range; no state has ``min_demos`` usable
        segments.
    """
    from ...library import library_from_recordings
    from ...recording_set import Recording, RecordingSet

    seg._check_fitted()
    if isinstance(min_demos, bool) or int(min_demos) != min_demos or min_demos < 2:
        raise ValueError(f"min_demos must be an integer >= 2; got {min_demos!r}")
    if isinstance(n_basis, bool) or int(n_basis) != n_basis or n_basis < 2:
        raise ValueError(f"n_basis must be an integer >= 2; got {n_basis!r}")
    for key in ("indices", "space", "dof_names", "dt", "robot", "source", "settings"):
        if key in library_kwargs:
            raise ValueError(f"to_library sets {key!r} itself; it is not a library setting here")
    names, data, dt_use, space_use, cols, robot_use = _recordings_of(
        seg, X, dt, space, dof_names, robot
    )
    # the segments become demonstrations: NaN stretches filled (or refused) as in predict
    data = seg._check_X(data, n_dofs=seg.n_dofs_, dt=dt_use)
    names = names or [f"demo{i}" for i in range(len(data))]
    bounds = seg.predict(data, dt=dt_use)
    labels = seg.predict_labels(data, dt=dt_use)
    recs = []
    for name, x, b, lab in zip(names, data, bounds, labels, strict=True):
        if len(lab) != len(b) + 1:  # an internal inconsistency, never a user's input
            raise RuntimeError(
                f"{name}: {len(b)} boundaries but {len(lab)} segment labels from the model"
            )
        recs.append(Recording.from_boundaries(name, np.asarray(x), b, labels=lab, dt=dt_use))
    cut = RecordingSet(recs, dt=dt_use, space=space_use, dof_names=cols, robot=robot_use)
    model = type(seg).__name__
    fitted = seg._model()  # every engine's model has the chain; log-normal ones the durations
    chain = {  # probabilities, not their logs: a forbidden transition's log is not JSON
        "first": np.exp(np.asarray(fitted.log_pi)).tolist(),
        "transition": np.exp(np.asarray(fitted.log_a)).tolist(),
    }
    for key, attr in (("dur_mu_bins", "dur_mu"), ("dur_sigma", "dur_sigma")):
        if getattr(fitted, attr, None) is not None:
            chain[key] = np.asarray(getattr(fitted, attr)).tolist()
    settings = {
        "segmentation": {
            "model": model,
            "states": list(seg.state_names_),
            **chain,
            "bin_samples": int(seg.bin_samples_),
            "params": json.loads(json.dumps(seg.get_params(), default=str)),
        }
    }
    common = dict(
        min_demos=int(min_demos),
        n_basis=int(n_basis),
        source=f"segments cut by probseg.segmenters.em_hsmm {model}",
        settings=settings,
    )
    try:
        return library_from_recordings(cut, **common, **library_kwargs)
    except ValueError as exc:
        if "threshold" in library_kwargs or "no successor" not in str(exc):
            raise
    # a state that only ends recordings (a last phase) has no successor under the
    # automatic threshold: raise it to the least that gives every primitive one
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the skipped segments were named above
        wide = library_from_recordings(cut, **common, **library_kwargs, threshold=1e300)
        least = 1.001 * float(wide.distances.min(axis=1).max())
        lib = library_from_recordings(cut, **common, **library_kwargs, threshold=least)
    warnings.warn(
        f"some primitive had no successor under the automatic transition threshold; "
        f"it was raised to {least:.4g}, the least that gives every primitive one",
        stacklevel=3,
    )
    return lib
