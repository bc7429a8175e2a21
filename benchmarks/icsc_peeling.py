"""The bimanual peeling recordings (no object model) as a labelled-recordings folder.

    python -m benchmarks.icsc_peeling ../shared/data/icsc_hmm_robot/proc-data-noObj.mat \
        results/peeling

Two KUKA LWR arms peel a vegetable: one holds and turns it, the other draws
the peeler along it. The MATLAB file holds ``Data_noObj`` (one 26 x T array
per demonstration: for each arm, in this order, the end-effector position
x y z, the orientation quaternion qi qj qk qw, the force fx fy fz and the
torque tx ty tz) and ``True_states_noObj`` (one action number per sample).
Boundaries are where the number changes; labels are ``phase<number>``, as in
the other folders converted from the same source
(:mod:`benchmarks.wiping_wrench`). The two demonstrations hold 44 and 32
boundaries over 4 and 5 actions.

The file states no sampling rate, so the folder's ``dt`` is null (times in
samples; the harness then measures margins in shares of the median segment,
as on the grating folder). ``--channels`` picks the channel groups of both
arms (default: all four, 26 columns; the first three are the first arm's
position). A quaternion and its negative are the same orientation; the
converter flips a quaternion whose dot product with the previous sample's is
negative, so that its columns stay continuous, and reports how many it
flipped.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from benchmarks.wiping_wrench import phase_segments, read_mat

#: rows of one arm's 13 per channel group, and their column names
GROUPS = {
    "position": (slice(0, 3), ["x", "y", "z"]),
    "quaternion": (slice(3, 7), ["qi", "qj", "qk", "qw"]),
    "force": (slice(7, 10), ["fx", "fy", "fz"]),
    "torque": (slice(10, 13), ["tx", "ty", "tz"]),
}
#: rows per arm in ``Data_noObj``
ARM_ROWS = 13
ARMS = ("a", "b")
SOURCE = "nbfigueroa/ICSC-HMM test-data/proc-data-noObj.mat (bimanual peeling, rate not stated)"


def continuous_quaternions(q: np.ndarray) -> tuple[np.ndarray, int]:
    """``q`` (T, 4) with signs flipped where needed so that consecutive rows agree; flips made."""
    q = np.array(q, dtype=np.float64)
    dots = np.einsum("ij,ij->i", q[1:], q[:-1])
    # each negative dot product toggles the sign of everything after it
    sign = np.concatenate([[1.0], np.cumprod(np.where(dots < 0, -1.0, 1.0))])
    return q * sign[:, None], int(np.count_nonzero(dots < 0))


def read_peeling(path, channels=tuple(GROUPS)):
    """The demonstrations of ``proc-data-noObj.mat`` as a RecordingSet and the flips made.

    Parameters
    ----------
    path : str or Path
        The MATLAB v5 file.
    channels : sequence of str
        Channel groups of :data:`GROUPS`, taken for both arms (arm ``a``'s
        first), in the order of :data:`GROUPS`.

    Returns
    -------
    (RecordingSet, int)
        Cartesian, ``dt`` None; columns ``<arm>_<name>``; and the number of
        quaternion sign flips made.
    """
    from probseg.recordings import Recording, RecordingSet

    path = Path(path)
    unknown = [c for c in channels if c not in GROUPS]
    if unknown or not channels:
        raise ValueError(f"channels must be a non-empty subset of {tuple(GROUPS)}; got {channels}")
    chosen = [c for c in GROUPS if c in channels]
    m = read_mat(path, ("Data_noObj", "True_states_noObj"), "the peeling MATLAB file")
    raw_d, raw_s = np.asarray(m["Data_noObj"]), np.asarray(m["True_states_noObj"])
    # one demonstration comes out of squeeze_me as the array itself, not a cell of one
    demos = list(raw_d) if raw_d.dtype == object else [raw_d]
    states = list(raw_s) if raw_s.dtype == object else [raw_s]
    if len(demos) != len(states):
        raise ValueError(f"{path}: {len(demos)} demonstrations but {len(states)} label sequences")
    names = [f"{arm}_{n}" for arm in ARMS for c in chosen for n in GROUPS[c][1]]
    recs, flips = [], 0
    for i, (d, s) in enumerate(zip(demos, states, strict=True)):
        x = np.asarray(d, dtype=np.float64)
        if x.ndim != 2 or x.shape[0] != 2 * ARM_ROWS:
            raise ValueError(
                f"{path}: Data_noObj[{i}] has shape {x.shape}; expected ({2 * ARM_ROWS}, T)"
            )
        if not np.all(np.isfinite(x)):
            raise ValueError(f"{path}: Data_noObj[{i}] has non-finite values")
        cols = []
        for a in range(len(ARMS)):
            arm = x[a * ARM_ROWS : (a + 1) * ARM_ROWS].T
            for c in chosen:
                block = arm[:, GROUPS[c][0]]
                if c == "quaternion":
                    block, n_flip = continuous_quaternions(block)
                    flips += n_flip
                cols.append(block)
        data = np.concatenate(cols, axis=1)
        if len(np.ravel(s)) != len(data):
            raise ValueError(
                f"{path}: True_states_noObj[{i}] has {len(np.ravel(s))} labels "
                f"for {len(data)} samples"
            )
        recs.append(Recording(f"peeling_{i:02d}", data, phase_segments(s)))
    rs = RecordingSet(
        recs, dt=None, space="cartesian", dof_names=names, source=SOURCE, licence="SimPL-2.0"
    )
    return rs, flips


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("mat", help="proc-data-noObj.mat")
    p.add_argument("out", help="folder to write (labelled-recordings format)")
    p.add_argument(
        "--channels",
        default=",".join(GROUPS),
        help=f"comma-separated channel groups of both arms, from {tuple(GROUPS)} (default all)",
    )
    p.add_argument("--overwrite", action="store_true")
    args = p.parse_args(argv)
    from probseg.recordings import save_recordings

    chans = [c for c in args.channels.split(",") if c]
    try:
        rs, flips = read_peeling(args.mat, chans)
    except (FileNotFoundError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    out = save_recordings(args.out, rs, overwrite=args.overwrite)
    n_b = sum(len(r.boundaries) for r in rs.recordings)
    print(
        f"{len(rs)} recordings, {n_b} boundaries, {len(rs.dof_names)} columns, "
        f"{flips} quaternion sign flips -> {out}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
