"""Tests of probseg.kinematics: vectorised FK against Pinocchio, IK, specs, errors."""

from __future__ import annotations

import os
import pickle
import re
import warnings

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")
pytest.importorskip("example_robot_data")

from probseg.kinematics import (  # noqa: E402
    PANDA_HOME,
    IdentityKinematics,
    Kinematics,
    PinocchioKinematics,
    load_kinematics,
)


@pytest.fixture(scope="module")
def panda():
    return PinocchioKinematics("panda")


@pytest.fixture(scope="module")
def ur5():
    return PinocchioKinematics("ur5")


def _urdf_path(robot: str) -> str:
    from example_robot_data.robots_loader import ROBOTS
    from example_robot_data.utils import getModelPath

    cls = ROBOTS[robot]
    sub = os.path.join(cls.path, cls.urdf_subpath, cls.urdf_filename)
    return os.path.join(getModelPath(sub), sub)


def _random_q(k, n, seed=0):
    return np.random.default_rng(seed).uniform(k.lower, k.upper, size=(n, k.n_joints))


def _pinocchio_fk(k, q):
    """Independent reference: framesForwardKinematics on a freshly loaded model."""
    model = k.model
    data = model.createData()
    fid = model.getFrameId(k.frame)
    pos, rot = [], []
    for row in q:
        full = pin.neutral(model)
        for name, v in zip(k.joint_names, row, strict=True):
            jm = model.joints[model.getJointId(name)]
            if jm.nq == 2:
                full[jm.idx_q : jm.idx_q + 2] = np.cos(v), np.sin(v)
            else:
                full[jm.idx_q] = v
        pin.framesForwardKinematics(model, data, full)
        pos.append(data.oMf[fid].translation.copy())
        rot.append(data.oMf[fid].rotation.copy())
    return np.array(pos), np.array(rot)


# --------------------------------------------------------------------------- #
# Forward kinematics
# --------------------------------------------------------------------------- #
@pytest.mark.parametrize("robot", ["panda", "ur5", "kinova", "bravo7_gripper"])
def test_forward_matches_pinocchio(robot):
    # kinova has continuous joints, bravo7 an unaligned revolute axis.
    k = PinocchioKinematics(robot)
    q = _random_q(k, 200)
    pos_ref, rot_ref = _pinocchio_fk(k, q)
    pos = k.forward(q)
    pos2, rot = k.forward(q, orientation=True)
    assert pos.shape == (200, 3) and pos.dtype == np.float64
    assert rot.shape == (200, 3, 3)
    np.testing.assert_allclose(pos, pos_ref, rtol=0, atol=1e-9)
    np.testing.assert_allclose(pos2, pos_ref, rtol=0, atol=1e-9)
    np.testing.assert_allclose(rot, rot_ref, rtol=0, atol=1e-9)
    np.testing.assert_allclose(k.forward_reference(q), pos_ref, rtol=0, atol=1e-12)


def test_panda_conventions(panda):
    assert panda.name == "panda" and panda.spec == "panda"
    assert panda.frame == "panda_hand_tcp"
    assert panda.n_joints == 7
    assert panda.joint_names == [f"panda_joint{i}" for i in range(1, 8)]
    np.testing.assert_allclose(panda.q_home, PANDA_HOME)
    assert panda.lower.shape == panda.upper.shape == (7,)
    assert np.all(panda.lower < panda.upper)
    # The TCP is 0.1034 m in front of the hand.
    hand = PinocchioKinematics("panda", frame="panda_hand")
    q = _random_q(panda, 20)
    p_tcp, r_tcp = panda.forward(q, orientation=True)
    p_hand, r_hand = hand.forward(q, orientation=True)
    np.testing.assert_allclose(p_tcp, p_hand + 0.1034 * r_hand[:, :, 2], atol=1e-12)
    np.testing.assert_allclose(r_tcp, r_hand, atol=1e-12)


def test_ur5_conventions(ur5):
    assert ur5.frame == "tool0" and ur5.n_joints == 6
    assert ur5.joint_names[0] == "shoulder_pan_joint"


def test_large_angles_fall_back_exactly(panda):
    q = _random_q(panda, 50) * 40.0  # beyond the table's range: np.cos / np.sin
    np.testing.assert_allclose(panda.forward(q), _pinocchio_fk(panda, q)[0], atol=1e-9)


