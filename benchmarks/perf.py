"""Speed of probseg's generator parts beside a peer doing the same work.

Every figure is measured next to its peer in the same run, so the ratio
holds on a noisy shared machine; medians of repeats are reported.

* ``fk``: batched Panda forward kinematics (float64) against a loop over
  ``pinocchio.framesForwardKinematics`` that copies the hand position out.
* ``promp``: conditioning a 7-DoF, 20-basis ProMP at its start and end plus
  one 150-step sample, batched, against ``movement_primitives``' ``ProMP``
  (``condition_position`` twice, ``sample_trajectories``).
* ``generate``: the whole ``python -m probseg generate`` command (imports and
  library build included) for 10,000 sandwich tasks: wall time and peak
  memory of all its processes together, against the peer pipeline
  (``movement_primitives`` conditioning and sampling, per-configuration
  Pinocchio FK) timed on a subset and scaled to the same number of tasks.

Usage::

    python -m benchmarks.perf [--only fk,promp,generate] [--n-tasks 10000] [--workers 2]

Threads: every part runs with one BLAS/OpenMP thread (set before numpy is
imported), except the generator's worker processes, one thread each.
"""

from __future__ import annotations

import os

for _k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_k, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402


def _median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times))


# ----------------------------------------------------------------------- FK
def bench_fk(n: int = 1_000_000, n_ref: int = 20_000, repeats: int = 5) -> dict:
    from probseg.kinematics import PinocchioKinematics

    kin = PinocchioKinematics("panda")
    rng = np.random.default_rng(0)
    q = rng.uniform(kin.lower, kin.upper, size=(n, kin.n_joints))
    kin.forward(q[:1000])
    t_ours = _median_time(lambda: kin.forward(q), repeats)
    q_ref = q[:n_ref]
    t_ref = _median_time(lambda: kin.forward_reference(q_ref), repeats)
    err = float(np.abs(kin.forward(q_ref) - kin.forward_reference(q_ref)).max())
    ours = n / t_ours
    ref = n_ref / t_ref
    return {
        "fk_ours_configs_per_s": ours,
        "fk_pinocchio_loop_configs_per_s": ref,
        "fk_speedup": ours / ref,
        "fk_max_abs_error_m": err,
        "fk_n": n,
        "fk_n_ref": n_ref,
    }


# -------------------------------------------------------------------- ProMP
def _fitted_promp(d: int = 7, k: int = 20, seed: int = 0):
    from probseg.promp import ProMP

    rng = np.random.default_rng(seed)
    demos = []
    for _ in range(15):
        t = int(rng.integers(120, 200))
        z = np.linspace(0, 1, t)[:, None]
        a = rng.normal(0, 0.05, d)
        b = rng.normal(1, 0.05, d)
        bump = np.sin(np.pi * z) * rng.normal(0.3, 0.03, d)
        demos.append(a + (b - a) * (10 * z**3 - 15 * z**4 + 6 * z**5) + bump)
    return ProMP(d, n_basis=k).fit(demos)


