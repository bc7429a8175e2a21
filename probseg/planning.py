"""Task plans: what a stitched task is made of, decided before anything is sampled.

A :class:`TaskPlan` fixes one task: the primitive of every piece, its number
of samples, the overlap of neighbouring pieces, the junction positions each
piece is conditioned on, holds (pieces that repeat the previous sample) and
whether the junction velocities are continuous. :class:`probseg.stitch.Renderer`
turns plans into trajectories (conditioning, sampling, kinematics, noise);
the planners only decide.

Two planners ship with probseg:

* :class:`RandomWalkPlanner`: steps 2-4 of Algorithm 1 of the StitchMP paper
  (a random task length, a random walk through the transition graph, a
  uniform duration per primitive) and the junction points of every task;
* :func:`plan_sequence`: a given primitive sequence with given durations
  (used by :func:`probseg.simreal.stitch_like` to follow the label sequences
  and durations of recordings).

Junctions
---------
The junction between primitives ``a`` and ``b`` is drawn from the product of
``a``'s end marginal and ``b``'s start marginal,
``N(m, C)`` with ``C = (P_a^end + P_b^start)^-1`` and
``m = C (P_a^end mu_a^end + P_b^start mu_b^start)`` (``P`` a precision): the
most probable meeting point of both. The first piece starts at a draw from its
start marginal, the last ends at a draw from its end marginal
(:class:`EndpointLaws`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .library import PrimitiveLibrary
from .promp import safe_cholesky

__all__ = ["EndpointLaws", "RandomWalkPlanner", "TaskPlan", "plan_sequence"]


@dataclass
class TaskPlan:
    """One task, decided: the renderer samples it.

    Attributes
    ----------
    primitives : ndarray of int, shape (n,)
        Library index of every piece (a hold keeps the index of its label).
    durations : ndarray of int, shape (n,)
        Samples of every piece (a hold: its length).
    overlaps : ndarray of int, shape (n - 1,)
        Samples shared by neighbouring pieces: 1 when the next piece starts on
        the previous piece's last sample (primitives meet at rest), more when
        they blend (their displacements add over the overlap). The boundary
        lies at the middle of the overlap.
    starts, ends : ndarray, shape (n, D), or None
        Position every piece is conditioned on at its start and end (None for
        a relative library, whose pieces start at its origin and are not
        conditioned at the end). Rows of holds are not used, except that a
        hold which opens the task holds ``starts[0]``.
    holds : ndarray of bool, shape (n,)
        Pieces that repeat the last sample before them (the task's first
        sample when they come first) instead of sampling a ProMP.
    smooth : bool
        Condition every piece but the first also on the velocity at which the
        previous piece ended (continuous velocity); the task starts and ends
        at zero velocity. Otherwise only the junction positions are shared.
    velocity_columns : int or None
        With ``smooth``: the velocities are those of the first
        ``velocity_columns`` DoFs only (positions, when extra signals such as
        a force follow them); default every DoF.
    """

    primitives: np.ndarray
    durations: np.ndarray
    overlaps: np.ndarray
    starts: np.ndarray | None
    ends: np.ndarray | None
    holds: np.ndarray = field(default=None)  # type: ignore[assignment]
    smooth: bool = False
    velocity_columns: int | None = None

    def __post_init__(self) -> None:
        self.primitives = np.asarray(self.primitives, dtype=np.int64)
        self.durations = np.asarray(self.durations, dtype=np.int64)
        self.overlaps = np.asarray(self.overlaps, dtype=np.int64)
        n = len(self.primitives)
        if self.holds is None:
            self.holds = np.zeros(n, dtype=bool)
        self.holds = np.asarray(self.holds, dtype=bool)
        if n < 1:
            raise ValueError("a task plan needs at least one piece")
        if len(self.durations) != n or len(self.holds) != n or len(self.overlaps) != n - 1:
            raise ValueError(
                f"task plan: {n} primitives need {n} durations, {n} hold flags and "
                f"{n - 1} overlaps; got {len(self.durations)}, {len(self.holds)}, "
                f"{len(self.overlaps)}"
            )
        if self.holds.all():
            raise ValueError("a stitched task needs at least one piece that is not a hold")

    @property
    def n_pieces(self) -> int:
        return len(self.primitives)

    @property
    def length(self) -> int:
        """Samples of the rendered task."""
        return int(self.durations.sum() - self.overlaps.sum())


class EndpointLaws:
    """Start and end marginals of every primitive, and the junction law of every edge.

    Parameters
    ----------
    library : PrimitiveLibrary

    Attributes
    ----------
    start_mean, end_mean : ndarray, shape (K, D)
        Mean of the first and last sample of every primitive.
    start_chol, end_chol : ndarray, shape (K, D, D)
        Cholesky factors of their covariances.
    junction_mean : ndarray, shape (K, K, D)
        Junction mean of every edge ``a -> b`` of the transition graph (zero
        elsewhere, and for relative libraries).
    junction_chol : ndarray, shape (K, K, D, D)
    """

    def __init__(self, library: PrimitiveLibrary) -> None:
        k, d = library.n_primitives, library.n_dofs
        promps = [library.promps[n] for n in library.names]
        self.start_mean = np.empty((k, d))
        self.end_mean = np.empty((k, d))
        start_cov = np.empty((k, d, d))
        end_cov = np.empty((k, d, d))
        for i, p in enumerate(promps):
            phi = p.basis(np.array([0.0, 1.0]))
            w = p.mu_w_.reshape(d, p.n_basis)
            m = phi @ w.T
            s = p.sigma_w_.reshape(d, p.n_basis, d, p.n_basis)
            c = np.einsum("tk,dkel,tl->tde", phi, s, phi)
            self.start_mean[i], self.end_mean[i] = m
            start_cov[i], end_cov[i] = c
        self.start_chol = np.array([safe_cholesky(c, "start covariance") for c in start_cov])
        self.end_chol = np.array([safe_cholesky(c, "end covariance") for c in end_cov])
        self.junction_mean = np.zeros((k, k, d))
        self.junction_chol = np.zeros((k, k, d, d))
        if not library.relative:
            prec_end = np.linalg.inv(end_cov)
            prec_start = np.linalg.inv(start_cov)
            for a in range(k):
                for b in np.flatnonzero(library.transitions[a]):
                    cov = np.linalg.inv(prec_end[a] + prec_start[b])
                    cov = 0.5 * (cov + cov.T)
                    self.junction_mean[a, b] = cov @ (
                        prec_end[a] @ self.end_mean[a] + prec_start[b] @ self.start_mean[b]
                    )
                    self.junction_chol[a, b] = safe_cholesky(cov, "junction covariance")

    def sample_junctions(self, seq, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Start and end position of every piece of one sequence, shape ``(n, D)`` each.

        Works for any pair of neighbours, also for pairs the transition graph
        would not join (the junction law is computed from the marginals).
        Draws ``(n + 1, D)`` standard normals from ``rng``.
        """
        k_seq = np.asarray(seq)
        n = len(k_seq)
        d = self.start_mean.shape[1]
        eps = rng.standard_normal((n + 1, d))
        starts = np.empty((n, d))
        ends = np.empty((n, d))
        starts[0] = self.start_mean[k_seq[0]] + self.start_chol[k_seq[0]] @ eps[0]
        for i in range(1, n):
            a, b = k_seq[i - 1], k_seq[i]
            pe = np.linalg.inv(self.end_chol[a] @ self.end_chol[a].T)
            ps = np.linalg.inv(self.start_chol[b] @ self.start_chol[b].T)
            cov = np.linalg.inv(pe + ps)
            cov = 0.5 * (cov + cov.T)
            mean = cov @ (pe @ self.end_mean[a] + ps @ self.start_mean[b])
            starts[i] = mean + np.linalg.cholesky(cov) @ eps[i]
            ends[i - 1] = starts[i]
        ends[-1] = self.end_mean[k_seq[-1]] + self.end_chol[k_seq[-1]] @ eps[n]
        return starts, ends


