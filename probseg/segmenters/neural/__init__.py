"""The neural boundary detector: a network trained on StitchMP tasks.

*The Application of Deep Learning in Movement Segmentation* trains a neural
network on StitchMP tasks, sequences of probabilistic movement primitives
(ProMPs; Paraschos et al. 2013) stitched in Cartesian space, and lets it find
the segmentation points of trajectories it has never seen; it does not give
the architecture. probseg's detector, :class:`NeuralSegmenter`:

* **Input** (:mod:`.inputs`): trajectories of any length, resampled to the
  model's rate ``model_dt``, whose first ``P`` columns are positions:
  Cartesian x y z (``P = 3``), or joint angles, any number of them, read as
  they are with no forward kinematics (``position_columns``, resolved by
  :func:`position_columns_of`: ``"auto"`` takes every column of joint
  recordings). Features computed inside: position relative to the
  trajectory's mean, velocity, acceleration (``P`` channels each) and speed,
  standardised with statistics learned at fit time (saved with the model).
  Columns after the positions are extra signals (a measured force, a
  gripper opening): each adds its value and its rate of change
  (:func:`features`; with ``signals="norm"`` each 3-vector adds its norm and
  the norm's rate), and a model fitted with ``E`` of them predicts on
  trajectories with the same ``P + E`` columns.
* **Network** (:mod:`.networks`, ``arch``): ``"tcn"``, a stack of non-causal
  dilated residual 1-D convolutions (dilations 1, 2, 4, ...; receptive
  field given by :meth:`NeuralSegmenter.receptive_field`), each block after
  a layer norm over channels (Ba et al. 2016): a temporal convolutional
  network after Bai, Kolter and Koltun (2018) and Lea et al. (2017); or
  ``"bigru"``, a bidirectional GRU (Cho et al. 2014). Both see
  context on both sides of a boundary and handle variable lengths with a
  mask over padding. A trajectory shorter than the receptive field is
  segmented all the same (the convolutions pad it); one shorter than
  ``min_length`` samples at the model's rate is refused, naming it.
  Missing samples follow :mod:`probseg.gaps` (refused unless
  :meth:`~probseg.segmenters.base.Segmenter.set_nan_policy` says otherwise).
* **Targets and loss** (:mod:`.training`): boundaries are rare events, so
  the target is the boundary indicator smoothed with a Gaussian of
  ``target_sigma`` samples and the loss is a binary cross-entropy whose
  positive part is weighted by ``pos_weight``.
* **Decision**: the per-step probability (``predict_proba``) goes through
  :func:`~probseg.segmenters.base.peaks_to_boundaries`; the threshold and
  minimum distance are chosen on a validation split of the training data by
  maximising the F-score at ``margin_s``.
* **Labels** (beyond the paper): when labels are given at fit time, a second
  head classifies every step into a primitive, and each predicted segment
  gets the primitive with the highest mean log-probability over its steps
  (``predict_labels``).
* **Real recordings** (beyond the paper; :mod:`.recordings`):
  :meth:`NeuralSegmenter.fit_recordings` trains on tasks stitched from a
  library of labelled recordings' segments and can bring the stitched data
  and the decision closer to the recordings (the ``transfer`` options,
  :data:`TRANSFER_OPTIONS`: those of :mod:`probseg.simreal`, recording
  statistics and whole-recording duration templates, velocity-continuous
  junctions, rests, augmentation; and the detector's own, calibration on
  the recordings, fine-tuning on them, and decoding under their label
  sequences and segment lengths with :func:`decode_sequences`,
  :mod:`.decoding`). There the input features default to ``"periodic"``:
  the speed channels plus :func:`periodicity`, a local autocorrelation
  score of the velocity. Labels that occur only in recordings the detector
  was not trained on cannot be predicted: their segments get the nearest
  known label, and sequence decoding only produces the training recordings'
  sequences.
* **Pretrained** (beyond the paper; :mod:`.general`): with
  ``features="general"`` the input channels do not depend on the number,
  order, units or scale of the columns, and one detector fits and predicts
  on trajectories of any channel counts. :meth:`NeuralSegmenter.pretrained`
  loads the one shipped with the package, trained on
  :func:`probseg.corpus.general_corpus`; it segments recordings without
  training on them, ``fit`` / ``fit_recordings`` fine-tune it
  (``warm_start``), and the registry's ``"neural_pretrained"``
  (:class:`~.pretrained.ZeroShotSegmenter`) is it used zero-shot.
* **Ensembles** (:mod:`.ensemble`, ``ensemble``): several networks, each
  with its own seed (and, from :meth:`NeuralSegmenter.fit_recordings`, its
  own stitched tasks, or its own features and ``transfer`` options), whose
  probabilities are averaged before the decision or the sequence decoding
  (Lakshminarayanan, Pritzel and Blundell 2017). The average depends less
  on the seeds than one network does on its seed.

Training runs on the CPU by default (``device="auto"`` takes a GPU when one is
present), batched with padding and bucketing by length, with a validation
F-score every epoch, early stopping, AdamW (Loshchilov and Hutter 2019) with a
one-cycle cosine learning-rate schedule (Smith and Topin 2019), a progress
bar, seeds that make runs repeatable, and per-epoch checkpoints
(``checkpoint``) from which an interrupted training resumes. Weights are saved
as plain arrays inside the segmenter's ``.npz`` (no pickle); checkpoints are
tensor-only ``torch.save`` files loaded with ``weights_only=True``.

Modules: :mod:`.inputs` (features), :mod:`.networks` (the networks, running
them), :mod:`.training` (training loop, checkpoints, the decision),
:mod:`.decoding` (sequence decoding with a duration prior), :mod:`.general`
(the channel-count-invariant features, the shipped models), :mod:`.ensemble`
(members and their mixture), :mod:`.options` (the ``transfer`` options),
:mod:`.recordings` (the recordings pipeline) and :mod:`.segmenter` (the
class). Everything public is importable from here.

References
----------
*The Application of Deep Learning in Movement Segmentation* (the neural
segmentation trained on StitchMP tasks; Algorithm 1, Table 1).

Paraschos, Daniel, Peters, Neumann (2013). Probabilistic movement primitives.
NeurIPS.

Bai, Kolter, Koltun (2018). An empirical evaluation of generic convolutional
and recurrent networks for sequence modeling. arXiv:1803.01271.

Lea, Flynn, Vidal, Reiter, Hager (2017). Temporal convolutional networks for
action segmentation and detection. CVPR.

Cho, van Merriënboer, Gulcehre, Bahdanau, Bougares, Schwenk, Bengio (2014).
Learning phrase representations using RNN encoder-decoder for statistical
machine translation. EMNLP.

Ba, Kiros, Hinton (2016). Layer normalization. arXiv:1607.06450.

Loshchilov, Hutter (2019). Decoupled weight decay regularization. ICLR.

Smith, Topin (2019). Super-convergence: very fast training of neural networks
using large learning rates. Proc. SPIE 11006.

Lakshminarayanan, Pritzel, Blundell (2017). Simple and scalable predictive
uncertainty estimation using deep ensembles. NeurIPS.

Yu (2010). Hidden semi-Markov models. Artificial Intelligence 174(2) (the
segment-level dynamic programme of :mod:`.decoding`).

Gelman, Carlin, Stern, Dunson, Vehtari, Rubin (2013). Bayesian Data Analysis,
3rd ed., CRC Press (the posterior predictive of a normal sample with unknown
mean and variance, a Student t: the duration prior of :mod:`.decoding`).
"""

