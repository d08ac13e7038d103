"""MuJoCo as the plant of the spatial arms: MuJoCo's own URDF import of panda and iiwa14.

The mass matrix (mj_fullM), gravity torques and tool point against the project's model; the
penalty wall against the embedded plant on a Panda run through its first impact; MuJoCo's
native contact's first peak on the same run (issue target 10%, 1e-3 asserted); a spatial scenario on MuJoCo accepted.
Panda uses the session library (conftest `panda_model`); iiwa14 only its CasADi expressions.
"""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np
import pytest

from nullimpact.description.scenario import default_scenario, scenario_from_dict
from nullimpact.experiment.run import run_scenario, torque_ratios

pytestmark = [pytest.mark.mujoco, pytest.mark.slow]

mujoco = pytest.importorskip("mujoco")

from nullimpact.plants.mujoco_plant import TOOL_SITE, build_mj_model  # noqa: E402

SAMPLES = 200


def _worst_differences(sc, mass_matrix, gravity, tool_point) -> tuple[float, ...]:
    """Over 200 q uniform within the URDF limits (continuous joints: ±π): max relative |M_mj − M|, |g_mj − g| / max|g|, |p_mj − p| (m)."""
    m, _ = build_mj_model(mujoco, sc)
    d = mujoco.MjData(m)
    full = np.zeros((m.nv, m.nv))
    chain = sc.robot
    worst = np.zeros(3)
    lower = np.where(np.isfinite(chain.lower), chain.lower, -np.pi)  # a continuous joint: one turn
    upper = np.where(np.isfinite(chain.upper), chain.upper, np.pi)
    for q in np.random.default_rng(13).uniform(lower, upper, size=(SAMPLES, chain.n)):
        d.qpos[:] = q
        d.qvel[:] = 0.0
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, full)
        M, g = mass_matrix(q), gravity(q)
        worst = np.maximum(worst, [np.abs(full - M).max() / np.abs(M).max(),
                                   np.abs(d.qfrc_bias - g).max() / np.abs(g).max(),  # q̇ = 0: bias = gravity
                                   np.abs(d.site_xpos[m.site(TOOL_SITE).id] - tool_point(q)).max()])
    return tuple(worst)


def _casadi_model(chain):
    import casadi as ca

    from nullimpact.symbolic.models.spatial import build_spatial

    e = build_spatial(chain)
    fn = ca.Function("ref", [e.q], [e.M, e.g, e.p])
    return (lambda q: np.array(fn(q)[0])), (lambda q: np.array(fn(q)[1]).ravel()), (lambda q: np.array(fn(q)[2]).ravel())


@pytest.mark.parametrize("wall_model", ["penalty", "mujoco"])
def test_panda_mass_matrix_gravity_and_tool_match_the_library(panda_model, wall_model):
    """Both sides are exact rigid-body quantities of the same URDF inertias (MuJoCo diagonalises each
    <inertial>, the project rotates it), so only rounding differs: measured 2.4e-15 relative. 1e-10 is
    the issue's target; it would catch any import default changing an inertia (balanceinertia, boundmass,
    a fused or dropped link, a finger left free), a wrong gravity or a misplaced tool site (1e-12 m).
    The native model also carries the tool sphere, which must add no mass."""
    sc = replace(default_scenario(panda_model.robot), plant="mujoco")
    sc = replace(sc, wall=replace(sc.wall, model=wall_model))
    mass, grav, tool = _worst_differences(sc, panda_model.mass_matrix, panda_model.gravity, panda_model.fk)
    assert mass <= 1e-10 and grav <= 1e-10 and tool <= 1e-12, (mass, grav, tool)


def test_iiwa14_mass_matrix_gravity_and_tool_match_the_expressions():
    """iiwa14 against its CasADi SX model (no build needed); tolerances as for the Panda."""
    from _common import builtin_chain

    chain = builtin_chain("iiwa14")
    sc = replace(default_scenario(chain), plant="mujoco")
    mass, grav, tool = _worst_differences(sc, *_casadi_model(chain))
    assert mass <= 1e-10 and grav <= 1e-10 and tool <= 1e-12, (mass, grav, tool)


@pytest.fixture(scope="module")
def panda_runs(panda_model):
    """The Panda default scenario at α = 45° through its first contact, on the embedded plant and on
    MuJoCo with either wall, all from the embedded run's q0."""
    sc = default_scenario(panda_model.robot)
    sc = replace(sc, trajectory=replace(sc.trajectory, alpha_deg=45.0), timing=replace(sc.timing, duration=0.68))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        embedded = run_scenario(sc)
        runs = {model: run_scenario(replace(sc, plant="mujoco", wall=replace(sc.wall, model=model)), q0=embedded.q0)
                for model in ("penalty", "mujoco")}
    return embedded, runs


