"""StitchMP: long labelled tasks stitched from a primitive library.

The paper's Algorithm 1, step by step:

1. the transition graph (built by :class:`~probseg.library.PrimitiveLibrary`:
   ``B`` may follow ``A`` when ``A``'s mean end is near ``B``'s mean start);
2. a random task length ``N``;
3. a random walk of ``N`` primitives through the graph;
4. a random duration for each primitive;
5. for each primitive: condition its ProMP at the beginning on the previous
   primitive's end and at the end on the next primitive's start, sample it
   with the chosen number of steps and append it to the task;
6. map the task from joint space to Cartesian space by forward kinematics.

The junction between two primitives is drawn once from the product of the
previous primitive's end marginal and the next one's start marginal (the
most probable meeting point of both), and both neighbours are conditioned on
it; so the task is continuous and each primitive keeps its own shape.

Plan, then render: steps 2-4 and the junctions are a
:class:`~probseg.planning.TaskPlan` made by a planner
(:class:`~probseg.planning.RandomWalkPlanner` here; other planners, such as
the one following recordings in :mod:`probseg.simreal`, hand their plans to
the same :class:`Renderer`), and :class:`Renderer` does step 5; :func:`stitch`
adds step 6 and the sensor noise, in chunks of tasks with one random stream
each.

Options beyond the paper are named settings of :class:`StitchConfig`,
recorded in the data set: the boundary regime (``"rest"``: primitives meet at
rest, as in the demonstrations; ``"blend"``: consecutive primitives overlap
and their displacements add, so the velocity stays continuous and does not
drop to zero at the boundary), sensor noise and the sampling rate.
"""

from __future__ import annotations

import multiprocessing as mp
import os
from dataclasses import asdict, dataclass, field

import numpy as np

from .data import SegmentationDataset
from .library import PrimitiveLibrary
from .planning import RandomWalkPlanner, TaskPlan
from .promp import EndpointSampler, ViaPoint, safe_cholesky

__all__ = ["REGIMES", "Renderer", "StitchConfig", "stitch"]

REGIMES = ("rest", "blend")
# Tasks per random stream: fixed, so that the output is the same bits for any
# number of worker processes.
CHUNK_SIZE = 250


