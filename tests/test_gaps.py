"""The missing-samples policy (probseg.gaps) in the readers' folder loader and every segmenter."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import interp1d

from probseg.gaps import DEFAULT_MAX_GAP_S, NanPolicy, apply_nan_policy, fill_gaps, gap_runs
from probseg.recordings import load_recordings, save_recordings
from probseg.segmenters.base import Segmenter, get_segmenter
from tests.recording_fixtures import DT, make_recording


def test_gap_runs_lists_each_run_by_column_then_time():
    x = np.zeros((10, 3))
    x[2:4, 0] = np.nan
    x[9, 0] = np.inf
    x[0, 2] = np.nan
    assert gap_runs(x) == [(0, 2, 2), (0, 9, 1), (2, 0, 1)]
    assert gap_runs(np.ones(5)) == []
    assert gap_runs(np.array([np.nan, 1.0, np.nan])) == [(0, 0, 1), (0, 2, 1)]


def test_fill_gaps_matches_scipy_linear_interpolation_inside_and_holds_the_edges():
    rng = np.random.default_rng(0)
    x = rng.standard_normal((40, 2))
    holed = x.copy()
    holed[5:9, 0] = np.nan
    holed[20:21, 1] = np.nan
    holed[:2, 1] = np.nan  # leading gap: holds the first finite value
    holed[-3:, 0] = np.nan  # trailing gap: holds the last finite value
    out = fill_gaps(holed, max_gap=4)
    t = np.arange(40)
    for j in range(2):
        ok = np.isfinite(holed[:, j])
        ref = interp1d(
            t[ok], holed[ok, j], fill_value=(holed[ok, j][0], holed[ok, j][-1]), bounds_error=False
        )(t)
        np.testing.assert_allclose(out[:, j], ref, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(out[np.isfinite(holed)], x[np.isfinite(holed)])
    assert np.isnan(holed).sum() == 4 + 1 + 2 + 3  # the input is not changed


def test_fill_gaps_recovers_a_straight_line_exactly():
    line = np.linspace(-1.0, 2.0, 30)
    holed = line.copy()
    holed[10:15] = np.nan
    np.testing.assert_allclose(fill_gaps(holed, 5), line, atol=1e-12)


def test_gap_longer_than_the_limit_is_refused_with_its_place():
    x = np.ones((50, 2))
    x[30:36, 1] = np.nan
    with pytest.raises(
        ValueError,
        match=r"rec\.csv: a gap of column 1 \('b'\) from sample 30 "
        r"\(0\.6 s\), 6 sample",
    ):
        fill_gaps(x, 5, name="rec.csv", columns=["a", "b"], dt=0.02)
    x[:, 0] = np.nan
    with pytest.raises(ValueError, match="column 0 has no finite sample"):
        fill_gaps(x, 100)


def test_policy_raise_names_the_input_and_the_first_gap():
    x = np.ones((20, 3))
    x[7, 2] = np.nan
    with pytest.raises(ValueError, match=r"trial\.c3d holds missing .* column 2 from sample 7"):
        apply_nan_policy(x, name="trial.c3d")
    assert apply_nan_policy(np.ones((3, 1))).dtype == np.float64


def test_policy_limits_in_samples_and_seconds():
    assert NanPolicy("interpolate", max_gap=3).limit(0.01) == 3
    assert NanPolicy("interpolate", max_gap_s=0.05).limit(0.01) == 5
    assert NanPolicy("interpolate").limit(0.01) == round(DEFAULT_MAX_GAP_S / 0.01)
    assert NanPolicy("interpolate").limit(None) == 0  # no rate: no default length
    with pytest.raises(ValueError, match="max_gap_s needs the sampling period"):
        NanPolicy("interpolate", max_gap_s=0.1).limit(None)
    with pytest.raises(ValueError, match="nan must be one of"):
        NanPolicy("fill")
    with pytest.raises(ValueError, match="not both"):
        NanPolicy("interpolate", max_gap=2, max_gap_s=0.1)
    with pytest.raises(ValueError, match="non-negative"):
        NanPolicy("interpolate", max_gap=-1)
    p = NanPolicy("interpolate", max_gap_s=0.2)
    assert NanPolicy.from_json(p.to_json()) == p
    with pytest.raises(ValueError, match="must be a dict"):
        NanPolicy.from_json([1])


def _signal(rng, n=400):
    """Moves, rests, moves: a trajectory with clear zero-velocity boundaries."""
    t = np.linspace(0, 1, n // 2)
    move = (10 * t**3 - 15 * t**4 + 6 * t**5)[:, None] * np.array([[0.3, 0.1, 0.0]])
    x = np.concatenate([move, np.repeat(move[-1:], 40, 0), move[-1] - move[: n // 2 - 40]])
    return x + 1e-4 * rng.standard_normal(x.shape)


@pytest.mark.parametrize("name", ["uniform", "zvc", "kernelcpd"])
def test_every_segmenter_refuses_nan_by_default_and_interpolates_when_told(name, tmp_path):
    rng = np.random.default_rng(1)
    X = [_signal(rng) for _ in range(3)]
    seg = get_segmenter(name).fit(X, [np.array([200, 240])] * 3, dt=0.01)
    holed = X[0].copy()
    holed[100:104, 1] = np.nan
    with pytest.raises(ValueError, match=r"X\[0\].*finite"):
        seg.predict([holed], dt=0.01)
    seg.set_nan_policy("interpolate", max_gap_s=0.05)
    filled = fill_gaps(holed, 5)
    np.testing.assert_array_equal(seg.predict([holed], dt=0.01)[0], seg.predict([filled])[0])
    too_long = X[0].copy()
    too_long[100:110, 0] = np.nan
    with pytest.raises(ValueError, match=r"X\[0\]: a gap of column 0 from sample 100"):
        seg.predict([too_long], dt=0.01)
    path = tmp_path / "m.npz"
    seg.save(path)
    back = Segmenter.load(path)
    assert back.nan_policy == NanPolicy("interpolate", max_gap_s=0.05)
    np.testing.assert_array_equal(back.predict([holed], dt=0.01)[0], seg.predict([filled])[0])
    # a fit sees the same policy
    get_segmenter(name).set_nan_policy("interpolate", max_gap=4).fit(
        [holed, X[1]], [np.array([200, 240])] * 2, dt=0.01
    )


def test_a_model_without_a_policy_loads_with_the_default(tmp_path):
    seg = get_segmenter("uniform", n_segments=2).fit([np.zeros((50, 2))], dt=0.1)
    seg.save(tmp_path / "u.npz")
    assert Segmenter.load(tmp_path / "u.npz").nan_policy == NanPolicy()


def _folder_with_gap(tmp_path, rows):
    rng = np.random.default_rng(2)
    recs = [make_recording(i, rng) for i in range(2)]
    folder = save_recordings(
        tmp_path / "f", recs, dt=DT, space="cartesian", dof_names=["x", "y", "z"]
    )
    csv = folder / "rec0.csv"
    lines = csv.read_text().splitlines()
    for r in rows:  # line r + 1 is sample r (a header row first)
        cells = lines[r + 1].split(",")
        cells[1] = "nan"
        lines[r + 1] = ",".join(cells)
    csv.write_text("\n".join(lines) + "\n")
    return folder, recs


def test_load_recordings_refuses_a_gap_by_default_and_fills_it_when_told(tmp_path):
    folder, recs = _folder_with_gap(tmp_path, [40, 41, 42])
    with pytest.raises(ValueError, match=r"rec0\.csv: non-finite value nan .* sample 40 .*'y'"):
        load_recordings(folder)
    rs = load_recordings(folder, nan="interpolate", max_gap_s=0.1)
    got = rs.recordings[0].data
    assert np.all(np.isfinite(got))
    exp = np.interp([40, 41, 42], [39, 43], recs[0].data[[39, 43], 1])
    np.testing.assert_allclose(got[40:43, 1], exp, atol=1e-9)
    with pytest.raises(ValueError, match=r"rec0\.csv: a gap of column 1 \('y'\) from sample 40"):
        load_recordings(folder, nan="interpolate", max_gap=2)


def test_cli_segment_refuses_a_gap_by_default_and_interpolates_when_told(tmp_path, capsys):
    from probseg.cli import main

    rng = np.random.default_rng(3)
    X = [_signal(rng) for _ in range(2)]
    model = tmp_path / "zvc.npz"
    get_segmenter("zvc").fit(X, [np.array([200, 240])] * 2, dt=0.01).save(model)
    x = X[0].copy()
    x[50:53, 0] = np.nan
    csv = tmp_path / "run.csv"
    np.savetxt(csv, x, delimiter=",", header="x,y,z", comments="")
    assert main(["segment", "--model", str(model), str(csv)]) == 2
    assert "run.csv" in capsys.readouterr().err
    assert main(["segment", "--model", str(model), str(csv), "--nan", "interpolate"]) == 0
    assert (tmp_path / "run.segments.json").is_file()
    assert main(["segment", "--model", str(model), str(csv), "--max-gap-s", "0.1"]) == 2
    assert "--max-gap-s needs --nan interpolate" in capsys.readouterr().err


def test_compare_real_refuses_a_gap_by_default_and_interpolates_when_told(tmp_path, capsys):
    from benchmarks import compare

    folder, _ = _folder_with_gap(tmp_path, [40, 41])
    args = ["--real", str(folder), "--segmenters", "uniform", "--out", str(tmp_path / "res")]
    args += ["--no-progress", "--no-report"]
    assert compare.main(args) == 2
    assert "rec0.csv: non-finite value" in capsys.readouterr().err
    assert compare.main(args + ["--nan", "interpolate", "--max-gap-s", "0.1"]) == 0
    assert (tmp_path / "res" / "compare.csv").is_file()
    assert compare.main(args + ["--max-gap-s", "0.1"]) == 2
    assert "--max-gap-s needs --nan interpolate" in capsys.readouterr().err
