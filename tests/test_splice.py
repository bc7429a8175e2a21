"""The ``splice`` option: training tasks made of the recordings' own labelled segments."""

from __future__ import annotations

import numpy as np
import pytest
from recording_fixtures import DT, make_recording

from probseg.recordings import RecordingSet
from probseg.simreal import splice as splice_mod
from probseg.simreal import stitch_like
from probseg.simreal.splice import junction, segment_pool, splice_tasks


def test_junction_continues_position_then_leaves_the_segment():
    rng = np.random.default_rng(0)
    t = np.linspace(0, 1, 40)[:, None]
    prev = np.hstack([np.sin(3 * t), t**2])
    seg = np.hstack([np.cos(2 * t), 1.0 - t]) + 5.0  # far from prev's end
    seg += 1e-3 * rng.standard_normal(seg.shape)
    w = 10
    out = junction(prev, seg, w)
    v_prev = (prev[-1] - prev[-4]) / 3
    # the first sample is the extrapolated next sample of prev: no jump into the segment
    np.testing.assert_allclose(out[0], prev[-1] + v_prev, atol=1e-12)
    # from sample w on, the segment is its own
    np.testing.assert_array_equal(out[w:], seg[w:])
    assert not np.allclose(out[:w], seg[:w])


def test_junction_continues_velocity():
    # a segment that starts where prev would go next, at another velocity: the bend
    # turns its first velocity into prev's (to the discretisation of a slope over w)
    t = np.arange(200.0)[:, None]
    prev = 0.01 * t
    w = 50
    v_prev = 0.01
    seg = prev[-1] + v_prev - 0.03 * np.arange(100.0)[:, None]
    out = junction(prev, seg, w)
    m0 = v_prev - (-0.03)
    np.testing.assert_allclose(out[1, 0] - out[0, 0], v_prev, atol=0.05 * m0)
    assert abs((seg[1, 0] - seg[0, 0]) - v_prev) > 0.5 * m0  # the bend did something


def _recordings(n=4, seed=5):
    rng = np.random.default_rng(seed)
    return RecordingSet(
        [make_recording(i, rng) for i in range(n)], DT, "cartesian", ["x", "y", "z"]
    )


def test_spliced_tasks_are_the_recordings_segments_joined_at_their_boundaries(monkeypatch):
    rs = _recordings()
    monkeypatch.setattr(splice_mod, "SPLICE_TEMPO_SIGMA", 0.0)  # no tempo: segments as recorded
    pool = segment_pool(rs, [0, 1, 2])
    X, B, L = splice_tasks(rs, [0, 1, 2], 8, np.random.default_rng(1), dt=DT)
    width = int(round(splice_mod.JUNCTION_S / DT))
    n_segments = {len(rs.recordings[i].segments) for i in (0, 1, 2)}
    for x, b, lab in zip(X, B, L, strict=True):
        assert len(lab) == len(b) + 1 and len(lab) in n_segments
        assert all(a != c for a, c in zip(lab, lab[1:], strict=False))  # a boundary: a new label
        edges = np.concatenate([[0], b, [len(x)]])
        for j, (s, e) in enumerate(zip(edges[:-1], edges[1:], strict=True)):
            piece = x[s:e]
            # after its junction window, each piece is one of the pool's segments of its label
            skip = 0 if j == 0 else min(width, len(piece) // 2)
            match = [
                seg
                for name, seg in pool
                if name == lab[j]
                and len(seg) == len(piece)
                and np.array_equal(seg[skip:], piece[skip:])
            ]
            assert match, f"piece {j} ({lab[j]}) is not a recorded segment"
    # the same seed, the same tasks
    X2, B2, _ = splice_tasks(rs, [0, 1, 2], 8, np.random.default_rng(1), dt=DT)
    for a, c in zip(X, X2, strict=True):
        np.testing.assert_array_equal(a, c)


def test_spliced_tasks_read_only_the_training_recordings():
    rng = np.random.default_rng(9)
    held = make_recording(9, rng, extra_label="only_here")
    rs = _recordings(3)
    rs = RecordingSet([*rs.recordings, held], DT, "cartesian", ["x", "y", "z"])
    _, _, L = splice_tasks(rs, [0, 1, 2], 20, np.random.default_rng(0), dt=DT)
    assert {s for lab in L for s in lab} <= {"reach", "wipe", "retract"}


def test_stitch_like_splices_half_of_its_tasks():
    rs = _recordings()
    opts = "stats,template,smooth,rest,augment"
    plain = stitch_like(rs, [0, 1, 2], n_tasks=10, seed=3, options=opts, n_basis=12)
    both = stitch_like(rs, [0, 1, 2], n_tasks=10, seed=3, options=opts + ",splice", n_basis=12)
    assert len(both.X) == 10 and len(both.boundaries) == len(both.labels) == 10
    for x, b, lab in zip(both.X, both.boundaries, both.labels, strict=True):
        assert np.isfinite(x).all() and len(lab) == len(b) + 1
        assert np.all(np.diff(b) > 0) and b[0] > 0 and b[-1] < len(x)
    # the first half are stitched as without the option (their plans come first), the
    # second half spliced: their labels follow no ProMP task plan but the recordings' counts
    assert [lab for lab in both.labels[:5]] == [lab for lab in plain.labels[:5]]
    with pytest.raises(ValueError, match="stitch option"):
        stitch_like(rs, [0, 1, 2], n_tasks=4, options="stats,splise")
