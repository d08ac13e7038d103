"""The paper's section 5: α ∈ {0, 30, 45, 60}° × four strategies, its figures and claims."""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from nullimpact.description.scenario import PAPER_ALPHAS_DEG, PAPER_SCENARIO, STRATEGIES, Scenario
from nullimpact.errors import interrupt_behind
from nullimpact.experiment.episodes import row_norm
from nullimpact.experiment.run import RunResult, model_for, run_scenario
from nullimpact.plants import plant_for, plant_name
from nullimpact.reports.outputs import prepare_out_dir, save_figure, write_json, write_text
from nullimpact.reports.summary import run_summary, spatial_summary
from nullimpact.vocab import PlantKind, Status, WallModel

FIGURES = ("fig1_ellipsoid.png", "fig3_setup.png", "fig4_alpha45.png", "fig5_forces.png")
REPRODUCE_FILES = {"summary.json", "table.md", "report.md", *FIGURES}
PAPER_METHOD = "velocity+force"
NO_EVIDENCE = "no run of the paper's method reached the wall"
"""The evidence of a claim none of whose runs had an impact (the claim then fails)."""
PEAK_FALLS = "With the paper's method, the first-impact peak force falls strictly as α grows (Fig. 5)."


@dataclass(frozen=True)
class Claim:
    text: str
    passed: bool
    evidence: str

    @property
    def verdict(self) -> str:
        return "PASS" if self.passed else "FAIL"


def run_grid(base: Scenario, alphas=PAPER_ALPHAS_DEG, strategies=STRATEGIES, progress=None, simulator=None) -> dict:
    """{(alpha, strategy): RunResult}; `progress(result)` is called after each run."""
    sim = simulator or plant_for(model_for(base), base)
    out = {}
    for alpha in alphas:
        for strategy in strategies:
            sc = replace(base, strategy=strategy, trajectory=replace(base.trajectory, alpha_deg=alpha))
            out[(alpha, strategy)] = res = run_scenario(sc, sim)
            if progress:
                progress(res)
    return out


def _peaks(res: RunResult, k: int = 3) -> list[float | None]:
    peaks = [e.peak_force for e in res.episodes[:k]]
    return peaks + [None] * (k - len(peaks))


def _fmt(x: float | None, spec: str) -> str:
    return "—" if x is None else format(x, spec)


TABLE_HEAD = ("α (deg)", "strategy", "peak 1 (N)", "peak 2 (N)", "peak 3 (N)", "impulse 1 (N s)", "eq. 10 (N s)", "v pre (m/s)")


def table_rows(results: dict) -> list[list[str]]:
    rows = []
    for (alpha, strategy), res in results.items():
        e = res.episodes[0] if res.episodes else None
        rows.append(
            [f"{alpha:g}", strategy, *[_fmt(p, ".1f") for p in _peaks(res)],
             _fmt(e and e.impulse, ".4f"), _fmt(e and e.predicted_impulse, ".4f"), _fmt(e and e.pre_impact_speed, ".3f")]
        )
    return rows


def markdown_table(results: dict) -> str:
    lines = ["| " + " | ".join(TABLE_HEAD) + " |", "|" + "---|" * len(TABLE_HEAD)]
    lines += ["| " + " | ".join(r) + " |" for r in table_rows(results)]
    return "\n".join(lines) + "\n"


def text_table(results: dict) -> str:
    rows = [list(TABLE_HEAD)] + table_rows(results)
    widths = [max(len(r[i]) for r in rows) for i in range(len(TABLE_HEAD))]
    return "\n".join("  ".join(c.rjust(w) for c, w in zip(r, widths, strict=False)) for r in rows)


def tracking_error_before_impact(res: RunResult) -> float:
    """max |p_d − p| over substeps before the first contact (m)."""
    offs = res.model.substep_layout.offsets()
    sub = res.raw.sub
    stop = int(np.searchsorted(res.raw.t_sub, res.episodes[0].t_onset)) if res.episodes else len(sub)
    err = sub[:stop, slice(*offs["p_d"])] - sub[:stop, slice(*offs["p"])]
    return float(row_norm(err).max()) if stop else 0.0


