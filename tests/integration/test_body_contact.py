"""The body-region contact (`wall.model = "body"`): ISO/TS 15066's two-body model in the plant.

The region is its spring k in series with a free mass m_H on the wall normal. Checked against
facts the code does not produce:
- the transient peak of a free arm (no controller push) meeting the region at normal speed v is
  v √(μ k), μ = (1/m_H + 1/m_R)⁻¹, m_R = 1/(nᵀ Λ⁻¹ n) at the contact (Annex A's closed form);
  the arm's posture and its velocity-product terms change over the ~10 ms contact, which the
  closed form ignores: they were measured at under 0.1%, the tolerance is 3%;
- the reaction's impulse is the partner's momentum, ∫φ dt = m_H ḋ (Newton's third law, integrated);
- a clamped region (m_H = inf in a body model file) is the fixed wall of its k, bit for bit;
- the MuJoCo plant, whose partner is a body on a slide joint, peaks within 1% of the embedded one.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from nullimpact.description.body_model import SHIPPED, load_body_model
from nullimpact.description.scenario import Scenario, default_scenario, with_values
from nullimpact.experiment.parameters import scenario_theta
from nullimpact.experiment.run import approach, force_norm, resolve_q0, run_scenario
from nullimpact.model import Model

REGIONS = ("hands and fingers", "chest", "lower arms and wrists")
CLOSED_FORM_TOLERANCE = 0.03


def _body(sc: Scenario, region: str, **more: object) -> Scenario:
    return with_values(sc, {"wall.model": "body", "wall.region": region, **more}, "test")


def _free_impact(model: Model, sc: Scenario, speed: float = 0.4) -> tuple[float, float, float, np.ndarray]:
    """(peak |F|, predicted v √(μ k), ∫φ dt, partner state after) of the arm at the scenario's start
    configuration moving its tool at `speed` into the region, 10 µm ahead, with τ = g(q) only."""
    n = model.n
    q = resolve_q0(model, sc)
    normal = np.asarray(sc.wall.normal, float)
    m = normal.size
    tip = np.ravel(model.library["fk"](q))
    jac = np.reshape(np.asarray(model.library["jacobian"](q)), (m, n), order="F")
    qd = np.linalg.pinv(jac) @ (-speed * normal)
    theta = scenario_theta(model, with_values(sc, {"wall.point": (tip - 1e-5 * normal).tolist()}, "test"))
    gravity = model.library.functions.get("gravity")
    x, partner, rows = np.concatenate([q, qd]), np.zeros(2), []
    for _ in range(80):  # 80 ms: the contact is over well before (2π √(μ/k)/2 < 20 ms for every region)
        tau = np.ravel(model.library["gravity"](x[:n])) if gravity else np.zeros(n)
        x_next, partner_next, log = model.library["rk4_period"](x, partner, tau, 0.0, np.zeros(3), theta)
        x, partner = np.ravel(x_next), np.ravel(partner_next)
        rows.append(np.asarray(log).T)
    sub = np.vstack(rows)
    offs = model.substep_layout.offsets()
    force = sub[:, slice(*offs["force"])]
    magnitude = np.linalg.norm(force, axis=1)
    first = int(np.argmax(magnitude > 0))
    qc, qdc = sub[first, :n], sub[first, n:2 * n]
    jc = np.reshape(np.asarray(model.library["jacobian"](qc)), (m, n), order="F")
    normal_speed = -float((jc @ qdc) @ normal)
    reflected = 1.0 / float(model.index(qc, normal))
    region = sc.contact_region
    assert region is not None
    h = sc.timing.dt / model.substeps
    impulse = float(np.sum(force @ normal)) * h  # rectangle rule on the substep log: first order in h
    return float(magnitude.max()), region.peak_force(reflected, normal_speed), impulse, partner


@pytest.mark.parametrize("region", REGIONS)
def test_planar_free_impact_peak_is_the_two_body_closed_form(model, region):
    peak, predicted, impulse, partner = _free_impact(model, _body(Scenario(), region))
    assert abs(peak / predicted - 1) < CLOSED_FORM_TOLERANCE, (peak, predicted)
    mass = load_body_model().region(region).mass
    # the partner's momentum is the impulse it received (rectangle rule: 1% at 25 substeps per contact)
    assert partner[1] < 0 and abs(mass * partner[1] + impulse) < 0.01 * impulse, (mass * partner[1], impulse)


@pytest.mark.parametrize("region", REGIONS)
def test_panda_free_impact_peak_is_the_two_body_closed_form(panda_model, region):
    sc = _body(default_scenario(panda_model.robot), region)
    peak, predicted, _, _ = _free_impact(panda_model, sc)
    assert abs(peak / predicted - 1) < CLOSED_FORM_TOLERANCE, (peak, predicted)


def _clamped_body_model(tmp_path: Path) -> Path:
    """The shipped body model with every region's m_H = inf."""
    text = SHIPPED.read_text(encoding="utf-8")
    lines = [("mass = inf" if line.strip().startswith("mass =") else line) for line in text.splitlines()]
    out = tmp_path / "clamped.toml"
    out.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return out


