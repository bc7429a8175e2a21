"""Shared fixtures: a small Cartesian library with a known transition graph."""

import numpy as np
import pytest
from recording_fixtures import DT, make_recording, with_force

from probseg.library import PrimitiveLibrary
from probseg.recordings import RecordingSet

POINTS = {"A": (0.0, 0.0, 0.0), "B": (0.3, 0.0, 0.0), "C": (0.3, 0.3, 0.1)}
EDGES = {"ab": ("A", "B"), "bc": ("B", "C"), "ca": ("C", "A"), "ba": ("B", "A")}


def min_jerk(a, b, n):
    s = np.linspace(0.0, 1.0, n)
    s = 10 * s**3 - 15 * s**4 + 6 * s**5
    return a + (b - a)[None] * s[:, None]


def toy_demos(n_demos=10, seed=0):
    rng = np.random.default_rng(seed)
    demos = {}
    for name, (a, b) in EDGES.items():
        pa, pb = np.array(POINTS[a]), np.array(POINTS[b])
        demos[name] = []
        for _ in range(n_demos):
            n = int(rng.integers(80, 160))
            y = min_jerk(
                pa + 0.005 * rng.standard_normal(3), pb + 0.005 * rng.standard_normal(3), n
            )
            # a lateral bump that differs per primitive (zero slope at both ends, so
            # demonstrations start and end at rest)
            bump = np.sin(np.pi * np.linspace(0, 1, n)) ** 2 * (
                0.02 + 0.003 * rng.standard_normal()
            )
            y[:, 2] += bump * (1 + list(EDGES).index(name))
            demos[name].append(y)
    return demos


@pytest.fixture(scope="session")
def toy_library():
    return PrimitiveLibrary(toy_demos(), "cartesian", ["x", "y", "z"], dt=0.01, n_basis=12)


# labelled recordings like a wiping task (tests of the recordings pipeline)
@pytest.fixture(scope="module")
def recset():
    rng = np.random.default_rng(5)
    return RecordingSet(
        [make_recording(i, rng) for i in range(4)], DT, "cartesian", ["x", "y", "z"]
    )


@pytest.fixture(scope="module")
def recset_force(recset):
    rng = np.random.default_rng(9)
    return RecordingSet(
        [with_force(r, rng) for r in recset.recordings], DT, "cartesian", ["x", "y", "z", "f"]
    )
