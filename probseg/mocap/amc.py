"""CMU motion capture: ASF skeletons and AMC motions, read into joint angles.

An ASF file describes a skeleton::

    :units
      mass 1.0  length 0.45  angle deg      (one per line in the file)
    :root
      order TX TY TZ RX RY RZ
      axis XYZ
    :bonedata
      begin
        id 1
        name lfemur
        direction 0.34 -0.94 0
        length 7.17
        axis 0 0 20 XYZ
        dof rx ry rz
        limits (-160.0 20.0) (-70.0 70.0) (-60.0 70.0)
      end
    :hierarchy
      begin
        root lfemur
      end

and an AMC file, one block per frame, the values of every bone with degrees
of freedom in the order of its ``dof`` line (the root's in ``order``)::

    :FULLY-SPECIFIED
    :DEGREES
    1
    root 9.37 17.87 -17.32 -2.02 -7.60 -3.23
    lfemur -20.1 3.5 7.0

:func:`read_amc` returns the values of chosen bones, columns ``BONE_DOF``
(``lfemur_rx``, ``root_tx``, ...). Angles are in the unit of the AMC header
(``:DEGREES``/``:RADIANS``), else of the ASF's ``angle`` unit (degrees when
the ASF has none), optionally converted; translations stay in the ASF's
length unit. AMC files do not store their frame rate: ``rate`` gives it,
120 Hz by default, the rate of the CMU database.
"""

from __future__ import annotations

import math
import numbers
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .names import chosen_names

__all__ = ["ASFBone", "ASFSkeleton", "parse_asf", "parse_amc", "read_amc", "CMU_RATE"]

#: frames per second of the CMU motion-capture database (AMC files do not say)
CMU_RATE = 120.0
_DOFS = ("rx", "ry", "rz", "tx", "ty", "tz", "l")
_LIMIT = re.compile(r"\(\s*([^\s()]+)\s+([^\s()]+)\s*\)")


@dataclass
class ASFBone:
    """One bone of an ASF skeleton (``dof`` in lower case, ``limits`` one per dof)."""

    name: str
    id: int | None = None
    direction: np.ndarray = field(default_factory=lambda: np.zeros(3))
    length: float = 0.0
    axis: np.ndarray = field(default_factory=lambda: np.zeros(3))
    axis_order: str = "XYZ"
    dof: list[str] = field(default_factory=list)
    limits: list[tuple[float, float]] = field(default_factory=list)


@dataclass
class ASFSkeleton:
    """A parsed ASF file.

    ``bones`` holds ``"root"`` first (its ``dof`` from ``:root order``), then
    the bones of ``:bonedata`` in the file's order; ``units`` the ``mass`` and
    ``length`` factors and the ``angle`` unit (``"deg"`` or ``"rad"``);
    ``parents`` the parent of every bone but the root.
    """

    bones: dict[str, ASFBone]
    units: dict
    parents: dict[str, str]
    name: str = ""
    path: Path | None = None


def _lines(path: Path, kind: str) -> list[tuple[int, str]]:
    if not path.exists():
        raise FileNotFoundError(f"{path}: {kind} file does not exist")
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError:  # Windows-era files
        text = path.read_text(encoding="latin-1")
    return [
        (no, line.strip())
        for no, line in enumerate(text.splitlines(), 1)
        if line.strip() and not line.lstrip().startswith("#")
    ]


def _floats(path: Path, no: int, parts: list[str], n: int, what: str) -> np.ndarray:
    if len(parts) < n:
        raise ValueError(f"{path}: line {no}: {what} needs {n} numbers; got {parts}")
    try:
        return np.array([float(v) for v in parts[:n]])
    except ValueError:
        raise ValueError(f"{path}: line {no}: {what} must be numbers; got {parts[:n]}") from None