def check_claims(results: dict) -> list[Claim]:
    """The paper's section-5 claims, each with the measured numbers."""
    alphas = sorted({a for a, _ in results})
    pm = {a: results[(a, PAPER_METHOD)] for a in alphas if (a, PAPER_METHOD) in results}
    claims = []

    def first(res):
        return res.episodes[0] if res.episodes else None

    if not results:
        return []
    err = {k: tracking_error_before_impact(r) for k, r in results.items()}
    worst = max(err, key=err.__getitem__)
    claims.append(Claim(
        "Perfect tracking before the first impact: |p_d − p| < 1 mm until the first contact (all runs).",
        err[worst] < 1e-3,
        f"largest: {err[worst] * 1e3:.4f} mm (α = {worst[0]:g}°, {worst[1]})",
    ))
    speeds = {k: first(r).pre_impact_speed for k, r in results.items() if first(r)}
    ok = bool(speeds) and len(speeds) == len(results) and all(abs(s - 0.4) <= 0.04 for s in speeds.values())
    claims.append(Claim(
        "Pre-impact speed is 0.4 ± 0.04 m/s for every α (all runs).",
        ok,
        (f"range {min(speeds.values()):.4f} to {max(speeds.values()):.4f} m/s over {len(speeds)} of {len(results)} runs"
         if speeds else f"no run reached the wall ({len(results)} of {len(results)} runs without impact)"),
    ))
    p1 = [first(pm[a]).peak_force if first(pm[a]) else float("nan") for a in pm]
    claims.append(Claim(
        PEAK_FALLS,
        len(p1) > 1 and bool(np.all(np.diff(p1) < 0)),
        ", ".join(f"{a:g}°: {p:.1f} N" if p == p else f"{a:g}°: no impact" for a, p in zip(pm, p1, strict=False)) or NO_EVIDENCE,
    ))
    pairs = []
    for a in pm:
        base = results.get((a, "none"))
        if base is not None and first(base) and first(pm[a]):
            pairs.append((a, first(pm[a]).peak_force, first(base).peak_force))
    claims.append(Claim(
        "The paper's method lowers the first-impact peak below the `none` baseline at every α.",
        len(pairs) == len(pm) and all(p < b for _, p, b in pairs),
        ", ".join(f"{a:g}°: {p:.1f} vs {b:.1f} N ({100 * (1 - p / b):.0f}% lower)" for a, p, b in pairs)
        or NO_EVIDENCE,
    ))
    second = []
    for a in pm:
        vel = results.get((a, "velocity"))
        if a > 0 and vel is not None and len(vel.episodes) > 1 and len(pm[a].episodes) > 1:
            second.append((a, pm[a].episodes[1].peak_force, vel.episodes[1].peak_force))
    claims.append(Claim(
        "Switching to the force direction (eq. 18) lowers the second-impact peak against `velocity` alone, wherever α > 0.",
        len(second) == len([a for a in pm if a > 0]) and all(p < q for _, p, q in second),
        ", ".join(f"{a:g}°: {p:.1f} vs {q:.1f} N" for a, p, q in second) or NO_EVIDENCE,
    ))
    rel_j = [(a, first(pm[a]).impulse / first(pm[a]).predicted_impulse - 1) for a in pm if first(pm[a])]
    claims.append(Claim(
        "The simulated first impulse agrees with the eq. 10 prediction (e = 1) to within 20% (paper's method).",
        bool(rel_j) and all(abs(r) <= 0.2 for _, r in rel_j),
        ", ".join(f"{a:g}°: {100 * r:+.1f}%" for a, r in rel_j) or NO_EVIDENCE,
    ))
    rel_p = [(a, first(pm[a]).peak_force / first(pm[a]).predicted_peak - 1) for a in pm if first(pm[a])]
    claims.append(Claim(
        "The first peak agrees with v_n √(K_s m_eff) to within 20% (paper's method).",
        bool(rel_p) and all(abs(r) <= 0.2 for _, r in rel_p),
        ", ".join(f"{a:g}°: {100 * r:+.1f}%" for a, r in rel_p) or NO_EVIDENCE,
    ))
    return claims


