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

Without a duration prior the programme takes running maxima, O(L T) for a
sequence of ``L`` segments over ``T`` steps. With one, every (start, end)
pair of a segment has its own score, O(L T^2) when all are tried
(:func:`duration_step`). :func:`decode_sequences` instead runs an exact
branch and bound. A backward pass bounds the best completion of every
state (segment ``j`` starting at step ``s``) from above, the duration
density replaced by a staircase above it (:data:`BOUND_LEVELS`); a greedy
path under that bound gives a lower bound on the optimum; and the forward
programme then scores only the (start, end) pairs whose states can still
reach the lower bound (forward score plus completion bound). Every pruned
state provably lies on no segmentation scoring as much as the result, so
scores, boundaries and the chosen sequence, ties included, are those of the
full programme (the same floating-point sums, the same first maximum).
The bound passes cost O(L T), a few vector operations per segment; the
forward programme costs what its band holds, which on a clear recording is
a narrow band around the best segmentation. The band widens with the slack
of the bound, which adds up over the segments still to come: for a
recording whose number of segments grows with its length (a repeated
cycle) the work grows faster than ``T``, though far below ``L T^2``.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy.special import gammaln

from .networks import label_log_proba

__all__ = [
    "BOUND_LEVELS",
    "DECODE_BLOCK_ELEMENTS",
    "SINGLE_DURATION_SIGMA",
    "decode_outputs",
    "decode_sequences",
    "duration_step",
    "log_duration_density",
    "sequence_grammar",
    "slot_log_normals",
]

#: nats below the peak of a segment's log duration density at which the
#: staircase of the completion bound steps down (see :func:`decode_sequences`);
#: more levels: a tighter bound, narrower bands, a dearer backward pass
BOUND_LEVELS = (0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 4.0)


def decode_sequences(
    logp, log_pb, sequences, log_prior=None, min_len=None, log_dur=None, work=None
):
    """Best segmentation that follows one of the given label sequences.

    A segmentation into labels ``c_1 .. c_L`` (one of ``sequences``) scores
    the sum of ``logp[c_j, t]`` over the steps of every segment plus
    ``log_pb`` at every interior boundary plus the sequence's ``log_prior``
    (and, with ``log_dur``, the log density of every segment's length);
    segments of label ``k`` are at least ``min_len[k]`` steps long. The
    maximum over all segmentations and sequences is found exactly: without
    a duration prior by a dynamic programme over segment ends with running
    maxima, O(L T) per sequence; with one by the branch and bound of the
    module docstring, whose work on a clear recording grows with ``T``
    like the bands it keeps (plus O(L T) for the bound passes), not like
    ``L T^2``. Ties go to the first sequence and, within it, to the
    earliest start of every segment from the last one back, as in the full
    programme.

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
        the score (:func:`log_duration_density`).
    work : dict, optional
        Filled with counts of the work done: ``pairs`` (segment start and
        end pairs scored), ``rows`` (segment ends whose bound was read),
        ``bound_entries`` (states of the backward bound passes) and
        ``skipped`` (sequences whose bound ruled them out unscored).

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
    bonus = np.concatenate([log_pb, [-np.inf]])  # a boundary at T is not interior
    work = {} if work is None else work
    for key in ("pairs", "rows", "bound_entries", "skipped"):
        work.setdefault(key, 0)
    found: dict[int, tuple[float, np.ndarray]] = {}
    pending = []
    for q, seq in enumerate(sequences):
        if int(mins[list(seq)].sum()) > t:
            continue
        durs = None if log_dur is None else log_dur[q]
        if durs is None:
            a_t, ends = _running_max_programme(cum, bonus, mins, seq, t)
            found[q] = (a_t + prior[q], ends)
        else:
            pending.append(q)
    if pending:
        steps = tuple(float(x) for x in BOUND_LEVELS)
        if not steps or steps[0] <= 0 or bool(np.any(np.diff(steps) <= 0)):
            raise ValueError(f"BOUND_LEVELS must increase from above 0; got {BOUND_LEVELS!r}")
        pb = _Problem(cum, bonus, work)
        _bound_and_branch(pb, sequences, log_dur, mins, prior, pending, found, steps)
    choice = (-np.inf, np.zeros(0, dtype=np.int64), -1)
    for q in sorted(found):  # the first of the best, as the full programme picks
        if found[q][0] > choice[0]:
            choice = (found[q][0], found[q][1], q)
    return choice[1], choice[2]


def _running_max_programme(cum, bonus, mins, seq, t):
    """Score at ``T`` and interior boundaries of the programme without a duration prior."""
    pos = np.arange(t + 1)
    a = np.full(t + 1, -np.inf)
    a[0] = 0.0
    back = []
    for j, c in enumerate(seq):
        g = a - cum[c] + (bonus if j > 0 else 0.0)
        if j == 0:
            g[1:] = -np.inf  # the first segment starts at 0
        m = np.maximum.accumulate(g)
        arg = np.maximum.accumulate(np.where(g >= m, pos, 0))
        new = np.full(t + 1, -np.inf)
        w = int(mins[c])
        new[w:] = cum[c][w:] + m[: t + 1 - w]
        back.append(np.concatenate([np.zeros(w, dtype=np.int64), arg[: t + 1 - w]]))
        a = new
    ends = [t]
    for j in range(len(seq) - 1, 0, -1):
        ends.append(int(back[j][ends[-1]]))
    return a[t], np.asarray(ends[:0:-1], dtype=np.int64)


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
    """One segment of the duration-prior programme over every start and end (dense).

    ``new[e] = cum_c[e] + max_s (g[s] + dens(e - s))`` over ``e - s >= w``,
    with ``dens`` of :func:`log_duration_density` (``params``). The score of
    a start depends on ``e - s`` only, so a row of ends is a window of one
    reversed table of the density over lags (a strided view, no index
    arrays); rows are taken in blocks of :data:`DECODE_BLOCK_ELEMENTS`.
    O(T^2): :func:`decode_sequences` scores only the band its bounds keep
    (``_banded_programme``), the same maxima over fewer pairs.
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