from .decoding import (
    DECODE_BLOCK_ELEMENTS,
    SINGLE_DURATION_SIGMA,
    decode_sequences,
    log_duration_density,
)
from .ensemble import MEMBER_SETTINGS
from .general import GENERAL_CHANNELS, features, general_features, n_features
from .inputs import (
    FEATURE_SETS,
    PERIODIC_LAGS_S,
    PERIODIC_WINDOW_S,
    POSITION_COLUMNS,
    SIGNAL_MODES,
    periodicity,
    position_columns_of,
)
from .networks import ARCHS
from .options import TRANSFER_OPTIONS, parse_transfer
from .segmenter import NeuralSegmenter

# saved models name the class by its public path (the registry's), not the submodule
NeuralSegmenter.__module__ = __name__

__all__ = [
    "ARCHS",
    "DECODE_BLOCK_ELEMENTS",
    "FEATURE_SETS",
    "GENERAL_CHANNELS",
    "MEMBER_SETTINGS",
    "PERIODIC_LAGS_S",
    "PERIODIC_WINDOW_S",
    "POSITION_COLUMNS",
    "SIGNAL_MODES",
    "SINGLE_DURATION_SIGMA",
    "TRANSFER_OPTIONS",
    "NeuralSegmenter",
    "decode_sequences",
    "features",
    "general_features",
    "log_duration_density",
    "n_features",
    "parse_transfer",
    "periodicity",
    "position_columns_of",
]
