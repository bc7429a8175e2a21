"""The ``transfer`` options of the neural detector's recordings pipeline.

:data:`TRANSFER_OPTIONS` are the data-side options of
:func:`probseg.simreal.stitch_like` (:data:`probseg.simreal.STITCH_OPTIONS`:
how the stitched tasks are made to look like the recordings) followed by the
detector's own:

``calibrate``
    the decision threshold and minimum distance chosen on the training
    recordings instead of the stitched validation split;
``finetune``
    a few epochs on augmented copies of the training recordings mixed with
    stitched tasks;
``decode``
    sequence decoding under the training recordings' label sequences and
    segment lengths (:func:`~probseg.segmenters.neural.decode_sequences`).
"""

from __future__ import annotations

from ...simreal import STITCH_OPTIONS, parse_options

__all__ = ["TRANSFER_OPTIONS", "parse_transfer"]

#: options of the recordings pipeline: the data options of
#: :func:`probseg.simreal.stitch_like` and the detector's own (``calibrate``,
#: ``finetune``, ``decode``)
TRANSFER_OPTIONS = (*STITCH_OPTIONS, "calibrate", "finetune", "decode")


def parse_transfer(text) -> tuple[str, ...]:
    """``"stats,rest"`` / ``"all"`` / ``"none"`` / a sequence -> option tuple."""
    return parse_options(text, TRANSFER_OPTIONS, "transfer option")


def stitching_options(options) -> list[str]:
    """The data-side options among ``options`` (those :func:`stitch_like` reads)."""
    return [o for o in options if o in STITCH_OPTIONS]
