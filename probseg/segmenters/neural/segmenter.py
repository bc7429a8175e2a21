"""The neural boundary detector, :class:`NeuralSegmenter`: settings, fit, prediction, files.

The method is described in the package docstring
(:mod:`probseg.segmenters.neural`); this module holds the class, which
trains with :class:`~.training.TrainingMixin`, builds its network from
:mod:`.networks` and its inputs from :mod:`.inputs`, decodes with
:mod:`.decoding`, averages ensembles with :mod:`.ensemble` and runs the
recordings pipeline of :mod:`.recordings`.
"""

from __future__ import annotations

from importlib.resources import as_file
from pathlib import Path

import numpy as np

from ..._validation import seconds_to_samples
from ..base import Segmenter, checked_boundaries, peaks_to_boundaries, resample
from .activity import activity_at_rate
from .decoding import decode_outputs
from .ensemble import fit_members, member_specs, mix_outputs
from .general import features, n_features, pretrained_path, warm_start_state
from .inputs import POSITION_COLUMNS, position_columns_of
from .networks import (
    boundary_proba,
    boundary_probabilities,
    build_net,
    label_log_proba,
    network_outputs,
    torch_and_device,
)
from .options import check_settings
from .recordings import train_on_recordings
from .training import TrainingMixin, tune_decision

__all__ = ["NeuralSegmenter"]

#: prefix of the network's weights among the arrays of a saved model
_WEIGHTS_PREFIX = "weights/"
#: prefix of ensemble member ``m``'s arrays: ``member{m}/``
_MEMBER_PREFIX = "member"


