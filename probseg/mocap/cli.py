"""``python -m probseg import``: motion-capture files into a labelled-recordings folder.

::

    python -m probseg import walk_01.c3d walk_02.c3d --out walks --markers LASI,RASI
    python -m probseg import dance.bvh --out dance --joints Hips,Chest --positions
    python -m probseg import 86.asf 86_01.amc 86_02.amc --out cmu86 --joints lhumerus,rhumerus
    python -m probseg import walk_01.c3d --out walks --nan interpolate --max-gap-s 0.1

Every file needs segment labels, ``NAME.segments.csv`` (``start,end,label``
rows) or ``NAME.segments.json`` beside it, or ``--labels PATH`` once per
recording in the order of the files. See :func:`probseg.mocap.import_files`.
"""

from __future__ import annotations

import json

from probseg.gaps import NAN_MODES
from probseg.mocap.labels import LABEL_UNITS

__all__ = ["add_parser", "run"]


def _split(text: str | None, what: str) -> list[str] | None:
    if text is None:
        return None
    names = [s.strip() for s in text.split(",")]
    if not all(names):
        raise ValueError(f"{what}: empty name in {text!r} (give NAME,NAME,...)")
    return names


def add_parser(sub) -> None:
    """Add the ``import`` subcommand to an argparse subparsers object."""
    p = sub.add_parser(
        "import",
        help="read C3D, BVH or AMC/ASF motion capture into a labelled-recordings folder",
        description="Read motion-capture files (C3D, BVH, AMC with ASF) into a folder of "
        "labelled recordings.",
    )
    p.add_argument("files", nargs="+", metavar="FILE", help=".c3d, .bvh, .amc (and .asf) files")
    p.add_argument("--out", required=True, help="the labelled-recordings folder to write")
    which = p.add_mutually_exclusive_group()
    which.add_argument("--markers", default=None, help="C3D markers A,B,... (default all)")
    which.add_argument("--joints", default=None, help="BVH joints or AMC bones A,B,...")
    p.add_argument(
        "--positions", action="store_true", help="BVH: joint positions by forward kinematics"
    )
    p.add_argument("--nan", choices=NAN_MODES, default="raise", help="missing samples")
    p.add_argument(
        "--max-gap-s", type=float, default=None, help="longest gap --nan interpolate fills (s)"
    )
    p.add_argument("--rate", type=float, default=None, help="AMC frames per second (120)")
    p.add_argument(
        "--labels",
        action="append",
        default=None,
        metavar="PATH",
        help="label file (.csv/.json) of a recording; once per recording, in file order",
    )
    p.add_argument("--label-units", choices=LABEL_UNITS, default="samples")
    p.add_argument(
        "--group",
        action="append",
        default=None,
        help="cross-validation group: once for all recordings or once per recording",
    )
    p.add_argument("--asf", default=None, help="ASF skeleton of the AMC files")
    p.add_argument("--angle-units", choices=("deg", "rad"), default=None, help="default: as stored")
    p.add_argument("--overwrite", action="store_true", help="write into an existing folder")


def run(args) -> int:
    """Run ``probseg import``; bad input raises ValueError or OSError."""
    from probseg.mocap.importer import import_files
    from probseg.recordings import load_recordings

    group = args.group
    if group is not None and len(group) == 1:
        group = group[0]
    folder = import_files(
        args.files,
        args.out,
        markers=_split(args.markers, "--markers"),
        joints=_split(args.joints, "--joints"),
        positions=args.positions,
        nan=args.nan,
        max_gap_s=args.max_gap_s,
        rate=args.rate,
        labels=args.labels,
        group=group,
        label_units=args.label_units,
        angle_units=args.angle_units,
        asf=args.asf,
        overwrite=args.overwrite,
    )
    rs = load_recordings(folder)  # what was written loads back
    summary = {
        "out": str(folder),
        "recordings": len(rs),
        "samples": int(sum(r.n_steps for r in rs)),
        "segments": int(sum(len(r.segments) for r in rs)),
        "dt": rs.dt,
        "columns": rs.dof_names,
        "filled_samples": rs.extra["import"]["filled_samples"],
    }
    print(json.dumps(summary, indent=1))
    return 0
