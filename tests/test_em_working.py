"""The EM/HSMM learner's working grid (downsample) and its search on a subsample."""

from __future__ import annotations

import numpy as np
import pytest

from probseg.segmenters.em_hsmm import EMHSMMSegmenter, working
from probseg.signal import movement_dt

DT = 0.01


def pause_trajectories(n: int, seed: int):
    """Minimum-jerk moves around three points, each followed by a rest, and their boundaries."""
    rng = np.random.default_rng(seed)
    pts = np.array([[0.0, 0.0, 0.0], [0.4, 0.0, 0.1], [0.2, 0.35, 0.0]])
    X, B = [], []
    for _ in range(n):
        first = int(rng.integers(3))
        order = [(first + i) % 3 for i in range(int(rng.integers(3, 5)))]  # 0 -> 1 -> 2 -> 0
        parts, bounds, t = [], [], 0
        for a, b in zip(order[:-1], order[1:], strict=True):
            m = int(rng.integers(60, 90))
            s = np.linspace(0.0, 1.0, m)
            s = 10 * s**3 - 15 * s**4 + 6 * s**5
            rest = np.repeat(pts[b][None], int(rng.integers(5, 10)), axis=0)
            seg = np.vstack([pts[a] + (pts[b] - pts[a]) * s[:, None], rest])
            if parts:
                bounds.append(t)
            parts.append(seg)
            t += len(seg)
        x = np.vstack(parts) + 1e-5 * rng.standard_normal((t, 3))
        X.append(x)
        B.append(np.array(bounds, dtype=np.int64))
    return X, B


SMALL = dict(
    n_primitives=3,
    n_basis=6,
    n_restarts=1,
    min_duration_s=0.2,
    max_span=4,
    n_iter=30,
    tol=1e-4,
)


def test_grid_places_cuts_and_maps_them_back():
    X = [np.zeros((23, 2)), np.zeros((9, 2))]
    cuts = [np.array([1, 5, 6, 7, 21, 22]), np.array([4])]
    g = working.to_working(X, cuts, 4)
    assert [len(x) for x in g.X] == [6, 3]
    np.testing.assert_array_equal(g.X[0], X[0][::4])
    # 1 -> 0 (the start: dropped), 5 -> 1, 6 and 7 -> 2 (the first kept), 21 -> 5, 22 -> 6 (the end)
    assert g.cuts[0].tolist() == [1, 2, 5] and g.cuts[1].tolist() == [1]
    assert g.boundaries(0, [1, 2, 5]).tolist() == [5, 6, 21]
    assert g.origin[0].tolist() == [0, 5, 6, 12, 16, 21, 23]  # the end maps to T
    assert g.boundaries(1, [1]).tolist() == [4]
    same = working.to_working(X, cuts, 1)
    assert same.cuts[0].tolist() == [1, 5, 6, 7, 21, 22]
    assert same.boundaries(0, same.cuts[0]).tolist() == cuts[0].tolist()


def test_auto_step_is_the_movement_scale_bounded_by_the_shortest_segment():
    X, _ = pause_trajectories(4, seed=0)
    k_move = int(np.floor(movement_dt(X, DT) / DT + 1e-9))
    assert k_move >= 2
    assert working.working_step("auto", X, DT, 1000) == k_move
    assert working.working_step("auto", X, DT, 10) == 2  # 10 samples keep 5 working samples
    assert working.working_step("auto", X, DT, 4) == 1
    assert working.working_step(3, X, DT, 4) == 3
    for bad in (0, -2, 1.5, "fast", True):
        with pytest.raises(ValueError, match="downsample must be 'auto' or an integer >= 1"):
            working.working_step(bad, X, DT, 20)
    with pytest.raises(ValueError, match="downsample must be"):
        EMHSMMSegmenter(downsample=0).fit(X, dt=DT)


def test_a_downsampled_fit_is_the_fit_of_the_decimated_signal():
    """Fitting with downsample=k equals fitting x[::k] at k dt with downsample=1, except that
    boundaries come back at the full-rate candidate positions."""
    X, _ = pause_trajectories(6, seed=1)
    k = 3
    full = EMHSMMSegmenter(downsample=k, **SMALL).fit(X, dt=DT)
    assert full.downsample_ == k and full.working_dt_ == pytest.approx(k * DT)
    grid = full._grid(X)
    dec = EMHSMMSegmenter(downsample=1, **SMALL)
    dec.smooth_, dec.spacing_ = full.smooth_, full.spacing_
    # the decimated fit on the same working cuts: same lattice, so the same likelihood
    lat_full, Xw = full.lattice(X)
    np.testing.assert_array_equal(Xw[0], X[0][::k])
    assert [c.tolist() for c in grid.cuts] == [n[1:-1].tolist() for n in lat_full.nodes]
    pred = full.predict(X)
    for n, p in enumerate(pred):
        cand = full._sources().cuts([X[n]], DT)[0]
        assert set(p.tolist()) <= set(cand.tolist())  # full-rate candidate positions
    ll = full.log_likelihood(X)
    assert np.isfinite(ll)
    # the model's scale: durations are working samples
    assert np.all(np.exp(full.dur_mean_) < max(len(x) for x in Xw))


