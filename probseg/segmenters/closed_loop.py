"""The closed loop: unlabelled demonstrations to a primitive library to a boundary detector.

:class:`ClosedLoopSegmenter` chains the two methods this toolkit compares
without using a single label:

1. an :class:`~probseg.segmenters.em_hsmm.EMHSMMSegmenter` learns a library
   of primitives from the unlabelled training trajectories;
2. :meth:`~probseg.segmenters.em_hsmm.EMHSMMSegmenter.to_library` turns it
   into a :class:`~probseg.library.PrimitiveLibrary` at the data's rate;
3. StitchMP (:func:`probseg.stitch.stitch`, the paper's Algorithm 1) samples
   ``n_stitched`` labelled tasks from that library, half of them meeting at
   rest and half blended (the regime of a user's demonstrations is not known
   in advance);
4. a :class:`~probseg.segmenters.neural.NeuralSegmenter` is trained on those
   tasks and (``self_train=True``, the default) on the training trajectories
   themselves, cut and named by the EM stage's own segmentation (its
   pseudo-labels: still no label of the data);
5. with ``rounds=2`` (the default) the EM learner is fitted again, started
   from that detector's segmentation of the training trajectories
   (``init="proposal"``, its boundary peaks as the cut candidates), and
   steps 2-4 follow from the new library: the detector of the last round
   segments new trajectories.

Why the two defaults: the EM stage started from a detector is as good as
that detector's cuts (on blended boundaries the speed does not drop, and the
shipped detector's cuts are the best start there is before the loop has run);
the loop's own detector, trained on the scene's primitives, cuts better, so a
second EM from it finds a better library; and a detector trained on the
demonstrations themselves as well as on the library's stitched tasks does not
inherit the library's mismatch with them. Chosen on the development tasks of
data seeds 10 and 11 (200 blended training tasks, ``init="proposal"``), not on
the seeds of the benchmark tables: the detector's F@0.1 s went from 0.914 and
0.956 (one round, stitched tasks only) to 0.938 and 1.000.

The labels of the stitched tasks are the learned primitives' names
(``p0``, ``p1``, ...), so ``predict_labels`` names learned primitives.
``fit`` ignores any boundaries or labels it is given, and
:meth:`fit_recordings` never reads the recordings' labels, not even for the
fit rate: the fitted model is the same with ``unlabelled`` true or false.
"""

from __future__ import annotations

import numpy as np

from .base import Segmenter

__all__ = ["ClosedLoopSegmenter"]

#: prefix of the detector's saved arrays inside a closed-loop model file
_DETECTOR = "detector/"