# ------------------------------------------------------- branch and bound
class _Problem:
    """The arrays every sequence's programme reads; the backward passes work on
    time-reversed copies (index ``t - s``), where suffix maxima are running maxima."""

    def __init__(self, cum, bonus, work):
        self.cum, self.bonus, self.work = cum, bonus, work
        self.t = cum.shape[1] - 1
        self.cum_r = np.ascontiguousarray(cum[:, ::-1])
        self.bonus_r = np.ascontiguousarray(bonus[::-1])
        fin = np.abs(bonus[np.isfinite(bonus)])
        self.scale = 1.0 + float(np.abs(cum).max()) + (float(fin.max()) if len(fin) else 0.0)


def _bound_and_branch(pb, sequences, log_dur, mins, prior, pending, found, steps):
    """Exact scores of the sequences ``pending`` (with a duration prior) into ``found``.

    The sequence whose median length is nearest ``T`` first; every later one
    is first bounded without its duration prior and skipped when even that
    stays below the best score so far. A sequence that cannot reach the
    best is left out of ``found``.
    """
    best = max((s_ for s_, _ in found.values()), default=-np.inf)
    t = pb.t

    def misfit(q):
        return abs(np.log(t) - np.log(np.exp([d[0] for d in log_dur[q]]).sum()))

    for q in sorted(pending, key=misfit):
        seq, durs = sequences[q], log_dur[q]
        ws = tuple(int(mins[c]) for c in seq)
        shapes = _slot_shapes(_params_key(durs), ws, steps)
        tol = 1e-9 * (len(seq) + 1) * (pb.scale + float(np.abs(shapes.peak).sum()))
        if best > -np.inf:
            top = _completion_bounds(pb, seq, shapes, stair=False)[0][t] + prior[q]
            if not top + tol >= best:
                pb.work["skipped"] += 1
                continue
        h, suf = _completion_bounds(pb, seq, shapes, stair=True)
        lower = _greedy_path(pb, seq, shapes, h) + prior[q]
        for theta in (max(best, lower - tol), best):
            # the greedy path itself scores above the first threshold, so the
            # second (that of the best so far) is only a safeguard
            a_t, ends = _banded_programme(pb, seq, shapes, h, suf, theta - prior[q] - tol)
            score = a_t + prior[q]
            if score >= theta and np.isfinite(score):
                found[q] = (score, ends)
                best = max(best, score)
            if score >= theta or theta <= best:
                break


