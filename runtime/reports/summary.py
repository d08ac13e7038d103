"""The `summary.json` record of a run: what a run's result is, in the output schema.

Serialisation lives here, with the schema (`schemas/summary.schema.json`), not on the result.
"""

from __future__ import annotations

from typing import Any

from nullimpact.experiment.run import RunResult, approach, force_norm, speed_ratios, torque_ratios
from nullimpact.plants import plant_name
from nullimpact.reports.schema import SCHEMA_VERSION


def run_summary(result: RunResult) -> dict[str, Any]:
    """The `summary.json` record (schema: docs/output-schema.md)."""
    sc = result.scenario
    fnorm = force_norm(result)
    ep = [e.to_dict() for e in result.episodes]
    reach = approach(result)
    return {
        "schema_version": SCHEMA_VERSION,  # runtime/reports/schemas/summary.schema.json
        "alpha_deg": sc.trajectory.alpha_deg,
        "strategy": sc.strategy,
        "plant": plant_name(sc),
        "q0": result.q0.tolist(),
        "q0_mode": sc.q0 if isinstance(sc.q0, str) else "given",
        "duration_s": sc.timing.duration,
        "simulated_s": float(result.raw.t_sub[-1] + sc.timing.dt / sc.timing.substeps) if result.raw.t_sub.size else 0.0,
        "status": result.raw.status,
        "message": result.raw.message,
        "diagnosis": result.diagnosis,
        "pre_impact_speed": ep[0]["pre_impact_speed"] if ep else None,
        "first_impact_time": result.first_impact_time,
        "episodes": ep,
        "n_episodes": len(ep),
        "max_force": float(fnorm.max()) if fnorm.size else 0.0,
        "final_force": float(fnorm[-1]) if fnorm.size else 0.0,
        "time_to_contact_s": reach.time_to_contact if reach else None,
        "mean_approach_speed": reach.mean_speed if reach else None,
        "wall_time_s": result.raw.wall_time_s,
        "setup_time_s": result.setup_s,
        "warnings": result.warnings,
        "scenario_hash": sc.digest(),
        **spatial_summary(result),
    }

def spatial_summary(result: RunResult) -> dict[str, Any]:
    """Spatial runs: β, the robot, and per joint the largest |τ_i|/τ_max,i the law demanded
    and the largest |q̇_i|/q̇_max,i the arm reached (URDF effort and velocity limits)."""
    sc = result.scenario
    if not sc.spatial:
        return {}
    names = sc.robot.joint_names
    return {"beta_deg": sc.trajectory.beta_deg, "robot": sc.robot.name,
            "torque_ratio": dict(zip(names, torque_ratios(result).tolist(), strict=False)),
            "speed_ratio": dict(zip(names, speed_ratios(result).tolist(), strict=False))}
