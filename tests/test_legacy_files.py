"""Model files written before the layout change still load and predict the same.

``tests/data/legacy/`` holds models fitted and saved by probseg at commit c7c59fa
(the EM learner then lived in ``baselines.em_hsmm``), the inputs they were
tried on and the boundaries they predicted then.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from probseg.segmenters.base import Segmenter

LEGACY = Path(__file__).parent / "data" / "legacy"


def _inputs():
    with np.load(LEGACY / "inputs.npz") as f:
        n = len([k for k in f.files if k.startswith("arr_")])
        return [f[f"arr_{i}"] for i in range(n)], float(f["dt"])


@pytest.mark.parametrize("name", ["zvc", "em_hsmm"])
def test_a_model_saved_under_the_old_layout_predicts_as_before(name):
    X, dt = _inputs()
    expected = json.loads((LEGACY / "predictions.json").read_text())[name]
    seg = Segmenter.load(LEGACY / f"{name}.npz")
    got = seg.predict(X, dt=dt)
    assert [b.tolist() for b in got] == expected


def test_the_em_file_names_the_old_class_path():
    # the file really is one of the old layout: its class path is the moved one
    from probseg._io import load_npz
    from probseg.segmenters.base import FORMAT, MOVED, SCHEMA_VERSION

    _arrays, meta = load_npz(LEGACY / "em_hsmm.npz", FORMAT, SCHEMA_VERSION)
    assert meta["class"] in MOVED
    loaded = Segmenter.load(LEGACY / "em_hsmm.npz")
    assert type(loaded).__module__ == "probseg.segmenters.em_hsmm"
