"""The robot size limit: the largest supported chain builds and runs; one more link is refused.

Building n = MAX_LINKS at the default -O3 takes about 50 s of CPU (most of it gcc on the
null-term kernel), too long for `make test`. The test therefore builds it with the same
generated C at -O0 (a few seconds): that checks that the largest function set is generated,
compiles under the strict warning flags and computes the right thing. The -O3 build time
itself is a benchmark figure (`nullimpact bench --robots 20`), not a test.
"""

from __future__ import annotations

import numpy as np
import pytest

from _common import IDEAL_WORLD, initial_memory
from nullimpact.build.key import DEFAULT_FLAGS, BuildOptions
from nullimpact.description.planar import MAX_LINKS, robot_from_dict, tapered_arm
from nullimpact.errors import ConfigError
from nullimpact.experiment.initial import optimal_q0
from nullimpact.loader import load_model

pytestmark = pytest.mark.slow

CHEAP_FLAGS = tuple("-O0" if flag == "-O3" else flag for flag in DEFAULT_FLAGS)


@pytest.fixture(scope="module")
def largest(tmp_path_factory):
    spec = tapered_arm(MAX_LINKS)
    return load_model(spec, options=BuildOptions(flags=CHEAP_FLAGS), root=tmp_path_factory.mktemp("largest"))


def test_the_largest_chain_builds_and_matches_the_interpreter(largest):
    from nullimpact.symbolic.functions import build_functions

    n = MAX_LINKS
    assert largest.n == n
    reference = build_functions(largest.robot, BuildOptions(), "ref")
    q0 = optimal_q0(largest.robot, np.array([0.0, 0.15]), np.array([0.0, 1.0]))
    x = np.concatenate([q0, np.full(n, 0.05)])
    z = initial_memory(largest, [0.0, 1.0])
    theta = largest.theta(**{**IDEAL_WORLD, **dict(
        start=[0.0, 0.15], direction=[0.0, 1.0], speed=0.4, ramp_time=0.2, kp=[150, 150], kd=[30, 30], kn=50.0,
        kappa=1.0, wall_point=[-0.4, 0.0], wall_normal=np.array([1.0, -1.0]) / np.sqrt(2), wall_stiffness=2e5,
        threshold=1.0, force_switch=1.0, dt=1e-3)})
    got = largest.period(x, z, theta)
    want = reference["period"].call([x, z, theta, np.zeros(2)])
    for g, w in zip(got, want, strict=False):
        w = np.asarray(w, dtype=float).reshape(np.shape(g))
        assert np.all(np.isfinite(w))
        # same expression graph, other operation order and libm: agreement to 12 digits
        # relative to the largest entry of the output (cf. test_codegen_matches_casadi)
        np.testing.assert_allclose(g, w, rtol=0, atol=1e-12 * np.abs(w).max())
    # and the dynamics kernel is the true inverse of the generated mass matrix
    tau = np.linspace(-1.0, 1.0, n)
    qdd = largest.forward_dynamics(x[:n], np.zeros(n), tau, theta)
    np.testing.assert_allclose(largest.mass_matrix(x[:n]) @ qdd, tau, rtol=0, atol=1e-9 * np.abs(tau).max())


def test_one_link_more_is_refused_with_the_limit_and_why():
    link = {"length": 0.05, "com": 0.02, "mass": 0.5, "inertia": 1e-4}
    with pytest.raises(ConfigError, match=rf"robot.toml: links = '{MAX_LINKS + 1} links': expected at most "
                                          rf"{MAX_LINKS} links \(the generated C and its compile time grow"):
        robot_from_dict({"name": "long", "links": [link] * (MAX_LINKS + 1)}, source="robot.toml")
    with pytest.raises(ConfigError, match=f"at most {MAX_LINKS} links"):
        tapered_arm(MAX_LINKS + 1)  # a spec built in Python meets the same limit
