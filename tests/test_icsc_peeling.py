"""benchmarks.icsc_peeling on small MATLAB files of the same layout."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.io as sio

from benchmarks import icsc_peeling as ip
from probseg.recordings import load_recordings


def _quats(rng, t):
    q = rng.standard_normal(4) + np.cumsum(0.05 * rng.standard_normal((t, 4)), axis=0)
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def _mat(path, n=2, rows=26, labels_short=False, flip_at=(10, 30)):
    rng = np.random.default_rng(0)
    demos, states = [], []
    for i in range(n):
        t = 60 + 10 * i
        x = rng.standard_normal((rows, t))
        if rows == 26:
            for a in (0, 13):
                x[a + 3 : a + 7] = _quats(rng, t).T
        s = np.repeat([1, 2, 3, 2], [15, 20, 10, t - 45])
        demos.append(x)
        states.append(s[:-1] if labels_short else s)
    truth = [d.copy() for d in demos]
    for d in demos:  # the same orientations with their signs flipped on a stretch
        d[3:7, flip_at[0] : flip_at[1]] *= -1
    cells_d, cells_s = np.empty(n, dtype=object), np.empty(n, dtype=object)
    for i in range(n):
        cells_d[i], cells_s[i] = demos[i], states[i]
    sio.savemat(str(path), {"Data_noObj": cells_d, "True_states_noObj": cells_s})
    return truth, states


def test_reads_both_arms_labels_and_continuous_quaternions(tmp_path):
    truth, states = _mat(tmp_path / "p.mat")
    rs, flips = ip.read_peeling(tmp_path / "p.mat")
    assert len(rs.dof_names) == 26 and rs.dof_names[:3] == ["a_x", "a_y", "a_z"]
    assert rs.dof_names[13:16] == ["b_x", "b_y", "b_z"] and rs.dt is None
    assert flips == 4  # two sign changes in each of two recordings
    for r, x, s in zip(rs.recordings, truth, states, strict=True):
        # positions, forces and torques as recorded
        np.testing.assert_array_equal(
            r.data[:, [0, 1, 2, 7, 8, 9, 10, 11, 12]], x[[0, 1, 2, 7, 8, 9, 10, 11, 12]].T
        )
        # the flipped stretch is flipped back (up to one global sign, here none)
        np.testing.assert_allclose(r.data[:, 3:7], x[3:7].T)
        np.testing.assert_allclose(r.data[:, 16:20], x[16:20].T)
        assert r.segments == [
            (0, 15, "phase1"),
            (15, 35, "phase2"),
            (35, 45, "phase3"),
            (45, len(s), "phase2"),
        ]
    pos, _ = ip.read_peeling(tmp_path / "p.mat", ["force", "position"])
    assert pos.dof_names == ["a_x", "a_y", "a_z", "a_fx", "a_fy", "a_fz"] + [
        "b_x",
        "b_y",
        "b_z",
        "b_fx",
        "b_fy",
        "b_fz",
    ]
    out = tmp_path / "folder"
    assert ip.main([str(tmp_path / "p.mat"), str(out)]) == 0
    back = load_recordings(out)
    assert back.names == ["peeling_00", "peeling_01"] and back.dof_names == rs.dof_names
    np.testing.assert_allclose(back.recordings[1].data, rs.recordings[1].data)
    assert back.recordings[1].segments == rs.recordings[1].segments


def test_continuous_quaternions_against_the_angle_between_neighbours():
    rng = np.random.default_rng(1)
    q = _quats(rng, 50)
    signs = np.where(rng.random(50) < 0.3, -1.0, 1.0)
    fixed, n = ip.continuous_quaternions(q * signs[:, None])
    # every row is the same rotation (q or -q) and neighbours are on one hemisphere
    np.testing.assert_allclose(np.abs(np.einsum("ij,ij->i", fixed, q)), 1.0)
    assert np.all(np.einsum("ij,ij->i", fixed[1:], fixed[:-1]) > 0)
    assert n == int(np.count_nonzero(signs[1:] != signs[:-1]))


def test_bad_files_and_channels(tmp_path, capsys):
    with pytest.raises(FileNotFoundError, match="no such file"):
        ip.read_peeling(tmp_path / "absent.mat")
    (tmp_path / "foreign.mat").write_text("not a MATLAB file")
    with pytest.raises(ValueError, match="not a readable MATLAB v5 file"):
        ip.read_peeling(tmp_path / "foreign.mat")
    sio.savemat(str(tmp_path / "other.mat"), {"Data": np.zeros(3)})
    with pytest.raises(ValueError, match="'Data_noObj' and 'True_states_noObj'"):
        ip.read_peeling(tmp_path / "other.mat")
    _mat(tmp_path / "rows.mat", rows=20)
    with pytest.raises(ValueError, match=r"shape \(20, 60\); expected \(26, T\)"):
        ip.read_peeling(tmp_path / "rows.mat")
    _mat(tmp_path / "short.mat", labels_short=True)
    with pytest.raises(ValueError, match="59 labels for 60 samples"):
        ip.read_peeling(tmp_path / "short.mat")
    _mat(tmp_path / "p.mat")
    with pytest.raises(ValueError, match="non-empty subset"):
        ip.read_peeling(tmp_path / "p.mat", ["wrench"])
    assert ip.main([str(tmp_path / "absent.mat"), str(tmp_path / "o")]) == 2
    assert "no such file" in capsys.readouterr().err


def test_one_demonstration(tmp_path):
    rng = np.random.default_rng(2)
    x = rng.standard_normal((26, 40))
    s = np.repeat([1, 4], [25, 15])
    sio.savemat(str(tmp_path / "one.mat"), {"Data_noObj": x, "True_states_noObj": s})
    rs, _ = ip.read_peeling(tmp_path / "one.mat", ["position"])
    assert len(rs) == 1 and rs.recordings[0].segments == [(0, 25, "phase1"), (25, 40, "phase4")]
    np.testing.assert_array_equal(rs.recordings[0].data, x[[0, 1, 2, 13, 14, 15]].T)
