"""The neural detector's recordings pipeline: stitched training data, fine-tuning, decoding.

:func:`train_on_recordings` is :meth:`NeuralSegmenter.fit_recordings`: a
fold's training recordings give a library of labelled segments, StitchMP
tasks are stitched from it (with the data-side ``transfer`` options of
:func:`probseg.simreal.stitch_like`), the network is trained on them, and
then, as the detector's own options say, fine-tuned on augmented copies of
the recordings (``finetune``, :func:`finetune_on_recordings`), given the
recordings' label sequences and segment lengths for decoding (``decode``)
or its decision chosen on the recordings (``calibrate``). Nothing but the
recordings at the given indices is read.

Cartesian recordings (x y z, then extra signals such as a force) and joint
recordings (a person's joint angles, with or without a robot) go through the
same way: the detector's ``position_columns`` is resolved for the
recordings' space (:func:`~.inputs.position_columns_of`; ``"auto"``: x y z,
or every joint column), the tasks are stitched in the recordings' own space
(no forward kinematics), and the augmentation of joint recordings, stitched
or fine-tuned on, never rotates or tilts them and scales its offset by their
spread (:meth:`probseg.simreal.AugmentConfig.for_space`).
"""

from __future__ import annotations

import warnings

import numpy as np

from ...simreal import AugmentConfig, augment, stitch_like
from .decoding import sequence_grammar
from .ensemble import fit_members
from .inputs import position_columns_of
from .networks import torch_and_device
from .options import parse_transfer, stitching_options

__all__ = [
    "MIN_STITCHED_TASKS",
    "finetune_on_recordings",
    "stitched_corpus_size",
    "train_on_recordings",
]

#: the fewest tasks a ``stitched_steps`` bound leaves (a tenth of them validate)
MIN_STITCHED_TASKS = 20


