"""Motion-capture files into one folder of labelled recordings.

:func:`import_files` reads C3D, BVH or AMC files (with their ASF skeleton),
applies the missing-sample policy of :mod:`probseg.gaps`, attaches the segment
labels of every file (:mod:`probseg.mocap.labels`) and writes the folder with
:func:`probseg.recordings.save_recordings` (every file atomically), so that
:func:`probseg.recordings.load_recordings` and ``python -m benchmarks.compare
--real`` read it.

Every recording needs labels: the folder format has a ``NAME.segments.json``
for every ``NAME.csv`` and ``load_recordings`` refuses a recording without
one, so a file without labels is refused (the error says where labels are
looked for) rather than written as a folder that does not load. Files without
labels can still be read with the readers themselves.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from probseg.gaps import NanPolicy
from probseg.mocap.amc import parse_asf, read_amc
from probseg.mocap.bvh import read_bvh
from probseg.mocap.c3d import c3d_info, read_c3d
from probseg.mocap.labels import LABEL_SUFFIXES, find_labels, read_labels
from probseg.mocap.names import chosen_names
from probseg.recordings import Recording, RecordingSet, save_recordings

__all__ = ["import_files", "FORMATS"]

#: file suffix -> format name
FORMATS = {".c3d": "c3d", ".bvh": "bvh", ".amc": "amc"}
_RATE_RTOL = 1e-4  # a given rate agrees with a file's own when this close (BVH rounds)


def _per_file(value, n: int, what: str, broadcast: bool) -> list:
    """One entry per file from ``None``, one value (``broadcast``) or a list."""
    if value is None:
        return [None] * n
    if isinstance(value, str | Path):
        if broadcast or n == 1:
            return [value] * n
        raise ValueError(
            f"one {what} path for {n} recordings: give one per recording "
            "(None for those labelled beside their file)"
        )
    value = list(value)
    if len(value) != n:
        raise ValueError(f"{what} must give one entry per recording ({n}); got {len(value)}")
    return value


def _skeleton_for(path: Path, asf, skeletons: list[Path]) -> Path:
    """The ASF of an AMC file: ``asf``, else the one given among the files, else beside it."""
    if asf is not None:
        return Path(asf)
    if len(skeletons) == 1:
        return skeletons[0]
    if len(skeletons) > 1:
        raise ValueError(f"{path}: several ASF files given {skeletons}; name one with asf=")
    subject = path.stem.split("_")[0]
    beside = path.with_name(subject + ".asf")  # CMU: 86_01.amc beside 86.asf
    if beside.is_file():
        return beside
    found = sorted(path.parent.glob("*.asf"))
    if len(found) == 1:
        return found[0]
    raise ValueError(
        f"{path}: an AMC file needs its ASF skeleton: none found ({beside.name} or a single "
        ".asf beside it); give it among the files or with asf= (--asf)"
    )


def _read(path: Path, fmt: str, opts: dict, skeleton) -> tuple[np.ndarray, list[str], float]:
    markers, joints, positions, rate = (opts[k] for k in ("markers", "joints", "positions", "rate"))
    if fmt != "c3d" and markers is not None:
        raise ValueError(f"{path}: markers choose C3D markers; for a {fmt.upper()} use joints")
    if fmt == "c3d" and (joints is not None or positions):
        raise ValueError(f"{path}: a C3D file has markers, not joints: use markers (positions)")
    if fmt == "amc" and positions:
        raise ValueError(f"{path}: positions are read from BVH files only; AMC gives joint angles")
    if fmt == "c3d":
        data, columns, dt = read_c3d(path, markers)
    elif fmt == "bvh":
        data, columns, dt = read_bvh(path, joints, positions, opts["angle_units"])
    else:
        return read_amc(path, skeleton, joints, rate, opts["angle_units"])
    if rate is not None and abs(rate * dt - 1.0) > _RATE_RTOL:
        raise ValueError(
            f"{path}: rate {rate:g} Hz was given but the file records {1.0 / dt:.6g} Hz; "
            "rate is only for AMC files, which do not store it"
        )
    return data, columns, dt


def _space(fmt: str, positions: bool) -> str:
    return "cartesian" if fmt == "c3d" or positions else "joint"


def import_files(
    paths,
    out,
    markers=None,
    joints=None,
    positions: bool = False,
    nan: str = "raise",
    max_gap_s: float | None = None,
    rate: float | None = None,
    labels=None,
    group=None,
    *,
    label_units: str = "samples",
    angle_units: str | None = None,
    asf=None,
    overwrite: bool = False,
) -> Path:
    """Import motion-capture files into one labelled-recordings folder.

    Parameters
    ----------
    paths : path or list of paths
        ``.c3d``, ``.bvh`` or ``.amc`` files, one recording each, named by
        the file's stem (stems must differ). ``.asf`` files among them are
        skeletons for the AMC files, not recordings.
    out : str or Path
        The folder to write (see :func:`probseg.recordings.save_recordings`).
    markers : list of str, optional
        C3D markers (default all): columns ``NAME_x, NAME_y, NAME_z``.
    joints : list of str, optional
        BVH joints or AMC bones (default all): their channels / dof
        (``JOINT_Zrotation``, ``BONE_rx``) or, with ``positions``, positions.
    positions : bool
        BVH: joint positions by forward kinematics instead of channels.
    nan : {"raise", "interpolate"}
        What to do with missing samples (:mod:`probseg.gaps`): refuse them
        (default; the error names the file, column and gap) or fill gaps
        up to ``max_gap_s`` seconds (default
        :data:`probseg.gaps.DEFAULT_MAX_GAP_S`) and refuse longer ones.
    max_gap_s : float, optional
        Longest gap filled by ``nan="interpolate"``.
    rate : float, optional
        Frames per second of AMC files (default 120, the CMU rate). For C3D
        and BVH files, which store their rate, a given rate must agree.
    labels : path or list of (path or None), optional
        The label file of each recording (CSV or JSON, see
        :mod:`probseg.mocap.labels`); None (also per entry) looks beside the
        file for ``NAME.segments.csv`` / ``NAME.segments.json``.
    group : str or list of str, optional
        Cross-validation group of every recording, or one per recording.
    label_units : {"samples", "seconds"}
        Units of the label times.
    angle_units : {None, "deg", "rad"}
        Rotations as stored (None) or converted (BVH stores degrees).
    asf : path, optional
        The ASF skeleton of the AMC files (else the one among ``paths``,
        else ``SUBJECT.asf`` or a single ``.asf`` beside each AMC file).
    overwrite : bool
        Write into a folder that already holds a ``meta.json``.

    Returns
    -------
    Path
        The folder. Its ``meta.json`` records the format, the files, the
        units and the NaN policy under ``"import"``, and the number of
        filled samples per recording.

    Raises
    ------
    FileNotFoundError
        A file does not exist.
    ValueError
        An unsupported file, a reader's error (unknown marker or joint,
        corrupt or truncated file), a refused gap, missing or bad labels,
        or files that disagree on their columns or rate; every message
        names the file.
    """
    policy = NanPolicy(nan, None, max_gap_s)
    if nan == "raise" and max_gap_s is not None:
        raise ValueError("max_gap_s bounds the gaps that nan='interpolate' fills; set nan too")
    paths = [Path(paths)] if isinstance(paths, str | Path) else [Path(p) for p in paths]
    if not paths:
        raise ValueError("import_files needs at least one file")
    for p in paths:
        if not p.exists():
            raise FileNotFoundError(f"{p}: file does not exist")
        if p.is_dir():
            raise ValueError(f"{p}: is a folder; give the motion-capture files themselves")
    skeletons = [p for p in paths if p.suffix.lower() == ".asf"]
    files = [p for p in paths if p.suffix.lower() != ".asf"]
    if not files:
        raise ValueError("no recordings among the files: only ASF skeletons were given")
    for p in files:
        if p.suffix.lower() not in FORMATS:
            raise ValueError(
                f"{p}: unsupported file type {p.suffix!r}; probseg imports "
                f"{sorted(FORMATS)} (and .asf skeletons for .amc files)"
            )
    stems: dict[str, Path] = {}
    for p in files:
        if p.stem in stems:
            raise ValueError(f"{p} and {stems[p.stem]} would both be recording {p.stem!r}")
        stems[p.stem] = p
    label_paths = _per_file(labels, len(files), "labels", broadcast=False)
    groups = _per_file(group, len(files), "group", broadcast=True)
    opts = {
        "markers": chosen_names(markers, "markers"),
        "joints": chosen_names(joints, "joints"),
        "positions": bool(positions),
        "rate": rate,
        "angle_units": angle_units,
    }
    parsed_asf: dict[Path, object] = {}

    recordings, ref, units, filled, label_files = [], None, set(), {}, {}
    for p, lab, grp in zip(files, label_paths, groups, strict=True):
        fmt = FORMATS[p.suffix.lower()]
        skeleton = None
        if fmt == "amc":
            asf_path = _skeleton_for(p, asf, skeletons)
            if asf_path not in parsed_asf:
                parsed_asf[asf_path] = parse_asf(asf_path)
            skeleton = parsed_asf[asf_path]
        data, columns, dt = _read(p, fmt, opts, skeleton)
        space = _space(fmt, positions)
        if ref is None:
            ref = (p, columns, dt, space)
        else:
            _check_same(p, columns, dt, space, ref)
        n_missing = int(np.count_nonzero(~np.isfinite(data)))
        data = policy.apply(data, dt=dt, name=str(p), columns=columns)
        filled[p.stem] = n_missing
        if fmt == "c3d":
            units.add(c3d_info(p)["units"] or "unknown")
        lab_path = Path(lab) if lab is not None else find_labels(p)
        if lab_path is None:
            raise ValueError(
                f"{p}: no labels: expected {' or '.join(p.stem + s for s in LABEL_SUFFIXES)} "
                "beside it, or a label file given for it (labels=, --labels). A "
                "labelled-recordings folder needs the segments of every recording"
            )
        segments = read_labels(lab_path, data.shape[0], dt, label_units)
        label_files[p.stem] = str(lab_path)
        recordings.append(Recording(p.stem, data, segments, dt, grp))

    first, columns, dt, space = ref
    fmt = FORMATS[first.suffix.lower()]
    meta = {
        "format": fmt,
        "files": [str(p) for p in files],
        "labels": label_files,
        "nan": policy.to_json(),
        "filled_samples": filled,
    }
    if fmt == "c3d":
        meta["units"] = sorted(units)
    elif not positions:
        meta["angle_units"] = angle_units or "as stored"
    if fmt == "amc":
        meta["skeletons"] = sorted(str(s) for s in parsed_asf)
        meta["rate"] = 1.0 / dt
    rs = RecordingSet(
        recordings,
        dt,
        space,
        columns,
        source=f"probseg import of {len(files)} {fmt.upper()} file(s)",
        extra={"import": meta},
    )
    return save_recordings(out, rs, overwrite=overwrite)


def _check_same(path: Path, columns, dt, space, ref) -> None:
    first, ref_columns, ref_dt, ref_space = ref
    if columns != ref_columns:
        k = next(
            (i for i, (a, b) in enumerate(zip(columns, ref_columns, strict=False)) if a != b),
            min(len(columns), len(ref_columns)),
        )
        raise ValueError(
            f"{path}: its columns differ from those of {first} ({len(columns)} vs "
            f"{len(ref_columns)}; first difference at column {k}: "
            f"{columns[k] if k < len(columns) else None!r} vs "
            f"{ref_columns[k] if k < len(ref_columns) else None!r}); every recording of a "
            "folder has the same columns (choose them with markers/joints)"
        )
    if not math.isclose(dt, ref_dt, rel_tol=1e-9):
        raise ValueError(
            f"{path}: recorded at {1.0 / dt:.6g} Hz but {first} at {1.0 / ref_dt:.6g} Hz; "
            "import files of one rate into one folder"
        )
    if space != ref_space:
        raise ValueError(f"{path}: gives {space} data, {first} {ref_space} data")
