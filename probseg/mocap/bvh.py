"""BVH (Biovision hierarchy) files: joint channels and forward kinematics.

A BVH file has two sections::

    HIERARCHY
    ROOT Hips
    { OFFSET 0 0 0
      CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
      JOINT Chest
      { OFFSET 0 10 0
        CHANNELS 3 Zrotation Xrotation Yrotation
        End Site { OFFSET 0 5 0 } } }
    MOTION
    Frames: 2
    Frame Time: 0.0083333
    0 0 0 0 0 0 0 0 0
    1 2 3 90 0 0 0 0 0

Every frame line holds the values of all channels, joint by joint in the
order of the hierarchy. Rotations are in degrees. :func:`read_bvh` returns
either the channels of chosen joints as stored (``JOINT_Zrotation``, ...,
rotations optionally in radians) or the 3-D positions of chosen joints through
the skeleton (:func:`joint_positions`).

Forward kinematics
------------------
A joint's local rotation is the product of its rotation channels in the order
of its ``CHANNELS`` line (``Zrotation Xrotation Yrotation`` gives
``R = Rz(z) @ Rx(x) @ Ry(y)``: rotations about the moving axes, as BVH
writers mean it); its local translation is its ``OFFSET`` plus its position
channels (normally only the root's). With the parent's global rotation
``Rp`` and position ``pp``: ``R = Rp @ R_local`` and ``p = pp + Rp @ t_local``.
An ``End Site`` is a point at its ``OFFSET`` in its parent's frame; it is
named ``PARENT_End`` and can be asked for among the positions.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .names import chosen_names

__all__ = ["BVHJoint", "BVH", "parse_bvh", "read_bvh", "joint_positions", "CHANNEL_NAMES"]

CHANNEL_NAMES = ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")
_CANON = {c.lower(): c for c in CHANNEL_NAMES}


@dataclass
class BVHJoint:
    """One joint (or end site) of a BVH skeleton.

    ``parent`` is the index of the parent in :attr:`BVH.joints` (-1 for the
    root), ``channels`` the canonical channel names (``"Zrotation"``) in the
    file's order, ``first_channel`` the column of the first one in
    :attr:`BVH.motion`; an ``end_site`` has no channels.
    """

    name: str
    parent: int
    offset: np.ndarray
    channels: list[str] = field(default_factory=list)
    first_channel: int = 0
    end_site: bool = False


@dataclass
class BVH:
    """A parsed BVH file: skeleton and motion.

    Attributes
    ----------
    joints : list of BVHJoint
        Parents before children (the file's order), end sites included.
    motion : ndarray of float64, shape (n_frames, n_channels)
    frame_time : float
        Seconds per frame.
    path : Path or None
    """

    joints: list[BVHJoint]
    motion: np.ndarray
    frame_time: float
    path: Path | None = None

    def index(self, name: str) -> int:
        for i, j in enumerate(self.joints):
            if j.name == name:
                return i
        where = self.path if self.path is not None else "BVH"
        names = [j.name for j in self.joints if not j.end_site]
        raise ValueError(f"{where}: no joint {name!r}; the skeleton has {names}")


class _Tokens:
    """Whitespace tokens of the hierarchy with their line numbers."""

    def __init__(self, lines: list[str], path: Path):
        self.items = [(tok, no) for no, line in lines for tok in line.split()]
        self.pos = 0
        self.path = path

    def error(self, what: str) -> ValueError:
        if self.pos < len(self.items):
            tok, no = self.items[self.pos]
            return ValueError(f"{self.path}: line {no}: {what} (found {tok!r})")
        return ValueError(f"{self.path}: {what}, but the hierarchy ends (truncated file?)")

    def next(self, what: str) -> str:
        if self.pos >= len(self.items):
            raise self.error(f"expected {what}")
        tok = self.items[self.pos][0]
        self.pos += 1
        return tok

    def peek(self) -> str | None:
        return self.items[self.pos][0] if self.pos < len(self.items) else None

    def expect(self, word: str) -> None:
        if self.peek() is None or self.peek().upper() != word.upper():
            raise self.error(f"expected {word!r}")
        self.pos += 1

    def number(self, what: str) -> float:
        tok = self.next(what)
        try:
            value = float(tok)
        except ValueError:
            self.pos -= 1
            raise self.error(f"expected a number for {what}") from None
        if not np.isfinite(value):
            self.pos -= 1
            raise self.error(f"{what} must be finite")
        return value


def _parse_joint(tok: _Tokens, name: str, parent: int, joints: list, n_channels: int) -> int:
    """Parse ``{ OFFSET ... CHANNELS ... children }``; returns the channel count so far."""
    tok.expect("{")
    tok.expect("OFFSET")
    offset = np.array([tok.number(f"the OFFSET of {name!r}") for _ in range(3)])
    joint = BVHJoint(name, parent, offset, [], n_channels)
    joints.append(joint)
    me = len(joints) - 1
    if tok.peek() is not None and tok.peek().upper() == "CHANNELS":
        tok.pos += 1
        count = tok.number(f"the channel count of {name!r}")
        if count != int(count) or count < 0 or count > 6:
            tok.pos -= 1
            raise tok.error(f"the channel count of {name!r} must be 0 to 6")
        for _ in range(int(count)):
            ch = tok.next(f"a channel name of {name!r}")
            if ch.lower() not in _CANON:
                tok.pos -= 1
                raise tok.error(f"unknown channel of {name!r} (known: {list(CHANNEL_NAMES)})")
            canon = _CANON[ch.lower()]
            if canon in joint.channels:
                tok.pos -= 1
                raise tok.error(f"channel {canon} of {name!r} is listed twice")
            joint.channels.append(canon)
        n_channels += len(joint.channels)
    while True:
        word = tok.peek()
        if word is None:
            raise tok.error(f"expected '}}' closing joint {name!r}")
        up = word.upper()
        if up == "}":
            tok.pos += 1
            return n_channels
        if up == "JOINT":
            tok.pos += 1
            child = tok.next("a joint name")
            n_channels = _parse_joint(tok, child, me, joints, n_channels)
        elif up == "END":
            tok.pos += 1
            tok.expect("Site")
            tok.expect("{")
            tok.expect("OFFSET")
            off = np.array([tok.number(f"the End Site OFFSET of {name!r}") for _ in range(3)])
            tok.expect("}")
            joints.append(BVHJoint(f"{name}_End", me, off, [], n_channels, end_site=True))
        else:
            raise tok.error(f"expected JOINT, End Site or '}}' inside joint {name!r}")


def _header_value(line: str, key: str, path: Path, no: int) -> str:
    head, _, value = line.partition(":")
    if head.strip().lower() != key.lower() or not value.strip():
        raise ValueError(f"{path}: line {no}: expected '{key}: VALUE', found {line.strip()!r}")
    return value.strip()


def parse_bvh(path) -> BVH:
    """Parse a BVH file (see the module docstring for the format).

    Raises
    ------
    FileNotFoundError
        The file does not exist.
    ValueError
        The file breaks the format: the message names the file and the line
        (a missing ``MOTION`` section, a bad channel, fewer frame lines than
        ``Frames:`` promises, a line with the wrong number of values, ...).
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: BVH file does not exist")
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not a BVH file (not text)") from None
    lines = [(no, line) for no, line in enumerate(text.splitlines(), 1) if line.strip()]
    if not lines or lines[0][1].strip().upper() != "HIERARCHY":
        raise ValueError(f"{path}: not a BVH file (it does not start with HIERARCHY)")
    motion_at = next((k for k, (_, ln) in enumerate(lines) if ln.strip().upper() == "MOTION"), None)
    if motion_at is None:
        raise ValueError(f"{path}: no MOTION section (truncated file?)")
    tok = _Tokens(lines[1:motion_at], path)
    tok.expect("ROOT")
    joints: list[BVHJoint] = []
    n_channels = _parse_joint(tok, tok.next("the root's name"), -1, joints, 0)
    if tok.peek() is not None:
        raise tok.error("expected MOTION after the root joint (one skeleton per file)")
    names = [j.name for j in joints]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f"{path}: joint names must be unique; repeated: {dup}")

    rest = lines[motion_at + 1 :]
    if len(rest) < 2:
        raise ValueError(f"{path}: the MOTION section lacks 'Frames:' and 'Frame Time:'")
    frames_s = _header_value(rest[0][1], "Frames", path, rest[0][0])
    time_s = _header_value(rest[1][1], "Frame Time", path, rest[1][0])
    try:
        n_frames = int(frames_s)
        frame_time = float(time_s)
    except ValueError:
        raise ValueError(
            f"{path}: lines {rest[0][0]}-{rest[1][0]}: Frames must be an integer and "
            f"Frame Time a number; found {frames_s!r}, {time_s!r}"
        ) from None
    if n_frames < 1:
        raise ValueError(f"{path}: line {rest[0][0]}: Frames must be at least 1; got {n_frames}")
    if not np.isfinite(frame_time) or frame_time <= 0:
        raise ValueError(f"{path}: line {rest[1][0]}: Frame Time must be positive; got {time_s}")
    body = rest[2:]
    if len(body) != n_frames:
        raise ValueError(
            f"{path}: 'Frames: {n_frames}' but the file holds {len(body)} frame line(s)"
            + (" (truncated file?)" if len(body) < n_frames else "")
        )
    motion = np.empty((n_frames, n_channels))
    for k, (no, line) in enumerate(body):
        parts = line.split()
        if len(parts) != n_channels:
            raise ValueError(
                f"{path}: line {no} (frame {k}): {len(parts)} values, the hierarchy has "
                f"{n_channels} channels"
            )
        try:
            motion[k] = [float(v) for v in parts]
        except ValueError:
            raise ValueError(f"{path}: line {no} (frame {k}): values must be numbers") from None
    return BVH(joints, motion, frame_time, path)


