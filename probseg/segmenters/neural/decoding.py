"""Decoding under label sequences and a prior on segment durations.

With the ``decode`` option of the recordings pipeline the detector does not
pick peaks of the boundary probability: it returns the best segmentation of
a trajectory that follows one of the label sequences of the training
recordings (a grammar, :func:`sequence_grammar`). A segmentation into the
labels ``c_1 .. c_L`` of a sequence scores the network's per-step label
log-probabilities over every segment, the log boundary probability at every
interior boundary, the log prior of the sequence and, optionally, the log
density of every segment's length under a distribution fitted to that slot
of the sequence in the training recordings (:func:`slot_log_normals`). The
maximum is found exactly by dynamic programming over segment ends
(:func:`decode_sequences`), as in the Viterbi decoding of a hidden
semi-Markov model whose state sequence is restricted to the given ones.
"""

from __future__ import annotations

import numpy as np
from scipy.special import gammaln

from .networks import label_log_proba

__all__ = [
    "DECODE_BLOCK_ELEMENTS",
    "SINGLE_DURATION_SIGMA",
    "decode_outputs",
    "decode_sequences",
    "duration_step",
    "log_duration_density",
    "sequence_grammar",
    "slot_log_normals",
]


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
                a, arg = duration_step(g, cum[c], int(mins[c]), durs[j])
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


def duration_step(g, cum_c, w, params):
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


def slot_log_normals(seq, labels, boundaries, lengths, ratio, index):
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


def sequence_grammar(labels, boundaries, lengths, ratio, classes, duration_prior):
    """Label sequences and shortest segments of labelled trajectories, for decoding.

    ``ratio`` converts the trajectories' steps into model steps, ``classes``
    are the labels the network knows (others are left out of the
    sequences). Returns None when no trajectory has a known label, else a
    dict: ``sequences`` (every distinct sequence), ``log_prior`` (the log
    of its share of the trajectories), ``min_len`` (per class, half the
    shortest segment seen, so a shorter one is still possible) and, with
    ``duration_prior``, ``log_dur`` (:func:`slot_log_normals` per sequence).
    """
    index = {c: i for i, c in enumerate(classes)}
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
        return None
    total = sum(counts.values())
    grammar = {
        "sequences": [list(q) for q in counts],
        "log_prior": [float(np.log(c / total)) for c in counts.values()],
        # half the shortest segment seen, so a shorter one is still possible
        "min_len": [max(1, int(0.5 * shortest.get(c, 2.0))) for c in classes],
    }
    if duration_prior:
        grammar["log_dur"] = [
            slot_log_normals(q, labels, boundaries, lengths, ratio, index) for q in counts
        ]
    return grammar


def decode_outputs(o, grammar, classes, scale: float):
    """Boundaries and sequence index of network outputs ``o`` decoded under ``grammar``.

    The label log-probabilities and the log boundary probability are
    multiplied by ``scale`` before :func:`decode_sequences`.
    """
    logp = label_log_proba(o[1:].astype(np.float64))
    log_pb = -np.logaddexp(0.0, -o[0].astype(np.float64))  # log sigmoid
    index = {c: i for i, c in enumerate(classes)}
    seqs = [[index[c] for c in q] for q in grammar["sequences"]]
    return decode_sequences(
        scale * logp,
        scale * log_pb,
        seqs,
        grammar["log_prior"],
        grammar["min_len"],
        grammar.get("log_dur"),
    )
