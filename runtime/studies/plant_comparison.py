"""`nullimpact compare-plants`: the paper's study on the embedded plant and on MuJoCo, side by side.

For every run (α × strategy) and every MuJoCo wall model: first and second peaks,
first impulse and pre-impact speed on both plants, and the largest joint-angle
difference before the first impact. The paper's claims are evaluated on each
MuJoCo variant too, whatever the outcome.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from nullimpact.description.scenario import PAPER_ALPHAS_DEG, PAPER_SCENARIO, STRATEGIES, Scenario
from nullimpact.experiment.run import RunResult, force_norm, model_for
from nullimpact.plants import require_mujoco
from nullimpact.plants.mujoco_plant import CONTACT_IMPEDANCE, MujocoPlant
from nullimpact.reports.outputs import prepare_out_dir, save_figure, write_json, write_text
from nullimpact.reports.plots import _new_axes, _time_axes
from nullimpact.studies.paper import check_claims, plant_description, run_grid

COMPARE_FILES = {"compare.md", "compare.json", "forces.png"}
FIGURE_RUN = (45.0, "velocity+force")  # the paper's Fig. 4 run


@dataclass(frozen=True)
class RunPair:
    """One run on both plants and what differs."""

    alpha: float
    strategy: str
    embedded: RunResult
    mujoco: RunResult
    m_eff_first: float | None  # native wall: m_eff used for k at the first contact

    def peak(self, res: RunResult, i: int) -> float | None:
        return res.episodes[i].peak_force if len(res.episodes) > i else None

    def pre_impact_dq(self) -> float:
        """max |q_mujoco − q_embedded| (rad) over substeps before either plant's first contact."""
        onsets = [r.episodes[0].t_onset for r in (self.embedded, self.mujoco) if r.episodes]
        n = self.embedded.model.n
        a, b = self.embedded.raw, self.mujoco.raw
        stop = min(len(a.t_sub), len(b.t_sub))
        if onsets:
            stop = min(stop, int(np.searchsorted(a.t_sub, min(onsets))))
        return float(np.abs(a.sub[:stop, :n] - b.sub[:stop, :n]).max()) if stop else 0.0

    def row(self) -> dict:
        e, m = self.embedded, self.mujoco
        out = {"alpha_deg": self.alpha, "strategy": self.strategy, "max_dq_pre_impact_rad": self.pre_impact_dq(),
               "m_eff_first_contact": self.m_eff_first}
        for i in (0, 1):
            pe, pm = self.peak(e, i), self.peak(m, i)
            out[f"peak{i + 1}_embedded"], out[f"peak{i + 1}_mujoco"] = pe, pm
            out[f"peak{i + 1}_rel"] = pm / pe - 1 if pe and pm else None
        for key in ("impulse", "pre_impact_speed"):
            out[f"{key}_embedded"] = getattr(e.episodes[0], key) if e.episodes else None
            out[f"{key}_mujoco"] = getattr(m.episodes[0], key) if m.episodes else None
        out["wall_time_s_embedded"], out["wall_time_s_mujoco"] = e.raw.wall_time_s, m.raw.wall_time_s
        return out


def _grid_on_mujoco(base: Scenario, wall_model: str, embedded: dict, **grid) -> list[RunPair]:
    sc = replace(base, plant="mujoco", wall=replace(base.wall, model=wall_model))
    sim = MujocoPlant(model_for(sc))
    m_eff: dict = {}

    def note(res: RunResult) -> None:
        key = (res.scenario.trajectory.alpha_deg, res.scenario.strategy)
        m_eff[key] = sim.calibrations[0]["m_eff"] if sim.calibrations else None

    results = run_grid(sc, progress=note, simulator=sim, **grid)
    return [RunPair(a, s, embedded[(a, s)], res, m_eff[(a, s)]) for (a, s), res in results.items()]


def _fmt(x: float | None, spec: str) -> str:
    return "—" if x is None else format(x, spec)