class _Shapes:
    """Per segment of a sequence: its shortest length, density peak and level windows.

    ``w`` is the shortest length; ``peak`` (slightly above) bounds the log
    duration density over lengths ``d >= w``; ``mode`` is the length of its
    interior maximum (0 when it has none); ``lo[:, i]`` and ``hi[:, i]``
    bound every length whose density is at least ``peak - steps[i]`` (the
    :data:`BOUND_LEVELS` they were made for).
    In ``log d`` the density decreases, then increases up to the mode, then
    decreases (a normal: no first part), so its maximum over an interval of
    lengths is at an end or at the mode, and the hull of a level set is
    found by bisection on the monotone parts. :meth:`table` keeps the
    density over lengths.
    """

    def __init__(self, key, steps, w, peak, mode, lo, hi):
        self.key, self.steps, self.w, self.peak = key, steps, w, peak
        self.mode, self.lo, self.hi = mode, lo, hi
        self._tables: dict[int, np.ndarray] = {}

    def table(self, j: int, n: int) -> np.ndarray:
        """:func:`log_duration_density` of segment ``j`` over the lengths ``0 .. n - 1``
        (-inf below ``max(1, w)``), computed once for the longest asked for."""
        tab = self._tables.get(j)
        if tab is None or len(tab) < n:
            size = max(n, 2 * len(tab) if tab is not None else 0)
            first = max(1, int(self.w[j]))
            tab = np.full(size, -np.inf)
            if first < size:
                lags = np.arange(first, size, dtype=np.float64)
                tab[first:] = log_duration_density(np.log(lags), self.key[j])
            self._tables[j] = tab
        return tab[:n]


def _params_key(durs) -> tuple:
    """The duration parameters of a sequence as a hashable key (dof inf: normal)."""
    key = []
    for p in durs:
        nu = p[2] if len(p) > 2 and p[2] is not None else np.inf
        key.append((float(p[0]), float(p[1]), float(nu) if np.isfinite(nu) else np.inf))
    return tuple(key)


def _bisect(ok, a, b, last: bool, steps: int = 48):
    """Where the predicate ``ok`` flips on ``[a, b]``, elementwise: its last true
    point (true at ``a``, false at ``b``) or its first (false at ``a``, true at ``b``)."""
    for _ in range(steps):
        mid = 0.5 * (a + b)
        yes = ok(mid)
        if last:
            a, b = np.where(yes, mid, a), np.where(yes, b, mid)
        else:
            a, b = np.where(yes, a, mid), np.where(yes, mid, b)
    return a if last else b


