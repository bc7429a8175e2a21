"""Labels seen once in training are left out of the labelled HSMMs' states."""

from __future__ import annotations

import numpy as np
import pytest

from probseg.metrics import f_score
from probseg.segmenters.em_hsmm.changepoint import ChangepointHSMMSegmenter
from probseg.segmenters.em_hsmm.stationary import StationaryHSMMSegmenter
from probseg.segmenters.em_hsmm.supervision import drop_rare_labels
from tests.test_em_changepoint import DT, recurring


def test_drop_rare_labels_removes_their_segments_and_joins_the_neighbours():
    segs = [[(0, 5), (5, 9), (9, 20)], [(0, 4), (4, 8), (8, 12)]]
    labels = [["a", "once", "b"], ["b", "a", "b"]]
    with pytest.warns(UserWarning, match=r"\['once'\] have fewer than 2 segments"):
        s, lab, names, dropped = drop_rare_labels(segs, labels)
    assert s == [[(0, 5), (9, 20)], [(0, 4), (4, 8), (8, 12)]]
    assert lab == [["a", "b"], ["b", "a", "b"]]
    assert names == ["a", "b"] and dropped == ["once"]
    # when every label is that rare nothing is left out (and nothing is said)
    s, lab, names, dropped = drop_rare_labels([[(0, 3), (3, 6)]], [["x", "y"]])
    assert s == [[(0, 3), (3, 6)]] and names == ["x", "y"] and dropped == []


def _with_an_approach(seed: int):
    """``recurring`` recordings, the first one starting with a slow reach seen nowhere else."""
    X, B, L = recurring(6, seed=seed)
    reach = np.linspace([3.0, 3.0], X[0][0], 150) + 0.03 * np.random.default_rng(1).standard_normal(
        (150, 2)
    )
    X[0] = np.concatenate([reach, X[0]])
    B[0] = np.concatenate([[150], B[0] + 150])
    L[0] = ["approach", *L[0]]
    return X, B, L


@pytest.mark.parametrize("cls", [ChangepointHSMMSegmenter, StationaryHSMMSegmenter])
def test_a_label_seen_once_is_not_a_state(cls):
    X, B, L = _with_an_approach(seed=14)
    Xt, Bt, Lt = recurring(3, seed=15)
    with pytest.warns(UserWarning, match=r"\['approach'\]"):
        seg = cls().fit(X, B, L, dt=DT)
    assert seg.state_names_ == ["act0", "act1", "act2"] and seg.dropped_labels_ == ["approach"]
    pred = seg.predict_labels(Xt, dt=DT)
    assert all("approach" not in p for p in pred)
    assert f_score(Bt, seg.predict(Xt, dt=DT), margin=10).f >= 0.9
