"""Property tests (hypothesis): random valid robots obey the physics; random invalid
configs always raise the project's own ConfigError, never a numpy/CasADi/ctypes error.

The robot properties use the CasADi interpreter of the symbolic model (the generated
library is shown equal to it elsewhere), so each example costs milliseconds, not a build.
"""

from __future__ import annotations

import math
import re
from typing import Any

import casadi as ca
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st

from _common import TEXT_KEYS
from nullimpact.description.planar import Link, RobotSpec, robot_from_dict
from nullimpact.description.scenario import scenario_from_dict
from nullimpact.errors import ConfigError
from nullimpact.sweeps.spec import sweep_from_dict
from nullimpact.symbolic import kdjsd
from nullimpact.symbolic.models.planar import build_arm, impact_index


def examples(n: int) -> int:
    """`n` examples under the default profile, scaled up under `make fuzz` (conftest.py)."""
    assert settings.default is not None
    return max(1, n * settings.default.max_examples // 100)


SETTINGS = settings(max_examples=examples(40), deadline=None, suppress_health_check=[HealthCheck.too_slow])


@st.composite
def robots(draw):
    """Random robots with positive parameters (n = 3..6).

    Bounded away from degenerate links (a point mass on the joint axis makes M
    singular; the validator rejects the exact case, these bounds keep M well posed).
    """
    n = draw(st.integers(3, 6))
    links = []
    for _ in range(n):
        length = draw(st.floats(0.05, 1.0))
        links.append({"length": length, "com": draw(st.floats(0.05, 0.95)) * length,
                      "mass": draw(st.floats(0.1, 20.0)), "inertia": draw(st.floats(1e-3, 0.5))})
    try:
        return robot_from_dict({"name": "random", "links": links})
    except ConfigError:
        assume(False)


def _functions(spec: RobotSpec):
    arm = build_arm(spec)
    dec = kdjsd.decompose(arm)
    u = ca.SX.sym("u", 2)
    m = impact_index(arm, u)
    f = ca.Function("f", [arm.q, u], [arm.M, m, ca.gradient(m, arm.q), arm.J, dec.Z, dec.Jsharp, dec.Zhat,
                                      arm.Minv_JT, kdjsd.cond2(dec.Ja)])
    return f


def _robot(*links: tuple[float, float, float, float]) -> RobotSpec:
    return RobotSpec("random", tuple(Link(*lk) for lk in links))


@SETTINGS
@given(spec=robots(), seed=st.integers(0, 2**32 - 1))
# found by `make fuzz`: a short, light third link gives cond(M) = 5e4 (finite-difference round-off)
@example(spec=_robot((1, .5, 1, .5), (1, .125, 2, .125), (.0625, .03125, 1, .001953125), (1, .5, 1, .5), (.5, .25, 6, .5)),
         seed=0)
# ... and cond(Z^T M Z) = 1.4e6 while cond(J_a) = 109 (the identities through Ẑ lose more digits)
@example(spec=_robot((1, .5, 1, .5), (.5, .25, 1, .5), (.0546875, .02734375, 1, .5), (1, .5, 1, .5), (1, .5, 1, .5),
                     (1, .5, 1, .5)), seed=5)
def test_random_robot_mass_matrix_gradient_and_decoupling(spec, seed):
    rng = np.random.default_rng(seed)
    f = _functions(spec)
    q = rng.uniform(-np.pi, np.pi, spec.n)
    phi = rng.uniform(0, 2 * np.pi)
    u = np.array([math.cos(phi), math.sin(phi)])
    M, m, g, J, Z, Js, Zh, MiJt, cja = (np.array(x) for x in f(q, u))
    m, cja = m.item(), cja.item()
    # M symmetric positive definite (each link has positive mass)
    assert np.allclose(M, M.T, rtol=0, atol=1e-12 * np.abs(M).max())
    assert np.linalg.eigvalsh(M).min() > 0
    # gradient against a central difference, h = 1e-6. Truncation ~h² |m'''| is ~1e-12 of the
    # scale; round-off is ~eps cond(M) |m| / h, because m is evaluated through a solve with M
    # (a light, short link makes cond(M) ~1e5). Bound: 1e-5 of the scale plus 10x that round-off.
    h = 1e-6
    fd = np.array([(float(f(q + h * e, u)[1]) - float(f(q - h * e, u)[1])) / (2 * h) for e in np.eye(spec.n)])
    scale = max(np.abs(g).max(), m)
    eps = np.finfo(float).eps
    assert np.allclose(fd, g.ravel(), rtol=0, atol=(1e-5 + 10 * eps * np.linalg.cond(M) / h) * scale)
    # KD-JSD identities where J_a is well conditioned. J# and Z come from solves with J_a, Ẑ from
    # a solve with Z^T M Z, whose condition can be far worse than J_a's (large Z entries):
    # the identities hold to ~eps x the worse condition number x the entry scales.
    if cja < 1e3:
        n, r = spec.n, spec.n - 2
        tol = 1e-9 * max(cja, np.linalg.cond(Z.T @ M @ Z))
        assert np.abs(J @ Z).max() <= tol * np.abs(J).max() * np.abs(Z).max()
        assert np.abs(Zh @ MiJt).max() <= tol * np.abs(Zh).max() * np.abs(MiJt).max()
        I = np.vstack([J, Zh]) @ np.hstack([Js, Z])
        assert np.abs(I - np.eye(n)).max() <= tol * max(1.0, np.abs(np.vstack([J, Zh])).max() * np.abs(np.hstack([Js, Z])).max())
        assert Z.shape == (n, r)


junk = st.one_of(
    st.none(), st.booleans(), st.integers(-10**6, 10**6), st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8), st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=4),
    st.dictionaries(st.text(max_size=6), st.integers(), max_size=3),
)
SECTIONS = {
    "wall": ["point", "normal", "stiffness", "damping"],
    "trajectory": ["start", "alpha_deg", "speed", "ramp_time"],
    "gains": ["kp", "kd", "kn", "kappa"],
    "timing": ["dt", "substeps", "duration"],
    "impact": ["threshold"],
    "limits": ["max_joint_speed", "max_condition"],
}


