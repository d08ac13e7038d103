"""Shared fixtures: the default compiled model (built on demand into generated/).

Hypothesis profiles: `make test` uses "ci" (derandomized, so a run is reproducible and a
red CI is a change, not a dice roll); `make fuzz` uses "fuzz" (random, 50x the examples)
to hunt for new counterexamples, which then get pinned with @example.
"""

from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import settings

settings.register_profile("ci", derandomize=True, database=None)
settings.register_profile("fuzz", derandomize=False, max_examples=5_000)  # 50x each test's count
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

from runtime import load_model
from symbolic.robot import PAPER_Q0


@pytest.fixture(scope="session")
def model():
    """The default DDArm-II library."""
    return load_model()


@pytest.fixture(scope="session")
def q0() -> np.ndarray:
    """The paper's initial configuration."""
    return np.array(PAPER_Q0, dtype=float)
