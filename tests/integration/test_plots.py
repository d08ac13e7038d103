"""Figures (runtime/reports/plots.py): right data in the right artists, given axes honoured, PNGs written."""

from __future__ import annotations

import subprocess
import sys
import warnings
from dataclasses import replace
from pathlib import Path
from typing import cast

import matplotlib

matplotlib.use("Agg")  # tests only: the plotting module itself never picks a backend

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from nullimpact.description.planar import PAPER_Q0  # noqa: E402
from nullimpact.description.scenario import PAPER_ALPHAS_DEG, Scenario  # noqa: E402
from nullimpact.experiment.run import force_norm, model_for, run_scenario  # noqa: E402
from nullimpact.reports import plots  # noqa: E402
from nullimpact.reports.outputs import save_figure  # noqa: E402

ALPHAS = (0.0, 45.0)
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def scenario(alpha: float, strategy: str = "velocity+force", **timing) -> Scenario:
    base = Scenario()
    return replace(
        base,
        strategy=strategy,
        trajectory=replace(base.trajectory, alpha_deg=alpha),
        timing=replace(base.timing, **timing),
    )


@pytest.fixture(scope="module")
def pmodel():
    return model_for(Scenario())


@pytest.fixture(scope="module")
def runs():
    """(alpha, strategy) -> RunResult for the method and the baseline."""
    return {(a, s): run_scenario(scenario(a, s)) for a in ALPHAS for s in ("velocity+force", "none")}


