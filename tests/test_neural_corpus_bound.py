"""The bound on the stitched corpus of ``fit_recordings`` (``stitched_steps``)."""

from __future__ import annotations

import numpy as np
import pytest
from recording_fixtures import DT

from probseg.segmenters.neural import NeuralSegmenter
from probseg.segmenters.neural import recordings as pipeline
from probseg.segmenters.neural.recordings import MIN_STITCHED_TASKS, stitched_corpus_size


def test_corpus_size_counts_tasks_at_the_model_rate():
    # mean length 200 samples at 0.01 s = 100 steps at 0.02 s
    lengths, dt, mdt = [100, 300], 0.01, 0.02
    n, note = stitched_corpus_size(400, 5_000, lengths, dt, mdt)
    assert n == 50 and "50 tasks instead of 400" in note and "100 model steps" in note
    # unbound: the bound holds all the tasks asked for, or there is none
    assert stitched_corpus_size(30, 5_000, lengths, dt, mdt) == (30, None)
    assert stitched_corpus_size(400, None, lengths, dt, mdt) == (400, None)
    # never below the floor, never above what was asked for
    assert stitched_corpus_size(400, 10, lengths, dt, mdt)[0] == MIN_STITCHED_TASKS
    assert stitched_corpus_size(5, 10, lengths, dt, mdt) == (5, None)
    # no rate (samples are steps) and an upsampling model rate
    assert stitched_corpus_size(400, 4_000, lengths, None, None)[0] == 20
    assert stitched_corpus_size(400, 40_000, lengths, 0.04, 0.02)[0] == 100


def test_fit_recordings_stitches_the_bounded_corpus(recset, monkeypatch):
    asked = {}
    real = pipeline.stitch_like

    def spy(*args, **kwargs):
        asked["n_tasks"] = kwargs["n_tasks"]
        return real(*args, **kwargs)

    copies = {}
    real_ft = pipeline.finetune_on_recordings

    def spy_ft(seg, gen, real_x, real_b, real_l, dt, n_stitched=None):
        copies["n"] = n_stitched
        return real_ft(seg, gen, real_x, real_b, real_l, dt, n_stitched)

    monkeypatch.setattr(pipeline, "stitch_like", spy)
    monkeypatch.setattr(pipeline, "finetune_on_recordings", spy_ft)
    per_task = np.mean([len(recset.recordings[i].data) for i in range(3)]) * DT / 0.02
    bound = int(25 * per_task) + 1  # room for 25 of the 60 tasks asked for
    m = NeuralSegmenter(
        features="speed",
        width=8,
        depth=2,
        epochs=1,
        finetune_epochs=1,
        batch_size=8,
        stitched_n=60,
        stitched_steps=bound,
        threads=1,
        transfer="stats,rest,finetune",
    )
    with pytest.warns(UserWarning, match="25 tasks instead of 60"):
        m.fit_recordings(recset, [0, 1, 2])
    assert asked["n_tasks"] == 25 and m.n_stitched_ == 25 and copies["n"] == 25
    assert any("stitched_steps" in n for n in m.transfer_notes_)
    # unbounded: the tasks asked for
    m.set_params(stitched_steps=None)
    m.fit_recordings(recset, [0, 1, 2])
    assert asked["n_tasks"] == 60 and m.n_stitched_ == 60
    assert not any("stitched_steps" in n for n in m.transfer_notes_)


@pytest.mark.parametrize("bad", [0, -5, 2.5, True, "many"])
def test_stitched_steps_must_be_a_positive_integer(recset, bad):
    m = NeuralSegmenter(stitched_steps=bad, threads=1)
    with pytest.raises(ValueError, match="stitched_steps must be a positive integer or None"):
        m.fit_recordings(recset, [0, 1, 2])
