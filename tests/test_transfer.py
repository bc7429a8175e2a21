"""probseg.transfer: recording statistics, augmentation, stitched look-alike tasks,
and the neural detector's recordings pipeline (fit_recordings, calibrate)."""

from __future__ import annotations

import numpy as np
import pytest

from probseg.recordings import Recording, RecordingSet
from probseg.transfer import (
    AugmentConfig,
    augment,
    parse_transfer,
    recording_statistics,
    stitch_like,
    trim_rests,
)

DT = 0.02


def _min_jerk(a, b, n):
    s = np.linspace(0.0, 1.0, n)[:, None]
    return a + (b - a) * (10 * s**3 - 15 * s**4 + 6 * s**5)


def _recording(i, rng, noise=1e-4, head=30, tail=20, extra_label=None, park=None):
    """Rest, reach, oscillation, retract, rest: three labels like a wiping task."""
    home = np.array([0.5, 0.0, 0.4]) + 0.01 * rng.standard_normal(3)
    table = np.array([0.6, 0.1, 0.1]) + 0.01 * rng.standard_normal(3)
    n_osc = int(rng.integers(100, 140))
    t = np.arange(n_osc) * DT
    f = rng.uniform(0.9, 1.1)
    osc = table + 0.05 * np.stack(
        [np.sin(2 * np.pi * f * t), 1 - np.cos(2 * np.pi * f * t), 0 * t], axis=1
    )
    reach = _min_jerk(home, table, int(rng.integers(50, 70)))
    end = home if park is None else home + np.asarray(park)
    back = _min_jerk(osc[-1], end, int(rng.integers(50, 70)))
    parts = [np.repeat(home[None], head, 0), reach, osc, back, np.repeat(end[None], tail, 0)]
    x = np.concatenate(parts)
    x = x + noise * rng.standard_normal(x.shape)
    b = [head + len(reach), head + len(reach) + n_osc]
    labels = ["reach", "wipe", "retract"]
    if extra_label is not None:
        b.append(len(x) - tail)
        labels.append(extra_label)
    return Recording.from_boundaries(f"rec{i}", x, b, labels, group=f"g{i}")


@pytest.fixture(scope="module")
def recset():
    rng = np.random.default_rng(5)
    return RecordingSet([_recording(i, rng) for i in range(4)], DT, "cartesian", ["x", "y", "z"])


def test_parse_transfer():
    assert parse_transfer("none") == ()
    assert parse_transfer(None) == ()
    assert parse_transfer("all") == (
        "stats",
        "template",
        "smooth",
        "rest",
        "augment",
        "calibrate",
        "finetune",
        "decode",
    )
    assert parse_transfer("calibrate, stats") == ("stats", "calibrate")
    with pytest.raises(ValueError, match="'warp' is unknown"):
        parse_transfer("stats,warp")


def test_trim_rests_finds_head_and_tail():
    rng = np.random.default_rng(0)
    x = np.concatenate(
        [np.zeros((40, 3)), _min_jerk(np.zeros(3), np.ones(3), 100), np.ones((25, 3))]
    )
    x = x + 1e-6 * rng.standard_normal(x.shape)
    h, t = trim_rests(x, min_keep=10)
    # the min-jerk profile starts and ends slowly: the rests are found to within
    # the few slow samples of the movement
    assert 40 <= h <= 52 and 25 <= t <= 37
    # never more than the data allows
    h, t = trim_rests(np.zeros((30, 2)), min_keep=10)
    assert 30 - h - t >= 10


def test_statistics_measure_noise_rests_and_sequences(recset):
    st = recording_statistics(recset, [0, 1, 2])
    assert st.sequences == [["reach", "wipe", "retract"]] * 3
    assert set(st.durations) == {"reach", "wipe", "retract"}
    assert all(len(v) == 3 for v in st.durations.values())
    # white noise of 1e-4 per axis
    assert 0.85e-4 < st.noise < 1.15e-4
    assert np.all(st.head_rests >= 28) and np.all(st.head_rests <= 40)
    with pytest.raises(ValueError, match="indices is empty"):
        recording_statistics(recset, [])