@dataclass
class StitchConfig:
    """Settings of the StitchMP generator.

    Attributes
    ----------
    n_primitives : (int, int)
        Inclusive range of the task length ``N`` (drawn uniformly).
    duration_scale : (float, float)
        Each primitive's duration is drawn uniformly between the shortest and
        the longest of its demonstrations, times a factor drawn uniformly in
        this range.
    dt : float or None
        Sampling period of the output in seconds; default the library's.
    regime : {"rest", "blend"}
        Boundary regime (see the module docstring).
    blend_fraction : (float, float)
        ``blend`` only: the overlap of two neighbours as a fraction of the
        shorter one, drawn uniformly in this range. The boundary is the middle
        of the overlap.
    noise : float
        Standard deviation of Gaussian sensor noise added to the Cartesian
        view (units of that space, metres for a robot).
    joint_noise : float
        Standard deviation of noise added to the joint view.
    endpoint_var : float
        Observation variance of the start/end conditioning (units squared).
    first : str or None
        Name of the first primitive of every task; None draws it uniformly.
    """

    n_primitives: tuple[int, int] = (3, 5)
    duration_scale: tuple[float, float] = (1.0, 1.0)
    dt: float | None = None
    regime: str = "rest"
    blend_fraction: tuple[float, float] = (0.2, 0.4)
    noise: float = 0.0
    joint_noise: float = 0.0
    endpoint_var: float = 1e-8
    first: str | None = None
    extra: dict = field(default_factory=dict)

    def validate(self, library: PrimitiveLibrary) -> StitchConfig:
        """Check the settings against a library; returns a copy with ``dt`` resolved."""
        lo, hi = self.n_primitives
        if int(lo) != lo or int(hi) != hi or lo < 1 or hi < lo:
            raise ValueError(
                f"n_primitives must be integers 1 <= min <= max; got {self.n_primitives}"
            )
        a, b = self.duration_scale
        if not (0 < a <= b):
            raise ValueError(
                f"duration_scale must satisfy 0 < min <= max; got {self.duration_scale}"
            )
        if self.regime not in REGIMES:
            raise ValueError(f"regime must be one of {REGIMES}; got {self.regime!r}")
        fa, fb = self.blend_fraction
        if not (0 <= fa <= fb < 1):
            raise ValueError(
                f"blend_fraction must satisfy 0 <= min <= max < 1; got {self.blend_fraction}"
            )
        for name in ("noise", "joint_noise"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be >= 0; got {v}")
        if not (np.isfinite(self.endpoint_var) and self.endpoint_var > 0):
            raise ValueError(f"endpoint_var must be > 0; got {self.endpoint_var}")
        if self.first is not None:
            library.index(self.first)
        dt = self.dt
        if dt is None:
            dt = library.dt
        elif not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive number of seconds; got {dt}")
        elif library.dt is None:
            raise ValueError(
                "dt is given but the library has no dt (its durations are in samples); "
                "leave dt=None"
            )
        out = StitchConfig(**{**asdict(self), "dt": dt})
        out.n_primitives = (int(lo), int(hi))
        return out


class Renderer:
    """Turns task plans into trajectories: step 5 of Algorithm 1 and the assembly.

    Every piece is its primitive's ProMP conditioned on the plan's start and
    end positions (observation variance ``config.endpoint_var``) and sampled
    with the plan's number of samples; the pieces' displacements add, so the
    task is continuous. Plans without ``smooth`` are sampled in one batch per
    primitive (:class:`~probseg.promp.EndpointSampler`); ``smooth`` plans
    piece by piece, each piece also conditioned on the velocity at which the
    previous one ended.

    Parameters
    ----------
    library : PrimitiveLibrary
    config : StitchConfig
        Validated; ``endpoint_var``, ``noise`` and ``joint_noise`` are read.
    """

    #: observation variance of the junction velocities of ``smooth`` plans
    VELOCITY_VAR = 1e-10

    def __init__(self, library: PrimitiveLibrary, config: StitchConfig) -> None:
        self.library = library
        self.config = config
        var = config.endpoint_var
        promps = [library.promps[n] for n in library.names]
        end_cov = None if library.relative else var
        self.samplers = [EndpointSampler(p, start_cov=var, end_cov=end_cov) for p in promps]
        origin = library.settings.get("origin", library.settings.get("anchor_configuration"))
        self.origin = (
            np.zeros(library.n_dofs) if origin is None else np.asarray(origin, dtype=np.float64)
        )

    # ------------------------------------------------------------ public
    def render(self, plans: list[TaskPlan], rng: np.random.Generator):
        """Sample and assemble ``plans`` in the library's space.

        Plans without ``smooth`` are sampled first, in one batch; ``smooth``
        plans follow in order.

        Returns
        -------
        tasks : list of ndarray, shape (T_i, D)
        boundaries : list of ndarray of int64
        labels : list of list of str
        """
        batch = [i for i, p in enumerate(plans) if not p.smooth]
        tasks: list = [None] * len(plans)
        bounds: list = [None] * len(plans)
        if batch:
            moving = [self._moving_part(plans[i]) for i in batch]
            pieces = self._sample_pieces(moving, rng)
            pos = 0
            for i, m in zip(batch, moving, strict=True):
                n = m.n_pieces
                x, b = self._assemble(m, pieces[pos : pos + n])
                tasks[i], bounds[i] = self.insert_holds(plans[i], x, b)
                pos += n
        for i, p in enumerate(plans):
            if p.smooth:
                tasks[i], bounds[i] = self._render_smooth(p, rng)
        names = self.library.names
        labels = [[names[k] for k in p.primitives] for p in plans]
        return tasks, bounds, labels

    # ----------------------------------------------------------- batched
    @staticmethod
    def _moving_part(plan: TaskPlan) -> TaskPlan:
        """The plan without its holds (its neighbours meet across a hold)."""
        if not plan.holds.any():
            return plan
        keep = np.flatnonzero(~plan.holds)
        return TaskPlan(
            plan.primitives[keep],
            plan.durations[keep],
            np.ones(len(keep) - 1, dtype=np.int64),
            None if plan.starts is None else plan.starts[keep],
            None if plan.ends is None else plan.ends[keep],
        )

    def _sample_pieces(self, plans: list[TaskPlan], rng) -> list[np.ndarray]:
        """Every piece of every plan conditioned and sampled, batched per primitive."""
        all_seq = np.concatenate([p.primitives for p in plans])
        all_steps = np.concatenate([p.durations for p in plans])
        relative = plans[0].ends is None
        starts = np.concatenate([p.starts for p in plans])
        ends = None if relative else np.concatenate([p.ends for p in plans])
        pieces: list = [None] * len(all_seq)
        for k in range(self.library.n_primitives):
            idx = np.flatnonzero(all_seq == k)
            if len(idx) == 0:
                continue
            out = self.samplers[k].sample(
                all_steps[idx], starts[idx], None if ends is None else ends[idx], rng=rng
            )
            for j, i in enumerate(idx):
                pieces[i] = out[j]
        return pieces

    def _assemble(self, plan: TaskPlan, seg: list[np.ndarray]):
        """Append the pieces of one plan; displacements add, so the task is continuous."""
        d = self.library.n_dofs
        n, st, ov = plan.n_pieces, plan.durations, plan.overlaps
        t0 = np.zeros(n, dtype=np.int64)
        t0[1:] = np.cumsum(st[:-1] - ov)
        total = int(t0[-1] + st[-1])
        base = plan.starts[0] if not self.library.relative else self.origin
        y = np.broadcast_to(base, (total, d)).copy()
        # Each piece adds its displacement while it runs and holds its final
        # displacement afterwards (a step, accumulated by one cumsum).
        step = np.zeros((total + 1, d))
        for i in range(n):
            disp = seg[i] - seg[i][0]
            y[t0[i] : t0[i] + st[i]] += disp
            step[t0[i] + st[i]] += disp[-1]
        y += np.cumsum(step[:total], axis=0)
        # the boundary is the middle of the overlap (the shared sample at rest)
        return y, (t0[1:] + ov // 2).astype(np.int64)

    @staticmethod
    def insert_holds(plan: TaskPlan, x: np.ndarray, b: np.ndarray):
        """Put the plan's holds into ``x`` (boundaries ``b``), rendered without them.

        A hold repeats the sample before it (the task's first sample when it
        comes first), which keeps the position continuous.
        """
        if not plan.holds.any():
            return x, b
        edges = np.concatenate([[0], b, [len(x)]]).astype(np.int64)
        pieces, j = [], 0
        for hold, d in zip(plan.holds, plan.durations, strict=True):
            if not hold:
                pieces.append(x[edges[j] : edges[j + 1]])
                j += 1
            else:
                base = pieces[-1][-1] if pieces else x[0]
                pieces.append(np.repeat(base[None], int(d), axis=0))
        bounds = np.cumsum([len(p) for p in pieces])[:-1].astype(np.int64)
        return np.concatenate(pieces, axis=0), bounds

    # ------------------------------------------------------------ smooth
    def _render_smooth(self, plan: TaskPlan, rng):
        """One plan piece by piece, continuous in position and velocity.

        Piece ``i`` is its ProMP conditioned on its junction positions and on
        a start velocity equal to the end velocity of piece ``i - 1`` (per
        sample); the first piece starts and the last ends at zero velocity.
        With ``velocity_columns`` only those DoFs' velocities are conditioned:
        an extra signal such as a contact force is continuous at a junction
        but its rate may jump there, as it does when a tool touches a surface.
        """
        starts, ends = plan.starts, plan.ends
        var = self.config.endpoint_var
        cols = plan.velocity_columns
        dofs = None if cols is None else tuple(range(int(cols)))
        pieces: list[np.ndarray] = []
        bounds: list[int] = []
        vel = None
        pos = 0
        last = plan.n_pieces - 1
        for i, (k, n, hold) in enumerate(
            zip(plan.primitives, plan.durations, plan.holds, strict=True)
        ):
            n = int(n)
            if i > 0:
                bounds.append(pos)
            if hold:
                base = pieces[-1][-1] if pieces else starts[i]
                pieces.append(np.repeat(base[None], n, axis=0))
                pos += n
                vel = np.zeros_like(base)
                continue
            promp = self.samplers[k].promp
            vias = [ViaPoint(0.0, starts[i], var), ViaPoint(1.0, ends[i], var)]
            # a later piece starts one sample after the previous one's last
            # sample: it is drawn with n + 1 samples and its first one dropped
            m = n if not pieces else n + 1
            # per-sample velocity: d/dz divided by the samples per unit phase
            v0 = np.zeros(starts.shape[1]) if vel is None else vel
            v0 = v0 if dofs is None else v0[list(dofs)]
            vias.append(ViaPoint(0.0, v0, self.VELOCITY_VAR, "velocity", float(m - 1), dofs))
            if i == last:
                vias.append(
                    ViaPoint(
                        1.0, np.zeros_like(v0), self.VELOCITY_VAR, "velocity", float(m - 1), dofs
                    )
                )
            c = promp.condition(vias)
            chol = safe_cholesky(c.sigma_w_, "conditioned sigma_w", 1e-10)
            w = c.mu_w_ + chol @ rng.standard_normal(c.mu_w_.size)
            y = promp.basis(promp.phase(m)) @ w.reshape(promp.n_dofs, promp.n_basis).T
            if pieces:
                # displacements add, so the task is continuous in position
                y = (y - y[0] + pieces[-1][-1])[1:]
            pieces.append(y)
            vel = y[-1] - y[-2]
            pos += n
        return np.concatenate(pieces, axis=0), np.asarray(bounds, dtype=np.int64)


def _kinematics_for(library: PrimitiveLibrary, kinematics):
    if kinematics is not None:
        return kinematics
    return library.kinematics()


def _chunk_rng(seed: int, chunk_id: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(seed), int(chunk_id)]))


