"""Fixtures of the simulator's tests: one small mug and its planner cloud per test session."""

from __future__ import annotations

import numpy as np
import pytest

from edgeparts.sim import objects
from edgeparts.sim.simulate import planner_points


@pytest.fixture(scope="session")
def mug():
    """The generated mug at a coarse resolution (16 segments: ~1 s for 40 grasps)."""
    return objects.mug(segments=16, tube_segments=6)


@pytest.fixture(scope="session")
def cloud(mug):
    """(positions, normals) of 20 000 planner points on :func:`mug`, seed 0."""
    return planner_points(mug, np.random.default_rng(0), n=20_000)