def test_batch_shapes(panda):
    assert panda.forward(np.zeros((0, 7))).shape == (0, 3)
    pos, rot = panda.forward(np.zeros((0, 7)), orientation=True)
    assert pos.shape == (0, 3) and rot.shape == (0, 3, 3)
    q = _random_q(panda, 5000, seed=3)
    full = panda.forward(q)
    np.testing.assert_array_equal(panda.forward(q[:1]), full[:1])
    # chunk boundaries and partial chunks give the same bits as one call per row
    for n in (1, 63, 64, 65, 4095, 4096, 4097):
        np.testing.assert_allclose(panda.forward(q[:n]), full[:n], rtol=0, atol=1e-15)
    # lists and float32 are accepted, the result is float64
    assert panda.forward(q[:3].astype(np.float32)).dtype == np.float64
    assert panda.forward(q[:2].tolist()).shape == (2, 3)


def test_forward_is_thread_safe(panda):
    from concurrent.futures import ThreadPoolExecutor

    qs = [_random_q(panda, 3000, seed=s) for s in range(4)]
    with ThreadPoolExecutor(4) as ex:
        results = list(ex.map(panda.forward, qs))
    for q, r in zip(qs, results, strict=True):
        np.testing.assert_array_equal(r, panda.forward(q))


def test_urdf_path(panda):
    path = _urdf_path("ur5")
    k = load_kinematics(path)
    assert isinstance(k, PinocchioKinematics)
    assert k.name == os.path.abspath(path) and k.frame == "tool0"
    q = _random_q(k, 200)
    np.testing.assert_allclose(k.forward(q), _pinocchio_fk(k, q)[0], atol=1e-9)
    np.testing.assert_allclose(k.forward(q), PinocchioKinematics("ur5").forward(q), atol=1e-15)
    k2 = PinocchioKinematics(urdf=_urdf_path("panda"))
    assert k2.frame == "panda_hand_tcp" and k2.n_joints == 7


def test_tcp_frame_added_when_missing(tmp_path, panda):
    text = open(_urdf_path("panda")).read()
    text = re.sub(r'<joint name="panda_hand_tcp_joint".*?</joint>', "", text, flags=re.S)
    text = re.sub(r'<link name="panda_hand_tcp">.*?</link>', "", text, flags=re.S)
    assert "panda_hand_tcp" not in text
    path = tmp_path / "panda_no_tcp.urdf"
    path.write_text(text)
    k = PinocchioKinematics(str(path))
    assert k.frame == "panda_hand_tcp"
    q = _random_q(panda, 50)
    np.testing.assert_allclose(k.forward(q), panda.forward(q), atol=1e-12)


def test_q_fixed_fingers():
    default = PinocchioKinematics("panda", frame="panda_leftfinger")
    opened = PinocchioKinematics("panda", frame="panda_leftfinger", q_fixed=[0.04, 0.04])
    assert opened.n_joints == 7  # the fingers are never part of q
    q = _random_q(default, 10)
    gap = np.linalg.norm(opened.forward(q) - default.forward(q), axis=1)
    np.testing.assert_allclose(gap, 0.04, atol=1e-12)
    assert "q_fixed=" in opened.spec and "q_fixed" not in default.spec
    again = load_kinematics(opened.spec)
    assert again == opened
    np.testing.assert_array_equal(again.forward(q), opened.forward(q))
    with pytest.raises(ValueError, match="q_fixed"):
        PinocchioKinematics("panda", q_fixed=[0.0, 0.0, 0.0])


def test_jacobian(panda):
    q = _random_q(panda, 3, seed=5)
    for row in q:
        J = panda.jacobian(row)
        assert J.shape == (6, 7)
        eps = 1e-6
        fd = np.empty((3, 7))
        for j in range(7):
            dq = np.zeros(7)
            dq[j] = eps
            fd[:, j] = (panda.forward((row + dq)[None]) - panda.forward((row - dq)[None]))[0]
        np.testing.assert_allclose(J[:3], fd / (2 * eps), atol=1e-7)
    with pytest.raises(ValueError, match="q1d"):
        panda.jacobian(np.zeros(6))