@lru_cache(maxsize=32)
def _slot_shapes(key: tuple, ws: tuple, steps: tuple) -> _Shapes:
    """:class:`_Shapes` of the segments of a sequence (``key``: :func:`_params_key`;
    ``ws`` their shortest lengths, ``steps`` the levels)."""
    par = np.asarray(key, dtype=np.float64).reshape(-1, 3)
    mu, sigma, nu = par[:, :1], par[:, 1:2], par[:, 2:]
    lw = np.log(np.asarray(ws, dtype=np.float64))[:, None]
    is_t = np.isfinite(nu)
    v = np.where(is_t, nu, 1.0)
    const = np.where(
        is_t,
        gammaln(0.5 * (v + 1)) - gammaln(0.5 * v) - 0.5 * np.log(v * np.pi),
        -0.5 * np.log(2 * np.pi),
    ) - np.log(sigma)

    def dens(u):  # log_duration_density at u = log d, every segment's parameters
        z2 = ((u - mu) / sigma) ** 2
        return const - u - np.where(is_t, 0.5 * (v + 1) * np.log1p(z2 / v), 0.5 * z2)

    # critical points in u: sigma z^2 + (nu + 1) z + sigma nu = 0 for the t; the
    # normal has its maximum at z = -sigma and no minimum
    disc = (v + 1) ** 2 - 4 * sigma**2 * v
    root = np.sqrt(np.maximum(disc, 0.0))
    has_top = ~is_t | (disc >= 0)
    u_top = np.where(has_top, mu + np.where(is_t, (root - v - 1) / 2, -(sigma**2)), -np.inf)
    u_low = np.where(has_top & is_t, mu - (root + v + 1) / 2, -np.inf)
    inside = u_top >= lw
    u_r = np.where(inside, u_top, lw)  # the density falls from here on
    f_w, f_r = dens(lw), dens(u_r)
    peak = np.maximum(f_w, f_r)
    peak = peak + 1e-9 * (1.0 + np.abs(peak))
    levels = peak - np.asarray(steps)[None, :] - 1e-9 * (1.0 + np.abs(peak))
    shape = levels.shape

    def above(u):
        return dens(u) >= levels

    # right end of a level window: past the mode, where the density falls at
    # least like -u far out; or, when only lengths near w reach the level,
    # before the minimum
    span = np.full(shape, 2.0)
    for _ in range(64):
        low_enough = ~above(u_r + span)
        if low_enough.all():
            break
        span = np.where(low_enough, span, 2 * span)
    right = np.broadcast_to(f_r >= levels, shape)
    before_min = np.maximum(np.where(np.isfinite(u_low), u_low, lw), lw)
    a = np.where(right, u_r, lw)
    b = np.where(right, u_r + span, before_min)
    hi_u = np.where(b > a, _bisect(above, a, b, last=True), a)
    # left end: w itself, or on the rise from the minimum to the mode
    a = np.broadcast_to(before_min, shape)
    lo_u = _bisect(above, a, np.maximum(u_r, a), last=False)
    lo_u = np.where(f_w >= levels, lw, lo_u)
    w_col = np.asarray(ws, dtype=np.int64)[:, None]
    lo = np.maximum(w_col, np.floor(np.exp(np.minimum(lo_u, 40.0))).astype(np.int64) - 1)
    hi = np.maximum(np.ceil(np.exp(np.minimum(hi_u, 40.0))).astype(np.int64) + 1, lo)
    mode = np.where(inside, np.exp(np.minimum(u_top, 40.0)), 0.0)[:, 0]
    return _Shapes(key, steps, np.asarray(ws, dtype=np.int64), peak[:, 0], mode, lo, hi)


def _completion_bounds(pb, seq, shapes, stair: bool):
    """Upper bounds on the best completion from segment ``j`` starting at ``s``,
    time-reversed: ``h[j][t - s]``.

    The programme run backwards with every segment's log duration density
    replaced by a function above it: its peak (``stair=False``; only the
    bound of segment 0 is returned), or a staircase that steps down by
    :data:`BOUND_LEVELS` outside their level windows (window maxima from a
    table of maxima over doubling spans). With the staircase also the
    running maxima ``suf[j]`` (time-reversed suffix maxima) of ``cum[c_j] +
    h[j + 1]`` over segment ends, which bound the ends beyond the widest
    window; ``h[0]`` is then not computed (None). Only the starts that leave
    room for the shortest segments before and after them are bounded (-inf
    elsewhere).
    """
    t = pb.t
    n = t + 1
    ws = shapes.w
    rest = np.concatenate([np.cumsum(ws[::-1])[::-1], [0]])  # shortest length from j on
    pre = np.concatenate([[0], np.cumsum(ws)])  # shortest length before j
    h = np.full(n, -np.inf)
    h[0] = 0.0  # at T nothing is left to score
    hs, sufs = [h], []
    tail = shapes.steps[-1] if stair else 0.0
    for j in range(len(seq) - 1, -1, -1):
        c, w = seq[j], int(ws[j])
        lo, hi = int(rest[j + 1]), t - int(pre[j + 1])  # where segment j can end
        v = pb.cum_r[c][lo : hi + 1] + h[lo : hi + 1]
        suf = np.maximum.accumulate(v)
        if stair:
            full = np.full(n, -np.inf)
            full[lo : hi + 1] = suf
            full[hi + 1 :] = suf[-1]
            sufs.append(full)
            if j == 0:  # the forward programme starts at 0 and needs no bound there
                hs.append(None)
                break
        best = suf + (shapes.peak[j] - tail)  # for the starts lo + w .. hi + w
        if stair:
            _staircase_maxima(best, v, shapes, j, w)
        h = np.full(n, -np.inf)
        starts = slice(lo + w, hi + w + 1)
        np.subtract(best, pb.cum_r[c][starts], out=h[starts])
        if j > 0:
            h[starts] += pb.bonus_r[starts]
        pb.work["bound_entries"] += hi - lo + 1
        hs.append(h)
    if not stair:
        return h, None
    return hs[::-1], sufs[::-1]


