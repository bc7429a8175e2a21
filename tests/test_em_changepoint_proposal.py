"""A boundary detector's evidence inside the change-point HSMM (``em_changepoint``, ``proposal=``).

Checks: the evidence of each bin edge against its definition (the log-odds of
the detector's largest probability within half a bin, clipped, weighted);
that it enters every segment's score at the segment's first edge and decides
the segmentation when it is strong; the shipped detector end to end with
save/load (the detector's bytes travel inside the model); and the errors.
"""

from __future__ import annotations

import numpy as np
import pytest
from test_em_changepoint import DT, planted

from probseg.segmenters import get_segmenter
from probseg.segmenters.em_hsmm.changepoint import ChangepointHSMMSegmenter
from probseg.segmenters.em_hsmm.changepoint_proposal import (
    BinsWithEdges,
    edge_evidence,
    with_edges,
)


def test_edge_evidence_is_the_weighted_log_odds_of_the_nearest_peak():
    prob = np.zeros(40)
    prob[10] = 0.9  # within half a bin (2 samples) of edge 3 (sample 12)? no: 2 away
    prob[21] = 0.5
    prob[33] = 1.0
    got = edge_evidence(prob, 10, 4, 2.0)
    clip = 1e-3

    def logit(p):
        p = min(max(p, clip), 1 - clip)
        return np.log(p / (1 - p))

    want = np.zeros(10)
    for b in range(1, 10):
        c = 4 * b
        want[b] = 2.0 * logit(prob[max(0, c - 2) : min(40, c + 3)].max())
    np.testing.assert_allclose(got, want)
    assert got[0] == 0.0
    assert got[8] == pytest.approx(2.0 * logit(1.0))  # clipped, finite
    with pytest.raises(ValueError, match="finite"):
        edge_evidence(np.array([0.1, np.nan, 0.2]), 2, 1, 1.0)


def test_evidence_enters_each_segment_at_its_first_edge_and_can_decide():
    X, B, _ = planted(2, 4)
    seg = ChangepointHSMMSegmenter(init="none", emission_weight=0.3, n_iter=3).fit(X, dt=DT)
    params = seg._model()
    z = seg._features(X[0])
    lat = seg._lattice(len(z))
    edge = np.random.default_rng(0).normal(size=len(z))
    edge[0] = 0.0
    plain = seg._scores(params, z, lat, seg.emission_weight_)
    carried = seg._scores(params, with_edges(z, edge), lat, seg.emission_weight_)
    np.testing.assert_allclose(carried - plain, np.repeat(edge[lat.seg_start][:, None], 1, 1))
    # strong evidence for other cuts moves the segmentation onto them
    wanted = np.array([12, 30, 47])
    strong = np.full(len(z), -40.0)
    strong[0] = 0.0
    strong[wanted] = 40.0
    bins, _ = seg._viterbi(params, with_edges(z, strong), seg.emission_weight_)
    np.testing.assert_array_equal(np.asarray(bins)[1:-1] if bins[0] == 0 else bins, wanted)
    # arrays derived from the bins carry no evidence
    assert getattr(with_edges(z, strong) - 1.0, "edge", None) is None
    assert isinstance(with_edges(z, strong), BinsWithEdges)


def test_the_shipped_activity_detector_as_proposal_saves_and_loads(tmp_path):
    X, B, L = planted(3, 5)
    seg = get_segmenter("em_changepoint", init="none", proposal="activity", n_iter=3)
    seg.fit(X, dt=DT)
    assert seg.proposal_model_.dtype == np.uint8 and seg.proposal_model_.size > 1000
    plain = ChangepointHSMMSegmenter(init="none", n_iter=3).fit(X, dt=DT)
    p_with = seg.predict_proba(X, dt=DT)
    p_without = plain.predict_proba(X, dt=DT)
    assert any(not np.allclose(a, b) for a, b in zip(p_with, p_without, strict=True))
    path = tmp_path / "cp.npz"
    seg.save(path)
    back = ChangepointHSMMSegmenter.load(path)
    for a, b in zip(seg.predict(X, dt=DT), back.predict(X, dt=DT), strict=True):
        np.testing.assert_array_equal(a, b)
    for a, b in zip(p_with, back.predict_proba(X, dt=DT), strict=True):
        np.testing.assert_allclose(a, b)
    # semi-supervised too: the weight choice sees the evidence
    semi = ChangepointHSMMSegmenter(proposal="activity").fit(X, B, L, dt=DT)
    assert len(semi.predict(X, dt=DT)) == 3


