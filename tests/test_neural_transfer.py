"""The neural detector's recordings pipeline: fit_recordings, calibrate, decoding, ensembles."""

from __future__ import annotations

import numpy as np
import pytest
from recording_fixtures import DT, make_recording

from probseg.recordings import Recording, RecordingSet
from probseg.segmenters.neural import parse_transfer
from probseg.simreal import stitch_like


def test_parse_transfer():
    assert parse_transfer("none") == ()
    assert parse_transfer(None) == ()
    assert parse_transfer("all") == (
        "stats",
        "template",
        "smooth",
        "rest",
        "augment",
        "splice",
        "calibrate",
        "finetune",
        "decode",
    )
    assert parse_transfer("calibrate, stats") == ("stats", "calibrate")
    with pytest.raises(ValueError, match="'warp' is unknown"):
        parse_transfer("stats,warp")


TINY = {
    "width": 12,
    "depth": 3,
    "epochs": 3,
    "batch_size": 8,
    "patience": 5,
    "stitched_n": 24,
    "finetune_epochs": 2,
    "threads": 1,
    "val_fraction": 0.25,
}


def test_neural_fit_recordings_end_to_end(recset):
    from probseg.segmenters.neural import NeuralSegmenter

    opts = "stats,rest,augment,calibrate,finetune"
    m = NeuralSegmenter(transfer=opts, features="speed", **TINY)
    m.fit_recordings(recset, [0, 1, 2])
    pred = m.predict([recset.recordings[3].data], dt=DT)
    assert len(pred) == 1 and pred[0].dtype == np.int64
    assert m.calibrated_on_.startswith("3 labelled trajectories")
    assert m.grammar_ is None
    stages = {h["stage"] for h in m.history_}
    assert stages == {"training tcn", "fine-tuning"}
    lab = m.predict_labels([recset.recordings[3].data], dt=DT)[0]
    assert set(lab) <= {"reach", "wipe", "retract"}
    # the same seed gives the same detector
    m2 = NeuralSegmenter(transfer=opts, features="speed", **TINY).fit_recordings(recset, [0, 1, 2])
    np.testing.assert_array_equal(
        m.predict_proba([recset.recordings[3].data], dt=DT)[0],
        m2.predict_proba([recset.recordings[3].data], dt=DT)[0],
    )


def test_neural_calibrate_sets_the_decision_on_given_data(recset):
    from probseg.segmenters.neural import NeuralSegmenter

    m = NeuralSegmenter(transfer="stats", **TINY).fit_recordings(recset, [0, 1, 2])
    assert m.calibrated_on_.startswith("validation split")
    # features="auto": the periodic channels for recordings, the kinematic ones for fit
    assert m.features_ == "periodic" and m.net_.inp.in_channels == 15
    X = [r.data for r in recset.recordings]
    B = [r.boundaries for r in recset.recordings]
    m.calibrate(X, B, dt=DT)
    probs = m.predict_proba(X, dt=DT)
    # the chosen threshold is on the grid and the F it reports is reproducible
    assert m.threshold_ in (0.2, 0.3, 0.4, 0.5, 0.6, 0.7)
    assert 0.0 <= m.calibration_f_ <= 1.0
    assert len(probs) == 4
    with pytest.raises(ValueError, match="one boundary array per trajectory"):
        m.calibrate(X, B[:2], dt=DT)


def test_neural_fit_recordings_bad_input(recset):
    from probseg.segmenters.neural import NeuralSegmenter

    # Cartesian recordings need x y z; joint ones at least the positions asked for
    flat = RecordingSet(
        [Recording(r.name, r.data[:, :1], r.segments) for r in recset.recordings],
        DT,
        "cartesian",
        ["x"],
    )
    with pytest.raises(
        ValueError, match=r"Cartesian positions \(3 columns, then optional.*have 1 column.*\['x'\]"
    ):
        NeuralSegmenter(**TINY).fit_recordings(flat)
    joints = _joint_recordings(d=5)
    with pytest.raises(
        ValueError,
        match=r"position_columns=6 reads the first 6 columns as positions; the data have 5",
    ):
        NeuralSegmenter(position_columns=6, **TINY).fit_recordings(joints)
    with pytest.raises(ValueError, match="at least one training recording"):
        NeuralSegmenter(**TINY).fit_recordings(recset, [])
    with pytest.raises(ValueError, match="transfer option"):
        NeuralSegmenter(transfer="stats,magic", **TINY).fit_recordings(recset)
    with pytest.raises(ValueError, match="decode_scale must be > 0"):
        NeuralSegmenter(decode_scale=0.0, **TINY).fit_recordings(recset)
    # every training recording holds a label of its own, too rare for the library
    rng = np.random.default_rng(3)
    odd = RecordingSet(
        [make_recording(i, rng, extra_label=f"rare{i}") for i in range(3)],
        DT,
        "cartesian",
        ["x", "y", "z"],
    )
    # the rare labels are left out of the templates (as of the sequences): the
    # tasks follow the recordings' order and durations of the labels that remain
    with pytest.warns(UserWarning, match="rare"):
        out = stitch_like(odd, n_tasks=4, options="stats,template", n_basis=12)
    kept = {lab for r in odd.recordings for lab in r.labels if not lab.startswith("rare")}
    assert all(set(labs) <= kept for labs in out.labels)
    orders = {tuple(lab for lab in r.labels if not lab.startswith("rare")) for r in odd.recordings}
    assert all(tuple(labs) in orders for labs in out.labels)
    # so the default pipeline trains on such recordings
    with pytest.warns(UserWarning, match="rare"):
        seg = NeuralSegmenter(**TINY).fit_recordings(odd, [0, 1])
    assert len(seg.predict([odd.recordings[2].data], dt=DT)) == 1
    # a fold whose groups leave no training data cannot be formed at all
    one_group = RecordingSet(
        [Recording(r.name, r.data, r.segments, group="same") for r in recset.recordings], DT
    )
    with pytest.raises(ValueError, match="at least two groups"):
        one_group.folds()


def _joint_recordings(n=4, seed=5, d=5):
    """A person's joint angles (degrees, no robot): ``d`` mixtures of a wiping movement."""
    rng = np.random.default_rng(seed)
    mix = 60.0 * np.random.default_rng(0).standard_normal((3, d))
    recs = []
    for i in range(n):
        r = make_recording(i, rng)
        q = 20.0 + r.data @ mix + 0.05 * rng.standard_normal((r.n_steps, d))
        recs.append(Recording(r.name, q, r.segments, group=r.group))
    return RecordingSet(recs, DT, "joint", [f"q{k}" for k in range(d)])


