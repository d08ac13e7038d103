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

from nullimpact import load_model
from nullimpact.build.key import DEFAULT_FLAGS, BuildOptions
from nullimpact.description.planar import PAPER_Q0

settings.register_profile("ci", derandomize=True, database=None)
settings.register_profile("fuzz", derandomize=False, max_examples=5_000)  # 50x each test's count
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


SPATIAL_TEST_FLAGS = tuple("-O0" if f == "-O3" else f for f in DEFAULT_FLAGS if f != "-march=native")
"""The spatial test library is compiled at -O0 (a few seconds of gcc instead of ~50 s at -O3):
the optimisation level changes rounding order at most (no -ffast-math), not what the C computes."""
SPATIAL_TEST_OPTIONS = BuildOptions(flags=SPATIAL_TEST_FLAGS, chunk=10)
"""10 periods per chunk: test_spatial_codegen integrates `chunk` from random states 2 mm into a
2e5 N/m wall, where 25 closed-loop periods can leave the valid region (a NaN says nothing about
code generation). The runtime tests run with any chunk."""


@pytest.fixture(scope="session")
def model():
    """The default DDArm-II library."""
    return load_model()


@pytest.fixture(scope="session")
def q0() -> np.ndarray:
    """The paper's initial configuration."""
    return np.array(PAPER_Q0, dtype=float)


@pytest.fixture(scope="session")
def panda_build(tmp_path_factory):
    """(chain, BuildResult): the Panda library, built ONCE per session at -O0 into a temporary cache."""
    from nullimpact.description.robot import load_robot
    from nullimpact.symbolic.codegen import ensure_built

    chain = load_robot("panda")
    return chain, ensure_built(chain, SPATIAL_TEST_OPTIONS, tmp_path_factory.mktemp("panda_build"))


@pytest.fixture(scope="session")
def panda_model(panda_build):
    """That library as a runtime `Model`, registered so `model_for` answers with it."""
    from nullimpact.loader import remember

    chain, result = panda_build
    model = load_model(chain, options=SPATIAL_TEST_OPTIONS, root=result.directory.parent, build=False)
    remember(model)
    return model
