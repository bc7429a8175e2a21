"""The shipped pretrained detectors, and :class:`ZeroShotSegmenter`, the registered zero-shot one.

This package holds the model files of :data:`~..general.PRETRAINED`
(``general.npz``, written by ``python -m benchmarks.pretrain``), loaded by
:meth:`NeuralSegmenter.pretrained`. :class:`ZeroShotSegmenter`, registered as
``"neural_pretrained"``, makes the pretrained detector comparable with the
others in the benchmarks: its ``fit`` and ``fit_recordings`` learn nothing
from the data they are given, they load the shipped weights (zero-shot).
:class:`CalibratedSegmenter`, registered as ``"neural_calibrated"``, keeps
the shipped weights too but chooses its decision (threshold and minimum
distance) on the labelled training data, at the scale of their segments: the
step between zero-shot and fine-tuning, as cheap as a classic detector's
penalty search. To fine-tune the pretrained detector instead, use
``NeuralSegmenter.pretrained()`` and its ``fit`` / ``fit_recordings``.
"""

from __future__ import annotations

from functools import lru_cache

from ..general import pretrained_path
from ..segmenter import NeuralSegmenter

__all__ = ["ZeroShotSegmenter", "CalibratedSegmenter"]


def training_recordings(recordings, indices, dt):
    """``(indices, recordings, dt)`` of a ``fit_recordings`` call: every one by default,
    the set's ``dt`` before the one given; at least one recording."""
    idx = list(range(len(recordings))) if indices is None else [int(i) for i in indices]
    if not idx:
        raise ValueError("fit_recordings needs at least one training recording")
    dt_use = recordings.dt if recordings.dt is not None else dt
    return idx, [recordings.recordings[i] for i in idx], dt_use


@lru_cache(maxsize=4)
def _shipped_settings(name: str) -> tuple:
    """The settings of the shipped detector ``name`` (read once)."""
    pretrained_path(name)  # a clear error for an unknown name
    return tuple(sorted(NeuralSegmenter.pretrained(name).get_params().items()))


class ZeroShotSegmenter(NeuralSegmenter):
    """The pretrained detector ``name``, used as it is: fitting learns nothing.

    ``fit`` and ``fit_recordings`` only check their input and load the
    shipped weights, decision threshold and minimum distance; the data's
    channel count and rate are recorded as for any segmenter, so a fitted
    model predicts on trajectories of that channel count (the registry's
    contract). Its network has no label head (``has_labels = False``).
    A saved model holds the weights it was loaded with.

    Parameters
    ----------
    name : str
        Shipped detector (see :data:`~probseg.segmenters.neural.general.PRETRAINED`).
    device : {"cpu", "cuda", "auto"}
    threads : int or None
        torch threads (None: leave torch's setting).
    """

    supervised = False
    has_labels = False
    any_dofs = False
    trains_on_stitched = False
    #: the network needs 8 steps at its rate (0.02 s): 16 samples of data at twice the rate
    min_length = 16

    def __init__(self, name: str = "general", device: str = "cpu", threads: int | None = None):
        super().__init__(**dict(_shipped_settings(name)))
        self.name = name
        self.device = device
        self.threads = threads
        self.warm_start = False

    @classmethod
    def _get_test_params(cls) -> dict:
        """Nothing to make small: it trains nothing."""
        return {"threads": 1}

    @classmethod
    def _get_recovery_params(cls) -> dict:
        """The same: the shipped detector as it is."""
        return cls._get_test_params()

    def _fit(self, X, boundaries, labels, dt) -> None:
        """Take the shipped detector's learned state; the data are not read."""
        src = NeuralSegmenter.pretrained(self.name)
        for k, v in vars(src).items():
            if k.endswith("_") and not k.startswith("_"):
                setattr(self, k, v)

    def fit_recordings(self, recordings, indices=None, dt=None, n_stitched=None, unlabelled=False):
        """As :meth:`fit` on the recordings at ``indices``: nothing is learned from them.

        ``unlabelled=True`` leaves their boundaries out of the call too.
        """
        _, recs, dt_use = training_recordings(recordings, indices, dt)
        bounds = None if unlabelled else [r.boundaries for r in recs]
        return self.fit([r.data for r in recs], bounds, dt=dt_use)

    def predict_labels(self, X, dt=None):
        """Not available: the pretrained network has no label head."""
        raise NotImplementedError(f"{type(self).__name__} has no predict_labels (no label head)")


class CalibratedSegmenter(ZeroShotSegmenter):
    """The pretrained detector ``name`` with its decision chosen on labelled data.

    The network's weights are the shipped ones (nothing is trained); ``fit``
    chooses the threshold and the minimum distance between boundaries that
    give the best F at ``margin_s`` on the given trajectories and
    boundaries, on a grid that reaches the scale of their segments
    (:meth:`NeuralSegmenter.calibrate` with ``segment_scale=True``). Annotators
    mark boundaries at their own granularity (every movement, or whole
    activities); the shipped decision was tuned on the corpus' movements,
    and this is the one thing that learns which granularity the labels have.

    Parameters
    ----------
    name : str
        Shipped detector (see :data:`~probseg.segmenters.neural.general.PRETRAINED`).
    margin_s : float
        Margin in seconds of the F that the decision maximises (in samples
        when the data have no ``dt``).
    device : {"cpu", "cuda", "auto"}
    threads : int or None
        torch threads (None: leave torch's setting).

    Attributes
    ----------
    threshold_, min_distance_ : float, int
        The chosen decision (minimum distance in steps at the model's rate).
    calibration_f_ : float
        F at ``margin_s`` of that decision on the training data.
    """

    supervised = True

    def __init__(
        self,
        name: str = "general",
        margin_s: float = 0.25,
        device: str = "cpu",
        threads: int | None = None,
    ):
        super().__init__(name=name, device=device, threads=threads)
        self.margin_s = margin_s

    def _fit(self, X, boundaries, labels, dt) -> None:
        """The shipped weights, then the decision chosen on ``X`` and ``boundaries``."""
        if boundaries is None:
            raise ValueError(
                f"{type(self).__name__} needs boundaries: it chooses its decision on them"
            )
        super()._fit(X, boundaries, labels, dt)
        self.margin_samples_ = self._margin()
        self._fitted_on(X, dt)  # the data's channel count and rate, not the shipped corpus'
        self.calibrate(X, boundaries, dt=dt, segment_scale=True)

    def fit_recordings(self, recordings, indices=None, dt=None, n_stitched=None, unlabelled=False):
        """As :meth:`fit` on the recordings at ``indices`` and their boundaries.

        ``unlabelled=True`` is refused: the decision is chosen on the boundaries.
        """
        if unlabelled:
            raise ValueError(
                f"{type(self).__name__} chooses its decision on labelled boundaries; it cannot "
                "be fitted with unlabelled=True"
            )
        return super().fit_recordings(recordings, indices, dt, n_stitched)
