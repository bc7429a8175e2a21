"""probseg.corpus: the varied synthetic corpus for a general boundary detector."""

from __future__ import annotations

import numpy as np
import pytest

from probseg.corpus import CorpusConfig, general_corpus, random_library


def test_corpus_is_reproducible_and_varied():
    cfg = CorpusConfig(builtin_fraction=0.25)
    X, B, S = general_corpus(24, seed=3, config=cfg)
    X2, B2, S2 = general_corpus(24, seed=3, config=cfg)
    assert S == S2
    for a, b, ba, bb in zip(X, X2, B, B2, strict=True):
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(ba, bb)
    other, _, _ = general_corpus(24, seed=4, config=cfg)
    assert any(
        a.shape != b.shape or not np.array_equal(a, b) for a, b in zip(X, other, strict=True)
    )
    assert len(X) == 24 and {"random"} < set(S)
    channels = {x.shape[1] for x in X}
    assert len(channels) > 3 and min(channels) >= 1 and max(channels) <= 20
    for x, b in zip(X, B, strict=True):
        assert np.isfinite(x).all()
        assert len(b) >= 1 and np.all(np.diff(b) > 0) and b[0] > 0 and b[-1] < len(x)


def test_random_library_primitives_are_smooth_point_to_point_movements():
    rng = np.random.default_rng(0)
    lib = random_library(rng, n_dofs=4, n_primitives=3, dt=0.02, periodic_fraction=0.0)
    assert lib.n_primitives == 3 and lib.n_dofs == 4 and lib.space == "cartesian"
    for name in lib.names:
        for d in lib.demos[name]:
            v = np.diff(d, axis=0)
            # starts and ends at rest, moves in between
            peak = np.abs(v).max()
            assert np.abs(v[0]).max() < 0.05 * peak and np.abs(v[-1]).max() < 0.05 * peak
    # every transition is allowed: the grammar is drawn by the corpus
    assert lib.transitions.all()


@pytest.mark.parametrize(
    "bad, match",
    [
        ({"channels": (0, 3)}, "channels"),
        ({"segments": (4, 2)}, "segments"),
        ({"rest_s": (-1.0, 1.0)}, "rest_s"),
        ({"noise": ()}, "noise"),
        ({"smooth_fraction": 1.5}, "smooth_fraction"),
        ({"dt": 0.0}, "dt"),
    ],
)
def test_corpus_config_refuses_bad_ranges(bad, match):
    with pytest.raises(ValueError, match=match):
        CorpusConfig(**bad).validate()
    with pytest.raises(ValueError, match="n_tasks"):
        general_corpus(0)


def test_blend_share_makes_neighbours_overlap_and_leaves_the_default_stream():
    base = dict(
        builtin_fraction=0.0,
        smooth_fraction=0.0,
        hold_fraction=0.0,
        periodic_fraction=0.0,
        noise=(0.0,),
        rest_s=(0.0, 0.0),
    )

    def boundary_speed(cfg):
        X, B, _ = general_corpus(16, seed=2, config=cfg)
        out = []
        for x, b in zip(X, B, strict=True):
            s = np.linalg.norm(np.gradient(x, axis=0), axis=1)
            out.extend(s[b] / np.median(s))
        return np.median(out)

    rest = boundary_speed(CorpusConfig(**base))
    blend = boundary_speed(CorpusConfig(**base, blend_share=1.0))
    # blended, the two pieces move together at the boundary: the speed there is
    # about twice what it is where they meet one after the other
    assert blend > 1.5 * rest, (rest, blend)
    # blend_share 0 draws nothing: the same corpus as before the setting existed
    X0, _, _ = general_corpus(8, seed=5)
    X1, _, _ = general_corpus(8, seed=5, config=CorpusConfig(blend_share=0.0))
    for a, b in zip(X0, X1, strict=True):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match="blend_share"):
        general_corpus(4, config=CorpusConfig(blend_share=1.5))