def _staircase_maxima(best, v, shapes, j, w):
    """``best[k] = max(best[k], window max of v + its step)`` over the level windows of
    segment ``j``: ``v`` holds the ends, ``best`` the starts ``w`` later (time-reversed,
    so a length ``d`` reaches back from start ``k`` to end ``k + w - d``)."""
    m = len(v)
    lo, hi = shapes.lo[j], np.minimum(shapes.hi[j], m + w - 1)  # no longer lag ends in v
    pad = int(hi.max()) - w + 1
    spans = [np.concatenate([np.full(pad, -np.inf), v])]
    width = int(np.maximum(hi - lo, 0).max()) + 1
    step = 1
    while 2 * step <= width:  # spans[k][x] = max of spans[0][x : x + 2**k]
        prev = spans[-1]
        spans.append(np.maximum(prev[:-step], prev[step:]))
        step *= 2
    for i in range(len(shapes.steps)):
        a, b = int(lo[i]), int(hi[i])
        if a > b:
            continue
        k = int(np.log2(b - a + 1))
        span, x0, x1 = spans[k], pad + w - b, pad + w - a - (1 << k) + 1
        top = np.maximum(span[x0 : x0 + m], span[x1 : x1 + m])
        top += shapes.peak[j] - (shapes.steps[i - 1] if i else 0.0)
        np.maximum(best, top, out=best)


def _forward(rev, t, a, b):
    """Entries ``a .. b`` (forward time) of a time-reversed array."""
    return rev[t - b : t - a + 1][::-1]


def _greedy_path(pb, seq, shapes, h) -> float:
    """Score of one segmentation whose ends are chosen one by one under the bound ``h``
    (within each segment's widest level window): a lower bound on the optimum."""
    t, cum, bonus = pb.t, pb.cum, pb.bonus
    s, total = 0, 0.0
    for j, c in enumerate(seq):
        w = int(shapes.w[j])
        if j == len(seq) - 1:
            if t - s < w:
                return -np.inf
            e = t
        else:
            top = min(t - 1, s + int(shapes.hi[j, -1]))
            if top < s + w:
                return -np.inf
            dens = shapes.table(j, top - s + 1)[w:]
            tot = cum[c][s + w : top + 1] + _forward(h[j + 1], t, s + w, top) + dens
            i = int(np.argmax(tot))
            if not np.isfinite(tot[i]):
                return -np.inf
            e = s + w + i
        d = shapes.table(j, e - s + 1)[e - s]
        total += cum[c][e] - cum[c][s] + float(d) + (bonus[s] if j > 0 else 0.0)
        s = e
    return total


def _banded_programme(pb, seq, shapes, h, suf, thr):
    """The duration-prior programme over the states that can still reach ``thr``.

    A state (segment ``j`` starting at ``s``) is kept while its forward score
    plus its completion bound is at least ``thr``; the ends of a segment
    scored are those whose bound (the best kept start, the density's maximum
    over their lags and the completion bound) reaches it. Every
    segmentation scoring at least ``thr`` keeps all its states, so when the
    result does, it is the full programme's. Returns the score at ``T`` and
    the interior boundaries, or ``(-inf, None)``.
    """
    t, cum, bonus = pb.t, pb.cum, pb.bonus
    s0 = s1 = 0
    a = np.zeros(1)
    backs = []
    a_t = -np.inf
    for j, c in enumerate(seq):
        w, cc = int(shapes.w[j]), cum[c]
        g = a - cc[s0 : s1 + 1]
        if j > 0:
            g += bonus[s0 : s1 + 1]
        top = g.max()
        if not np.isfinite(top):
            return -np.inf, None
        if j == len(seq) - 1:
            if t - s0 < w:
                return -np.inf, None
            r0 = r1 = t
            tab = shapes.table(j, t - s0 + 1)[t - s1 :]
        else:
            ends = _candidate_ends(pb, cc, h[j + 1], suf[j], shapes, j, s0, s1, top, thr)
            if ends is None:
                return -np.inf, None
            r0, r1, full = ends
            tab = full[max(0, r0 - s1) : r1 - s0 + 1]
            if r0 < s1:
                tab = np.concatenate([np.full(s1 - r0, -np.inf), tab])
        new, arg = _block_maxima(g, cc, s0, r0, r1, tab, pb.work)
        backs.append((r0, arg))
        if j == len(seq) - 1:
            a_t = new[0]
            break
        keep = new + _forward(h[j + 1], t, r0, r1) >= thr
        idx = np.flatnonzero(keep)
        if len(idx) == 0:
            return -np.inf, None
        k0, k1 = int(idx[0]), int(idx[-1])
        a = np.where(keep[k0 : k1 + 1], new[k0 : k1 + 1], -np.inf)
        s0, s1 = r0 + k0, r0 + k1
    if not np.isfinite(a_t):
        return -np.inf, None
    ends = [t]
    for j in range(len(seq) - 1, 0, -1):
        r0, arg = backs[j]
        ends.append(int(arg[ends[-1] - r0]))
    return a_t, np.asarray(ends[:0:-1], dtype=np.int64)