@st.composite
def mangled_scenarios(draw):
    data: dict = {}
    for _ in range(draw(st.integers(1, 4))):
        where = draw(st.sampled_from(sorted(SECTIONS) + ["strategy", "q0", "robot", "typo"]))
        if where in SECTIONS:
            key = draw(st.sampled_from(SECTIONS[where] + ["unknown_key"]))
            data.setdefault(where, {})[key] = draw(junk)
        elif where == "typo":
            data[draw(st.text(min_size=1, max_size=6))] = draw(junk)
        else:
            data[where] = draw(junk)
    return data


@settings(max_examples=examples(300), deadline=None)
@given(data=mangled_scenarios())
@example(data={"robot": "\x00"})  # a NUL byte in a path: open() raises ValueError, not OSError
@example(data={"robot": ""})  # the empty path is the current directory
def test_invalid_scenarios_raise_only_config_error(data):
    try:
        scenario_from_dict(data, source="fuzz.toml")
    except ConfigError as exc:
        assert str(exc).startswith("fuzz.toml") or "fuzz.toml" in str(exc) or "robot" in str(exc)
    # accepting is fine too (the junk may happen to be valid); anything else fails the test


@settings(max_examples=examples(200), deadline=None)
@given(links=st.lists(st.dictionaries(st.sampled_from(["length", "com", "mass", "inertia", "lenght"]), junk, max_size=5), max_size=6),
       name=junk)
def test_invalid_robots_raise_only_config_error(links, name):
    try:
        robot_from_dict({"name": name, "links": links}, source="fuzz_robot.toml")
    except ConfigError:
        pass


SWEEP_PATHS = ["trajectory.alpha_deg", "wall.point[0]", "wall.point[5]", "wall.normal[1]", "gains.kappa",
               "gains.kappa[0]", "timing.substeps", "timing.dt", "robot.links[0].mass", "robot.links[9].mass",
               "robot.links[0].lenght", "wall.angle_deg", "wall.distance", "strategy", "wall", "typo"]
sweep_values = st.one_of(st.lists(junk, max_size=3),
                         st.dictionaries(st.sampled_from(["min", "max", "num", "step"]), junk, max_size=3), junk)


@settings(max_examples=examples(200), deadline=None)
@given(params=st.dictionaries(st.sampled_from(SWEEP_PATHS), sweep_values, max_size=3),
       sweep=st.dictionaries(st.sampled_from(["sampling", "samples", "seed", "strategies", "chunk"]),
                             st.one_of(junk, st.sampled_from(["grid", "lhs", "uniform"])), max_size=3))
@example(params={"gains.kappa[0]": [1.0]}, sweep={})  # indexing a scalar
@example(params={"wall.point[5]": [0.0]}, sweep={})  # index past the end of a 2-vector
def test_invalid_sweeps_raise_only_config_error(params, sweep):
    try:
        sweep_from_dict({"sweep": {**sweep, "parameters": params}}, source="fuzz_sweep.toml")
    except ConfigError as exc:
        assert "fuzz_sweep.toml" in str(exc)


# ---- issue 9: ranges, shapes, option/key equivalence, short messages ------------------------------