def stitched_corpus_size(n_tasks: int, max_steps, lengths, dt, model_dt) -> tuple[int, str | None]:
    """Tasks to stitch under a bound on the corpus, and a note when it binds.

    The tasks of :func:`probseg.simreal.stitch_like` follow the training
    recordings (their label sequences and durations), so one task is
    estimated at the training recordings' mean length, in steps of the
    model's rate (``lengths`` in samples at ``dt``; the network runs at
    ``model_dt``). The corpus is cut to ``floor(max_steps / that)`` tasks,
    but never below :data:`MIN_STITCHED_TASKS` (nor above ``n_tasks``);
    ``max_steps=None`` leaves it unbounded.
    """
    n_tasks = int(n_tasks)
    if max_steps is None or not len(lengths):
        return n_tasks, None
    ratio = 1.0 if dt is None or model_dt is None else float(dt) / float(model_dt)
    per_task = max(1.0, float(np.mean(lengths)) * ratio)
    n = min(n_tasks, max(MIN_STITCHED_TASKS, int(max_steps // per_task)))
    if n == n_tasks:
        return n_tasks, None
    note = (
        f"stitched corpus bounded by stitched_steps={int(max_steps)}: {n} tasks instead of "
        f"{n_tasks} (about {per_task:.0f} model steps each, the training recordings' mean length)"
    )
    return n, note


def train_on_recordings(seg, recordings, indices=None, dt=None, n_stitched=None):
    """Fit ``seg`` on StitchMP tasks that follow labelled recordings (see ``fit_recordings``)."""
    seg._validate()
    opts = set(parse_transfer(seg.transfer))
    idx = list(range(len(recordings))) if indices is None else [int(i) for i in indices]
    if not idx:
        raise ValueError("fit_recordings needs at least one training recording")
    d = recordings.recordings[idx[0]].data.shape[1]
    space = recordings.space
    try:
        p = position_columns_of(seg.position_columns, d, space)
    except ValueError as exc:
        raise ValueError(f"{exc}; the recordings' columns: {recordings.dof_names}") from None
    dt_use = recordings.dt if recordings.dt is not None else dt
    for m, spec in enumerate(seg._member_specs()):
        if spec.get("signals", seg.signals) == "norm" and (d - p) % 3:
            raise ValueError(
                f'signals="norm" (ensemble member {m}) reads the columns after the {p} '
                f"positions as 3-vectors; the recordings have {d - p} such columns "
                f"({recordings.dof_names})"
            )
    real_x = [np.asarray(recordings.recordings[i].data, dtype=np.float64) for i in idx]
    real_b = [recordings.recordings[i].boundaries for i in idx]
    real_l = [recordings.recordings[i].labels for i in idx]
    if seg._is_ensemble():
        fit_members(seg, "fit_recordings", (recordings, idx, dt, n_stitched))
        seg.synthetic_val_f_ = seg.val_f_
        # the members agree on decode and calibrate (checked in _validate)
        head = set(parse_transfer(seg._member_specs()[0].get("transfer", seg.transfer)))
        if "calibrate" in head and seg.grammar_ is None:
            seg.calibrate(real_x, real_b, dt=dt_use)
        return seg
    seg.members_ = []
    n_tasks, bound_note = stitched_corpus_size(
        int(n_stitched or seg.stitched_n),
        seg.stitched_steps,
        [len(x) for x in real_x],
        dt_use,
        seg.model_dt,
    )
    seg.n_stitched_ = n_tasks
    if bound_note:
        warnings.warn(bound_note, stacklevel=3)
    gen = stitch_like(
        recordings,
        idx,
        n_tasks=n_tasks,
        seed=seg.seed,
        options=stitching_options(opts),
        dt=dt_use,
        position_columns=p,
    )
    # the "periodic" features for "auto": real speeds differ in scale from
    # stitched ones, and a periodic phase must be told from the reach before it
    seg._fit_with(gen.X, gen.boundaries, gen.labels, dt_use, auto_features="periodic", space=space)
    seg.transfer_notes_ = list(gen.notes) + ([bound_note] if bound_note else [])
    seg.synthetic_val_f_ = seg.val_f_
    if "finetune" in opts and seg.finetune_epochs > 0:
        finetune_on_recordings(seg, gen, real_x, real_b, real_l, dt_use, n_tasks)
    if "decode" in opts:
        ratio = 1.0 if dt_use is None or seg.model_dt_ is None else dt_use / seg.model_dt_
        seg.grammar_ = sequence_grammar(
            real_l, real_b, [len(x) for x in real_x], ratio, seg.classes_, seg.duration_prior
        )
    if "calibrate" in opts and seg.grammar_ is None:
        seg.calibrate(real_x, real_b, dt=dt_use)
    return seg


def finetune_on_recordings(seg, gen, real_x, real_b, real_l, dt, n_stitched=None) -> None:
    """Train ``seg``'s network ``finetune_epochs`` more epochs on augmented recordings.

    Every training recording gives ``n_stitched // (2 * len(real_x))``
    augmented copies (``n_stitched``: the tasks stitched, default the
    ``stitched_n`` setting) (at the noise level measured in them, with the changes
    of their space, :meth:`AugmentConfig.for_space`; a copy that lost a
    boundary is dropped), mixed with as many of the stitched tasks ``gen``;
    the learning rate is a third of ``lr``, and the epoch with the best F on
    the recordings themselves is kept.
    """
    torch, device = torch_and_device(seg.threads, seg.device)
    rng = np.random.default_rng(np.random.SeedSequence([seg.seed, 3]))
    st = gen.stats
    acfg = AugmentConfig.for_space(st.space, st.noise_level, st.spread)
    p = seg._positions()
    n_copies = max(1, int(n_stitched or seg.stitched_n) // (2 * len(real_x)))
    fx, fb, fl = [], [], []
    for x, b, lab in zip(real_x, real_b, real_l, strict=True):
        for _ in range(n_copies):
            y, nb = augment(x, b, acfg, rng, p, st.space)
            if len(nb) == len(b):
                fx.append(y)
                fb.append(nb)
                fl.append(lab)
    keep = rng.permutation(len(gen.X))[: len(fx)]
    fx += [gen.X[i] for i in keep]
    fb += [gen.boundaries[i] for i in keep]
    fl += [gen.labels[i] for i in keep]
    _, Bm = seg._at_model_rate(fx, fb, dt)
    feats = seg._standardised_features(fx, dt)
    targets, classes = seg._training_targets(feats, Bm, fl)
    _, vb = seg._at_model_rate(real_x, real_b, dt)
    state = seg._train_loop(
        seg.net_,
        feats,
        targets,
        classes,
        seg._standardised_features(real_x, dt),
        vb,
        int(seg.finetune_epochs),
        seg.lr / 3,
        None,
        "fine-tuning",
        torch,
        device,
    )
    seg.history_ = seg.history_ + state["history"]
