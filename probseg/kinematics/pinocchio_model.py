"""Kinematics of a Pinocchio model: forward kinematics, Jacobians, inverse kinematics.

:class:`PinocchioKinematics` reads a Pinocchio model (an example-robot-data
robot by name, the Franka Panda by default, or any URDF file) and maps joint
configurations ``q`` of shape ``(N, n_joints)`` to positions ``(N, 3)`` of one
frame (and optionally its orientation, ``(N, 3, 3)``). At construction the
kinematic chain to the frame is folded into constant rigid transforms between
the moving joints (fixed joints, joints held at ``q_fixed`` and the constant
rotations that turn every joint axis into ``z`` are folded in); ``forward``
runs the straight-line numpy program that :mod:`probseg.kinematics.compiled`
builds from them, ``forward_reference`` the plain per-configuration Pinocchio
loop that the fast path is tested against. The inverse kinematics
(:mod:`probseg.kinematics.inverse`) takes poses and Jacobians of a whole batch
from a vectorised product along the same chain.
"""

from __future__ import annotations

import math
import os
import threading

import numpy as np

from probseg._validation import check_finite

from . import inverse as ik
from .base import Kinematics, check_configuration, register_robot_kinematics
from .compiled import TRIG_MAX, BoundProgram, CompiledProgram, compile_forward

__all__ = [
    "PinocchioKinematics",
    "DEFAULT_ROBOT",
    "PANDA_HOME",
    "PANDA_TCP_OFFSET",
    "UR_HOME",
]

DEFAULT_ROBOT = "panda"
#: Comfortable default posture of the Panda's 7 arm joints (rad).
PANDA_HOME = (0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785)
#: Offset (m) of the Panda hand's TCP along the ``panda_hand`` frame's z axis.
PANDA_TCP_OFFSET = 0.1034
#: Default posture of the six UR joints (rad): elbow up, tool pointing down.
UR_HOME = (0.0, -math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, 0.0)

_PANDA_FINGERS = ("panda_finger_joint1", "panda_finger_joint2")
_UR_JOINTS = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)
_SNAP = 1e-14  # constants closer than this to 0 or +-1 are made exact
_CHUNK = 2048  # configurations per chunk of the vectorised forward kinematics
_MIN_BUCKET = 64


# --------------------------------------------------------------------------- #
# Pinocchio kinematics
# --------------------------------------------------------------------------- #
def _load_named_model(name: str):
    """Build the kinematic model of an example-robot-data robot (no meshes)."""
    import pinocchio as pin
    from example_robot_data.robots_loader import ROBOTS
    from example_robot_data.utils import RobotLoader, getModelPath

    if name not in ROBOTS:
        raise KeyError(
            f"unknown robot {name!r}; valid names are the example-robot-data robots "
            f"({', '.join(sorted(ROBOTS))}) or a path to a .urdf file"
        )
    cls = ROBOTS[name]
    plain = cls.urdf_filename and not cls.sdf_filename
    plain = plain and all(
        "__init__" not in vars(c) for c in cls.__mro__ if c not in (RobotLoader, object)
    )
    if plain:
        sub = os.path.join(cls.path, cls.urdf_subpath, cls.urdf_filename)
        path = os.path.join(getModelPath(sub), sub)
        if cls.free_flyer:
            return pin.buildModelFromUrdf(path, pin.JointModelFreeFlyer())
        return pin.buildModelFromUrdf(path)
    import example_robot_data

    return example_robot_data.load(name).model


def _axis_frame(u: np.ndarray) -> np.ndarray:
    """Rotation A with A @ e_z = u (exactly sparse for axis-aligned u)."""
    h = np.array([0.0, 1.0, 0.0]) if abs(u[0]) > 0.9 else np.array([1.0, 0.0, 0.0])
    b1 = h - (h @ u) * u
    b1 /= np.linalg.norm(b1)
    b2 = np.cross(u, b1)
    A = np.column_stack([b1, b2, u])
    A[np.abs(A) < _SNAP] = 0.0
    return A


def _snap(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=np.float64)
    a[np.abs(a) < _SNAP] = 0.0
    for s in (1.0, -1.0):
        a[np.abs(a - s) < _SNAP] = s
    return a