def plan_sequence(
    laws: EndpointLaws,
    seq,
    durations,
    rng: np.random.Generator,
    holds=None,
    smooth: bool = False,
    velocity_columns: int | None = None,
) -> TaskPlan:
    """A plan for a given primitive sequence and durations (primitives meet at rest).

    Parameters
    ----------
    laws : EndpointLaws
    seq : sequence of int
        Library index of every piece.
    durations : sequence of int
        Samples of every piece.
    rng : numpy Generator
        Draws the junction points (:meth:`EndpointLaws.sample_junctions`).
    holds : sequence of bool, optional
        Pieces that are holds. Without ``smooth`` the junctions are drawn for
        the other pieces only (a hold does not move, so its neighbours meet
        across it); with ``smooth`` for every piece.
    smooth, velocity_columns
        See :class:`TaskPlan`.
    """
    seq = np.asarray(seq, dtype=np.int64)
    n = len(seq)
    holds = np.zeros(n, dtype=bool) if holds is None else np.asarray(holds, dtype=bool)
    if len(holds) != n or len(durations) != n:
        raise ValueError(
            f"plan_sequence: {n} primitives need {n} durations and hold flags; got "
            f"{len(durations)} and {len(holds)}"
        )
    if smooth or not holds.any():
        starts, ends = laws.sample_junctions(seq, rng)
    else:
        keep = np.flatnonzero(~holds)
        if len(keep) == 0:
            raise ValueError("a stitched task needs at least one segment that is not a hold")
        s_k, e_k = laws.sample_junctions(seq[keep], rng)
        d = s_k.shape[1]
        starts = np.full((n, d), np.nan)
        ends = np.full((n, d), np.nan)
        starts[keep], ends[keep] = s_k, e_k
        starts[0] = s_k[0]  # a hold that opens the task holds the first position
    return TaskPlan(
        seq,
        np.asarray(durations, dtype=np.int64),
        np.ones(n - 1, dtype=np.int64),
        starts,
        ends,
        holds,
        bool(smooth),
        velocity_columns,
    )


