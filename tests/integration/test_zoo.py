"""The zoo: six serial arms nobody here wrote, unmodified from `example-robot-data` (the zoo extra).

UR5, UR10, Kinova Jaco2, xArm7, PAL TIAGo's arm and Talos's left arm, each a small robot TOML
under tests/zoo/. For each: it loads; its model agrees with Pinocchio, which reads the same
file with its own parser, and with MuJoCo's own URDF import; its fitted default scenario runs
the paper's study with the impacts reached; a small unknown-wall study has no diverged run.

Tolerances. M, h, g, J and p are exact rigid-body quantities on both sides, computed by
different recursions in double precision: they differ by rounding, ~1e-15 relative for chains of
~100 O(1) products, so 1e-12 (the issue's target) keeps three orders of room. q̈ goes through a
solve and is compared at cond(M)·1e-15, at least 1e-12. MuJoCo's M: 1e-10 as for the built-ins
(tests/integration/test_mujoco_spatial.py).
"""

from __future__ import annotations

import tomllib
import warnings
from dataclasses import replace
from pathlib import Path
from typing import Any, cast

import numpy as np
import pytest

from _spatial import _build, pinocchio_arm
from _zoo import ARMS, data_root, zoo_robot
from nullimpact.description.robot import load_robot
from nullimpact.description.scenario import default_scenario
from nullimpact.description.urdf_chain import SpatialChain

pytestmark = [pytest.mark.slow, pytest.mark.zoo]

if data_root() is None:
    pytest.skip("the zoo needs example-robot-data: pip install '.[zoo]' (make install does it)", allow_module_level=True)

SAMPLES = 25
RTOL = 1e-12


@pytest.fixture(scope="module", params=ARMS)
def arm(request, tmp_path_factory) -> tuple[str, Path, SpatialChain]:
    path = zoo_robot(request.param, tmp_path_factory.mktemp(request.param))
    chain = load_robot(str(path))
    assert isinstance(chain, SpatialChain)
    return request.param, path, chain


def _rel(a, b) -> float:
    a, b = np.ravel(np.asarray(a, float)), np.ravel(np.asarray(b, float))
    return float(np.linalg.norm(a - b) / max(float(np.linalg.norm(b)), 1e-300))


def test_it_loads_as_a_redundant_chain_with_a_valid_split(arm):
    name, _, chain = arm
    assert chain.n >= 4, f"{name}: {chain.n} joints leave no redundancy for a 3-D task"
    split = chain.task_joints
    assert split is not None and len(set(split)) == 3 and all(0 <= i < chain.n for i in split)


def test_it_agrees_with_pinocchio(arm):
    pin = pytest.importorskip("pinocchio")
    name, path, chain = arm
    offset = tomllib.loads(path.read_text(encoding="utf-8"))["robot"].get("tool_offset", [0.0, 0.0, 0.0])
    ours, ref = _build(chain), pinocchio_arm(chain, offset)
    model, data = cast(Any, ref.model), cast(Any, ref.data)
    rng = np.random.default_rng(5)
    lo = np.where(np.isfinite(chain.lower), chain.lower, -np.pi)
    hi = np.where(np.isfinite(chain.upper), chain.upper, np.pi)
    worst: dict[str, float] = {}
    for _ in range(SAMPLES):
        q, qd = rng.uniform(lo, hi), rng.uniform(-1.0, 1.0, chain.n)
        tau = rng.uniform(-10.0, 10.0, chain.n)
        qp = ref.q(q)
        p, J, _ = ours("kin", q, qd)
        M, h, g = ours("dyn", q, qd)
        (qdd,) = ours("fd", q, qd, tau, np.zeros(3))
        M_ref = pin.crba(model, data, qp)
        M_ref = np.triu(M_ref) + np.triu(M_ref, 1).T
        g_ref = pin.computeGeneralizedGravity(model, data, qp)
        h_ref = pin.nonLinearEffects(model, data, qp, qd) - g_ref
        pin.forwardKinematics(model, data, qp, qd)
        pin.updateFramePlacements(model, data)
        pin.computeJointJacobians(model, data, qp)
        J_ref = pin.getFrameJacobian(model, data, ref.tool, pin.LOCAL_WORLD_ALIGNED)[:3]
        qdd_ref = pin.aba(model, data, qp, qd, tau)
        M_arr = cast(np.ndarray, M)
        fd_tol = max(RTOL, 1e-15 * float(np.linalg.cond(M_arr)))
        for key, a, b, tol in (("p", p, data.oMf[ref.tool].translation, RTOL), ("M", M, M_ref, RTOL),
                               ("h", h, h_ref, RTOL), ("g", g, g_ref, RTOL), ("J", J, J_ref, RTOL),
                               ("qdd", qdd, qdd_ref, fd_tol)):
            err = _rel(a, b)
            assert err <= tol, f"{name} {key}: relative error {err:.2e} at q = {np.round(q, 4).tolist()}"
            worst[key] = max(worst.get(key, 0.0), err)
    print(name, {k: f"{v:.1e}" for k, v in worst.items()})


