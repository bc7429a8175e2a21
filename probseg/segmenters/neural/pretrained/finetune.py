"""A shipped detector fine-tuned on a fold's labelled recordings: :class:`FineTunedSegmenter`.

Registered as ``"neural_finetuned"``. The step after zero-shot
(``neural_pretrained``) and calibration (``neural_calibrated``): the shipped
network is trained further on

* the training recordings' own labelled segments spliced into new
  recordings (:func:`probseg.simreal.splice_tasks`: new orders, new tempi,
  continuous junctions; :meth:`~FineTunedSegmenter.fit_recordings` only,
  where the recordings' segments are known),
* augmented copies of the training recordings (time warp, speed, amplitude,
  offset and noise of :func:`probseg.simreal.augment`, without rotation for
  joint data), and
* a share of the detector's own synthetic corpus (for ``"activity"``,
  :func:`probseg.activity_corpus.activity_corpus` at the recordings' rate),
  so that it keeps what it knew,

at a third of the shipped learning rate, with early stopping on a held-out
tenth of that mixture; then its threshold and minimum distance are chosen on
the training recordings themselves (:meth:`NeuralSegmenter.calibrate`, at the
scale of their segments). Labels are not learned (the shipped network has
no label head). All of it is seeded.
"""

from __future__ import annotations

import numpy as np

from ....activity_corpus import ActivityConfig, activity_corpus
from ....simreal import AugmentConfig, augment, splice_tasks
from ..segmenter import NeuralSegmenter
from . import ZeroShotSegmenter, training_recordings

__all__ = ["FineTunedSegmenter", "SelfTrainedSegmenter"]


