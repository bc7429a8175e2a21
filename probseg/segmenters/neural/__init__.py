"""The neural boundary detector (see :mod:`.segmenter`)."""

from .segmenter import (
    ARCHS,
    DECODE_BLOCK_ELEMENTS,
    FEATURE_SETS,
    MEMBER_SETTINGS,
    PERIODIC_LAGS_S,
    PERIODIC_WINDOW_S,
    POSITION_COLUMNS,
    SIGNAL_MODES,
    SINGLE_DURATION_SIGMA,
    TRANSFER_OPTIONS,
    NeuralSegmenter,
    decode_sequences,
    features,
    log_duration_density,
    n_features,
    parse_transfer,
    periodicity,
)

# saved models name the class by its public path (the registry's), not the submodule
NeuralSegmenter.__module__ = __name__

__all__ = [
    "ARCHS",
    "DECODE_BLOCK_ELEMENTS",
    "FEATURE_SETS",
    "MEMBER_SETTINGS",
    "PERIODIC_LAGS_S",
    "PERIODIC_WINDOW_S",
    "POSITION_COLUMNS",
    "SIGNAL_MODES",
    "SINGLE_DURATION_SIGMA",
    "TRANSFER_OPTIONS",
    "NeuralSegmenter",
    "decode_sequences",
    "features",
    "log_duration_density",
    "n_features",
    "parse_transfer",
    "periodicity",
]
