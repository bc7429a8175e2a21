"""Forward kinematics compiled to straight-line numpy programs over a batch.

A kinematic chain is given as constant rigid segments ``(R_i, p_i)`` between
moving joints whose axes are ``z`` (revolute: rotation about ``z``,
prismatic: translation along ``z``). :func:`compile_forward` turns it into a
straight-line program over the batch, one ``(chunk,)`` array per scalar
(structure of arrays), with multiplications by the constant zeros and ones of
the segments removed symbolically. The position is composed from the frame
back to the base (rotating one vector per joint, not a matrix); for the
rotation both multiplication orders are built and the one with fewer
operations is kept. :class:`CompiledProgram` assigns the program's nodes to
buffer rows, :class:`BoundProgram` runs it on preallocated buffers.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["Program", "CompiledProgram", "BoundProgram", "compile_forward", "TRIG_MAX"]

# --------------------------------------------------------------------------- #
# Symbolic straight-line programs over batch arrays
# --------------------------------------------------------------------------- #
# A symbolic scalar is a tuple (coef, node, offset): value = coef * node + offset,
# node -1 meaning a constant. Nodes are operations of a Program.
_CONST = -1


def _const(v: float):
    return (0.0, _CONST, float(v))


class Program:
    """Straight-line program: nodes are ('cos'|'sin'|'q', j) inputs or
    ('mul'|'add'|'sub', a, b) / ('muls'|'adds', a, k) operations."""

    def __init__(self):
        self.ops: list[tuple] = []
        self._memo: dict[tuple, int] = {}

    def node(self, *key) -> int:
        if key[0] in ("mul", "add") and key[1] > key[2]:
            key = (key[0], key[2], key[1])
        n = self._memo.get(key)
        if n is None:
            n = len(self.ops)
            self.ops.append(key)
            self._memo[key] = n
        return n

    def var(self, kind: str, j: int):
        return (1.0, self.node(kind, j), 0.0)

    # -- arithmetic on symbolic scalars ------------------------------------ #
    @staticmethod
    def scale(x, k: float):
        if k == 0.0 or x[1] == _CONST:
            return _const(x[2] * k)
        return (x[0] * k, x[1], x[2] * k)

    def add(self, x, y):
        if x[1] == _CONST:
            return (y[0], y[1], y[2] + x[2])
        if y[1] == _CONST:
            return (x[0], x[1], x[2] + y[2])
        if x[1] == y[1]:
            c = x[0] + y[0]
            return _const(x[2] + y[2]) if c == 0.0 else (c, x[1], x[2] + y[2])
        if abs(y[0]) > abs(x[0]):
            x, y = y, x
        r = y[0] / x[0]
        if r == 1.0:
            n = self.node("add", x[1], y[1])
        elif r == -1.0:
            n = self.node("sub", x[1], y[1])
        else:
            n = self.node("add", x[1], self.node("muls", y[1], r))
        return (x[0], n, x[2] + y[2])

    def _unoffset(self, x):
        """Same value with offset 0: (coef, node, 0)."""
        if x[2] == 0.0:
            return x
        return (x[0], self.node("adds", x[1], x[2] / x[0]), 0.0)

    def mul(self, x, y):
        if x[1] == _CONST:
            return self.scale(y, x[2])
        if y[1] == _CONST:
            return self.scale(x, y[2])
        x = self._unoffset(x)
        y = self._unoffset(y)
        return (x[0] * y[0], self.node("mul", x[1], y[1]), 0.0)

    def dot(self, consts, syms):
        acc = _const(0.0)
        for k, s in zip(consts, syms, strict=True):
            if k != 0.0:
                acc = self.add(acc, self.scale(s, k) if s[1] != _CONST else _const(k * s[2]))
        return acc

    # -- rigid-motion building blocks -------------------------------------- #
    def rot_vec(self, R, v):
        """R (3x3 constants) @ v (3 syms)."""
        return [self.dot(R[i], v) for i in range(3)]

    def joint_vec(self, j: int, kind: str, v):
        """Apply the joint motion (about / along z) to a vector of syms."""
        if kind == "prismatic":
            return [v[0], v[1], self.add(v[2], self.var("q", j))]
        c, s = self.var("cos", j), self.var("sin", j)
        x, y = v[0], v[1]
        return [
            self.add(self.mul(c, x), self.scale(self.mul(s, y), -1.0)),
            self.add(self.mul(s, x), self.mul(c, y)),
            v[2],
        ]

    def count(self, outputs) -> int:
        return len(_needed(self.ops, outputs))


def _needed(ops, outputs) -> list[int]:
    need = set()
    stack = [s[1] for s in outputs if s[1] != _CONST]
    while stack:
        n = stack.pop()
        if n in need:
            continue
        need.add(n)
        op = ops[n]
        if op[0] in ("mul", "add", "sub"):
            stack.extend(op[1:3])
        elif op[0] in ("muls", "adds"):
            stack.append(op[1])
    return sorted(need)


def _position_program(P: Program, segments, kinds):
    """Frame position, composed from the frame back to the base."""
    R_last, p_last = segments[-1]
    v = [_const(x) for x in p_last]
    for i in range(len(kinds) - 1, -1, -1):
        v = P.joint_vec(i, kinds[i], v)
        R, p = segments[i]
        v = [P.add(r, _const(pk)) for r, pk in zip(P.rot_vec(R, v), p, strict=True)]
    return v


def _rotation_program(P: Program, segments, kinds, left_to_right: bool):
    """Frame rotation (9 syms, row-major)."""
    n = len(kinds)
    if left_to_right:
        # M = K0 Z1 K1 ... ; right-multiplying by Z mixes columns 0 and 1.
        M = [[_const(x) for x in row] for row in segments[0][0]]
        for i in range(n):
            if kinds[i] == "revolute":
                c, s = P.var("cos", i), P.var("sin", i)
                for r in range(3):
                    a, b = M[r][0], M[r][1]
                    M[r][0] = P.add(P.mul(a, c), P.mul(b, s))
                    M[r][1] = P.add(P.mul(b, c), P.scale(P.mul(a, s), -1.0))
            K = segments[i + 1][0]
            M = [[P.dot([K[k][col] for k in range(3)], M[r]) for col in range(3)] for r in range(3)]
    else:
        # M = ... Zn Kn ; left-multiplying by Z mixes rows 0 and 1.
        M = [[_const(x) for x in row] for row in segments[-1][0]]
        for i in range(n - 1, -1, -1):
            if kinds[i] == "revolute":
                cols = [P.joint_vec(i, "revolute", [M[0][k], M[1][k], M[2][k]]) for k in range(3)]
                M = [[cols[k][r] for k in range(3)] for r in range(3)]
            K = segments[i][0]
            cols = [P.rot_vec(K, [M[0][k], M[1][k], M[2][k]]) for k in range(3)]
            M = [[cols[k][r] for k in range(3)] for r in range(3)]
    return [M[r][c] for r in range(3) for c in range(3)]


# sin/cos by table look-up and a short Taylor series: q = k h + r with
# h = 2 pi / 1024, |r| <= h / 2, cos q = C_k cos r - S_k sin r and
# sin q = S_k cos r + C_k sin r. Truncation errors are below 1e-17, so the
# result is accurate to a few ulp. Every step is a vectorised ufunc or
# table look-up (numpy evaluates np.cos and np.sin in float64 with scalar
# libm calls).
_TRIG_N = 1024
_TRIG_H = 2 * math.pi / _TRIG_N
_TRIG_H_HI = float(np.float32(_TRIG_H))  # 24 significant bits: k * H_HI is exact
_TRIG_H_LO = _TRIG_H - _TRIG_H_HI
_TRIG_COS = np.cos(np.arange(_TRIG_N) * _TRIG_H)
_TRIG_SIN = np.sin(np.arange(_TRIG_N) * _TRIG_H)
TRIG_MAX = 64.0  # |q| beyond this (rad): np.cos / np.sin, exact range reduction


def _sincos_table(q, c_out, s_out, w):
    """cos(q) -> c_out, sin(q) -> s_out for equally shaped float64 arrays.

    ``w`` holds scratch arrays of the same shape: f, r, z, t1, t2, ck, sk, and
    ``ki`` (int64).
    """
    f, r, z, t1, t2, ck, sk, ki = (w[k] for k in ("f", "r", "z", "t1", "t2", "ck", "sk", "ki"))
    np.multiply(q, 1.0 / _TRIG_H, out=f)
    np.rint(f, out=f)
    np.copyto(ki, f, casting="unsafe")
    np.take(_TRIG_COS, ki, out=ck, mode="wrap")
    np.take(_TRIG_SIN, ki, out=sk, mode="wrap")
    np.multiply(f, _TRIG_H_HI, out=r)
    np.subtract(q, r, out=r)
    np.multiply(f, _TRIG_H_LO, out=f)
    np.subtract(r, f, out=r)
    np.multiply(r, r, out=z)
    # t1 = cos r - 1 = z (-1/2 + z / 24); t2 = sin r = r + r z (-1/6 + z / 120)
    np.multiply(z, 1.0 / 24.0, out=t1)
    np.add(t1, -0.5, out=t1)
    np.multiply(t1, z, out=t1)
    np.multiply(z, 1.0 / 120.0, out=t2)
    np.add(t2, -1.0 / 6.0, out=t2)
    np.multiply(t2, z, out=t2)
    np.multiply(t2, r, out=t2)
    np.add(t2, r, out=t2)
    # cos q = C + C t1 - S t2 ; sin q = S + S t1 + C t2
    np.multiply(ck, t1, out=c_out)
    np.add(c_out, ck, out=c_out)
    np.multiply(sk, t2, out=f)
    np.subtract(c_out, f, out=c_out)
    np.multiply(sk, t1, out=s_out)
    np.add(s_out, sk, out=s_out)
    np.multiply(ck, t2, out=f)
    np.add(s_out, f, out=s_out)


_UFUNCS = {
    "mul": np.multiply,
    "add": np.add,
    "sub": np.subtract,
    "muls": np.multiply,
    "adds": np.add,
}


class CompiledProgram:
    """A program with its nodes assigned to buffer rows (liveness-based reuse)."""

    def __init__(self, ops, outputs, n_joints):
        order = _needed(ops, outputs)
        last = {}
        for idx, n in enumerate(order):
            op = ops[n]
            if op[0] in ("mul", "add", "sub"):
                last[op[1]] = idx
                last[op[2]] = idx
            elif op[0] in ("muls", "adds"):
                last[op[1]] = idx
        for s in outputs:
            if s[1] != _CONST:
                last[s[1]] = len(order)
        slot: dict[int, tuple] = {}  # node -> ('q', j) | ('buf', row)
        free: list[int] = []
        n_rows = 0
        steps = []
        trig: set[int] = set()
        for idx, n in enumerate(order):
            op = ops[n]
            if op[0] in ("q", "cos", "sin"):
                slot[n] = (op[0], op[1])
                if op[0] != "q":
                    trig.add(op[1])
                continue
            if op[0] in ("muls", "adds"):
                srcs, deps = [slot[op[1]], ("k", op[2])], [op[1]]
            else:
                srcs, deps = [slot[op[1]], slot[op[2]]], [op[1], op[2]]
            # Free operands at their last use first: elementwise ufuncs may
            # write their output over an input.
            for a in set(deps):
                if last.get(a) == idx and slot[a][0] == "buf":
                    free.append(slot[a][1])
            if free:
                row = free.pop()
            else:
                row = n_rows
                n_rows += 1
            slot[n] = ("buf", row)
            steps.append((_UFUNCS[op[0]], srcs, row))
        self.steps = steps
        self.n_rows = n_rows
        self.n_joints = n_joints
        self.outputs = [(s[0], slot[s[1]] if s[1] != _CONST else None, s[2]) for s in outputs]
        self.n_ops = len(steps)
        # Rows of q whose sin and cos the program reads (one block).
        self.trig_rows = (min(trig), max(trig) + 1) if trig else (0, 0)

    def bind(self, m: int):
        return BoundProgram(self, m)


class BoundProgram:
    """A compiled program bound to preallocated buffers for ``m`` configurations."""

    def __init__(self, comp: CompiledProgram, m: int):
        self.m = m
        self.qt = np.zeros((comp.n_joints, m))
        self.ct = np.zeros((comp.n_joints, m))
        self.st = np.zeros((comp.n_joints, m))
        self.buf = np.zeros((max(comp.n_rows, 1), m))
        j0, j1 = self.trig_rows = comp.trig_rows
        shape = (j1 - j0, m)
        self.scratch = {k: np.zeros(shape) for k in ("f", "r", "z", "t1", "t2", "ck", "sk")}
        self.scratch["ki"] = np.zeros(shape, dtype=np.int64)

        def ref(src):
            kind, v = src
            if kind == "q":
                return self.qt[v]
            if kind == "cos":
                return self.ct[v]
            if kind == "sin":
                return self.st[v]
            if kind == "buf":
                return self.buf[v]
            return v  # scalar constant

        self.tape = [(f, (*(ref(s) for s in srcs), self.buf[row])) for f, srcs, row in comp.steps]
        self.outputs = [(c, None if src is None else ref(src), o) for c, src, o in comp.outputs]

    def run(self, q_chunk: np.ndarray, out_cols: list[np.ndarray], table: bool = True):
        n = len(q_chunk)
        qt = self.qt if n == self.m else self.qt[:, :n]
        np.copyto(qt, q_chunk.T)
        j0, j1 = self.trig_rows
        if j1 > j0:
            qb, cb, sb = self.qt[j0:j1], self.ct[j0:j1], self.st[j0:j1]
            if table:
                _sincos_table(qb, cb, sb, self.scratch)
            else:
                np.cos(qb, out=cb)
                np.sin(qb, out=sb)
        for f, args in self.tape:
            f(*args)
        for (c, src, o), col in zip(self.outputs, out_cols, strict=True):
            if src is None:
                col[...] = o
                continue
            src = src if n == self.m else src[:n]
            if c == 1.0:
                np.copyto(col, src)
            else:
                np.multiply(src, c, out=col)
            if o != 0.0:
                np.add(col, o, out=col)


def compile_forward(segments, kinds, orientation: bool) -> CompiledProgram:
    """Compile the forward kinematics of a chain of z-axis joints.

    Parameters
    ----------
    segments : list of (R, p)
        ``len(kinds) + 1`` constant rigid transforms, ``R`` of shape (3, 3)
        and ``p`` of shape (3,): base to joint 0, joint ``i - 1`` to joint
        ``i``, last joint to the frame.
    kinds : list of str
        ``"revolute"`` (about ``z``) or ``"prismatic"`` (along ``z``), one per joint.
    orientation : bool
        Also compute the frame's rotation (outputs 3 to 11, row-major).

    Returns
    -------
    CompiledProgram
        Outputs: the frame position (3 scalars), then the rotation if asked.
    """
    P = Program()
    outputs = _position_program(P, segments, kinds)
    if orientation:
        best = None
        for l2r in (False, True):
            Q = Program()
            pos = _position_program(Q, segments, kinds)
            rot = _rotation_program(Q, segments, kinds, l2r)
            n = Q.count(pos + rot)
            if best is None or n < best[0]:
                best = (n, Q, pos + rot)
        P, outputs = best[1], best[2]
    return CompiledProgram(P.ops, outputs, len(kinds))