def test_neural_fit_recordings_on_joint_angles_end_to_end(tmp_path):
    from probseg.segmenters.base import Segmenter
    from probseg.segmenters.neural import NeuralSegmenter, n_features

    rs = _joint_recordings(d=5)
    assert rs.space == "joint" and rs.robot is None
    m = NeuralSegmenter(**TINY).fit_recordings(rs, [0, 1, 2])  # the default transfer
    # every column a position: 3 * 5 + 6 periodic channels, no extra signals
    assert m.position_columns_ == 5 and m.n_dofs_ == 5
    assert m.net_.inp.in_channels == n_features("periodic", 0, positions=5) == 21
    assert {h["stage"] for h in m.history_} == {"training tcn", "fine-tuning"}
    x = rs.recordings[3].data
    pred = m.predict([x], dt=DT)[0]
    labels = m.predict_labels([x], dt=DT)[0]
    assert pred.dtype == np.int64 and len(labels) == len(pred) + 1
    assert set(labels) <= {"reach", "wipe", "retract"}
    p = m.predict_proba([x], dt=DT)[0]
    assert p.shape == (len(x),) and np.all((p >= 0) & (p <= 1))
    m.save(tmp_path / "joint.npz")
    again = Segmenter.load(tmp_path / "joint.npz")
    np.testing.assert_array_equal(again.predict_proba([x], dt=DT)[0], p)
    assert again.predict_labels([x], dt=DT)[0] == labels
    with pytest.raises(ValueError, match="5"):
        m.predict([x[:, :4]], dt=DT)
    # two of the five joints read as extra signals, when asked
    two = NeuralSegmenter(position_columns=3, transfer="stats", **TINY).fit_recordings(
        rs, [0, 1, 2]
    )
    assert two.position_columns_ == 3 and two.net_.inp.in_channels == 15 + 2 * 2
    # one joint angle is a movement too
    one = _joint_recordings(d=1)
    m1 = NeuralSegmenter(transfer="stats,rest,augment", **TINY).fit_recordings(one, [0, 1, 2])
    assert m1.position_columns_ == 1 and m1.net_.inp.in_channels == 9
    assert m1.predict([one.recordings[3].data], dt=DT)[0].dtype == np.int64


def test_fine_tuning_on_joint_recordings_never_turns_them(monkeypatch):
    import probseg.segmenters.neural.recordings as nr
    from probseg.segmenters.neural import NeuralSegmenter

    seen = []
    real = nr.augment

    def spy(x, b, cfg, rng, p=None, space="cartesian"):
        seen.append((space, cfg.rotation_deg, cfg.tilt_deg, np.size(cfg.offset), p))
        return real(x, b, cfg, rng, p, space)

    monkeypatch.setattr(nr, "augment", spy)
    NeuralSegmenter(transfer="stats,finetune", **TINY).fit_recordings(
        _joint_recordings(), [0, 1, 2]
    )
    assert seen and all(s == ("joint", 0.0, 0.0, 5, 5) for s in seen)


def test_cartesian_recordings_read_three_positions_by_default(recset_force):
    from probseg.segmenters.neural import NeuralSegmenter

    auto = NeuralSegmenter(transfer="stats,augment", **TINY).fit_recordings(recset_force, [0, 1, 2])
    told = NeuralSegmenter(transfer="stats,augment", position_columns=3, **TINY)
    told.fit_recordings(recset_force, [0, 1, 2])
    assert auto.position_columns_ == 3
    x = recset_force.recordings[3].data
    np.testing.assert_array_equal(
        auto.predict_proba([x], dt=DT)[0], told.predict_proba([x], dt=DT)[0]
    )


def test_default_fit_recordings_fits_on_the_recordings(recset):
    from probseg.segmenters.base import get_segmenter

    # at the data's rate (fit_rate="data"): the recordings themselves, as they are
    z = get_segmenter("zvc", fit_rate="data").fit_recordings(recset, [0, 1, 2])
    ref = get_segmenter("zvc", fit_rate="data").fit(
        [r.data for r in recset.recordings[:3]],
        [r.boundaries for r in recset.recordings[:3]],
        dt=DT,
    )
    x = recset.recordings[3].data
    np.testing.assert_array_equal(z.predict([x], dt=DT)[0], ref.predict([x], dt=DT)[0])


def _brute_decode(logp, log_pb, seqs, prior, mins, log_dur=None):
    import itertools

    k, t = logp.shape
    best = (-np.inf, None, -1)
    for q, seq in enumerate(seqs):
        n = len(seq)
        for cuts in itertools.combinations(range(1, t), n - 1):
            edges = (0, *cuts, t)
            if any(edges[j + 1] - edges[j] < mins[c] for j, c in enumerate(seq)):
                continue
            sc = prior[q] + sum(log_pb[c_] for c_ in cuts)
            sc += sum(logp[c, edges[j] : edges[j + 1]].sum() for j, c in enumerate(seq))
            if log_dur is not None and log_dur[q] is not None:
                from scipy import stats

                for j in range(n):
                    par = log_dur[q][j]
                    d = edges[j + 1] - edges[j]
                    # density of the length d: that of log d (scipy) times 1/d
                    if len(par) == 2:
                        sc += stats.norm.logpdf(np.log(d), par[0], par[1]) - np.log(d)
                    else:
                        sc += stats.t.logpdf(np.log(d), par[2], par[0], par[1]) - np.log(d)
            if sc > best[0] + 1e-12:
                best = (sc, np.array(cuts, dtype=np.int64), q)
    return best


def test_decode_sequences_against_brute_force():
    from probseg.segmenters.neural import decode_sequences

    rng = np.random.default_rng(4)
    for trial in range(60):
        k, t = 3, int(rng.integers(4, 11))
        logits = rng.standard_normal((k, t)) * 2
        logp = logits - np.log(np.exp(logits).sum(axis=0, keepdims=True))
        log_pb = np.log(rng.uniform(0.01, 1.0, t))
        seqs = [[0, 1, 2], [0, 1, 2, 0], [1]][: 1 + trial % 3]
        prior = np.log(rng.dirichlet(np.ones(len(seqs))))
        mins = rng.integers(1, 3, k)
        want = _brute_decode(logp, log_pb, seqs, prior, mins)
        b, q = decode_sequences(logp, log_pb, seqs, prior, mins)
        if want[1] is None:
            assert q == -1 and len(b) == 0
            continue
        assert q == want[2]
        np.testing.assert_array_equal(b, want[1])
    # no sequence fits: empty answer
    b, q = decode_sequences(np.zeros((2, 3)), np.zeros(3), [[0, 1]], None, [2, 2])
    assert q == -1 and len(b) == 0