def plant_description(sc: Scenario) -> str:
    """One line on who integrated the arm (docs/plants.md)."""
    if sc.plant == PlantKind.EMBEDDED:
        return "embedded (the generated RK4 chunk loop)"
    wall = ("the project's spring wall at the tool site (penalty)" if sc.wall.model == WallModel.PENALTY
            else "MuJoCo's native soft contact, k = K_s/m_eff set at each contact's onset")
    return f"MuJoCo ({plant_name(sc)}): MuJoCo's RK4 at the same substep, {wall}"


def report_markdown(results: dict, claims: list[Claim], wall_s: float, figures: Sequence[str] = FIGURES) -> str:
    passed = sum(c.passed for c in claims)
    sc = next(iter(results.values())).scenario
    lines = [
        "# nullimpact: reproduction of the paper's simulation study (section 5)",
        "",
        *([f"Robot: {sc.robot.name} (spatial, n = {sc.robot.n}, gravity {list(sc.robot.gravity)} m/s² compensated by "
           f"the law); wall plane through {[round(x, 4) for x in sc.wall.point]} with normal {list(sc.wall.normal)}; "
           f"β = {sc.trajectory.beta_deg:g}° from {list(sc.trajectory.azimuth_reference)}; gains kp = {list(sc.gains.kp)}, "
           f"kd = {list(sc.gains.kd)}, kn = {sc.gains.kn:g}, κ = {sc.gains.kappa:g}; largest |τ_i|/τ_max,i over all "
           f"runs: {max_limit_ratio(results)}; largest |q̇_i|/q̇_max,i (URDF velocity limit, not enforced): "
           f"{max_limit_ratio(results, 'speed_ratio')}.", ""] if sc.spatial else []),
        f"{len(results)} runs (α ∈ {{{', '.join(f'{a:g}' for a in sorted({a for a, _ in results}))}}}° × "
        f"{len({s for _, s in results})} strategies), 1 kHz control, RK4 at 5 substeps, "
        f"K_s = 2·10⁵ N/m; total wall time {wall_s:.2f} s.",
        "",
        f"Plant: {plant_description(next(iter(results.values())).scenario)}.",
        "",
        f"## Claims: {passed} of {len(claims)} pass",
        "",
    ]
    lines += [f"- **{c.verdict}**: {c.text}  \n  Measured: {c.evidence}" for c in claims]
    lines += ["", "## First three impacts per run", "", markdown_table(results)]
    lines += runs_without_impact(results)
    lines += stopped_runs(results)
    lines += impact_conditions(results, claims)
    lines += ["## Figures", ""]
    captions = {
        "fig1_ellipsoid.png": "Fig. 1: normalized impact ellipsoid m(q; n) on the arm at the initial configuration (α = 45°).",
        "fig3_setup.png": "Fig. 3: desired paths for each α, the initial configuration and the wall.",
        "fig4_alpha45.png": "Fig. 4: α = 45° with the paper's method: snapshots, tracking error, index.",
        "fig5_forces.png": "Fig. 5: contact force for each α, paper's method (solid) against `none` (dashed).",
    }
    if sc.spatial:
        captions["fig3_setup.png"] = "Fig. 3: initial configuration, desired paths for each α and the wall plane (3-D)."
        captions["fig4_alpha45.png"] = "Fig. 4: α = 45° with the paper's method: 3-D snapshots, tracking error, index."
    for name in figures:
        lines += [f"![{captions[name]}]({name})", "", captions[name], ""]
    return "\n".join(lines)


def runs_without_impact(results: dict) -> list[str]:
    """Report lines for the runs that never reached the wall (a high `impact.threshold`, a
    slow joint-speed limit): their columns in the table and their claims have no numbers."""
    missing = [key for key, res in results.items() if not res.episodes]
    if not missing:
        return []
    lines = ["## Runs without impact", "",
             f"{len(missing)} of {len(results)} runs recorded no impact (no contact force above `impact.threshold` "
             "before the end of the run); the table shows — for them and the claims that need their numbers fail.", ""]
    lines += [f"- α = {a:g}°, {s}" for a, s in missing]
    return lines + [""]


def stopped_runs(results: dict) -> list[str]:
    """Report lines for the runs a guard stopped (why a claim may lack their numbers)."""
    bad = [(key, res.raw) for key, res in results.items() if res.raw.status != Status.OK]
    if not bad:
        return []
    lines = ["## Runs that stopped early", "",
             "A guard ended these runs; impacts after the stop are missing from the table and the claims.", ""]
    lines += [f"- α = {a:g}°, {s}: **{raw.status}**: {raw.message}" for (a, s), raw in bad]
    return lines + [""]


