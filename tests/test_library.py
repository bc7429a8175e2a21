"""PrimitiveLibrary: transition graph, save/load, sources and bad input."""

import json

import numpy as np
import pytest
from conftest import toy_demos

from probseg.library import PrimitiveLibrary, library_from_folder, load_library


def test_transition_graph_matches_geometry(toy_library):
    lib = toy_library
    assert lib.names == ["ab", "ba", "bc", "ca"]
    # B may follow A when A ends where B starts
    assert set(lib.successors("ab")) == {"ba", "bc"}
    assert lib.successors("bc") == ["ca"]
    assert set(lib.successors("ca")) == {"ab"}
    assert set(lib.successors("ba")) == {"ab"}
    # distances are Euclidean between mean end and mean start
    a, b = lib.index("ab"), lib.index("bc")
    ref = np.linalg.norm(
        np.mean([d[-1] for d in lib.demos["ab"]], 0) - np.mean([d[0] for d in lib.demos["bc"]], 0)
    )
    assert lib.distances[a, b] == pytest.approx(ref)
    assert 0.005 < lib.threshold < 0.1


def test_no_successor_is_an_error():
    demos = toy_demos()
    del demos["ca"]  # nothing starts at C any more: "bc" is a dead end
    with pytest.raises(ValueError, match=r"\['bc'\] have no successor"):
        PrimitiveLibrary(demos, "cartesian", ["x", "y", "z"], dt=0.01, n_basis=12)


def test_save_load_roundtrip(tmp_path, toy_library):
    path = tmp_path / "lib.npz"
    toy_library.save(path)
    lib = PrimitiveLibrary.load(path)
    assert lib.names == toy_library.names
    np.testing.assert_array_equal(lib.transitions, toy_library.transitions)
    for n in lib.names:
        np.testing.assert_array_equal(lib.promps[n].mu_w_, toy_library.promps[n].mu_w_)
        np.testing.assert_array_equal(lib.promps[n].sigma_w_, toy_library.promps[n].sigma_w_)
        assert len(lib.demos[n]) == len(toy_library.demos[n])
    assert load_library(str(path)).names == lib.names
    np.load(path, allow_pickle=False)  # pickle-free


def test_load_rejects_foreign_and_corrupt(tmp_path, toy_library):
    foreign = tmp_path / "foreign.npz"
    np.savez(foreign, x=np.zeros(3))
    with pytest.raises(ValueError, match="not a probseg file"):
        PrimitiveLibrary.load(foreign)
    corrupt = tmp_path / "corrupt.npz"
    good = tmp_path / "good.npz"
    toy_library.save(good)
    corrupt.write_bytes(good.read_bytes()[:200])
    with pytest.raises(ValueError, match="corrupt"):
        PrimitiveLibrary.load(corrupt)
    with pytest.raises(ValueError, match="does not exist"):
        PrimitiveLibrary.load(tmp_path / "missing.npz")


def test_schema_version_checked(tmp_path, toy_library, monkeypatch):
    import probseg.library as L

    path = tmp_path / "lib.npz"
    monkeypatch.setattr(L, "SCHEMA_VERSION", 99)
    toy_library.save(path)
    monkeypatch.setattr(L, "SCHEMA_VERSION", 1)
    with pytest.raises(ValueError, match="schema version 99"):
        PrimitiveLibrary.load(path)


def test_library_from_demo_folder(tmp_path):
    demos = toy_demos(n_demos=3)
    for name, items in demos.items():
        (tmp_path / name).mkdir()
        for i, y in enumerate(items):
            if i % 2:
                np.save(tmp_path / name / f"d{i}.npy", y)
            else:
                np.savetxt(
                    tmp_path / name / f"d{i}.csv", y, delimiter=",", header="x,y,z", comments=""
                )
    (tmp_path / "meta.json").write_text(json.dumps({"dt": 0.01, "space": "cartesian"}))
    lib = library_from_folder(tmp_path, n_basis=12)
    assert lib.names == sorted(demos)
    assert lib.dof_names == ["x", "y", "z"] and lib.dt == 0.01
    np.testing.assert_allclose(lib.demos["ab"][0], demos["ab"][0], atol=1e-12)
    assert load_library(str(tmp_path), n_basis=12).names == lib.names


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(demos={}), "non-empty"),
        (dict(demos={"a": [np.zeros((30, 3))]}), "at least 2 demonstrations"),
        (dict(demos={"a": [np.zeros((30, 3)), np.zeros((5, 3))]}), "at least 12 steps"),
        (dict(demos={"a": [np.zeros((30, 3)), np.zeros((30, 2))]}), "3 DoFs"),
        (dict(demos={"a": [np.zeros((30, 3)), np.full((30, 3), np.inf)]}), "finite"),
        (dict(space="task"), "space must be one of"),
        (dict(dt=-1.0), "dt must be"),
        (dict(threshold=0.0), "threshold must be"),
    ],
)
def test_bad_input(kwargs, match):
    args = dict(
        demos=toy_demos(n_demos=2),
        space="cartesian",
        dof_names=["x", "y", "z"],
        dt=0.01,
        n_basis=12,
    )
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        PrimitiveLibrary(**args)


def test_unknown_library_name():
    with pytest.raises(KeyError, match="unknown library"):
        load_library("no-such-library")


def _joint_demos(d=4):
    """The toy primitives as ``d`` joint angles in degrees (a person's, no robot)."""
    mix = 50.0 * np.random.default_rng(1).standard_normal((3, d))
    return {k: [10.0 + y @ mix for y in v] for k, v in toy_demos(n_demos=6).items()}


def test_a_joint_library_without_robot_stitches_in_its_joint_space():
    from probseg.kinematics import IdentityKinematics
    from probseg.stitch import stitch

    names = ["lhip", "rhip", "lknee", "rknee"]
    lib = PrimitiveLibrary(_joint_demos(), "joint", names, dt=0.01, n_basis=12)
    assert lib.robot is None and not lib.has_cartesian
    # no forward kinematics is made up: the library's own space, by the identity
    kin = lib.kinematics()
    assert isinstance(kin, IdentityKinematics) and kin.n_joints == 4
    with pytest.raises(ValueError, match="records no robot"):
        lib.kinematics(require_robot=True)
    ds = stitch(lib, 6, seed=0)
    assert len(ds) == 6 and ds.dof_names["joint"] == names
    # the "cartesian" view beside the joint one holds the same numbers, and the
    # data set says it came from the identity, not from a robot
    for j, c in zip(ds.trajectories("joint"), ds.trajectories("cartesian"), strict=True):
        assert j.shape[1] == 4
        np.testing.assert_array_equal(j, c)
    assert ds.meta["robot"] == "identity:4"
    assert all(len(lab) == len(b) + 1 for lab, b in zip(ds.labels, ds.boundaries, strict=True))
    # the same seed gives the same tasks
    np.testing.assert_array_equal(
        stitch(lib, 6, seed=0).view_array("joint"), ds.view_array("joint")
    )


def test_which_libraries_have_a_cartesian_space(toy_library):
    assert toy_library.has_cartesian
    assert toy_library.kinematics(require_robot=True).n_joints == 3
    named = PrimitiveLibrary(
        _joint_demos(), "joint", list("abcd"), dt=0.01, n_basis=12, robot="some_robot"
    )
    assert named.has_cartesian  # its robot's forward kinematics map it to x y z