def test_decode_sequences_with_duration_prior_against_brute_force():
    from probseg.segmenters.neural import decode_sequences

    rng = np.random.default_rng(5)
    moved = 0
    for trial in range(60):
        k, t = 3, int(rng.integers(5, 12))
        logits = rng.standard_normal((k, t))
        logp = logits - np.log(np.exp(logits).sum(axis=0, keepdims=True))
        log_pb = np.log(rng.uniform(0.01, 1.0, t))
        seqs = [[0, 1, 2], [0, 1, 2, 0], [1]][: 1 + trial % 3]
        prior = np.log(rng.dirichlet(np.ones(len(seqs))))
        mins = rng.integers(1, 3, k)
        # a prior on some sequences only; strong enough to change the answer
        log_dur = [
            None
            if (q + trial) % 4 == 3
            else [
                (np.log(rng.uniform(1, 5)), rng.uniform(0.2, 1.0))
                + (() if (q + trial) % 2 else (float(rng.integers(1, 6)),))
                for _ in seq
            ]
            for q, seq in enumerate(seqs)
        ]
        want = _brute_decode(logp, log_pb, seqs, prior, mins, log_dur)
        b, q = decode_sequences(logp, log_pb, seqs, prior, mins, log_dur)
        plain = _brute_decode(logp, log_pb, seqs, prior, mins)
        if want[1] is None:
            assert q == -1 and len(b) == 0
            continue
        assert q == want[2]
        np.testing.assert_array_equal(b, want[1])
        moved += plain[1] is None or not np.array_equal(plain[1], want[1])
    assert moved >= 10  # the prior matters in these cases
    b, q = decode_sequences(
        np.zeros((2, 3)), np.zeros(3), [[0, 1]], None, [2, 2], [[(0.0, 1.0), (0.0, 1.0)]]
    )
    assert q == -1 and len(b) == 0


def test_neural_decode_follows_the_training_sequences(recset, tmp_path):
    from probseg.segmenters.base import Segmenter
    from probseg.segmenters.neural import NeuralSegmenter

    m = NeuralSegmenter(transfer="stats,decode", **TINY).fit_recordings(recset, [0, 1, 2])
    assert m.grammar_["sequences"] == [["reach", "wipe", "retract"]]
    x = recset.recordings[3].data
    b = m.predict([x], dt=DT)[0]
    # whatever the network says, the decoded segmentation has the training
    # recordings' structure: three segments in their order
    assert len(b) == 2
    assert m.predict_labels([x], dt=DT)[0] == ["reach", "wipe", "retract"]
    path = tmp_path / "decode.npz"
    m.save(path)
    back = Segmenter.load(path)
    np.testing.assert_array_equal(back.predict([x], dt=DT)[0], b)
    # a plain fit forgets the sequences again, and takes the kinematic features
    m.fit([x], [recset.recordings[3].boundaries], [recset.recordings[3].labels], dt=DT)
    assert m.grammar_ is None
    assert m.features_ == "kinematic" and m.net_.inp.in_channels == 10


def test_neural_recordings_pipeline_with_every_stitching_option(recset, tmp_path):
    from probseg.segmenters.base import Segmenter
    from probseg.segmenters.neural import NeuralSegmenter

    opts = "stats,template,smooth,rest,augment,finetune,decode"
    m = NeuralSegmenter(transfer=opts, features="periodic", decode_scale=0.05, **TINY)
    m.fit_recordings(recset, [0, 1, 2])
    assert m.net_.inp.in_channels == 15
    # the duration prior: one (mu, sigma) per segment of the one sequence, in
    # model steps, near the training recordings' own lengths
    (dur,) = m.grammar_["log_dur"]
    lengths = np.array(
        [[e - s for s, e, _ in recset.recordings[i].segments] for i in range(3)], dtype=float
    )
    np.testing.assert_allclose([d[0] for d in dur], np.log(lengths).mean(axis=0), atol=1e-9)
    x = recset.recordings[3].data
    b = m.predict([x], dt=DT)[0]
    assert len(b) == 2
    path = tmp_path / "periodic.npz"
    m.save(path)
    back = Segmenter.load(path)
    assert back.decode_scale == 0.05 and back.features_ == "periodic"
    np.testing.assert_array_equal(back.predict([x], dt=DT)[0], b)
    # without the prior the grammar carries none
    m2 = NeuralSegmenter(transfer="stats,decode", duration_prior=False, **TINY)
    assert "log_dur" not in m2.fit_recordings(recset, [0, 1, 2]).grammar_


def test_transfer_benchmark_end_to_end_and_resume(tmp_path, recset, capsys):
    """benchmarks.transfer at a tiny size: table, per-fold log, resumption."""
    import json

    from benchmarks import transfer as bench
    from probseg.recordings import save_recordings

    folder = tmp_path / "recs"
    save_recordings(folder, list(recset.recordings), dt=DT, dof_names=["x", "y", "z"])
    out = tmp_path / "res"
    args = ["--real", str(folder), "--variants", "paper,stats+decode", "--out", str(out)]
    args += ["--stitched-n", "10", "--epochs", "1", "--param", "width=8", "--param", "depth=2"]
    assert bench.main(args) == 0
    runs = [json.loads(line) for line in (out / "transfer_runs.jsonl").read_text().splitlines()]
    assert len(runs) == 2 * 4  # two variants x four one-recording folds
    assert {tuple(r["test"]) for r in runs} == {(f"rec{i}",) for i in range(4)}
    md = (out / "transfer.md").read_text()
    assert "| paper | kinematic | none |" in md and "| stats+decode |" in md
    # decoded predictions follow the training sequences: two boundaries each
    assert all(len(r["pred"][0]) == 2 for r in runs if r["variant"] == "stats+decode")
    # a rerun takes every fold from the log
    assert bench.main(args) == 0
    assert "0 folds trained" in (out / "transfer.md").read_text()
    assert bench.main(args[:-4] + ["--variants", "nonsense"]) == 2


