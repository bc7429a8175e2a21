"""The circular-wiping recordings with their measured wrench, as a recordings folder.

    python -m benchmarks.wiping_wrench ../shared/data/icsc_hmm_robot/circular_wiping_dataset.mat \
        results/wiping_force --channels force

The labelled phases of the wiping demonstrations are contact events: the
wipe phase is the stretch in which the tool presses on the surface (the force
norm is about 21 N there and 1-2.5 N in the reach). The folder
``kuka_recordings/wiping`` keeps only x y z, where contact leaves no
consistent trace. This script writes the same four recordings, with the same
names, labels and per-recording ``dt``, as a labelled-recordings folder whose
columns are x y z followed by the chosen extra channels (``force``: fx fy fz;
``torque``: tx ty tz), for the detectors that read extra signals beside the
positions (:class:`probseg.segmenters.neural.NeuralSegmenter`, the classic
change-point detectors).

The MATLAB file holds ``proc_data`` (one struct per demonstration, ``X``
13 x T: position, orientation quaternion, force, torque; ``dt``) and
``True_states`` (one phase number per sample). Boundaries are where the
phase number changes; labels are ``phase<number>`` as in the x y z folder.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

#: rows of ``proc_data.X`` per channel group, and their column names
CHANNELS = {
    "force": (slice(7, 10), ["fx", "fy", "fz"]),
    "torque": (slice(10, 13), ["tx", "ty", "tz"]),
}
POSITION_ROWS = slice(0, 3)
SOURCE = "nbfigueroa/ICSC-HMM test-data/circular_wiping_dataset.mat"
#: names of the recordings in ``kuka_recordings/wiping``, in the file's order
NAMES = (
    "wiping_demo_x_2019-02-14-08-30-13",
    "wiping_demo_x_2019-02-14-10-08-02",
    "wiping_demo_x_2019-02-14-10-08-29",
    "wiping_demo_x_2019-02-14-10-08-51",
)


def phase_segments(states: np.ndarray) -> list[tuple[int, int, str]]:
    """``(start, end, "phase<n>")`` segments of a per-sample phase number sequence."""
    states = np.asarray(states).astype(np.int64).ravel()
    cuts = np.flatnonzero(np.diff(states) != 0) + 1
    edges = np.concatenate([[0], cuts, [len(states)]])
    return [
        (int(s), int(e), f"phase{int(states[s])}")
        for s, e in zip(edges[:-1], edges[1:], strict=True)
    ]


def read_mat(path: Path, variables: tuple[str, str], what: str) -> dict:
    """The variables of a MATLAB v5 file (squeezed, structs as objects), with clear errors.

    Raises FileNotFoundError when ``path`` (``what``) is absent and ValueError
    when it is not a readable MATLAB file or lacks one of ``variables``.
    """
    import scipy.io as sio

    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file ({what})")
    try:
        m = sio.loadmat(str(path), squeeze_me=True, struct_as_record=False)
    except Exception as exc:  # scipy raises several types for a foreign file
        raise ValueError(f"{path}: not a readable MATLAB v5 file ({exc})") from exc
    if any(v not in m for v in variables):
        names = " and ".join(f"'{v}'" for v in variables)
        raise ValueError(f"{path}: expected the variables {names}")
    return m


def read_wiping(path, channels=("force",)):
    """The demonstrations of ``circular_wiping_dataset.mat`` as a RecordingSet.

    Parameters
    ----------
    path : str or Path
        The MATLAB v5 file.
    channels : sequence of str
        Extra channel groups after x y z, from :data:`CHANNELS` (may be empty).

    Returns
    -------
    RecordingSet
        Cartesian, columns x y z then the channels; the folder ``dt`` is the
        median of the recordings' own, which every recording keeps.
    """
    from probseg.recordings import Recording, RecordingSet

    path = Path(path)
    unknown = [c for c in channels if c not in CHANNELS]
    if unknown:
        raise ValueError(f"channels must be a subset of {tuple(CHANNELS)}; got {unknown}")
    m = read_mat(path, ("proc_data", "True_states"), "the circular-wiping MATLAB file")
    demos, states = np.atleast_1d(m["proc_data"]), np.atleast_1d(m["True_states"])
    if len(demos) != len(states):
        raise ValueError(f"{path}: {len(demos)} demonstrations but {len(states)} label sequences")
    rows = [POSITION_ROWS] + [CHANNELS[c][0] for c in channels]
    names = ["x", "y", "z"] + [n for c in channels for n in CHANNELS[c][1]]
    recs = []
    for i, (d, s) in enumerate(zip(demos, states, strict=True)):
        x = np.asarray(d.X, dtype=np.float64)
        if x.ndim != 2 or x.shape[0] != 13:
            raise ValueError(f"{path}: proc_data[{i}].X has shape {x.shape}; expected (13, T)")
        data = np.concatenate([x[r] for r in rows], axis=0).T
        if len(np.ravel(s)) != len(data):
            raise ValueError(
                f"{path}: True_states[{i}] has {len(np.ravel(s))} labels for {len(data)} samples"
            )
        name = NAMES[i] if len(demos) == len(NAMES) else f"wiping_{i:02d}"
        recs.append(Recording(name, data, phase_segments(s), dt=float(d.dt)))
    dt = float(np.median([r.dt for r in recs]))
    return RecordingSet(
        recs, dt=dt, space="cartesian", dof_names=names, source=SOURCE, licence="SimPL-2.0"
    )


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("mat", help="circular_wiping_dataset.mat")
    p.add_argument("out", help="folder to write (labelled-recordings format)")
    p.add_argument(
        "--channels",
        default="force",
        help=f"comma-separated extra channels after x y z, from {tuple(CHANNELS)} (default force)",
    )
    p.add_argument("--overwrite", action="store_true")
    args = p.parse_args(argv)
    from probseg.recordings import save_recordings

    chans = [c for c in args.channels.split(",") if c]
    try:
        rs = read_wiping(args.mat, chans)
    except (FileNotFoundError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    out = save_recordings(args.out, rs, overwrite=args.overwrite)
    print(f"{len(rs)} recordings, columns {rs.dof_names}, dt {rs.dt:.5f} s -> {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
