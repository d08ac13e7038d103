"""Write the self-contained C package of the controller for one robot (build time).

The package = generated kernels (ni_kernels.c/.h), a generated ni_config.h with the sizes and
layouts, and the hand-written templates of `templates/` (API, examples, Makefile, README).
"""

from __future__ import annotations

import math
import shutil
from collections.abc import Mapping, Sequence
from pathlib import Path
from string import Template

import casadi as ca

from .. import kdjsd
from ..params import Layout
from ..robot import RobotSpec
from .cgen import HEADER, KERNELS, generate_kernels
from .kernels import (
    DIAG,
    STEP,
    controller_functions,
    controller_params,
    export_model,
    flow_identifier,
    memory_layout,
    step_symbol,
)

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
)
"""The ni_params fields, in the order example_params.txt lists them."""


def _c_string(text: str) -> str:
    """A C string literal of `text`: anything but printable ASCII, and the quote, backslash and
    question mark (C99 trigraphs), becomes '_'."""
    return '"' + "".join(c if " " <= c <= "~" and c not in '"\\?' else "_" for c in text) + '"'


def _defines(prefix: str, layout: Layout) -> list[str]:
    lines = [f"#define {prefix}_SIZE {layout.size}"]
    lines += [f"#define {prefix}_{name.upper()} {a}" for name, (a, _) in layout.offsets().items()]
    return lines


def _config_header(spec: RobotSpec, m: int, work: dict[str, int]) -> str:
    lines = [
        "#ifndef NI_CONFIG_H",
        "#define NI_CONFIG_H",
        "",
        "/* The robot and the dimensions this package was generated for. */",
        f"#define NI_ROBOT_NAME {_c_string(spec.name)}",
        f"#define NI_N_JOINTS {spec.n}",
        f"#define NI_TASK_DIM {m}",
        "",
        "/* Null-space flows (ni_params.null_flow), in the order of nullimpact's kdjsd.NULL_FLOWS. */",
        f"#define NI_N_NULL_FLOWS {len(kdjsd.NULL_FLOWS)}",
        *[f"#define NI_NULL_FLOW_{flow_identifier(name).upper()} {i}" for i, name in enumerate(kdjsd.NULL_FLOWS)],
        "#define NI_NULL_FLOW_NAMES {" + ", ".join(_c_string(name) for name in kdjsd.NULL_FLOWS) + "}",
        "",
        "/* Offsets into the kernel's flat vectors (private to nullimpact_controller.c). */",
        *_defines("NI_PAR", controller_params(m)),
        *_defines("NI_MEM", memory_layout(m)),
        *_defines("NI_DIAG", DIAG),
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
    x = float(value)  # repr is the shortest string that reads back to the same double
    if not math.isfinite(x):
        raise ValueError(f"parameter value {x!r} is not finite")
    return repr(x)


def params_text(values: Mapping[str, object], source: str) -> str:
    """example_params.txt: one `field value…` line per ni_params field."""
    missing = [k for k in PARAM_FIELDS if k not in values]
    if missing:
        raise ValueError(f"parameters missing: {', '.join(missing)}")
    lines = [f"# ni_params for example_replay and bench_step ({source}); see README.md for units"]
    lines += [f"{key} {_format_value(values[key])}" for key in PARAM_FIELDS]
    return "\n".join(lines) + "\n"


def _frames(spec: RobotSpec) -> str:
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


def export_package(spec: RobotSpec, out: Path, params: Mapping[str, object], params_source: str) -> list[str]:
    """Generate and write the package for `spec` into `out`; returns the file names written."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    model = export_model(spec)
    m = model.task_dim
    kernels = controller_functions(model)
    dispatch = (STEP, [step_symbol(name) for name in kdjsd.NULL_FLOWS])
    work = generate_kernels(kernels, dispatch, out, spec.name)
    header = HEADER.format(casadi=ca.__version__, robot=spec.name)
    (out / "ni_config.h").write_text(header + _config_header(spec, m, work))
    for name in COPIED:
        shutil.copyfile(TEMPLATES / name, out / name)
    (out / PARAMS_FILE).write_text(params_text(params, params_source))
    readme = Template((TEMPLATES / "README.md.in").read_text()).substitute(
        robot=spec.name, n=spec.n, m=m, r=spec.n - m, frames=_frames(spec), casadi=ca.__version__
    )
    (out / "README.md").write_text(readme)
    return sorted(COPIED + GENERATED)