# --------------------------------------------------------------------------- #
# Identity
# --------------------------------------------------------------------------- #
def test_identity():
    k = IdentityKinematics()
    assert k.n_joints == 3 and k.spec == "identity" and k.frame is None
    assert k.joint_names == ["x", "y", "z"]
    x = np.random.default_rng(0).normal(size=(7, 3))
    out = k.forward(x)
    np.testing.assert_array_equal(out, x)
    assert out is not x
    pos, rot = k.forward(x, orientation=True)
    np.testing.assert_array_equal(rot, np.broadcast_to(np.eye(3), (7, 3, 3)))
    k2 = load_kinematics("identity:2")
    assert k2 == IdentityKinematics(2) and k2.n_joints == 2 and k2.spec == "identity:2"
    assert k2.forward(np.ones((4, 2))).shape == (4, 2)
    assert load_kinematics(None) == IdentityKinematics(3)
    assert load_kinematics("identity:3") == k
    with pytest.raises(ValueError, match="3 columns"):
        k.forward(np.ones((4, 2)))
    with pytest.raises(ValueError):
        IdentityKinematics(0)
    with pytest.raises(ValueError):
        load_kinematics("identity:x")


# --------------------------------------------------------------------------- #
# Specs
# --------------------------------------------------------------------------- #
@pytest.mark.parametrize(
    "spec", ["panda", "ur5", "panda#panda_hand", "ur5#wrist_3_link", "kinova", "identity"]
)
def test_spec_round_trip(spec):
    k = load_kinematics(spec)
    assert isinstance(k, Kinematics)
    assert k.spec == spec
    k2 = load_kinematics(k.spec)
    assert k2 == k and hash(k2) == hash(k)
    q = _random_q(k, 30) if isinstance(k, PinocchioKinematics) else np.ones((30, 3))
    np.testing.assert_array_equal(k2.forward(q), k.forward(q))
    k3 = pickle.loads(pickle.dumps(k))
    assert k3 == k
    np.testing.assert_array_equal(k3.forward(q), k.forward(q))


def test_spec_of_default_frame_is_plain():
    assert PinocchioKinematics("panda", frame="panda_hand_tcp").spec == "panda"
    assert load_kinematics("panda#panda_hand").frame == "panda_hand"
    assert load_kinematics(PinocchioKinematics("ur5")) == PinocchioKinematics("ur5")


# --------------------------------------------------------------------------- #
# Inverse kinematics
# --------------------------------------------------------------------------- #
def _circle(n=100):
    t = np.linspace(0, 2 * np.pi, n)
    return np.stack([0.5 + 0 * t, 0.15 * np.cos(t), 0.45 + 0.15 * np.sin(t)], axis=1)


def test_inverse_circle(panda):
    x = _circle()
    q = panda.inverse(x)
    assert q.shape == (100, 7)
    np.testing.assert_allclose(panda.forward(q), x, atol=1e-4)
    assert np.abs(panda.forward(q) - x).max() < 1e-5
    # continuous: one step of the path (about 9.5 mm) moves no joint far
    assert np.abs(np.diff(q, axis=0)).max() < 0.05
    assert np.all(q >= panda.lower) and np.all(q <= panda.upper)
    # warm start from the result gives the same path
    q2 = panda.inverse(x, q0=q[0])
    np.testing.assert_allclose(q2, q, atol=1e-3)


def test_inverse_with_orientation(panda):
    x = _circle(50)
    down = np.diag([1.0, -1.0, -1.0])  # gripper pointing down
    q = panda.inverse(x, rotation=down, orientation_weight=0.2)
    pos, rot = panda.forward(q, orientation=True)
    np.testing.assert_allclose(pos, x, atol=1e-4)
    np.testing.assert_allclose(rot, np.broadcast_to(down, rot.shape), atol=1e-4)
    with pytest.raises(ValueError, match="orientation_weight"):
        panda.inverse(x, rotation=down)
    with pytest.raises(ValueError, match="rotation"):
        panda.inverse(x, rotation=np.eye(3)[None].repeat(3, axis=0), orientation_weight=0.1)


def test_inverse_respects_limits(panda):
    # A point that the arm reaches only near its joint limits: clipped, converged or not.
    x = np.array([[0.0, 0.0, 1.2], [0.1, 0.0, 1.15]])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        q = panda.inverse(x, strict=False)
    assert np.all(q >= panda.lower) and np.all(q <= panda.upper)
    x = _circle(30)
    q = panda.inverse(x, posture=panda.upper)  # pulls joints into their upper limits
    assert np.all(q >= panda.lower) and np.all(q <= panda.upper)
    assert np.isclose(q, panda.upper).any()  # the limits were active
    np.testing.assert_allclose(panda.forward(q), x, atol=1e-4)


