"""probseg.simreal: recording statistics, augmentation, stitched look-alike tasks."""

from __future__ import annotations

import numpy as np
import pytest
from recording_fixtures import DT, make_recording, min_jerk_xyz

from probseg.recordings import Recording, RecordingSet
from probseg.simreal import (
    AugmentConfig,
    augment,
    recording_statistics,
    stitch_like,
    trim_rests,
)


def test_trim_rests_finds_head_and_tail():
    rng = np.random.default_rng(0)
    x = np.concatenate(
        [np.zeros((40, 3)), min_jerk_xyz(np.zeros(3), np.ones(3), 100), np.ones((25, 3))]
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
    held = make_recording(9, rng, extra_label="only_here")
    rs = RecordingSet(list(recset.recordings[:3]) + [held], DT, "cartesian", ["x", "y", "z"])
    out = stitch_like(rs, [0, 1, 2], n_tasks=10, seed=0, options="stats", n_basis=12)
    assert {s for lab in out.labels for s in lab} == {"reach", "wipe", "retract"}
    assert out.library.names == ["reach", "retract", "wipe"]
    with pytest.raises(ValueError, match="indices is empty"):
        stitch_like(rs, [], n_tasks=3)


def test_stitch_like_drops_labels_with_one_segment(recset):
    rng = np.random.default_rng(11)
    recs = [make_recording(i, rng, extra_label="rare" if i == 0 else None) for i in range(3)]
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


def test_template_durations_follow_one_trainingmake_recording(recset, monkeypatch):
    import probseg.simreal.tasks as tr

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
    recs = [make_recording(i, rng, extra_label="reach", tail=6) for i in range(3)]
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
    from probseg.planning import TaskPlan
    from probseg.stitch import Renderer

    # the task rendered without its holds: one ramp per moving segment
    x = np.concatenate([5.0 + np.arange(4), 9.0 + np.arange(5)])[:, None]
    b = np.array([4])
    plan = TaskPlan([3, 5, 7, 9], [2, 4, 3, 5], [1, 1, 1], None, None, [True, False, True, False])
    y, bounds = Renderer.insert_holds(plan, x, b)
    np.testing.assert_array_equal(bounds, [2, 6, 9])
    assert y[:2, 0].tolist() == [5.0, 5.0]  # a first hold takes the task's first sample
    assert y[2:6, 0].tolist() == [5.0, 6.0, 7.0, 8.0]
    assert y[6:9, 0].tolist() == [8.0, 8.0, 8.0]  # the last sample before it
    assert y[9:, 0].tolist() == [9.0, 10.0, 11.0, 12.0, 13.0]
    same = TaskPlan([1, 2], [3, 4], [1], None, None)
    np.testing.assert_array_equal(Renderer.insert_holds(same, x[:7], np.array([3]))[1], [3])
    with pytest.raises(ValueError, match="not a hold"):
        TaskPlan([1, 2], [3, 4], [1], None, None, [True, True])


def test_moving_durations_leave_out_the_rests(recset):
    from probseg.simreal import moving_durations

    with_rest = moving_durations(recset, [0, 1], rest=True)
    without = moving_durations(recset, [0, 1], rest=False)
    for (q1, d1), (q2, d2) in zip(
        with_rest["per_recording"], without["per_recording"], strict=True
    ):
        assert q1 == q2 == ["reach", "wipe", "retract"]
        assert d1[1] == d2[1]
        # the fixture rests 30 samples before and 20 after moving
        assert 22 <= d2[0] - d1[0] <= 34 and 12 <= d2[2] - d1[2] <= 24


def test_stitch_like_without_stats_allows_every_transition_when_the_graph_is_stuck():
    # the retract ends far from where any phase starts: Algorithm 1's graph
    # has no successor for it, so the walk falls back to every transition
    rng = np.random.default_rng(12)
    recs = [make_recording(i, rng, park=[0.0, 0.8, 0.0]) for i in range(3)]
    rs = RecordingSet(recs, DT, "cartesian", ["x", "y", "z"])
    with pytest.warns(UserWarning, match="every transition is allowed"):
        out = stitch_like(rs, n_tasks=6, seed=0, options="none", n_basis=12)
    assert out.library.transitions.all()
    # with the recordings' own sequences the graph is not needed at all
    out = stitch_like(rs, n_tasks=6, seed=0, options="stats", n_basis=12)
    assert all(lab == ["reach", "wipe", "retract"] for lab in out.labels)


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


def test_stats_durations_are_capped_at_the_longest_seen(recset, monkeypatch):
    import probseg.simreal.tasks as tr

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


def test_base_fit_recordings_tells_stitching_which_columns_are_positions(recset_force, monkeypatch):
    import probseg.simreal as tr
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


# ------------------------------------------------------------ joint recordings
def _joint_recordings(n=4, seed=5, d=5, still=1):
    """A person's joint angles (degrees, no robot): ``d`` mixtures of a wiping
    movement's x y z; column ``still`` does not move (sensor noise only)."""
    rng = np.random.default_rng(seed)
    mix = 60.0 * np.random.default_rng(0).standard_normal((3, d))
    mix[:, still] = 0.0
    recs = []
    for i in range(n):
        r = make_recording(i, rng)
        q = 20.0 + r.data @ mix + 0.05 * rng.standard_normal((r.n_steps, d))
        recs.append(Recording(r.name, q, r.segments, group=r.group))
    return RecordingSet(recs, DT, "joint", [f"q{k}" for k in range(d)])


def test_augment_never_rotates_or_tilts_joint_data():
    rng = np.random.default_rng(4)
    x = np.cumsum(rng.standard_normal((90, 5)), axis=0)
    spin = AugmentConfig(
        warp=0, speed=(1, 1), amplitude=(1, 1), rotation_deg=30, tilt_deg=40, offset=0
    )
    # the same draws: Cartesian positions are turned, joint angles are not
    turned, _ = augment(x, np.array([40]), spin, np.random.default_rng(7))
    assert not np.allclose(turned, x, atol=1e-3)
    for p in (None, 3):
        y, nb = augment(x, np.array([40]), spin, np.random.default_rng(7), p, space="joint")
        np.testing.assert_allclose(y, x, atol=1e-12)
        np.testing.assert_array_equal(nb, [40])
    x3 = x[:, :3]  # three joint angles are no x y z either: no tilt
    y, _ = augment(x3, np.array([40]), spin, np.random.default_rng(7), space="joint")
    np.testing.assert_allclose(y, x3, atol=1e-12)
    with pytest.raises(ValueError, match="space must be one of"):
        augment(x, np.array([40]), spin, rng, space="polar")


def test_augment_config_for_a_space():
    # Cartesian: exactly the defaults, in metres
    assert AugmentConfig.for_space("cartesian", 0.01, np.ones(3)) == AugmentConfig(noise=0.01)
    spread = np.array([30.0, 2.0, 0.5])
    cfg = AugmentConfig.for_space("joint", np.array([0.1, 0.0, 0.2]), spread).validate()
    assert cfg.rotation_deg == 0 and cfg.tilt_deg == 0
    from probseg.simreal import RELATIVE_OFFSET

    np.testing.assert_allclose(cfg.offset, RELATIVE_OFFSET * spread)
    assert AugmentConfig.for_space("joint").offset == 0.0
    # the offset per column: each shifted by its own scale, constant in time
    x = np.zeros((200, 3))
    quiet = AugmentConfig(warp=0, speed=(1, 1), amplitude=(1, 1), offset=cfg.offset)
    shifts = np.array(
        [augment(x, np.array([90]), quiet, np.random.default_rng(k), space="joint")[0][0]
         for k in range(400)]
    )  # fmt: skip
    np.testing.assert_allclose(shifts.std(axis=0), cfg.offset, rtol=0.15)
    with pytest.raises(ValueError, match="cfg.offset has 2 values; x has 3 columns"):
        augment(
            x, np.array([90]), AugmentConfig(offset=np.array([1.0, 1.0])), np.random.default_rng(0)
        )
    with pytest.raises(ValueError, match="offset must be >= 0"):
        AugmentConfig(offset=np.array([0.1, -1.0])).validate()


def test_statistics_of_joint_recordings_are_per_column():
    rs = _joint_recordings()
    st = recording_statistics(rs, [0, 1, 2])
    assert st.space == "joint" and st.noise_columns.shape == (5,)
    # white noise of 0.05 degrees in every joint
    assert np.all((st.noise_columns > 0.035) & (st.noise_columns < 0.065))
    ref = np.concatenate([r.data for r in rs.recordings[:3]]).std(axis=0)
    np.testing.assert_allclose(st.spread, ref)
    # Cartesian positions alone: one noise level, as before
    assert recording_statistics(_cartesian_of(rs), [0, 1, 2]).noise_columns is None


def _cartesian_of(rs):
    return RecordingSet(list(rs.recordings), rs.dt, "cartesian", rs.dof_names)


def test_stitch_like_stitches_joint_recordings_in_joint_space_without_turning_them():
    rs = _joint_recordings()
    opts = "stats,template,smooth,rest,augment"
    res = stitch_like(rs, [0, 1, 2], n_tasks=8, seed=0, options=opts)
    assert res.library.space == "joint" and res.library.robot is None
    for x, b, lab in zip(res.X, res.boundaries, res.labels, strict=True):
        assert x.shape[1] == 5 and lab == ["reach", "wipe", "retract"]
        assert len(b) == 2 and 0 < b[0] < b[1] < len(x)
        # the joints keep their place (degrees about 20, not metres) ...
        assert abs(np.median(x[:, 1]) - 20.0) < 1.0
        # ... and the still joint stays still: a rotation about "the vertical"
        # would turn some of q0 (several degrees of movement) into it
        assert x[:, 1].std() < 0.2 < x[:, 0].std()
    # without stats (Algorithm 1's walk through stitch()) the tasks are joint angles too
    walk = stitch_like(rs, [0, 1, 2], n_tasks=4, seed=0, options="none", n_basis=12)
    assert all(x.shape[1] == 5 and abs(np.median(x[:, 1]) - 20.0) < 1.0 for x in walk.X)


def test_cartesian_stitching_keeps_the_cartesian_augmentation(recset):
    # the default augmentation of Cartesian recordings is AugmentConfig(noise=measured)
    opts = "stats,rest,augment"
    got = stitch_like(recset, [0, 1, 2], n_tasks=5, seed=2, options=opts, n_basis=12)
    cfg = AugmentConfig(noise=got.stats.noise_level)
    ref = stitch_like(
        recset, [0, 1, 2], n_tasks=5, seed=2, options=opts, n_basis=12, augment_config=cfg
    )
    for a, c in zip(got.X, ref.X, strict=True):
        np.testing.assert_array_equal(a, c)