def _candidate_ends(pb, cc, h_next, suf, shapes, j, s0, s1, top, thr):
    """The ends ``r0 .. r1`` of segment ``j`` worth scoring from the kept starts
    ``s0 .. s1`` (best start score ``top``), and the density over lags ``0 .. r1 - s0``
    (None when no end is)."""
    t, w = pb.t, int(shapes.w[j])
    lo, r1 = s0 + w, t - 1
    far = s1 + int(shapes.hi[j, -1]) + 1  # from here on every lag is past the widest window
    if far < t:
        # there the bound, top + peak - widest step + suf, falls with the end
        below = _forward(suf, t, far, t - 1) < thr - top - (shapes.peak[j] - shapes.steps[-1])
        i = int(np.argmax(below))
        if below[i]:
            r1 = far + i - 1
    if r1 < lo:
        return None
    full = shapes.table(j, r1 - s0 + 1)
    # the density's maximum over the lags e - s1 .. e - s0 (at least w) of every end e
    n_rows, k = r1 - lo + 1, min(r1 - lo + 1, s1 - s0)
    dens = full[w : r1 - s0 + 1].copy()
    np.maximum(dens[k:], full[w : w + n_rows - k], out=dens[k:])
    if k:
        np.maximum(dens[:k], full[w], out=dens[:k])
    mode = shapes.mode[j]
    m0, m1 = max(lo, int(np.ceil(mode)) + s0), min(r1, int(np.floor(mode)) + s1)
    if m0 <= m1 and mode >= w:  # ends whose lags span the mode
        dens[m0 - lo : m1 - lo + 1] = shapes.peak[j]
    pb.work["rows"] += n_rows
    bound = cc[lo : r1 + 1] + _forward(h_next, t, lo, r1)
    bound += dens
    idx = np.flatnonzero(bound >= thr - top)
    if len(idx) == 0:
        return None
    return lo + int(idx[0]), lo + int(idx[-1]), full


def _block_maxima(g, cc, s0, r0, r1, tab, work):
    """``new[e] = cc[e] + max_s (g[s] + dens(e - s))`` and the first best ``s`` for the
    ends ``r0 .. r1`` and starts ``s0 .. s0 + len(g) - 1``; ``tab`` holds ``dens``
    over the lags ``r0 - s_last .. r1 - s0``. As in :func:`duration_step`, the rows
    are windows of the reversed table, in blocks of :data:`DECODE_BLOCK_ELEMENTS`."""
    ncol, nrow = len(g), r1 - r0 + 1
    rev = tab[::-1]
    # row r1 - e holds dens(e - s0 - i) at column i
    win = np.lib.stride_tricks.as_strided(rev, (nrow, ncol), (rev.strides[0],) * 2, writeable=False)
    new = np.full(nrow, -np.inf)
    arg = np.zeros(nrow, dtype=np.int64)
    rows = max(1, DECODE_BLOCK_ELEMENTS // ncol)
    for e0 in range(r0, r1 + 1, rows):
        e1 = min(r1 + 1, e0 + rows)
        m = win[r1 - e1 + 1 : r1 - e0 + 1][::-1] + g[None, :]
        i = np.argmax(m, axis=1)
        best = m[np.arange(e1 - e0), i]
        fin = np.isfinite(best)
        new[e0 - r0 : e1 - r0] = np.where(fin, cc[e0:e1] + best, -np.inf)
        arg[e0 - r0 : e1 - r0] = np.where(fin, s0 + i, 0)
    work["pairs"] += nrow * ncol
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