def _elementary(axis: str, angle: np.ndarray) -> np.ndarray:
    """Rotation matrices about one axis, shape (F, 3, 3); ``angle`` in radians."""
    c, s = np.cos(angle), np.sin(angle)
    out = np.zeros(angle.shape + (3, 3))
    i = "XYZ".index(axis)
    j, k = (i + 1) % 3, (i + 2) % 3
    out[:, i, i] = 1.0
    out[:, j, j] = c
    out[:, k, k] = c
    out[:, j, k] = -s
    out[:, k, j] = s
    return out


def joint_positions(bvh: BVH, names=None) -> tuple[np.ndarray, list[str]]:
    """Global 3-D positions of joints by forward kinematics.

    Parameters
    ----------
    bvh : BVH
    names : list of str, optional
        Joints (or end sites ``PARENT_End``); default every joint that is
        not an end site, in the file's order.

    Returns
    -------
    positions : ndarray, shape (n_frames, n_joints, 3)
        In the units of the file's offsets.
    names : list of str
    """
    if names is None:
        names = [j.name for j in bvh.joints if not j.end_site]
    want = [bvh.index(n) for n in names]
    n_frames = bvh.motion.shape[0]
    rot = [None] * len(bvh.joints)
    pos = [None] * len(bvh.joints)
    for i, joint in enumerate(bvh.joints):
        t = np.broadcast_to(joint.offset, (n_frames, 3)).copy()
        r = np.broadcast_to(np.eye(3), (n_frames, 3, 3)).copy()
        for c, ch in enumerate(joint.channels):
            values = bvh.motion[:, joint.first_channel + c]
            if ch.endswith("position"):
                t[:, "XYZ".index(ch[0])] += values
            else:
                r = r @ _elementary(ch[0], np.deg2rad(values))
        if joint.parent < 0:
            rot[i], pos[i] = r, t
        else:
            rp = rot[joint.parent]
            rot[i] = rp @ r
            pos[i] = pos[joint.parent] + np.einsum("fab,fb->fa", rp, t)
    return np.stack([pos[i] for i in want], axis=1), list(names)


