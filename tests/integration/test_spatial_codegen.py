"""The generated spatial library (Panda) computes what its CasADi functions compute.

Built once for this module into a temporary cache with -O0 (the strict warning flags kept), so
the test costs a few seconds of gcc instead of the ~50 s of -O3; the optimisation level does
not change what the C computes beyond rounding (-O0 and -O3 both keep IEEE semantics; no
-ffast-math). Every generated function is compared with the same CasADi Function evaluated
by CasADi's own virtual machine, to 1e-12 relative (rounding of different evaluation orders
only), and the plant against Pinocchio's ABA as an independent check of what was generated.
"""

from __future__ import annotations

import numpy as np
import pytest

from _common import IDEAL_WORLD
from _spatial import pinocchio_arm
from conftest import SPATIAL_TEST_OPTIONS
from nullimpact.build.library import Library
from nullimpact.symbolic.functions import build_functions, layouts

pin = pytest.importorskip("pinocchio")

RTOL = 1e-12


@pytest.fixture(scope="module")
def built(panda_build):
    """The session's Panda library (conftest: built once at -O0) and its CasADi reference."""
    chain, result = panda_build
    library = Library(result.directory, result.manifest)
    return chain, library.functions, build_functions(chain, SPATIAL_TEST_OPTIONS, "ref")


def _theta(chain, f, q, rng):
    layout = layouts(chain)["theta"]
    theta, offsets = np.zeros(layout.size), layout.offsets()
    p0 = np.asarray(f["fk"](q)).ravel()
    normal = rng.normal(size=3)
    normal /= np.linalg.norm(normal)
    values = dict(
        start=p0, direction=-normal, speed=0.4, ramp_time=0.2, kp=[150, 120, 180], kd=[30, 25, 35],
        kn=50, kappa=1.5, wall_point=p0 - 0.002 * normal, wall_normal=normal, wall_stiffness=2e5,
        wall_damping=20.0, threshold=1.0, force_switch=1, dt=1e-3, null_flow=0,
        **{**IDEAL_WORLD, "bias": [0.0] * 3, "friction": 0.3, "noise_std": 0.5, "control_delay": 1.0,
           "partner_inv_mass": 1 / 0.6, "speed_limit": 1.0, "limit_force": 250.0, "limit_stiffness": 7.5e4,
           "limit_inv_mass": 1 / 0.6, "cone": 0.7, "limit_accel": 3.75, "limit_jerk": 57.7},
    )
    for name, value in values.items():
        a, b = offsets[name]
        theta[a:b] = value
    return theta


def _rel(a, b):
    a, b = np.asarray(a, float).ravel(), np.asarray(b, float).ravel()
    return np.abs(a - b).max() / max(np.abs(b).max(), 1.0)


def test_generated_functions_match_casadi_and_pinocchio(built):
    chain, lib, ref = built
    pin_arm = pinocchio_arm(chain)
    rng = np.random.default_rng(5)
    layout = layouts(chain)
    for _ in range(20):
        q = rng.uniform(chain.lower, chain.upper)
        qd = rng.uniform(-1, 1, chain.n)
        tau = rng.uniform(-10, 10, chain.n)
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        theta = _theta(chain, lib, q, rng)
        z = np.zeros(layout["memory"].size)
        z[:3] = u
        x = np.concatenate([q, qd])
        path, partner = np.array([0.02, 0.3, 1.5, 0.35]), np.array([-2e-4, -0.05])  # a paced path, a recoiling region
        noise = rng.normal(size=(3, lib["chunk"].inputs[3].shape[1]))
        calls = {
            "fk": (q,), "jacobian": (q,), "jdot_qd": (q, qd), "mass_matrix": (q,), "bias": (q, qd),
            "gravity": (q,), "inverse_task_inertia": (q,), "index_gradient": (q, u), "kdjsd": (q,),
            "null_terms": (q, qd, u, 1.5), "contact_force": (q, qd, theta),
            "forward_dynamics": (q, qd, tau, theta), "control": (q, qd, 0.1, u, theta, path),
            "rk4_step": (x, partner, tau, 0.1, 0.02, theta), "partner_force": (q, qd, partner, theta),
            "period": (x, z, theta, noise[:, 0]), "chunk": (x, z, theta, noise),
            "null_stable": (q, qd, u, 1.5, 1e-3, 1.0),
        }
        stable = theta.copy()  # the stable flow's kernels through the period's switch on null_flow
        stable[slice(*layout["theta"].offsets()["null_flow"])] = 1
        calls.update({"control@stable": (q, qd, 0.1, u, stable, path), "period@stable": (x, z, stable, noise[:, 0])})
        for key, args in calls.items():
            name = key.split("@")[0]
            ours = lib[name](*args)
            theirs = ref[name](*args)
            ours = ours if isinstance(ours, (list, tuple)) else [ours]
            theirs = theirs if isinstance(theirs, (list, tuple)) else [theirs]
            for a, b in zip(ours, theirs, strict=False):
                err = _rel(np.asarray(a), np.array(b))
                assert err <= RTOL, f"{name}: generated C differs from CasADi by {err:.1e}"
        # the plant without contact against Pinocchio's ABA (gravity included)
        far = theta.copy()
        a, b = layout["theta"].offsets()["wall_point"]
        far[a:b] = np.asarray(lib["fk"](q)).ravel() - 10 * theta[slice(*layout["theta"].offsets()["wall_normal"])]
        qdd = np.asarray(lib["forward_dynamics"](q, qd, tau, far)).ravel()
        qdd_ref = pin.aba(pin_arm.model, pin_arm.data, q, qd, tau)
        assert np.linalg.norm(qdd - qdd_ref) <= 1e-10 * np.linalg.norm(qdd_ref)
