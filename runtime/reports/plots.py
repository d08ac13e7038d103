"""Figures: arm drawings, the impact ellipsoid and the paper's Figs. 1, 3, 4 and 5.

Every function draws into a given `ax=` (or `axes=` / `fig=` for multi-panel
figures) or, if none is given, into a new `matplotlib.figure.Figure` that is
not registered with pyplot; it returns the Axes or Figure. Nothing here opens
a window, imports pyplot or selects a backend: save with `fig.savefig(...)` or
`nullimpact.reports.outputs.save_figure`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import TYPE_CHECKING, Any, Literal, cast

import numpy as np
from matplotlib import cm, colormaps, colors
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Polygon

from nullimpact.experiment.run import force_norm
from nullimpact.vocab import Status, Strategy

if TYPE_CHECKING:
    from nullimpact.description.planar import RobotSpec
    from nullimpact.description.scenario import Scenario, Wall
    from nullimpact.experiment.run import RunResult
    from nullimpact.model import Model

Extent = tuple[float, float, float, float]  # xmin, xmax, ymin, ymax

WALL_COLOR = "0.35"
P_COLOR = "tab:blue"
PD_COLOR = "tab:orange"
IMPACT_COLOR = "tab:red"
SNAPSHOT_CMAP = "viridis"
STRATEGY_COLORS = {"velocity+force": "tab:blue", "velocity": "tab:green", "normal": "tab:purple", "none": "0.3"}


# ---------------------------------------------------------------- helpers


def _new_axes(ax: Axes | None, figsize: tuple[float, float] = (6.0, 5.0)) -> Axes:
    """`ax`, or the single Axes of a new pyplot-free Figure."""
    if ax is not None:
        return ax
    return Figure(figsize=figsize, layout="constrained").add_subplot()


def _new_figure(fig: Figure | None, figsize: tuple[float, float]) -> Figure:
    return fig if fig is not None else Figure(figsize=figsize, layout="constrained")


def _columns(layout, data: np.ndarray, name: str) -> np.ndarray:
    a, b = layout.offsets()[name]
    return data[:, a:b]


def _sub(model: Model, result: RunResult, name: str) -> np.ndarray:
    """A block of the per-substep log (rows = substeps)."""
    return _columns(model.substep_layout, result.raw.sub, name)


def _ctrl(model: Model, result: RunResult, name: str) -> np.ndarray:
    """A block of the per-period control log (rows = control samples)."""
    return _columns(model.control_layout, result.raw.ctrl, name)


LegendLoc = Literal["best", "upper right", "upper left", "lower left", "lower right", "right",
                    "center left", "center right", "lower center", "upper center", "center"]


def _time_axes(ax: Axes, ylabel: str, title: str, legend_loc: LegendLoc = "best",
               grid_which: Literal["major", "minor", "both"] = "major") -> None:
    """The common finish of a plot against time: labels, title, light grid, small legend."""
    ax.set_xlabel("t (s)")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, which=grid_which, lw=0.4, alpha=0.5)
    ax.legend(loc=legend_loc, fontsize=7)


def _mark_first_impact(ax: Axes, result: RunResult) -> Line2D | None:
    """A vertical dotted line at the first detected impact, if any."""
    t = result.first_impact_time
    if t is None:
        return None
    return ax.axvline(t, color=IMPACT_COLOR, ls=":", lw=1.2, label=f"first impact detected ({t:.3f} s)")


def _pad_extent(points: np.ndarray, margin: float = 0.08, min_size: float = 0.2) -> Extent:
    """A square-ish box around `points` with a relative margin."""
    lo, hi = np.nanmin(points, axis=0), np.nanmax(points, axis=0)
    size = max(float((hi - lo).max()), min_size)
    mid = 0.5 * (lo + hi)
    half = 0.5 * size * (1 + 2 * margin)
    return (mid[0] - half, mid[0] + half, mid[1] - half, mid[1] + half)


def _strategy_label(strategy: str) -> str:
    return {
        "velocity+force": "velocity+force (eq. 17 → 18)",
        "velocity": "velocity (eq. 17)",
        "normal": "normal oracle (eq. 11)",
        "none": "none (no null motion)",
    }.get(strategy, strategy)


def _index_label(strategy: str) -> str:
    """What u was in the logged index m(q; u) for a strategy."""
    if strategy == Strategy.VELOCITY_FORCE:
        return "m(q; u): u = v, then F/|F| after impact"
    if strategy == Strategy.NORMAL:
        return "m(q; n_w) (oracle)"
    if strategy == Strategy.NONE:
        return "m(q; v) (logged, not steered)"
    return "m(q; v)"


# ---------------------------------------------------------------- arm and wall


def joint_positions(model: Model, q: np.ndarray) -> np.ndarray:
    """(n+1) × 2 points: base, joints 2..n, tip; from link lengths and relative angles."""
    q = np.asarray(q, float)
    lengths = np.array([link.length for link in cast("RobotSpec", model.robot).links])  # planar plots
    theta = np.cumsum(q)
    steps = lengths[:, None] * np.column_stack([np.cos(theta), np.sin(theta)])
    return np.vstack([np.zeros(2), np.cumsum(steps, axis=0)])


def draw_arm(
    ax: Axes,
    model: Model,
    q: np.ndarray,
    *,
    color: str = "k",
    alpha: float = 1.0,
    lw: float = 2.5,
    label: str | None = None,
    zorder: float = 3.0,
) -> list[Line2D]:
    """Draw the arm at q: links as one line with joint dots, the base as a square. Returns both lines."""
    pts = joint_positions(model, q)
    links = ax.plot(
        pts[:, 0], pts[:, 1], "-", color=color, alpha=alpha, lw=lw, label=label, zorder=zorder,
        marker="o", ms=2.2 * lw, markevery=list(range(1, len(pts) - 1)), mfc="white", mec=color,
        solid_capstyle="round",
    )[0]
    base = ax.plot([0.0], [0.0], "s", color=color, alpha=alpha, ms=3.5 * lw, zorder=zorder)[0]
    return [links, base]


def _clip_halfplane(poly: np.ndarray, point: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Sutherland–Hodgman: the part of convex `poly` where (p − point)·normal ≤ 0."""
    out = []
    d = (poly - point) @ normal
    for i in range(len(poly)):
        j = (i + 1) % len(poly)
        if d[i] <= 0:
            out.append(poly[i])
        if (d[i] < 0 < d[j]) or (d[j] < 0 < d[i]):
            s = d[i] / (d[i] - d[j])
            out.append(poly[i] + s * (poly[j] - poly[i]))
    return np.array(out).reshape(-1, 2)


