"""Inverse kinematics of Cartesian paths: damped least squares, many paths in lockstep.

:func:`inverse_batch` solves the IK of ``B`` paths of the frame's origin, step
by step, warm-starting every step from the previous step's solution; step
``t`` of every path longer than ``t`` is solved together, each iteration
working on the rows that have not converged yet. :func:`inverse` is the same
solver on a batch of one path. Both are reached through
:meth:`PinocchioKinematics.inverse
<probseg.kinematics.pinocchio_model.PinocchioKinematics.inverse>` and
:meth:`~probseg.kinematics.pinocchio_model.PinocchioKinematics.inverse_batch`,
whose docstrings describe the algorithm and the options.

Every iteration needs the frame's pose and Jacobian for the rows it works on:
a callable ``frames(q)`` maps ``q`` of shape ``(k, n_joints)`` to the positions
``(k, 3)``, rotations ``(k, 3, 3)`` and frame Jacobians ``(k, 6, n_joints)``
(rows 0-2 linear, rows 3-5 angular velocity, world axes).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from probseg._validation import as_trajectory, as_trajectory_list, check_finite

from .base import Kinematics, as_float_array, check_configuration

__all__ = ["Options", "inverse", "inverse_batch"]

_MAX_STEP = 0.5  # rad (or m): largest joint change of one IK iteration
_POSTURE_STEP = 0.2  # rad (or m): largest posture pull of one IK iteration


@dataclass(frozen=True)
class Options:
    """Solver options, as :meth:`probseg.kinematics.PinocchioKinematics.inverse` takes them.

    :meth:`check` validates them (the solver calls it after the paths and the
    start and posture configurations).
    """

    posture_weight: float
    damping: float
    orientation_weight: float
    max_iter: int
    tol: float
    strict: bool

    def check(self) -> None:
        for nm, v, lo in (
            ("posture_weight", self.posture_weight, 0.0),
            ("damping", self.damping, None),
            ("orientation_weight", self.orientation_weight, 0.0),
            ("tol", self.tol, None),
        ):
            if not np.isfinite(v) or v < 0 or (lo is None and v <= 0):
                rel = ">= 0" if lo is not None else "> 0"
                raise ValueError(f"{nm} must be a finite number {rel}; got {v!r}")
        max_iter = self.max_iter
        if isinstance(max_iter, bool) or int(max_iter) != max_iter or max_iter < 1:
            raise ValueError(f"max_iter must be a positive integer; got {max_iter!r}")


def _check_rotations(rotation, T: int, name: str, orientation_weight):
    """Target rotation(s) of an IK path: None, one (3, 3) or (T, 3, 3) matrices."""
    if rotation is None:
        if orientation_weight > 0:
            raise ValueError("orientation_weight > 0 needs a target rotation")
        return None
    if orientation_weight <= 0:
        raise ValueError(
            f"orientation_weight must be > 0 when {name} is given "
            f"(metres per radian, e.g. 0.1); got {orientation_weight!r}"
        )
    rots = as_float_array(rotation, name, "(3, 3) or (T, 3, 3)")
    if rots.shape != (3, 3) and rots.shape != (T, 3, 3):
        raise ValueError(f"{name} must have shape (3, 3) or (T, 3, 3) with T={T}; got {rots.shape}")
    check_finite(rots, name)
    r3 = rots.reshape(-1, 3, 3)
    err = np.abs(np.einsum("tij,tkj->tik", r3, r3) - np.eye(3)).max()
    if err > 1e-6:
        raise ValueError(f"{name} must hold rotation matrices (R R^T = I); off by {err:.3g}")
    return rots


def _log3_batch(M: np.ndarray) -> np.ndarray:
    """Rotation vectors (k, 3) of rotation matrices (k, 3, 3) (batched ``log3``).

    ``theta = atan2(|v| / 2, (tr - 1) / 2)`` with ``v = vee(M - M^T)`` (accurate
    near 0 and pi); near pi (cos < -0.99) the axis comes from the symmetric
    part instead, its sign from ``v``.
    """
    v = np.empty((len(M), 3))
    np.subtract(M[:, 2, 1], M[:, 1, 2], out=v[:, 0])
    np.subtract(M[:, 0, 2], M[:, 2, 0], out=v[:, 1])
    np.subtract(M[:, 1, 0], M[:, 0, 1], out=v[:, 2])
    cos = 0.5 * (M[:, 0, 0] + M[:, 1, 1] + M[:, 2, 2] - 1.0)
    nv = np.sqrt(np.einsum("ij,ij->i", v, v))
    theta = np.arctan2(0.5 * nv, cos)
    small = nv < 1e-6
    # theta / (2 sin theta) = theta / |v|; its series 1/2 + theta^2 / 12 near 0.
    fac = np.where(small, 0.5 + theta * theta / 12.0, theta / np.where(small, 1.0, nv))
    out = v * fac[:, None]
    near_pi = cos < -0.99
    if near_pi.any():
        idx = np.flatnonzero(near_pi)
        Mi = M[idx]
        c = cos[idx]
        S = 0.5 * (Mi + Mi.transpose(0, 2, 1))
        aa = (S - c[:, None, None] * np.eye(3)) / (1.0 - c)[:, None, None]
        diag = np.einsum("kii->ki", aa)
        j = np.argmax(diag, axis=1)
        rows = np.arange(len(idx))
        a = aa[rows, :, j] / np.sqrt(np.maximum(diag[rows, j], 1e-300))[:, None]
        flip = np.einsum("ij,ij->i", a, v[idx]) < 0
        a[flip] *= -1.0
        out[idx] = a * theta[idx, None]
    return out


def _per_path(kin: Kinematics, v, name: str, B: int) -> np.ndarray:
    """One joint vector for every path: None (``q_home``), (n,) or (B, n) -> (B, n)."""
    n = kin.n_joints
    if v is None:
        return np.repeat(kin.q_home[None, :], B, axis=0)
    arr = as_float_array(v, name, f"({n},) or ({B}, {n})")
    if arr.shape == (n,):
        arr = np.repeat(arr[None, :], B, axis=0)
    if arr.shape != (B, n):
        raise ValueError(
            f"{name} must have shape ({n},) (one value per joint: "
            f"{', '.join(kin.joint_names)}) or ({B}, {n}) (one row per path); "
            f"got shape {arr.shape}"
        )
    check_finite(arr, name)
    return arr.copy()


def _batch_rotations(rotation, lengths: list[int], orientation_weight):
    """Target rotations of ``B`` paths: ``(shared, stacked)``.

    ``shared`` is one (3, 3) matrix for all paths and steps, ``stacked`` the
    rotations of all steps of all paths, shape ``(sum T_i, 3, 3)``; at most
    one of them is not None.
    """
    if rotation is None:
        _check_rotations(None, 0, "rotation", orientation_weight)
        return None, None
    try:
        arr = np.asarray(rotation, dtype=np.float64)
    except (TypeError, ValueError):
        arr = None  # ragged: one entry per path
    if orientation_weight <= 0:
        _check_rotations(rotation, 1, "rotation", orientation_weight)  # raises
    if arr is not None and arr.shape == (3, 3):
        return _check_rotations(arr, 1, "rotation", orientation_weight), None
    B = len(lengths)
    if (arr is not None and arr.ndim < 3) or len(rotation) != B:
        got = f"shape {arr.shape}" if arr is not None else f"{len(rotation)} entries"
        raise ValueError(
            "rotation must be one (3, 3) matrix or hold one (3, 3) or (T_i, 3, 3) "
            f"entry per path ({B}); got {got}"
        )
    stacked = np.empty((sum(lengths), 3, 3))
    start = 0
    for b, r in enumerate(rotation):
        stop = start + lengths[b]
        stacked[start:stop] = _check_rotations(r, lengths[b], f"rotation[{b}]", orientation_weight)
        start = stop
    return None, stacked


def _task_step(Jt, e, d, lam):
    """Damped task step plus the posture step projected on the task's null space.

    ``Jt`` (k, m, n) task Jacobians, ``e`` (k, m) task residuals, ``d`` (k, n)
    posture steps or None, ``lam`` (k,) dampings; returns the joint steps (k, n).
    """
    ii = np.arange(Jt.shape[1])
    JtT = Jt.transpose(0, 2, 1)
    JJ = Jt @ JtT
    solve = np.linalg.solve
    if d is None:
        JJ[:, ii, ii] += lam[:, None]
        return (JtT @ solve(JJ, e[:, :, None]))[:, :, 0]
    k, m = Jt.shape[:2]
    A = np.empty((k, 2, m, m))
    A[:, 0] = JJ
    A[:, 1] = JJ
    A[:, 0, ii, ii] += lam[:, None]
    A[:, 1, ii, ii] += 1e-9
    rhs = np.empty((k, 2, m, 1))
    rhs[:, 0, :, 0] = e
    rhs[:, 1] = Jt @ d[:, :, None]
    sol = solve(A, rhs)[:, :, :, 0]
    return (JtT @ (sol[:, 0] - sol[:, 1])[:, :, None])[:, :, 0] + d


def _clamp(q_p, dq, Jt, e, d, lam, lower, upper):
    """Joints whose step would leave the limits stop at them; re-solve without them."""
    qn = q_p + dq
    viol = (qn > upper) | (qn < lower)
    hit = np.flatnonzero(viol.any(axis=1))
    if not hit.size:
        return dq
    free = ~viol[hit]
    q_h, qn_h, dq_h = q_p[hit], qn[hit], dq[hit]
    J_h, e_h, lam_h = Jt[hit], e[hit], lam[hit]
    d_h = None if d is None else d[hit]
    live = np.arange(len(hit))
    for _ in range(q_p.shape[1]):
        fr = free[live]
        qc = np.minimum(np.maximum(qn_h[live], lower), upper)
        moved = qc - q_h[live]
        moved[fr] = 0.0
        J_l = J_h[live]
        e_left = e_h[live] - (J_l @ moved[:, :, None])[:, :, 0]
        Jf = J_l * fr[:, None, :]
        dl = _task_step(Jf, e_left, None if d_h is None else d_h[live] * fr, lam_h[live])
        dl += moved
        dq_h[live] = dl
        qn_h[live] = q_h[live] + dl
        v2 = fr & ((qn_h[live] > upper) | (qn_h[live] < lower))
        go = v2.any(axis=1) & fr.any(axis=1)
        if not go.any():
            break
        live = live[go]
        free[live] &= ~v2[go]
    dq = dq.copy()
    dq[hit] = dq_h
    return dq


def _solve(frames, kin: Kinematics, xs, q, post, rot_shared, rot_all, opts: Options, single):
    """Solve the IK of the checked paths ``xs``; see :func:`inverse_batch`.

    ``q`` (B, n) start and ``post`` (B, n) posture configurations;
    ``rot_shared`` / ``rot_all`` as :func:`_batch_rotations` returns them.
    ``single`` words errors and warnings as :func:`inverse` (one path ``x``).
    """
    lower, upper = kin.lower, kin.upper
    posture_weight, damping = opts.posture_weight, opts.damping
    max_iter, tol, strict = opts.max_iter, opts.tol, opts.strict
    B = len(xs)
    n = q.shape[1]
    lengths = np.array([len(x) for x in xs], dtype=np.intp)
    off = np.zeros(B + 1, dtype=np.intp)
    np.cumsum(lengths, out=off[1:])
    X = np.concatenate(xs, axis=0)
    orient = rot_shared is not None or rot_all is not None
    m = 6 if orient else 3
    beta = posture_weight / (posture_weight + damping)
    use_posture = posture_weight > 0 and n > m
    w_o = float(opts.orientation_weight)
    tol2 = tol * tol
    fn = "inverse" if single else "inverse_batch"

    def kinematics(qb):
        pos, rot, J = frames(qb)
        if orient:
            J[:, 3:] *= w_o
        else:
            J = J[:, :3]
        return pos, rot, J

    pos, rot, J = kinematics(q)
    out = np.empty((len(X), n))
    failures = []  # (path, step, residual)
    order = np.argsort(-lengths, kind="stable")  # active rows: a prefix of `order`
    n_active = B
    for t in range(int(lengths.max())):
        while lengths[order[n_active - 1]] <= t:
            n_active -= 1
        rows = np.sort(order[:n_active])
        # The first step also settles the posture task (the null-space
        # motion), so that a path that starts at rest starts at rest in
        # joint space too instead of drifting over its first steps.
        settle = t == 0 and use_posture
        n_iter = max_iter * 20 if settle else max_iter
        pend = rows
        tgt = X[off[rows] + t]
        rt = rot_shared if rot_all is None else rot_all[off[rows] + t]
        final_e2 = np.empty(B)
        for it in range(n_iter + 1):
            pos_p = pos[pend]
            e = tgt - pos_p
            if orient:
                rot_p = rot[pend]
                er = _log3_batch(rt @ rot_p.transpose(0, 2, 1))
                e = np.concatenate([e, w_o * er], axis=1)
            e2 = np.einsum("ij,ij->i", e, e)
            if it == n_iter:
                final_e2[pend] = e2
                break
            if not settle:
                ok = e2 <= tol2
                if ok.any():
                    final_e2[pend[ok]] = e2[ok]
                    keep = ~ok
                    if not keep.any():
                        break
                    pend, tgt, e, e2 = pend[keep], tgt[keep], e[keep], e2[keep]
                    if rot_all is not None:
                        rt = rt[keep]
            q_p = q[pend]
            Jt = J[pend]
            lam = damping + e2
            d = None
            if use_posture:
                d = beta * (post[pend] - q_p)
                big = np.abs(d).max(axis=1)
                over = big > _POSTURE_STEP
                if over.any():
                    d[over] *= (_POSTURE_STEP / big[over])[:, None]
            dq = _task_step(Jt, e, d, lam)
            dq = _clamp(q_p, dq, Jt, e, d, lam, lower, upper)
            big = np.abs(dq).max(axis=1)
            if settle:
                fin = (e2 <= tol2) & (big < 1e-3 * tol)
                if fin.any():
                    final_e2[pend[fin]] = e2[fin]
                    keep = ~fin
                    if not keep.any():
                        break
                    pend, tgt, dq, big, q_p = (
                        pend[keep],
                        tgt[keep],
                        dq[keep],
                        big[keep],
                        q_p[keep],
                    )
                    if rot_all is not None:
                        rt = rt[keep]
            over = big > _MAX_STEP
            if over.any():
                dq[over] *= (_MAX_STEP / big[over])[:, None]
            q_new = np.minimum(np.maximum(q_p + dq, lower), upper)
            q[pend] = q_new
            pos[pend], rot[pend], J[pend] = kinematics(q_new)
        bad = rows[final_e2[rows] > tol2]
        if bad.size:
            if strict:
                b = int(bad[0])
                res = math.sqrt(final_e2[b])
                where = (
                    f"step {t} of {lengths[b]}" if single else f"path {b}, step {t} of {lengths[b]}"
                )
                target = f"x[{t}]" if single else f"paths[{b}][{t}]"
                raise ValueError(
                    f"{fn}: {where} did not converge: residual {res:.3g} > tol={tol:g} after "
                    f"{max_iter} iterations (target {target}="
                    f"{np.array2string(X[off[b] + t], precision=4)} may be out of reach or need "
                    f"joints beyond their limits)"
                )
            failures.extend((int(b), t, math.sqrt(final_e2[b])) for b in bad)
        out[off[rows] + t] = q[rows]
    if failures:
        b, t, res = max(failures, key=lambda f: f[2])
        worst = f" step {t}" if single else f": path {b}, step {t}"
        warnings.warn(
            f"{fn}: {len(failures)} of {len(X)} steps did not converge; worst{worst} "
            f"with residual {res:.3g} > tol={tol:g}",
            RuntimeWarning,
            stacklevel=4,  # the caller of PinocchioKinematics.inverse(_batch)
        )
    return [out[off[b] : off[b + 1]] for b in range(B)]


def inverse(kin: Kinematics, frames, x, q0, rotation, posture, opts: Options) -> np.ndarray:
    """Inverse kinematics of one path ``x`` (T, 3): :func:`inverse_batch` of ``[x]``.

    ``kin`` gives ``n_joints``, ``joint_names``, ``lower``, ``upper`` and
    ``q_home``, ``frames`` the poses and Jacobians (see the module docstring).
    ``q0`` and ``posture`` have shape ``(n_joints,)`` (None: ``q_home``),
    ``rotation`` ``(3, 3)`` or ``(T, 3, 3)`` (or None). Returns the joint
    path, shape ``(T, n_joints)``.
    """
    x = as_trajectory(x, "x", n_dofs=3)
    T = len(x)
    q = kin.q_home.copy() if q0 is None else check_configuration(kin, q0, "q0")
    q = np.clip(q, kin.lower, kin.upper)
    post = kin.q_home.copy() if posture is None else check_configuration(kin, posture, "posture")
    opts.check()
    rots = _check_rotations(rotation, T, "rotation", opts.orientation_weight)
    shared = rots if rots is not None and rots.ndim == 2 else None
    stacked = rots if rots is not None and rots.ndim == 3 else None
    (out,) = _solve(frames, kin, [x], q[None], post[None], shared, stacked, opts, True)
    return out


def inverse_batch(
    kin: Kinematics, frames, paths, q0, rotation, posture, opts: Options
) -> list[np.ndarray]:
    """Inverse kinematics of ``B`` paths, each of shape (T_i, 3), in lockstep.

    ``kin`` and ``frames`` as for :func:`inverse`. ``q0`` and ``posture`` have
    shape ``(n_joints,)`` or ``(B, n_joints)`` (None: ``q_home``);
    ``rotation`` is one ``(3, 3)`` matrix or ``B`` entries, each ``(3, 3)`` or
    ``(T_i, 3, 3)`` (or None). Returns the joint paths, each of shape
    ``(T_i, n_joints)``, in the order of ``paths``.
    """
    xs = as_trajectory_list(paths, "paths", n_dofs=3)
    B = len(xs)
    q = np.clip(_per_path(kin, q0, "q0", B), kin.lower, kin.upper)
    post = _per_path(kin, posture, "posture", B)
    opts.check()
    shared, stacked = _batch_rotations(rotation, [len(x) for x in xs], opts.orientation_weight)
    return _solve(frames, kin, xs, q, post, shared, stacked, opts, False)