class RandomWalkPlanner:
    """Steps 2-4 of Algorithm 1: length, random walk, durations; plus the junctions.

    Parameters
    ----------
    library : PrimitiveLibrary
    config : StitchConfig
        Validated (``n_primitives``, ``duration_scale``, ``dt``, ``regime``,
        ``blend_fraction``, ``first`` are read).
    laws : EndpointLaws, optional
        Computed from the library when not given.
    """

    def __init__(self, library: PrimitiveLibrary, config, laws: EndpointLaws | None = None):
        self.library = library
        self.config = config
        self.laws = EndpointLaws(library) if laws is None else laws
        # Duration range of every primitive, in output steps.
        lib_dt, out_dt = library.dt, config.dt
        ratio = 1.0 if (lib_dt is None or out_dt is None) else lib_dt / out_dt
        durs = [library.durations(n) * ratio for n in library.names]
        self.dur_lo = np.array([d_.min() for d_ in durs]) * config.duration_scale[0]
        self.dur_hi = np.array([d_.max() for d_ in durs]) * config.duration_scale[1]
        self.successors = [np.flatnonzero(row) for row in library.transitions]

    def plan(self, n_tasks: int, rng: np.random.Generator) -> list[TaskPlan]:
        """Plans of ``n_tasks`` tasks from one random stream.

        The walks, durations and overlaps of all tasks are drawn first, then
        the junction points of all tasks in one batch.
        """
        cfg, lib, laws = self.config, self.library, self.laws
        k, d = lib.n_primitives, lib.n_dofs
        lo, hi = cfg.n_primitives
        seqs, steps, overlaps = [], [], []
        first_fixed = None if cfg.first is None else lib.index(cfg.first)
        for _ in range(n_tasks):
            n = int(rng.integers(lo, hi + 1))
            cur = int(rng.integers(k)) if first_fixed is None else first_fixed
            seq = [cur]
            for _ in range(n - 1):
                succ = self.successors[cur]
                cur = int(succ[rng.integers(len(succ))])
                seq.append(cur)
            seq = np.array(seq)
            u = rng.random(n)
            st = np.maximum(
                np.rint(self.dur_lo[seq] + u * (self.dur_hi[seq] - self.dur_lo[seq])), 2
            )
            seqs.append(seq)
            steps.append(st.astype(np.int64))
            if cfg.regime == "blend" and n > 1:
                f = cfg.blend_fraction[0] + rng.random(n - 1) * (
                    cfg.blend_fraction[1] - cfg.blend_fraction[0]
                )
                shorter = np.minimum(steps[-1][:-1], steps[-1][1:])
                overlaps.append(np.floor(f * shorter).astype(np.int64))
            else:
                # At rest the next piece starts on the previous piece's last
                # sample (the junction): one shared sample, not a duplicated
                # one, which would leave an artificial zero-velocity step.
                overlaps.append(np.ones(n - 1, dtype=np.int64))
        n_per = np.array([len(s) for s in seqs])
        all_seq = np.concatenate(seqs)
        first_idx = np.cumsum(n_per) - n_per
        is_first = np.zeros(len(all_seq), dtype=bool)
        is_first[first_idx] = True
        is_last = np.zeros(len(all_seq), dtype=bool)
        is_last[first_idx + n_per - 1] = True
        if lib.relative:
            starts = np.zeros((len(all_seq), d))
            ends = None
        else:
            eps = rng.standard_normal((len(all_seq) + n_tasks, d))
            starts = np.empty((len(all_seq), d))
            ends = np.empty((len(all_seq), d))
            e_start = eps[: len(all_seq)]
            e_end = eps[len(all_seq) :]
            f = np.flatnonzero(is_first)
            starts[f] = laws.start_mean[all_seq[f]] + np.einsum(
                "nij,nj->ni", laws.start_chol[all_seq[f]], e_start[f]
            )
            inner = np.flatnonzero(~is_first)
            a, b = all_seq[inner - 1], all_seq[inner]
            starts[inner] = laws.junction_mean[a, b] + np.einsum(
                "nij,nj->ni", laws.junction_chol[a, b], e_start[inner]
            )
            ends[inner - 1] = starts[inner]
            last = np.flatnonzero(is_last)
            ends[last] = laws.end_mean[all_seq[last]] + np.einsum(
                "nij,nj->ni", laws.end_chol[all_seq[last]], e_end
            )
        plans, pos = [], 0
        for t in range(n_tasks):
            n = int(n_per[t])
            plans.append(
                TaskPlan(
                    seqs[t],
                    steps[t],
                    overlaps[t],
                    starts[pos : pos + n],
                    None if ends is None else ends[pos : pos + n],
                )
            )
            pos += n
        return plans
