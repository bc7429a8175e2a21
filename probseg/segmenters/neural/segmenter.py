"""The neural boundary detector: a network trained on StitchMP tasks.

The paper trains a neural network on stitched ProMP tasks in Cartesian space
and lets it find the segmentation points of trajectories it has never seen;
it does not give the architecture. probseg's detector:

* **Input**: Cartesian trajectories of any length, resampled to the model's
  rate ``model_dt``. Features computed inside: position relative to the
  trajectory's mean, velocity, acceleration and speed, standardised with
  statistics learned at fit time (saved with the model). Columns after x y z
  are extra signals (a measured force, a gripper opening): each adds its
  value and its rate of change (:func:`features`; with ``signals="norm"``
  each 3-vector adds its norm and the norm's rate), and a model fitted with
  ``E`` of them predicts on trajectories with the same ``3 + E`` columns.
* **Network** (``arch``): ``"tcn"``, a stack of non-causal dilated residual 1-D
  convolutions (dilations 1, 2, 4, ...; receptive field printed by
  :meth:`NeuralSegmenter.receptive_field`), or ``"bigru"``, a bidirectional
  GRU. Both see context on both sides of a boundary and handle variable
  lengths with a mask over padding.
* **Targets and loss**: boundaries are rare events, so the target is the
  boundary indicator smoothed with a Gaussian of ``target_sigma`` samples and
  the loss is a binary cross-entropy whose positive part is weighted by
  ``pos_weight``.
* **Decision**: the per-step probability (``predict_proba``) goes through
  :func:`~probseg.segmenters.base.peaks_to_boundaries`; the threshold and
  minimum distance are chosen on a validation split of the training data by
  maximising the F-score at ``margin_s``.
* **Labels** (beyond the paper): when labels are given at fit time, a second
  head classifies every step into a primitive, and each predicted segment gets
  the primitive with the highest mean log-probability over its steps
  (``predict_labels``).

* **Real recordings** (beyond the paper): :meth:`NeuralSegmenter.fit_recordings`
  trains on tasks stitched from a library of labelled recordings' segments
  and can bring the stitched data and the decision closer to the
  recordings (the ``transfer`` options of :mod:`probseg.simreal`:
  recording statistics and whole-recording duration templates,
  velocity-continuous junctions, rests, augmentation, calibration on the
  recordings, fine-tuning on them, and decoding under their label sequences
  and segment lengths with :func:`decode_sequences`). There the input
  features default to ``"periodic"``: the speed channels plus
  :func:`periodicity`, a local autocorrelation score of the velocity.
  Labels that occur only in recordings the detector was not trained on
  cannot be predicted: their segments get the nearest known label, and
  sequence decoding only produces the training recordings' sequences.

* **Ensembles** (``ensemble``): several networks, each with its own seed
  (and, from :meth:`NeuralSegmenter.fit_recordings`, its own stitched tasks,
  or its own features and ``transfer`` options), whose probabilities are
  averaged before the decision or the sequence decoding. One network's
  result on real recordings depends on its seed more than on most options
  (``benchmarks.transfer``); the average of a few depends on it less.

Training runs on the CPU by default (``device="auto"`` takes a GPU when one is
present), batched with padding and bucketing by length, with a validation
F-score every epoch, early stopping, a cosine learning-rate schedule, a
progress bar, seeds that make runs repeatable, and per-epoch checkpoints
(``checkpoint``) from which an interrupted training resumes. Weights are saved
as plain arrays inside the segmenter's ``.npz`` (no pickle); checkpoints are
tensor-only ``torch.save`` files loaded with ``weights_only=True``.
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import numpy as np
from scipy.special import gammaln

from ..._validation import seconds_to_samples
from ...metrics import f_score
from ...simreal import STITCH_OPTIONS, parse_options
from ..base import Segmenter, checked_boundaries, peaks_to_boundaries, resample

#: options of the recordings pipeline: the data options of
#: :func:`probseg.simreal.stitch_like` and the detector's own (``calibrate``,
#: ``finetune``, ``decode``; see :class:`NeuralSegmenter`)
TRANSFER_OPTIONS = (*STITCH_OPTIONS, "calibrate", "finetune", "decode")


def parse_transfer(text) -> tuple[str, ...]:
    """``"stats,rest"`` / ``"all"`` / ``"none"`` / a sequence -> option tuple."""
    return parse_options(text, TRANSFER_OPTIONS, "transfer option")

__all__ = ["NeuralSegmenter", "decode_sequences", "features", "n_features", "periodicity"]

ARCHS = ("tcn", "bigru")
_WEIGHTS_PREFIX = "weights/"
_MEMBER_PREFIX = "member"


#: channels of every feature set for the three position columns alone
FEATURE_SETS = {"kinematic": 10, "speed": 13, "motion": 10, "periodic": 15}
#: the first columns of a trajectory are Cartesian positions; any further
#: columns are extra signals (a force, a gripper opening), see :func:`features`
POSITION_COLUMNS = 3

#: ``"periodic"`` features: window and lags of the local autocorrelation (seconds)
PERIODIC_WINDOW_S = 4.0
PERIODIC_LAGS_S = (0.3, 3.0)


def _moving_mean(a: np.ndarray, w: int) -> np.ndarray:
    if w <= 1 or len(a) < 2:
        return a
    c = np.cumsum(np.pad(a, (w // 2 + 1, w - 1 - w // 2), mode="edge"))
    return (c[w:] - c[:-w])[: len(a)] / w


def periodicity(v: np.ndarray, window: int, lags: tuple[int, int]) -> np.ndarray:
    """How much the movement around every step repeats itself, and at what lag.

    ``r_l(t)`` is the normalised correlation of the velocity with itself ``l``
    steps later, over the pairs whose midpoint lies within ``window`` steps
    centred on ``t``. A repeated stroke or circle correlates at its period
    ``l`` and anti-correlates at half of it, which a single reach (its
    velocity keeps one direction) never does, so the score is ``max_l
    min(r_l, -r_{l/2})`` over ``l`` in ``lags``: near 1 inside an
    oscillation, at most 0 in a reach or a rest.

    Parameters
    ----------
    v : ndarray, shape (T, D)
        Velocity.
    window : int
        Steps of the centred window.
    lags : (int, int)
        Smallest and largest period tried, in steps.

    Returns
    -------
    ndarray, shape (T, 2)
        The score and the best period over ``lags[1]`` (0 where no lag fits).
    """
    t = len(v)
    lo, hi = max(2, int(lags[0])), max(2, int(lags[1]))
    out = np.zeros((t, 2))
    if t < lo + 2:
        return out
    e = (v * v).sum(axis=1)

    def corr(lag):
        n = t - lag
        prod = (v[:n] * v[lag:]).sum(axis=1)
        # pairs (tau, tau + lag) with midpoint tau + lag / 2 in [t - w/2, t + w/2]
        start = np.clip(np.arange(t) - window // 2 - lag // 2, 0, n)
        stop = np.clip(np.arange(t) + window // 2 - lag // 2 + 1, 0, n)
        cp = np.concatenate([[0.0], np.cumsum(prod)])
        ca = np.concatenate([[0.0], np.cumsum(e[:n])])
        cb = np.concatenate([[0.0], np.cumsum(e[lag:])])
        num = cp[stop] - cp[start]
        den = np.sqrt(np.maximum((ca[stop] - ca[start]) * (cb[stop] - cb[start]), 1e-300))
        r = np.where(stop - start > 0, num / den, 0.0)
        return np.where(den > 1e-150, r, 0.0)

    cache: dict[int, np.ndarray] = {}
    best = np.full(t, -np.inf)
    arg = np.zeros(t)
    for lag in range(lo, min(hi, t - 2) + 1):
        half = max(1, lag // 2)
        for q in (lag, half):
            if q not in cache:
                cache[q] = corr(q)
        score = np.minimum(cache[lag], -cache[half])
        better = score > best
        best = np.where(better, score, best)
        arg = np.where(better, lag, arg)
    out[:, 0] = np.where(np.isfinite(best), best, 0.0)
    out[:, 1] = np.where(np.isfinite(best), arg / hi, 0.0)
    return out


#: how :func:`features` reads the columns after x y z
SIGNAL_MODES = ("components", "norm")


def features(
    x: np.ndarray,
    dt: float,
    kind: str = "kinematic",
    window: int | None = None,
    signals: str = "components",
) -> np.ndarray:
    """Per-step features of one Cartesian trajectory.

    Parameters
    ----------
    x : ndarray, shape (T, 3 + E)
        Cartesian positions, then ``E >= 0`` extra signals (a measured
        force, a gripper opening), read as ``signals`` says.
    dt : float
    kind : {"kinematic", "speed", "motion", "periodic"}
        ``"kinematic"``: position minus its mean (3), velocity (3),
        acceleration (3), speed (1). ``"speed"`` adds three channels that
        expose the speed whatever its scale: the speed divided by the
        trajectory's 95th-percentile speed, the log of that ratio (floored
        at 1e-3) and its running mean over ``window`` samples (default
        0.5 s), which stays high through an oscillation and drops in a rest.
        ``"motion"``: the ``"speed"`` channels without the position, so the
        input does not change when the workspace moves. ``"periodic"``: the
        ``"speed"`` channels and the two of :func:`periodicity` (window
        ``PERIODIC_WINDOW_S``, periods ``PERIODIC_LAGS_S``), which tell a
        repeated stroke or circle from a single reach.
    window : int, optional
        Samples of the running mean (``"speed"`` and ``"motion"``).
    signals : {"components", "norm"}
        ``"components"``: every extra column adds two channels, its value and
        its rate of change, after the position features. ``"norm"``: the
        extra columns are 3-vectors (a force, a torque; ``E`` a multiple of
        3), and each adds the norm and the norm's rate of change. The norm
        does not change when the vector turns, as when the same tool presses
        on a tilted surface, just as the speed does not when the workspace
        turns.

    Returns
    -------
    ndarray, shape (T, n_features(kind, E, signals)), float32
    """
    if kind not in FEATURE_SETS:
        raise ValueError(f"features must be one of {tuple(FEATURE_SETS)}; got {kind!r}")
    x = np.asarray(x)
    if x.ndim != 2 or x.shape[1] < POSITION_COLUMNS:
        raise ValueError(
            f"x must have shape (T, {POSITION_COLUMNS} + n_extra): Cartesian positions first; "
            f"got {x.shape}"
        )
    x, extra = x[:, :POSITION_COLUMNS], x[:, POSITION_COLUMNS:]
    extra = _signal_values(extra, signals)
    pos = x - x.mean(axis=0, keepdims=True)
    vel = np.gradient(x, dt, axis=0) if len(x) > 1 else np.zeros_like(x)
    acc = np.gradient(vel, dt, axis=0) if len(x) > 1 else np.zeros_like(x)
    speed = np.linalg.norm(vel, axis=1, keepdims=True)
    parts = [pos, vel, acc, speed] if kind != "motion" else [vel, acc, speed]
    if kind in ("speed", "motion", "periodic"):
        top = float(np.percentile(speed, 95)) if len(speed) else 0.0
        rel = speed / top if top > 0 else np.zeros_like(speed)
        w = int(window) if window is not None else max(1, int(round(0.5 / dt)))
        parts += [rel, np.log(np.maximum(rel, 1e-3)), _moving_mean(rel[:, 0], w)[:, None]]
    if kind == "periodic":
        # window and lags in seconds; steps when ``window`` is given (no dt)
        per_s = 1.0 / dt if window is None else w / 0.5
        lags = (PERIODIC_LAGS_S[0] * per_s, PERIODIC_LAGS_S[1] * per_s)
        parts.append(periodicity(vel, max(3, int(round(PERIODIC_WINDOW_S * per_s))), lags))
    if extra.shape[1]:
        rate = np.gradient(extra, dt, axis=0) if len(x) > 1 else np.zeros_like(extra)
        parts += [extra, rate]
    return np.concatenate(parts, axis=1).astype(np.float32)


def _signal_values(extra: np.ndarray, signals: str) -> np.ndarray:
    """The extra columns as :func:`features` reads them (see ``signals`` there)."""
    if signals not in SIGNAL_MODES:
        raise ValueError(f"signals must be one of {SIGNAL_MODES}; got {signals!r}")
    if signals == "components" or extra.shape[1] == 0:
        return extra
    if extra.shape[1] % 3:
        raise ValueError(
            f'signals="norm" reads the columns after x y z as 3-vectors; there are '
            f"{extra.shape[1]}, not a multiple of 3"
        )
    return np.linalg.norm(extra.reshape(len(extra), -1, 3), axis=2)


def n_features(kind: str, n_extra: int = 0, signals: str = "components") -> int:
    """Channels of :func:`features` for ``n_extra`` signals beside the positions."""
    if kind not in FEATURE_SETS:
        raise ValueError(f"features must be one of {tuple(FEATURE_SETS)}; got {kind!r}")
    if signals not in SIGNAL_MODES:
        raise ValueError(f"signals must be one of {SIGNAL_MODES}; got {signals!r}")
    n = int(n_extra) if signals == "components" else int(n_extra) // 3
    return FEATURE_SETS[kind] + 2 * n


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


def _mix_outputs(outs: list[np.ndarray]) -> np.ndarray:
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


def _boundary_proba(o: np.ndarray) -> np.ndarray:
    """Boundary probability per step from network outputs (row 0: the logit)."""
    return 1.0 / (1.0 + np.exp(-o[0]))


def _fit_member(job, in_process: bool = False):
    """Fit one ensemble member; in a worker process, return its state to rebuild it."""
    cls, params, how, data, split_seed = job
    c = cls(**params)
    if split_seed is not None:
        c._split_seed = split_seed
    getattr(c, how)(*data)
    if in_process:
        return c
    js, arrays = c._get_state()
    return js, arrays, c._val_split


def _smoothed_targets(n: int, bounds: np.ndarray, sigma: float) -> np.ndarray:
    y = np.zeros(n, dtype=np.float32)
    if len(bounds) == 0:
        return y
    idx = np.arange(n)
    # distance to the nearest boundary
    pos = np.searchsorted(bounds, idx)
    left = np.abs(idx - bounds[np.clip(pos - 1, 0, len(bounds) - 1)])
    right = np.abs(bounds[np.clip(pos, 0, len(bounds) - 1)] - idx)
    d = np.minimum(left, right).astype(np.float32)
    return np.exp(-0.5 * (d / sigma) ** 2) if sigma > 0 else (d == 0).astype(np.float32)


def _build_net(
    arch: str, n_in: int, width: int, depth: int, kernel: int, n_classes: int, dropout: float
):
    import torch
    from torch import nn

    class _ChannelNorm(nn.Module):
        """Layer norm over channels at every time step (no statistics over time).

        ``layer_norm`` over the last axis of the (B, T, C) view is several
        times faster than reducing over the channel axis of (B, C, T).
        """

        def __init__(self, c):
            super().__init__()
            self.weight = nn.Parameter(torch.ones(c))
            self.bias = nn.Parameter(torch.zeros(c))

        def forward(self, x):
            y = nn.functional.layer_norm(x.transpose(1, 2), (x.shape[1],), self.weight, self.bias)
            return y.transpose(1, 2)

    class TCN(nn.Module):
        """Non-causal dilated residual convolutions; padding keeps the length."""

        def __init__(self):
            super().__init__()
            self.inp = nn.Conv1d(n_in, width, 1)
            self.blocks = nn.ModuleList()
            for i in range(depth):
                dil = 2**i
                self.blocks.append(
                    nn.Sequential(
                        nn.Conv1d(
                            width, width, kernel, dilation=dil, padding=dil * (kernel - 1) // 2
                        ),
                        nn.GELU(),
                        nn.Dropout(dropout),
                        nn.Conv1d(width, width, 1),
                    )
                )
            self.norms = nn.ModuleList([_ChannelNorm(width) for _ in range(depth)])
            self.head = nn.Conv1d(width, 1 + n_classes, 1)

        def forward(self, x, mask):  # x: (B, C, T), mask: (B, 1, T)
            h = self.inp(x) * mask
            for blk, nrm in zip(self.blocks, self.norms, strict=True):
                # every layer's input is zero on padding, exactly like the
                # convolution's own zero padding of an unpadded sequence: the
                # output of a trajectory does not depend on its batch
                h = h + blk(nrm(h) * mask) * mask
            return self.head(h)  # (B, 1 + K, T)

    class BiGRU(nn.Module):
        def __init__(self):
            super().__init__()
            self.inp = nn.Linear(n_in, width)
            self.rnn = nn.GRU(
                width,
                width // 2,
                num_layers=max(1, depth // 3),
                batch_first=True,
                bidirectional=True,
                dropout=dropout if depth // 3 > 1 else 0.0,
            )
            self.head = nn.Linear(width, 1 + n_classes)

        def forward(self, x, mask):
            lengths = mask[:, 0].sum(dim=1).long().cpu()
            h = self.inp(x.transpose(1, 2))
            packed = nn.utils.rnn.pack_padded_sequence(
                h, lengths, batch_first=True, enforce_sorted=False
            )
            out, _ = self.rnn(packed)
            out, _ = nn.utils.rnn.pad_packed_sequence(
                out, batch_first=True, total_length=x.shape[2]
            )
            return self.head(out).transpose(1, 2)

    if arch == "tcn":
        return TCN()
    if arch == "bigru":
        return BiGRU()
    raise ValueError(f"arch must be one of {ARCHS}; got {arch!r}")


def decode_sequences(logp, log_pb, sequences, log_prior=None, min_len=None, log_dur=None):
    """Best segmentation that follows one of the given label sequences.

    A segmentation into labels ``c_1 .. c_L`` (one of ``sequences``) scores
    the sum of ``logp[c_j, t]`` over the steps of every segment plus
    ``log_pb`` at every interior boundary plus the sequence's ``log_prior``;
    segments of label ``k`` are at least ``min_len[k]`` steps long. The
    maximum over all segmentations and sequences is found exactly by a
    dynamic programme over segment ends with running maxima, O(L T) per
    sequence.

    Parameters
    ----------
    logp : ndarray, shape (K, T)
        Per-step log-probability of every label.
    log_pb : ndarray, shape (T,)
        Log-probability of a boundary at every step.
    sequences : list of list of int
        Allowed label sequences (indices into ``logp``'s rows).
    log_prior : sequence of float, optional
        Log prior of every sequence (default 0).
    min_len : sequence of int, optional
        Shortest segment per label (default 1).
    log_dur : list, optional
        Duration prior: for every sequence ``None`` or one ``(mu, sigma)``
        or ``(mu, sigma, dof)`` per segment, the distribution of the log of
        that segment's length in steps (normal, or Student t with ``dof``
        degrees of freedom), whose log density over the length is added to
        the score. A sequence with a prior is solved by the exact O(L T^2)
        programme over segment starts and ends.

    Returns
    -------
    (ndarray of int64, int)
        Interior boundaries and the index of the chosen sequence; empty
        boundaries and -1 when no sequence fits into ``T`` steps.
    """
    logp = np.asarray(logp, dtype=np.float64)
    k, t = logp.shape
    log_pb = np.asarray(log_pb, dtype=np.float64)
    cum = np.zeros((k, t + 1))
    np.cumsum(logp, axis=1, out=cum[:, 1:])
    mins = np.ones(k, dtype=np.int64) if min_len is None else np.maximum(1, min_len)
    prior = np.zeros(len(sequences)) if log_prior is None else np.asarray(log_prior, float)
    pos = np.arange(t + 1)
    bonus = np.concatenate([log_pb, [-np.inf]])  # a boundary at T is not interior
    best = (-np.inf, np.zeros(0, dtype=np.int64), -1)
    for q, seq in enumerate(sequences):
        if int(mins[list(seq)].sum()) > t:
            continue
        a = np.full(t + 1, -np.inf)
        a[0] = 0.0
        back = []
        durs = None if log_dur is None else log_dur[q]
        for j, c in enumerate(seq):
            g = a - cum[c] + (bonus if j > 0 else 0.0)
            if j == 0:
                g[1:] = -np.inf  # the first segment starts at 0
            if durs is not None:
                a, arg = _duration_step(g, cum[c], int(mins[c]), durs[j])
                back.append(arg)
                continue
            m = np.maximum.accumulate(g)
            arg = np.maximum.accumulate(np.where(g >= m, pos, 0))
            new = np.full(t + 1, -np.inf)
            w = int(mins[c])
            new[w:] = cum[c][w:] + m[: t + 1 - w]
            back.append(np.concatenate([np.zeros(w, dtype=np.int64), arg[: t + 1 - w]]))
            a = new
        score = a[t] + prior[q]
        if score > best[0]:
            ends = [t]
            for j in range(len(seq) - 1, 0, -1):
                ends.append(int(back[j][ends[-1]]))
            best = (score, np.asarray(ends[:0:-1], dtype=np.int64), q)
    return best[1], best[2]


def log_duration_density(ld: np.ndarray, params) -> np.ndarray:
    """Log density over the length ``d`` of a segment, given ``ld = log d``.

    ``params`` is ``(mu, sigma)``: ``log d`` normal; or ``(mu, sigma,
    dof)``: ``log d`` Student t with ``dof`` degrees of freedom, location
    ``mu`` and scale ``sigma``. Both include the Jacobian ``-log d``.
    """
    mu, sigma = float(params[0]), float(params[1])
    z = (ld - mu) / sigma
    if len(params) < 3 or params[2] is None or not np.isfinite(params[2]):
        return -0.5 * z**2 - ld - np.log(sigma) - 0.5 * np.log(2 * np.pi)
    nu = float(params[2])
    c = gammaln(0.5 * (nu + 1)) - gammaln(0.5 * nu) - 0.5 * np.log(nu * np.pi)
    return c - 0.5 * (nu + 1) * np.log1p(z**2 / nu) - ld - np.log(sigma)


#: elements of the (ends x starts) block the duration-prior programme holds at
#: once (float64): memory stays bounded whatever the trajectory's length
DECODE_BLOCK_ELEMENTS = 1 << 22


def _duration_step(g, cum_c, w, params):
    """One segment of the duration-prior programme: best start for every end.

    ``new[e] = cum_c[e] + max_s (g[s] + dens(e - s))`` over ``e - s >= w``,
    with ``dens`` of :func:`log_duration_density` (``params``). The score of
    a start depends on ``e - s`` only, so a row of ends is a window of one
    reversed table of the density over lags (a strided view, no index
    arrays); rows are taken in blocks of :data:`DECODE_BLOCK_ELEMENTS`.
    """
    n = len(g)
    lags = np.arange(-(n - 1), n)
    table = np.full(2 * n - 1, -np.inf)
    ok = lags >= max(1, w)
    table[ok] = log_duration_density(np.log(lags[ok].astype(np.float64)), params)
    # row e, start s -> table[e - s + n - 1] = rev[n - 1 - e + s]
    windows = np.lib.stride_tricks.sliding_window_view(table[::-1], n)
    new = np.full(n, -np.inf)
    arg = np.zeros(n, dtype=np.int64)
    rows = max(1, DECODE_BLOCK_ELEMENTS // max(n, 1))
    for e0 in range(0, n, rows):
        e1 = min(n, e0 + rows)
        m = windows[n - e1 : n - e0][::-1] + g[None, :]
        a = np.argmax(m, axis=1)
        best = m[np.arange(e1 - e0), a]
        fin = np.isfinite(best)
        new[e0:e1] = np.where(fin, cum_c[e0:e1] + best, -np.inf)
        arg[e0:e1] = np.where(fin, a, 0)
    return new, arg


#: spread of the log duration of a phase seen once (duration prior of ``decode``)
SINGLE_DURATION_SIGMA = 0.3


def _slot_log_normals(seq, labels, boundaries, lengths, ratio, index):
    """Distribution of the log length (model steps) of every segment of ``seq``.

    From the ``n`` labelled trajectories whose label sequence is ``seq``.
    For ``n >= 2``: ``(mu, sigma, dof)``, the posterior predictive of a
    normal log length with unknown mean and variance (flat prior on the
    mean and log sd): Student t with ``n - 1`` degrees of freedom, location
    the mean and scale ``s * sqrt(1 + 1/n)``, ``s`` the sample sd floored at
    0.1. Two or three recordings that happen to agree closely thus do not
    rule out a length a third of theirs longer, as a normal with their sd
    would. For ``n = 1``: ``(log d, SINGLE_DURATION_SIGMA)``, normal.
    """
    rows = []
    for lab, b, n in zip(labels, boundaries, lengths, strict=True):
        if tuple(s_ for s_ in lab if s_ in index) != tuple(seq) or len(lab) != len(seq):
            continue
        edges = np.concatenate([[0], b, [n]]).astype(np.float64) * ratio
        rows.append(np.log(np.maximum(np.diff(edges), 1.0)))
    if not rows:
        return None
    r = np.asarray(rows)
    n = len(r)
    if n == 1:
        return [[float(m), SINGLE_DURATION_SIGMA] for m in r[0]]
    sd = np.maximum(r.std(axis=0, ddof=1), 0.1) * np.sqrt(1.0 + 1.0 / n)
    return [[float(m), float(v), float(n - 1)] for m, v in zip(r.mean(axis=0), sd, strict=True)]


class NeuralSegmenter(Segmenter):
    """Neural boundary detector trained on labelled (e.g. stitched) trajectories.

    Parameters
    ----------
    arch : {"tcn", "bigru"}
        Network type (see the module docstring).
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
    features : {"auto", "kinematic", "speed", "motion", "periodic"}
        Input channels (see :func:`features`). ``"auto"``: ``"kinematic"``
        for :meth:`fit` (the paper's synthetic protocol, as in Table 1) and
        ``"periodic"`` for :meth:`fit_recordings`, where real speeds differ in
        scale from stitched ones and a periodic phase must be told from the
        reach before it (measured by ``benchmarks.transfer``).
    transfer : str
        Options of :meth:`fit_recordings`, a comma-separated subset of
        :data:`TRANSFER_OPTIONS` (or ``all``, ``none``); see
        :mod:`probseg.simreal`. :meth:`fit` ignores it.
    stitched_n : int
        Tasks stitched by :meth:`fit_recordings`.
    finetune_epochs : int
        Epochs of the ``finetune`` option.
    duration_prior : bool
        With ``decode``: add a log-normal prior on every segment's length,
        fitted per label sequence and position on the training recordings
        (see :func:`decode_sequences`).
    decode_scale : float or None
        With ``decode``: factor on the network's per-step log-probabilities
        in the decoder. Neighbouring outputs see nearly the same input
        window, so their sum counts the same evidence many times over and
        outweighs the sequence and duration priors; a factor below 1 gives
        the priors more say. None: ``2 / receptive_field()`` for the TCN (one
        observation per half receptive field), 0.02 for the BiGRU. Default
        1: on the grating recordings the duration prior then overrules a
        label head that is right (``benchmarks.transfer``).
    n_jobs : int
        Processes that train ensemble members side by side (one torch
        thread each unless ``threads`` is set). With ``threads=1`` the
        result does not depend on it.
    signals : {"components", "norm"}
        How the columns after x y z enter the features (see
        :func:`features`): each column on its own, or the norm of each
        3-vector (a force), which a turned surface does not change.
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
    """

    supervised = True
    has_proba = True
    has_labels = True
    min_length = 8
    #: on labelled recordings, benchmarks.compare trains it on StitchMP tasks
    #: stitched from a library of the training recordings' segments (the paper's
    #: protocol), not on the recordings themselves
    trains_on_stitched = True
    position_columns = POSITION_COLUMNS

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
        finetune_epochs: int = 10,
        duration_prior: bool = True,
        decode_scale: float | None = 1.0,
        ensemble: int | list = 1,
        signals: str = "components",
        n_jobs: int = 1,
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
        self.finetune_epochs = finetune_epochs
        self.duration_prior = duration_prior
        self.decode_scale = decode_scale
        self.ensemble = ensemble
        self.signals = signals
        self.n_jobs = n_jobs

    @classmethod
    def _get_test_params(cls) -> dict:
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
        # enough training for the contract's easy sample (20 short tasks)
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

    # --------------------------------------------------------------- setup
    def _validate(self) -> None:
        if self.arch not in ARCHS:
            raise ValueError(f"arch must be one of {ARCHS}; got {self.arch!r}")
        for name in ("width", "depth", "kernel", "epochs", "batch_size", "patience"):
            v = getattr(self, name)
            if int(v) != v or v < 1:
                raise ValueError(f"{name} must be a positive integer; got {v!r}")
        if self.kernel % 2 == 0:
            raise ValueError(f"kernel must be odd (centred convolutions); got {self.kernel}")
        if not 0 < self.val_fraction < 1:
            raise ValueError(f"val_fraction must be in (0, 1); got {self.val_fraction}")
        if self.model_dt is not None and not self.model_dt > 0:
            raise ValueError(f"model_dt must be > 0 seconds or None; got {self.model_dt}")
        if self.features != "auto" and self.features not in FEATURE_SETS:
            raise ValueError(
                f"features must be 'auto' or one of {tuple(FEATURE_SETS)}; got {self.features!r}"
            )

        parse_transfer(self.transfer)
        if self.decode_scale is not None and not (
            np.isfinite(self.decode_scale) and self.decode_scale > 0
        ):
            raise ValueError(f"decode_scale must be > 0 or None; got {self.decode_scale!r}")
        for name in ("stitched_n", "finetune_epochs", "n_jobs"):
            v = getattr(self, name)
            if int(v) != v or v < 1:
                raise ValueError(f"{name} must be a positive integer; got {v!r}")
        if self.signals not in SIGNAL_MODES:
            raise ValueError(f"signals must be one of {SIGNAL_MODES}; got {self.signals!r}")
        specs = self._member_specs()
        shared = None
        for m, spec in enumerate(specs):
            opts = set(parse_transfer(spec.get("transfer", self.transfer)))
            if spec.get("features", "auto") not in ("auto", *FEATURE_SETS):
                raise ValueError(
                    f"ensemble[{m}]: features must be 'auto' or one of {tuple(FEATURE_SETS)}; "
                    f"got {spec['features']!r}"
                )
            if spec.get("signals", self.signals) not in SIGNAL_MODES:
                raise ValueError(
                    f"ensemble[{m}]: signals must be one of {SIGNAL_MODES}; got {spec['signals']!r}"
                )
            key = opts & {"decode", "calibrate"}
            if shared is not None and key != shared:
                raise ValueError(
                    f"ensemble[{m}]: every member needs the same decode and calibrate options; "
                    f"member 0 has {sorted(shared)}, this one {sorted(key)}"
                )
            shared = key

    def _is_ensemble(self) -> bool:
        """Members to train: a list of settings (even of one), or more than one seed."""
        return isinstance(self.ensemble, (list, tuple)) or len(self._member_specs()) > 1

    def _member_specs(self) -> list[dict]:
        """The overrides of every ensemble member (validated)."""
        e = self.ensemble
        if isinstance(e, bool) or not isinstance(e, (int, np.integer, list, tuple)):
            raise ValueError(f"ensemble must be a positive integer or a list of dicts; got {e!r}")
        if isinstance(e, (int, np.integer)):
            if e < 1:
                raise ValueError(f"ensemble must be a positive integer; got {e!r}")
            return [{"seed": self.seed + m} for m in range(int(e))]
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
            out.append({"seed": self.seed + m, **d})
        return out

    def _fit_members(self, how: str, data: tuple, same_split: bool) -> None:
        """Train every ensemble member (``how``: ``"fit"`` or ``"fit_recordings"`` on
        ``data``), in ``n_jobs`` processes; adopt member 0's state."""
        jobs = []
        for m, spec in enumerate(self._member_specs()):
            params = {**self.get_params(), "ensemble": 1, "n_jobs": 1, **spec}
            if self.checkpoint:
                params["checkpoint"] = f"{self.checkpoint}.member{m}"
            if int(self.n_jobs) > 1 and params["threads"] is None:
                params["threads"] = 1  # one core per member process
            jobs.append((type(self), params, how, data, self.seed if same_split else None))
        if int(self.n_jobs) == 1:
            members = [_fit_member(job, in_process=True) for job in jobs]
        else:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor

            workers = min(int(self.n_jobs), len(jobs))
            with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as ex:
                states = list(ex.map(_fit_member, jobs))
            members = []
            for (cls, params, *_), (js, arrays, val_split) in zip(jobs, states, strict=True):
                c = cls(**{**params, "threads": self.threads})  # predicts in this process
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
                setattr(self, k, v)
        self.members_ = members  # the outputs are theirs (member 0's settings may differ)
        # the average's decision, on member 0's validation split
        Xv, Bv = head._val_split
        self.threshold_, self.min_distance_, self.val_f_ = self._decision_for(
            Xv, self.model_dt_, Bv
        )
        self.calibrated_on_ = "validation split of member 0's training data"

    def receptive_field(self) -> int:
        """Samples of context the TCN sees (at ``model_dt``); -1 for the BiGRU (all)."""
        if self.arch != "tcn":
            return -1
        return 1 + (self.kernel - 1) * (2**self.depth - 1)

    def _decode_scale(self) -> float:
        if self.decode_scale is not None:
            return float(self.decode_scale)
        rf = self.receptive_field()
        return 2.0 / rf if rf > 0 else 0.02

    def _torch(self):
        import torch

        if self.threads is not None:
            torch.set_num_threads(int(self.threads))
        if self.device == "auto":
            dev = "cuda" if torch.cuda.is_available() else "cpu"
        else:
            dev = self.device
        return torch, torch.device(dev)

    def _to_model_rate(self, x: np.ndarray, dt: float | None) -> np.ndarray:
        mdt = self.model_dt_
        if dt is None or mdt is None or np.isclose(dt, mdt):
            return x
        return resample(x, dt, mdt)

    def _feats(self, X, dt) -> list[np.ndarray]:
        return [(f - self.feat_mean_) / self.feat_std_ for f in self._raw_feats(X, dt)]

    def _raw_feats(self, X, dt) -> list[np.ndarray]:
        step = self.model_dt_ if self.model_dt_ is not None else 1.0
        window = None if self.model_dt_ is not None else 25
        kind = self._feature_kind()
        return [features(self._to_model_rate(x, dt), step, kind, window, self.signals) for x in X]

    def _feature_kind(self) -> str:
        """The feature set in use: ``features``, with ``"auto"`` resolved at fit time."""
        return getattr(self, "features_", None) or (
            "kinematic" if self.features == "auto" else self.features
        )

    def _model_bounds(self, X, boundaries, dt) -> tuple[list, list]:
        """Trajectories and boundaries at the model's rate."""
        ratio = 1.0 if dt is None or self.model_dt_ is None else dt / self.model_dt_
        Xm = [self._to_model_rate(x, dt) for x in X]
        Bm = [
            np.unique(np.clip(np.rint(np.asarray(b) * ratio).astype(np.int64), 1, len(x) - 1))
            for b, x in zip(boundaries, Xm, strict=True)
        ]
        return Xm, Bm

    def _targets(self, feats, Bm, labels):
        """Smoothed boundary targets and per-step classes (-100: no class)."""
        cls_index = {c: i for i, c in enumerate(self.classes_)}
        targets, classes = [], []
        for i, (f, b) in enumerate(zip(feats, Bm, strict=True)):
            targets.append(_smoothed_targets(len(f), b, self.target_sigma))
            if self.classes_:
                edges = np.concatenate([[0], b, [len(f)]])
                if labels is None or len(labels[i]) != len(edges) - 1:
                    c = np.full(len(f), -100)
                else:
                    c = np.repeat([cls_index.get(s, -100) for s in labels[i]], np.diff(edges))
                classes.append(c.astype(np.int64))
        return targets, classes

    def _margin(self) -> int:
        if self.model_dt_ is not None:
            return max(1, seconds_to_samples(self.margin_s, self.model_dt_, "margin_s"))
        return max(1, int(self.margin_s))

    # ---------------------------------------------------------------- fit
    def _fit(self, X, boundaries, labels, dt) -> None:
        self._validate()
        if self._is_ensemble():
            self._fit_members("fit", (X, boundaries, labels, dt), same_split=True)
            return
        self.members_ = []
        torch, device = self._torch()
        if X[0].shape[1] < POSITION_COLUMNS:
            raise ValueError(
                f"NeuralSegmenter reads Cartesian positions (3 columns, then optional extra "
                f"signals); X has {X[0].shape[1]}"
            )
        if self.model_dt is not None and dt is None:
            raise ValueError(
                "the training data have no dt; give model_dt=None to run at the data's sample rate"
            )
        self.model_dt_ = None if dt is None else (self.model_dt or dt)
        self.dt_fit_ = dt
        self.grammar_ = None
        Xm, Bm = self._model_bounds(X, boundaries, dt)
        step = self.model_dt_ if self.model_dt_ is not None else 1.0
        window = None if self.model_dt_ is not None else 25
        if self.features == "auto":
            self.features_ = "periodic" if getattr(self, "_from_recordings", False) else "kinematic"
        else:
            self.features_ = self.features
        raw = [features(x, step, self.features_, window, self.signals) for x in Xm]
        cat = np.concatenate(raw)
        self.feat_mean_ = cat.mean(axis=0).astype(np.float32)
        self.feat_std_ = (cat.std(axis=0) + 1e-6).astype(np.float32)
        feats = [(f - self.feat_mean_) / self.feat_std_ for f in raw]
        self.classes_ = sorted({s for lab in labels for s in lab}) if labels is not None else []
        k = len(self.classes_)
        targets, classes = self._targets(feats, Bm, labels)
        # split
        rng = np.random.default_rng(getattr(self, "_split_seed", self.seed))
        n = len(feats)
        n_val = max(1, int(round(self.val_fraction * n))) if n > 1 else 0
        perm = rng.permutation(n)
        val_idx, tr_idx = np.sort(perm[:n_val]), np.sort(perm[n_val:])
        if len(tr_idx) == 0:
            tr_idx = val_idx
        if len(val_idx) == 0:  # one trajectory: it validates itself
            val_idx = tr_idx
        torch.manual_seed(self.seed)
        net = _build_net(
            self.arch,
            n_features(self._feature_kind(), X[0].shape[1] - POSITION_COLUMNS, self.signals),
            self.width,
            self.depth,
            self.kernel,
            k,
            self.dropout,
        ).to(device)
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
        probs = self._proba_feats(net, val_feats, torch, device)
        self.threshold_, self.min_distance_, self.val_f_ = self._tune_decision(
            probs, val_bounds, margin
        )
        self.calibrated_on_ = "validation split of the training data"

    def _train_loop(
        self,
        net,
        feats,
        targets,
        classes,
        val_feats,
        val_bounds,
        epochs,
        lr,
        ckpt,
        desc,
        torch,
        device,
    ) -> dict:
        """Train ``net`` in place; keeps the epoch with the best validation F."""
        k = len(self.classes_)
        opt = torch.optim.AdamW(net.parameters(), lr=lr, weight_decay=self.weight_decay)
        n_batches = math.ceil(len(feats) / self.batch_size)
        sched = torch.optim.lr_scheduler.OneCycleLR(
            opt, max_lr=lr, total_steps=max(1, epochs * n_batches), pct_start=0.15
        )
        margin = self._margin()
        state = {"epoch": 0, "best_f": -1.0, "bad": 0, "best": None, "history": []}
        fingerprint = self._fingerprint(feats, [np.flatnonzero(t > 0.99) for t in targets])
        if ckpt is not None and ckpt.exists():
            state = self._resume(ckpt, fingerprint, net, opt, sched, state)
        bar = None
        if self.progress:
            from tqdm import tqdm

            bar = tqdm(total=epochs, initial=state["epoch"], desc=desc, unit="epoch")
        lengths = np.array([len(f) for f in feats])
        all_idx = np.arange(len(feats))
        pos_w = torch.tensor(float(self.pos_weight), device=device)
        for epoch in range(state["epoch"], epochs):
            net.train()
            erng = np.random.default_rng([self.seed, epoch])
            total, count = 0.0, 0
            for bi in self._batches(all_idx, lengths, erng):
                xb, mb, yb, cb = self._collate(bi, feats, targets, classes, torch, device)
                out = net(xb, mb)
                m = mb[:, 0]
                bce = torch.nn.functional.binary_cross_entropy_with_logits(
                    out[:, 0], yb, reduction="none", pos_weight=pos_w
                )
                loss = (bce * m).sum() / m.sum()
                if k:
                    cb = torch.where(m > 0, cb, torch.full_like(cb, -100))
                    ce = torch.nn.functional.cross_entropy(
                        out[:, 1:], cb, reduction="none", ignore_index=-100
                    )
                    n_lab = (cb != -100).sum()
                    if int(n_lab) > 0:
                        loss = loss + self.label_weight * ce.sum() / n_lab
                opt.zero_grad()
                loss.backward()
                torch.nn.utils.clip_grad_norm_(net.parameters(), 1.0)
                opt.step()
                sched.step()
                total += float(loss.detach()) * len(bi)
                count += len(bi)
            val_f = self._val_f(net, val_feats, val_bounds, margin, torch, device)
            state["history"].append(
                {"epoch": epoch, "loss": total / max(count, 1), "val_f": val_f, "stage": desc}
            )
            if val_f > state["best_f"]:
                state["best_f"], state["bad"] = val_f, 0
                state["best"] = {k_: v.detach().cpu().clone() for k_, v in net.state_dict().items()}
            else:
                state["bad"] += 1
            state["epoch"] = epoch + 1
            if bar is not None:
                bar.set_postfix(loss=f"{total / max(count, 1):.4f}", val_f=f"{val_f:.3f}")
                bar.update(1)
            if ckpt is not None:
                self._save_checkpoint(ckpt, fingerprint, net, opt, sched, state)
            if state["bad"] >= self.patience:
                break
        if bar is not None:
            bar.close()
        if state["best"] is not None:
            net.load_state_dict(state["best"])
        net.eval()
        return state

    # ------------------------------------------------- recordings pipeline
    def fit_recordings(self, recordings, indices=None, dt=None, n_stitched=None) -> NeuralSegmenter:
        """Train on StitchMP tasks that follow some labelled recordings.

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
            At one rate (``probseg.recordings.resample_recordings``); Cartesian
            positions in the first three columns, then any extra signals
            (stitched and augmented with the positions; see
            :func:`probseg.simreal.stitch_like`, ``position_columns``).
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
        from ...simreal import AugmentConfig, augment, stitch_like

        self._validate()
        opts = set(parse_transfer(self.transfer))
        idx = list(range(len(recordings))) if indices is None else [int(i) for i in indices]
        if not idx:
            raise ValueError("fit_recordings needs at least one training recording")
        d = recordings.recordings[idx[0]].data.shape[1]
        if d < POSITION_COLUMNS or recordings.space != "cartesian":
            raise ValueError(
                f"NeuralSegmenter reads Cartesian positions (3 columns, then optional extra "
                f"signals such as a force); the recordings are {recordings.space!r} with {d} "
                f"({recordings.dof_names}); use a Cartesian folder (or map joints through FK)"
            )
        dt_use = recordings.dt if recordings.dt is not None else dt
        for m, spec in enumerate(self._member_specs()):
            if spec.get("signals", self.signals) == "norm" and (d - POSITION_COLUMNS) % 3:
                raise ValueError(
                    f'signals="norm" (ensemble member {m}) reads the columns after x y z as '
                    f"3-vectors; the recordings have {d - POSITION_COLUMNS} such columns "
                    f"({recordings.dof_names})"
                )
        if self._is_ensemble():
            self._fit_members("fit_recordings", (recordings, idx, dt, n_stitched), same_split=False)
            self.synthetic_val_f_ = self.val_f_
            # the members agree on decode and calibrate (checked in _validate)
            head = set(parse_transfer(self._member_specs()[0].get("transfer", self.transfer)))
            if "calibrate" in head and self.grammar_ is None:
                self.calibrate(
                    [np.asarray(recordings.recordings[i].data, dtype=np.float64) for i in idx],
                    [recordings.recordings[i].boundaries for i in idx],
                    dt=dt_use,
                )
            return self
        self.members_ = []
        gen = stitch_like(
            recordings,
            idx,
            n_tasks=int(n_stitched or self.stitched_n),
            seed=self.seed,
            options=[o for o in opts if o in STITCH_OPTIONS],
            dt=dt_use,
            position_columns=POSITION_COLUMNS,
        )
        self._from_recordings = True
        try:
            self.fit(gen.X, gen.boundaries, gen.labels, dt=dt_use)
        finally:
            self._from_recordings = False
        self.transfer_notes_ = list(gen.notes)
        self.synthetic_val_f_ = self.val_f_
        real_x = [np.asarray(recordings.recordings[i].data, dtype=np.float64) for i in idx]
        real_b = [recordings.recordings[i].boundaries for i in idx]
        real_l = [recordings.recordings[i].labels for i in idx]
        if "finetune" in opts and self.finetune_epochs > 0:
            torch, device = self._torch()
            rng = np.random.default_rng(np.random.SeedSequence([self.seed, 3]))
            acfg = AugmentConfig(noise=gen.stats.noise_level)
            n_copies = max(1, int(n_stitched or self.stitched_n) // (2 * len(idx)))
            fx, fb, fl = [], [], []
            for x, b, lab in zip(real_x, real_b, real_l, strict=True):
                for _ in range(n_copies):
                    y, nb = augment(x, b, acfg, rng, POSITION_COLUMNS)
                    if len(nb) == len(b):
                        fx.append(y)
                        fb.append(nb)
                        fl.append(lab)
            keep = rng.permutation(len(gen.X))[: len(fx)]
            fx += [gen.X[i] for i in keep]
            fb += [gen.boundaries[i] for i in keep]
            fl += [gen.labels[i] for i in keep]
            _, Bm = self._model_bounds(fx, fb, dt_use)
            feats = self._feats(fx, dt_use)
            targets, classes = self._targets(feats, Bm, fl)
            _, vb = self._model_bounds(real_x, real_b, dt_use)
            state = self._train_loop(
                self.net_,
                feats,
                targets,
                classes,
                self._feats(real_x, dt_use),
                vb,
                int(self.finetune_epochs),
                self.lr / 3,
                None,
                "fine-tuning",
                torch,
                device,
            )
            self.history_ = self.history_ + state["history"]
        if "decode" in opts:
            self._set_grammar(real_l, real_b, [len(x) for x in real_x], dt_use)
        if "calibrate" in opts and self.grammar_ is None:
            self.calibrate(real_x, real_b, dt=dt_use)
        return self

    def _set_grammar(self, labels, boundaries, lengths, dt) -> None:
        """Label sequences and shortest segments of labelled trajectories, for decoding."""
        ratio = 1.0 if dt is None or self.model_dt_ is None else dt / self.model_dt_
        index = {c: i for i, c in enumerate(self.classes_)}
        counts: dict[tuple, int] = {}
        shortest: dict[str, float] = {}
        for lab, b, n in zip(labels, boundaries, lengths, strict=True):
            seq = tuple(s for s in lab if s in index)
            if seq:
                counts[seq] = counts.get(seq, 0) + 1
            edges = np.concatenate([[0], b, [n]])
            for s_, d_ in zip(lab, np.diff(edges), strict=True):
                shortest[s_] = min(shortest.get(s_, np.inf), float(d_) * ratio)
        if not counts:
            self.grammar_ = None
            return
        total = sum(counts.values())
        self.grammar_ = {
            "sequences": [list(q) for q in counts],
            "log_prior": [float(np.log(c / total)) for c in counts.values()],
            # half the shortest segment seen, so a shorter one is still possible
            "min_len": [max(1, int(0.5 * shortest.get(c, 2.0))) for c in self.classes_],
        }
        if self.duration_prior:
            self.grammar_["log_dur"] = [
                _slot_log_normals(q, labels, boundaries, lengths, ratio, index) for q in counts
            ]

    def calibrate(self, X, boundaries, dt=None) -> NeuralSegmenter:
        """Choose the threshold and minimum distance on labelled trajectories.

        For real recordings the stitched validation split sets them badly:
        the network's probabilities are lower and wider on real input. The
        same grid as at fit time is searched (F at ``margin_s``).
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
        _, Bm = self._model_bounds(Xc, bounds, dt_used)
        self.threshold_, self.min_distance_, self.calibration_f_ = self._decision_for(
            Xc, dt_used, Bm
        )
        self.calibrated_on_ = f"{len(Xc)} labelled trajectories (calibrate)"
        return self

    def _fingerprint(self, feats, bounds) -> str:
        h = hashlib.sha256()
        h.update(
            json.dumps(
                # settings that do not change what is learned are left out
                self.get_params()
                | {"checkpoint": None, "progress": None, "threads": None, "device": None},
                sort_keys=True,
                default=str,
            ).encode()
        )
        h.update(str(len(feats)).encode())
        for f, b in zip(feats[:50], bounds[:50], strict=False):
            h.update(np.ascontiguousarray(f[:20]).tobytes())
            h.update(np.asarray(b).tobytes())
        return h.hexdigest()[:16]

    def _save_checkpoint(self, path: Path, fingerprint, net, opt, sched, state) -> None:
        import torch

        from ..._io import atomic_writer

        payload = {
            "fingerprint": fingerprint,
            "epoch": state["epoch"],
            "best_f": state["best_f"],
            "bad": state["bad"],
            "history": json.dumps(state["history"]),
            "net": net.state_dict(),
            "best": state["best"],
            "opt": opt.state_dict(),
            "sched": sched.state_dict(),
        }
        with atomic_writer(path) as fh:
            torch.save(payload, fh)

    def _resume(self, path: Path, fingerprint, net, opt, sched, state) -> dict:
        import torch

        try:
            payload = torch.load(path, weights_only=True, map_location="cpu")
        except Exception as exc:  # noqa: BLE001 - any unreadable checkpoint
            raise ValueError(f"{path}: not a readable probseg checkpoint ({exc})") from None
        if not isinstance(payload, dict) or payload.get("fingerprint") != fingerprint:
            raise ValueError(
                f"{path}: checkpoint belongs to other settings or data; delete it or "
                "choose another checkpoint path"
            )
        net.load_state_dict(payload["net"])
        opt.load_state_dict(payload["opt"])
        sched.load_state_dict(payload["sched"])
        return {
            "epoch": int(payload["epoch"]),
            "best_f": float(payload["best_f"]),
            "bad": int(payload["bad"]),
            "best": payload["best"],
            "history": json.loads(payload["history"]),
        }

    def _batches(self, idx: np.ndarray, lengths: np.ndarray, rng) -> list[np.ndarray]:
        # bucketing: sort by length inside random pools, so padding stays small
        idx = rng.permutation(idx)
        pool = self.batch_size * 20
        out = []
        for s in range(0, len(idx), pool):
            chunk = idx[s : s + pool]
            chunk = chunk[np.argsort(lengths[chunk], kind="stable")]
            out.extend(
                chunk[j : j + self.batch_size] for j in range(0, len(chunk), self.batch_size)
            )
        order = rng.permutation(len(out))
        return [out[i] for i in order]

    @staticmethod
    def _collate(bi, feats, targets, classes, torch, device):
        t = max(len(feats[i]) for i in bi)
        b = len(bi)
        x = np.zeros((b, feats[bi[0]].shape[1], t), dtype=np.float32)
        m = np.zeros((b, 1, t), dtype=np.float32)
        y = np.zeros((b, t), dtype=np.float32)
        c = np.zeros((b, t), dtype=np.int64)
        for j, i in enumerate(bi):
            n = len(feats[i])
            x[j, :, :n] = feats[i].T
            m[j, 0, :n] = 1.0
            if targets is not None:
                y[j, :n] = targets[i]
            if classes:
                c[j, :n] = classes[i]
        return (
            torch.from_numpy(x).to(device),
            torch.from_numpy(m).to(device),
            torch.from_numpy(y).to(device),
            torch.from_numpy(c).to(device),
        )

    def _forward_feats(self, net, feats, torch, device, batch: int = 32):
        """Network outputs for a list of feature arrays, batched by length.

        Small batches of similar length are fastest on a CPU: measured here,
        a batch of 32 runs at 0.70 ms per trajectory against 1.27 ms for 256
        (the activations stay in cache).
        """
        outs: list = [None] * len(feats)
        order = np.argsort([len(f) for f in feats], kind="stable")
        with torch.inference_mode():
            for s in range(0, len(order), batch):
                bi = order[s : s + batch]
                x, m, _, _ = self._collate(bi, feats, None, [], torch, device)
                o = net(x, m).float().cpu().numpy()
                for j, i in enumerate(bi):
                    outs[i] = o[j, :, : len(feats[i])]
        return outs

    def _proba_feats(self, net, feats, torch, device):
        return [_boundary_proba(o) for o in self._forward_feats(net, feats, torch, device)]

    def _val_f(self, net, feats, bounds, margin, torch, device) -> float:
        net.eval()
        probs = self._proba_feats(net, feats, torch, device)
        pred = [peaks_to_boundaries(p, 0.5, max(1, margin)) for p in probs]
        return float(f_score(bounds, pred, margin=margin).f)

    def _decision_for(self, X, dt, bounds):
        """Threshold, minimum distance and F of the (averaged) outputs on labelled ``X``."""
        probs = [_boundary_proba(o) for o in self._outputs(X, dt)]
        return self._tune_decision(probs, bounds, self.margin_samples_)

    @staticmethod
    def _tune_decision(probs, bounds, margin):
        best = (-1.0, 0.5, margin)
        for md in sorted({max(1, margin // 2), margin, 2 * margin, 3 * margin}):
            for th in (0.2, 0.3, 0.4, 0.5, 0.6, 0.7):
                pred = [peaks_to_boundaries(p, th, md) for p in probs]
                f = float(f_score(bounds, pred, margin=margin).f)
                if f > best[0] + 1e-12:
                    best = (f, th, md)
        return float(best[1]), int(best[2]), float(best[0])

    # ------------------------------------------------------------ predict
    def _model_inputs(self, X, dt):
        mdt = self.model_dt_
        feats = self._feats(X, dt)
        for i, f in enumerate(feats):
            if len(f) < self.min_length:
                raise ValueError(
                    f"X[{i}] has {len(f)} samples at the model's rate (dt={mdt}); at least "
                    f"{self.min_length} are needed"
                )
        return feats

    def _outputs(self, X, dt):
        """Network outputs at the model's rate; an ensemble's averaged (:func:`_mix_outputs`)."""
        members = getattr(self, "members_", None) or []
        if not members:
            return self._own_outputs(X, dt)
        every = [c._own_outputs(X, dt) for c in members]
        return [_mix_outputs([o[i] for o in every]) for i in range(len(X))]

    def _own_outputs(self, X, dt):
        torch, device = self._torch()
        self.net_.to(device).eval()
        feats = self._model_inputs(X, dt)
        return self._forward_feats(self.net_, feats, torch, device)

    def _scale_back(self, X, dt):
        mdt = self.model_dt_
        if dt is None or mdt is None:
            return 1.0
        return dt / mdt

    def _predict_proba(self, X, dt):
        outs = self._outputs(X, dt)
        r = self._scale_back(X, dt)
        res = []
        for o, x in zip(outs, X, strict=True):
            p = _boundary_proba(o)
            if r != 1.0:
                p = np.interp(np.arange(len(x)) * r, np.arange(len(p)), p)
            res.append(p)
        return res

    def _predict(self, X, dt):
        outs = self._outputs(X, dt)
        r = self._scale_back(X, dt)
        res = []
        grammar = getattr(self, "grammar_", None)
        for o, x in zip(outs, X, strict=True):
            p = _boundary_proba(o)
            if grammar:
                b = self._decode(o, grammar)
            else:
                b = peaks_to_boundaries(p, self.threshold_, self.min_distance_)
            if r != 1.0:
                b = np.unique(np.rint(b / r).astype(np.int64))
            res.append(b[(b > 0) & (b < len(x))])
        return res

    def _decode(self, o, grammar, with_sequence: bool = False):
        logits = o[1:].astype(np.float64)
        top = logits.max(axis=0, keepdims=True)
        logp = logits - top - np.log(np.exp(logits - top).sum(axis=0, keepdims=True))
        log_pb = -np.logaddexp(0.0, -o[0].astype(np.float64))  # log sigmoid
        index = {c: i for i, c in enumerate(self.classes_)}
        seqs = [[index[c] for c in q] for q in grammar["sequences"]]
        a = self._decode_scale()
        b, q = decode_sequences(
            a * logp,
            a * log_pb,
            seqs,
            grammar["log_prior"],
            grammar["min_len"],
            grammar.get("log_dur"),
        )
        return (b, q) if with_sequence else b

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
        outs = self._outputs(Xc, dt_used)
        res = []
        grammar = getattr(self, "grammar_", None)
        for o, b, x in zip(outs, bounds, X0, strict=True):
            if grammar:
                q = self._decode(o, grammar, with_sequence=True)[1]
                if q >= 0 and len(grammar["sequences"][q]) == len(b) + 1:
                    res.append(list(grammar["sequences"][q]))
                    continue
            logits = o[1:]
            top = logits.max(axis=0, keepdims=True)
            logp = logits - top - np.log(np.exp(logits - top).sum(axis=0, keepdims=True))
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
        net = _build_net(
            self.arch,
            n_features(self._feature_kind(), int(self.n_dofs_) - POSITION_COLUMNS, self.signals),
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
