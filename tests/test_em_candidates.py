"""Candidate sources of the EM/HSMM learner and its semi-supervised start.

Constructed signals with known cuts (a stop between two reaches; a blended
corner, where two reaches overlap and the speed stays high), the union rules
checked on hand-made lists, a model-file source from a tiny neural detector
(its peaks recomputed from its own ``predict_proba``), save/load without the
original file, the labelled start against its closed form and on planted data,
and the errors of bad input.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from probseg.metrics import f_score
from probseg.segmenters.base import Segmenter, get_segmenter
from probseg.segmenters.em_hsmm import EMHSMMSegmenter, em
from probseg.segmenters.em_hsmm import candidates as cand
from probseg.signal import normalised_speed, peaks_to_boundaries, select_spaced
from probseg.stitch import StitchConfig, stitch

SMOOTH, SPACING, THRESHOLD = 3.0, 10, 0.3
FAST = {
    "init_primitives": 12,
    "init_trajectories": 20,
    "n_basis": 8,
    "max_span": 6,
    "n_iter": 20,
    "tol": 1e-3,
    "n_restarts": 1,
    "move_iter": 2,
    "max_moves": 2,
}


def min_jerk(a, b, n):
    s = np.linspace(0.0, 1.0, n)[:, None]
    return np.asarray(a) + (np.asarray(b) - np.asarray(a)) * (10 * s**3 - 15 * s**4 + 6 * s**5)


def blended_corner(n=100, overlap=40):
    """Along x, then along y, the second reach starting ``overlap`` samples early.

    The displacements add (as in StitchMP's blend regime); the boundary is the
    middle of the overlap.
    """
    t = 2 * n - overlap
    x = np.zeros((t, 2))
    x[:n, 0] = min_jerk([0.0], [1.0], n)[:, 0]
    x[n:, 0] = 1.0
    start = n - overlap
    x[start:, 1] = min_jerk([0.0], [1.0], n)[:, 0]
    return x, start + overlap // 2


def near(cuts, b, tol):
    return len(cuts) > 0 and int(np.min(np.abs(np.asarray(cuts) - b))) <= tol


@pytest.fixture(scope="module")
def toy_data(toy_library):
    cfg = StitchConfig(regime="rest", n_primitives=(3, 4))
    ds = stitch(toy_library, 30, seed=3, config=cfg, dtype=np.float64)
    return ds[:20], ds[20:]


# ------------------------------------------------------------------ sources
def test_speed_source_is_the_former_rule():
    """Speed minima under the threshold, accepted from the lowest speed up with spacing."""
    rng = np.random.default_rng(0)
    x = np.cumsum(rng.standard_normal((400, 3)), axis=0)
    x = np.apply_along_axis(lambda c: np.convolve(c, np.ones(15) / 15, "same"), 0, x)
    s = normalised_speed(x, SMOOTH)
    ref = peaks_to_boundaries(-s, threshold=-THRESHOLD, min_distance=1)
    ref = ref[(ref >= SPACING) & (ref <= len(x) - SPACING)]
    ref = select_spaced(ref, np.argsort(s[ref], kind="stable"), SPACING, 7)
    got = cand.candidate_cuts(x, THRESHOLD, SPACING, SMOOTH, 7)
    assert len(ref) == 7
    np.testing.assert_array_equal(got, ref)


def test_stop_is_found_by_speed_and_kinematic():
    x = np.vstack([min_jerk([0, 0], [1, 0], 100), min_jerk([1, 0], [1, 1], 100)])
    for name in ("speed", "kinematic"):
        src = cand.CandidateSources([name], THRESHOLD, SPACING, SMOOTH, 40)
        assert near(src.cuts([x])[0], 100, 2), name


def test_blended_corner_kinematic_finds_it_speed_does_not():
    x, b = blended_corner()
    speed = cand.CandidateSources(["speed"], THRESHOLD, SPACING, SMOOTH, 40).cuts([x])[0]
    kin = cand.CandidateSources(["kinematic"], THRESHOLD, SPACING, SMOOTH, 40).cuts([x])[0]
    assert not near(speed, b, 10), speed
    assert near(kin, b, 3), kin
    # the speed at the corner stays high: no speed minimum under the threshold there
    assert normalised_speed(x, SMOOTH)[b] > THRESHOLD


def test_grid_is_every_spacing_ranked_coarse_to_fine():
    g = cand.grid_points(100, 10)
    np.testing.assert_array_equal(np.sort(g), np.arange(10, 100, 10))
    # the multiples of 8 spacings, then of 4, of 2, then the odd ones, left to right
    np.testing.assert_array_equal(g, [80, 40, 20, 60, 10, 30, 50, 70, 90])
    # a cap keeps a coarser regular grid
    src = cand.CandidateSources(["grid"], THRESHOLD, 10, SMOOTH, 4)
    np.testing.assert_array_equal(src.cuts([np.zeros((100, 1))])[0], [20, 40, 60, 80])


def test_union_interleaves_by_rank_with_spacing_and_cap():
    a = np.array([50, 12, 80])  # ranked lists, best first
    b = np.array([55, 30, 95, 3])
    # rank 0: 50, then 55 (too close to 50); rank 1: 12, 30; rank 2: 80, 95 is too
    # close to the end (t - spacing = 90); rank 3: 3 too close to the start
    np.testing.assert_array_equal(cand.select_cuts([a, b], 100, 10, 40), [12, 30, 50, 80])
    np.testing.assert_array_equal(cand.select_cuts([a, b], 100, 10, 3), [12, 30, 50])
    # forced cuts first, exempt from spacing and cap; the others keep their distance
    got = cand.select_cuts([a, b], 100, 10, 3, forced=np.array([51, 53, 97]))
    np.testing.assert_array_equal(got, [51, 53, 97])
    got = cand.select_cuts([a, b], 100, 10, 5, forced=np.array([51, 53]))
    np.testing.assert_array_equal(got, [12, 30, 51, 53, 80])


def test_list_of_sources_is_the_union():
    x, b = blended_corner()
    one = cand.CandidateSources(["kinematic", "grid"], THRESHOLD, SPACING, SMOOTH, 400)
    got = one.cuts([x])[0]
    assert np.all(np.diff(got) >= SPACING)
    assert near(got, b, 3)
    # a dense enough grid and spacing: every grid point is within spacing of a cut
    grid = cand.grid_points(len(x), SPACING)
    assert all(np.min(np.abs(got - g)) < SPACING for g in grid)
    assert cand.parse_sources(["speed", "kinematic", "speed"]) == (["speed", "kinematic"], None)


# ------------------------------------------------------------- model source
@pytest.fixture(scope="module")
def proposal_file(toy_data, tmp_path_factory):
    from probseg.segmenters.neural import NeuralSegmenter

    train, _ = toy_data
    seg = NeuralSegmenter(**NeuralSegmenter._get_test_params()).fit(train)
    path = tmp_path_factory.mktemp("proposal") / "neural.npz"
    seg.save(path)
    return path


def test_model_file_source_takes_the_peaks_of_predict_proba(proposal_file, toy_data):
    _, test = toy_data
    X = test.trajectories("cartesian")
    model = Segmenter.load(proposal_file)
    proba = model.predict_proba(X, dt=test.dt)
    seg, blob = cand.load_proposal(proposal_file)
    assert blob == proposal_file.read_bytes()
    src = cand.CandidateSources([], THRESHOLD, SPACING, SMOOTH, 200, proposal=seg)
    hybrid = cand.CandidateSources(["speed"], THRESHOLD, SPACING, SMOOTH, 200, proposal=seg)
    got = src.cuts(X, dt=test.dt)
    both = hybrid.cuts(X, dt=test.dt)
    n_peaks = 0
    for x, p, c, h in zip(X, proba, got, both, strict=True):
        peaks = peaks_to_boundaries(p, threshold=0.05, min_distance=1)
        peaks = peaks[(peaks >= SPACING) & (peaks <= len(x) - SPACING)]
        ref = select_spaced(peaks, np.argsort(-p[peaks], kind="stable"), SPACING)
        np.testing.assert_array_equal(c, ref)
        n_peaks += len(ref)
        speed = cand.candidate_cuts(x, THRESHOLD, SPACING, SMOOTH, 200)
        # the hybrid holds every speed minimum and every peak, up to the spacing
        for v in np.concatenate([speed, ref]):
            assert np.min(np.abs(h - v)) < SPACING
    assert n_peaks > 0


def test_model_file_is_kept_in_the_saved_em_model(proposal_file, toy_data, tmp_path):
    train, test = toy_data
    moved = tmp_path / "proposal.npz"
    moved.write_bytes(proposal_file.read_bytes())
    seg = EMHSMMSegmenter(candidates=["speed", str(moved)], **FAST)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # tiny settings: EM may stop before converging
        seg.fit(train)
    assert seg.proposal_model_.tobytes() == proposal_file.read_bytes()
    pred = seg.predict(test)
    proba = seg.predict_proba(test)
    seg.save(tmp_path / "em.npz")
    moved.unlink()  # the saved model must not need the original file
    back = Segmenter.load(tmp_path / "em.npz")
    assert back.candidates == ["speed", str(moved)]
    for a, b in zip(back.predict(test), pred, strict=True):
        np.testing.assert_array_equal(a, b)
    for a, b in zip(back.predict_proba(test), proba, strict=True):
        np.testing.assert_allclose(a, b)


def test_save_load_round_trip_kinematic(toy_data, tmp_path):
    train, test = toy_data
    seg = EMHSMMSegmenter(candidates="kinematic", max_candidates=80, **FAST)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        seg.fit(train)
    seg.save(tmp_path / "em.npz")
    back = Segmenter.load(tmp_path / "em.npz")
    assert back.candidates == "kinematic" and back.proposal_model_ is None
    lat_a, _ = seg.lattice(test)
    lat_b, _ = back.lattice(test)
    for a, b in zip(lat_a.nodes, lat_b.nodes, strict=True):
        np.testing.assert_array_equal(a, b)
    assert back.log_likelihood(test) == pytest.approx(seg.log_likelihood(test), rel=1e-12)
    labels = seg.predict_labels(test)
    assert back.predict_labels(test) == labels


# ---------------------------------------------------------- semi-supervised
def _label_priors() -> em.Priors:
    return em.Priors(
        cov_strength=2.0,
        cov_target=np.full(2, 1e-3),
        pseudocount=0.5,
        noise_floor=np.full(2, 1e-4),
        dur_std_floor=0.02,
        n_basis=4,
    )


def test_init_from_labels_is_the_closed_form():
    rng = np.random.default_rng(1)
    X = [rng.standard_normal((60, 2)), rng.standard_normal((50, 2))]
    boundaries = [np.array([20, 45]), np.array([30])]
    labels = [[0, 1, 0], [1, 0]]
    priors = _label_priors()
    p = em.init_from_labels(X, boundaries, labels, 2, priors)
    # segment lengths: label 0: 20, 15, 20; label 1: 25, 30
    np.testing.assert_allclose(p.dur_mean, [np.log([20, 15, 20]).mean(), np.log([25, 30]).mean()])
    np.testing.assert_allclose(p.dur_std[1], np.log([25, 30]).std())
    # first labels: 0, 1; transitions 0->1, 1->0, 1->0; Dirichlet MAP with c = 0.5
    np.testing.assert_allclose(np.exp(p.log_pi), [1.5 / 3, 1.5 / 3])
    np.testing.assert_allclose(np.exp(p.log_a), [[0.5 / 2, 1.5 / 2], [2.5 / 3, 0.5 / 3]])
    with pytest.raises(ValueError, match=r"labels\[1\] has 3 entries for 2 segments"):
        em.init_from_labels(X, boundaries, [[0, 1, 0], [1, 0, 1]], 2, priors)


def test_init_from_labels_leaves_out_segments_labelled_minus_one():
    rng = np.random.default_rng(1)
    X = [rng.standard_normal((60, 2)), rng.standard_normal((50, 2))]
    priors = _label_priors()
    # trajectory 0: label 0 (20), left out (25), label 1 (15); trajectory 1: 1 (30), 0 (20)
    p = em.init_from_labels(
        X, [np.array([20, 45]), np.array([30])], [[0, -1, 1], [1, 0]], 2, priors
    )
    np.testing.assert_allclose(p.dur_mean, [np.log(20), np.log([15, 30]).mean()])
    # first labels 0, 1; transitions 0->1 (the neighbours of the left-out segment meet), 1->0
    np.testing.assert_allclose(np.exp(p.log_a), [[0.5 / 2, 1.5 / 2], [1.5 / 2, 0.5 / 2]])


def test_semi_supervised_leaves_out_a_label_seen_once(toy_data):
    train, test = toy_data
    labels = [list(lab) for lab in train.labels]
    labels[0][0] = "seen_once"
    X = train.trajectories("cartesian")
    seg = EMHSMMSegmenter(init="labels", **{**FAST, "max_span": 8})
    with pytest.warns(UserWarning, match=r"\['seen_once'\] have fewer than 2 segments"):
        seg.fit(X, boundaries=train.boundaries, labels=labels, dt=train.dt)
    assert "seen_once" not in seg.primitive_names
    assert sorted(seg.primitive_names) == sorted({s for lab in labels[1:] for s in lab})
    f = f_score(test.boundaries, seg.predict(test), margin_s=0.1, dt=test.dt)
    assert f.f >= 0.9, f


def test_semi_supervised_recovers_planted_labels_and_boundaries(toy_data):
    train, test = toy_data
    seg = EMHSMMSegmenter(init="labels", **{**FAST, "max_span": 8})
    seg.fit(train)
    assert sorted(seg.primitive_names) == sorted({s for lab in train.labels for s in lab})
    pred = seg.predict(test)
    f = f_score(test.boundaries, pred, margin_s=0.1, dt=test.dt)
    assert f.f >= 0.95, f
    labels = seg.predict_labels(test)
    agree = [
        a == b
        for p, b, lab, truth in zip(pred, test.boundaries, labels, test.labels, strict=True)
        if len(p) == len(b)
        for a, b in zip(lab, truth, strict=True)
    ]
    assert len(agree) >= 0.8 * sum(len(lab) for lab in test.labels)
    assert np.mean(agree) >= 0.95
    # unsupervised (the default) ignores the labels: names p0, p1, ...
    assert EMHSMMSegmenter.supervised is False


def test_semi_supervised_through_fit_recordings(recset):
    seg = EMHSMMSegmenter(init="labels", **{**FAST, "max_span": 8})
    seg.fit_recordings(recset, indices=[0, 1, 2])
    assert sorted(seg.primitive_names) == ["reach", "retract", "wipe"]
    rec = recset.recordings[3]
    f = f_score([rec.boundaries], seg.predict([rec.data], dt=recset.dt), margin=5)
    assert f.f == 1.0


# ---------------------------------------------------------------- bad input
def test_bad_candidate_settings_name_the_input(toy_data, tmp_path):
    train, _ = toy_data
    with pytest.raises(ValueError, match="unknown source 'curvy'"):
        EMHSMMSegmenter(candidates="curvy", **FAST).fit(train)
    with pytest.raises(ValueError, match="unknown source 'curvy'"):
        EMHSMMSegmenter(candidates=["speed", "curvy"], **FAST).fit(train)
    with pytest.raises(ValueError, match="non-empty list"):
        EMHSMMSegmenter(candidates=[], **FAST).fit(train)
    missing = tmp_path / "nothing.npz"
    with pytest.raises(ValueError, match=f"model file {missing} does not exist"):
        EMHSMMSegmenter(candidates=str(missing), **FAST).fit(train)
    with pytest.raises(ValueError, match="given as a str"):
        EMHSMMSegmenter(candidates=tmp_path / "model.npz", **FAST).fit(train)
    with pytest.raises(ValueError, match="at most one model file"):
        EMHSMMSegmenter(candidates=["a.npz", "b.npz"], **FAST).fit(train)
    uni = get_segmenter("uniform").fit(train)
    uni.save(tmp_path / "uniform.npz")
    with pytest.raises(ValueError, match=r"uniform\.npz holds a UniformSegmenter.*no predict"):
        EMHSMMSegmenter(candidates=str(tmp_path / "uniform.npz"), **FAST).fit(train)
    train.save(tmp_path / "data.npz")
    with pytest.raises(ValueError, match=r"data\.npz cannot be used.*not a saved segmenter"):
        EMHSMMSegmenter(candidates=str(tmp_path / "data.npz"), **FAST).fit(train)
    with pytest.raises(ValueError, match="init must be one of"):
        EMHSMMSegmenter(init="random", **FAST).fit(train)
    with pytest.raises(ValueError, match="proposal_threshold"):
        EMHSMMSegmenter(proposal_threshold=1.5, **FAST).fit(train)
    with pytest.raises(ValueError, match="leave n_primitives None"):
        EMHSMMSegmenter(init="labels", n_primitives=3, **FAST).fit(train)
    X = train.trajectories("cartesian")
    with pytest.raises(ValueError, match="init='labels' needs boundaries and labels"):
        EMHSMMSegmenter(init="labels", **FAST).fit(X, dt=train.dt)


def test_bad_data_name_the_input(toy_data):
    train, _ = toy_data
    X = train.trajectories("cartesian")
    short = [X[0], X[1][:15], X[2]]
    with pytest.raises(ValueError, match=r"X\[1\] has 15 samples, fewer than the shortest segment"):
        EMHSMMSegmenter(min_duration_samples=20, **FAST).fit(short, dt=train.dt)
    few = [X[0][:120], X[1][:120]]
    with pytest.raises(ValueError, match="too few candidate segments for n_primitives=40"):
        EMHSMMSegmenter(n_primitives=40, **FAST).fit(few, dt=train.dt)
    seg = EMHSMMSegmenter(candidate_columns=5, **FAST)
    with pytest.raises(ValueError, match="candidate_columns=5 but the trajectories have 3"):
        seg.fit(X, dt=train.dt)


# ---------------------------------------------------------------- benchmark
def test_benchmark_runs_at_a_tiny_size(tmp_path, capsys):
    from benchmarks import em_candidates

    argv = ["--tiny", "--regimes", "blend", "--n-train", "6", "--n-test", "3", "--em-train", "6"]
    argv += ["--em-sources", "speed,labels,pretrained-start", "--neural-epochs", "1"]
    argv += ["--no-progress"]
    argv += ["--out", str(tmp_path), "--csv", str(tmp_path / "rows.csv")]
    assert em_candidates.main(argv) == 0
    text = capsys.readouterr().out
    for source in ("speed", "kinematic", "grid", "model", "speed+model", "labels", "pretrained"):
        assert f"\n{source} " in text
    assert "\npretrained-start " in text
    assert (tmp_path / "neural-blend.npz").is_file()
    rows = (tmp_path / "rows.csv").read_text().splitlines()
    assert len(rows) == 1 + 1 + 6 + 3  # header, neural, six recalls, three EM fits