def draw_wall(ax: Axes, wall: Wall, extent: Extent) -> tuple[Line2D | None, Polygon | None]:
    """Draw the wall line within `extent` and hatch its inside ((p − point)·normal < 0).

    Returns (line, patch); both None if the wall does not cross the box.
    """
    point, normal = np.asarray(wall.point, float), np.asarray(wall.normal, float)
    x0, x1, y0, y1 = extent
    box = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
    inside = _clip_halfplane(box, point, normal)
    if len(inside) < 3:
        return None, None
    scale = max(x1 - x0, y1 - y0)
    on_line = inside[np.abs((inside - point) @ normal) <= 1e-9 * scale]
    patch = Polygon(inside, closed=True, facecolor="0.88", edgecolor="0.6", hatch="///", lw=0, zorder=0.5)
    ax.add_patch(patch)
    line = None
    if len(on_line) >= 2:
        tangent = np.array([-normal[1], normal[0]])
        s = on_line @ tangent
        ends = on_line[[np.argmin(s), np.argmax(s)]]
        line = ax.plot(ends[:, 0], ends[:, 1], "-", color=WALL_COLOR, lw=2.0, label="wall", zorder=1)[0]
    return line, patch


def _finish_workspace(ax: Axes, extent: Extent) -> None:
    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(True, lw=0.4, alpha=0.5)


# ---------------------------------------------------------------- time series panels


