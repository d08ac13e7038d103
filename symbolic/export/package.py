"""Write the self-contained C package of the controller for one robot (build time).

The package = generated kernels (ni_kernels.c/.h), a generated ni_config.h with the sizes and
layouts, and the hand-written templates of `templates/` (API, examples, Makefile, README).
"""

from __future__ import annotations

import math
import shutil
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from string import Template
from typing import Any, SupportsFloat, cast

import casadi as ca

from nullimpact.build.layouts import MAX_DELAY, Layout
from nullimpact.description.planar import STABLE_MAX_JOINTS, RobotSpec
from nullimpact.description.robot import Robot
from nullimpact.description.sensors import tustin_lowpass
from nullimpact.description.urdf_chain import SpatialChain
from nullimpact.symbolic import kdjsd
from nullimpact.symbolic.codegen import c_comment_text, c_string_literal
from nullimpact.symbolic.export.cgen import HEADER, KERNELS, generate_kernels
from nullimpact.symbolic.export.kernels import (
    STEP,
    cheap_kernels,
    controller_functions,
    controller_params,
    diag_layout,
    flow_identifier,
    memory_layout,
    step_symbol,
)
from nullimpact.symbolic.functions import model_kit
from nullimpact.vocab import RobotKind

TEMPLATES = Path(__file__).parent / "templates"
COPIED = (
    "nullimpact_controller.h",
    "nullimpact_controller.c",
    "example_params.h",
    "example_samples.h",
    "example_replay.c",
    "bench_step.c",
    "Makefile",
)
PARAMS_FILE = "example_params.txt"
GENERATED = (f"{KERNELS}.c", f"{KERNELS}.h", "ni_config.h", "README.md", PARAMS_FILE)
BUILT = (
    "ni_kernels.o",
    "nullimpact_controller.o",
    "libnullimpact_controller.a",
    "example_replay",
    "bench_step",
)
PACKAGE_FILES = frozenset(COPIED + GENERATED + BUILT)
"""Every file the package holds once written and built (an output directory may hold these)."""

PARAM_FIELDS = (
    "start", "direction", "speed", "ramp_time", "kp", "kd", "kn", "kappa", "null_flow",
    "impact_threshold", "strategy", "wall_normal", "dt", "max_condition",
    "trust_force", "noise_std", "bias", "cutoff_hz", "resolution", "sense_delay", "control_delay", "speed_cap",
    "speed_limit", "limit_force", "limit_stiffness", "limit_inv_mass", "cone", "limit_accel", "limit_jerk",
)
"""The ni_params fields, in the order example_params.txt lists them."""

INTEGER_FIELDS = ("sense_delay", "control_delay", "speed_cap", "speed_limit")
"""The ni_params fields of type int (written without a decimal point)."""


def _defines(prefix: str, layout: Layout) -> list[str]:
    lines = [f"#define {prefix}_SIZE {layout.size}"]
    lines += [f"#define {prefix}_{name.upper()} {a}" for name, (a, _) in layout.offsets().items()]
    return lines


def _config_header(spec: Robot, m: int, work: dict[str, int], flows: tuple[str, ...]) -> str:
    n = spec.n
    lines = [
        "#ifndef NI_CONFIG_H",
        "#define NI_CONFIG_H",
        "",
        "/* The robot and the dimensions this package was generated for. */",
        f"#define NI_ROBOT_NAME {c_string_literal(spec.name)}",
        f"#define NI_N_JOINTS {spec.n}",
        f"#define NI_TASK_DIM {m}",
        "",
        "/* Null-space flows (ni_params.null_flow), in the order of nullimpact's kdjsd.NULL_FLOWS. */",
        f"#define NI_N_NULL_FLOWS {len(flows)}",
        *[f"#define NI_NULL_FLOW_{flow_identifier(name).upper()} {i}" for i, name in enumerate(flows)],
        "#define NI_NULL_FLOW_NAMES {" + ", ".join(c_string_literal(name) for name in flows) + "}",
        "",
        "/* The longest sense_delay and control_delay (control periods) the memory holds. */",
        f"#define NI_MAX_DELAY {MAX_DELAY}",
        "",
        "/* Offsets into the kernel's flat vectors (private to nullimpact_controller.c). */",
        *_defines("NI_PAR", controller_params(m)),
        *_defines("NI_MEM", memory_layout(m, n)),
        *_defines("NI_DIAG", diag_layout(m, n)),
        "",
        "/* Kernel work array sizes (at least 1: C99 has no empty arrays). */",
        *[f"#define NI_SZ_{k.upper()} {max(v, 1)}" for k, v in work.items()],
        "",
        "#endif /* NI_CONFIG_H */",
    ]
    return "\n".join(lines) + "\n"