def _parse_bone(path: Path, block: list[tuple[int, str]]) -> ASFBone:
    bone = ASFBone("")
    limit_text, limit_line = None, None
    for no, line in block:
        key, *rest = line.split()
        key = key.lower()
        if limit_text is not None and key.startswith("("):
            limit_text += " " + line
            continue
        if key == "id":
            bone.id = int(_floats(path, no, rest, 1, "id")[0])
        elif key == "name":
            if len(rest) != 1:
                raise ValueError(f"{path}: line {no}: a bone name is one word; got {rest}")
            bone.name = rest[0]
        elif key == "direction":
            bone.direction = _floats(path, no, rest, 3, "direction")
        elif key == "length":
            bone.length = float(_floats(path, no, rest, 1, "length")[0])
        elif key == "axis":
            bone.axis = _floats(path, no, rest, 3, "axis")
            bone.axis_order = rest[3].upper() if len(rest) > 3 else "XYZ"
        elif key == "dof":
            bad = [d for d in rest if d.lower() not in _DOFS]
            if bad or not rest:
                raise ValueError(f"{path}: line {no}: unknown dof {bad or rest} (known: {_DOFS})")
            bone.dof = [d.lower() for d in rest]
        elif key == "limits":
            limit_text, limit_line = " ".join(rest), no
        elif key not in ("bodymass", "cofmass"):  # optional fields probseg does not use
            raise ValueError(f"{path}: line {no}: unknown bone field {key!r}")
    if not bone.name:
        raise ValueError(f"{path}: line {block[0][0] - 1}: a bone without a name")
    if limit_text is not None:
        pairs = _LIMIT.findall(limit_text)
        if len(pairs) != len(bone.dof):
            raise ValueError(
                f"{path}: line {limit_line}: bone {bone.name!r} has {len(bone.dof)} dof but "
                f"{len(pairs)} limits"
            )
        try:
            bone.limits = [(float(a), float(b)) for a, b in pairs]
        except ValueError:
            raise ValueError(f"{path}: line {limit_line}: limits must be numbers") from None
    return bone


def parse_asf(path) -> ASFSkeleton:
    """Parse an ASF skeleton (units, root, bonedata with dof and limits, hierarchy).

    Raises
    ------
    FileNotFoundError
        The file does not exist.
    ValueError
        A malformed file; the message names the file and the line.
    """
    path = Path(path)
    lines = _lines(path, "ASF")
    sections: dict[str, list[tuple[int, str]]] = {}
    current = None
    for no, line in lines:
        if line.startswith(":"):
            head, *rest = line.split(None, 1)
            current = head[1:].lower()
            sections[current] = [(no, rest[0])] if rest else []
        elif current is None:
            raise ValueError(f"{path}: line {no}: text before the first ':section' (not an ASF)")
        else:
            sections[current].append((no, line))
    for need in ("root", "bonedata", "hierarchy"):
        if need not in sections:
            raise ValueError(f"{path}: not an ASF skeleton, or truncated: no :{need} section")
    units = {"mass": 1.0, "length": 1.0, "angle": "deg"}
    for no, line in sections.get("units", []):
        key, *rest = line.split()
        if key.lower() == "angle":
            unit = rest[0].lower() if rest else ""
            if unit not in ("deg", "rad"):
                raise ValueError(f"{path}: line {no}: angle unit must be deg or rad; got {rest}")
            units["angle"] = unit
        elif key.lower() in ("mass", "length"):
            units[key.lower()] = float(_floats(path, no, rest, 1, key)[0])
    root = ASFBone("root")
    for no, line in sections["root"]:
        key, *rest = line.split()
        key = key.lower()
        if key == "order":
            bad = [d for d in rest if d.lower() not in _DOFS[:6]]
            if bad:
                raise ValueError(f"{path}: line {no}: unknown root order {bad}")
            root.dof = [d.lower() for d in rest]
        elif key == "axis":  # position and orientation are not needed for angles
            root.axis_order = rest[0].upper() if rest else "XYZ"
    bones = {"root": root}
    block = None
    for no, line in sections["bonedata"]:
        word = line.split()[0].lower()
        if word == "begin":
            if block is not None:
                raise ValueError(f"{path}: line {no}: 'begin' inside a bone (missing 'end')")
            block = []
        elif word == "end":
            if not block:
                raise ValueError(f"{path}: line {no}: 'end' without a bone")
            bone = _parse_bone(path, block)
            if bone.name in bones:
                raise ValueError(f"{path}: line {no}: bone {bone.name!r} is defined twice")
            bones[bone.name] = bone
            block = None
        elif block is None:
            raise ValueError(f"{path}: line {no}: bone data outside 'begin' ... 'end'")
        else:
            block.append((no, line))
    if block is not None:
        raise ValueError(f"{path}: the last bone has no 'end' (truncated file?)")
    parents: dict[str, str] = {}
    body = [(no, ln) for no, ln in sections["hierarchy"] if ln.lower() not in ("begin", "end")]
    if sections["hierarchy"] and sections["hierarchy"][-1][1].lower() != "end":
        raise ValueError(f"{path}: the :hierarchy section has no 'end' (truncated file?)")
    for no, line in body:
        parent, *children = line.split()
        for name in [parent, *children]:
            if name not in bones:
                raise ValueError(f"{path}: line {no}: the hierarchy names an unknown bone {name!r}")
        for child in children:
            if child in parents or child == "root":
                raise ValueError(f"{path}: line {no}: bone {child!r} has a second parent")
            parents[child] = parent
    orphans = [b for b in bones if b != "root" and b not in parents]
    if orphans:
        raise ValueError(f"{path}: bones without a parent in :hierarchy: {orphans}")
    name = sections["name"][0][1] if sections.get("name") else ""
    return ASFSkeleton(bones, units, parents, name, path)


