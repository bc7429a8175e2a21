"""The :class:`Kinematics` interface, :class:`IdentityKinematics` and spec strings.

:func:`load_kinematics` turns a spec string (``Kinematics.spec``) back into an
equal object (see the package docstring for the grammar). Robot specs are
built by the class that :func:`register_robot_kinematics` names
(:class:`~probseg.kinematics.pinocchio_model.PinocchioKinematics`, registered
when the package is imported), so that this module does not depend on the
Pinocchio one.
"""

from __future__ import annotations

import abc
import os

import numpy as np

from probseg._validation import check_finite

__all__ = [
    "Kinematics",
    "IdentityKinematics",
    "load_kinematics",
    "register_robot_kinematics",
    "check_configuration",
    "as_float_array",
]


def as_float_array(v, name: str, shape: str) -> np.ndarray:
    """``v`` as a float64 array; else a ValueError naming ``name`` and ``shape`` (text)."""
    try:
        return np.asarray(v, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a numeric array of shape {shape}: {exc}") from None


class Kinematics(abc.ABC):
    """Map joint configurations to Cartesian positions of one frame.

    Attributes
    ----------
    name : str
        ``"panda"``, ``"identity"``, a robot name or the URDF path.
    spec : str
        String that :func:`load_kinematics` turns back into an equal object.
    frame : str or None
        Name of the frame whose path ``forward`` returns (None for identity).
    n_joints : int
        Number of input DoFs (columns of ``q``).
    joint_names : list of str
        Names of the input DoFs, in column order.
    """

    name: str
    spec: str
    frame: str | None
    n_joints: int
    joint_names: list[str]

    @abc.abstractmethod
    def forward(self, q, orientation: bool = False):
        """Forward kinematics over a batch.

        Parameters
        ----------
        q : array-like, shape (N, n_joints)
            Joint configurations, one per row.
        orientation : bool
            Also return the frame's rotation matrices.

        Returns
        -------
        pos : ndarray, shape (N, 3), float64
            Frame positions in the world frame.
        rot : ndarray, shape (N, 3, 3), float64
            Frame rotations (world from frame); only with ``orientation=True``,
            as the second element of a tuple ``(pos, rot)``.
        """

    def _check_q(self, q, name: str = "q", check: bool = True) -> np.ndarray:
        arr = as_float_array(q, name, f"(N, {self.n_joints})")
        if arr.ndim != 2:
            raise ValueError(
                f"{name} must have shape (N, {self.n_joints}) (2 dimensions, one "
                f"configuration per row); got {arr.ndim} dimension(s) with shape {arr.shape}"
            )
        if arr.shape[1] != self.n_joints:
            raise ValueError(
                f"{name} must have {self.n_joints} columns, one per joint of "
                f"{self.name!r} ({', '.join(self.joint_names)}); got {arr.shape[1]}"
            )
        if check:
            check_finite(arr, name)
        return arr

    def __eq__(self, other) -> bool:
        return type(self) is type(other) and self.spec == other.spec

    def __hash__(self) -> int:
        return hash((type(self).__name__, self.spec))

    def __repr__(self) -> str:
        return f"{type(self).__name__}.from_spec({getattr(self, 'spec', '?')!r})"

    def __reduce__(self):
        # Rebuild from the spec (models and compiled programs are not pickled).
        return (load_kinematics, (self.spec,))

    @classmethod
    def from_spec(cls, spec: str) -> Kinematics:
        """``load_kinematics(spec)``, checked to give an instance of ``cls``."""
        k = load_kinematics(spec)
        if not isinstance(k, cls):
            raise ValueError(f"spec {spec!r} does not describe a {cls.__name__}")
        return k


def check_configuration(kin: Kinematics, q, name: str) -> np.ndarray:
    """One configuration of ``kin`` as a finite float64 array of shape ``(n_joints,)``."""
    arr = as_float_array(q, name, f"({kin.n_joints},)")
    if arr.shape != (kin.n_joints,):
        raise ValueError(
            f"{name} must have shape ({kin.n_joints},), one value per joint "
            f"({', '.join(kin.joint_names)}); got shape {arr.shape}"
        )
    check_finite(arr, name)
    return arr


class IdentityKinematics(Kinematics):
    """Kinematics of data recorded in Cartesian space: ``forward(q) == q``.

    Parameters
    ----------
    n_joints : int
        Number of DoFs ``D`` (default 3). ``joint_names`` are ``x, y, z`` for
        ``D <= 3``, else ``x0 ... x{D-1}``.
    """

    def __init__(self, n_joints: int = 3):
        if isinstance(n_joints, bool) or not isinstance(n_joints, int | np.integer):
            raise ValueError(f"n_joints must be a positive integer; got {n_joints!r}")
        if n_joints < 1:
            raise ValueError(f"n_joints must be a positive integer; got {n_joints}")
        self.n_joints = int(n_joints)
        self.name = "identity"
        self.frame = None
        self.spec = "identity" if self.n_joints == 3 else f"identity:{self.n_joints}"
        if self.n_joints <= 3:
            self.joint_names = list("xyz"[: self.n_joints])
        else:
            self.joint_names = [f"x{i}" for i in range(self.n_joints)]

    def forward(self, q, orientation: bool = False):
        """Return a float64 copy of ``q``.

        Parameters
        ----------
        q : array-like, shape (N, D)
        orientation : bool
            Also return identity rotations, shape (N, 3, 3).

        Returns
        -------
        pos : ndarray, shape (N, D)
        rot : ndarray, shape (N, 3, 3)
            Only with ``orientation=True`` (as ``(pos, rot)``).
        """
        arr = self._check_q(q).copy()
        if orientation:
            rot = np.broadcast_to(np.eye(3), (len(arr), 3, 3)).copy()
            return arr, rot
        return arr


# --------------------------------------------------------------------------- #
# Specs
# --------------------------------------------------------------------------- #
_robot_kinematics: type[Kinematics] | None = None


def register_robot_kinematics(cls: type[Kinematics]) -> type[Kinematics]:
    """Make :func:`load_kinematics` build robot specs as ``cls(robot=, frame=, q_fixed=)``.

    Used as a class decorator; the last class registered wins.
    """
    global _robot_kinematics
    _robot_kinematics = cls
    return cls


def load_kinematics(spec) -> Kinematics:
    """Build the kinematics that a spec string names.

    Parameters
    ----------
    spec : str, Kinematics or None
        ``"identity"`` / ``"identity:D"``, an example-robot-data name
        (``"panda"``, ``"ur5"``, ...), a URDF path, optionally followed by
        ``"#<frame>"`` and ``";q_fixed=v0,v1,..."`` (see the package docstring).
        None gives ``IdentityKinematics(3)`` (data without a robot are
        Cartesian). A :class:`Kinematics` is returned unchanged.

    Returns
    -------
    Kinematics
        An object whose ``spec`` reproduces it:
        ``load_kinematics(k.spec) == k``.

    Raises
    ------
    KeyError
        Unknown robot or frame name.
    ValueError
        Malformed spec.
    """
    if spec is None:
        return IdentityKinematics(3)
    if isinstance(spec, Kinematics):
        return spec
    if isinstance(spec, os.PathLike):
        spec = os.fspath(spec)
    if not isinstance(spec, str) or not spec.strip():
        raise ValueError(
            f"spec must be a non-empty string such as 'panda', 'ur5#tool0', 'identity:3' "
            f"or a .urdf path; got {spec!r}"
        )
    spec = spec.strip()
    if spec == "identity" or spec.startswith("identity:"):
        d = spec.partition(":")[2] or "3"
        if not d.isdigit() or int(d) < 1:
            raise ValueError(f"spec {spec!r}: 'identity:D' needs a positive integer D")
        return IdentityKinematics(int(d))
    body, _, opts = spec.partition(";")
    q_fixed = None
    if opts:
        key, _, val = opts.partition("=")
        if key.strip() != "q_fixed" or not val:
            raise ValueError(f"spec {spec!r}: the only option is ';q_fixed=v0,v1,...'")
        try:
            q_fixed = [float(v) for v in val.split(",")]
        except ValueError:
            raise ValueError(f"spec {spec!r}: q_fixed must be comma-separated numbers") from None
    robot, sep, frame = body.rpartition("#")
    if not sep:
        robot, frame = body, None
    if not robot:
        raise ValueError(f"spec {spec!r}: missing robot name before '#'")
    if _robot_kinematics is None:
        raise RuntimeError("no robot kinematics registered: import probseg.kinematics")
    return _robot_kinematics(robot=robot, frame=frame or None, q_fixed=q_fixed)