def test_penalty_wall_agrees_with_the_embedded_plant_on_panda(panda_model, panda_runs):
    """Same ODE (same M, bias and gravity to 1e-15, same spring law at every RK4 stage), same step:
    the two RK4s differ by rounding only (measured Δq 3e-15 rad, peak 4e-13 relative). The bounds
    are 1000x the issue's targets (1e-6 rad, 1%) tighter and still far above rounding."""
    embedded, runs = panda_runs
    mj = runs["penalty"]
    assert embedded.raw.status == mj.raw.status == "ok", (embedded.raw.message, mj.raw.message)
    assert embedded.episodes and mj.episodes, "the run must reach the wall"
    n = panda_model.n
    onset = int(np.searchsorted(embedded.raw.t_sub, embedded.episodes[0].t_onset))
    assert onset > 1000  # a real approach, gravity compensated by the law all the way
    assert np.abs(embedded.raw.sub[:onset, :n] - mj.raw.sub[:onset, :n]).max() <= 1e-9
    assert mj.episodes[0].peak_force == pytest.approx(embedded.episodes[0].peak_force, rel=1e-8)


def test_native_contact_first_peak_matches_on_panda(panda_runs):
    """MuJoCo's soft contact with k = K_s/m_eff and impedance d = 1e-4: the issue's target is 10% on
    the first peak; the residual is the share d of the controller's push the contact cancels
    (measured +3e-6 at α = 45°, +4.9% at the old d = 0.9999; docs/plants.md), so 1e-3. The approach
    is the penalty one (contact off until the sphere touches), so pre-impact agreement is the same."""
    embedded, runs = panda_runs
    native = runs["mujoco"]
    assert native.raw.status == "ok" and native.episodes, native.raw.message
    assert native.episodes[0].peak_force == pytest.approx(embedded.episodes[0].peak_force, rel=1e-3)


def test_a_spatial_scenario_may_ask_for_mujoco():
    sc = scenario_from_dict({"robot": "panda", "plant": "mujoco", "wall": {"model": "mujoco"}}, "s.toml")
    assert sc.spatial and sc.plant == "mujoco" and sc.wall.model == "mujoco"


def test_a_chain_not_based_at_the_urdf_root_is_refused_in_one_line():
    """MuJoCo puts the URDF's root at the world origin; a chain based elsewhere would be displaced."""
    from _common import builtin_chain
    from nullimpact.errors import ConfigError

    chain = replace(builtin_chain("iiwa14"), base_link="iiwa_link_1")
    sc = replace(default_scenario(builtin_chain("iiwa14")), robot=chain, plant="mujoco")
    with pytest.raises(ConfigError, match="base_link") as err:
        build_mj_model(mujoco, sc)
    assert "\n" not in str(err.value)


def test_compare_plants_puts_panda_side_by_side(panda_model, tmp_path):
    """`compare-plants --robot panda`, cut to one run: both walls, the claims, the tables written."""
    import json

    from nullimpact.commands.cli import build_parser
    from nullimpact.studies.plant_comparison import compare_plants

    args = build_parser().parse_args(["compare-plants", "--robot", "panda"])
    assert args.robot == "panda"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        compare_plants(tmp_path, default_scenario(panda_model.robot), alphas=(45.0,), strategies=("velocity+force",),
                       echo=lambda *_: None)
    record = json.loads((tmp_path / "compare.json").read_text())
    penalty, native = record["penalty"]["runs"][0], record["mujoco"]["runs"][0]
    assert abs(penalty["peak1_rel"]) < 1e-8 and abs(native["peak1_rel"]) < 1e-3  # as the run tests above
    assert 0.5 < native["m_eff_first_contact"] < 2.0  # kg: the Panda's m_eff along n at impact (~0.95 measured)
    assert "panda" in (tmp_path / "compare.md").read_text()


def test_clipped_torques_are_clipped_alike_on_both_plants(panda_model):
    """limits.clip_torques at α = 30°, where the law demands 3.5x joint 2's effort: MuJoCo gets
    qfrc_applied clipped as the generated period clips τ, so the whole runs (contacts included) stay
    equal to rounding (measured 2e-14 rad; without the clip on one side they differ by 0.015 rad)."""
    sc = default_scenario(panda_model.robot)  # the paper flow: its impacts exceed the efforts
    sc = replace(sc, trajectory=replace(sc.trajectory, alpha_deg=30.0), limits=replace(sc.limits, clip_torques=True, drives="ideal"),
                 gains=replace(sc.gains, null_flow="paper"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        embedded = run_scenario(sc)
        mj = run_scenario(replace(sc, plant="mujoco"), q0=embedded.q0)
    assert torque_ratios(embedded).max() > 1.5  # the clip is active
    assert embedded.raw.sub.shape == mj.raw.sub.shape and embedded.episodes
    assert np.abs(embedded.raw.sub[:, : panda_model.n] - mj.raw.sub[:, : panda_model.n]).max() <= 1e-9