def snapshot_rows(result: RunResult, every: float = 0.1) -> np.ndarray:
    """Substep rows at t = 0, every, 2·every, … and the last row."""
    t = result.raw.t_sub
    if t.size == 0:
        return np.zeros(0, int)
    targets = np.arange(0.0, t[-1] + 1e-12, every)
    rows = np.unique(np.searchsorted(t, targets - 1e-12).clip(0, t.size - 1))
    return np.unique(np.append(rows, t.size - 1))


def plot_workspace(
    result: RunResult, model: Model, ax: Axes | None = None, *, every: float = 0.1, colorbar: bool = True
) -> Axes:
    """Arm snapshots every `every` s (coloured by time, fading), p and p_d paths, the wall."""
    ax = _new_axes(ax)
    q, p, pd = _sub(model, result, "q"), _sub(model, result, "p"), _sub(model, result, "p_d")
    rows = snapshot_rows(result, every)
    t = result.raw.t_sub
    norm = colors.Normalize(0.0, float(t[-1]) if t.size else 1.0)
    cmap = colormaps[SNAPSHOT_CMAP]
    for k, r in enumerate(rows):
        frac = k / max(len(rows) - 1, 1)
        draw_arm(
            ax, model, q[r], color=cmap(norm(t[r])), alpha=0.25 + 0.75 * frac, lw=1.6,
            label=f"arm every {every:g} s" if k == 0 else None, zorder=2 + frac,
        )
    ax.plot(pd[:, 0], pd[:, 1], "--", color=PD_COLOR, lw=1.5, label="desired path p_d", zorder=4)
    ax.plot(p[:, 0], p[:, 1], "-", color=P_COLOR, lw=1.5, label="end-effector path p", zorder=4)
    hit = result.episodes[0] if result.episodes else None
    if hit is not None:
        r = int(np.searchsorted(t, hit.t_onset - 1e-12))
        ax.plot(p[r, 0], p[r, 1], "*", color=IMPACT_COLOR, ms=12, zorder=6, label=f"first impact ({hit.t_onset:.3f} s)")
    pts = np.vstack([np.zeros((1, 2)), p, pd] + [joint_positions(model, q[r]) for r in rows])
    extent = _pad_extent(pts)
    draw_wall(ax, result.scenario.wall, extent)
    _finish_workspace(ax, extent)
    if colorbar and ax.figure is not None:
        sm = cm.ScalarMappable(norm=norm, cmap=cmap)
        ax.figure.colorbar(sm, ax=ax, fraction=0.046, pad=0.02, label="snapshot time (s)")
    ax.legend(loc="best", fontsize=7, framealpha=0.85)
    ax.set_title("arm motion")
    return ax


def plot_force(result: RunResult, model: Model, ax: Axes | None = None, *, peaks: bool = True) -> Axes:
    """Contact force |F| at every substep, with each episode's peak marked."""
    ax = _new_axes(ax, (6.0, 3.0))
    fn = force_norm(result)
    ax.plot(result.raw.t_sub, fn, "-", color=STRATEGY_COLORS.get(result.scenario.strategy, "k"), lw=1.0, label="|F|")
    if peaks and result.episodes:
        tp, fp = [], []
        t = result.raw.t_sub
        for e in result.episodes:
            a = int(np.searchsorted(t, e.t_onset - 1e-12))
            b = a + int(round(e.duration / (t[1] - t[0])))
            k = a + int(np.argmax(fn[a:b]))
            tp.append(t[k])
            fp.append(fn[k])
        ax.plot(tp, fp, "v", color=IMPACT_COLOR, ms=5, label=f"episode peaks (first {fp[0]:.0f} N)")
    if fn.size and fn.max() > 0:
        ax.set_ylim(-0.03 * fn.max(), 1.3 * fn.max())  # headroom for the legend
    _time_axes(ax, "|F| (N)", "contact force", "upper left")
    return ax