def test_mujoco_imports_the_same_mass_matrix(arm):
    pytest.importorskip("mujoco")
    from test_mujoco_spatial import _casadi_model, _worst_differences

    name, _, chain = arm
    sc = replace(default_scenario(chain), plant="mujoco")
    mass, grav, tool = _worst_differences(sc, *_casadi_model(chain))
    assert mass <= 1e-10 and grav <= 1e-10 and tool <= 1e-12, (name, mass, grav, tool)


@pytest.fixture(scope="module")
def arm_model(arm, tmp_path_factory):
    """The arm's library at -O0 in a private cache, served to `model_for` (`remember`)."""
    from conftest import SPATIAL_TEST_OPTIONS
    from nullimpact import load_model
    from nullimpact.build.key import BuildOptions
    from nullimpact.loader import remember

    name, path, chain = arm
    root = tmp_path_factory.mktemp(f"{name}-build")
    model = load_model(chain, options=SPATIAL_TEST_OPTIONS, root=root)
    remember(model, BuildOptions(substeps=model.substeps))
    return model


def test_the_fitted_default_scenario_runs_the_paper_study_with_the_impacts_reached(arm, arm_model, tmp_path):
    from nullimpact.studies.paper import reproduce

    name, _, chain = arm
    base = default_scenario(chain)
    base = replace(base, gains=replace(base.gains, null_flow="paper"),  # as `nullimpact reproduce --robot` runs it
                   limits=replace(base.limits, drives="ideal", clip_torques=False))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        results, _ = reproduce(tmp_path / "out", base, echo=lambda *a, **k: None)
    reached = sum(1 for res in results.values() if res.episodes)
    assert reached >= 12, f"{name}: {reached} of {len(results)} runs reached the wall"
    for file in ("summary.json", "table.md", "report.md"):
        assert (tmp_path / "out" / file).is_file(), file


def test_a_small_unknown_wall_study_has_no_diverged_run(arm, arm_model, tmp_path):
    """The study's own runs (its plan and its worker), with the stable flow (the one that cannot
    diverge), in this process on the -O0 library."""
    from nullimpact.studies.unknown_wall import unknown_wall_spec
    from nullimpact.sweeps.runner import plan_runs, run_chunk

    name, _, chain = arm
    base = default_scenario(chain)
    base = replace(base, gains=replace(base.gains, null_flow="stable"))
    rows = run_chunk(plan_runs(unknown_wall_spec(3, seed=7, base=base)))
    statuses = [r["status"] for r in rows]
    assert len(rows) == 12 and "diverged" not in statuses and "error" not in statuses, (name, statuses)


def test_its_default_scenario_runs_on_the_mujoco_plant_without_a_traceback(arm, arm_model):
    """The same controller against MuJoCo's own import of the file, through the first contact."""
    pytest.importorskip("mujoco")
    from nullimpact.experiment.run import run_scenario

    name, _, chain = arm
    sc = default_scenario(chain)
    sc = replace(sc, plant="mujoco", timing=replace(sc.timing, duration=0.8))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = run_scenario(sc)
    # velocity_limit: a drive fault of the datasheet drives (UR10, TIAGo and xArm7 fault a wrist joint
    # in the speed ramp at 0.1 s), a status and not a traceback
    assert res.raw.status in ("ok", "singular", "joint_limit", "velocity_limit"), (name, res.raw.status, res.raw.message)
    assert res.raw.t_sub.size > 0
