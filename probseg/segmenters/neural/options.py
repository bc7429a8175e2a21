"""The settings of the neural detector: the ``transfer`` options, and the checks of them all.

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

:func:`check_settings` refuses settings out of range before anything is
trained.
"""

from __future__ import annotations

import numpy as np

from ...simreal import STITCH_OPTIONS, parse_options
from .inputs import FEATURE_SETS, SIGNAL_MODES
from .networks import ARCHS

__all__ = ["TRANSFER_OPTIONS", "check_settings", "parse_transfer"]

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


def _check_position_setting(v) -> None:
    """``position_columns`` is "auto", None or a positive integer."""
    if v is None or (isinstance(v, str) and v == "auto"):
        return
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
        raise ValueError(f"position_columns must be 'auto', None or a positive integer; got {v!r}")


def check_settings(seg) -> None:
    """Refuse the settings of a :class:`NeuralSegmenter` ``seg`` that are out of range."""
    if seg.arch not in ARCHS:
        raise ValueError(f"arch must be one of {ARCHS}; got {seg.arch!r}")
    for name in ("width", "depth", "kernel", "epochs", "batch_size", "patience"):
        v = getattr(seg, name)
        if int(v) != v or v < 1:
            raise ValueError(f"{name} must be a positive integer; got {v!r}")
    if seg.kernel % 2 == 0:
        raise ValueError(f"kernel must be odd (centred convolutions); got {seg.kernel}")
    if not 0 < seg.val_fraction < 1:
        raise ValueError(f"val_fraction must be in (0, 1); got {seg.val_fraction}")
    if seg.model_dt is not None and not seg.model_dt > 0:
        raise ValueError(f"model_dt must be > 0 seconds or None; got {seg.model_dt}")
    if seg.features != "auto" and seg.features not in FEATURE_SETS:
        raise ValueError(
            f"features must be 'auto' or one of {tuple(FEATURE_SETS)}; got {seg.features!r}"
        )
    _check_position_setting(seg.position_columns)
    parse_transfer(seg.transfer)
    if seg.decode_scale is not None and not (
        np.isfinite(seg.decode_scale) and seg.decode_scale > 0
    ):
        raise ValueError(f"decode_scale must be > 0 or None; got {seg.decode_scale!r}")
    for name in ("stitched_n", "finetune_epochs", "n_jobs"):
        v = getattr(seg, name)
        if int(v) != v or v < 1:
            raise ValueError(f"{name} must be a positive integer; got {v!r}")
    v = seg.stitched_steps
    if v is not None and (
        isinstance(v, bool) or not isinstance(v, (int, float, np.integer)) or int(v) != v or v < 1
    ):
        raise ValueError(f"stitched_steps must be a positive integer or None; got {v!r}")
    if seg.signals not in SIGNAL_MODES:
        raise ValueError(f"signals must be one of {SIGNAL_MODES}; got {seg.signals!r}")
    shared = None
    for m, spec in enumerate(seg._member_specs()):
        opts = set(parse_transfer(spec.get("transfer", seg.transfer)))
        if spec.get("features", "auto") not in ("auto", *FEATURE_SETS):
            raise ValueError(
                f"ensemble[{m}]: features must be 'auto' or one of {tuple(FEATURE_SETS)}; "
                f"got {spec['features']!r}"
            )
        if spec.get("signals", seg.signals) not in SIGNAL_MODES:
            raise ValueError(
                f"ensemble[{m}]: signals must be one of {SIGNAL_MODES}; got {spec['signals']!r}"
            )
        key = opts & {"decode", "calibrate"}
        if shared is not None and key != shared:
            raise ValueError(
                f"ensemble[{m}]: every member needs the same decode and calibrate options; "
                f"member 0 has {sorted(shared)}, this one {sorted(key)}"
            )
        shared = key