def plot_index(result: RunResult, model: Model, ax: Axes | None = None, *, reference: bool = True) -> Axes:
    """Logged index m(q; u) at the control samples, optionally m(q; n_w) for reference, first impact marked."""
    ax = _new_axes(ax, (6.0, 3.0))
    t = result.raw.t_ctrl
    idx = _ctrl(model, result, "index")[:, 0]
    ax.plot(t, idx, "-", color=STRATEGY_COLORS.get(result.scenario.strategy, "k"), lw=1.4,
            label=_index_label(result.scenario.strategy))
    if reference and t.size:
        q = _sub(model, result, "q")[:: model.substeps][: t.size]
        n_w = np.asarray(result.scenario.wall.normal, float)
        ref = np.array([model.index(qi, n_w) for qi in q])
        ax.plot(t, ref, "--", color="0.45", lw=1.0, label="m(q; n_w) (wall normal, not known to the controller)")
    _mark_first_impact(ax, result)
    _time_axes(ax, "m (1/kg)", "impact index  m(q; u) = uᵀ J M⁻¹ Jᵀ u")
    return ax


def plot_tracking_error(result: RunResult, model: Model, ax: Axes | None = None, *, floor: float = 1e-9) -> Axes:
    """Task-space tracking error |p_d − p| per substep (log scale from `floor`), first impact marked."""
    ax = _new_axes(ax, (6.0, 3.0))
    err = np.linalg.norm(_sub(model, result, "p_d") - _sub(model, result, "p"), axis=1)
    shown = np.where(err > 0, err, np.nan)
    ax.semilogy(result.raw.t_sub, shown, "-", color=P_COLOR, lw=1.2, label="|p_d − p|")
    _mark_first_impact(ax, result)
    if np.nanmin(shown, initial=np.inf) < floor:
        ax.set_ylim(bottom=floor)
    _time_axes(ax, "|p_d − p| (m)", "tracking error", grid_which="both")
    return ax


# ---------------------------------------------------------------- composite figures


def _three_panel(fig: Figure | None, axes: Sequence[Axes] | None, figsize: tuple[float, float]) -> list[Axes]:
    """[workspace, top-right, bottom-right] axes, created unless given."""
    if axes is not None:
        if len(axes) != 3:
            raise ValueError(f"need 3 axes (workspace, top, bottom), got {len(axes)}")
        return list(axes)
    fig = _new_figure(fig, figsize)
    grid = fig.add_gridspec(2, 2, width_ratios=[1.15, 1.0])
    return [fig.add_subplot(grid[:, 0]), fig.add_subplot(grid[0, 1]), fig.add_subplot(grid[1, 1])]


def _run_title(result: RunResult) -> str:
    sc = result.scenario
    status = "" if result.raw.status == Status.OK else f"  [{result.raw.status}]"
    return f"{_strategy_label(sc.strategy)},  α = {sc.trajectory.alpha_deg:g}°{status}"


def _arm_middle_index(result: RunResult, model: Model, middle, fig: Figure | None,
                      axes: Sequence[Axes] | None, every: float) -> tuple[Axes, Axes, Axes]:
    """The shared layout: arm snapshots, a middle time plot, and the index below it."""
    ax_arm, ax_mid, ax_m = _three_panel(fig, axes, (12.0, 6.0))
    plot_workspace(result, model, ax_arm, every=every)
    middle(result, model, ax_mid)
    plot_index(result, model, ax_m)
    ax_m.sharex(ax_mid)
    return ax_arm, ax_mid, ax_m


def plot_run(
    result: RunResult, model: Model, fig: Figure | None = None, *, axes: Sequence[Axes] | None = None,
    every: float = 0.1,
) -> Figure:
    """`run.png`: arm snapshots and paths, contact force with episode peaks, index vs time."""
    ax_arm, _, _ = _arm_middle_index(result, model, plot_force, fig, axes, every)
    ax_arm.figure.suptitle(_run_title(result))
    return cast(Figure, ax_arm.figure)  # the plots are drawn on (and saved from) a Figure


