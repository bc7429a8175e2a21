"""benchmarks.column_ablation: column subsets by name, leave one recording out."""

from __future__ import annotations

import json

import numpy as np
import pytest
from recording_fixtures import DT

from benchmarks import column_ablation
from probseg.metrics import f_score
from probseg.recordings import save_recordings
from probseg.segmenters.base import get_segmenter


def test_column_subsets_match_names_and_reject_bad_specs():
    names = ["a_x", "a_y", "a_fx", "b_x"]
    got = column_ablation.column_subsets(names, ["pos=_(x|y)$", "a=^a_"])
    assert got == {"pos": [0, 1, 3], "a": [0, 1, 2]}
    with pytest.raises(ValueError, match="NAME=REGEX"):
        column_ablation.column_subsets(names, ["pos"])
    with pytest.raises(ValueError, match="matches none"):
        column_ablation.column_subsets(names, ["q=_q"])


def test_ablation_scores_each_held_out_recording(recset_force, tmp_path, capsys):
    folder = tmp_path / "rec"
    save_recordings(folder, recset_force)
    params = {"emission_weight": 0.3, "n_iter": 3}
    rc = column_ablation.main(
        [str(folder), "--columns", "pos=^(x|y|z)$", "--margin", "5"]
        + [f"--param={k}={json.dumps(v)}" for k, v in params.items()]
    )
    assert rc == 0
    row = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert row["columns"] == "pos" and row["n_columns"] == 3
    # the first fold, recomputed by hand: fitted on recordings 1-3, scored on 0
    recs = recset_force.recordings
    m = get_segmenter("em_changepoint", **params)
    m.fit(
        [r.data[:, :3] for r in recs[1:]],
        [r.boundaries for r in recs[1:]],
        [r.labels for r in recs[1:]],
        dt=DT,
    )
    pred = np.asarray(m.predict([recs[0].data[:, :3]], dt=DT)[0])
    assert row["f_per_fold"][0] == pytest.approx(f_score([recs[0].boundaries], [pred], margin=5).f)
    assert len(row["f_per_fold"]) == len(recs)
    assert row["true"] == sum(len(r.boundaries) for r in recs)