def bench_promp(m: int = 20_000, m_ref: int = 300, n_steps: int = 150, repeats: int = 5) -> dict:
    from movement_primitives.promp import ProMP as PeerProMP

    promp = _fitted_promp()
    d = promp.n_dofs
    rng = np.random.default_rng(1)
    starts = rng.normal(0, 0.05, (m, d))
    ends = rng.normal(1, 0.05, (m, d))
    var = 1e-8

    def ours():
        # the gain is computed once per primitive (it depends on the ProMP and
        # the conditioning phases only), then the whole batch is sampled
        sampler = promp.endpoint_sampler(var, var)
        sampler.sample(n_steps, starts, ends, rng=rng)

    t_ours = _median_time(ours, repeats) / m

    peer = PeerProMP(d, promp.n_basis)
    peer.from_weight_distribution(promp.mu_w_.copy(), promp.sigma_w_.copy())
    cov = var * np.eye(d)
    rs = np.random.RandomState(0)

    def theirs():
        for i in range(m_ref):
            c = peer.condition_position(starts[i], cov, t=0.0, t_max=1.0)
            c = c.condition_position(ends[i], cov, t=1.0, t_max=1.0)
            # a fresh time array each call: movement_primitives divides it in place
            c.sample_trajectories(np.linspace(0.0, 1.0, n_steps), 1, rs)

    t_ref = _median_time(theirs, max(1, repeats // 2)) / m_ref
    return {
        "promp_ours_us_per_primitive": t_ours * 1e6,
        "promp_movement_primitives_us_per_primitive": t_ref * 1e6,
        "promp_speedup": t_ref / t_ours,
        "promp_batch": m,
    }


# --------------------------------------------------------------- generation
def _tree_rss_kib(pid: int) -> int:
    """Resident memory of a process and all its descendants (KiB)."""
    total = 0
    children: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as fh:
                ppid = int(fh.read().rsplit(")", 1)[1].split()[1])
        except (OSError, IndexError, ValueError):
            continue
        children.setdefault(ppid, []).append(int(entry))
    stack = [pid]
    while stack:
        p = stack.pop()
        try:
            with open(f"/proc/{p}/status") as fh:
                for line in fh:
                    if line.startswith("VmRSS:"):
                        total += int(line.split()[1])
                        break
        except OSError:
            pass
        stack.extend(children.get(p, []))
    return total


def run_measured(cmd: list[str], env=None) -> tuple[float, float, str]:
    """Run a command; return (wall s, peak RSS of its process tree in MiB, stdout)."""
    t = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, text=True)
    peak = 0
    stop = threading.Event()

    def poll():
        nonlocal peak
        while not stop.is_set():
            peak = max(peak, _tree_rss_kib(proc.pid))
            stop.wait(0.02)

    th = threading.Thread(target=poll, daemon=True)
    th.start()
    out, err = proc.communicate()
    wall = time.perf_counter() - t
    stop.set()
    th.join()
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({proc.returncode}):\n{err[-2000:]}")
    return wall, peak / 1024.0, out


def peer_pipeline_seconds_per_task(n_tasks: int = 40, seed: int = 0) -> float:
    """Seconds per task of the pipeline a user would write today.

    The same plan as probseg's generator (walk, durations, junctions) from
    the same library, then per primitive ``movement_primitives`` conditioning
    at start and end plus one sample, then a per-configuration
    ``pinocchio.framesForwardKinematics`` loop over the joint trajectory.
    """
    from movement_primitives.promp import ProMP as PeerProMP

    from probseg.library import load_library
    from probseg.planning import RandomWalkPlanner
    from probseg.stitch import StitchConfig

    lib = load_library("sandwich")
    kin = lib.kinematics()
    config = StitchConfig().validate(lib)
    planner = RandomWalkPlanner(lib, config)
    peers = []
    for name in lib.names:
        p = lib.promps[name]
        peers.append(PeerProMP(p.n_dofs, p.n_basis).from_weight_distribution(p.mu_w_, p.sigma_w_))
    rng = np.random.default_rng(seed)
    rs = np.random.RandomState(seed)
    cov = config.endpoint_var * np.eye(lib.n_dofs)
    # The plan (walk, durations, junction points) is probseg's and not timed;
    # the timed work is what the peer libraries do: conditioning, sampling, FK.
    plans = planner.plan(n_tasks, rng)
    t = time.perf_counter()
    for plan in plans:
        pieces = []
        for i, k in enumerate(plan.primitives):
            c = peers[k].condition_position(plan.starts[i], cov, t=0.0, t_max=1.0)
            c = c.condition_position(plan.ends[i], cov, t=1.0, t_max=1.0)
            # a fresh time array each call: movement_primitives divides it in place
            steps = np.linspace(0.0, 1.0, int(plan.durations[i]))
            pieces.append(c.sample_trajectories(steps, 1, rs)[0])
        kin.forward_reference(np.concatenate(pieces))
    return (time.perf_counter() - t) / n_tasks


def bench_generate(n_tasks: int = 10_000, workers: int = 2, peer_tasks: int = 40) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "train.npz"
        cmd = [
            sys.executable,
            "-m",
            "probseg",
            "generate",
            "--library",
            "sandwich",
            "--n",
            str(n_tasks),
            "--seed",
            "0",
            "--out",
            str(out),
            "--workers",
            str(workers),
            "--no-progress",
        ]
        wall, peak, stdout = run_measured(cmd)
        summary = json.loads(stdout)
        size = out.stat().st_size
    per_task_peer = peer_pipeline_seconds_per_task(peer_tasks)
    return {
        "generate_n_tasks": n_tasks,
        "generate_workers": workers,
        "generate_wall_s": wall,
        "generate_peak_rss_mib_all_processes": peak,
        "generate_file_mib": size / 2**20,
        "generate_mean_steps_per_task": summary.get("mean_length"),
        "generate_peer_wall_s_scaled": per_task_peer * n_tasks,
        "generate_speedup": per_task_peer * n_tasks / wall,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default="fk,promp,generate")
    ap.add_argument("--n-tasks", type=int, default=10_000)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--json", default=None, help="also write the figures to this JSON file")
    args = ap.parse_args(argv)
    parts = set(args.only.split(","))
    res: dict = {"threads_per_process": int(os.environ["OMP_NUM_THREADS"]), "cpus": os.cpu_count()}
    if "fk" in parts:
        res.update(bench_fk(repeats=args.repeats))
    if "promp" in parts:
        res.update(bench_promp(repeats=args.repeats))
    if "generate" in parts:
        res.update(bench_generate(args.n_tasks, args.workers))
    width = max(len(k) for k in res)
    for k, v in res.items():
        print(f"{k:<{width}}  {v:,.3f}" if isinstance(v, float) else f"{k:<{width}}  {v}")
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