@pytest.fixture(autouse=True)
def no_show(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("plots must never call plt.show()")

    monkeypatch.setattr(plt, "show", refuse)
    monkeypatch.setattr(matplotlib.pyplot, "show", refuse)


def blank_ax():
    return Figure().add_subplot()


def assert_png(path: Path) -> None:
    data = Path(path).read_bytes()
    assert data[:8] == PNG_MAGIC and len(data) > 2000


def line_by_label(ax, prefix: str):
    found = [ln for ln in ax.lines if str(ln.get_label()).startswith(prefix)]
    assert len(found) == 1, [ln.get_label() for ln in ax.lines]
    return found[0]


# ---------------------------------------------------------------- arm and wall


def test_draw_arm_tip_is_forward_kinematics(pmodel):
    rng = np.random.default_rng(3)
    for q in [np.array(PAPER_Q0)] + [rng.uniform(-np.pi, np.pi, pmodel.n) for _ in range(20)]:
        ax = blank_ax()
        lines = plots.draw_arm(ax, pmodel, q, color="C0", alpha=0.5, lw=2.0, label="arm")
        assert len(lines) == 2 and len(ax.lines) == 2
        xy = cast(np.ndarray, lines[0].get_xydata())
        assert xy.shape == (pmodel.n + 1, 2)
        np.testing.assert_allclose(xy[0], [0.0, 0.0], atol=0)
        np.testing.assert_allclose(xy[-1], pmodel.fk(q), rtol=0, atol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(np.diff(xy, axis=0), axis=1),
                                   [link.length for link in pmodel.robot.links], atol=1e-12)
        np.testing.assert_allclose(cast(np.ndarray, lines[1].get_xydata()), [[0.0, 0.0]])
        assert lines[0].get_label() == "arm"


def test_draw_wall_line_and_inside(pmodel):
    wall = Scenario().wall
    point, normal = np.asarray(wall.point), np.asarray(wall.normal)
    ax = blank_ax()
    line, patch = plots.draw_wall(ax, wall, (-1.0, 1.0, -1.0, 1.0))
    assert len(ax.lines) == 1 and len(ax.patches) == 1
    assert line is not None and patch is not None
    ends = line.get_xydata()
    np.testing.assert_allclose((ends - point) @ normal, 0.0, atol=1e-12)
    assert np.all(np.abs(ends) <= 1.0 + 1e-12)
    verts = patch.get_xy()
    assert np.all((verts - point) @ normal <= 1e-12)  # the hatched part is inside the wall
    path = patch.get_path()
    assert path.contains_point((-0.9, 0.9))  # x − y + 0.4 < 0: in the wall
    assert not path.contains_point((0.0, 0.15))  # the start point is free
    # a box that misses the wall draws nothing
    ax2 = blank_ax()
    assert plots.draw_wall(ax2, wall, (0.0, 1.0, -1.0, 0.0)) == (None, None)
    assert not ax2.lines and not ax2.patches


# ---------------------------------------------------------------- Fig. 1


@pytest.mark.parametrize("which", ["paper", "random"])
def test_ellipsoid_extreme_radius_is_largest_eigenvalue(pmodel, which):
    q = np.array(PAPER_Q0) if which == "paper" else np.array([0.3, 1.1, -0.8])
    s = 0.17
    ax = plots.plot_ellipsoid(pmodel, q, directions=360, scale=s)
    curve = line_by_label(ax, "p + s·m(q; n) n").get_xydata()
    p = pmodel.fk(q)
    radius = np.linalg.norm(curve - p, axis=1)
    # the curve's radius is s·m(q; n) for the very directions drawn
    dirs = (curve - p) / radius[:, None]
    m = np.array([pmodel.index(q, n) for n in dirs])
    np.testing.assert_allclose(radius, s * m, rtol=1e-9)
    lam = np.linalg.eigvalsh(pmodel.inverse_task_inertia(q))  # independent: the generated Λ⁻¹
    assert radius.max() == pytest.approx(s * m.max(), rel=1e-12)
    assert radius.max() == pytest.approx(s * lam[-1], rel=1e-6)
    assert radius.min() == pytest.approx(s * lam[0], rel=1e-6)
    # and no direction on a fine independent grid beats it
    phi = np.linspace(0, 2 * np.pi, 3601)
    fine = max(pmodel.index(q, np.array([np.cos(f), np.sin(f)])) for f in phi)
    assert fine <= lam[-1] * (1 + 1e-9)
    assert fine == pytest.approx(lam[-1], rel=1e-5)
    assert len(ax.lines) == 4  # arm (2), curve, principal axes


def test_ellipsoid_auto_scale_and_arrows(pmodel):
    q = np.array(PAPER_Q0)
    sc = Scenario()
    ax = blank_ax()
    out = plots.plot_ellipsoid(pmodel, q, ax=ax, v=sc.direction, wall_normal=np.asarray(sc.wall.normal))
    assert out is ax
    curve = line_by_label(ax, "p + s·m(q; n) n").get_xydata()
    radius = np.linalg.norm(curve - pmodel.fk(q), axis=1)
    assert radius.max() == pytest.approx(0.25 * pmodel.robot.reach, rel=1e-9)
    assert len(ax.patches) == 2  # v and −n_w arrows
    legend = ax.get_legend()
    assert legend is not None
    labels = [t.get_text() for t in legend.get_texts()]
    assert any(lbl.startswith("commanded direction v") for lbl in labels)
    assert any("s = " in lbl for lbl in labels)


# ---------------------------------------------------------------- Fig. 3


def test_plot_setup_paths_end_on_wall(pmodel, runs):
    sc = runs[(45.0, "velocity+force")].scenario
    q0 = runs[(45.0, "velocity+force")].q0
    ax = blank_ax()
    assert plots.plot_setup(pmodel, q0, sc, PAPER_ALPHAS_DEG, ax=ax) is ax
    # arm (2) + solid and dotted per α (all four reach the wall) + start marker + wall
    assert len(ax.lines) == 2 + 2 * len(PAPER_ALPHAS_DEG) + 2
    point, normal = np.asarray(sc.wall.point), np.asarray(sc.wall.normal)
    length = plots.travelled_length(sc)
    assert length == pytest.approx(0.4 * (0.1 + 1.3))
    for a in PAPER_ALPHAS_DEG:
        seg = line_by_label(ax, f"α = {a:g}°").get_xydata()
        np.testing.assert_allclose(seg[0], sc.trajectory.start)
        assert (seg[-1] - point) @ normal == pytest.approx(0.0, abs=1e-12)
        v = replace(sc, trajectory=replace(sc.trajectory, alpha_deg=a)).direction
        np.testing.assert_allclose((seg[-1] - seg[0]) / np.linalg.norm(seg[-1] - seg[0]), v, atol=1e-12)
    seg45 = line_by_label(ax, "α = 45°").get_xydata()
    np.testing.assert_allclose(seg45[-1], [0.0, 0.4], atol=1e-12)  # x − y + 0.4 = 0 straight above


# ---------------------------------------------------------------- run.png and Fig. 4


def test_plot_run_panels(pmodel, runs):
    res = runs[(45.0, "velocity+force")]
    fig = plots.plot_run(res, pmodel)
    assert isinstance(fig, Figure)
    ax_arm, ax_f, ax_m = fig.axes[:3]
    n_snap = len(plots.snapshot_rows(res, 0.1))
    assert n_snap == 16  # 0, 0.1, …, 1.4 s and the last substep
    assert len(ax_arm.lines) == 2 * n_snap + 4  # arms, p_d, p, first-impact star, wall
    # force panel: |F| per substep and one marker per episode at its peak
    fl = line_by_label(ax_f, "|F|")
    np.testing.assert_array_equal(fl.get_ydata(), force_norm(res))
    peaks = line_by_label(ax_f, "episode peaks")
    np.testing.assert_allclose(peaks.get_ydata(), [e.peak_force for e in res.episodes], rtol=1e-12)
    assert len(ax_f.lines) == 2
    # index panel: the logged index, the wall-normal reference, the first impact
    a, _ = pmodel.control_layout.offsets()["index"]
    np.testing.assert_array_equal(ax_m.lines[0].get_ydata(), res.raw.ctrl[:, a])
    assert len(ax_m.lines) == 3
    vline = line_by_label(ax_m, "first impact detected")
    assert vline.get_xdata()[0] == pytest.approx(res.first_impact_time)
    assert ax_f.get_ylabel() == "|F| (N)" and ax_m.get_xlabel() == "t (s)"


def test_plot_run_into_given_axes(pmodel, runs):
    res = runs[(0.0, "none")]
    fig = Figure(layout="constrained")
    axes = fig.subplots(1, 3)
    assert plots.plot_run(res, pmodel, axes=axes) is fig
    assert all(len(ax.lines) > 0 for ax in axes)
    with pytest.raises(ValueError):
        plots.plot_run(res, pmodel, axes=axes[:2])


def test_plot_alpha45(pmodel, runs):
    res = runs[(45.0, "velocity+force")]
    fig = plots.plot_alpha45(res, model=pmodel)
    ax_arm, ax_e, ax_m = fig.axes[:3]
    assert [ax.get_title()[:3] for ax in (ax_arm, ax_e, ax_m)] == ["(a)", "(b)", "(c)"]
    assert ax_e.get_yscale() == "log"
    err = line_by_label(ax_e, "|p_d − p|").get_ydata()
    offs = pmodel.substep_layout.offsets()
    want = np.linalg.norm(res.raw.sub[:, slice(*offs["p_d"])] - res.raw.sub[:, slice(*offs["p"])], axis=1)
    np.testing.assert_allclose(err, np.where(want > 0, want, np.nan))
    # perfect tracking before the first impact (Fig. 4(b)), far off after it (the target is in the wall)
    t = res.raw.t_sub
    assert np.nanmax(err[t < res.first_impact_time - 0.01]) < 1e-3
    assert err[-1] > 0.1
    assert len(ax_e.lines) == 2 and len(ax_m.lines) == 3


# ---------------------------------------------------------------- Fig. 5


def test_plot_forces_with_baseline(pmodel, runs):
    main = {a: runs[(a, "velocity+force")] for a in ALPHAS}
    base = {a: runs[(a, "none")] for a in ALPHAS}
    fig = plots.plot_forces(main, base, model=pmodel)
    panels = [ax for ax in fig.axes if ax.lines]
    assert len(panels) == len(ALPHAS)
    for ax, a in zip(panels, ALPHAS, strict=False):
        assert ax.get_title() == f"α = {a:g}°"
        solid, dashed = ax.lines
        assert solid.get_linestyle() == "-" and dashed.get_linestyle() == "--"
        assert str(solid.get_label()).startswith("velocity+force")
        assert str(dashed.get_label()).startswith("none")
        np.testing.assert_array_equal(solid.get_ydata(), force_norm(main[a]))
        lo, hi = ax.get_xlim()
        assert lo == pytest.approx(main[a].episodes[0].t_onset - 0.02)
        assert hi == pytest.approx(main[a].raw.t_sub[-1])
    # the paper's claim at α = 45°: the method's first peak is well below the baseline's
    assert main[45.0].episodes[0].peak_force < 0.7 * base[45.0].episodes[0].peak_force


def test_plot_forces_into_given_axes(runs):
    main = {a: runs[(a, "velocity+force")] for a in ALPHAS}
    fig = Figure()
    axes = list(fig.subplots(1, 2))
    assert plots.plot_forces(main, axes=axes) is fig
    assert [len(ax.lines) for ax in axes] == [1, 1]
    with pytest.raises(ValueError):
        plots.plot_forces(main, axes=axes[:1])


# ---------------------------------------------------------------- panels, edge cases, files


@pytest.mark.parametrize("name", ["plot_workspace", "plot_force", "plot_index", "plot_tracking_error"])
def test_panels_draw_into_given_ax(pmodel, runs, name):
    res = runs[(45.0, "none")]
    ax = blank_ax()
    assert getattr(plots, name)(res, pmodel, ax=ax) is ax
    assert ax.lines and ax.get_xlabel() and ax.get_ylabel()
    own = getattr(plots, name)(res, pmodel)
    assert own is not ax and own.figure is not ax.figure


def test_run_without_impact(pmodel):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = run_scenario(scenario(45.0, duration=0.3))
    assert res.first_impact_time is None and not res.episodes
    fig = plots.plot_run(res, pmodel)
    ax_arm, ax_f, ax_m = fig.axes[:3]
    assert len(ax_f.lines) == 1 and len(ax_m.lines) == 2  # no peaks, no impact line
    plots.plot_alpha45(res, pmodel)
    fig5 = plots.plot_forces({45.0: res}, model=pmodel)
    assert fig5.axes[0].get_xlim()[0] == 0.0


def test_figures_save_as_png(pmodel, runs, tmp_path):
    res = runs[(45.0, "velocity+force")]
    sc = res.scenario
    figs = {
        "fig1": plots.plot_ellipsoid(pmodel, res.q0, v=sc.direction, wall_normal=np.asarray(sc.wall.normal)).figure,
        "fig3": plots.plot_setup(pmodel, res.q0, sc, PAPER_ALPHAS_DEG).figure,
        "fig4": plots.plot_alpha45(res, pmodel),
        "fig5": plots.plot_forces({a: runs[(a, "velocity+force")] for a in ALPHAS},
                                  {a: runs[(a, "none")] for a in ALPHAS}),
        "run": plots.plot_run(res, pmodel),
    }
    for name, fig in figs.items():
        path = tmp_path / f"{name}.png"
        save_figure(fig, path)
        assert_png(path)


def test_study_figures_are_the_papers_four(tmp_path):
    from nullimpact.studies.paper import run_grid

    results = run_grid(Scenario(), alphas=(45.0,), strategies=("none", "velocity+force"))
    figs = plots.study_figures(results, model_for(Scenario()))
    assert set(figs) == {"fig1_ellipsoid", "fig3_setup", "fig4_alpha45", "fig5_forces"}
    for name, fig in figs.items():
        path = tmp_path / f"{name}.png"
        save_figure(fig, path)
        assert_png(path)


def test_module_does_not_touch_pyplot():
    code = "import sys, nullimpact.reports.plots; print('matplotlib.pyplot' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=Path(__file__).resolve().parents[2])
    assert out.stdout.strip() == "False"
    src = Path(plots.__file__).read_text()
    assert "import matplotlib.pyplot" not in src and "from matplotlib import pyplot" not in src
    assert ".show(" not in src and "matplotlib.use(" not in src