def plot_alpha45(
    result: RunResult, model: Model, fig: Figure | None = None, *, axes: Sequence[Axes] | None = None,
    every: float = 0.1,
) -> Figure:
    """Fig. 4: (a) arm snapshots, (b) tracking error |p_d − p|, (c) index vs time."""
    panels = _arm_middle_index(result, model, plot_tracking_error, fig, axes, every)
    for ax, tag in zip(panels, "abc", strict=False):
        ax.set_title(f"({tag}) {ax.get_title()}")
    panels[0].figure.suptitle(f"Fig. 4 — {_run_title(result)}")
    return cast(Figure, panels[0].figure)


# ---------------------------------------------------------------- Fig. 1: impact ellipsoid


def ellipsoid_directions(model: Model, q: np.ndarray, directions: int = 360) -> np.ndarray:
    """Angles of `directions` evenly spaced unit vectors plus the principal axes of Λ⁻¹(q) (sorted, [0, 2π))."""
    _, vecs = np.linalg.eigh(model.inverse_task_inertia(q))
    axes = np.arctan2(vecs[1], vecs[0])
    extra = np.concatenate([axes, axes + math.pi]) % (2 * math.pi)
    return np.unique(np.concatenate([np.linspace(0.0, 2 * math.pi, directions, endpoint=False), extra]))


def impact_curve(model: Model, q: np.ndarray, scale: float, directions: int = 360) -> np.ndarray:
    """Closed polar curve p(q) + scale · m(q; n) n over unit directions n(φ) (rows = points)."""
    phi = ellipsoid_directions(model, q, directions)
    n = np.column_stack([np.cos(phi), np.sin(phi)])
    r = np.array([model.index(q, ni) for ni in n])
    pts = model.fk(q) + scale * r[:, None] * n
    return np.vstack([pts, pts[:1]])


def default_ellipsoid_scale(model: Model, q: np.ndarray, size: float | None = None) -> float:
    """s such that the largest radius s·λ_max(Λ⁻¹) is `size` (default a quarter of the reach)."""
    size = 0.25 * cast("RobotSpec", model.robot).reach if size is None else size  # planar
    return size / float(np.linalg.eigvalsh(model.inverse_task_inertia(q)).max())


def _arrow(ax: Axes, start: np.ndarray, vec: np.ndarray, color: str, text: str, label: str) -> None:
    """An arrow patch start → start + vec (in the legend as `label`) with `text` at its head."""
    size = float(np.linalg.norm(vec))
    ax.arrow(*start, *vec, width=0.012 * size, head_width=0.09 * size, head_length=0.12 * size,
             length_includes_head=True, color=color, label=label, zorder=6)
    u = vec / size
    ha = "left" if u[0] > 0.3 else "right" if u[0] < -0.3 else "center"
    va = "bottom" if u[1] > 0.3 else "top" if u[1] < -0.3 else "center"
    ax.annotate(text, xy=start + vec, xytext=(4 * u[0], 4 * u[1]), textcoords="offset points", color=color,
                fontsize=10, ha=ha, va=va, zorder=6)


