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