def test_proposal_errors(tmp_path):
    X, B, L = planted(2, 0)
    with pytest.raises(ValueError, match="neither a shipped detector"):
        ChangepointHSMMSegmenter(init="none", proposal="nothing-here").fit(X, dt=DT)
    with pytest.raises(ValueError, match="needs the data's dt"):
        ChangepointHSMMSegmenter(init="none", proposal="activity").fit(X)
    with pytest.raises(ValueError, match="engine='closed_form'"):
        ChangepointHSMMSegmenter(init="none", proposal="activity", engine="pyro").fit(X, dt=DT)
    with pytest.raises(ValueError, match="proposal_weight"):
        ChangepointHSMMSegmenter(init="none", proposal_weight=-1.0).fit(X, dt=DT)
    no_proba = get_segmenter("uniform").fit(X, B, dt=DT)
    path = tmp_path / "uniform.npz"
    no_proba.save(path)
    with pytest.raises(ValueError, match="has no predict_proba"):
        ChangepointHSMMSegmenter(init="none", proposal=str(path)).fit(X, dt=DT)
    foreign = tmp_path / "foreign.npz"
    foreign.write_bytes(b"not a model")
    with pytest.raises(ValueError, match="cannot be used"):
        ChangepointHSMMSegmenter(init="none", proposal=str(foreign)).fit(X, dt=DT)
    # without dt, prediction takes the fitted rate (as every segmenter does)
    seg = ChangepointHSMMSegmenter(init="none", proposal="activity", n_iter=1).fit(X, dt=DT)
    for a, b in zip(seg.predict(X), seg.predict(X, dt=DT), strict=True):
        np.testing.assert_array_equal(a, b)


def test_auto_chooses_the_evidence_with_the_weight_by_inner_cross_validation():
    X, B, L = planted(3, 6)
    seg = ChangepointHSMMSegmenter(proposal="activity").fit(X, B, L, dt=DT)
    assert seg.proposal_weight_ in (0.0, 1.0)
    assert (seg.proposal_model_ is None) == (seg.proposal_weight_ == 0.0)
    # the chosen pair has the best summed held-out F of all pairs (ties to no evidence)
    probe = ChangepointHSMMSegmenter(proposal="activity", proposal_weight=1.0)
    probe.trend_ = seg.trend_  # the same model as the fit's (a drift with labels)
    Z, segs = probe._training_bins(X, B, DT, "change-point")
    probe._set_proposal(DT)
    Z = [probe._with_evidence(z, x, DT) for z, x in zip(Z, X, strict=True)]
    from probseg.segmenters.em_hsmm.stationary import WEIGHT_GRID

    best = {}
    for gamma in (0.0, 1.0):
        Zg = [with_edges(np.asarray(z), gamma * z.edge) for z in Z]
        probe._set_limits([e - s for ss in segs for s, e in ss], Zg, DT)
        sc = probe._weight_cv_scores(X, B, L, Zg, segs, sorted(set(L[0])), DT, WEIGHT_GRID)
        best[gamma] = sc.max()
    chosen = max(best, key=lambda g: (best[g], -g))
    assert seg.proposal_weight_ == chosen
    assert max(seg.weight_scores_) == pytest.approx(best[chosen])
