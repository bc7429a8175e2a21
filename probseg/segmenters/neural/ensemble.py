"""Ensembles of the neural detector: members, their training, the mixture of their outputs.

An ensemble trains several networks, each with its own seed and, when
:data:`MEMBER_SETTINGS` says so, its own features, ``transfer`` options or
training settings, and averages their probabilities: the boundary
probability and the label distribution of every step are the means of the
members' (:func:`mix_outputs`), and the decision (threshold and minimum
distance, or the sequence decoding) reads the mixture. Members are trained
in this process or, with ``n_jobs > 1``, in worker processes, each of which
returns its learned state.
"""

from __future__ import annotations

import numpy as np

__all__ = ["MEMBER_SETTINGS", "fit_member", "fit_members", "member_specs", "mix_outputs"]

#: settings an ``ensemble`` member may set for itself; the others (rate,
#: margin, decoding) are the ensemble's
MEMBER_SETTINGS = (
    "seed",
    "features",
    "signals",
    "transfer",
    "width",
    "dropout",
    "target_sigma",
    "pos_weight",
    "label_weight",
    "epochs",
    "lr",
    "weight_decay",
    "stitched_n",
    "finetune_epochs",
)


def member_specs(ensemble, seed: int) -> list[dict]:
    """The overrides of every member of ``ensemble`` (validated); seeds from ``seed``."""
    e = ensemble
    if isinstance(e, bool) or not isinstance(e, (int, np.integer, list, tuple)):
        raise ValueError(f"ensemble must be a positive integer or a list of dicts; got {e!r}")
    if isinstance(e, (int, np.integer)):
        if e < 1:
            raise ValueError(f"ensemble must be a positive integer; got {e!r}")
        return [{"seed": seed + m} for m in range(int(e))]
    if not e:
        raise ValueError("ensemble: an empty list has no members")
    out = []
    for m, d in enumerate(e):
        if not isinstance(d, dict):
            raise ValueError(f"ensemble[{m}] must be a dict of settings; got {d!r}")
        bad = sorted(set(d) - set(MEMBER_SETTINGS))
        if bad:
            raise ValueError(
                f"ensemble[{m}]: {bad} cannot differ between members; a member may set "
                f"{list(MEMBER_SETTINGS)}"
            )
        out.append({"seed": seed + m, **d})
    return out


def mix_outputs(outs: list[np.ndarray]) -> np.ndarray:
    """Network outputs (boundary logit, label logits) of an averaged ensemble.

    The boundary probabilities and the label probabilities of the members
    are averaged (a mixture), and returned in the same form: the logit of
    the mean boundary probability, and log mean label probabilities (valid
    logits of the mean distribution).
    """
    stack = np.stack([np.asarray(o, dtype=np.float64) for o in outs])  # (M, 1 + K, T)
    log_m = np.log(len(outs))
    # log of the mean of sigmoid(z) and of 1 - sigmoid(z), stably
    lp = np.logaddexp.reduce(-np.logaddexp(0.0, -stack[:, 0]), axis=0) - log_m
    lq = np.logaddexp.reduce(-np.logaddexp(0.0, stack[:, 0]), axis=0) - log_m
    rows = [lp - lq]
    if stack.shape[1] > 1:
        z = stack[:, 1:]
        logp = z - np.logaddexp.reduce(z, axis=1, keepdims=True)
        rows.extend(np.logaddexp.reduce(logp, axis=0) - log_m)
    return np.vstack(rows)


def fit_member(job, in_process: bool = False):
    """Fit one ensemble member; in a worker process, return its state to rebuild it.

    ``job`` is ``(cls, params, how, data, kwargs)``: the member is
    ``cls(**params)``, trained by its method ``how`` on ``data`` with the
    keyword arguments ``kwargs``.
    """
    cls, params, how, data, kwargs = job
    c = cls(**params)
    getattr(c, how)(*data, **kwargs)
    if in_process:
        return c
    js, arrays = c._get_state()
    return js, arrays, c._val_split


def fit_members(seg, how: str, data: tuple, kwargs: dict | None = None) -> None:
    """Train every member of the ensemble ``seg`` and adopt member 0's learned state.

    ``how`` is ``"fit"`` (``data``: validated trajectories, boundaries,
    labels, dt; every member holds out the validation split of the
    ensemble's seed) or ``"fit_recordings"`` (``data``: its arguments; every
    member stitches its own tasks and splits them by its own seed). Members
    train in ``n_jobs`` processes. The decision threshold and minimum
    distance are chosen for the mixture on member 0's validation split.
    ``kwargs`` go to every member's ``how`` (with ``"fit"``: the data's
    ``space``, see ``NeuralSegmenter._fit_with``).
    """
    jobs = []
    for m, spec in enumerate(seg._member_specs()):
        params = {**seg.get_params(), "ensemble": 1, "n_jobs": 1, **spec}
        if seg.checkpoint:
            params["checkpoint"] = f"{seg.checkpoint}.member{m}"
        if int(seg.n_jobs) > 1 and params["threads"] is None:
            params["threads"] = 1  # one core per member process
        if how == "fit":  # fit() on the shared data, split as the ensemble's seed says
            kw = {"split_seed": seg.seed, **(kwargs or {})}
            jobs.append((type(seg), params, "_fit_with", data, kw))
        else:
            jobs.append((type(seg), params, how, data, dict(kwargs or {})))
    if int(seg.n_jobs) == 1:
        members = [fit_member(job, in_process=True) for job in jobs]
    else:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        workers = min(int(seg.n_jobs), len(jobs))
        with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as ex:
            states = list(ex.map(fit_member, jobs))
        members = []
        for (cls, params, *_), (js, arrays, val_split) in zip(jobs, states, strict=True):
            c = cls(**{**params, "threads": seg.threads})  # predicts in this process
            c._set_state(js, arrays)
            c._val_split = val_split
            members.append(c)
    head = members[0]
    for m, c in enumerate(members[1:], start=1):
        if c.classes_ != head.classes_:
            raise ValueError(
                f"ensemble member {m} learned the labels {c.classes_}, member 0 "
                f"{head.classes_}; members must see the same labels"
            )
    for k, v in vars(head).items():
        if k.endswith("_") and not k.startswith("_"):
            setattr(seg, k, v)
    seg.members_ = members  # the outputs are theirs (member 0's settings may differ)
    # the mixture's decision, on member 0's validation split
    Xv, Bv = head._val_split
    seg.threshold_, seg.min_distance_, seg.val_f_ = seg._tuned_decision(Xv, seg.model_dt_, Bv)
    seg.calibrated_on_ = "validation split of member 0's training data"