def _rel(x: float | None) -> str:
    """A relative difference: percent, or scientific below 0.01% (penalty agrees to ~1e-13)."""
    return "—" if x is None else f"{x:+.2%}" if abs(x) >= 1e-4 else f"{x:+.1e}"


TABLE_HEAD = ("α", "strategy", "peak 1 E / M (N)", "Δ1", "peak 2 E / M (N)", "Δ2", "impulse 1 E / M (N s)",
              "v pre E / M (m/s)", "max abs Δq pre (rad)")


def markdown_table(pairs: list[RunPair]) -> str:
    lines = ["| " + " | ".join(TABLE_HEAD) + " |", "|" + "---|" * len(TABLE_HEAD)]
    for p in pairs:
        r = p.row()
        lines.append("| " + " | ".join([
            f"{p.alpha:g}", p.strategy,
            f"{_fmt(r['peak1_embedded'], '.1f')} / {_fmt(r['peak1_mujoco'], '.1f')}", _rel(r["peak1_rel"]),
            f"{_fmt(r['peak2_embedded'], '.1f')} / {_fmt(r['peak2_mujoco'], '.1f')}", _rel(r["peak2_rel"]),
            f"{_fmt(r['impulse_embedded'], '.4f')} / {_fmt(r['impulse_mujoco'], '.4f')}",
            f"{_fmt(r['pre_impact_speed_embedded'], '.4f')} / {_fmt(r['pre_impact_speed_mujoco'], '.4f')}",
            f"{r['max_dq_pre_impact_rad']:.1e}",
        ]) + " |")
    return "\n".join(lines) + "\n"


def agreement(pairs: list[RunPair]) -> dict:
    """The worst differences over all runs of one wall model."""
    rows = [p.row() for p in pairs]

    def worst(key: str) -> float | None:
        vals = [abs(r[key]) for r in rows if r[key] is not None]
        return max(vals) if vals else None

    return {"max_abs_peak1_rel": worst("peak1_rel"), "max_abs_peak2_rel": worst("peak2_rel"),
            "max_dq_pre_impact_rad": worst("max_dq_pre_impact_rad"),
            "median_wall_time_s_embedded": float(np.median([r["wall_time_s_embedded"] for r in rows])),
            "median_wall_time_s_mujoco": float(np.median([r["wall_time_s_mujoco"] for r in rows]))}


def plot_plant_forces(runs: dict[str, RunResult], ax=None, span: float = 0.25):
    """|F| against time on each plant for one scenario, from just before the first impact."""
    ax = _new_axes(ax, (7.0, 3.8))
    onsets = [r.episodes[0].t_onset for r in runs.values() if r.episodes]
    t0 = min(onsets) - 0.005 if onsets else 0.0
    styles = {"embedded": dict(color="k", lw=1.6), "mujoco/penalty": dict(color="tab:blue", lw=1.0, ls="--"),
              "mujoco/mujoco": dict(color="tab:red", lw=1.0)}
    for label, res in runs.items():
        keep = (res.raw.t_sub >= t0) & (res.raw.t_sub <= t0 + span)
        ax.plot(res.raw.t_sub[keep], force_norm(res)[keep], label=label, **styles.get(label, {}))
    sc = next(iter(runs.values())).scenario
    _time_axes(ax, "|F| (N)", f"contact force, α = {sc.trajectory.alpha_deg:g}°, {sc.strategy}", legend_loc="upper right")
    return ax