class NeuralSegmenter(TrainingMixin, Segmenter):
    """Neural boundary detector trained on labelled (e.g. stitched) trajectories.

    Parameters
    ----------
    arch : {"tcn", "bigru"}
        Network type (see :mod:`probseg.segmenters.neural.networks`).
    width, depth, kernel : int
        Channels, number of residual blocks (TCN: dilations ``2**i``) and
        kernel size; for ``bigru`` ``width`` is the hidden size (both
        directions) and ``depth // 3`` the number of layers.
    dropout : float
    model_dt : float or None
        Rate the network runs at (seconds); input at another rate is
        resampled. None: the training data's rate.
    target_sigma : float
        Width of the smoothed boundary target, in model samples.
    pos_weight : float
        Weight of the positive part of the loss.
    label_weight : float
        Weight of the primitive-classification loss (used when labels are
        given at fit time).
    epochs, batch_size, lr, weight_decay, patience : training settings
        Early stopping after ``patience`` epochs without a better validation F.
    val_fraction : float
        Share of the training trajectories held out for validation, threshold
        and minimum-distance choice.
    margin_s : float
        Margin of the validation F-score (seconds; samples when no dt).
    threads : int or None
        torch threads (None: leave torch's setting).
    device : {"auto", "cpu", "cuda"}
    checkpoint : str or None
        Path of a per-epoch checkpoint; an existing checkpoint of the same
        settings and data is resumed.
    seed : int
    progress : bool
        Show tqdm progress bars.
    features : {"auto", "kinematic", "speed", "motion", "periodic", "general", "activity"}
        Input channels (see :func:`features`). ``"general"``: the channels of
        :func:`~.general.general_features`, which do not depend on the number,
        order, units or scale of the columns; such a detector fits and
        predicts on trajectories of any channel counts (``any_dofs``; every
        column is read alike, ``position_columns`` and ``signals`` do not
        apply). ``"activity"``: the same for the channels of
        :func:`~.activity.activity_features`, contrasts of the seconds before
        and after every step, computed at the data's rate (for recordings cut
        at changes of activity; run it at a ``model_dt`` of 0.1 s or so).
        ``"auto"``: ``"kinematic"``
        for :meth:`fit` (the paper's synthetic protocol, as in its Table 1)
        and ``"periodic"`` for :meth:`fit_recordings`, where real speeds
        differ in scale from stitched ones and a periodic phase must be told
        from the reach before it.
    transfer : str
        Options of :meth:`fit_recordings`, a comma-separated subset of
        :data:`TRANSFER_OPTIONS` (or ``all``, ``none``); see
        :mod:`probseg.simreal`. :meth:`fit` ignores it.
    stitched_n : int
        Tasks stitched by :meth:`fit_recordings`.
    stitched_steps : int or None
        Bound on that corpus in steps of the model's rate (training time
        grows with it): ``stitched_n`` is cut to as many tasks as fit, each
        counted at the training recordings' mean length, but never to fewer
        than 20 (:func:`~.recordings.stitched_corpus_size`; the fine-tuning
        mixture is sized from the same count). The default, 2,000,000 steps
        (about 11 hours of movement at 0.02 s), leaves recordings of a few
        minutes their ``stitched_n`` tasks and keeps long ones, which are
        long again when upsampled to ``model_dt``, from a corpus of tens of
        millions of steps. None: no bound. The count used is
        ``n_stitched_``, and a note in ``transfer_notes_`` says when it bound.
    finetune_epochs : int
        Epochs of the ``finetune`` option.
    duration_prior : bool
        With ``decode``: add a prior on every segment's length, fitted per
        label sequence and position on the training recordings: log-normal
        for a sequence seen once, a Student t on the log length for one seen
        more often (see :func:`decode_sequences`).
    decode_scale : float or None
        With ``decode``: factor on the network's per-step log-probabilities
        in the decoder. Neighbouring outputs see nearly the same input
        window, so their sum counts the same evidence many times over and
        outweighs the sequence and duration priors; a factor below 1 gives
        the priors more say. None: ``2 / receptive_field()`` for the TCN (one
        observation per half receptive field), 0.02 for the BiGRU. Default
        1: the network's log-probabilities as they are.
    n_jobs : int
        Processes that train ensemble members side by side (one torch
        thread each unless ``threads`` is set). With ``threads=1`` the
        result does not depend on it.
    signals : {"components", "norm"}
        How the columns after the positions enter the features (see
        :func:`features`): each column on its own, or the norm of each
        3-vector (a force), which a turned surface does not change.
    position_columns : "auto", None or int
        Leading columns read as positions (position, velocity, acceleration
        and speed features; the rest are extra signals), resolved at fit time
        by :func:`position_columns_of` into ``position_columns_`` (saved with
        the model). ``"auto"``: the three Cartesian x y z columns for
        :meth:`fit` and for Cartesian recordings, and every column for joint
        recordings in :meth:`fit_recordings` (a person's joint angles, read as
        they are: no forward kinematics). None: every column. An integer: that
        many. Give None (or the number) to :meth:`fit` on joint data.
    ensemble : int or list of dict
        Networks to train and average (a mixture of their boundary and
        label probabilities). An int ``k``: ``k`` members with seeds
        ``seed, seed + 1, ...`` and otherwise the same settings; member 0 is
        the model ``ensemble=1`` would train. A list of dicts: one member per
        dict, whose keys override :data:`MEMBER_SETTINGS` for that member
        (seed ``seed + m`` unless given). With :meth:`fit` the members share
        the training data and validation split; with :meth:`fit_recordings`
        each stitches its own tasks. The decision threshold is chosen for the
        average on member 0's validation split, which the other members have
        not trained on. All members must agree on the ``decode`` and
        ``calibrate`` options.
    warm_start : bool
        False (default): every fit starts from a freshly initialised network.
        True: a fit of a model that already has a network (loaded, e.g.
        :meth:`pretrained`, or fitted before) trains that network further
        and keeps its feature standardisation and its outputs (a network
        without a label head, as the pretrained one, learns no labels:
        :meth:`predict_labels` stays unavailable); this is fine-tuning, for
        :meth:`fit` and :meth:`fit_recordings` alike (without a label head
        the ``decode`` option has nothing to decode with: the peaks of the
        probability decide).
    """

    supervised = True
    has_proba = True
    has_labels = True
    min_length = 8
    #: on labelled recordings it is trained on StitchMP tasks stitched from a
    #: library of the training recordings' segments (the paper's protocol), not
    #: on the recordings themselves (:meth:`fit_recordings`)
    trains_on_stitched = True

    def __init__(
        self,
        arch: str = "tcn",
        width: int = 32,
        depth: int = 6,
        kernel: int = 5,
        dropout: float = 0.0,
        model_dt: float | None = 0.02,
        target_sigma: float = 1.5,
        pos_weight: float = 5.0,
        label_weight: float = 0.3,
        epochs: int = 30,
        batch_size: int = 32,
        lr: float = 3e-3,
        weight_decay: float = 1e-4,
        patience: int = 6,
        val_fraction: float = 0.1,
        margin_s: float = 0.1,
        threads: int | None = None,
        device: str = "cpu",
        checkpoint: str | None = None,
        seed: int = 0,
        progress: bool = False,
        features: str = "auto",
        transfer: str = "stats,template,smooth,rest,augment,finetune,decode",
        stitched_n: int = 400,
        stitched_steps: int | None = 2_000_000,
        finetune_epochs: int = 10,
        duration_prior: bool = True,
        decode_scale: float | None = 1.0,
        ensemble: int | list = 1,
        signals: str = "components",
        n_jobs: int = 1,
        position_columns: str | int | None = "auto",
        warm_start: bool = False,
    ) -> None:
        self.arch = arch
        self.width = width
        self.depth = depth
        self.kernel = kernel
        self.dropout = dropout
        self.model_dt = model_dt
        self.target_sigma = target_sigma
        self.pos_weight = pos_weight
        self.label_weight = label_weight
        self.epochs = epochs
        self.batch_size = batch_size
        self.lr = lr
        self.weight_decay = weight_decay
        self.patience = patience
        self.val_fraction = val_fraction
        self.margin_s = margin_s
        self.threads = threads
        self.device = device
        self.checkpoint = checkpoint
        self.seed = seed
        self.progress = progress
        self.features = features
        self.transfer = transfer
        self.stitched_n = stitched_n
        self.stitched_steps = stitched_steps
        self.finetune_epochs = finetune_epochs
        self.duration_prior = duration_prior
        self.decode_scale = decode_scale
        self.ensemble = ensemble
        self.signals = signals
        self.n_jobs = n_jobs
        self.position_columns = position_columns
        self.warm_start = warm_start

    @classmethod
    def _get_test_params(cls) -> dict:
        """Tiny settings for the contract tests."""
        return {
            "width": 16,
            "depth": 3,
            "epochs": 4,
            "batch_size": 8,
            "patience": 10,
            "model_dt": None,
            "val_fraction": 0.25,
        }

    @classmethod
    def _get_recovery_params(cls) -> dict:
        """Enough training for the contract's easy sample (20 short tasks)."""
        return {
            "width": 16,
            "depth": 4,
            "epochs": 25,
            "batch_size": 4,
            "patience": 25,
            "lr": 5e-3,
            "val_fraction": 0.2,
            "threads": 1,
        }

    @classmethod
    def pretrained(cls, name: str = "general", **settings) -> NeuralSegmenter:
        """The pretrained detector ``name`` shipped with probseg (no download), a
        :class:`NeuralSegmenter` (whatever class this is called on).

        ``"general"``: trained on :func:`probseg.corpus.general_corpus` with
        ``features="general"`` (``docs/measured/pretrained``); it segments
        trajectories of any channel count without training on them, and
        :meth:`fit` / :meth:`fit_recordings` fine-tune it (it comes with
        ``warm_start=True``). It has no label head: :meth:`predict_labels`
        is unavailable. ``settings`` (``device``, ``epochs``, ``progress``,
        ...) are set on it.

        Raises
        ------
        ValueError
            An unknown ``name``.
        """
        with as_file(pretrained_path(name)) as path:
            seg = NeuralSegmenter.load(path)
        return seg.set_params(warm_start=True, **settings)

    @property
    def any_dofs(self) -> bool:
        """Fits and predicts on trajectories of any channel counts (general, activity)."""
        return self._feature_kind() in ("general", "activity")

    # --------------------------------------------------------------- setup
    def _validate(self) -> None:
        """Refuse settings out of range before anything is trained (:func:`check_settings`)."""
        check_settings(self)

    def _is_ensemble(self) -> bool:
        """Members to train: a list of settings (even of one), or more than one seed."""
        return isinstance(self.ensemble, (list, tuple)) or len(self._member_specs()) > 1

    def _member_specs(self) -> list[dict]:
        """The overrides of every ensemble member (validated)."""
        return member_specs(self.ensemble, self.seed)

    def receptive_field(self) -> int:
        """Samples of context the TCN sees (at ``model_dt``); -1 for the BiGRU (all)."""
        if self.arch != "tcn":
            return -1
        return 1 + (self.kernel - 1) * (2**self.depth - 1)

    def _decode_scale(self) -> float:
        """Factor on the log-probabilities in the decoder (``decode_scale`` resolved)."""
        if self.decode_scale is not None:
            return float(self.decode_scale)
        rf = self.receptive_field()
        return 2.0 / rf if rf > 0 else 0.02

    def _to_model_rate(self, x: np.ndarray, dt: float | None) -> np.ndarray:
        """One trajectory resampled from ``dt`` to the model's rate (unchanged if equal)."""
        mdt = self.model_dt_
        if dt is None or mdt is None or np.isclose(dt, mdt):
            return x
        return resample(x, dt, mdt)

    def _standardised_features(self, X, dt) -> list[np.ndarray]:
        """Features at the model's rate, standardised with the statistics of the fit."""
        return [(f - self.feat_mean_) / self.feat_std_ for f in self._features_at_model_rate(X, dt)]

    def _features_at_model_rate(self, X, dt) -> list[np.ndarray]:
        """Features (not standardised) of trajectories resampled to the model's rate."""
        step = self.model_dt_ if self.model_dt_ is not None else 1.0
        window = None if self.model_dt_ is not None else 25
        kind, p = self._feature_kind(), self._positions()
        if kind == "activity":  # computed at the data's rate, then on the model's grid
            return [activity_at_rate(x, dt, self.model_dt_, window) for x in X]
        return [
            features(self._to_model_rate(x, dt), step, kind, window, self.signals, p) for x in X
        ]

    def _positions(self) -> int:
        """Position columns of the fitted model (3 for files saved before the setting)."""
        return int(getattr(self, "position_columns_", None) or POSITION_COLUMNS)

    def _feature_kind(self) -> str:
        """The feature set in use: ``features``, with ``"auto"`` resolved at fit time."""
        return getattr(self, "features_", None) or (
            "kinematic" if self.features == "auto" else self.features
        )

    def _at_model_rate(self, X, boundaries, dt) -> tuple[list, list]:
        """Trajectories and boundaries at the model's rate."""
        ratio = 1.0 if dt is None or self.model_dt_ is None else dt / self.model_dt_
        Xm = [self._to_model_rate(x, dt) for x in X]
        Bm = [
            np.unique(np.clip(np.rint(np.asarray(b) * ratio).astype(np.int64), 1, len(x) - 1))
            for b, x in zip(boundaries, Xm, strict=True)
        ]
        return Xm, Bm

    def _margin(self) -> int:
        """Margin of the F-score in model steps (at least 1)."""
        if self.model_dt_ is not None:
            return max(1, seconds_to_samples(self.margin_s, self.model_dt_, "margin_s"))
        return max(1, int(self.margin_s))

    # ---------------------------------------------------------------- fit
    def _fit(self, X, boundaries, labels, dt) -> None:
        """Train on validated trajectories (:meth:`fit`): ``"auto"`` features are kinematic."""
        self._train(X, boundaries, labels, dt, auto_features="kinematic", split_seed=self.seed)

    def _fit_with(
        self,
        X,
        boundaries,
        labels,
        dt,
        *,
        auto_features: str = "kinematic",
        split_seed: int | None = None,
        space: str = "cartesian",
    ) -> NeuralSegmenter:
        """:meth:`fit`, with the feature set of ``features="auto"``, the seed of the
        validation split (None: ``seed``) and the data's space (for
        ``position_columns="auto"``) given."""
        X, boundaries, labels, dt = self._fit_inputs(X, boundaries, labels, dt)
        seed = self.seed if split_seed is None else split_seed
        self._train(
            X, boundaries, labels, dt, auto_features=auto_features, split_seed=seed, space=space
        )
        self._fitted_on(X, dt)
        return self

    def _train(
        self, X, boundaries, labels, dt, *, auto_features: str, split_seed: int, space="cartesian"
    ) -> None:
        """Train the network (or the ensemble's members) on validated trajectories.

        ``auto_features`` is the feature set ``features="auto"`` stands for;
        ``split_seed`` draws the validation split; ``space`` is the data's.
        """
        self._validate()
        if self._is_ensemble():
            fit_members(self, "fit", (X, boundaries, labels, dt), {"space": space})
            return
        warm = warm_start_state(self)  # None: a fresh network (the default)
        self.members_ = []
        pos = None if self.any_dofs else self.position_columns
        self.position_columns_ = position_columns_of(pos, X[0].shape[1], space)
        torch, device = torch_and_device(self.threads, self.device)
        if self.model_dt is not None and dt is None:
            raise ValueError(
                "the training data have no dt; give model_dt=None to run at the data's sample rate"
            )
        self.model_dt_ = None if dt is None else (self.model_dt or dt)
        self.dt_fit_ = dt
        self.grammar_ = None
        Xm, Bm = self._at_model_rate(X, boundaries, dt)
        if self.features == "auto":
            self.features_ = auto_features
        else:
            self.features_ = self.features
        p = self._positions()
        raw = self._features_at_model_rate(X, dt)
        if warm is None:
            cat = np.concatenate(raw)
            self.feat_mean_ = cat.mean(axis=0).astype(np.float32)
            self.feat_std_ = (cat.std(axis=0) + 1e-6).astype(np.float32)
        else:
            self.feat_mean_, self.feat_std_ = warm["feat_mean_"], warm["feat_std_"]
        feats = [(f - self.feat_mean_) / self.feat_std_ for f in raw]
        self.classes_ = sorted({s for lab in labels for s in lab}) if labels is not None else []
        if warm is not None:
            self.classes_ = warm["classes_"]
        k = len(self.classes_)
        targets, classes = self._training_targets(feats, Bm, labels)
        # split
        rng = np.random.default_rng(split_seed)
        n = len(feats)
        n_val = max(1, int(round(self.val_fraction * n))) if n > 1 else 0
        perm = rng.permutation(n)
        val_idx, tr_idx = np.sort(perm[:n_val]), np.sort(perm[n_val:])
        if len(tr_idx) == 0:
            tr_idx = val_idx
        if len(val_idx) == 0:  # one trajectory: it validates itself
            val_idx = tr_idx
        torch.manual_seed(self.seed)
        net = warm["net"] if warm is not None else None
        if net is None:
            net = build_net(
                self.arch,
                n_features(self._feature_kind(), X[0].shape[1] - p, self.signals, p),
                self.width,
                self.depth,
                self.kernel,
                k,
                self.dropout,
            )
        net = net.to(device)
        margin = self._margin()
        self.margin_samples_ = margin
        val_feats = [feats[i] for i in val_idx]
        val_bounds = [Bm[i] for i in val_idx]
        self._val_split = ([Xm[i] for i in val_idx], val_bounds)  # for an ensemble's decision
        state = self._train_loop(
            net,
            [feats[i] for i in tr_idx],
            [targets[i] for i in tr_idx],
            [classes[i] for i in tr_idx] if k else [],
            val_feats,
            val_bounds,
            self.epochs,
            self.lr,
            Path(self.checkpoint) if self.checkpoint else None,
            f"training {self.arch}",
            torch,
            device,
        )
        self.net_ = net
        self.history_ = state["history"]
        # decision settings on the validation split
        probs = boundary_probabilities(net, val_feats, torch, device)
        self.threshold_, self.min_distance_, self.val_f_ = tune_decision(probs, val_bounds, margin)
        self.calibrated_on_ = "validation split of the training data"

    # ------------------------------------------------- recordings pipeline
    def fit_recordings(
        self, recordings, indices=None, dt=None, n_stitched=None, unlabelled=False
    ) -> NeuralSegmenter:
        """Train on StitchMP tasks that follow some labelled recordings (``unlabelled``: refused).

        The paper's protocol, with the options of ``transfer`` (see
        :mod:`probseg.simreal`): a library from the labelled segments of
        the recordings at ``indices`` (a fold's training groups; nothing else
        is read), ``stitched_n`` tasks stitched from it (``stats``, ``rest``,
        ``augment``), training on them, then optionally ``finetune``
        (``finetune_epochs`` epochs on augmented copies of the same
        recordings mixed with stitched tasks) and ``calibrate`` (threshold
        and minimum distance chosen on the recordings themselves instead of
        the stitched validation split).

        Parameters
        ----------
        recordings : RecordingSet
            At one rate (``probseg.recordings.resample_recordings``):
            Cartesian positions in the first three columns, then any extra
            signals (stitched and augmented with the positions; see
            :func:`probseg.simreal.stitch_like`, ``position_columns``), or
            joint recordings (every column a position with
            ``position_columns="auto"``; stitched in joint space, and
            augmented without rotation or tilt).
        indices : sequence of int, optional
            Training recordings (default all).
        dt : float, optional
            Sampling period to assume when the recordings have none.
        n_stitched : int, optional
            Tasks to stitch; default the ``stitched_n`` setting.

        Returns
        -------
        self
        """
        if unlabelled:
            raise ValueError(
                f"{type(self).__name__} learns from labelled segments; it cannot be fitted "
                "with unlabelled=True"
            )
        return train_on_recordings(self, recordings, indices, dt, n_stitched)

    def calibrate(self, X, boundaries, dt=None, segment_scale: bool = False) -> NeuralSegmenter:
        """Choose the threshold and minimum distance on labelled trajectories.

        For real recordings the stitched validation split sets them badly:
        the network's probabilities are lower and wider on real input. The
        same grid as at fit time is searched (F at ``margin_s``);
        ``segment_scale=True`` adds minimum distances at the scale of the
        labelled segments and lower thresholds
        (:func:`~probseg.segmenters.neural.training.tune_decision`).
        """
        self._check_fitted()
        X0, _, _, _ = self._unpack(X, dt)
        bounds = checked_boundaries(
            X0, boundaries, need="calibrate needs one boundary array per trajectory"
        )
        Xc, dt_used, mapping = self._prepare(X, dt)
        if mapping is not None:
            bounds = [
                np.unique(np.clip(np.rint(b * mapping[0]).astype(np.int64), 1, len(x) - 1))
                for b, x in zip(bounds, Xc, strict=True)
            ]
        _, Bm = self._at_model_rate(Xc, bounds, dt_used)
        self.threshold_, self.min_distance_, self.calibration_f_ = self._tuned_decision(
            Xc, dt_used, Bm, segment_scale
        )
        self.calibrated_on_ = f"{len(Xc)} labelled trajectories (calibrate)"
        return self

    def _tuned_decision(self, X, dt, bounds, segment_scale: bool = False):
        """Threshold, minimum distance and F of the (averaged) outputs on labelled ``X``."""
        probs = [boundary_proba(o) for o in self._model_logits(X, dt)]
        return tune_decision(probs, bounds, self.margin_samples_, segment_scale)

    # ------------------------------------------------------------ predict
    def _network_inputs(self, X, dt):
        """Standardised features of trajectories to predict on; refuses too short ones."""
        mdt = self.model_dt_
        feats = self._standardised_features(X, dt)
        need = NeuralSegmenter.min_length  # steps the network needs (a subclass may ask more data)
        for i, f in enumerate(feats):
            if len(f) < need:
                raise ValueError(
                    f"X[{i}] has {len(f)} samples at the model's rate (dt={mdt}); at least "
                    f"{need} are needed"
                )
        return feats

    def _model_logits(self, X, dt):
        """Boundary and label logits at the model's rate: the network's, or for an
        ensemble the mixture of its members' (:func:`mix_outputs`)."""
        members = getattr(self, "members_", None) or []
        if not members:
            return self._member_logits(X, dt)
        every = [c._member_logits(X, dt) for c in members]
        return [mix_outputs([o[i] for o in every]) for i in range(len(X))]

    def _member_logits(self, X, dt):
        """Boundary and label logits of this object's own network (not its members')."""
        torch, device = torch_and_device(self.threads, self.device)
        self.net_.to(device).eval()
        feats = self._network_inputs(X, dt)
        return network_outputs(self.net_, feats, torch, device)

    def _model_steps_per_step(self, dt):
        """Model steps per step of input at ``dt`` (1 when either has no rate)."""
        mdt = self.model_dt_
        if dt is None or mdt is None:
            return 1.0
        return dt / mdt

    def _predict_proba(self, X, dt):
        """Boundary probability per input step (interpolated from the model's rate)."""
        outs = self._model_logits(X, dt)
        r = self._model_steps_per_step(dt)
        res = []
        for o, x in zip(outs, X, strict=True):
            p = boundary_proba(o)
            if r != 1.0:
                p = np.interp(np.arange(len(x)) * r, np.arange(len(p)), p)
            res.append(p)
        return res

    def _predict(self, X, dt):
        """Boundaries per trajectory: decoded under the grammar, or peaks of the probability."""
        outs = self._model_logits(X, dt)
        r = self._model_steps_per_step(dt)
        res = []
        grammar = getattr(self, "grammar_", None)
        for o, x in zip(outs, X, strict=True):
            p = boundary_proba(o)
            if grammar:
                b = decode_outputs(o, grammar, self.classes_, self._decode_scale())[0]
            else:
                b = peaks_to_boundaries(p, self.threshold_, self.min_distance_)
            if r != 1.0:
                b = np.unique(np.rint(b / r).astype(np.int64))
            res.append(b[(b > 0) & (b < len(x))])
        return res

    def predict_labels(self, X, dt=None) -> list[list[str]]:
        """Primitive name of every predicted segment (needs labels at fit time).

        Each segment of :meth:`predict`'s boundaries gets the primitive with the
        highest mean log-probability of the classification head over its steps;
        with sequence decoding (``transfer`` option ``decode``) the segments get
        the labels of the decoded sequence.
        """
        self._check_fitted()
        if not self.classes_:
            raise ValueError("this NeuralSegmenter was fitted without labels; refit with labels")
        bounds = self.predict(X, dt)
        Xc, dt_used, _ = self._prepare(X, dt)
        X0, _, _, _ = self._unpack(X, dt)
        outs = self._model_logits(Xc, dt_used)
        res = []
        grammar = getattr(self, "grammar_", None)
        for o, b, x in zip(outs, bounds, X0, strict=True):
            if grammar:
                q = decode_outputs(o, grammar, self.classes_, self._decode_scale())[1]
                if q >= 0 and len(grammar["sequences"][q]) == len(b) + 1:
                    res.append(list(grammar["sequences"][q]))
                    continue
            logp = label_log_proba(o[1:])
            tm, t = logp.shape[1], len(x)
            # segment edges mapped proportionally onto the model's time axis
            edges = np.rint(np.concatenate([[0], b, [t]]) * (tm / t)).astype(np.int64)
            names = []
            for s_, e_ in zip(edges[:-1], edges[1:], strict=True):
                s_ = min(int(s_), tm - 1)
                seg = logp[:, s_ : max(int(e_), s_ + 1)]
                names.append(self.classes_[int(np.argmax(seg.mean(axis=1)))])
            res.append(names)
        return res

    # -------------------------------------------------------- persistence
    def _get_state(self):
        """Learned state: the weights as plain arrays (an ensemble's: its members')."""
        js, arrays = super()._get_state()
        js.pop("net_", None)
        members = js.pop("members_", None) or []
        if not members:  # an ensemble's weights are its members'
            for k_, v in self.net_.state_dict().items():
                arrays[_WEIGHTS_PREFIX + k_] = v.detach().cpu().numpy()
        js["format_version"] = 2
        js["n_classes"] = len(self.classes_)
        js["members"] = []
        for m, c in enumerate(members):
            cjs, carr = c._get_state()
            js["members"].append({"params": c.get_params(), "state": cjs})
            arrays.update({f"{_MEMBER_PREFIX}{m}/{k_}": v for k_, v in carr.items()})
        return js, arrays

    def _set_state(self, js, arrays):
        """Rebuild the network (or the members) from a saved state."""
        import torch

        if js.get("format_version") not in (1, 2):
            raise ValueError(
                f"saved NeuralSegmenter has format {js.get('format_version')}; expected 1 or 2"
            )
        js = dict(js)
        members = js.pop("members", [])
        own = {k: v for k, v in arrays.items() if not k.startswith(_MEMBER_PREFIX)}
        self.members_ = []
        for m, spec in enumerate(members):
            head = f"{_MEMBER_PREFIX}{m}/"
            try:
                c = type(self)(**spec["params"])
                c._set_state(
                    spec["state"],
                    {k[len(head) :]: v for k, v in arrays.items() if k.startswith(head)},
                )
            except (KeyError, TypeError) as exc:
                raise ValueError(f"saved ensemble member {m} is incomplete ({exc})") from None
            self.members_.append(c)
        weights = {
            k[len(_WEIGHTS_PREFIX) :]: v for k, v in own.items() if k.startswith(_WEIGHTS_PREFIX)
        }
        rest = {k: v for k, v in own.items() if not k.startswith(_WEIGHTS_PREFIX)}
        n_classes = js.pop("n_classes")
        js.pop("format_version")
        super()._set_state(js, rest)
        if self.members_:
            self.net_ = self.members_[0].net_
            return
        p = self._positions()
        net = build_net(
            self.arch,
            n_features(self._feature_kind(), int(self.n_dofs_) - p, self.signals, p),
            self.width,
            self.depth,
            self.kernel,
            n_classes,
            self.dropout,
        )
        try:
            net.load_state_dict({k: torch.from_numpy(np.array(v)) for k, v in weights.items()})
        except RuntimeError as exc:
            raise ValueError(
                f"saved weights do not fit the architecture {self.arch!r}: {exc}"
            ) from None
        net.eval()
        self.net_ = net