def test_inverse_ur5(ur5):
    t = np.linspace(0, 2 * np.pi, 60)
    p0 = ur5.forward(ur5.q_home[None])[0]
    x = p0 + np.stack([0 * t, 0.1 * np.cos(t) - 0.1, 0.1 * np.sin(t)], axis=1)
    q = ur5.inverse(x)
    np.testing.assert_allclose(ur5.forward(q), x, atol=1e-4)
    assert np.abs(np.diff(q, axis=0)).max() < 0.1


def test_inverse_unreachable(panda):
    x = _circle(10)
    x[6] = [2.0, 0.0, 0.5]  # 2 m away: out of reach
    with pytest.raises(ValueError, match=r"step 6 .*residual"):
        panda.inverse(x, max_iter=30)
    with pytest.warns(RuntimeWarning, match="did not converge"):
        q = panda.inverse(x, max_iter=30, strict=False)
    assert q.shape == (10, 7) and np.all(np.isfinite(q))


def test_inverse_bad_input(panda):
    with pytest.raises(ValueError, match="x"):
        panda.inverse(np.zeros(3))
    with pytest.raises(ValueError, match="x"):
        panda.inverse(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="x"):
        panda.inverse(np.full((4, 3), np.nan))
    with pytest.raises(ValueError, match="q0"):
        panda.inverse(_circle(3), q0=np.zeros(6))
    with pytest.raises(ValueError, match="damping"):
        panda.inverse(_circle(3), damping=0.0)


# --------------------------------------------------------------------------- #
# Batched inverse kinematics
# --------------------------------------------------------------------------- #
_SLIDER_URDF = """<?xml version="1.0"?>
<robot name="slider">
  <link name="base"/><link name="l1"/><link name="l2"/><link name="l3"/><link name="tip"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.3" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="j2" type="prismatic"><parent link="l1"/><child link="l2"/>
    <origin xyz="0.1 0 0.05" rpy="0.3 0.2 0.1"/><axis xyz="0.6 0 0.8"/>
    <limit lower="-0.2" upper="0.4" effort="1" velocity="1"/></joint>
  <joint name="j3" type="revolute"><parent link="l2"/><child link="l3"/>
    <origin xyz="0 0.2 0" rpy="1.5707963267948966 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
  <joint name="j4" type="continuous"><parent link="l3"/><child link="tip"/>
    <origin xyz="0.15 0 0.05" rpy="0 0.4 0"/><axis xyz="1 0 0"/></joint>
</robot>
"""