@pytest.mark.parametrize("spatial", [False, True], ids=["planar", "panda"])
def test_a_clamped_region_is_the_fixed_wall_bit_for_bit(request, tmp_path, spatial):
    base = default_scenario(request.getfixturevalue("panda_model").robot) if spatial else Scenario()
    base = with_values(base, {"timing.duration": 0.9}, "test")
    region = load_body_model().region("chest")
    body = _body(base, "chest", **{"wall.body_model": str(_clamped_body_model(tmp_path))})
    wall = with_values(base, {"wall.stiffness": region.stiffness * 1e3}, "test")
    a, b = run_scenario(body), run_scenario(wall)
    assert a.raw.status == b.raw.status == "ok"
    assert force_norm(a).max() > 10  # the run touched
    np.testing.assert_array_equal(a.raw.sub, b.raw.sub)
    np.testing.assert_array_equal(a.raw.ctrl, b.raw.ctrl)
    np.testing.assert_array_equal(a.raw.z, b.raw.z)


@pytest.mark.parametrize("spatial", [False, True], ids=["planar", "panda"])
def test_mujoco_body_contact_agrees_with_the_embedded_plant(request, spatial):
    pytest.importorskip("mujoco")
    base = default_scenario(request.getfixturevalue("panda_model").robot) if spatial else Scenario()
    base = with_values(base, {"timing.duration": 1.0}, "test")
    if spatial:
        base = with_values(base, {"limits.drives": "ideal"}, "test")
    peaks = {}
    for plant in ("embedded", "mujoco"):
        result = run_scenario(_body(base, "hands and fingers", plant=plant))
        assert result.raw.status == "ok", result.raw.message
        ep = result.episodes
        assert ep, "no impact"
        peaks[plant] = ep[0].peak_force
        part = result.raw.z[:, slice(*result.model.memory_layout.offsets()["partner"])]
        assert part[-1, 0] < -1e-3  # the hand recoiled
    assert abs(peaks["mujoco"] / peaks["embedded"] - 1) < 0.01, peaks


def test_approach_is_reported():
    result = run_scenario(_body(Scenario(), "hands and fingers"))
    reach = approach(result)
    assert reach is not None
    offs = result.model.substep_layout.offsets()
    p = result.raw.sub[:, slice(*offs["p"])]
    i = int(np.argmax(force_norm(result) > 0))
    assert reach.time_to_contact == pytest.approx(result.raw.t_sub[i])
    assert reach.mean_speed == pytest.approx(np.linalg.norm(p[i] - p[0]) / result.raw.t_sub[i])
    assert 0 < reach.mean_speed < result.scenario.trajectory.speed  # it started from rest


def test_region_mass_inf_is_accepted_and_other_bad_masses_are_not(tmp_path):
    from nullimpact.errors import ConfigError

    assert math.isinf(load_body_model(_clamped_body_model(tmp_path)).region("chest").mass)
    bad = tmp_path / "bad.toml"
    bad.write_text(SHIPPED.read_text(encoding="utf-8").replace("mass = 0.6", "mass = -0.6"), encoding="utf-8")
    with pytest.raises(ConfigError, match=r"regions\[\d+\]\.mass"):
        load_body_model(bad)
    assert replace(load_body_model().region("chest"), mass=math.inf).reduced_mass(2.0) == 2.0