def test_neural_detector_reads_an_extra_signal(recset_force, tmp_path):
    from probseg.segmenters.neural import NeuralSegmenter, features, n_features

    x = recset_force.recordings[3].data
    for kind in ("kinematic", "periodic"):
        f = features(x, DT, kind)
        assert f.shape == (len(x), n_features(kind, 1))
        # the position channels are those of the positions alone; then the
        # force and its rate of change
        np.testing.assert_array_equal(f[:, : n_features(kind)], features(x[:, :3], DT, kind))
        np.testing.assert_allclose(f[:, -2], x[:, 3], rtol=1e-6)
        np.testing.assert_allclose(f[:, -1], np.gradient(x[:, 3], DT), rtol=1e-5, atol=1e-3)
    with pytest.raises(ValueError, match="Cartesian positions first"):
        features(x[:, :2], DT)
    m = NeuralSegmenter(**TINY).fit_recordings(recset_force, [0, 1, 2])
    assert m.n_dofs_ == 4 and m.net_.inp.in_channels == 15 + 2
    p = m.predict_proba([x], dt=DT)[0]
    with pytest.raises(ValueError, match="4"):
        m.predict([x[:, :3]], dt=DT)
    path = tmp_path / "force.npz"
    m.save(path)
    m2 = NeuralSegmenter.load(path)
    np.testing.assert_array_equal(m2.predict_proba([x], dt=DT)[0], p)
    np.testing.assert_array_equal(m2.predict([x], dt=DT)[0], m.predict([x], dt=DT)[0])


def test_duration_prior_is_the_small_sample_predictive():
    from scipy import stats

    from probseg.segmenters.neural import log_duration_density
    from probseg.segmenters.neural.decoding import slot_log_normals

    index = {"a": 0, "b": 1}
    labels = [["a", "b"], ["a", "b"], ["a", "b"], ["b", "a"]]
    bounds = [np.array([100]), np.array([110]), np.array([90]), np.array([40])]
    lengths = [300, 320, 280, 100]
    got = slot_log_normals(("a", "b"), labels, bounds, lengths, 1.0, index)
    la = np.log([100, 110, 90])
    # Student t with n - 1 = 2 dof, scale s * sqrt(1 + 1/n), s floored at 0.1
    assert got[0][0] == pytest.approx(la.mean()) and got[0][2] == 2.0
    assert got[0][1] == pytest.approx(max(la.std(ddof=1), 0.1) * np.sqrt(4 / 3))
    lb = np.log([200, 210, 190])
    assert got[1][1] == pytest.approx(max(lb.std(ddof=1), 0.1) * np.sqrt(4 / 3))
    # a sequence seen once: normal with the fixed spread
    once = slot_log_normals(("b", "a"), labels, bounds, lengths, 1.0, index)
    assert once == [[pytest.approx(np.log(40)), 0.3], [pytest.approx(np.log(60)), 0.3]]
    assert slot_log_normals(("a",), labels, bounds, lengths, 1.0, index) is None
    # the densities are those of scipy, over d (Jacobian 1/d), and integrate to 1
    d = np.linspace(1, 2000, 400001)
    for par in ([np.log(100), 0.2], [np.log(100), 0.2, 2.0]):
        dens = log_duration_density(np.log(d), par)
        ref = (
            stats.norm.logpdf(np.log(d), par[0], par[1])
            if len(par) == 2
            else stats.t.logpdf(np.log(d), par[2], par[0], par[1])
        ) - np.log(d)
        np.testing.assert_allclose(dens, ref, rtol=1e-10, atol=1e-10)
        assert np.trapezoid(np.exp(dens), d) == pytest.approx(1.0, abs=0.02)
    # heavier tails: a length 50 % above the mean costs far less under the t
    far = np.log(150.0)
    assert (
        log_duration_density(far, [np.log(100), 0.1, 2.0])
        > log_duration_density(far, [np.log(100), 0.1]) + 4
    )


def test_duration_prior_decoding_in_blocks_is_the_same(monkeypatch):
    import probseg.segmenters.neural.decoding as nm

    rng = np.random.default_rng(6)
    t = 400
    logits = rng.standard_normal((3, t))
    logp = logits - np.log(np.exp(logits).sum(axis=0, keepdims=True))
    log_pb = np.log(rng.uniform(0.01, 1.0, t))
    seqs = [[0, 1, 2], [0, 1, 2, 0]]
    log_dur = [
        [(np.log(130), 0.2, 3.0), (np.log(100), 0.3), (np.log(150), 0.1, 1.0)],
        [(np.log(90), 0.3)] * 4,
    ]
    whole = nm.decode_sequences(logp, log_pb, seqs, None, [5, 5, 5], log_dur)
    # a block of 7 elements: under one row of ends at a time
    monkeypatch.setattr(nm, "DECODE_BLOCK_ELEMENTS", 7)
    small = nm.decode_sequences(logp, log_pb, seqs, None, [5, 5, 5], log_dur)
    monkeypatch.setattr(nm, "DECODE_BLOCK_ELEMENTS", 3 * (t + 1) + 5)
    mid = nm.decode_sequences(logp, log_pb, seqs, None, [5, 5, 5], log_dur)
    for other in (small, mid):
        assert other[1] == whole[1]
        np.testing.assert_array_equal(other[0], whole[0])
    assert len(whole[0]) in (2, 3)