def plot_ellipsoid(
    model: Model,
    q: np.ndarray,
    ax: Axes | None = None,
    *,
    directions: int = 360,
    v: np.ndarray | None = None,
    wall_normal: np.ndarray | None = None,
    scale: float | None = None,
    arrow_length: float | None = None,
) -> Axes:
    """Fig. 1: the normalized impact ellipsoid at q, as the polar curve p + s·m(q; n) n, on the arm.

    m(q; n) = nᵀ J M⁻¹ Jᵀ n (eq. 15) is the change of n-directional velocity per unit
    n-directional impulse: the larger, the softer the impact in that direction.
    Optional arrows show the commanded direction `v` and the wall normal.
    """
    ax = _new_axes(ax)
    q = np.asarray(q, float)
    s = default_ellipsoid_scale(model, q) if scale is None else float(scale)
    p = model.fk(q)
    lam, vecs = np.linalg.eigh(model.inverse_task_inertia(q))
    draw_arm(ax, model, q, color="k", lw=2.5, label="arm at q")
    curve = impact_curve(model, q, s, directions)
    ax.plot(curve[:, 0], curve[:, 1], "-", color="tab:blue", lw=1.8,
            label=f"p + s·m(q; n) n,  s = {s:.3g} m·kg")
    ends = [p - s * lam[i] * vecs[:, i] for i in (1, 0)], [p + s * lam[i] * vecs[:, i] for i in (1, 0)]
    seg = np.array([ends[0][0], ends[1][0], [np.nan, np.nan], ends[0][1], ends[1][1]])
    ax.plot(seg[:, 0], seg[:, 1], ":", color="tab:blue", lw=1.0,
            label=f"principal axes: m = {lam[1]:.3f}, {lam[0]:.3f} 1/kg")
    length = 0.6 * s * lam[1] if arrow_length is None else arrow_length
    if v is not None:
        v = np.asarray(v, float) / np.linalg.norm(v)
        _arrow(ax, p, length * v, "tab:green", "v", f"commanded direction v: m(q; v) = {model.index(q, v):.3f} 1/kg")
    if wall_normal is not None:
        nw = np.asarray(wall_normal, float) / np.linalg.norm(wall_normal)
        _arrow(ax, p, -length * nw, "tab:red", "−n_w", f"toward the wall −n_w: m(q; n_w) = {model.index(q, nw):.3f} 1/kg")
    pts = np.vstack([joint_positions(model, q), curve, p + 1.2 * length * np.eye(2), p - 1.2 * length * np.eye(2)])
    _finish_workspace(ax, _pad_extent(pts))
    ax.legend(loc="best", fontsize=7, framealpha=0.85)
    ax.set_title("normalized impact ellipsoid  m(q; n) = nᵀ J M⁻¹ Jᵀ n")
    return ax


# ---------------------------------------------------------------- Fig. 3: set-up


def travelled_length(scenario: Scenario) -> float:
    """Path length of the desired trajectory over the run (quintic ramp covers half speed·ramp_time)."""
    tr, T = scenario.trajectory, scenario.timing.duration
    if T <= tr.ramp_time:  # quintic blend s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ of the speed; integral over [0, τ]
        tau = T / tr.ramp_time
        return tr.speed * tr.ramp_time * (2.5 * tau**4 - 3 * tau**5 + tau**6)
    return tr.speed * (0.5 * tr.ramp_time + T - tr.ramp_time)


def _wall_hit(start: np.ndarray, direction: np.ndarray, wall: Wall, length: float) -> float | None:
    """Distance along the path to the wall line, if it reaches it within `length`."""
    n = np.asarray(wall.normal, float)
    approach = float(direction @ n)
    if approach >= 0:
        return None
    d = float((start - np.asarray(wall.point)) @ n) / -approach
    return d if 0 <= d <= length else None


def plot_setup(
    model: Model, q0: np.ndarray, scenario: Scenario, alphas_deg: Sequence[float], ax: Axes | None = None
) -> Axes:
    """Fig. 3: desired straight paths for each α (solid to the wall, dotted beyond), q0 and the wall."""
    ax = _new_axes(ax)
    start = np.asarray(scenario.trajectory.start, float)
    length = travelled_length(scenario)
    draw_arm(ax, model, q0, color="k", lw=2.5, label="initial configuration q(0)")
    pts = [joint_positions(model, q0)]
    palette = ["tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown"]
    for k, a in enumerate(alphas_deg):
        sc = replace(scenario, trajectory=replace(scenario.trajectory, alpha_deg=float(a)))
        v = sc.direction
        color = palette[k % len(palette)]
        hit = _wall_hit(start, v, scenario.wall, length)
        cut = length if hit is None else hit
        seg = np.array([start, start + cut * v])
        ax.plot(seg[:, 0], seg[:, 1], "-", color=color, lw=2, label=f"α = {a:g}°")
        if hit is not None:
            beyond = np.array([start + hit * v, start + length * v])
            ax.plot(beyond[:, 0], beyond[:, 1], ":", color=color, lw=1.2)
            pts.append(beyond)
        pts.append(seg)
    ax.plot(*start, "o", color="k", ms=5, zorder=5, label=f"p(0) = ({start[0]:g}, {start[1]:g}) m")
    extent = _pad_extent(np.vstack(pts))
    draw_wall(ax, scenario.wall, extent)
    _finish_workspace(ax, extent)
    ax.legend(loc="best", fontsize=7, framealpha=0.85)
    ax.set_title(f"desired paths ({length:.2f} m in {scenario.timing.duration:g} s; dotted: beyond the wall)")
    return ax


