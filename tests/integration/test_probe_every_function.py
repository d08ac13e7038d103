"""The load check proves every generated function, not one: a compiler that changes one arithmetic
operation in one function's body is refused, and nothing is cached.

Builds go to private tmp roots at -O0 with a small robot of their own (never the default library).
"""

from __future__ import annotations

import json
import stat
from pathlib import Path

import numpy as np
import pytest

from nullimpact.build.key import DEFAULT_FLAGS, BuildOptions
from nullimpact.build.manifest import MANIFEST_NAME, MANIFEST_SCHEMA, CorruptBuild, verify_build
from nullimpact.description.planar import Link, RobotSpec
from nullimpact.errors import BuildError
from nullimpact.symbolic.codegen import ensure_built

pytestmark = pytest.mark.slow

ROBOT = RobotSpec("probe-all", (Link(0.33, 0.11, 2.5, 0.04), Link(0.28, 0.12, 2.0, 0.03), Link(0.21, 0.09, 1.0, 0.01)))
FAST = tuple("-O0" if f == "-O3" else f for f in DEFAULT_FLAGS if f != "-march=native")

PLUS_TO_MINUS = r"""#!/bin/sh
# A compiler wrapper that turns the first `a = (b + c)` in the body of one function into `b - c`, then runs gcc
# (the library is two units compiled apart and then linked: only the one that holds the function is changed).
if [ "$1" = "--version" ]; then exec gcc --version; fi
src=""; for a in "$@"; do case "$a" in *.c) src="$a";; esac; done
body=$(grep -A1 "^CASADI_SYMBOL_EXPORT int ni_[0-9a-f]*_@NAME@(" "$src" | sed -n 's/.*return \(casadi_f[0-9]*\)(.*/\1/p')
[ -n "$body" ] || exec gcc "$@"  # the other unit (simulation or analysis), or the link step
awk -v fn="$body" '
  index($0, "static int " fn "(") == 1 { inside = 1 }
  inside && !done && /^  [a-z][0-9]+=\([a-z][0-9]+\+[a-z][0-9]+\);$/ { sub(/\+/, "-"); done = 1; print "/* mutated */" }
  inside && /^}/ { inside = 0 }
  { print }' "$src" > "$src.tmp" && mv "$src.tmp" "$src"
grep -q "^/\* mutated \*/$" "$src" || { echo "fakecc: no + in the body of $body" >&2; exit 3; }
exec gcc "$@"
"""


def _wrapper(tmp_path: Path, name: str) -> str:
    script = tmp_path / f"cc-{name}"
    script.write_text(PLUS_TO_MINUS.replace("@NAME@", name))
    script.chmod(script.stat().st_mode | stat.S_IXUSR)
    return str(script)


# rk4_step: the plant; control_law: not on the 3-link period's path at all (its paper flow is fused);
# contact_force: the sensing and the wall
@pytest.mark.parametrize("name", ["rk4_step", "control_law", "contact_force"])
def test_one_changed_operation_in_one_function_is_refused(tmp_path, name):
    root = tmp_path / "cache"
    with pytest.raises(BuildError, match=rf"fails its load check, so it was not cached: .* computes {name} .*"
                                         r"the compiled code is wrong") as err:
        ensure_built(ROBOT, BuildOptions(compiler=_wrapper(tmp_path, name), flags=FAST), root)
    assert "\n" not in str(err.value), "one line"
    assert not list(root.glob("ni_*")) and not list(root.glob(".tmp-*")), "nothing is cached, nothing left over"


def _fields_before(layout: list, name: str) -> list:
    return layout[: [field for field, _ in layout].index(name)]


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    return ensure_built(ROBOT, BuildOptions(flags=FAST), tmp_path_factory.mktemp("good"))


