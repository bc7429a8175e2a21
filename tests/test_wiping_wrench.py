"""benchmarks.wiping_wrench on a small MATLAB file of the same layout."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.io as sio

from benchmarks import wiping_wrench as ww
from probseg.recordings import load_recordings


def _mat(path, n=2, bad_rows=False, labels_short=False):
    rng = np.random.default_rng(0)
    demos, states = [], []
    for i in range(n):
        t = 60 + 10 * i
        x = rng.standard_normal((12 if bad_rows else 13, t))
        s = np.repeat([1, 2, 3], [20, 25, t - 45])
        demos.append({"name": f"d{i}", "dt": 0.01 + 0.001 * i, "X": x})
        states.append(s[:-1] if labels_short else s)
    rec = np.empty(n, dtype=object)
    for i, d in enumerate(demos):
        rec[i] = d
    st = np.empty(n, dtype=object)
    for i, s in enumerate(states):
        st[i] = s
    sio.savemat(str(path), {"proc_data": rec, "True_states": st})
    return demos, states


def test_reads_positions_then_the_chosen_channels(tmp_path):
    demos, states = _mat(tmp_path / "w.mat")
    rs = ww.read_wiping(tmp_path / "w.mat", ["force"])
    assert rs.dof_names == ["x", "y", "z", "fx", "fy", "fz"] and rs.space == "cartesian"
    for r, d, s in zip(rs.recordings, demos, states, strict=True):
        np.testing.assert_array_equal(r.data, d["X"][[0, 1, 2, 7, 8, 9]].T)
        assert r.dt == pytest.approx(d["dt"])
        assert r.segments == [(0, 20, "phase1"), (20, 45, "phase2"), (45, len(s), "phase3")]
    assert rs.dt == pytest.approx(np.median([d["dt"] for d in demos]))
    both = ww.read_wiping(tmp_path / "w.mat", ["force", "torque"])
    np.testing.assert_array_equal(both.recordings[0].data[:, 6:], demos[0]["X"][10:13].T)
    assert ww.read_wiping(tmp_path / "w.mat", []).dof_names == ["x", "y", "z"]
    # the command writes a folder that loads back with the same content
    out = tmp_path / "folder"
    assert ww.main([str(tmp_path / "w.mat"), str(out)]) == 0
    back = load_recordings(out)
    assert back.names == rs.names and back.dof_names == rs.dof_names
    np.testing.assert_allclose(back.recordings[1].data, rs.recordings[1].data)
    assert back.recordings[1].segments == rs.recordings[1].segments


def test_bad_files_and_channels(tmp_path, capsys):
    with pytest.raises(FileNotFoundError, match="no such file"):
        ww.read_wiping(tmp_path / "absent.mat")
    (tmp_path / "foreign.mat").write_text("not a MATLAB file")
    with pytest.raises(ValueError, match="not a readable MATLAB v5 file"):
        ww.read_wiping(tmp_path / "foreign.mat")
    sio.savemat(str(tmp_path / "other.mat"), {"Data": np.zeros(3)})
    with pytest.raises(ValueError, match="'proc_data' and 'True_states'"):
        ww.read_wiping(tmp_path / "other.mat")
    _mat(tmp_path / "rows.mat", bad_rows=True)
    with pytest.raises(ValueError, match="expected \\(13, T\\)"):
        ww.read_wiping(tmp_path / "rows.mat")
    _mat(tmp_path / "short.mat", labels_short=True)
    with pytest.raises(ValueError, match="labels for"):
        ww.read_wiping(tmp_path / "short.mat")
    _mat(tmp_path / "ok.mat")
    with pytest.raises(ValueError, match="channels must be a subset"):
        ww.read_wiping(tmp_path / "ok.mat", ["quaternion"])
    assert ww.main([str(tmp_path / "absent.mat"), str(tmp_path / "o")]) == 2
    assert "error:" in capsys.readouterr().err