def test_transfer_benchmark_selects_on_the_training_groups(tmp_path, recset):
    import json

    from benchmarks import transfer as bench
    from probseg.recordings import save_recordings

    # six recordings in three groups: every inner training side keeps two
    rng = np.random.default_rng(21)
    recs = [make_recording(i, rng) for i in range(6)]
    recs = [Recording(r.name, r.data, r.segments, group=f"g{i // 2}") for i, r in enumerate(recs)]
    folder = tmp_path / "recs"
    save_recordings(folder, recs, dt=DT, dof_names=["x", "y", "z"])
    groups = {f"rec{i}": f"g{i // 2}" for i in range(6)}
    cands = ["paper", "stats+decode"]
    out = tmp_path / "res"
    args = ["--real", str(folder), "--variants", "paper", "--select", ",".join(cands)]
    args += ["--out", str(out), "--stitched-n", "10", "--epochs", "1"]
    args += ["--param", "width=8", "--param", "depth=2"]
    assert bench.main(args) == 0
    runs = [json.loads(line) for line in (out / "transfer_runs.jsonl").read_text().splitlines()]
    inner = [r for r in runs if r.get("role") == "inner"]
    outer = [r for r in runs if r.get("role") != "inner"]
    # 3 outer folds x 2 candidates, and 2 inner folds inside each outer one
    assert len(outer) == 6 and len(inner) == 12
    held = {r["fold"]: {groups[n] for n in r["test"]} for r in outer}
    for r in inner:
        # an inner fold holds out one training group, never the outer fold's own
        assert len({groups[n] for n in r["test"]}) == 1
        assert not {groups[n] for n in r["test"]} & held[r["outer"]]
    md = (out / "transfer.md").read_text()
    assert "| select(paper|stats+decode) | per fold |" in md
    chosen = []
    for k in range(3):
        v, scores = bench.select(runs, "recs", k, cands)
        assert set(scores) == set(cands) and scores[v] == max(scores.values())
        assert f"- fold {k}: {v} (inner F: " in md
        chosen.append(next(r for r in outer if r["fold"] == k and r["variant"] == v))
    # the selected row is the pooled real F of the chosen outer runs
    key = list(chosen[0]["real"])[0]
    f = bench._pool([{"x": r["real"][key]} for r in chosen], "x")
    sel = next(line for line in md.splitlines() if line.startswith("| select("))
    assert sel.split(" | ")[6] == f"{f:.3f}"  # real F at the headline margin
    # a tie goes to the first candidate; no inner runs: the first candidate
    tie = [
        {"role": "inner", "folder": "f", "outer": 0, "variant": v, "real": {"m": [0.5, 1, 1, 1]}}
        for v in ("b", "a")
    ]
    assert bench.select(tie, "f", 0, ["a", "b"])[0] == "a"
    assert bench.select([], "f", 0, ["a", "b"]) == ("a", {})
    # a training side of one group cannot be split
    one = RecordingSet(
        [Recording(r.name, r.data, r.segments, group="g") for r in recset.recordings], DT
    )
    assert bench.inner_folds(one, [0, 1, 2]) == []