def test_augment_identity_and_exact_speed_change():
    rng = np.random.default_rng(1)
    x = np.cumsum(rng.standard_normal((200, 3)), axis=0)
    b = np.array([50, 120])
    ident = AugmentConfig(
        warp=0, speed=(1, 1), amplitude=(1, 1), rotation_deg=0, tilt_deg=0, offset=0, noise=0
    )
    y, nb = augment(x, b, ident, np.random.default_rng(0))
    np.testing.assert_allclose(y, x, atol=1e-12)
    np.testing.assert_array_equal(nb, b)
    # twice as fast: half the samples, boundaries at half the index, same path
    fast = AugmentConfig(
        warp=0, speed=(2, 2), amplitude=(1, 1), rotation_deg=0, tilt_deg=0, offset=0
    )
    y, nb = augment(x, b, fast, np.random.default_rng(0))
    assert len(y) == 100
    np.testing.assert_array_equal(nb, b // 2)
    np.testing.assert_allclose(y, x[::2], atol=1e-9)


def test_augment_keeps_segments_and_their_content():
    rng = np.random.default_rng(2)
    # piecewise-constant signal: the value says which segment a sample is in
    b = np.array([60, 61, 150])
    x = np.repeat(np.arange(4.0), np.diff(np.concatenate([[0], b, [220]])))[:, None] * np.ones(3)
    cfg = AugmentConfig(
        warp=0.3, speed=(0.7, 1.4), amplitude=(1, 1), rotation_deg=0, tilt_deg=0, offset=0
    )
    for _ in range(20):
        y, nb = augment(x, b, cfg, rng)
        assert len(nb) == len(b) and np.all(np.diff(nb) >= 1)
        edges = np.concatenate([[0], nb, [len(y)]])
        for k in range(len(nb) + 1):
            mid = (edges[k] + edges[k + 1]) // 2
            if edges[k + 1] - edges[k] > 2:
                assert abs(y[mid, 0] - k) < 1e-9
    with pytest.raises(ValueError, match="speed"):
        augment(x, b, AugmentConfig(speed=(2, 1)), rng)


def test_augment_rotation_is_rigid_about_the_vertical():
    rng = np.random.default_rng(3)
    x = rng.standard_normal((80, 3))
    cfg = AugmentConfig(
        warp=0, speed=(1, 1), amplitude=(1, 1), rotation_deg=30, tilt_deg=0, offset=0
    )
    y, _ = augment(x, np.array([40]), cfg, rng)
    xc, yc = x - x.mean(0), y - y.mean(0)
    np.testing.assert_allclose(np.linalg.norm(yc[:, :2], axis=1), np.linalg.norm(xc[:, :2], axis=1))
    np.testing.assert_allclose(yc[:, 2], xc[:, 2], atol=1e-12)
    # a tilt is rigid too: all pairwise distances are kept
    cfg = AugmentConfig(warp=0, speed=(1, 1), amplitude=(1, 1), rotation_deg=0, tilt_deg=40)
    cfg.offset = 0.0
    y, _ = augment(x, np.array([40]), cfg, rng)
    dx = np.linalg.norm(x[:, None] - x[None], axis=-1)
    dy = np.linalg.norm(y[:, None] - y[None], axis=-1)
    np.testing.assert_allclose(dy, dx, atol=1e-9)
    assert not np.allclose(y[:, 2] - y[:, 2].mean(), xc[:, 2])


@pytest.mark.parametrize(
    "options", ["none", "stats", "stats,rest,augment", "stats,template,smooth,rest,augment"]
)
def test_stitch_like_follows_the_training_recordings(recset, options):
    out = stitch_like(recset, [0, 1, 2], n_tasks=12, seed=3, options=options, n_basis=12)
    assert len(out.X) == len(out.boundaries) == len(out.labels) == 12
    for x, b, lab in zip(out.X, out.boundaries, out.labels, strict=True):
        assert x.shape[1] == 3 and np.isfinite(x).all()
        assert len(lab) == len(b) + 1
        assert np.all(np.diff(b) > 0) and b[0] > 0 and b[-1] < len(x)
        if "stats" in options:
            assert lab == ["reach", "wipe", "retract"]
    again = stitch_like(recset, [0, 1, 2], n_tasks=12, seed=3, options=options, n_basis=12)
    for a, c in zip(out.X, again.X, strict=True):
        np.testing.assert_array_equal(a, c)
    if "rest" in options:
        # rests put back at the start: the first samples barely move
        sp = np.linalg.norm(np.diff(out.X[0][:10], axis=0), axis=1)
        assert sp.max() < 0.002


def test_stitch_like_reads_only_the_training_side(recset):
    rng = np.random.default_rng(9)
    held = _recording(9, rng, extra_label="only_here")
    rs = RecordingSet(list(recset.recordings[:3]) + [held], DT, "cartesian", ["x", "y", "z"])
    out = stitch_like(rs, [0, 1, 2], n_tasks=10, seed=0, options="stats", n_basis=12)
    assert {s for lab in out.labels for s in lab} == {"reach", "wipe", "retract"}
    assert out.library.names == ["reach", "retract", "wipe"]
    with pytest.raises(ValueError, match="indices is empty"):
        stitch_like(rs, [], n_tasks=3)


def test_stitch_like_drops_labels_with_one_segment(recset):
    rng = np.random.default_rng(11)
    recs = [_recording(i, rng, extra_label="rare" if i == 0 else None) for i in range(3)]
    rs = RecordingSet(recs, DT, "cartesian", ["x", "y", "z"])
    with pytest.warns(UserWarning, match="'rare'"):
        out = stitch_like(rs, n_tasks=5, seed=0, options="stats", n_basis=12)
    assert "rare" not in out.library.names
    assert all("rare" not in lab for lab in out.labels)


def _velocity_jumps(out):
    """Largest per-sample velocity change across each boundary, over the typical one."""
    rel = []
    for x, b in zip(out.X, out.boundaries, strict=True):
        v = np.diff(x, axis=0)
        acc = np.linalg.norm(np.diff(v, axis=0), axis=1)
        typical = np.median(acc[acc > 0])
        for bb in b:
            rel.append(np.linalg.norm(v[bb] - v[bb - 1]) / typical)
    return np.asarray(rel)


def test_smooth_junctions_are_continuous_in_velocity(recset):
    kw = dict(n_tasks=10, seed=2, n_basis=12)
    plain = stitch_like(recset, [0, 1, 2], options="stats", **kw)
    smooth = stitch_like(recset, [0, 1, 2], options="stats,smooth", **kw)
    jp, js = _velocity_jumps(plain), _velocity_jumps(smooth)
    # position-only junctions kink the velocity; smooth ones change it no more
    # than a few ordinary steps do
    assert np.median(jp) > 5
    assert js.max() < 2 and np.median(js) < 0.2 * np.median(jp)
    for x in smooth.X:
        v = np.linalg.norm(np.diff(x, axis=0), axis=1)
        # starts from and ends at rest
        assert v[0] < 0.1 * v.max() and v[-1] < 0.1 * v.max()


def test_template_durations_follow_one_training_recording(recset, monkeypatch):
    import probseg.transfer as tr

    base = np.array(
        [[e - s for s, e, _ in recset.recordings[i].segments] for i in range(3)], dtype=float
    )
    # without jitter every task has exactly the durations of one training recording
    monkeypatch.setattr(tr, "TEMPLATE_TEMPO_SIGMA", 0.0)
    monkeypatch.setattr(tr, "TEMPLATE_SEGMENT_SIGMA", 0.0)
    out = stitch_like(recset, [0, 1, 2], n_tasks=12, seed=4, options="stats,template", n_basis=12)
    seen = set()
    for x, b in zip(out.X, out.boundaries, strict=True):
        d = np.diff(np.concatenate([[0], b, [len(x)]]))
        hit = np.flatnonzero((np.abs(base - d[None]) <= 1).all(axis=1))
        assert len(hit) >= 1, (d, base)
        seen.add(int(hit[0]))
    assert len(seen) >= 2
    # with the default jitter: one tempo per task, so the durations of a task
    # stretch together
    monkeypatch.undo()
    out = stitch_like(recset, [0, 1, 2], n_tasks=40, seed=4, options="stats,template", n_basis=12)
    r = []
    for x, b in zip(out.X, out.boundaries, strict=True):
        d = np.diff(np.concatenate([[0], b, [len(x)]]))
        r.append(np.log(d[None] / base)[np.argmin(np.abs(np.log(d[None] / base)).sum(axis=1))])
    r = np.asarray(r)
    c = np.corrcoef(r[:, 0], r[:, 1])[0, 1]
    assert c > 0.2


@pytest.mark.parametrize("opts", ["stats,template,smooth", "stats,template"])
def test_template_renders_a_phase_too_short_for_its_promp_as_a_hold(opts):
    rng = np.random.default_rng(12)
    recs = [_recording(i, rng, extra_label="reach", tail=6) for i in range(3)]
    rs = RecordingSet(recs, DT, "cartesian", ["x", "y", "z"])
    out = stitch_like(rs, n_tasks=6, seed=1, options=opts, n_basis=12)
    for x, b, lab in zip(out.X, out.boundaries, out.labels, strict=True):
        assert lab == ["reach", "wipe", "retract", "reach"] and len(b) == 3
        tail = x[b[-1] :]
        assert len(tail) < 12  # as short as in the recordings, not stretched to a ProMP
        assert np.abs(tail - tail[0]).max() < 1e-12  # a hold
        # at the end of the retract, without a jump
        step = np.linalg.norm(np.diff(x, axis=0), axis=1)
        assert np.linalg.norm(tail[0] - x[b[-1] - 1]) <= 2 * np.median(step) + 1e-12


def test_holds_are_inserted_where_their_segments_are():
    from probseg.transfer import _with_holds

    def sample(seq, durs):  # one ramp per segment, value = segment label
        x = np.concatenate(
            [
                np.full((d, 1), float(k)) + np.arange(d)[:, None]
                for k, d in zip(seq, durs, strict=True)
            ]
        )
        return x, np.cumsum(durs)[:-1]

    x, b = _with_holds(sample, [3, 5, 7, 9], [-2, 4, -3, 5])
    np.testing.assert_array_equal(b, [2, 6, 9])
    assert x[:2, 0].tolist() == [5.0, 5.0]  # a first hold takes the task's first sample
    assert x[2:6, 0].tolist() == [5.0, 6.0, 7.0, 8.0]
    assert x[6:9, 0].tolist() == [8.0, 8.0, 8.0]  # the last sample before it
    assert x[9:, 0].tolist() == [9.0, 10.0, 11.0, 12.0, 13.0]
    same = _with_holds(sample, [1, 2], [3, 4])
    np.testing.assert_array_equal(same[1], [3])
    with pytest.raises(ValueError, match="not a hold"):
        _with_holds(sample, [1, 2], [-3, -4])


def test_moving_durations_leave_out_the_rests(recset):
    from probseg.transfer import _moving_durations

    with_rest = _moving_durations(recset, [0, 1], rest=True)
    without = _moving_durations(recset, [0, 1], rest=False)
    for (q1, d1), (q2, d2) in zip(
        with_rest["per_recording"], without["per_recording"], strict=True
    ):
        assert q1 == q2 == ["reach", "wipe", "retract"]
        assert d1[1] == d2[1]
        # the fixture rests 30 samples before and 20 after moving
        assert 22 <= d2[0] - d1[0] <= 34 and 12 <= d2[2] - d1[2] <= 24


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

    joints = RecordingSet(
        [
            Recording(r.name, np.hstack([r.data, r.data[:, :2], r.data[:, :2]]), r.segments)
            for r in recset.recordings
        ],
        DT,
        "joint",
    )
    with pytest.raises(ValueError, match="Cartesian positions \\(3 columns, then optional"):
        NeuralSegmenter(**TINY).fit_recordings(joints)
    with pytest.raises(ValueError, match="at least one training recording"):
        NeuralSegmenter(**TINY).fit_recordings(recset, [])
    with pytest.raises(ValueError, match="transfer option"):
        NeuralSegmenter(transfer="stats,magic", **TINY).fit_recordings(recset)
    with pytest.raises(ValueError, match="decode_scale must be > 0"):
        NeuralSegmenter(decode_scale=0.0, **TINY).fit_recordings(recset)
    # every training recording holds a label of its own, too rare for the library
    rng = np.random.default_rng(3)
    odd = RecordingSet(
        [_recording(i, rng, extra_label=f"rare{i}") for i in range(3)],
        DT,
        "cartesian",
        ["x", "y", "z"],
    )
    with (
        pytest.warns(UserWarning, match="rare"),
        pytest.raises(ValueError, match="template' needs a training recording"),
    ):
        stitch_like(odd, n_tasks=2, options="stats,template", n_basis=12)
    # a fold whose groups leave no training data cannot be formed at all
    one_group = RecordingSet(
        [Recording(r.name, r.data, r.segments, group="same") for r in recset.recordings], DT
    )
    with pytest.raises(ValueError, match="at least two groups"):
        one_group.folds()


def test_default_fit_recordings_fits_on_the_recordings(recset):
    from probseg.segmenters.base import get_segmenter

    z = get_segmenter("zvc").fit_recordings(recset, [0, 1, 2])
    ref = get_segmenter("zvc").fit(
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


def test_stitch_like_without_stats_allows_every_transition_when_the_graph_is_stuck():
    # the retract ends far from where any phase starts: Algorithm 1's graph
    # has no successor for it, so the walk falls back to every transition
    rng = np.random.default_rng(12)
    recs = [_recording(i, rng, park=[0.0, 0.8, 0.0]) for i in range(3)]
    rs = RecordingSet(recs, DT, "cartesian", ["x", "y", "z"])
    with pytest.warns(UserWarning, match="every transition is allowed"):
        out = stitch_like(rs, n_tasks=6, seed=0, options="none", n_basis=12)
    assert out.library.transitions.all()
    # with the recordings' own sequences the graph is not needed at all
    out = stitch_like(rs, n_tasks=6, seed=0, options="stats", n_basis=12)
    assert all(lab == ["reach", "wipe", "retract"] for lab in out.labels)


# ------------------------------------------------- extra signals (a force)
def _with_force(rec, rng, level=20.0, noise=0.05):
    """The recording plus one force column: ``level`` while wiping, ramps of 10 samples."""
    n = rec.n_steps
    b = rec.boundaries
    f = np.zeros(n)
    f[b[0] : b[1]] = level
    f = np.convolve(np.pad(f, 5, mode="edge"), np.ones(11) / 11, mode="valid")
    f = f + noise * rng.standard_normal(n)
    return Recording(rec.name, np.hstack([rec.data, f[:, None]]), rec.segments, group=rec.group)


@pytest.fixture(scope="module")
def recset_force(recset):
    rng = np.random.default_rng(9)
    return RecordingSet(
        [_with_force(r, rng) for r in recset.recordings], DT, "cartesian", ["x", "y", "z", "f"]
    )


def test_statistics_measure_rests_on_positions_and_noise_per_column(recset, recset_force):
    plain = recording_statistics(recset, [0, 1, 2])
    st = recording_statistics(recset_force, [0, 1, 2], position_columns=3)
    # the rests are those of the positions alone, the force noise does not hide them
    np.testing.assert_array_equal(st.head_rests, plain.head_rests)
    np.testing.assert_array_equal(st.tail_rests, plain.tail_rests)
    assert st.noise == pytest.approx(plain.noise)
    # one noise level per column: 1e-4 for the positions, 0.05 for the force
    assert st.noise_columns.shape == (4,)
    # (one axis has some 150 rest samples: about 13 % spread per axis)
    assert np.all((st.noise_columns[:3] > 0.65e-4) & (st.noise_columns[:3] < 1.35e-4))
    assert 0.035 < st.noise_columns[3] < 0.065
    np.testing.assert_array_equal(st.noise_level, st.noise_columns)
    # without extra columns nothing changes: one noise level for all
    assert plain.noise_columns is None and plain.noise_level == plain.noise
    # read as four positions, the force's ramps and noise spoil the rests and the noise
    naive = recording_statistics(recset_force, [0, 1, 2])
    assert not np.array_equal(naive.head_rests, plain.head_rests)
    assert naive.noise > 10 * plain.noise


def test_augment_moves_the_positions_and_leaves_the_extra_signals():
    rng = np.random.default_rng(4)
    x = rng.standard_normal((90, 5))
    cfg = AugmentConfig(warp=0, speed=(1, 1), amplitude=(1, 1), rotation_deg=30, tilt_deg=40)
    y, _ = augment(x, np.array([40]), cfg, rng, position_columns=3)
    # the extra columns keep their values; the positions move rigidly
    np.testing.assert_allclose(y[:, 3:], x[:, 3:], atol=1e-12)
    dx = np.linalg.norm(x[:, None, :3] - x[None, :, :3], axis=-1)
    dy = np.linalg.norm(y[:, None, :3] - y[None, :, :3], axis=-1)
    np.testing.assert_allclose(dy, dx, atol=1e-9)
    assert not np.allclose(y[:, :3], x[:, :3])
    # noise per column: none on the positions, some on the force
    quiet = AugmentConfig(
        warp=0,
        speed=(1, 1),
        amplitude=(1, 1),
        rotation_deg=0,
        tilt_deg=0,
        offset=0,
        noise=np.array([0, 0, 0, 0.5, 0.5]),
    )
    y, _ = augment(x, np.array([40]), quiet, rng, position_columns=3)
    np.testing.assert_allclose(y[:, :3], x[:, :3], atol=1e-12)
    assert 0.4 < np.std(y[:, 3:] - x[:, 3:]) < 0.6
    with pytest.raises(ValueError, match="cfg.noise has 2 values; x has 5 columns"):
        augment(x, np.array([40]), AugmentConfig(noise=np.array([0.1, 0.1])), rng)
    with pytest.raises(ValueError, match="position_columns must lie in 0..5"):
        augment(x, np.array([40]), AugmentConfig(), rng, position_columns=6)
    with pytest.raises(ValueError, match="noise must be >= 0"):
        AugmentConfig(noise=np.array([0.1, -1.0])).validate()


def test_stitched_tasks_carry_the_extra_signal(recset_force):
    opts = "stats,template,smooth,rest,augment"
    res = stitch_like(recset_force, [0, 1, 2], n_tasks=6, options=opts, position_columns=3)
    for x, b, lab in zip(res.X, res.boundaries, res.labels, strict=True):
        assert x.shape[1] == 4 and lab == ["reach", "wipe", "retract"]
        edges = np.concatenate([[0], b, [len(x)]])
        f = [np.median(x[s:e, 3]) for s, e in zip(edges[:-1], edges[1:], strict=True)]
        # the force of the library's ProMPs: high while wiping, near zero else
        assert f[1] > 12 and abs(f[0]) < 4 and abs(f[2]) < 4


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

    from probseg.segmenters.neural import _slot_log_normals, log_duration_density

    index = {"a": 0, "b": 1}
    labels = [["a", "b"], ["a", "b"], ["a", "b"], ["b", "a"]]
    bounds = [np.array([100]), np.array([110]), np.array([90]), np.array([40])]
    lengths = [300, 320, 280, 100]
    got = _slot_log_normals(("a", "b"), labels, bounds, lengths, 1.0, index)
    la = np.log([100, 110, 90])
    # Student t with n - 1 = 2 dof, scale s * sqrt(1 + 1/n), s floored at 0.1
    assert got[0][0] == pytest.approx(la.mean()) and got[0][2] == 2.0
    assert got[0][1] == pytest.approx(max(la.std(ddof=1), 0.1) * np.sqrt(4 / 3))
    lb = np.log([200, 210, 190])
    assert got[1][1] == pytest.approx(max(lb.std(ddof=1), 0.1) * np.sqrt(4 / 3))
    # a sequence seen once: normal with the fixed spread
    once = _slot_log_normals(("b", "a"), labels, bounds, lengths, 1.0, index)
    assert once == [[pytest.approx(np.log(40)), 0.3], [pytest.approx(np.log(60)), 0.3]]
    assert _slot_log_normals(("a",), labels, bounds, lengths, 1.0, index) is None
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
    import probseg.segmenters.neural as nm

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


def test_stats_durations_are_capped_at_the_longest_seen(recset, monkeypatch):
    import probseg.transfer as tr

    seen = tr.recording_statistics(recset, [0, 1, 2]).durations
    monkeypatch.setattr(tr, "STATS_MAX_FACTOR", 1.0)
    res = tr.stitch_like(recset, [0, 1, 2], n_tasks=40, options="stats", seed=3)
    got = {lab: [] for lab in seen}
    for x, b, labs in zip(res.X, res.boundaries, res.labels, strict=True):
        for lab, d in zip(labs, np.diff(np.concatenate([[0], b, [len(x)]])), strict=True):
            got[lab].append(d)
    for lab, d in got.items():
        assert max(d) <= seen[lab].max()
    # the cap binds: a log-normal fitted to three durations draws above their
    # maximum now and then
    monkeypatch.setattr(tr, "STATS_MAX_FACTOR", 1e9)
    free = tr.stitch_like(recset, [0, 1, 2], n_tasks=40, options="stats", seed=3)
    longest = max(
        d
        for x, b in zip(free.X, free.boundaries, strict=True)
        for d in np.diff(np.concatenate([[0], b, [len(x)]]))
    )
    assert longest > max(v.max() for v in seen.values())


def test_smooth_ties_the_velocity_of_the_positions_only(recset_force, monkeypatch):
    import probseg.promp as pm

    seen = []
    real = pm.ProMP.condition

    def spy(self, vias):
        seen.extend(v.dofs for v in vias if v.kind == "velocity")
        return real(self, vias)

    monkeypatch.setattr(pm.ProMP, "condition", spy)
    kw = dict(n_tasks=4, seed=2, n_basis=12, options="stats,smooth")
    free = stitch_like(recset_force, [0, 1, 2], position_columns=3, **kw)
    # every velocity via-point observes x y z and leaves the force free
    assert seen and all(d == (0, 1, 2) for d in seen)
    seen.clear()
    stitch_like(recset_force, [0, 1, 2], **kw)
    assert seen and all(d is None for d in seen)
    # the positions still join smoothly, and the force is continuous in value
    sub = type(free)([x[:, :3] for x in free.X], free.boundaries, free.labels, None, None)
    assert _velocity_jumps(sub).max() < 2
    for x, b in zip(free.X, free.boundaries, strict=True):
        step = np.abs(np.diff(x[:, 3]))
        inner = np.delete(step, b - 1)
        # no jump: a junction moves the force no more than the steepest ramp does
        assert np.all(step[b - 1] <= 1.5 * inner.max())


def test_transfer_benchmark_selects_on_the_training_groups(tmp_path, recset):
    import json

    from benchmarks import transfer as bench
    from probseg.recordings import save_recordings

    # six recordings in three groups: every inner training side keeps two
    rng = np.random.default_rng(21)
    recs = [_recording(i, rng) for i in range(6)]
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

    from probseg.segmenters.neural import _mix_outputs

    rng = np.random.default_rng(3)
    outs = [rng.normal(0, 4, size=(4, 50)) for _ in range(3)]
    outs[0][0, :5] = [40.0, -40.0, 800.0, -800.0, 0.0]  # saturated logits stay finite
    mix = _mix_outputs(outs)
    assert mix.shape == (4, 50) and np.all(np.isfinite(mix))
    pb = np.mean([expit(o[0]) for o in outs], axis=0)
    np.testing.assert_allclose(expit(mix[0]), pb, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(mix[0, 5:], logit(pb[5:]), rtol=1e-9, atol=1e-9)
    pl = np.mean([softmax(o[1:], axis=0) for o in outs], axis=0)
    np.testing.assert_allclose(softmax(mix[1:], axis=0), pl, rtol=1e-10)
    np.testing.assert_allclose(np.exp(mix[1:]).sum(axis=0), 1.0, rtol=1e-12)
    # one member: its own probabilities
    one = _mix_outputs(outs[1:2])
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


def test_base_fit_recordings_tells_stitching_which_columns_are_positions(recset_force, monkeypatch):
    import probseg.transfer as tr
    from probseg.segmenters.base import Segmenter

    seen = []
    real = tr.stitch_like

    def spy(*args, **kwargs):
        seen.append(kwargs.get("position_columns"))
        return real(*args, **kwargs)

    monkeypatch.setattr(tr, "stitch_like", spy)

    class Fits(Segmenter):
        trains_on_stitched = True

        def _fit(self, X, boundaries, labels, dt):
            self.width_ = X[0].shape[1]

        def _predict(self, X, dt):
            return [np.array([], dtype=np.int64) for _ in X]

    class FitsPositions(Fits):
        position_columns = 3

    assert Fits().fit_recordings(recset_force, [0, 1, 2], n_stitched=3).width_ == 4
    assert FitsPositions().fit_recordings(recset_force, [0, 1, 2], n_stitched=3).width_ == 4
    assert seen == [None, 3]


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