def _format_value(value: object) -> str:
    if isinstance(value, str):
        return value
    if isinstance(value, Sequence):
        return " ".join(_format_value(v) for v in value)
    x = float(cast(SupportsFloat, value))  # repr is the shortest string that reads back to the same double
    if not math.isfinite(x):
        raise ValueError(f"parameter value {x!r} is not finite")
    return repr(x)


def _format_integer(key: str, value: object) -> str:
    x = float(cast(SupportsFloat, value))
    if not x.is_integer():
        raise ValueError(f"parameter {key} = {value!r} is not a whole number of periods")
    return str(int(x))


def cutoff_from_lowpass(lowpass: Sequence[float], dt: float) -> float:
    """The cutoff (Hz) whose `tustin_lowpass` at `dt` gives the coefficients `lowpass` (0: none).

    For a caller that has the filter as its coefficients (`controller_params` of the runtime):
    K = b0/(1 − b0) inverted through tan, then the nearest of a few neighbouring doubles whose
    coefficients are those given bit for bit (the C recomputes them from the cutoff)."""
    b0, b1, a1 = (float(x) for x in lowpass)
    if (b0, b1, a1) == (1.0, 0.0, 0.0):
        return 0.0
    if not (0.0 < b0 < 1.0):
        raise ValueError(f"lowpass = {list(lowpass)}: not the coefficients of a first-order Tustin low-pass")
    guess = math.atan(b0 / (1.0 - b0)) / (math.pi * dt)
    candidates = [guess]
    for direction in (math.inf, -math.inf):
        x = guess
        for _ in range(64):
            x = math.nextafter(x, direction)
            candidates.append(x)
    target = (b0, b1, a1)
    exact = [f for f in candidates if tustin_lowpass(f, dt) == target]
    return min(exact, key=lambda f: abs(f - guess)) if exact else guess


def params_text(values: Mapping[str, object], source: str, note: str = "") -> str:
    """example_params.txt: one `field value…` line per ni_params field; `source` and `note` go into its
    first line, a comment (made inert: one line of printable ASCII). Without `cutoff_hz` the
    cutoff comes from `lowpass` and `dt` (`cutoff_from_lowpass`); without `speed_cap` the null
    flows run uncapped (0), the runtime's `controller_params` having neither field
    (`nullimpact.export.package_params` gives both)."""
    values = dict(values)
    values.setdefault("speed_cap", 0)
    if "cutoff_hz" not in values and "lowpass" in values and "dt" in values:
        values["cutoff_hz"] = cutoff_from_lowpass(cast("Sequence[float]", values["lowpass"]),
                                                  float(cast(SupportsFloat, values["dt"])))
    missing = [k for k in PARAM_FIELDS if k not in values]
    if missing:
        raise ValueError(f"parameters missing: {', '.join(missing)}")
    lines = [f"# GENERATED by nullimpact export from {c_comment_text(source)}: the ni_params of example_replay and bench_step; "
             f"units in README.md{c_comment_text('; ' + note) if note else ''}"]
    lines += [f"{key} {_format_integer(key, values[key]) if key in INTEGER_FIELDS else _format_value(values[key])}"
              for key in PARAM_FIELDS]
    return "\n".join(lines) + "\n"


def _planar_frames(spec: RobotSpec) -> str:
    links = "\n".join(
        f"| {i + 1} | {l.length:g} | {l.com:g} | {l.mass:g} | {l.inertia:g} |" for i, l in enumerate(spec.links)
    )
    return (
        "Planar arm in the base x-y plane, base joint at the origin, no gravity. Joint angles are\n"
        "relative: q_1 from the base x axis, q_i (i > 1) from link i−1; counter-clockwise positive.\n"
        "Task vectors (start, direction, f_sensed, u, p) are 2-D in the base frame.\n\n"
        "| link | length (m) | COM from joint (m) | mass (kg) | inertia about COM (kg m²) |\n"
        "|---|---|---|---|---|\n" + links
    )