def parse_amc(path, skeleton: ASFSkeleton) -> tuple[np.ndarray, dict[str, np.ndarray], str]:
    """Parse an AMC motion against its skeleton.

    Returns
    -------
    frames : ndarray of int, shape (F,)
        The frame numbers of the file (consecutive).
    values : dict of str to ndarray, shape (F, n_dof)
        Per bone that the frames list, its values in ``dof`` order.
    angle : {"deg", "rad"}
        The unit of the angles (the AMC header's, else the ASF's).

    Raises
    ------
    ValueError
        An unknown bone, a wrong number of values, a frame that lacks a bone
        of the first frame, non-consecutive frame numbers, or a truncated
        last frame; the message names the file and the line or frame.
    """
    path = Path(path)
    lines = _lines(path, "AMC")
    angle = skeleton.units["angle"]
    frames: list[int] = []
    rows: list[dict[str, list[float]]] = []
    for no, line in lines:
        if line.startswith(":"):
            flag = line[1:].split()[0].upper() if line[1:].split() else ""
            if frames:
                raise ValueError(f"{path}: line {no}: header line {line!r} after the frames")
            if flag in ("DEGREES", "RADIANS"):
                angle = "deg" if flag == "DEGREES" else "rad"
            continue
        parts = line.split()
        if len(parts) == 1 and parts[0].lstrip("-").isdigit():
            k = int(parts[0])
            if frames and k != frames[-1] + 1:
                raise ValueError(
                    f"{path}: line {no}: frame {k} follows frame {frames[-1]} "
                    "(frame numbers must be consecutive)"
                )
            frames.append(k)
            rows.append({})
            continue
        if not frames:
            raise ValueError(f"{path}: line {no}: bone values before the first frame number")
        name, values = parts[0], parts[1:]
        if name not in skeleton.bones:
            raise ValueError(
                f"{path}: line {no}: bone {name!r} is not in the skeleton {skeleton.path}"
            )
        dof = skeleton.bones[name].dof
        if len(values) != len(dof):
            raise ValueError(
                f"{path}: line {no} (frame {frames[-1]}): bone {name!r} has {len(values)} "
                f"value(s), its dof {dof} need {len(dof)}"
            )
        if name in rows[-1]:
            raise ValueError(f"{path}: line {no}: bone {name!r} twice in frame {frames[-1]}")
        rows[-1][name] = _floats(path, no, values, len(dof), f"bone {name!r}").tolist()
    if not frames:
        raise ValueError(f"{path}: no frames (not an AMC file, or empty)")
    names = list(rows[0])
    for k, row in enumerate(rows):
        missing = [b for b in names if b not in row]
        extra = [b for b in row if b not in names]
        if missing or extra:
            last = " (the last frame: truncated file?)" if k == len(rows) - 1 else ""
            raise ValueError(
                f"{path}: frame {frames[k]}{last} lists bones {list(row)}, the first frame "
                f"{names}; missing {missing}, extra {extra}"
            )
    shape = {b: (len(rows), len(skeleton.bones[b].dof)) for b in names}
    values = {b: np.array([row[b] for row in rows], float).reshape(shape[b]) for b in names}
    return np.array(frames, dtype=np.int64), values, angle