def impact_conditions(results: dict, claims: list[Claim]) -> list[str]:
    """Why the peak-vs-α claim failed, when it did: the peak is v_n √(K_s m_eff), so the table gives
    both factors at the first impact of the paper's method (m_eff = 1/m(q; n) at the onset)."""
    if all(c.passed for c in claims if c.text == PEAK_FALLS):
        return []
    if not any(res.episodes for (_, strategy), res in results.items() if strategy == PAPER_METHOD):
        return []  # runs_without_impact says why
    lines = ["## Why the peak does not fall with α", "",
             "The first peak is v_n √(K_s m_eff) (the last claim checks it). The normal speed v_n falls as "
             "cos α; whether the peak falls depends on how m_eff = 1/m(q; n) at the onset moves against it:", "",
             "| α (deg) | v_n (m/s) | m(q; n) at onset (1/kg) | m_eff (kg) | m(q; v) at onset (1/kg) | peak 1 (N) |",
             "|---|---|---|---|---|---|"]
    for (alpha, strategy), res in results.items():
        if strategy != PAPER_METHOD or not res.episodes:
            continue
        e = res.episodes[0]
        lines.append(f"| {alpha:g} | {e.pre_impact_normal_speed:.4f} | {e.index_normal_at_onset:.4f} | "
                     f"{1 / e.index_normal_at_onset:.4f} | {e.index_velocity_at_onset:.4f} | {e.peak_force:.1f} |")
    return lines + [""]


def max_limit_ratio(results: dict, key: str = "torque_ratio") -> str:
    """The largest `key` ratio of the spatial summaries (torque_ratio: demanded |τ_i|/τ_max,i;
    speed_ratio: reached |q̇_i|/q̇_max,i), with its run and joint."""
    best = max(((ratio, run, joint) for run, res in results.items()
                for joint, ratio in spatial_summary(res).get(key, {}).items()), default=None)
    if best is None:
        return "—"
    ratio, (alpha, strategy), joint = best
    return f"{ratio:.2f} ({joint}, α = {alpha:g}°, {strategy})"


def reproduce(out: Path, base: Scenario | None = None, force: bool = False, echo=print) -> tuple[dict, list[Claim]]:
    """Run the study, write every file into `out`, and return (results, claims)."""
    from nullimpact.reports import plots

    base = base or PAPER_SCENARIO
    out = prepare_out_dir(Path(out), REPRODUCE_FILES, force)
    start = time.perf_counter()
    done: list[dict] = []

    def progress(res: RunResult) -> None:
        done.append(run_summary(res))
        write_json(out / "summary.json", done)  # keeps what finished if interrupted

    try:
        results = run_grid(base, progress=progress)
    except BaseException as exc:
        if interrupt_behind(exc) is None:
            raise
        raise KeyboardInterrupt(
            f"stopped after {len(done)} of {len(PAPER_ALPHAS_DEG) * len(STRATEGIES)} runs; "
            f"the finished ones are in {out / 'summary.json'}"
        ) from None
    wall = time.perf_counter() - start
    claims = check_claims(results)
    write_text(out / "table.md", markdown_table(results))
    model = model_for(base)
    if model.spatial:
        from nullimpact.reports.plots3d import spatial_study_figures as study_figures
    else:
        study_figures = plots.study_figures
    figures = study_figures(results, model, PAPER_METHOD)
    for name, fig in figures.items():
        save_figure(fig, out / f"{name}.png")
    write_text(out / "report.md", report_markdown(results, claims, wall, [f"{name}.png" for name in figures]))
    echo(text_table(results))
    without = runs_without_impact(results)
    if without:
        echo(without[2])
    for line in stopped_runs(results)[4:-1]:
        echo(line)
    for line in impact_conditions(results, claims)[4:-1]:
        echo(line)
    echo("")
    for c in claims:
        echo(f"{c.verdict}  {c.text}\n      {c.evidence}")
    written = {"summary.json", "table.md", "report.md", *(f"{name}.png" for name in figures)}
    echo(f"\n{len(results)} runs in {wall:.2f} s; wrote {', '.join(sorted(written))} to {out}/")
    return results, claims