@register_robot_kinematics
class PinocchioKinematics(Kinematics):
    """Kinematics of a Pinocchio model: an example-robot-data robot or a URDF.

    Parameters
    ----------
    robot : str
        An example-robot-data name (``"panda"``, the default; ``"ur5"``, ...)
        or a path to a ``.urdf`` file.
    frame : str, optional
        Name of the frame whose path is computed. Default per robot: see the
        :mod:`probseg.kinematics` docstring (``"panda_hand_tcp"`` for the
        Panda, ``"tool0"`` for the UR arms, else the model's last frame if it
        moves).
    urdf : str, optional
        Path to a URDF file; overrides ``robot``.
    package_dirs : list of str, optional
        Accepted for symmetry with Pinocchio's loaders; only the kinematic
        tree is read (no meshes), so it is not needed.
    q_fixed : array-like, optional
        Configuration of the joints that are not in ``q`` (Panda fingers,
        multi-DoF joints): either a full Pinocchio configuration, shape
        ``(model.nq,)`` (entries of the joints in ``q`` are ignored), or the
        values of the held configuration entries only, in model order
        (``(2,)`` finger openings in metres for the Panda). Default: the
        model's neutral configuration (fingers closed).

    Attributes
    ----------
    model : pinocchio.Model
        The full model (with the TCP frame added if it had to be).
    frame_id : int
        Index of ``frame`` in ``model.frames``.
    lower, upper : ndarray, shape (n_joints,)
        Joint limits (rad or m).
    q_home : ndarray, shape (n_joints,)
        A comfortable default posture: :data:`PANDA_HOME` for the Panda,
        :data:`UR_HOME` for UR arms, else 0 (or the middle of the limits where
        0 lies outside them).
    q_fixed : ndarray, shape (model.nq,)
        Full configuration that holds the joints not in ``q``.
    """

    def __init__(self, robot="panda", frame=None, urdf=None, package_dirs=None, q_fixed=None):
        import pinocchio as pin

        self._pin = pin
        if urdf is None and isinstance(robot, str | os.PathLike):
            r = os.fspath(robot)
            if r.lower().endswith(".urdf") or os.path.sep in r:
                urdf = r
        if urdf is not None:
            path = os.path.abspath(os.fspath(urdf))
            if not os.path.isfile(path):
                raise FileNotFoundError(f"urdf: no URDF file at {path!r}")
            model = pin.buildModelFromUrdf(path)
            self.name = path
        else:
            if not isinstance(robot, str):
                raise ValueError(
                    f"robot must be a robot name or a path to a .urdf file; got {robot!r}"
                )
            model = _load_named_model(robot)
            self.name = robot
        self.package_dirs = package_dirs

        # ---- frame ---------------------------------------------------------- #
        names = [f.name for f in model.frames]
        default = self._default_frame(model, names)
        if frame is None:
            if default is None:
                raise ValueError(
                    f"frame: {self.name!r} has no default frame (its last frame is fixed "
                    f"to the base); give one of: {', '.join(names)}"
                )
            frame = default
        if not isinstance(frame, str):
            raise ValueError(f"frame must be a frame name (str); got {frame!r}")
        if frame == "panda_hand_tcp" and "panda_hand_tcp" not in names and "panda_hand" in names:
            hand = model.frames[model.getFrameId("panda_hand")]
            offset = pin.SE3(np.eye(3), np.array([0.0, 0.0, PANDA_TCP_OFFSET]))
            model.addFrame(
                pin.Frame(
                    "panda_hand_tcp",
                    hand.parentJoint,
                    model.getFrameId("panda_hand"),
                    hand.placement * offset,
                    pin.FrameType.OP_FRAME,
                )
            )
            names.append("panda_hand_tcp")
        if frame not in names:
            raise KeyError(
                f"unknown frame {frame!r} for robot {self.name!r}; valid frames: {', '.join(names)}"
            )
        self.model = model
        self.frame = frame
        self.frame_id = int(model.getFrameId(frame))

        # ---- chain and moving joints --------------------------------------- #
        chain = []
        j = int(model.frames[self.frame_id].parentJoint)
        while j > 0:
            chain.append(j)
            j = int(model.parents[j])
        chain.reverse()
        active = [
            j for j in chain if model.joints[j].nv == 1 and model.names[j] not in _PANDA_FINGERS
        ]
        if not active:
            raise ValueError(
                f"frame: {frame!r} of {self.name!r} is fixed to the base (it moves with "
                f"no 1-DoF joint); pick a frame further along the chain"
            )
        self._active = active
        self.n_joints = len(active)
        self.joint_names = [str(model.names[j]) for j in active]

        # ---- fixed configuration ------------------------------------------- #
        neutral = pin.neutral(model)
        active_q = np.zeros(model.nq, dtype=bool)
        for j in active:
            jm = model.joints[j]
            active_q[jm.idx_q : jm.idx_q + jm.nq] = True
        if q_fixed is None:
            qf = neutral.copy()
        else:
            arr = np.asarray(q_fixed, dtype=np.float64).ravel()
            check_finite(arr, "q_fixed")
            n_held = int((~active_q).sum())
            if arr.size == model.nq:
                qf = arr.copy()
            elif arr.size == n_held:
                qf = neutral.copy()
                qf[~active_q] = arr
            else:
                raise ValueError(
                    f"q_fixed must hold a full configuration ({model.nq} values) or the "
                    f"{n_held} held entries; got {arr.size}"
                )
        # Joints in q at their zero: angle 0 (cos 1, sin 0) or 0 m.
        for j in active:
            jm = model.joints[j]
            qf[jm.idx_q] = 1.0 if jm.nq == 2 else 0.0
            if jm.nq == 2:
                qf[jm.idx_q + 1] = 0.0
        self.q_fixed = qf
        self._q_fixed_is_neutral = bool(np.array_equal(qf[~active_q], neutral[~active_q]))

        # ---- limits and home posture --------------------------------------- #
        lo, hi, kinds, axes, idx_q, unbounded = [], [], [], [], [], []
        for j in active:
            jm = model.joints[j]
            kind, axis = self._classify(model, j)
            kinds.append(kind)
            axes.append(axis)
            idx_q.append(jm.idx_q)
            unbounded.append(jm.nq == 2)
            if jm.nq == 2:
                lo.append(-2 * math.pi)
                hi.append(2 * math.pi)
            else:
                lj = float(model.lowerPositionLimit[jm.idx_q])
                hj = float(model.upperPositionLimit[jm.idx_q])
                span = 2 * math.pi if kind == "revolute" else 1.0
                lo.append(lj if np.isfinite(lj) and lj > -1e10 else -span)
                hi.append(hj if np.isfinite(hj) and hj < 1e10 else span)
        self.lower = np.array(lo)
        self.upper = np.array(hi)
        self._kinds = kinds
        self._idx_q = np.array(idx_q, dtype=np.intp)
        self._unbounded = np.array(unbounded, dtype=bool)
        if tuple(self.joint_names) == tuple(f"panda_joint{i}" for i in range(1, 8)):
            home = np.array(PANDA_HOME)
        elif tuple(self.joint_names) == _UR_JOINTS:
            home = np.array(UR_HOME)
        else:
            home = np.zeros(self.n_joints)
            outside = (home < self.lower) | (home > self.upper)
            home[outside] = 0.5 * (self.lower + self.upper)[outside]
        self.q_home = np.clip(home, self.lower, self.upper)

        # ---- constant segments between joints ------------------------------ #
        data = model.createData()
        pin.forwardKinematics(model, data, qf)
        pin.updateFramePlacements(model, data)
        poses = [data.oMi[j] for j in active]
        rel = [poses[0]]
        rel += [poses[i - 1].actInv(poses[i]) for i in range(1, len(poses))]
        rel.append(poses[-1].actInv(data.oMf[self.frame_id]))
        A = [_axis_frame(u) for u in axes]
        segments = []
        for i, M in enumerate(rel):
            R = M.rotation.copy()
            p = M.translation.copy()
            if i > 0:  # left: A_{i-1}^T
                R = A[i - 1].T @ R
                p = A[i - 1].T @ p
            if i < len(A):  # right: A_i
                R = R @ A[i]
            segments.append((_snap(R), _snap(p)))
        self._segments = segments
        self._compiled: dict[bool, CompiledProgram] = {}
        self._local = threading.local()
        self._data = model.createData()
        self._reduced = None

        # ---- spec ------------------------------------------------------------ #
        spec = self.name
        if frame != default:
            spec += f"#{frame}"
        if not self._q_fixed_is_neutral:
            qs = neutral.copy()
            qs[~active_q] = qf[~active_q]
            spec += ";q_fixed=" + ",".join(repr(float(v)) for v in qs)
        self.spec = spec

    # ------------------------------------------------------------------ #
    @staticmethod
    def _default_frame(model, names):
        if "panda_hand" in names or "panda_hand_tcp" in names:
            return "panda_hand_tcp"
        if "tool0" in names:
            return "tool0"
        last = model.frames[len(model.frames) - 1]
        if int(last.parentJoint) > 0:
            return str(last.name)
        return None

    def _classify(self, model, j):
        """('revolute' | 'prismatic', unit axis in the joint frame), checked numerically."""
        pin = self._pin
        jm = model.joints[j]
        jd = jm.createData()
        q = pin.neutral(model)
        jm.calc(jd, q)
        S = np.asarray(jd.S).reshape(6)
        v, w = S[:3], S[3:]
        theta = 0.7
        if jm.nq == 2:
            q[jm.idx_q] = math.cos(theta)
            q[jm.idx_q + 1] = math.sin(theta)
        else:
            q[jm.idx_q] = theta
        jm.calc(jd, q)
        M = jd.M
        if np.linalg.norm(v) < 1e-12 and abs(np.linalg.norm(w) - 1) < 1e-12:
            kind, u = "revolute", w / np.linalg.norm(w)
            K = np.array([[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]])
            R = np.eye(3) + math.sin(theta) * K + (1 - math.cos(theta)) * K @ K
            ok = np.allclose(M.rotation, R, atol=1e-12) and np.allclose(
                M.translation, 0, atol=1e-12
            )
        elif np.linalg.norm(w) < 1e-12 and abs(np.linalg.norm(v) - 1) < 1e-12:
            kind, u = "prismatic", v / np.linalg.norm(v)
            ok = np.allclose(M.rotation, np.eye(3), atol=1e-12) and np.allclose(
                M.translation, theta * u, atol=1e-12
            )
        else:
            ok = False
        if not ok:
            raise ValueError(
                f"joint {model.names[j]!r} of type {jm.shortname()} is not supported "
                f"(only revolute and prismatic 1-DoF joints can be in q)"
            )
        u = _snap(u)
        return kind, u / np.linalg.norm(u)

    def _program(self, orientation: bool) -> CompiledProgram:
        comp = self._compiled.get(orientation)
        if comp is None:
            comp = compile_forward(self._segments, self._kinds, orientation)
            self._compiled[orientation] = comp
        return comp

    def _bound(self, orientation: bool, m: int) -> BoundProgram:
        cache = getattr(self._local, "cache", None)
        if cache is None:
            cache = self._local.cache = {}
        key = (orientation, m)
        b = cache.get(key)
        if b is None:
            b = cache[key] = self._program(orientation).bind(m)
        return b

    # ------------------------------------------------------------------ #
    def forward(self, q, orientation: bool = False):
        """Vectorised forward kinematics of ``frame``.

        Parameters
        ----------
        q : array-like, shape (N, n_joints)
            Joint configurations (rad, m), one per row; ``N`` may be 0.
        orientation : bool
            Also return rotation matrices.

        Returns
        -------
        pos : ndarray, shape (N, 3), float64
            Frame positions in the world frame (m).
        rot : ndarray, shape (N, 3, 3), float64
            World-from-frame rotations; only with ``orientation=True``, as the
            second element of ``(pos, rot)``.
        """
        q = self._check_q(q, check=False)
        N = len(q)
        table = True
        if N:
            # One pass for finiteness and range (NaN propagates through min/max).
            lo, hi = float(q.min()), float(q.max())
            if not (np.isfinite(lo) and np.isfinite(hi)):
                check_finite(q, "q")
            table = max(-lo, hi) < TRIG_MAX
        pos = np.empty((N, 3))
        rot = np.empty((N, 3, 3)) if orientation else None
        start = 0
        while start < N:
            n = min(_CHUNK, N - start)
            m = _CHUNK if n == _CHUNK else max(_MIN_BUCKET, 1 << (n - 1).bit_length())
            b = self._bound(orientation, m)
            stop = start + n
            cols = [pos[start:stop, i] for i in range(3)]
            if orientation:
                cols += [rot[start:stop, r, c] for r in range(3) for c in range(3)]
            b.run(q[start:stop], cols, table)
            start = stop
        if orientation:
            return pos, rot
        return pos

    def _full_config(self, q: np.ndarray) -> np.ndarray:
        """(N, n_joints) angles/positions -> (N, model.nq) Pinocchio configurations."""
        full = np.repeat(self.q_fixed[None, :], len(q), axis=0)
        bounded = ~self._unbounded
        full[:, self._idx_q[bounded]] = q[:, bounded]
        if self._unbounded.any():
            idx = self._idx_q[self._unbounded]
            full[:, idx] = np.cos(q[:, self._unbounded])
            full[:, idx + 1] = np.sin(q[:, self._unbounded])
        return full

    def forward_reference(self, q, orientation: bool = False):
        """Slow reference: one ``pinocchio.framesForwardKinematics`` per row.

        Parameters
        ----------
        q : array-like, shape (N, n_joints)
        orientation : bool
            Also return rotation matrices.

        Returns
        -------
        pos : ndarray, shape (N, 3)
        rot : ndarray, shape (N, 3, 3)
            Only with ``orientation=True`` (as ``(pos, rot)``).
        """
        pin = self._pin
        q = self._check_q(q)
        full = self._full_config(q)
        pos = np.empty((len(q), 3))
        rot = np.empty((len(q), 3, 3)) if orientation else None
        model, data, fid = self.model, self._data, self.frame_id
        for i in range(len(q)):
            pin.framesForwardKinematics(model, data, full[i])
            M = data.oMf[fid]
            pos[i] = M.translation
            if orientation:
                rot[i] = M.rotation
        if orientation:
            return pos, rot
        return pos

    # ------------------------------------------------------------------ #
    def _reduced_model(self):
        if self._reduced is None:
            pin = self._pin
            lock = [j for j in range(1, self.model.njoints) if j not in self._active]
            rmodel = pin.buildReducedModel(self.model, lock, self.q_fixed)
            rdata = rmodel.createData()
            fid = int(rmodel.getFrameId(self.frame))
            assert rmodel.nv == self.n_joints
            self._reduced = (rmodel, rdata, fid)
        return self._reduced

    def _reduced_config(self, q1d: np.ndarray) -> np.ndarray:
        if not self._unbounded.any():
            return q1d
        out = []
        for v, ub in zip(q1d, self._unbounded, strict=True):
            out.extend((math.cos(v), math.sin(v)) if ub else (v,))
        return np.array(out)

    def jacobian(self, q1d):
        """Frame Jacobian at one configuration (Pinocchio, LOCAL_WORLD_ALIGNED).

        Parameters
        ----------
        q1d : array-like, shape (n_joints,)

        Returns
        -------
        J : ndarray, shape (6, n_joints)
            Rows 0-2 map joint velocities to the frame origin's linear
            velocity, rows 3-5 to its angular velocity, both in world axes.
        """
        pin = self._pin
        q = check_configuration(self, q1d, "q1d")
        rmodel, rdata, fid = self._reduced_model()
        return np.array(
            pin.computeFrameJacobian(
                rmodel, rdata, self._reduced_config(q), fid, pin.LOCAL_WORLD_ALIGNED
            )
        )

    # ------------------------------------------------------------------ #
    # Poses and Jacobians of a batch; inverse kinematics
    # ------------------------------------------------------------------ #
    def _chain_consts(self):
        c = getattr(self, "_chain_arrays", None)
        if c is None:
            Rs = np.ascontiguousarray([R for R, _ in self._segments], dtype=np.float64)
            ps = np.ascontiguousarray([p for _, p in self._segments], dtype=np.float64)
            revolute = [k == "revolute" for k in self._kinds]
            c = self._chain_arrays = (Rs, ps, revolute)
        return c

    def _frames_batch(self, q: np.ndarray):
        """Frame pose and Jacobian over a batch by the chain product of the segments.

        ``q`` (k, n) -> position (k, 3), rotation (k, 3, 3) and the frame
        Jacobian (k, 6, n) in world axes (rows 0-2 linear velocity of the frame
        origin, rows 3-5 angular velocity, as :meth:`jacobian`): column ``i`` is
        ``z_i x (p - o_i)`` over ``z_i`` for a revolute joint with world axis
        ``z_i`` through ``o_i``, ``z_i`` over 0 for a prismatic one.
        """
        Rs, ps, revolute = self._chain_consts()
        k, n = q.shape
        cq = np.cos(q)
        sq = np.sin(q)
        origin = np.empty((k, n, 3))
        axis = np.empty((k, n, 3))
        R = np.empty((k, 3, 3))
        R[:] = Rs[0]
        p = np.empty((k, 3))
        p[:] = ps[0]
        R2 = R.reshape(3 * k, 3)
        for i in range(n):
            origin[:, i] = p
            axis[:, i] = R[:, :, 2]
            if revolute[i]:
                # R <- R Rz(q_i): columns 0 and 1 rotate.
                c = cq[:, i, None]
                s = sq[:, i, None]
                x0 = R[:, :, 0] * c
                x0 += R[:, :, 1] * s
                x1 = R[:, :, 1] * c
                x1 -= R[:, :, 0] * s
                R[:, :, 0] = x0
                R[:, :, 1] = x1
            else:
                p += R[:, :, 2] * q[:, i, None]
            p += (R2 @ ps[i + 1]).reshape(k, 3)
            R2 = R2 @ Rs[i + 1]
            R = R2.reshape(k, 3, 3)
        d = p[:, None, :] - origin
        J = np.empty((k, 6, n))
        ax, ay, az = axis[:, :, 0], axis[:, :, 1], axis[:, :, 2]
        dx, dy, dz = d[:, :, 0], d[:, :, 1], d[:, :, 2]
        np.subtract(ay * dz, az * dy, out=J[:, 0])
        np.subtract(az * dx, ax * dz, out=J[:, 1])
        np.subtract(ax * dy, ay * dx, out=J[:, 2])
        J[:, 3:] = axis.transpose(0, 2, 1)
        for i in range(n):
            if not revolute[i]:
                J[:, :3, i] = axis[:, i]
                J[:, 3:, i] = 0.0
        return p, R, J

    def inverse(
        self,
        x,
        q0=None,
        rotation=None,
        posture=None,
        posture_weight: float = 1e-3,
        damping: float = 1e-4,
        orientation_weight: float = 0.0,
        max_iter: int = 100,
        tol: float = 1e-6,
        strict: bool = True,
    ) -> np.ndarray:
        """Inverse kinematics of a Cartesian path, warm-started step to step.

        Every step solves ``FK(q_t) = x_t`` by damped least squares
        (Levenberg-Marquardt, damping ``damping + |e|^2``) on frame Jacobians
        (those of :meth:`jacobian`, computed by a product along the kinematic
        chain), starting from the previous step's solution (``q0`` for the
        first), so the joint path is continuous. A posture task pulls towards
        ``posture`` in the null space of the Cartesian task (exact projector, so
        it does not bias the Cartesian residual): per iteration the null-space
        step is ``posture_weight / (posture_weight + damping)`` of the
        remaining posture error, which is what a weighted posture term
        ``posture_weight * |q - posture|^2`` gives along null-space directions.
        Joint limits are enforced by clamping: a joint whose step would leave
        ``[lower, upper]`` stops at the limit and the step is solved again
        without it. One iteration moves no joint by more than 0.5 rad (or m)
        and pulls towards the posture by at most 0.2 rad. The first step also
        settles the posture task, so that a path that starts at rest starts at
        rest in joint space. This is :meth:`inverse_batch` on a batch of one
        path: the result is ``inverse_batch([x], ...)[0]``.

        Parameters
        ----------
        x : array-like, shape (T, 3)
            Path of the frame's origin (m).
        q0 : array-like, shape (n_joints,), optional
            Start configuration of the first step (default ``q_home``).
        rotation : array-like, shape (3, 3) or (T, 3, 3), optional
            Target orientation(s) of the frame; needs ``orientation_weight > 0``.
        posture : array-like, shape (n_joints,), optional
            Preferred posture (default ``q_home``).
        posture_weight : float
            Weight of the posture task (>= 0; 0 disables it).
        damping : float
            Base Levenberg-Marquardt damping (> 0).
        orientation_weight : float
            Metres per radian of orientation error in the residual; > 0 only
            with ``rotation``.
        max_iter : int
            Iterations per step.
        tol : float
            Convergence threshold on the residual norm
            ``sqrt(|e_pos|^2 + (orientation_weight |e_rot|)^2)`` (m).
        strict : bool
            If True (default), a step that does not converge raises
            ``ValueError`` naming the step and its residual. If False, a
            warning is issued once and the best configuration is kept.

        Returns
        -------
        q : ndarray, shape (T, n_joints)
            Joint path within the limits.
        """
        opts = ik.Options(posture_weight, damping, orientation_weight, max_iter, tol, strict)
        return ik.inverse(self, self._frames_batch, x, q0, rotation, posture, opts)

    def inverse_batch(
        self,
        paths,
        q0=None,
        rotation=None,
        posture=None,
        posture_weight: float = 1e-3,
        damping: float = 1e-4,
        orientation_weight: float = 0.0,
        max_iter: int = 100,
        tol: float = 1e-6,
        strict: bool = True,
    ) -> list[np.ndarray]:
        """Inverse kinematics of many Cartesian paths at once (batched :meth:`inverse`).

        The same algorithm as :meth:`inverse` (damped least squares with
        damping ``damping + |e|^2``, posture task in the exact null space of
        the Cartesian task, clamping at the joint limits, at most 0.5 rad per
        iteration and 0.2 rad of posture pull, the first step also settling
        the posture task), run on all paths in lockstep: step ``t`` of every
        path whose length exceeds ``t`` is solved together, each iteration
        working on the rows that have not converged yet (per-row masks) with
        numpy over the batch. Forward kinematics and frame Jacobians come from
        a vectorised product along the kinematic chain (joint axes ``z_i``
        through origins ``o_i``: ``J_v = z_i x (p - o_i)``, ``J_w = z_i``), so
        an iteration costs a few dozen numpy calls for the whole batch. The
        rows of the batch are computed independently of each other;
        :meth:`inverse` is this solver on one path.

        Parameters
        ----------
        paths : list of array-like, each of shape (T_i, 3)
            Paths of the frame's origin (m); their lengths may differ.
        q0 : array-like, shape (n_joints,) or (B, n_joints), optional
            Start configuration of every path's first step (one for all, or
            one per path; default ``q_home``).
        rotation : array-like, optional
            Target orientation(s) of the frame; needs ``orientation_weight >
            0``: one ``(3, 3)`` matrix for all paths and steps, or a list of
            ``B`` entries, each ``(3, 3)`` or ``(T_i, 3, 3)``.
        posture : array-like, shape (n_joints,) or (B, n_joints), optional
            Preferred posture (default ``q_home``).
        posture_weight, damping, orientation_weight, max_iter, tol :
            As for :meth:`inverse`.
        strict : bool
            If True (default), a step that does not converge raises
            ``ValueError`` naming the path, the step and its residual (the
            earliest step of any path; the lowest path index among equals).
            If False, a warning is issued once and the best configurations are
            kept.

        Returns
        -------
        list of ndarray, each of shape (T_i, n_joints)
            Joint paths within the limits, in the order of ``paths``.
        """
        opts = ik.Options(posture_weight, damping, orientation_weight, max_iter, tol, strict)
        return ik.inverse_batch(self, self._frames_batch, paths, q0, rotation, posture, opts)
