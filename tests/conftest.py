"""Shared fixtures: the default compiled model (built on demand into generated/)."""

from __future__ import annotations

import numpy as np
import pytest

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
