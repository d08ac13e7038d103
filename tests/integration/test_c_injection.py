"""No user string reaches generated C unescaped: robot names built to break C comments, string
literals and preprocessor lines compile into the library and the exported package as inert text.

The names are forced past the description's own checks (a planar name is checked by pattern, a
spatial one from a URDF or the chain store is not): the emitters must make them inert by
construction. Builds go to private tmp roots at -O0.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from nullimpact.build.key import DEFAULT_FLAGS, BuildOptions
from nullimpact.description.planar import Link, RobotSpec, tapered_arm
from nullimpact.symbolic.codegen import c_comment_text, c_string_literal, ensure_built

pytestmark = pytest.mark.slow

FAST = tuple("-O0" if f == "-O3" else f for f in DEFAULT_FLAGS if f != "-march=native")
LINKS = (Link(0.3, 0.12, 2.0, 0.02), Link(0.27, 0.1, 1.5, 0.02), Link(0.2, 0.08, 1.0, 0.01))

HOSTILE = {
    "comment-end": "x */\nint ni_injected_global = 42;\n/* y",
    "string-and-define": 'q" \\ "\n#define ni_injected_macro 1\nint ni_injected_string = 1; /* ??/\n*/',
    "trigraph-nul-utf8": "??/\nint ni_injected_trigraph = 3; ??= \x00 é */ int ni_injected_nul = 4; /*",
}


def _named(name: str) -> RobotSpec:
    spec = RobotSpec("placeholder", LINKS)
    object.__setattr__(spec, "name", name)  # past the name pattern, as a URDF's name gets there
    return spec


def _defined_symbols(path: Path) -> list[str]:
    res = subprocess.run(["nm", "--defined-only", *(["-D"] if path.suffix == ".so" else []), str(path)],
                         capture_output=True, text=True, check=True)
    return [line.split()[-1] for line in res.stdout.splitlines() if len(line.split()) >= 2]


def _no_injected_line(text: str) -> None:
    for line in text.splitlines():
        stripped = line.lstrip()
        assert not stripped.startswith(("int ni_injected", "#define ni_injected")), line


@pytest.mark.parametrize("text", list(HOSTILE.values()) + ["a/*b*/c", "*/", "/*", "\\", "???/", "é\u2028\ud800"],
                         ids=list(HOSTILE) + ["nested", "close", "open", "backslash", "trigraphs", "unicode"])
def test_comment_text_and_string_literal_are_inert_and_the_literal_holds_the_bytes(tmp_path, text):
    comment, literal = c_comment_text(text), c_string_literal(text)
    for escaped in (comment, literal):
        assert escaped.isascii() and escaped.isprintable() and "??" not in escaped.replace("\\?", "")
    assert "*/" not in comment and "/*" not in comment and "\\" not in comment
    source = tmp_path / "t.c"
    source.write_text(
        "#include <stdio.h>\n#include <string.h>\n"
        f"/* {comment} */\n"
        f"static const char name[] = {literal};\n"
        "int main(void) { fwrite(name, 1, sizeof name - 1, stdout); return 0; }\n")
    exe = tmp_path / "t"
    subprocess.run(["gcc", "-std=c99", "-trigraphs", "-Wall", "-Wextra", "-pedantic", "-Werror", "-o", str(exe), str(source)],
                   check=True, capture_output=True, text=True)
    out = subprocess.run([str(exe)], capture_output=True, check=True).stdout
    assert out == text.encode("utf-8", "surrogatepass"), "the literal holds exactly the name's bytes"
    assert not [s for s in _defined_symbols(exe) if "injected" in s]


@pytest.mark.parametrize("which", sorted(HOSTILE))
def test_hostile_robot_name_builds_a_library_with_only_its_own_symbols(tmp_path, which):
    result = ensure_built(_named(HOSTILE[which]), BuildOptions(flags=FAST), tmp_path / "cache")
    prefix = result.manifest["prefix"]
    lib = result.directory / result.manifest["library"]
    symbols = _defined_symbols(lib)
    outside = [s for s in symbols if not s.startswith(prefix) and not s.startswith("_")]
    assert symbols and not outside, f"symbols outside {prefix}: {outside}"
    for name in (f"{prefix}.c", f"{prefix}.h"):
        text = (result.directory / name).read_text()
        _no_injected_line(text)
        assert text.splitlines()[3].startswith(" * robot: "), "the header's robot line is one line"


def _export(spec, out: Path, source: str) -> None:
    from nullimpact.description.scenario import default_scenario
    from nullimpact.experiment.parameters import controller_params
    from nullimpact.symbolic.export import export_package

    export_package(spec, out, controller_params(default_scenario(spec)), source)


def _make(pkg: Path) -> None:
    res = subprocess.run(["make", "-C", str(pkg), "WERROR=-Werror", "OPT=-O0"], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert "warning" not in res.stderr.lower(), res.stderr


@pytest.mark.skipif(shutil.which("make") is None, reason="needs make")
def test_hostile_robot_name_exports_a_package_that_builds_with_only_its_own_symbols(tmp_path):
    name = HOSTILE["comment-end"] + HOSTILE["string-and-define"] + HOSTILE["trigraph-nul-utf8"]
    pkg = tmp_path / "pkg"
    _export(_named(name), pkg, source="scenario */\nnull_flow paper\n#define ni_injected_source 1")
    _make(pkg)
    for path in pkg.iterdir():
        if path.suffix in (".c", ".h", ".md", ".txt"):
            _no_injected_line(path.read_text())
    params = (pkg / "example_params.txt").read_text().splitlines()
    assert sum(line.startswith("null_flow") for line in params) == 1, "the source adds no parameter line"
    for binary in ("libnullimpact_controller.a", "example_replay", "bench_step"):
        assert not [s for s in _defined_symbols(pkg / binary) if "injected" in s], binary
    config = (pkg / "ni_config.h").read_text()
    assert f"#define NI_ROBOT_NAME {c_string_literal(name)}\n" in config


def _first_flow_line(text: str) -> str:
    return next(line for line in text.splitlines() if line.startswith("null_flow "))


@pytest.mark.skipif(shutil.which("make") is None, reason="needs make")
def test_a_13_link_export_names_only_a_flow_it_carries_and_its_example_runs(tmp_path):
    from nullimpact.export import write_samples_csv
    from nullimpact.symbolic import kdjsd
    from nullimpact.symbolic.functions import model_kit

    spec = tapered_arm(13)
    assert list(kdjsd.flows_for(model_kit(spec).model)) == ["paper"], "past STABLE_MAX_JOINTS: the paper flow only"
    pkg = tmp_path / "pkg"
    _export(spec, pkg, source="the default scenario")
    text = (pkg / "example_params.txt").read_text()
    assert _first_flow_line(text) == "null_flow paper"
    assert "null_flow stable is not in this package (n = 13" in text.splitlines()[0]
    _make(pkg)
    q = np.linspace(0.5, 0.1, spec.n)
    samples = np.concatenate([[0.0], q, np.zeros(spec.n), [0.0, 0.0]])[None, :]
    write_samples_csv(tmp_path / "samples.csv", samples, spec.n, 2)
    # the package's own parameters, with the path started at this sample's tool point (ni_init asks that)
    angles, lengths = np.cumsum(q), np.array([link.length for link in spec.links])
    tip = (float(lengths @ np.cos(angles)), float(lengths @ np.sin(angles)))
    params = tmp_path / "params.txt"
    params.write_text("".join(f"start {tip[0]!r} {tip[1]!r}\n" if line.startswith("start ") else line + "\n"
                              for line in text.splitlines()))
    res = subprocess.run([str(pkg / "example_replay"), str(params), str(tmp_path / "samples.csv"),
                          str(tmp_path / "torques.csv")], capture_output=True, text=True)
    assert res.returncode == 0 and "null_flow" not in res.stderr, res.stderr