# ---------------------------------------------------------------- Fig. 5: forces for every α


def _force_window(result: RunResult, before: float = 0.02) -> tuple[float, float]:
    t = result.raw.t_sub
    end = float(t[-1]) if t.size else 1.0
    t0 = result.episodes[0].t_onset if result.episodes else 0.0
    return max(t0 - before, 0.0), end


def _grid_axes(fig: Figure, count: int) -> list[Axes]:
    ncols = 1 if count == 1 else 2
    nrows = -(-count // ncols)
    grid = fig.subplots(nrows, ncols, squeeze=False, sharey=True)
    flat = list(grid.ravel())
    for extra in flat[count:]:
        extra.remove()
    return flat[:count]


def plot_forces(
    results_by_alpha: Mapping[float, RunResult],
    baseline_by_alpha: Mapping[float, RunResult] | None = None,
    axes: Sequence[Axes] | None = None,
    *,
    model: Model | None = None,
    before: float = 0.02,
) -> Figure:
    """Fig. 5: |F| vs time for each α (one panel each), the method solid, the baseline dashed.

    Each panel is zoomed from `before` s ahead of the first impact to the end of the run.
    """

    alphas = sorted(results_by_alpha)
    if axes is None:
        fig = Figure(figsize=(11.0, 3.2 * math.ceil(len(alphas) / 2) + 0.6), layout="constrained")
        axes = _grid_axes(fig, len(alphas))
    elif len(axes) < len(alphas):
        raise ValueError(f"need {len(alphas)} axes (one per α), got {len(axes)}")
    for ax, a in zip(axes, alphas, strict=False):
        res = results_by_alpha[a]
        runs = [(res, "-")]
        base = (baseline_by_alpha or {}).get(a)
        if base is not None:
            runs.append((base, "--"))
        lo, hi = _force_window(res, before)
        for run, style in runs:
            fn = force_norm(run)
            strat = run.scenario.strategy
            ax.plot(run.raw.t_sub, fn, style, color=STRATEGY_COLORS.get(strat, "k"), lw=1.1 if style == "-" else 1.0,
                    label=f"{_strategy_label(strat)}: first peak {_first_peak(run):.0f} N")
        ax.set_xlim(lo, hi)
        _time_axes(ax, "|F| (N)", f"α = {a:g}°", "upper right")
    fig = cast(Figure, axes[0].figure)
    fig.suptitle("contact force for each misalignment α")
    return fig


def _first_peak(result: RunResult) -> float:
    return result.episodes[0].peak_force if result.episodes else 0.0


# ---------------------------------------------------------------- everything for the paper scenario


def study_figures(results: Mapping[tuple[float, str], Any], model: Any,
                  strategy: str = "velocity+force", baseline: str = "none") -> dict[str, Figure]:
    """Figs. 1, 3, 4 and 5 of the paper from `{(alpha_deg, strategy): RunResult}`."""
    main = {a: r for (a, s), r in results.items() if s == strategy}
    other = {a: r for (a, s), r in results.items() if s == baseline} or None
    ref = main.get(45.0, next(iter(main.values())))
    sc = ref.scenario
    return {
        "fig1_ellipsoid": cast(Figure, plot_ellipsoid(model, ref.q0, v=sc.direction, wall_normal=np.asarray(sc.wall.normal)).figure),
        "fig3_setup": cast(Figure, plot_setup(model, ref.q0, sc, sorted(main)).figure),
        "fig4_alpha45": plot_alpha45(ref, model),
        "fig5_forces": plot_forces(main, other, model=model),
    }
