"""Real-recording edge cases: inputs shorter than the network's context, labels the
training groups never saw, and the documented behaviour of each."""

from __future__ import annotations

import csv

import numpy as np
import pytest
from recording_fixtures import DT, make_recording

from benchmarks import compare
from probseg.recordings import RecordingSet, save_recordings

TINY = {"width": 12, "depth": 4, "epochs": 2, "batch_size": 8, "patience": 5, "stitched_n": 24}


@pytest.fixture(scope="module")
def neural_fitted():
    from probseg.segmenters.neural import NeuralSegmenter

    rng = np.random.default_rng(11)
    rs = RecordingSet([make_recording(i, rng) for i in range(4)], DT, "cartesian", list("xyz"))
    return NeuralSegmenter(features="speed", seed=0, **TINY).fit_recordings(rs), rs


def test_input_shorter_than_the_receptive_field_is_segmented_with_padding(neural_fitted):
    """Documented: the network pads its context, so a recording shorter than the
    receptive field (but at least ``min_length`` samples at the model's rate) is
    segmented; its boundaries and probabilities have the usual form."""
    model, rs = neural_fitted
    rf = model.receptive_field()
    short = rs.recordings[0].data[: rf // 2]
    assert model.min_length <= len(short) < rf
    b = model.predict([short], dt=DT)[0]
    assert b.dtype == np.int64 and np.all((b > 0) & (b < len(short)))
    assert np.all(np.diff(b) > 0)
    p = model.predict_proba([short], dt=DT)[0]
    assert p.shape == (len(short),) and np.all((p >= 0) & (p <= 1))


def test_input_shorter_than_min_length_names_the_trajectory_and_counts(neural_fitted):
    model, _ = neural_fitted
    with pytest.raises(ValueError, match=r"X\[1\] must have at least 8 steps; got 5"):
        model.predict([np.zeros((40, 3)), np.zeros((5, 3))], dt=DT)


def test_labels_only_in_the_held_out_group_are_documented_behaviour(neural_fitted):
    """A label the training recordings never had cannot be predicted: the model
    names the segments with the training vocabulary only (the label ARI then
    measures how the unseen segment was absorbed)."""
    model, _ = neural_fitted
    rng = np.random.default_rng(12)
    unseen = make_recording(9, rng, extra_label="park", park=[0.1, 0.1, 0.0])
    labels = model.predict_labels([unseen.data], dt=DT)[0]
    assert set(labels) <= {"reach", "wipe", "retract"}
    assert len(labels) == len(model.predict([unseen.data], dt=DT)[0]) + 1


def test_compare_scores_a_held_out_label_unseen_in_training(tmp_path):
    rng = np.random.default_rng(13)
    recs = [make_recording(i, rng) for i in range(3)]
    recs.append(make_recording(3, rng, extra_label="park", park=[0.1, 0.1, 0.0]))
    folder = save_recordings(tmp_path / "unseen", recs, dt=DT, dof_names=list("xyz"))
    out = tmp_path / "res"
    args = ["--real", str(folder), "--segmenters", "zvc,uniform", "--out", str(out)]
    assert compare.main(args + ["--no-progress"]) == 0
    with open(out / "compare.csv", newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if r["headline"] == "True"]
    assert {r["segmenter"] for r in rows} == {"zvc", "uniform"}
    assert all(r["error"] == "" for r in rows)
    # the held-out group's extra boundary is a true boundary every segmenter is scored on
    n_true = sum(len(r.boundaries) for r in recs)
    assert all(int(r["tp"]) + int(r["fn"]) == n_true for r in rows)