def _spatial_frames(chain: SpatialChain) -> str:
    joints = "\n".join(
        f"| {i + 1} | `{c_comment_text(j.name)}` | {j.lower:g} | {j.upper:g} | {j.velocity:g} | {j.effort:g} |"
        for i, j in enumerate(chain.joints)
    )
    split = ", ".join(str(i + 1) for i in chain.task_joints or ())
    gravity = " ".join(f"{g:g}" for g in chain.gravity)
    name, urdf = c_comment_text(chain.name), c_comment_text(Path(chain.urdf).name or chain.name)
    base, tool = c_comment_text(chain.base_link), c_comment_text(chain.tool_link)
    return (
        f"Spatial arm `{name}` (from `{urdf}`): joint angles q_i (rad) are the URDF joint\n"
        f"positions, in the order below, with the URDF's zeros and axes. Task vectors (start,\n"
        f"direction, f_sensed, u, p) are 3-D in the frame of `{base}`; the tool point is\n"
        f"({', '.join(f'{x:g}' for x in chain.tool_point)}) m in the frame of `{tool}`. Gravity ({gravity}) m/s² in\n"
        f"the base frame is compensated with the model's own g(q), so tau_out holds it: a robot\n"
        f"interface that adds gravity itself (libfranka does) must be given tau_out − g(q).\n"
        f"KD-JSD split: J_a = the columns of joints {split}.\n\n"
        "| joint | name | lower (rad) | upper (rad) | velocity (rad/s) | effort (N m) |\n"
        "|---|---|---|---|---|---|\n" + joints
    )


_FRAMES: dict[RobotKind, Callable[[Any], str]] = {RobotKind.PLANAR: _planar_frames, RobotKind.SPATIAL: _spatial_frames}


def _frames(spec: Robot) -> str:
    return _FRAMES[spec.kind](spec)


def carried_params(params: Mapping[str, object], flows: Sequence[str], n: int) -> tuple[dict[str, object], str]:
    """`params` with a null flow the package carries, and a note when it had to change it.

    A library of more than STABLE_MAX_JOINTS joints carries the paper's flow only, and the package's
    example refuses a null_flow it does not know; so a scenario that names another (the default
    scenario names `stable` for every arm) runs the package's first flow, and the note says so.
    """
    out = dict(params)
    requested = str(out["null_flow"])
    if requested in flows:
        return out, ""
    out["null_flow"] = flows[0]
    return out, (f"null_flow {requested} is not in this package (n = {n}; the stable flow is generated up to "
                 f"{STABLE_MAX_JOINTS} joints), so the example runs {flows[0]}")


def export_package(spec: Robot, out: Path, params: Mapping[str, object], params_source: str) -> list[str]:
    """Generate and write the package for `spec` into `out`; returns the file names written."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    kit = model_kit(spec)
    m = kit.m
    kernels = controller_functions(kit)
    carried = kdjsd.flows_for(kit.model)
    flows = tuple(carried)
    dispatch = (STEP, [step_symbol(name) for name in flows])
    work = generate_kernels(kernels, dispatch, out, spec.name, cheap_kernels(carried))
    header = HEADER.format(casadi=ca.__version__, robot=c_comment_text(spec.name))  # type: ignore[attr-defined]  # not in the stubs
    (out / "ni_config.h").write_text(header + _config_header(spec, m, work, flows), encoding="utf-8")
    for name in COPIED:
        shutil.copyfile(TEMPLATES / name, out / name)
    example, note = carried_params(params, flows, spec.n)
    (out / PARAMS_FILE).write_text(params_text(example, params_source, note), encoding="utf-8")
    readme = Template((TEMPLATES / "README.md.in").read_text(encoding="utf-8")).substitute(
        robot=c_comment_text(spec.name), n=spec.n, m=m, r=spec.n - m, frames=_frames(spec),
        casadi=ca.__version__,  # type: ignore[attr-defined]  # not in casadi's stubs
    )
    (out / "README.md").write_text(readme, encoding="utf-8")
    return sorted(COPIED + GENERATED)