from nullimpact.description.scenario import FIELDS, Scenario, with_values  # noqa: E402

MAX_MESSAGE = 600  # characters: a message quotes at most ~80 characters of any value

any_number = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**400, 10**400))
NUMERIC = [(s, k) for s, keys in FIELDS.items() for k in keys if k not in TEXT_KEYS]


@settings(max_examples=examples(300), deadline=None)
@given(where=st.sampled_from(NUMERIC), x=any_number, y=any_number)
@example(where=("limits", "max_joint_speed"), x=1e200, y=0.0)  # the OverflowError
@example(where=("timing", "duration"), x=1e-9, y=0.0)
@example(where=("timing", "dt"), x=5e-324, y=0.0)  # found by `make fuzz`: duration / dt overflowed int()
def test_numeric_keys_accept_only_their_range_and_the_option_agrees(where, x, y):
    section, key = where
    value = [x, y] if isinstance(Scenario().to_dict()[section][key], list) else x
    try:
        sc = scenario_from_dict({section: {key: value}}, source="fuzz.toml")
    except ConfigError as exc:
        msg = str(exc)
        assert len(msg) < MAX_MESSAGE and "\n" not in msg
        assert re.search(r"(<|>|at least one control period)", msg), f"the message must state the range: {msg}"
        with pytest.raises(ConfigError) as again:  # the command line's route: the same verdict
            with_values(Scenario(), {f"{section}.{key}": value}, "option")
        assert str(again.value).split(": ", 1)[1] == msg.split(": ", 1)[1]
        return
    # accepted: the run-time arithmetic on it cannot overflow
    assert math.isfinite(sc.limits.max_joint_speed ** 2) and sc.timing.n_periods >= 1
    assert with_values(Scenario(), {f"{section}.{key}": value}, "option") == sc


def _nested(leaves):
    return st.recursive(leaves, lambda inner: st.one_of(st.lists(inner, max_size=3),
                                                        st.dictionaries(st.text(max_size=4), inner, max_size=3)),
                        max_leaves=12)


shapes = _nested(st.one_of(junk, st.just(float("inf")), st.integers(-10**30, 10**30)))


@settings(max_examples=examples(300), deadline=None)
@given(section=st.sampled_from(sorted(SECTIONS) + ["robot", "q0", "strategy"]), key=st.sampled_from(
    sorted({k for keys in SECTIONS.values() for k in keys}) + ["links"]), value=shapes, depth=st.integers(0, 3000))
@example(section="wall", key="point", value=[1.0], depth=5000)  # nested far past repr's recursion limit
def test_any_shape_anywhere_is_a_short_config_error(section, key, value, depth):
    for _ in range(depth):
        value = [value]
    data = {section: {key: value}} if section not in ("q0", "strategy") else {section: value}
    for parse in (lambda: scenario_from_dict(data, source="fuzz.toml"),
                  lambda: sweep_from_dict({"sweep": {"parameters": {f"{section}.{key}": value}}}, source="fuzz.toml"),
                  lambda: sweep_from_dict({"sweep": {key: value}}, source="fuzz.toml"),
                  lambda: robot_from_dict({"name": "r", key: value}, source="fuzz.toml")):
        try:
            parse()
        except ConfigError as exc:
            assert len(str(exc)) < MAX_MESSAGE and "\n" not in str(exc)


EXTREMES = [s * x for x in (5e-324, 1e-300, 1e-7, 1e-6, 1e-3, 0.5, 1.0, 89.9, 1e3, 1e4, 1e6, 1e9, 1e12, 1e16)
            for s in (1.0, -1.0)]


@settings(max_examples=examples(60), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(changes=st.lists(st.tuples(st.sampled_from(NUMERIC), st.sampled_from(EXTREMES)), min_size=1, max_size=3))
def test_any_accepted_extreme_runs_without_a_foreign_exception(changes):
    """Every value a range accepts is safe downstream: the run ends with a status or a
    NullimpactError (preflight, budget, IPOPT), never OverflowError, ZeroDivisionError or NaN."""
    import warnings

    from nullimpact.errors import NullimpactError
    from nullimpact.experiment.run import run_scenario

    values: dict[str, Any] = {"timing.duration": 0.02}  # short runs: the property is about arithmetic, not length
    for (section, key), x in changes:
        values[f"{section}.{key}"] = [x, abs(x)] if isinstance(Scenario().to_dict()[section][key], list) else x
    try:
        sc = with_values(Scenario(), values, "fuzz")
    except ConfigError:
        assume(False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            res = run_scenario(sc)
        except NullimpactError:
            return
    assert res.raw.status in ("ok", "diverged", "singular")
    assert np.all(np.isfinite(res.raw.sub)), "the kept log is finite"