def compare_markdown(base: Scenario, by_model: dict[str, list[RunPair]], claims: dict, wall_s: float) -> str:
    lines = ["# nullimpact: the embedded plant against MuJoCo", "",
             f"Robot {base.robot.name} (n = {base.robot.n}); MuJoCo {require_mujoco().__version__}; "
             f"the paper's study ({len(next(iter(by_model.values())))} runs) on each plant, "
             f"the same generated controller; total wall time {wall_s:.1f} s. E = embedded, M = MuJoCo, "
             "Δ = M/E − 1; Δq pre = largest joint-angle difference before the first contact.", ""]
    for model, pairs in by_model.items():
        sc = replace(base, plant="mujoco", wall=replace(base.wall, model=model))
        ag = agreement(pairs)
        passed = sum(c.passed for c in claims[model])
        lines += [f"## Wall model `{model}`", "", f"Plant: {plant_description(sc)}.", "",
                  f"Worst over all runs: |Δ peak 1| = {_rel(ag['max_abs_peak1_rel'])}, "
                  f"|Δ peak 2| = {_rel(ag['max_abs_peak2_rel'])}, "
                  f"max |Δq| before the first impact = {ag['max_dq_pre_impact_rad']:.1e} rad; median run "
                  f"{ag['median_wall_time_s_embedded'] * 1e3:.1f} ms embedded, {ag['median_wall_time_s_mujoco'] * 1e3:.0f} ms MuJoCo.", "",
                  markdown_table(pairs), f"Claims on MuJoCo/{model}: {passed} of {len(claims[model])} pass", ""]
        lines += [f"- **{c.verdict}**: {c.text}  \n  Measured: {c.evidence}" for c in claims[model]]
        if model == "mujoco":
            m_effs = [p.m_eff_first for p in pairs if p.m_eff_first]
            lines += ["", f"Native contact: impedance d = {CONTACT_IMPEDANCE:g} (the share of the controller's push it "
                      f"cancels at once), stiffness k = K_s/m_eff and MuJoCo's Ã = 1/m_eff, m_eff = 1/(nᵀΛ⁻¹n) at the first substep the "
                      f"contact is listed (within 1 mm of the wall), again at each new contact; "
                      + (f"at the first contacts m_eff ranged {min(m_effs):.3f} to {max(m_effs):.3f} kg."
                         if m_effs else "no run made contact, so no m_eff was set.")]
        without = [p for p in pairs if not p.embedded.episodes or not p.mujoco.episodes]
        if without:
            lines += ["", f"{len(without)} of {len(pairs)} runs without impact on at least one plant (— in the table): "
                      + ", ".join(f"α = {p.alpha:g}° {p.strategy}" for p in without) + "."]
        lines.append("")
    lines += ["![Contact force on each plant](forces.png)", "",
              "Contact force on each plant, α = 45°, the paper's method (or the first run compared).", ""]
    return "\n".join(lines)


def compare_plants(out: Path, base: Scenario | None = None, wall_models=("penalty", "mujoco"), force: bool = False,
                   echo=print, alphas=PAPER_ALPHAS_DEG, strategies=STRATEGIES) -> dict[str, list[RunPair]]:
    """Run the study (α × strategies) on both plants, write compare.md and compare.json into `out`."""
    base = base or PAPER_SCENARIO
    out = prepare_out_dir(Path(out), COMPARE_FILES, force)
    start = time.perf_counter()
    grid = {"alphas": alphas, "strategies": strategies}
    embedded = run_grid(replace(base, plant="embedded", wall=replace(base.wall, model="penalty")), **grid)
    by_model = {model: _grid_on_mujoco(base, model, embedded, **grid) for model in wall_models}
    claims = {model: check_claims({(p.alpha, p.strategy): p.mujoco for p in pairs}) for model, pairs in by_model.items()}
    wall = time.perf_counter() - start
    key = FIGURE_RUN if FIGURE_RUN in embedded else next(iter(embedded))
    figure_runs = {"embedded": embedded[key]}
    figure_runs.update({f"mujoco/{model}": next(p.mujoco for p in pairs if (p.alpha, p.strategy) == key)
                        for model, pairs in by_model.items()})
    save_figure(plot_plant_forces(figure_runs).figure, out / "forces.png")
    text = compare_markdown(base, by_model, claims, wall)
    write_text(out / "compare.md", text)
    write_json(out / "compare.json", {
        model: {"agreement": agreement(pairs), "runs": [p.row() for p in pairs],
                "claims": [{"text": c.text, "passed": c.passed, "evidence": c.evidence} for c in claims[model]]}
        for model, pairs in by_model.items()})
    echo(text)
    echo(f"wrote {', '.join(sorted(COMPARE_FILES))} to {out}/")
    return by_model