def _chunk_lengths(planner: RandomWalkPlanner, seed: int, chunk_id: int, n: int) -> np.ndarray:
    """Task lengths of a chunk, from its plans alone (planning is cheap)."""
    plans = planner.plan(n, _chunk_rng(seed, chunk_id))
    return np.array([p.length for p in plans], dtype=np.int64)


def _make_chunk(planner, renderer, kin, seed: int, chunk_id: int, n: int, dtype):
    rng = _chunk_rng(seed, chunk_id)
    tasks, bounds, labels = renderer.render(planner.plan(n, rng), rng)
    joint = np.concatenate(tasks, axis=0)
    cfg = renderer.config
    cart = kin.forward(joint)
    if cfg.noise > 0:
        cart = cart + cfg.noise * rng.standard_normal(cart.shape)
    if cfg.joint_noise > 0:
        joint = joint + cfg.joint_noise * rng.standard_normal(joint.shape)
    return chunk_id, joint.astype(dtype), cart.astype(dtype), bounds, labels


# Worker state, set once per worker process by _init_worker (spawned
# processes share nothing; the library is sent once, not with every chunk).
_WORKER: dict = {}


def _init_worker(library, config, kin_spec, dtype) -> None:
    from threadpoolctl import threadpool_limits

    from .kinematics import load_kinematics

    threadpool_limits(1)
    _WORKER["planner"] = RandomWalkPlanner(library, config)
    _WORKER["renderer"] = Renderer(library, config)
    _WORKER["kin"] = load_kinematics(kin_spec) if isinstance(kin_spec, str) else kin_spec
    _WORKER["dtype"] = dtype