def test_mix_outputs_averages_the_members_probabilities():
    from scipy.special import expit, logit, softmax

    from probseg.segmenters.neural.ensemble import mix_outputs

    rng = np.random.default_rng(3)
    outs = [rng.normal(0, 4, size=(4, 50)) for _ in range(3)]
    outs[0][0, :5] = [40.0, -40.0, 800.0, -800.0, 0.0]  # saturated logits stay finite
    mix = mix_outputs(outs)
    assert mix.shape == (4, 50) and np.all(np.isfinite(mix))
    pb = np.mean([expit(o[0]) for o in outs], axis=0)
    np.testing.assert_allclose(expit(mix[0]), pb, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(mix[0, 5:], logit(pb[5:]), rtol=1e-9, atol=1e-9)
    pl = np.mean([softmax(o[1:], axis=0) for o in outs], axis=0)
    np.testing.assert_allclose(softmax(mix[1:], axis=0), pl, rtol=1e-10)
    np.testing.assert_allclose(np.exp(mix[1:]).sum(axis=0), 1.0, rtol=1e-12)
    # one member: its own probabilities
    one = mix_outputs(outs[1:2])
    np.testing.assert_allclose(expit(one[0]), expit(outs[1][0]), rtol=1e-12)
    np.testing.assert_allclose(softmax(one[1:], axis=0), softmax(outs[1][1:], axis=0))


def test_ensemble_of_recordings_models_is_the_mean_of_single_models(recset, tmp_path):
    from probseg.segmenters.neural import NeuralSegmenter

    opts = "stats,rest,augment,decode"
    x = recset.recordings[3].data
    single = [
        NeuralSegmenter(transfer=opts, seed=s, **TINY).fit_recordings(recset, [0, 1, 2])
        for s in (4, 5)
    ]
    ens = NeuralSegmenter(transfer=opts, seed=4, ensemble=2, **TINY)
    ens.fit_recordings(recset, [0, 1, 2])
    assert [c.seed for c in ens.members_] == [4, 5]
    # member m is the model of seed + m, its own stitched tasks included
    want = np.mean([m.predict_proba([x], dt=DT)[0] for m in single], axis=0)
    np.testing.assert_allclose(ens.predict_proba([x], dt=DT)[0], want, rtol=1e-6, atol=1e-7)
    assert single[0].predict_proba([x], dt=DT)[0].tolist() != want.tolist()
    # decoding reads the averaged outputs; labels come from the same decoding
    assert ens.grammar_ == single[0].grammar_
    b = ens.predict([x], dt=DT)[0]
    lab = ens.predict_labels([x], dt=DT)[0]
    assert len(lab) == len(b) + 1 and lab in ens.grammar_["sequences"]
    # threshold chosen for the average, on member 0's validation split
    assert ens.calibrated_on_.startswith("validation split of member 0")
    assert ens.synthetic_val_f_ == ens.val_f_
    # saved and loaded: the same members, the same output
    path = tmp_path / "ens.npz"
    ens.save(path)
    again = NeuralSegmenter.load(path)
    assert len(again.members_) == 2 and again.ensemble == 2
    np.testing.assert_array_equal(
        again.predict_proba([x], dt=DT)[0], ens.predict_proba([x], dt=DT)[0]
    )
    np.testing.assert_array_equal(again.predict([x], dt=DT)[0], b)
    # a member file cut short is refused with a clear error
    arrays = dict(np.load(path, allow_pickle=False))
    del arrays[next(k for k in arrays if k.startswith("member1/weights/"))]
    np.savez(tmp_path / "cut.npz", **arrays)
    with pytest.raises(ValueError, match="do not fit the architecture|incomplete"):
        NeuralSegmenter.load(tmp_path / "cut.npz")


def test_ensemble_members_may_differ_in_features_and_options(recset, tmp_path):
    from probseg.segmenters.neural import NeuralSegmenter

    members = [
        {"features": "periodic", "transfer": "stats,template,smooth,rest,calibrate"},
        {"features": "speed", "transfer": "stats,rest,augment,calibrate", "seed": 11},
    ]
    ens = NeuralSegmenter(ensemble=members, **TINY).fit_recordings(recset, [0, 1, 2])
    assert ens.features_ == "periodic" and ens.members_[1].features_ == "speed"
    assert ens.members_[1].seed == 11 and ens.members_[1].net_.inp.in_channels == 13
    # calibrate: the average's threshold is chosen on the recordings
    assert ens.calibrated_on_.startswith("3 labelled trajectories")
    assert ens.grammar_ is None
    x = recset.recordings[3].data
    assert len(ens.predict([x], dt=DT)) == 1
    ens.save(tmp_path / "mixed.npz")
    back = NeuralSegmenter.load(tmp_path / "mixed.npz")
    assert back.ensemble == members and back.members_[1].features_ == "speed"
    np.testing.assert_array_equal(
        back.predict_proba([x], dt=DT)[0], ens.predict_proba([x], dt=DT)[0]
    )


@pytest.mark.parametrize(
    "ensemble, match",
    [
        (0, "positive integer"),
        ("3", "positive integer or a list"),
        (True, "positive integer or a list"),
        ([], "empty list"),
        ([{"model_dt": 0.01}], "cannot differ between members"),
        (["speed"], "must be a dict"),
        ([{"features": "fourier"}], r"ensemble\[0\]: features"),
        ([{}, {"transfer": "stats"}], "same decode and calibrate options"),
    ],
)
def test_ensemble_bad_settings(recset, ensemble, match):
    from probseg.segmenters.neural import NeuralSegmenter

    with pytest.raises(ValueError, match=match):
        NeuralSegmenter(ensemble=ensemble, **TINY).fit_recordings(recset, [0, 1, 2])


def _force_vector(recset_force, normal):
    """recset_force with its force as a 3-vector along ``normal``."""
    n = np.asarray(normal, dtype=np.float64) / np.linalg.norm(normal)
    recs = [
        Recording(
            r.name, np.hstack([r.data[:, :3], r.data[:, 3:4] * n[None]]), r.segments, group=r.group
        )
        for r in recset_force.recordings
    ]
    return RecordingSet(recs, DT, "cartesian", ["x", "y", "z", "fx", "fy", "fz"])


def test_norm_signals_do_not_change_when_the_force_turns(recset_force, tmp_path):
    from scipy.spatial.transform import Rotation

    from probseg.segmenters.neural import NeuralSegmenter, features, n_features

    rs = _force_vector(recset_force, [0.0, 0.0, -1.0])
    x = rs.recordings[3].data
    turn = Rotation.from_rotvec([0.4, -0.3, 0.2]).as_matrix()
    xt = np.hstack([x[:, :3], x[:, 3:] @ turn.T])
    assert not np.allclose(xt[:, 3:], x[:, 3:], atol=1.0)
    f = features(x, DT, "periodic", signals="norm")
    assert f.shape == (len(x), n_features("periodic", 3, "norm")) == (len(x), 17)
    assert n_features("periodic", 3) == 21
    np.testing.assert_allclose(f[:, -2], np.linalg.norm(x[:, 3:], axis=1), rtol=1e-6)
    np.testing.assert_allclose(
        f[:, -1], np.gradient(np.linalg.norm(x[:, 3:], axis=1), DT), rtol=1e-5, atol=1e-3
    )
    np.testing.assert_allclose(features(xt, DT, "periodic", signals="norm"), f, atol=1e-4)
    # a detector reading the norm gives the same output on the turned force
    m = NeuralSegmenter(signals="norm", **TINY).fit_recordings(rs, [0, 1, 2])
    assert m.net_.inp.in_channels == 17
    np.testing.assert_allclose(
        m.predict_proba([xt], dt=DT)[0], m.predict_proba([x], dt=DT)[0], atol=1e-4
    )
    path = tmp_path / "norm.npz"
    m.save(path)
    np.testing.assert_array_equal(
        NeuralSegmenter.load(path).predict_proba([x], dt=DT)[0], m.predict_proba([x], dt=DT)[0]
    )
    # one reading the components does not
    c = NeuralSegmenter(**TINY).fit_recordings(rs, [0, 1, 2])
    assert c.net_.inp.in_channels == 21
    assert not np.allclose(c.predict_proba([xt], dt=DT)[0], c.predict_proba([x], dt=DT)[0])
    # bad input: not 3-vectors, unknown mode
    with pytest.raises(ValueError, match="not a multiple of 3"):
        features(recset_force.recordings[0].data, DT, signals="norm")
    with pytest.raises(ValueError, match="1 such columns"):
        NeuralSegmenter(signals="norm", **TINY).fit_recordings(recset_force, [0, 1, 2])
    with pytest.raises(ValueError, match="signals must be one of"):
        NeuralSegmenter(signals="vector", **TINY).fit_recordings(rs, [0, 1, 2])
    with pytest.raises(ValueError, match="signals must be one of"):
        n_features("speed", 3, "magnitude")


def test_transfer_benchmark_ensemble_rows(tmp_path, recset):
    import json

    from benchmarks import transfer as bench
    from probseg.recordings import save_recordings
    from probseg.segmenters.neural import MEMBER_SETTINGS

    for members in bench.ENSEMBLES.values():
        assert all(set(m) <= set(MEMBER_SETTINGS) for m in members) and len(members) == 3
    folder = tmp_path / "recs"
    save_recordings(folder, list(recset.recordings[:3]), dt=DT, dof_names=["x", "y", "z"])
    out = tmp_path / "res"
    args = ["--real", str(folder), "--variants", "mix3", "--out", str(out), "--stitched-n", "8"]
    args += ["--epochs", "1", "--finetune-epochs", "1", "--param", "width=8", "--param", "depth=2"]
    assert bench.main(args) == 0
    runs = [json.loads(line) for line in (out / "transfer_runs.jsonl").read_text().splitlines()]
    assert len(runs) == 3 and all(r["variant"] == "mix3" for r in runs)
    md = (out / "transfer.md").read_text()
    assert (
        "| mix3 | ensemble | mean of all+template+smooth+periodic + all+template+smooth + all |"
        in md
    )


def test_ensemble_members_in_processes_give_the_same_model(recset):
    from probseg.segmenters.neural import NeuralSegmenter

    opts = "stats,rest,decode"
    x = recset.recordings[3].data
    one = NeuralSegmenter(transfer=opts, ensemble=2, **TINY).fit_recordings(recset, [0, 1, 2])
    two = NeuralSegmenter(transfer=opts, ensemble=2, n_jobs=2, **TINY)
    two.fit_recordings(recset, [0, 1, 2])
    assert all(c.threads == 1 and c.n_jobs == 1 for c in two.members_)
    np.testing.assert_array_equal(
        two.predict_proba([x], dt=DT)[0], one.predict_proba([x], dt=DT)[0]
    )
    np.testing.assert_array_equal(two.predict([x], dt=DT)[0], one.predict([x], dt=DT)[0])
    assert two.threshold_ == one.threshold_ and two.val_f_ == one.val_f_
    with pytest.raises(ValueError, match="n_jobs must be a positive integer"):
        NeuralSegmenter(n_jobs=0, **TINY).fit_recordings(recset, [0, 1, 2])


def test_ensemble_speed_benchmark_reports_the_same_model(tmp_path, recset, capsys):
    from benchmarks import ensemble_speed
    from probseg.recordings import save_recordings

    folder = tmp_path / "recs"
    save_recordings(folder, list(recset.recordings[:3]), dt=DT, dof_names=["x", "y", "z"])
    args = ["--real", str(folder), "--members", "2", "--stitched-n", "6", "--epochs", "1"]
    assert ensemble_speed.main(args) == 0
    out = capsys.readouterr().out
    assert "n_jobs=1: fit" in out and "n_jobs=2: fit" in out
    assert out.count("same boundaries: True, same probabilities: True") == 2


def test_ensemble_member_zero_may_have_its_own_network_and_signals(recset_force, tmp_path):
    from probseg.segmenters.neural import NeuralSegmenter

    rs = _force_vector(recset_force, [0.0, 0.3, -1.0])
    x = rs.recordings[3].data
    members = [{"signals": "norm", "width": 8}, {}]
    ens = NeuralSegmenter(ensemble=members, **TINY).fit_recordings(rs, [0, 1, 2])
    assert ens.signals == "components"  # the ensemble's own setting; member 0 reads norms
    assert ens.members_[0].net_.inp.in_channels == 17 and ens.members_[0].width == 8
    assert ens.members_[1].net_.inp.in_channels == 21
    p = ens.predict_proba([x], dt=DT)[0]
    want = np.mean([c.predict_proba([x], dt=DT)[0] for c in ens.members_], axis=0)
    np.testing.assert_allclose(p, want, rtol=1e-6, atol=1e-7)
    ens.save(tmp_path / "e.npz")
    np.testing.assert_array_equal(
        NeuralSegmenter.load(tmp_path / "e.npz").predict_proba([x], dt=DT)[0], p
    )
    # a list of one member is that member's settings, not the ensemble's
    one = NeuralSegmenter(ensemble=[{"features": "speed"}], **TINY).fit_recordings(rs, [0, 1, 2])
    assert one.features_ == "speed" and len(one.members_) == 1


# ---------------------------------------------------------------------------
# Decoding with a duration prior (probseg.segmenters.neural.decoding): the
# branch and bound of decode_sequences against the dense O(L T^2) programme
# it replaced, kept here as the reference, and the growth of its work.
# ---------------------------------------------------------------------------


def _dense_duration_decode(logp, log_pb, seqs, prior, mins, log_dur):
    """The previous decoder: every (start, end) pair of every segment, O(L T^2).

    The same sums in the same order (segment start score plus the density of
    the lag, the first best start of every end), so ties break alike.
    """
    from probseg.segmenters.neural import log_duration_density

    logp = np.asarray(logp, dtype=np.float64)
    k, t = logp.shape
    cum = np.zeros((k, t + 1))
    np.cumsum(logp, axis=1, out=cum[:, 1:])
    bonus = np.concatenate([np.asarray(log_pb, dtype=np.float64), [-np.inf]])
    mins = np.maximum(1, np.asarray(mins))
    pos = np.arange(t + 1)
    lag = pos[:, None] - pos[None, :]  # end - start
    tables: dict = {}
    best = (-np.inf, np.zeros(0, dtype=np.int64), -1)
    for q, seq in enumerate(seqs):
        if mins[list(seq)].sum() > t:
            continue
        a = np.full(t + 1, -np.inf)
        a[0] = 0.0
        back = []
        for j, c in enumerate(seq):
            g = a - cum[c] + (bonus if j > 0 else 0.0)
            if j == 0:
                g[1:] = -np.inf
            w = int(mins[c])
            if log_dur is None or log_dur[q] is None:  # running maxima
                m = np.maximum.accumulate(g)
                arg = np.maximum.accumulate(np.where(g >= m, pos, 0))
                a = np.full(t + 1, -np.inf)
                a[w:] = cum[c][w:] + m[: t + 1 - w]
                back.append(np.concatenate([np.zeros(w, dtype=np.int64), arg[: t + 1 - w]]))
                continue
            par = tuple(log_dur[q][j])
            if (par, w) not in tables:
                dens = np.full(lag.shape, -np.inf)
                ok = lag >= w
                dens[ok] = log_duration_density(np.log(lag[ok].astype(np.float64)), par)
                tables[par, w] = dens
            m = tables[par, w] + g[None, :]
            arg = np.argmax(m, axis=1)
            top = m[pos, arg]
            fin = np.isfinite(top)
            a = np.where(fin, cum[c] + top, -np.inf)
            back.append(np.where(fin, arg, 0))
        score = a[t] + prior[q]
        if score > best[0]:
            ends = [t]
            for j in range(len(seq) - 1, 0, -1):
                ends.append(int(back[j][ends[-1]]))
            best = (score, np.asarray(ends[:0:-1], dtype=np.int64), q)
    return best[1], best[2]


def _cyclic_scores(rng, n_cycles, medians=(40, 60, 30), sharp=2.0, extra=True):
    """Label and boundary log-probabilities of ``n_cycles`` cycles of three labels.

    The true label gets ``sharp`` more logit than noise, a true boundary a
    probability near 0.5 against 0.03 elsewhere; the grammar holds the true
    sequence and, with ``extra``, one of half as many cycles and one of one
    cycle more; Student t priors (2 dof) around the median lengths.
    """
    lab, bounds, n = [], [], 0
    for _ in range(n_cycles):
        for c, med in enumerate(medians):
            d = max(8, int(round(med * np.exp(0.12 * rng.standard_normal()))))
            lab += [c] * d
            n += d
            bounds.append(n)
    lab = np.array(lab)
    logits = rng.standard_normal((3, n))
    logits[lab, np.arange(n)] += sharp
    logp = logits - np.log(np.exp(logits).sum(axis=0, keepdims=True))
    pb = np.full(n, 0.03)
    pb[bounds[:-1]] = 0.5
    log_pb = np.log(np.clip(pb * np.exp(0.5 * rng.standard_normal(n)), 1e-4, 0.99))
    seqs = [[0, 1, 2] * n_cycles]
    if extra:
        seqs += [[0, 1, 2] * max(1, n_cycles // 2), [0, 1, 2] * (n_cycles + 1)]
    log_dur = [[(np.log(medians[c]), 0.12 * np.sqrt(4 / 3), 2.0) for c in q] for q in seqs]
    prior = np.log(np.full(len(seqs), 1.0 / len(seqs)))
    return logp, log_pb, seqs, prior, [15, 22, 12], log_dur


def _three_phase_scores(rng, t, sharp=2.0):
    """Scores of one reach, wipe, retract over ``t`` steps (15 %, 70 %, 15 %): the
    number of segments stays, their lengths grow with ``t``."""
    shares = np.array([0.15, 0.7, 0.15])
    b = np.round(np.cumsum(shares * t * np.exp(0.05 * rng.standard_normal(3)))[:2]).astype(int)
    lab = np.zeros(t, dtype=int)
    lab[b[0] : b[1]] = 1
    lab[b[1] :] = 2
    logits = rng.standard_normal((3, t))
    logits[lab, np.arange(t)] += sharp
    logp = logits - np.log(np.exp(logits).sum(axis=0, keepdims=True))
    pb = np.full(t, 0.03)
    pb[b] = 0.5
    log_pb = np.log(np.clip(pb * np.exp(0.5 * rng.standard_normal(t)), 1e-4, 0.99))
    seqs = [[0, 1, 2], [0, 1, 2, 0]]
    log_dur = [
        [(np.log(f * t), 0.1, 2.0) for f in shares],
        [(np.log(f * t), 0.2) for f in (0.15, 0.5, 0.15, 0.2)],
    ]
    return logp, log_pb, seqs, np.log([0.7, 0.3]), [int(0.05 * t)] * 3, log_dur


def _random_decoding_case(rng):
    """Unstructured scores, random grammars and priors (normal, t, none), some ties."""
    k, t = int(rng.integers(2, 5)), int(rng.integers(5, 160))
    logits = rng.standard_normal((k, t)) * rng.uniform(0.2, 4)
    if rng.uniform() < 0.5:  # runs of one label
        lab = np.repeat(rng.integers(0, k, 8), t // 8 + 1)[:t]
        logits[lab, np.arange(t)] += rng.uniform(0, 5)
    logp = logits - np.log(np.exp(logits).sum(axis=0, keepdims=True))
    log_pb = np.log(rng.uniform(0.001, 1.0, t))
    if rng.uniform() < 0.15:  # whole numbers: many equal scores
        logp, log_pb = np.round(logp), np.round(log_pb)
    n_seq = int(rng.integers(1, 4))
    seqs = [list(rng.integers(0, k, int(rng.integers(1, 8)))) for _ in range(n_seq)]
    log_dur = []
    for seq in seqs:
        if rng.uniform() < 0.2:
            log_dur.append(None)
            continue
        row = []
        for _ in seq:
            par = [float(np.log(rng.uniform(1, max(2, 2 * t / len(seq))))), rng.uniform(0.05, 1.5)]
            r = rng.uniform()
            if r < 0.4:
                par.append(float(rng.integers(1, 6)))
            elif r < 0.55:
                par.append(float(rng.uniform(0.3, 30)))
            row.append(par)
        log_dur.append(row)
    prior = np.log(rng.dirichlet(np.ones(n_seq)))
    return logp, log_pb, seqs, prior, rng.integers(1, 6, k), log_dur


def test_duration_decoding_equals_the_dense_programme_on_random_inputs():
    from probseg.segmenters.neural import decode_sequences

    rng = np.random.default_rng(11)
    for _ in range(300):
        case = _random_decoding_case(rng)
        want = _dense_duration_decode(*case)
        b, q = decode_sequences(*case)
        assert q == want[1]
        np.testing.assert_array_equal(b, want[0])


@pytest.mark.parametrize("sharp", [0.5, 1.0, 2.5])
def test_duration_decoding_equals_the_dense_programme_on_long_inputs(sharp):
    from probseg.segmenters.neural import decode_sequences

    rng = np.random.default_rng(int(10 * sharp))
    cases = [_cyclic_scores(rng, 10, sharp=sharp), _three_phase_scores(rng, 1500, sharp)]
    for case in cases:
        work = {}
        b, q = decode_sequences(*case, work=work)
        want = _dense_duration_decode(*case)
        assert q == want[1] and len(b) == len(case[2][q]) - 1
        np.testing.assert_array_equal(b, want[0])
        # far fewer (start, end) pairs than the dense programme's L T^2 / 2
        t = case[0].shape[1]
        assert work["pairs"] < 0.05 * sum(len(s) for s in case[2]) * t**2 / 2


def test_duration_decoding_does_not_depend_on_the_bound_levels(monkeypatch):
    import probseg.segmenters.neural.decoding as nm

    rng = np.random.default_rng(12)
    cases = [_cyclic_scores(rng, 6, sharp=1.0)] + [_random_decoding_case(rng) for _ in range(30)]
    whole = [nm.decode_sequences(*c) for c in cases]
    for levels in [(8.0,), (0.1, 0.2, 0.4, 0.8, 1.6, 3.2, 6.4, 12.8)]:
        monkeypatch.setattr(nm, "BOUND_LEVELS", levels)
        for c, (b, q) in zip(cases, whole, strict=True):
            b2, q2 = nm.decode_sequences(*c)
            assert q2 == q
            np.testing.assert_array_equal(b2, b)
    monkeypatch.setattr(nm, "BOUND_LEVELS", (1.0, 0.5))
    with pytest.raises(ValueError, match="BOUND_LEVELS"):
        nm.decode_sequences(*cases[0])


def test_duration_decoding_work_grows_linearly_with_the_recording():
    from probseg.segmenters.neural import decode_sequences

    # a fixed number of segments whose lengths grow with the recording (a
    # long wipe between a reach and a retract): work linear in T
    totals = []
    for t in (1000, 2000, 4000, 8000):
        work = {}
        case = _three_phase_scores(np.random.default_rng(13), t)
        b, q = decode_sequences(*case, work=work)
        assert q == 0 and len(b) == 2
        totals.append(work["pairs"] + work["rows"] + work["bound_entries"])
    ratios = np.diff(np.log2(totals))  # log2 of the growth per doubling of T
    assert ratios.max() < 1.15, totals


def test_duration_decoding_work_on_repeated_cycles():
    from probseg.segmenters.neural import decode_sequences

    # segments in proportion to the recording: the bound passes visit every
    # (segment, start) state once or twice, O(L T); the scored pairs stay few
    for n_cycles in (5, 10, 20, 40):
        work = {}
        case = _cyclic_scores(np.random.default_rng(14), n_cycles)
        b, q = decode_sequences(*case, work=work)
        assert q == 0
        t, states = case[0].shape[1], sum(len(s) for s in case[2]) * (case[0].shape[1] + 1)
        assert work["bound_entries"] <= 2 * states
        assert work["pairs"] + work["rows"] <= 0.05 * states
        assert work["pairs"] < 1e-3 * len(case[2][0]) * t**2 / 2