@pytest.mark.parametrize("robot", ["panda", "ur5", "kinova", "bravo7_gripper", "slider"])
def test_frames_batch_matches_pinocchio(robot, tmp_path):
    # The chain product behind inverse_batch: pose and Jacobian of every row.
    if robot == "slider":  # prismatic, unaligned axes, a continuous joint
        path = tmp_path / "slider.urdf"
        path.write_text(_SLIDER_URDF)
        k = PinocchioKinematics(str(path), frame="tip")
    else:
        k = PinocchioKinematics(robot)
    q = _random_q(k, 40, seed=7)
    pos, rot, J = k._frames_batch(q)
    pos_ref, rot_ref = _pinocchio_fk(k, q)
    np.testing.assert_allclose(pos, pos_ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(rot, rot_ref, rtol=0, atol=1e-12)
    J_ref = np.array([k.jacobian(row) for row in q])
    np.testing.assert_allclose(J, J_ref, rtol=0, atol=1e-12)


def test_log3_batch():
    from probseg.kinematics.inverse import _log3_batch

    rng = np.random.default_rng(0)
    axes = rng.normal(size=(300, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.concatenate(
        [
            rng.uniform(0, np.pi, 250),
            [0.0, 1e-12, 1e-7, 1e-4, np.pi - 0.1],
            np.full(45, np.pi - 1e-6),
        ]
    )
    R = np.array([pin.exp3(a * w) for a, w in zip(angles, axes, strict=True)])
    ref = np.array([pin.log3(M) for M in R])
    np.testing.assert_allclose(_log3_batch(R), ref, rtol=0, atol=1e-9)
    np.testing.assert_allclose(_log3_batch(R), angles[:, None] * axes, rtol=0, atol=1e-9)


def _batch_paths():
    c = _circle(80)
    return [c, c[:35] + [0.02, 0.0, -0.05], c[::-1][:60] + [-0.05, 0.05, 0.0]]


@pytest.mark.parametrize("orientation", [False, True])
def test_inverse_batch_matches_inverse(panda, orientation):
    paths = _batch_paths()
    q0 = np.array(PANDA_HOME) + np.array([[0.0] * 7, [0.1] * 7, [-0.05] * 7])
    opts = dict(tol=1e-6)
    if orientation:
        _, down = panda.forward(np.array(PANDA_HOME)[None], orientation=True)
        opts.update(rotation=down[0], orientation_weight=0.5, tol=1e-5)
    qs = panda.inverse_batch(paths, q0=q0, **opts)
    assert len(qs) == 3
    for x, q, start in zip(paths, qs, q0, strict=True):
        assert q.shape == (len(x), 7) and q.dtype == np.float64
        pos, rot = panda.forward(q, orientation=True)
        assert np.linalg.norm(pos - x, axis=1).max() <= opts["tol"]
        if orientation:
            np.testing.assert_allclose(rot, np.broadcast_to(opts["rotation"], rot.shape), atol=3e-5)
        assert np.abs(np.diff(q, axis=0)).max() < 0.05  # continuous
        assert np.all(q >= panda.lower) and np.all(q <= panda.upper)
        ref = panda.inverse(x, q0=start, **opts)
        np.testing.assert_allclose(q, ref, rtol=0, atol=1e-6)


def test_inverse_is_inverse_batch_of_one_path(panda):
    # `inverse` runs the batched solver on a batch of one path: the same bits.
    x = _circle(40)
    down = np.diag([1.0, -1.0, -1.0])
    per_step = np.broadcast_to(down, (40, 3, 3))
    for opts, batch_opts in (
        ({}, {}),
        (dict(rotation=down, orientation_weight=0.2), {}),
        (dict(rotation=per_step, orientation_weight=0.2), dict(rotation=[per_step])),
        (dict(posture=panda.upper), {}),
        (dict(q0=np.array(PANDA_HOME) + 0.3, tol=1e-5), {}),
    ):
        (q,) = panda.inverse_batch([x], **{**opts, **batch_opts})
        np.testing.assert_array_equal(panda.inverse(x, **opts), q)
    x[6] = [2.0, 0.0, 0.5]  # out of reach: the best configuration is kept
    with pytest.warns(RuntimeWarning, match="did not converge") as record:
        q = panda.inverse(x, max_iter=30, strict=False)
    assert record[0].filename == __file__  # the warning names the caller
    with pytest.warns(RuntimeWarning, match="did not converge"):
        (qb,) = panda.inverse_batch([x], max_iter=30, strict=False)
    np.testing.assert_array_equal(q, qb)


def test_inverse_batch_settles_posture_on_first_step(panda):
    # A path at rest starts at rest in joint space: the posture task is settled
    # on step 0, as in `inverse`.
    x = np.repeat(_circle(10)[:1], 6, axis=0)
    q0 = np.array(PANDA_HOME) + 0.3
    (q,) = panda.inverse_batch([x], q0=q0)
    assert np.abs(np.diff(q, axis=0)).max() < 1e-6
    np.testing.assert_allclose(q, panda.inverse(x, q0=q0), rtol=0, atol=1e-9)


def test_inverse_batch_limits_and_options(panda, ur5):
    # Clamping at the joint limits, a per-path posture and per-path rotations.
    paths = [_circle(30), _circle(20)[::-1]]
    post = np.stack([panda.upper, panda.q_home])
    qs = panda.inverse_batch(paths, posture=post)
    for x, q, p in zip(paths, qs, post, strict=True):
        assert np.all(q >= panda.lower) and np.all(q <= panda.upper)
        np.testing.assert_allclose(q, panda.inverse(x, posture=p), rtol=0, atol=1e-6)
    assert np.isclose(qs[0], panda.upper).any()  # the limits were active
    down = np.diag([1.0, -1.0, -1.0])
    rots = [down, np.broadcast_to(down, (20, 3, 3))]
    qs = panda.inverse_batch(paths, rotation=rots, orientation_weight=0.2)
    for x, q, r in zip(paths, qs, rots, strict=True):
        ref = panda.inverse(x, rotation=r, orientation_weight=0.2)
        np.testing.assert_allclose(q, ref, rtol=0, atol=1e-6)
    # 6 joints and a 6-D task: no null space, no posture task
    t = np.linspace(0, 2 * np.pi, 40)
    p0 = ur5.forward(ur5.q_home[None])[0]
    x = p0 + np.stack([0 * t, 0.1 * np.cos(t) - 0.1, 0.1 * np.sin(t)], axis=1)
    _, r0 = ur5.forward(ur5.q_home[None], orientation=True)
    (q,) = ur5.inverse_batch([x], rotation=r0[0], orientation_weight=0.3)
    ref = ur5.inverse(x, rotation=r0[0], orientation_weight=0.3)
    np.testing.assert_allclose(q, ref, rtol=0, atol=1e-6)


def test_inverse_batch_unreachable(panda):
    good = _circle(10)
    bad = _circle(10)
    bad[6] = [2.0, 0.0, 0.5]  # 2 m away: out of reach
    with pytest.raises(ValueError, match=r"path 1, step 6 .*residual"):
        panda.inverse_batch([good, bad, bad], max_iter=30)
    with pytest.warns(RuntimeWarning, match="did not converge"):
        qs = panda.inverse_batch([good, bad], max_iter=30, strict=False)
    assert qs[1].shape == (10, 7) and np.all(np.isfinite(qs[1]))
    np.testing.assert_allclose(qs[0], panda.inverse(good, max_iter=30), rtol=0, atol=1e-6)


def test_inverse_batch_bad_input(panda):
    c = _circle(5)
    with pytest.raises(ValueError, match="paths"):
        panda.inverse_batch(c)  # one 2-D array, not a list
    with pytest.raises(ValueError, match="paths"):
        panda.inverse_batch([])
    with pytest.raises(ValueError, match=r"paths\[1\]"):
        panda.inverse_batch([c, np.zeros((4, 2))])
    with pytest.raises(ValueError, match="q0"):
        panda.inverse_batch([c, c], q0=np.zeros((3, 7)))
    with pytest.raises(ValueError, match="posture"):
        panda.inverse_batch([c], posture=np.zeros(6))
    with pytest.raises(ValueError, match="damping"):
        panda.inverse_batch([c], damping=0.0)
    with pytest.raises(ValueError, match="orientation_weight"):
        panda.inverse_batch([c], rotation=np.eye(3))
    with pytest.raises(ValueError, match="entry per path"):
        panda.inverse_batch([c, c], rotation=[np.eye(3)], orientation_weight=0.1)
    with pytest.raises(ValueError, match=r"rotation\[1\]"):
        panda.inverse_batch(
            [c, c], rotation=[np.eye(3), np.zeros((4, 3, 3))], orientation_weight=0.1
        )


# --------------------------------------------------------------------------- #
# Errors
# --------------------------------------------------------------------------- #
def test_bad_input_errors(panda):
    q = np.zeros((4, 7))
    q[2, 3] = np.nan
    with pytest.raises(ValueError, match="q must hold finite"):
        panda.forward(q)
    q[2, 3] = np.inf
    with pytest.raises(ValueError, match="finite"):
        panda.forward(q)
    with pytest.raises(ValueError, match="finite"):
        panda.forward_reference(q)
    with pytest.raises(ValueError, match="7 columns"):
        panda.forward(np.zeros((4, 9)))
    with pytest.raises(ValueError, match="2 dimensions"):
        panda.forward(np.zeros(7))
    with pytest.raises(ValueError, match="2 dimensions"):
        panda.forward(np.zeros((2, 3, 7)))
    with pytest.raises(ValueError, match="numeric"):
        panda.forward([["a"] * 7])


def test_unknown_names():
    with pytest.raises(KeyError, match="unknown robot 'nosuchbot'.*panda"):
        PinocchioKinematics("nosuchbot")
    with pytest.raises(KeyError, match="unknown robot"):
        load_kinematics("nosuchbot#tool0")
    with pytest.raises(KeyError, match="unknown frame 'nosuchframe'.*panda_hand"):
        PinocchioKinematics("panda", frame="nosuchframe")
    with pytest.raises(KeyError, match="unknown frame"):
        load_kinematics("ur5#nosuchframe")
    with pytest.raises(FileNotFoundError):
        load_kinematics("/no/such/robot.urdf")
    with pytest.raises(ValueError):
        load_kinematics("")
    with pytest.raises(ValueError, match="q_fixed"):
        load_kinematics("panda;q_fixed=a,b")
    with pytest.raises(ValueError, match="base"):
        PinocchioKinematics("panda", frame="panda_link0")