class FineTunedSegmenter(ZeroShotSegmenter):
    """The shipped detector ``name``, trained further on the labelled training data.

    Parameters
    ----------
    name : str
        Shipped detector (``"activity"`` by default; ``"general"`` works too,
        with the general corpus left out of the mixture).
    epochs : int
        Most epochs of fine-tuning (early stopping, patience 4).
    n_spliced, n_augmented, n_corpus : int
        Recordings of each kind in the training mixture (module docstring).
    lr : float
        Learning rate (the shipped training's was 3e-3).
    margin_s : float
        Margin in seconds of the F that early stopping and the decision
        maximise (in samples when the data have no ``dt``).
    seed : int
    device : {"cpu", "cuda", "auto"}
    threads : int or None
        torch threads (None: leave torch's setting).
    """

    supervised = True
    #: the activity network needs 8 steps at its rate (0.1 s): 80 samples at 0.01 s
    #: (shorter recordings at a coarser rate pass this check; the network's own
    #: check then names the steps it needs)
    min_length = 80
    #: not in ``benchmarks.compare``'s default set: a training job per fold, for
    #: real recordings (on generated tasks the ``neural`` row trains already)
    in_default_set = False

    def __init__(
        self,
        name: str = "activity",
        epochs: int = 10,
        n_spliced: int = 200,
        n_augmented: int = 100,
        n_corpus: int = 100,
        lr: float = 1e-3,
        margin_s: float = 0.25,
        seed: int = 0,
        device: str = "cpu",
        threads: int | None = None,
    ):
        super().__init__(name=name, device=device, threads=threads)
        self.epochs = epochs
        self.n_spliced = n_spliced
        self.n_augmented = n_augmented
        self.n_corpus = n_corpus
        self.lr = lr
        self.margin_s = margin_s
        self.seed = seed

    @classmethod
    def _get_test_params(cls) -> dict:
        return {"threads": 1, "epochs": 1, "n_spliced": 4, "n_augmented": 4, "n_corpus": 4}

    @classmethod
    def _get_recovery_params(cls) -> dict:
        """The registry's easy sample is cut at the ends of single movements, at 0.1 s:
        the granularity of the general detector, not of the activity one."""
        return cls._get_test_params() | {"name": "general", "epochs": 2}

    def _check(self) -> None:
        for key in ("epochs", "n_spliced", "n_augmented", "n_corpus"):
            v = getattr(self, key)
            least = 1 if key == "epochs" else 0
            if int(v) != v or v < least:
                raise ValueError(f"{key} must be an integer >= {least}; got {v!r}")
        if not self.lr > 0:
            raise ValueError(f"lr must be > 0; got {self.lr!r}")

    # ------------------------------------------------------------ data
    def _augmented(self, X, boundaries, rng, space: str) -> tuple[list, list]:
        if not self.n_augmented:
            return [], []
        spread = np.concatenate(X).std(axis=0)
        cfg = AugmentConfig.for_space(space, 0.0, spread)
        p = 3 if space == "cartesian" and X[0].shape[1] >= 3 else X[0].shape[1]
        out_x, out_b = [], []
        for k in range(int(self.n_augmented)):
            i = k % len(X)
            y, nb = augment(X[i], boundaries[i], cfg, rng, p, space)
            if len(nb) == len(boundaries[i]):  # a copy that lost a boundary is dropped
                out_x.append(y)
                out_b.append(nb)
        return out_x, out_b

    def _corpus(self, dt) -> tuple[list, list]:
        if not self.n_corpus or self.name != "activity":
            return [], []
        cfg = ActivityConfig(dt=float(dt) if dt is not None else ActivityConfig.dt)
        X, B, _ = activity_corpus(int(self.n_corpus), seed=int(self.seed) + 1000, config=cfg)
        return X, B

    # ------------------------------------------------------------- fit
    def _fine_tune(self, X, boundaries, dt, extra_x, extra_b, space: str) -> None:
        """Train the shipped network further on the mixture; then the decision on ``X``."""
        self._check()
        ZeroShotSegmenter._fit(self, X, boundaries, None, dt)  # the shipped weights
        rng = np.random.default_rng(np.random.SeedSequence([int(self.seed), 29]))
        ax, ab = self._augmented(X, boundaries, rng, space)
        cx, cb = self._corpus(dt)
        TX = list(extra_x) + ax + cx
        TB = list(extra_b) + ab + cb
        if not TX:
            raise ValueError(
                "the fine-tuning mixture is empty: give n_spliced, n_augmented or n_corpus"
            )
        self.warm_start = True
        settings = {"epochs": int(self.epochs), "lr": float(self.lr), "patience": 4}
        for k, v in settings.items():
            setattr(self, k, v)
        NeuralSegmenter._train(
            self, TX, TB, None, dt, auto_features=self.features, split_seed=int(self.seed)
        )
        self.n_finetune_ = {"spliced": len(extra_x), "augmented": len(ax), "corpus": len(cx)}
        self._fitted_on(X, dt)
        self.margin_samples_ = self._margin()
        self.calibrate(X, boundaries, dt=dt, segment_scale=True)

    def _fit(self, X, boundaries, labels, dt) -> None:
        if boundaries is None:
            raise ValueError(f"{type(self).__name__} needs boundaries: it is trained on them")
        self._fine_tune(X, boundaries, dt, [], [], "cartesian")

    def fit_recordings(self, recordings, indices=None, dt=None, n_stitched=None, unlabelled=False):
        """Fine-tune on the recordings at ``indices``: their spliced segments, copies, the corpus.

        ``unlabelled=True`` is refused: the network is trained on the boundaries.
        """
        if unlabelled:
            raise ValueError(
                f"{type(self).__name__} is trained on labelled boundaries; it cannot be fitted "
                "with unlabelled=True"
            )
        idx, recs, dt_use = training_recordings(recordings, indices, dt)
        X, B, _, dt_use = self._fit_inputs(
            [r.data for r in recs], [r.boundaries for r in recs], None, dt_use
        )
        sx, sb = self._spliced(recordings, idx, dt_use)
        self._fine_tune(X, B, dt_use, sx, sb, recordings.space)
        return self

    def _spliced(self, recordings, idx, dt) -> tuple[list, list]:
        """``n_spliced`` recordings of the labelled segments of ``recordings`` at ``idx``."""
        if not self.n_spliced:
            return [], []
        rng = np.random.default_rng(np.random.SeedSequence([int(self.seed), 31]))
        sx, sb, _ = splice_tasks(recordings, idx, int(self.n_spliced), rng, dt)
        return sx, sb


