"""The candidate lattice and exact inference over its segmentations.

A trajectory with candidate cut points ``0 < c_1 < ... < c_{M-1} < T`` has
the lattice nodes ``c_0 = 0, c_1, ..., c_M = T``. A segment is an edge
``(i, j)``, ``i < j``, covering the samples ``c_i <= t < c_j``; a segmentation
is a path of edges from node 0 to node ``M``, and each segment carries a
primitive label. Edges are limited to at most ``max_span`` candidate gaps and
to durations in ``[min_duration, max_duration]`` samples; a trajectory whose
end cannot be reached under those limits keeps every edge of at most
``max_span`` gaps (so that every trajectory has a segmentation).

Edges are stored densely: ``edge (n, j, s)`` is the segment of trajectory
``n`` that ends at node ``j`` and spans ``s + 1`` gaps (it starts at node
``j - s - 1``). :meth:`Lattice.forward_backward` and :meth:`Lattice.viterbi`
run the semi-Markov recursions over all trajectories at once, vectorised
over trajectories and primitives, looping over nodes only.

Semi-Markov forward recursion (log space, ``e`` the segment score including
its duration, ``pre`` the log-probability of entering a new segment with
label ``k`` at node ``i``)::

    pre[0, k]   = log pi_k
    alpha[j, k] = logsumexp_{i < j} (pre[i, k] + e[(i, j), k])
    pre[j, k]   = logsumexp_l (alpha[j, l] + log A[l, k])
    log Z       = logsumexp_k alpha[M, k]
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

__all__ = ["Lattice", "build_lattice", "logsumexp", "brute_force_log_z"]


def logsumexp(a: np.ndarray, axis: int) -> np.ndarray:
    """``log(sum(exp(a)))`` along ``axis``; ``-inf`` where all entries are ``-inf``."""
    m = np.max(a, axis=axis, keepdims=True)
    m = np.where(np.isfinite(m), m, 0.0)
    with np.errstate(divide="ignore", under="ignore"):
        out = np.log(np.sum(np.exp(a - m), axis=axis, keepdims=True)) + m
    return np.squeeze(out, axis=axis)


def _log_matmul(la: np.ndarray, mat: np.ndarray) -> np.ndarray:
    """``log(exp(la) @ mat)`` for rows ``la`` (N, K) of log-weights and ``mat`` (K, K) >= 0.

    Each row is scaled by its largest entry first; a row of ``-inf`` gives
    ``-inf``, as does a column of ``mat`` that the row's mass cannot reach.
    """
    m = np.max(la, axis=1, keepdims=True)
    m = np.where(np.isfinite(m), m, 0.0)
    with np.errstate(divide="ignore", under="ignore"):
        return np.log(np.exp(la - m) @ mat) + m


@dataclass
class Lattice:
    """Candidate lattices of a list of trajectories, with their segment table.

    Attributes
    ----------
    nodes : list of ndarray of int64
        Node positions ``[0, c_1, ..., T]`` of each trajectory.
    n_last : ndarray of int64, shape (N,)
        Index ``M_n`` of the last node of each trajectory.
    seg_index : ndarray of int64, shape (N, M_max + 1, S)
        Segment id of edge ``(n, j, s)``, ``-1`` where there is no edge.
    seg_traj, seg_start, seg_end : ndarray of int64, shape (n_segments,)
        Trajectory and sample range ``[start, end)`` of each segment.
    min_duration, max_duration : int
        The duration limits it was built with (samples).
    """

    nodes: list
    n_last: np.ndarray
    seg_index: np.ndarray
    seg_traj: np.ndarray
    seg_start: np.ndarray
    seg_end: np.ndarray
    min_duration: int = 1
    max_duration: int = 10**9

    @property
    def n_traj(self) -> int:
        return len(self.nodes)

    @property
    def n_segments(self) -> int:
        return len(self.seg_traj)

    @property
    def max_span(self) -> int:
        return self.seg_index.shape[2]

    @property
    def seg_length(self) -> np.ndarray:
        return self.seg_end - self.seg_start

    # ---------------------------------------------------------- dense scores
    def dense(self, scores: np.ndarray) -> np.ndarray:
        """Scatter per-segment scores ``(n_segments, K)`` to ``(N, M_max + 1, S, K)``."""
        k = scores.shape[1]
        out = np.full(self.seg_index.shape + (k,), -np.inf)
        valid = self.seg_index >= 0
        out[valid] = scores[self.seg_index[valid]]
        return out

    # ----------------------------------------------------- forward-backward
    def forward_backward(self, scores: np.ndarray, log_pi: np.ndarray, log_a: np.ndarray):
        """Exact posterior over segmentations and labels.

        Parameters
        ----------
        scores : ndarray, shape (n_segments, K)
            Log-score of every segment under every primitive (observation
            log-density plus duration log-density).
        log_pi : ndarray, shape (K,)
            Log-probability of the first segment's primitive.
        log_a : ndarray, shape (K, K)
            Log transition matrix between consecutive segments' primitives.

        Returns
        -------
        log_z : ndarray, shape (N,)
            Log marginal likelihood of each trajectory.
        gamma : ndarray, shape (n_segments, K)
            Posterior probability that each segment occurs with each label.
        first : ndarray, shape (K,)
            Expected count of first segments per primitive.
        xi : ndarray, shape (K, K)
            Expected count of transitions ``l -> k``.
        """
        e = self.dense(scores)
        n, m1, s_max, k = e.shape
        last = self.n_last
        # the transitions in probability space, one matrix product per node
        # (each row scaled by its largest entry): exp(a) @ A instead of a
        # logsumexp over an (N, K, K) array
        a_mat = np.exp(log_a)
        pre = np.full((n, m1, k), -np.inf)
        alpha = np.full((n, m1, k), -np.inf)
        pre[:, 0] = log_pi[None]
        for j in range(1, m1):
            s = min(s_max, j)
            starts = j - 1 - np.arange(s)
            alpha[:, j] = logsumexp(pre[:, starts] + e[:, j, :s], axis=1)
            pre[:, j] = _log_matmul(alpha[:, j], a_mat)
        log_z = logsumexp(alpha[np.arange(n), last], axis=1)
        beta = np.full((n, m1, k), -np.inf)
        q = np.full((n, m1, k), -np.inf)
        beta[np.arange(n), last] = 0.0
        a_t = np.ascontiguousarray(a_mat.T)
        for i in range(m1 - 2, -1, -1):
            s = min(s_max, m1 - 1 - i)
            ends = i + 1 + np.arange(s)
            q[:, i] = logsumexp(e[:, ends, np.arange(s)] + beta[:, ends], axis=1)
            b = _log_matmul(q[:, i], a_t)
            beta[:, i] = np.where((i == last)[:, None], 0.0, b)
        # posterior of every edge and label
        valid = self.seg_index >= 0
        jj = np.broadcast_to(np.arange(m1)[None, :, None], valid.shape)
        ss = np.broadcast_to(np.arange(s_max)[None, None, :], valid.shape)
        nn = np.broadcast_to(np.arange(n)[:, None, None], valid.shape)
        nv, jv, sv = nn[valid], jj[valid], ss[valid]
        with np.errstate(under="ignore", divide="ignore", invalid="ignore"):
            lg = pre[nv, jv - sv - 1] + e[nv, jv, sv] + beta[nv, jv] - log_z[nv, None]
            gamma_v = np.exp(lg)
            gamma = np.zeros((self.n_segments, k))
            gamma[self.seg_index[valid]] = gamma_v
            first = np.exp(log_pi[None] + q[:, 0] - log_z[:, None]).sum(axis=0)
            # transitions out of the interior nodes 1 .. M_n - 1:
            # xi[l, k] = A[l, k] sum_(n, j) exp(alpha[n, j, l] + q[n, j, k] - log Z_n),
            # each factor scaled by its row maximum
            al, qq = alpha[:, 1:].reshape(-1, k), q[:, 1:].reshape(-1, k)
            ma = np.max(al, axis=1, keepdims=True)
            mq = np.max(qq, axis=1, keepdims=True)
            shift = ma + mq - np.repeat(log_z, m1 - 1)[:, None]
            keep = np.isfinite(shift[:, 0])
            wa = np.exp(al[keep] - ma[keep] + shift[keep])
            wq = np.exp(qq[keep] - mq[keep])
            xi = a_mat * (wa.T @ wq)
        return log_z, gamma, first, xi

    # ---------------------------------------------------------------- Viterbi
    def viterbi(self, scores: np.ndarray, log_pi: np.ndarray, log_a: np.ndarray):
        """The most probable segmentation and labels of every trajectory.

        Returns
        -------
        paths : list of list of (int, int)
            ``(segment id, primitive)`` of each segment, in order.
        best : ndarray, shape (N,)
            Log-score of the best path.
        """
        e = self.dense(scores)
        n, m1, s_max, k = e.shape
        pre = np.full((n, m1, k), -np.inf)
        pre_arg = np.zeros((n, m1, k), dtype=np.int64)
        delta = np.full((n, m1, k), -np.inf)
        delta_arg = np.zeros((n, m1, k), dtype=np.int64)
        pre[:, 0] = log_pi[None]
        for j in range(1, m1):
            s = min(s_max, j)
            starts = j - 1 - np.arange(s)
            cand = pre[:, starts] + e[:, j, :s]  # (n, s, k)
            delta_arg[:, j] = np.argmax(cand, axis=1)
            delta[:, j] = np.max(cand, axis=1)
            tr = delta[:, j, :, None] + log_a[None]  # (n, l, k)
            pre_arg[:, j] = np.argmax(tr, axis=1)
            pre[:, j] = np.max(tr, axis=1)
        paths, best = [], np.empty(n)
        for t in range(n):
            j = int(self.n_last[t])
            lab = int(np.argmax(delta[t, j]))
            best[t] = delta[t, j, lab]
            path = []
            while j > 0:
                s = int(delta_arg[t, j, lab])
                path.append((int(self.seg_index[t, j, s]), lab))
                j = j - s - 1
                if j > 0:
                    lab = int(pre_arg[t, j, lab])
            paths.append(path[::-1])
        return paths, best

    def boundaries(self, path) -> np.ndarray:
        """Interior boundaries (sample indices) of a Viterbi path."""
        return np.array([self.seg_start[sid] for sid, _ in path[1:]], dtype=np.int64)


def build_lattice(
    cuts: list[np.ndarray],
    lengths: list[int],
    min_duration: int,
    max_duration: int,
    max_span: int,
) -> Lattice:
    """Lattices of trajectories from their candidate cuts.

    Parameters
    ----------
    cuts : list of ndarray of int
        Sorted interior candidate cuts of each trajectory.
    lengths : list of int
        Length ``T`` of each trajectory.
    min_duration, max_duration : int
        Allowed segment durations in samples (see the module docstring for
        the fallback when they make a trajectory's end unreachable).
    max_span : int
        Maximum number of candidate gaps a segment may span (>= 1).
    """
    nodes = [
        np.concatenate([[0], np.asarray(c, dtype=np.int64), [t]])
        for c, t in zip(cuts, lengths, strict=True)
    ]
    n_last = np.array([len(v) - 1 for v in nodes], dtype=np.int64)
    m1 = int(n_last.max()) + 1
    s_max = int(max_span)
    seg_index = np.full((len(nodes), m1, s_max), -1, dtype=np.int64)
    traj, start, end = [], [], []
    for t, v in enumerate(nodes):
        m = len(v) - 1
        ok = np.zeros((m + 1, s_max), dtype=bool)
        for j in range(1, m + 1):
            for s in range(min(s_max, j)):
                d = v[j] - v[j - s - 1]
                ok[j, s] = min_duration <= d <= max_duration
        if not _reachable(ok, m):
            for j in range(1, m + 1):
                ok[j, : min(s_max, j)] = True
        for j in range(1, m + 1):
            for s in range(min(s_max, j)):
                if ok[j, s]:
                    seg_index[t, j, s] = len(traj)
                    traj.append(t)
                    start.append(v[j - s - 1])
                    end.append(v[j])
    return Lattice(
        nodes=nodes,
        n_last=n_last,
        seg_index=seg_index,
        seg_traj=np.array(traj, dtype=np.int64),
        seg_start=np.array(start, dtype=np.int64),
        seg_end=np.array(end, dtype=np.int64),
        min_duration=int(min_duration),
        max_duration=int(max_duration),
    )


def _reachable(ok: np.ndarray, m: int) -> bool:
    reach = np.zeros(m + 1, dtype=bool)
    reach[0] = True
    for j in range(1, m + 1):
        s = np.flatnonzero(ok[j])
        reach[j] = bool(np.any(reach[j - 1 - s])) if len(s) else False
    return bool(reach[m])


def brute_force_log_z(lattice: Lattice, traj: int, scores, log_pi, log_a, reduce="logsumexp"):
    """Log marginal of one trajectory by enumerating every segmentation and labelling.

    ``reduce="max"`` gives the best path's score instead (the Viterbi value).
    Exponential in the number of candidates: for tests on tiny lattices only.
    """
    v = lattice.nodes[traj]
    m = len(v) - 1
    k = len(log_pi)
    terms = []
    for r in range(m):
        for inner in itertools.combinations(range(1, m), r):
            path = (0, *inner, m)
            segs = []
            for a, b in zip(path[:-1], path[1:], strict=True):
                s = b - a - 1
                if s >= lattice.max_span or lattice.seg_index[traj, b, s] < 0:
                    break
                segs.append(int(lattice.seg_index[traj, b, s]))
            else:
                for labs in itertools.product(range(k), repeat=len(segs)):
                    lp = log_pi[labs[0]] + scores[segs[0], labs[0]]
                    for p in range(1, len(segs)):
                        lp += log_a[labs[p - 1], labs[p]] + scores[segs[p], labs[p]]
                    terms.append(lp)
    if reduce == "max":
        return float(np.max(terms))
    return float(logsumexp(np.array(terms), axis=0))