def read_bvh(
    path, joints=None, positions: bool = False, angle_units: str | None = None
) -> tuple[np.ndarray, list[str], float]:
    """Read chosen joints of a BVH file as channels or as 3-D positions.

    Parameters
    ----------
    path : str or Path
    joints : list of str, optional
        Joints to read, in this order. Default: every joint with channels
        (``positions=False``) or every joint (``positions=True``).
    positions : bool
        False: the joints' channels as the file stores them, columns
        ``JOINT_CHANNEL`` (``Hips_Xposition``, ``Hips_Zrotation``, ...).
        True: global positions by forward kinematics, columns ``JOINT_x``,
        ``JOINT_y``, ``JOINT_z``.
    angle_units : {None, "deg", "rad"}
        Units of the rotation channels: None or ``"deg"`` as stored (BVH
        stores degrees), ``"rad"`` converted to radians. Only for channels.

    Returns
    -------
    data : ndarray of float64, shape (n_frames, D)
    columns : list of str
    dt : float
        The file's ``Frame Time``.

    Raises
    ------
    ValueError
        A malformed file (see :func:`parse_bvh`), an unknown joint or a
        joint without channels (naming the file and the joint).
    """
    if angle_units not in (None, "deg", "rad"):
        raise ValueError(f"angle_units must be None, 'deg' or 'rad'; got {angle_units!r}")
    joints = chosen_names(joints, "joints", "joint")
    bvh = parse_bvh(path)
    if positions:
        xyz, names = joint_positions(bvh, joints)
        columns = [f"{n}_{a}" for n in names for a in "xyz"]
        return xyz.reshape(xyz.shape[0], -1), columns, bvh.frame_time
    if joints is None:
        chosen = [j for j in bvh.joints if j.channels]
    else:
        chosen = [bvh.joints[bvh.index(n)] for n in joints]
        empty = [j.name for j in chosen if not j.channels]
        if empty:
            raise ValueError(
                f"{bvh.path}: joint(s) {empty} have no channels; read their positions "
                "(positions=True) or choose joints with channels"
            )
    cols, columns = [], []
    for j in chosen:
        for c, ch in enumerate(j.channels):
            cols.append(j.first_channel + c)
            columns.append(f"{j.name}_{ch}")
    data = bvh.motion[:, cols].copy()
    if angle_units == "rad":
        rot = [k for k, c in enumerate(columns) if c.endswith("rotation")]
        data[:, rot] = np.deg2rad(data[:, rot])
    return data, columns, bvh.frame_time