class SelfTrainedSegmenter(FineTunedSegmenter):
    """A shipped detector fine-tuned on the boundaries of an unsupervised teacher: no label used.

    The closed loop of the activity scale: the ``teacher`` (a registered
    unsupervised segmenter, ``em_changepoint`` by default: exact EM, no
    number of states to choose) segments the unlabelled training
    recordings; its boundaries stand in for labels in the fine-tuning of
    :class:`FineTunedSegmenter` (spliced segments, augmented copies, the
    corpus, then the decision chosen on them). ``fit`` ignores any boundaries
    or labels it is given, and :meth:`fit_recordings` never reads the
    recordings' labels: the fitted model is the same with ``unlabelled`` true
    or false.

    Parameters
    ----------
    teacher : str
        Registered segmenter that fits without labels.
    teacher_params : dict, optional
        Its settings.
    name, epochs, n_spliced, n_augmented, n_corpus, lr, margin_s, seed, device, threads
        As for :class:`FineTunedSegmenter`.

    Attributes
    ----------
    pseudo_boundaries_ : int
        Boundaries the teacher put in the training recordings.
    """

    supervised = False
    #: it fits another registered segmenter inside (benchmark sets leave it
    #: out unless it is named)
    composite = True

    def __init__(
        self,
        name: str = "activity",
        teacher: str = "em_changepoint",
        teacher_params: dict | None = None,
        epochs: int = 10,
        n_spliced: int = 200,
        n_augmented: int = 100,
        n_corpus: int = 100,
        lr: float = 1e-3,
        margin_s: float = 0.25,
        seed: int = 0,
        device: str = "cpu",
        threads: int | None = None,
    ):
        super().__init__(
            name=name,
            epochs=epochs,
            n_spliced=n_spliced,
            n_augmented=n_augmented,
            n_corpus=n_corpus,
            lr=lr,
            margin_s=margin_s,
            seed=seed,
            device=device,
            threads=threads,
        )
        self.teacher = teacher
        self.teacher_params = teacher_params

    @classmethod
    def _get_test_params(cls) -> dict:
        return FineTunedSegmenter._get_test_params() | {"teacher_params": {"n_iter": 2}}

    @classmethod
    def _get_recovery_params(cls) -> dict:
        """The general detector on the registry's easy sample of single movements, and a
        teacher weight for its nearly independent bins (as the teacher's own tests do)."""
        return cls._get_test_params() | {
            "name": "general",
            "epochs": 2,
            "teacher_params": {"n_iter": 5, "emission_weight": 0.3},
        }

    def _teacher(self):
        from ...base import get_segmenter

        teacher = get_segmenter(self.teacher, **(self.teacher_params or {}))
        if getattr(teacher, "supervised", False):
            raise ValueError(f"teacher {self.teacher!r} needs labels; name an unsupervised one")
        return teacher

    def _fit(self, X, boundaries, labels, dt) -> None:
        pseudo = self._teacher().fit(X, dt=dt).predict(X, dt=dt)
        self.pseudo_boundaries_ = int(sum(len(b) for b in pseudo))
        self._fine_tune(X, pseudo, dt, [], [], "cartesian")

    def fit_recordings(self, recordings, indices=None, dt=None, n_stitched=None, unlabelled=False):
        """The teacher on the recordings at ``indices`` (no label read), then fine-tuning."""
        from ....recording_set import Recording, RecordingSet

        idx, recs, dt_use = training_recordings(recordings, indices, dt)
        X, _, _, dt_use = self._fit_inputs([r.data for r in recs], None, None, dt_use)
        teacher = self._teacher()
        teacher.fit_recordings(recordings, idx, dt=dt, unlabelled=True)
        pseudo = teacher.predict(X, dt=dt_use)
        self.pseudo_boundaries_ = int(sum(len(b) for b in pseudo))
        taught = RecordingSet(
            [
                Recording.from_boundaries(
                    r.name, x, b, labels=["segment"] * (len(b) + 1), dt=r.dt, group=r.group
                )
                for r, x, b in zip(recs, X, pseudo, strict=True)
            ],
            dt=recordings.dt,
            space=recordings.space,
            dof_names=recordings.dof_names,
        )
        sx, sb = self._spliced(taught, list(range(len(recs))), dt_use)
        self._fine_tune(X, pseudo, dt_use, sx, sb, recordings.space)
        return self