def _run_chunk(args):
    seed, chunk_id, n = args
    w = _WORKER
    return _make_chunk(w["planner"], w["renderer"], w["kin"], seed, chunk_id, n, w["dtype"])


def stitch(
    library: PrimitiveLibrary,
    n_tasks: int,
    seed: int = 0,
    config: StitchConfig | None = None,
    kinematics=None,
    workers: int = 1,
    dtype=np.float32,
    progress: bool = False,
) -> SegmentationDataset:
    """Generate ``n_tasks`` stitched tasks with exact boundaries and labels.

    Parameters
    ----------
    library : PrimitiveLibrary
    n_tasks : int
    seed : int
        The same seed gives the same bits for any ``workers``.
    config : StitchConfig, optional
    kinematics : Kinematics, optional
        Maps the library's space to Cartesian space (default: the library's
        robot, identity for Cartesian libraries).
    workers : int
        Worker processes (started with ``spawn``, one BLAS/OpenMP thread
        each); 1 runs in this process.
    dtype : numpy dtype
        Storage type of the trajectories (float32 halves the memory).
    progress : bool
        Show a tqdm progress bar.

    Returns
    -------
    SegmentationDataset
        Views ``"joint"`` (the library's space, when it is joint space) and
        ``"cartesian"``; ``boundaries``, ``labels``, ``dt`` and the settings in
        ``meta``.
    """
    if int(n_tasks) != n_tasks or n_tasks < 1:
        raise ValueError(f"n_tasks must be a positive integer; got {n_tasks}")
    if int(workers) != workers or workers < 1:
        raise ValueError(f"workers must be a positive integer; got {workers}")
    config = (config or StitchConfig()).validate(library)
    kin = _kinematics_for(library, kinematics)
    n_chunks = (int(n_tasks) + CHUNK_SIZE - 1) // CHUNK_SIZE
    sizes = [min(CHUNK_SIZE, n_tasks - c * CHUNK_SIZE) for c in range(n_chunks)]
    from threadpoolctl import threadpool_limits

    # One BLAS thread here too: a threaded matmul sums in another order, and the
    # same seed must give the same bits in this process and in the workers.
    with threadpool_limits(1):
        planner = RandomWalkPlanner(library, config)
        renderer = Renderer(library, config)
        # The plans fix every task's length, so the output is allocated once and
        # each chunk is written into place as it arrives (no second copy).
        lengths = np.concatenate([_chunk_lengths(planner, seed, c, n) for c, n in enumerate(sizes)])
        offsets = np.zeros(len(lengths) + 1, dtype=np.int64)
        np.cumsum(lengths, out=offsets[1:])
        task_off = np.cumsum([0] + sizes)
        rows = int(offsets[-1])
        keep_joint = library.space == "joint"
        joint = np.empty((rows, library.n_dofs) if keep_joint else (0, 0), dtype=dtype)
        cart = None
        bounds: list = [None] * int(n_tasks)
        labels: list = [None] * int(n_tasks)

        def store(res) -> None:
            nonlocal cart
            c, j, x, b, lab = res
            lo, hi = offsets[task_off[c]], offsets[task_off[c + 1]]
            if cart is None:
                cart = np.empty((rows, x.shape[1]), dtype=dtype)
            if keep_joint:
                joint[lo:hi] = j
            cart[lo:hi] = x
            bounds[task_off[c] : task_off[c + 1]] = b
            labels[task_off[c] : task_off[c + 1]] = lab

        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=int(n_tasks), desc="stitching", unit="task")
        if workers == 1 or n_chunks == 1:
            for c, n in enumerate(sizes):
                store(_make_chunk(planner, renderer, kin, seed, c, n, dtype))
                if bar is not None:
                    bar.update(n)
        else:
            ctx = mp.get_context("spawn")
            spec = getattr(kin, "spec", None) or kin
            env_keys = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
            old = {k: os.environ.get(k) for k in env_keys}
            for key in env_keys:
                os.environ[key] = "1"
            try:
                with ctx.Pool(
                    int(workers),
                    initializer=_init_worker,
                    initargs=(library, config, spec, dtype),
                ) as pool:
                    args = [(seed, c, n) for c, n in enumerate(sizes)]
                    for res in pool.imap_unordered(_run_chunk, args):
                        store(res)
                        if bar is not None:
                            bar.update(sizes[res[0]])
            finally:
                for key, val in old.items():
                    if val is None:
                        os.environ.pop(key, None)
                    else:
                        os.environ[key] = val
        if bar is not None:
            bar.close()
    views = {"cartesian": cart}
    dof_names = {"cartesian": ["x", "y", "z"] if cart.shape[1] == 3 else list(library.dof_names)}
    if library.space == "joint":
        views = {"joint": joint, "cartesian": cart}
        dof_names = {"joint": list(library.dof_names), **dof_names}
    elif cart.shape[1] == len(library.dof_names):
        dof_names["cartesian"] = list(library.dof_names)
    meta = {
        "generator": "probseg.stitch",
        "library": library.summary(),
        "library_settings": library.settings,
        "robot": getattr(kin, "spec", None),
        "frame": getattr(kin, "frame", None),
        "seed": int(seed),
        "n_tasks": int(n_tasks),
        "chunk_size": CHUNK_SIZE,
        "config": asdict(config),
    }
    return SegmentationDataset(
        views, offsets, bounds, labels, dof_names=dof_names, dt=config.dt, meta=meta
    )
