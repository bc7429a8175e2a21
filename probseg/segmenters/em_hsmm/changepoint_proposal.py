"""A boundary detector's evidence inside the change-point HSMM (``proposal=``).

The change-point HSMM (:mod:`.changepoint`) and a boundary detector (for
example the activity detector shipped with probseg, trained on synthetic
recordings only) see different things: the HSMM how well the bins of a
segment fit one mean, the detector how the seconds before a step differ
from those after it. With ``proposal`` set, the detector's boundary
probability enters the HSMM as evidence for a boundary at each bin edge, a
product of experts:

* ``p_b``: the largest probability the detector (its ``predict_proba``)
  gives a sample within half a bin of edge ``b``, clipped to
  ``[_P_CLIP, 1 - _P_CLIP]``;
* every segment that starts at edge ``b > 0`` (so every boundary placed
  there) adds ``proposal_weight * log(p_b / (1 - p_b))`` to its score.

``proposal_weight="auto"`` (the default) lets the labels decide: with
labelled training data the weight is 0 or 1, chosen together with the
emission weight by the inner leave-one-out of
:meth:`~.changepoint.ChangepointHSMMSegmenter._choose_weight`; without
labels it is 1.

The lattice stays the regular grid of bin edges and the inference exact; the
detector only moves the scores. The model file travels inside the fitted
segmenter (its bytes, saved without pickle), so a loaded model predicts
with the detector it was fitted with.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np
from scipy.ndimage import maximum_filter1d

__all__ = ["BinsWithEdges", "load_detector", "detector_from_bytes", "edge_evidence", "with_edges"]

#: probabilities are clipped to [_P_CLIP, 1 - _P_CLIP] before the log-odds
_P_CLIP = 1e-3
_SHIPPED = "probseg.segmenters.neural.pretrained"


class BinsWithEdges(np.ndarray):
    """Bin features (n, F) that carry the boundary evidence of their edges (``edge``, (n,)).

    ``edge[b]`` is added to every segment that starts at bin ``b``. Arrays
    derived from these (arithmetic, slices) are plain arrays again.
    """

    edge: np.ndarray

    def __array_finalize__(self, obj) -> None:  # derived arrays carry no evidence
        pass


def _shipped_names() -> list[str]:
    root = resources.files(_SHIPPED)
    return sorted(p.name[:-4] for p in root.iterdir() if p.name.endswith(".npz"))


def load_detector(proposal) -> tuple[object, bytes]:
    """The detector of ``proposal`` (a shipped name or a saved segmenter's path) and its bytes.

    Raises
    ------
    ValueError
        An unknown name, a missing or foreign file, or a segmenter without
        ``predict_proba``; the message names ``proposal``.
    """
    name = str(proposal)
    if name in _shipped_names():
        with resources.as_file(resources.files(_SHIPPED).joinpath(f"{name}.npz")) as path:
            blob = Path(path).read_bytes()
    else:
        path = Path(name)
        if not path.is_file():
            raise ValueError(
                f"proposal={name!r} is neither a shipped detector ({_shipped_names()}) nor "
                "an existing model file"
            )
        blob = path.read_bytes()
    return detector_from_bytes(blob, name), blob


def detector_from_bytes(blob: bytes, name: str = "stored detector"):
    """The segmenter saved in ``blob`` (a model file's bytes), with ``predict_proba``."""
    from .candidates import proposal_from_bytes

    return proposal_from_bytes(blob, name, setting="proposal")


def edge_evidence(prob: np.ndarray, n_bins: int, step: int, weight: float) -> np.ndarray:
    """``weight * logit(p_b)`` of every bin edge ``b = 0 .. n_bins - 1`` (0 at ``b = 0``).

    ``prob`` (T,): the detector's per-sample boundary probability; ``step``:
    samples per bin. ``p_b`` is its largest value within half a bin of the
    edge's sample ``b * step``.
    """
    prob = np.asarray(prob, dtype=np.float64)
    if prob.ndim != 1 or not np.all(np.isfinite(prob)):
        raise ValueError("the detector's boundary probabilities must be finite, one per sample")
    # the largest value within half a bin of each sample (windows clipped at the ends;
    # probabilities are >= 0, so the zero padding never wins)
    half = max(step // 2, 0)
    near = maximum_filter1d(prob, size=2 * half + 1, mode="constant", cval=0.0)
    centre = np.arange(1, n_bins) * step  # < len(prob): n_bins = len(prob) // step
    p = np.clip(near[centre], _P_CLIP, 1.0 - _P_CLIP)
    out = np.zeros(n_bins)
    out[1:] = weight * np.log(p / (1.0 - p))
    return out


def with_edges(z: np.ndarray, edge: np.ndarray) -> BinsWithEdges:
    """``z`` carrying ``edge`` (see :class:`BinsWithEdges`)."""
    out = np.asarray(z).view(BinsWithEdges)
    out.edge = np.asarray(edge, dtype=np.float64)
    return out