class ClosedLoopSegmenter(Segmenter):
    """EM/HSMM library -> StitchMP tasks -> neural detector, with no label used.

    Parameters
    ----------
    em : dict, optional
        Settings of the :class:`~probseg.segmenters.em_hsmm.EMHSMMSegmenter`
        (default: its defaults, with this ``seed``).
    detector : dict, optional
        Settings of the :class:`~probseg.segmenters.neural.NeuralSegmenter`
        (default: its defaults, with this ``seed`` and ``threads``).
    n_stitched : int
        Tasks stitched from the learned library (half ``rest``, half ``blend``).
    library_demos : int
        Demonstrations sampled per learned primitive for the library (>= 2).
    self_train : bool
        Also train the detector on the training trajectories, with the EM
        stage's boundaries and primitive names (module docstring).
    rounds : int
        EM -> library -> detector rounds (>= 1); each round after the first
        starts the EM learner from the previous round's detector.
    seed : int
        Seed of every stage.
    threads : int or None
        torch threads of the detector (None: leave torch's setting).

    Attributes
    ----------
    n_primitives_ : int
        Primitives the EM stage learned.
    em_segmenter : EMHSMMSegmenter or None
        The fitted EM stage of the last round (kept in memory after a fit,
        not saved).
    em_stages : list of EMHSMMSegmenter
        The EM stage of every round (in memory only; empty after a load).
    rounds_ : list of dict
        Per round: ``n_primitives`` and the detector's ``synthetic_val_f``.
    detector_ : NeuralSegmenter
        The trained detector (saved).
    synthetic_val_f_ : float or None
        The last detector's F on its held-out tenth of its training data (the
        synthetic side of the synthetic-to-real gap); with ``self_train`` that
        tenth also holds demonstrations scored against the EM stage's cuts.
    """

    supervised = False
    has_proba = True
    has_labels = True
    #: the detector needs 8 steps at its rate
    min_length = 8
    #: it fits other registered segmenters inside (benchmark sets leave it out
    #: unless it is named)
    composite = True

    def __init__(
        self,
        em: dict | None = None,
        detector: dict | None = None,
        n_stitched: int = 400,
        library_demos: int = 10,
        self_train: bool = True,
        rounds: int = 2,
        seed: int = 0,
        threads: int | None = None,
    ) -> None:
        self.em = em
        self.detector = detector
        self.n_stitched = n_stitched
        self.library_demos = library_demos
        self.self_train = self_train
        self.rounds = rounds
        self.seed = seed
        self.threads = threads
        self.em_segmenter = None
        self.em_stages = []

    @classmethod
    def _get_test_params(cls) -> dict:
        """Tiny settings of both stages (the contract tests)."""
        from .em_hsmm import EMHSMMSegmenter
        from .neural import NeuralSegmenter

        return {
            "em": EMHSMMSegmenter._get_test_params(),
            "detector": NeuralSegmenter._get_test_params(),
            "n_stitched": 16,
            "library_demos": 4,
            "rounds": 1,
            "threads": 1,
        }

    @classmethod
    def _get_recovery_params(cls) -> dict:
        """Enough of both stages to recover the contract's easy sample."""
        from .em_hsmm import EMHSMMSegmenter
        from .neural import NeuralSegmenter

        return {
            "em": EMHSMMSegmenter._get_recovery_params(),
            "detector": NeuralSegmenter._get_recovery_params(),
            "n_stitched": 80,
            "library_demos": 6,
            "threads": 1,
        }

    # ---------------------------------------------------------------- fit
    def _check_settings(self) -> None:
        for name in ("em", "detector"):
            v = getattr(self, name)
            if v is not None and not isinstance(v, dict):
                raise ValueError(f"{name} must be a dict of settings or None; got {v!r}")
            if v is not None and "seed" in v:
                raise ValueError(f"{name}: give the seed as ClosedLoopSegmenter(seed=...)")
        if int(self.n_stitched) != self.n_stitched or self.n_stitched < 4:
            raise ValueError(f"n_stitched must be an integer >= 4; got {self.n_stitched}")
        if int(self.library_demos) != self.library_demos or self.library_demos < 2:
            raise ValueError(f"library_demos must be an integer >= 2; got {self.library_demos}")
        if not isinstance(self.self_train, bool):
            raise ValueError(f"self_train must be True or False; got {self.self_train!r}")
        r = self.rounds
        if isinstance(r, bool) or not isinstance(r, int | np.integer) or r < 1:
            raise ValueError(f"rounds must be an integer >= 1; got {r!r}")

    def _em_stage(self, proposal: str | None = None):
        """The EM learner of a round: the settings given, or started from a detector's file."""
        from .em_hsmm import EMHSMMSegmenter

        settings = dict(self.em or {}, seed=int(self.seed))
        if proposal is not None:
            settings.update(init="proposal", candidates=proposal)
        return EMHSMMSegmenter(**settings)

    def _new_detector(self):
        from .neural import NeuralSegmenter

        det_settings = dict(self.detector or {}, seed=int(self.seed))
        det_settings.setdefault("threads", self.threads)
        return NeuralSegmenter(**det_settings)

    def stitched_tasks(self, library, n_tasks: int | None = None):
        """The loop's StitchMP tasks of ``library``: half at rest, half blended, seeded."""
        from ..data import SegmentationDataset
        from ..stitch import StitchConfig, stitch

        n = int(self.n_stitched if n_tasks is None else n_tasks)
        half = n // 2
        parts = []
        for i, (regime, k) in enumerate((("rest", half), ("blend", n - half))):
            cfg = StitchConfig(regime=regime)  # at the library's rate: the data's
            parts.append(stitch(library, k, seed=1000 + 2 * int(self.seed) + i, config=cfg))
        return SegmentationDataset.concatenate(parts)

    def _round(self, X, dt, proposal, n_tasks):
        """One round: EM, its library, the stitched tasks, the detector trained on them."""
        em = self._em_stage(proposal)
        em.fit(X, dt=dt)
        lib = em.to_library(n_demos=int(self.library_demos), seed=int(self.seed))
        tasks = self.stitched_tasks(lib, n_tasks)
        det = self._new_detector()
        if self.self_train:  # the demonstrations, cut and named by the EM stage
            if (tasks.dt is None) != (dt is None) or (
                dt is not None and not np.isclose(tasks.dt, dt, rtol=1e-6)
            ):
                raise RuntimeError(  # the library is at the data's rate by construction
                    f"the stitched tasks' dt {tasks.dt} is not the demonstrations' {dt}"
                )
            view = det._dataset_view(tasks, tasks.dt)[0]
            TX = list(tasks.trajectories(view)) + list(X)
            TB = list(tasks.boundaries) + list(em.predict(X, dt=dt))
            TL = list(tasks.labels) + list(em.predict_labels(X, dt=dt))
            det.fit(TX, TB, TL, dt=tasks.dt)
        else:
            det.fit(tasks)
        return em, det, tasks

    def _fit(self, X, boundaries, labels, dt) -> None:
        """The rounds on ``X`` (boundaries and labels are not read): EM, library, detector."""
        import tempfile
        from pathlib import Path

        self._check_settings()
        n_tasks = int(getattr(self, "_n_stitched_override", self.n_stitched))
        self.em_stages, self.rounds_ = [], []
        proposal = None
        with tempfile.TemporaryDirectory() as tmp:
            for r in range(int(self.rounds)):
                em, det, tasks = self._round(X, dt, proposal, n_tasks)
                self.em_stages.append(em)
                val = getattr(det, "val_f_", None)
                self.rounds_.append(
                    {
                        "n_primitives": int(em.n_primitives_),
                        "synthetic_val_f": None if val is None else float(val),
                    }
                )
                if r + 1 < int(self.rounds):  # the next EM holds the file's bytes itself
                    proposal = str(Path(tmp) / f"detector{r}.npz")
                    det.save(proposal)
        self.em_segmenter = em
        self.detector_ = det
        self.n_primitives_ = int(em.n_primitives_)
        self.n_stitched_ = n_tasks
        self.stitched_dt_ = None if tasks.dt is None else float(tasks.dt)
        # the detector's F on its held-out stitched tasks (and, with self_train, the
        # pseudo-labelled demonstrations): the synthetic side of the synthetic-to-real
        # gap that benchmarks.compare reports
        self.synthetic_val_f_ = self.rounds_[-1]["synthetic_val_f"]

    def fit_recordings(self, recordings, indices=None, dt=None, n_stitched=None, unlabelled=False):
        """Fit on the recordings at ``indices`` without their boundaries or labels.

        The recordings are brought to the movement's rate as for any
        unsupervised segmenter (estimated without the labels), then fitted
        as by :meth:`fit`. ``unlabelled`` changes nothing (no label is ever
        read); ``n_stitched`` overrides the setting of that name for this fit
        only (the setting is left as it was; ``n_stitched_`` records the
        number used).
        """
        if n_stitched is None:
            return super().fit_recordings(recordings, indices, dt, unlabelled=True)
        if isinstance(n_stitched, bool) or int(n_stitched) != n_stitched or n_stitched < 4:
            raise ValueError(f"n_stitched must be an integer >= 4; got {n_stitched!r}")
        self._n_stitched_override = int(n_stitched)
        try:
            return super().fit_recordings(recordings, indices, dt, unlabelled=True)
        finally:
            del self._n_stitched_override

    # ------------------------------------------------------------ predict
    def _check_detector(self):
        det = getattr(self, "detector_", None)
        if det is None:
            raise ValueError("this ClosedLoopSegmenter holds no trained detector")
        return det

    def _predict(self, X, dt):
        return self._check_detector().predict(X, dt=dt)

    def _predict_proba(self, X, dt):
        return self._check_detector().predict_proba(X, dt=dt)

    def _predict_labels(self, X, dt):
        return self._check_detector().predict_labels(X, dt=dt)

    # -------------------------------------------------------- persistence
    def _get_state(self):
        """The learned attributes as any segmenter's, the detector's state nested in them."""
        det = self._check_detector()
        js, arrays = super()._get_state()
        js.pop("detector_")
        djs, darr = det._get_state()
        js["detector"] = {"params": det.get_params(), "state": djs}
        arrays.update({_DETECTOR + k: v for k, v in darr.items()})
        return js, arrays

    def _set_state(self, js, arrays):
        from .neural import NeuralSegmenter

        js = dict(js)
        try:
            spec = js.pop("detector")
            det = NeuralSegmenter(**spec["params"])
            det._set_state(
                spec["state"],
                {k[len(_DETECTOR) :]: v for k, v in arrays.items() if k.startswith(_DETECTOR)},
            )
        except (KeyError, TypeError) as exc:
            raise ValueError(f"saved ClosedLoopSegmenter lacks its detector ({exc})") from None
        super()._set_state(js, {k: v for k, v in arrays.items() if not k.startswith(_DETECTOR)})
        self.detector_ = det
        self.em_segmenter = None
        self.em_stages = []
        if not isinstance(self.n_dofs_, int) or self.n_dofs_ < 1:
            raise ValueError(f"saved ClosedLoopSegmenter has n_dofs_={self.n_dofs_!r}")