def read_amc(
    path, asf, joints=None, rate: float | None = None, angle_units: str | None = None
) -> tuple[np.ndarray, list[str], float]:
    """Read the joint angles of chosen bones from an AMC file.

    Parameters
    ----------
    path : str or Path
        The AMC motion.
    asf : str, Path or ASFSkeleton
        Its skeleton.
    joints : list of str, optional
        Bones to read (``"root"`` included), in this order. Default: every
        bone the motion lists, in the skeleton's order.
    rate : float, optional
        Frames per second; default :data:`CMU_RATE` (120 Hz), the CMU
        database's (AMC files do not store it).
    angle_units : {None, "deg", "rad"}
        None: the file's unit; otherwise the rotations are converted to it.

    Returns
    -------
    data : ndarray of float64, shape (n_frames, D)
    columns : list of str
        ``BONE_DOF`` per dof of every chosen bone (``lfemur_rx``, ``root_tx``).
    dt : float
        ``1 / rate``.

    Raises
    ------
    ValueError
        A malformed ASF or AMC file, an unknown bone, a bone without degrees
        of freedom or one the motion does not list (naming the file and bone).
    """
    if angle_units not in (None, "deg", "rad"):
        raise ValueError(f"angle_units must be None, 'deg' or 'rad'; got {angle_units!r}")
    rate = CMU_RATE if rate is None else rate
    if isinstance(rate, bool) or not isinstance(rate, numbers.Real) or not rate > 0:
        raise ValueError(f"rate must be a positive number of frames per second; got {rate!r}")
    if not math.isfinite(rate):
        raise ValueError(f"rate must be finite; got {rate!r}")
    skeleton = asf if isinstance(asf, ASFSkeleton) else parse_asf(asf)
    _frames, values, unit = parse_amc(path, skeleton)
    if joints is None:
        chosen = [b for b in skeleton.bones if b in values]
    else:
        chosen = chosen_names(joints, "joints", "bone")
        for b in chosen:
            if b not in skeleton.bones:
                raise ValueError(
                    f"{path}: no bone {b!r} in the skeleton {skeleton.path}; it has "
                    f"{[n for n in skeleton.bones if skeleton.bones[n].dof]} (with dof)"
                )
            if not skeleton.bones[b].dof:
                raise ValueError(f"{path}: bone {b!r} has no degrees of freedom in {skeleton.path}")
            if b not in values:
                raise ValueError(f"{path}: the motion lists no values for bone {b!r}")
    columns = [f"{b}_{d}" for b in chosen for d in skeleton.bones[b].dof]
    data = np.concatenate([values[b] for b in chosen], axis=1)
    if angle_units is not None and angle_units != unit:
        rot = [k for k, c in enumerate(columns) if c.rsplit("_", 1)[1].startswith("r")]
        convert = np.deg2rad if angle_units == "rad" else np.rad2deg
        data[:, rot] = convert(data[:, rot])
    return data, columns, 1.0 / float(rate)