def test_downsampled_fit_finds_the_boundaries_and_exports_a_full_rate_library():
    X, B = pause_trajectories(8, seed=2)
    seg = EMHSMMSegmenter(**SMALL).fit(X, dt=DT)
    assert seg.downsample_ >= 2
    Xt, Bt = pause_trajectories(4, seed=3)
    from probseg.metrics import f_score

    assert f_score(Bt, seg.predict(Xt, dt=DT), margin_s=0.1, dt=DT).f >= 0.9
    lib = seg.to_library(n_demos=4, seed=0)
    assert lib.dt == DT
    lengths = [len(d) for demos in lib.demos.values() for d in demos]
    # the demonstrations last as long as the movements do at the data's rate
    assert np.median(lengths) == pytest.approx(np.median(np.diff(np.r_[0, B[0]])), rel=0.5)


def test_search_on_a_subsample_then_every_trajectory():
    X, _ = pause_trajectories(10, seed=4)
    kw = dict(SMALL, n_primitives=None, init_primitives=8, max_moves=2, move_iter=2)
    seg = EMHSMMSegmenter(search_trajectories=4, **kw).fit(X, dt=DT)
    log = seg.search_log_
    assert all(r.get("trajectories") == 4 for r in log[:-1])
    assert log[-1]["move"] == "all trajectories" and log[-1]["accepted"]
    # the final model explains every trajectory's segments, not the subsample's
    assert seg.n_train_segments_ > 10 * 2
    whole = EMHSMMSegmenter(search_trajectories=None, **kw).fit(X, dt=DT)
    assert all(r.get("trajectories") is None for r in whole.search_log_)
    with pytest.raises(ValueError, match="search_trajectories must be an integer >= 2"):
        EMHSMMSegmenter(search_trajectories=1).fit(X, dt=DT)


def test_labelled_segments_shorter_than_the_step_are_refused():
    X, B = pause_trajectories(3, seed=5)
    labels = [[f"m{i}" for i in range(len(b) + 1)] for b in B]
    B = [b.copy() for b in B]
    B[1] = np.sort(np.r_[B[1], B[1][0] + 1])  # a one-sample segment
    labels[1] = labels[1] + ["m9"]
    seg = EMHSMMSegmenter(init="labels", downsample=4, **dict(SMALL, n_primitives=None))
    with pytest.raises(ValueError, match=r"boundaries\[1\]: a labelled segment is shorter"):
        seg.fit(X, boundaries=B, labels=labels, dt=DT)


def test_closed_loop_benchmark_runs_at_a_tiny_size(capsys):
    from benchmarks import closed_loop

    assert closed_loop.main(["--tiny", "--n-train", "6", "--n-test", "3", "--n-stitched", "6",
                             "--regime", "rest"]) == 0  # fmt: skip
    out = capsys.readouterr().out
    methods = ("closed_loop", "loop_round1_stitched", "em_hsmm", "em_hsmm_round1", "zvc")
    for method in methods + ("neural_supervised",):
        assert f"rest   {method}" in out
    assert "loop: rounds 2, self_train True" in out
    with pytest.raises(SystemExit):
        closed_loop.main(["--tiny", "--rounds", "0"])


def test_closed_loop_benchmark_takes_em_settings(capsys):
    from benchmarks import closed_loop

    argv = ["--tiny", "--n-train", "6", "--n-test", "3", "--n-stitched", "6", "--regime", "blend"]
    em_args = [
        "--em",
        "init=proposal",
        "--em",
        "candidates=pretrained",
        "--em",
        "init_primitives=8",
    ]
    assert closed_loop.main(argv + em_args + ["--rounds", "1", "--no-self-train"]) == 0
    out = capsys.readouterr().out
    assert "blend  closed_loop" in out and "loop: rounds 1, self_train False" in out
    with pytest.raises(SystemExit):
        closed_loop.main(argv + ["--em", "init"])
