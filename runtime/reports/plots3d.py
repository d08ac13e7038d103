"""Figures of spatial runs: the arm in 3-D (snapshots from the generated `body_points`), the wall
plane, the tool path; composed with the planar module's force, index and tracking plots.

Every function takes `ax=`/`fig=` and returns what it drew on; none calls show().
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import matplotlib

matplotlib.use("Agg")
import numpy as np
from matplotlib.figure import Figure
from mpl_toolkits.mplot3d import Axes3D  # noqa: F401  (registers the 3d projection)
from mpl_toolkits.mplot3d.art3d import Poly3DCollection

from nullimpact.experiment.run import RunResult
from nullimpact.model import Model
from nullimpact.reports.plots import (
    P_COLOR,
    PD_COLOR,
    _run_title,
    _sub,
    plot_force,
    plot_forces,
    plot_index,
    plot_tracking_error,
    snapshot_rows,
)

WALL_COLOR = "tab:brown"


def _axes3d(ax, figsize=(6.0, 5.5)):
    if ax is not None:
        if getattr(ax, "name", "") != "3d":
            raise ValueError("plot_arm_3d needs a 3-D axes (projection='3d')")
        return ax
    fig = Figure(figsize=figsize)
    return fig.add_subplot(projection="3d")


def draw_arm_3d(ax, model: Model, q: np.ndarray, *, color: str | tuple[float, ...] = "k", alpha: float = 1.0,
                lw: float = 2.0, label: str | None = None):
    """The arm at q as a polyline through the base, the joint origins and the tool point."""
    pts = model.body_points(q)
    return ax.plot(pts[0], pts[1], pts[2], "-o", color=color, alpha=alpha, lw=lw, ms=2.5, label=label)[0]


def draw_plane(ax, point: np.ndarray, normal: np.ndarray, half: float, *, color: str = WALL_COLOR) -> Poly3DCollection:
    """A square patch of the wall plane (2·half on a side) centred at `point`."""
    normal = np.asarray(normal, float)
    seed = np.array([0.0, 0.0, 1.0]) if abs(normal[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    a = np.cross(normal, seed)
    a /= np.linalg.norm(a)
    b = np.cross(normal, a)
    corners = [point + half * (sa * a + sb * b) for sa, sb in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
    patch = Poly3DCollection([corners], alpha=0.25, facecolor=color, edgecolor=color, label="wall")
    ax.add_collection3d(patch)
    return patch


def _equal_box(ax, points: np.ndarray) -> None:
    lo, hi = points.min(axis=0), points.max(axis=0)
    centre, half = (lo + hi) / 2, max(float((hi - lo).max()) / 2, 0.1) * 1.05
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")


def plot_arm_3d(result: RunResult, model: Model, ax=None, *, every: float = 0.1):
    """Arm snapshots every `every` s (darker = later), the tool path, the desired path, the wall."""
    ax = _axes3d(ax)
    sc = result.scenario
    rows = snapshot_rows(result, every)
    q = _sub(model, result, "q")
    for k, row in enumerate(rows):
        shade = 0.25 + 0.75 * (k + 1) / len(rows)
        draw_arm_3d(ax, model, q[row], color=(0, 0, 0), alpha=shade, lw=1.5,
                    label="arm snapshots" if k == 0 else None)
    p, p_d = _sub(model, result, "p"), _sub(model, result, "p_d")
    ax.plot(p_d[:, 0], p_d[:, 1], p_d[:, 2], "--", color=PD_COLOR, lw=1.2, label="desired path")
    ax.plot(p[:, 0], p[:, 1], p[:, 2], "-", color=P_COLOR, lw=1.8, label="tool path")
    point = np.asarray(sc.wall.point, float)
    normal = np.asarray(sc.wall.normal, float)
    end = p[-1] if p.size else point  # the patch is centred where the tool ends, projected on the plane
    centre = end - ((end - point) @ normal) * normal
    draw_plane(ax, centre, normal, 0.2)
    arm = np.vstack([model.body_points(q[r]).T for r in rows] + [p, centre[None, :]])
    _equal_box(ax, arm)
    ax.set_title("arm, tool path and wall")
    ax.legend(loc="upper left", fontsize=7)
    return ax


def _spatial_panels(fig: Figure | None) -> tuple[Figure, Any, Any, Any]:
    fig = fig or Figure(figsize=(13.0, 6.0))
    grid = fig.add_gridspec(2, 2, width_ratios=[1.2, 1.0])
    return fig, fig.add_subplot(grid[:, 0], projection="3d"), fig.add_subplot(grid[0, 1]), fig.add_subplot(grid[1, 1])


def plot_run_3d(result: RunResult, model: Model, fig: Figure | None = None, *, every: float = 0.1, middle=plot_force) -> Figure:
    """`run.png` of a spatial run: the 3-D arm and paths, `middle` (force) and the index."""
    fig, ax_arm, ax_mid, ax_m = _spatial_panels(fig)
    plot_arm_3d(result, model, ax_arm, every=every)
    middle(result, model, ax_mid)
    plot_index(result, model, ax_m)
    ax_m.sharex(ax_mid)
    fig.suptitle(f"{result.scenario.robot.name}: {_run_title(result)},  β = {result.scenario.trajectory.beta_deg:g}°")
    return fig


def plot_setup_3d(results: Mapping[float, RunResult], model: Model, ax=None):
    """The initial configuration and the desired path of every α, with the wall."""
    ax = _axes3d(ax)
    ref = next(iter(results.values()))
    draw_arm_3d(ax, model, ref.q0, label=f"q0 (α = {ref.scenario.trajectory.alpha_deg:g}°)")
    pts = [model.body_points(ref.q0).T]
    for alpha, res in sorted(results.items()):
        p_d = _sub(model, res, "p_d")
        ax.plot(p_d[:, 0], p_d[:, 1], p_d[:, 2], "-", lw=1.2, label=f"α = {alpha:g}°")
        pts.append(p_d)
    sc = ref.scenario
    draw_plane(ax, np.asarray(sc.wall.point, float), np.asarray(sc.wall.normal), 0.25)
    pts.append(np.asarray(sc.wall.point, float)[None, :])
    _equal_box(ax, np.vstack(pts))
    ax.set_title("desired paths for each α and the wall")
    ax.legend(loc="upper left", fontsize=7)
    return ax


def spatial_study_figures(results: Mapping[tuple[float, str], RunResult], model: Model,
                          strategy: str = "velocity+force", baseline: str = "none") -> dict[str, Figure]:
    """Figs. 3, 4 and 5 of the paper for a spatial arm (Fig. 1's planar ellipse has no 3-D counterpart here)."""
    main = {a: r for (a, s), r in results.items() if s == strategy}
    other = {a: r for (a, s), r in results.items() if s == baseline} or None
    ref = main.get(45.0, next(iter(main.values())))
    return {
        "fig3_setup": plot_setup_3d(main, model).figure,
        "fig4_alpha45": plot_run_3d(ref, model, middle=plot_tracking_error),
        "fig5_forces": plot_forces(main, other, model=model),
    }
