"""Forward and inverse kinematics: joint space to the Cartesian path of one frame.

Two implementations share the :class:`Kinematics` interface:

* :class:`PinocchioKinematics` reads a Pinocchio model (an example-robot-data
  robot by name, the Franka Panda by default, or any URDF file) and maps
  joint configurations ``q`` of shape ``(N, n_joints)`` to positions ``(N, 3)``
  of one frame (and optionally its orientation, ``(N, 3, 3)``).
  ``forward`` is vectorised: at construction the kinematic chain to the frame
  is folded into constant rigid transforms between the moving joints (fixed
  joints, joints held at ``q_fixed`` and the constant rotations that turn
  every joint axis into ``z`` are folded in), and a straight-line numpy
  program over the batch is compiled from it, one ``(chunk,)`` array per
  scalar (structure of arrays), with multiplications by the constant zeros
  and ones of the model removed symbolically. The position is composed from
  the frame back to the base (rotating one vector per joint, not a matrix).
  ``forward_reference`` is the plain per-configuration Pinocchio loop that
  the fast path is tested against. ``inverse_batch`` solves the IK of many
  paths in lockstep, step by step, with poses and Jacobians of the whole
  batch from a vectorised product along the chain; ``inverse`` is the same
  solver on one path.
* :class:`IdentityKinematics` serves libraries recorded in Cartesian space:
  ``forward`` returns ``q`` unchanged.

:func:`load_kinematics` turns a spec string (``Kinematics.spec``) back into an
equal object; data sets record it and worker processes rebuild from it.

Modules: :mod:`~probseg.kinematics.base` (the interface, identity, specs),
:mod:`~probseg.kinematics.compiled` (the forward-kinematics program
compiler), :mod:`~probseg.kinematics.pinocchio_model`
(:class:`PinocchioKinematics`) and :mod:`~probseg.kinematics.inverse` (the
IK solver).

Spec strings
------------
``"identity"``, ``"identity:D"``
    :class:`IdentityKinematics` with ``D`` DoFs (default 3).
``"panda"``, ``"ur5"``, ... (any name of ``example_robot_data``)
    The robot with its default frame.
``"/path/to/robot.urdf"``
    A URDF file (the path is made absolute in ``spec``).
``"<robot>#<frame>"``
    Another frame, e.g. ``"panda#panda_hand"`` or ``"ur5#wrist_3_link"``.
``"<robot>[#<frame>];q_fixed=v0,v1,..."``
    A full Pinocchio configuration (``model.nq`` values) for the joints that
    are held fixed; written only when it differs from the model's neutral one.

Default frames
--------------
* A model with a ``panda_hand`` frame (the Panda): ``"panda_hand_tcp"``; when
  the model lacks it, a frame of that name is added
  :data:`PANDA_TCP_OFFSET` = 0.1034 m along ``panda_hand``'s ``z`` axis (the
  Franka hand's TCP). The two finger joints are never part of ``q``; they are
  held at ``q_fixed`` (default: closed, 0 m).
* A model with a ``tool0`` frame (the Universal Robots arms ur3, ur5, ur10 and
  variants): ``"tool0"``.
* Otherwise the model's last frame, if it is attached to a moving joint;
  else ``frame`` must be given.

Joint space
-----------
``q`` holds one value per 1-DoF joint (revolute, continuous, prismatic, about
any axis) on the chain from the base to the frame, in the model's order
(``joint_names``); joints off that chain do not move the frame and are not in
``q``. Multi-DoF joints on the chain (a free-flyer root, spherical joints) are
held at ``q_fixed``. Continuous (unbounded) joints take an angle in ``q`` and
get the limits ``[-2 pi, 2 pi]``.
"""

from .base import IdentityKinematics, Kinematics, load_kinematics
from .pinocchio_model import (
    DEFAULT_ROBOT,
    PANDA_HOME,
    PANDA_TCP_OFFSET,
    UR_HOME,
    PinocchioKinematics,
)

__all__ = [
    "Kinematics",
    "PinocchioKinematics",
    "IdentityKinematics",
    "load_kinematics",
    "DEFAULT_ROBOT",
    "PANDA_HOME",
    "PANDA_TCP_OFFSET",
    "UR_HOME",
]