def test_the_probe_covers_every_function_at_a_non_degenerate_point(built):
    manifest = built.manifest
    probe = manifest["probe"]
    assert manifest["schema"] == MANIFEST_SCHEMA
    cases = {c["function"] for c in probe["cases"]}
    accumulated = {a["function"]: a["step"] for a in probe["accumulated"]}
    assert accumulated == {"chunk": "period"}
    assert cases | set(accumulated) == set(manifest["functions"]), "every function has a known answer"
    # zeros by design: the paper flow's kernel reports no tracking terms and no stable-flow outputs
    by_design = {("null_paper", k) for k in ("track_a", "track_b", "basis_free", "flow", "flow_dot", "rate_bound")}
    for case in probe["cases"]:
        names = [e["name"] for e in manifest["functions"][case["function"]]["outputs"]]
        for name, values in zip(names, case["outputs"], strict=True):
            assert np.all(np.isfinite(values))
            if (case["function"], name) not in by_design:
                assert np.any(np.asarray(values) != 0), f"{case['function']} {name} is all zero at the probe point"
    # the wall is 1 mm into the tool (force on), and chunk starts in free flight
    force = next(c for c in probe["cases"] if c["function"] == "contact_force")["outputs"][0]
    assert np.linalg.norm(force) > 100
    offset = sum(size for field, size in _fields_before(manifest["layouts"]["theta"], "null_flow"))
    assert {c["inputs"][4][offset] for c in probe["cases"] if c["function"] == "control"} == {0.0, 1.0}, "both flows"
    size = (built.directory / MANIFEST_NAME).stat().st_size
    assert size < 200_000, f"manifest of {size} bytes"


def test_a_manifest_of_the_old_schema_or_with_a_function_unprobed_is_corrupt(built, tmp_path):
    import shutil

    d = tmp_path / built.directory.name
    shutil.copytree(built.directory, d)
    original = json.loads((d / MANIFEST_NAME).read_text())
    damages = {
        "schema 1": (lambda m: m.update(schema=1), r"schema is 1, not 2"),
        "no schema (an old build)": (lambda m: m.pop("schema"), r"schema is missing"),
        "old probe": (lambda m: m.update(probe={"function": "fk", "inputs": [[0.1]], "outputs": [[0.2]]}), r"probe is not"),
        "function unprobed": (lambda m: m["probe"].update(cases=[c for c in m["probe"]["cases"] if c["function"] != "rk4_step"]),
                              r"probe has no known answer for rk4_step"),
        "wrong size": (lambda m: m["probe"]["cases"][0]["outputs"][0].append(1.0), r"do not have the sizes of fk's outputs"),
        "not finite": (lambda m: m["probe"]["cases"][0]["outputs"][0].__setitem__(0, float("nan")), r"finite numbers"),
        "chunk unprobed": (lambda m: m["probe"].update(accumulated=[]), r"probe has no known answer for chunk"),
    }
    for what, (damage, message) in damages.items():
        manifest = json.loads(json.dumps(original))
        damage(manifest)
        (d / MANIFEST_NAME).write_text(json.dumps(manifest))
        with pytest.raises(CorruptBuild, match="has the wrong shape: .*" + message):
            verify_build(d, manifest["hash"])
        assert what


def test_a_wrong_known_answer_fails_the_load_check(built, tmp_path):
    """The check compares, not just runs: one expected value moved by 1e-6 of itself is refused."""
    import shutil

    from nullimpact.build.library import Library, LibraryError

    d = tmp_path / built.directory.name
    shutil.copytree(built.directory, d)
    manifest = json.loads((d / MANIFEST_NAME).read_text())
    case = next(c for c in manifest["probe"]["cases"] if c["function"] == "period")
    case["outputs"][0][1] *= 1 + 1e-6
    with pytest.raises(LibraryError, match=r"computes period x_next = .* \(entry 1\) at the probe point, expected"):
        Library(d, manifest)
    manifest = json.loads((d / MANIFEST_NAME).read_text())
    manifest["probe"]["accumulated"][0]["inputs"][0][0] += 0.0  # unchanged: passes
    Library(d, manifest)
