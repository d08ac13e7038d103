"""The manifest of a build and its checks: what the runtime trusts about a library.

A build lives in `<root>/<prefix>/` with `<prefix>.c`, `<prefix>.h`, `lib<prefix>.so` and
`manifest.json`; `prefix = "ni_" + hash[:16]`, the hash being the build key's
(`nullimpact.build.key`). The manifest is written last, so its presence (with a matching
library checksum) marks a complete build.
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path
from typing import Any

from nullimpact.errors import NullimpactError
from nullimpact.paths import read_regular_bytes

MANIFEST_NAME = "manifest.json"

MANIFEST_SCHEMA = 2
"""The manifest's format (`schema`). 2: the probe holds a known answer for every function. A manifest
of another schema (1 had none and one probed function) is a corrupt build, rebuilt, never misread."""


class CorruptBuild(NullimpactError):
    """A build directory is incomplete, tampered with or from other inputs."""


class MissingBuild(CorruptBuild):
    """No build at all where one was looked for (nothing to warn about: just build it)."""



MAX_MANIFEST_BYTES = 64 * 2**20
"""A manifest is a few hundred KiB of JSON (the probe cases); anything past 64 MiB is not one."""


def prefix_for(digest: str) -> str:
    """C symbol prefix and directory name of a build."""
    return "ni_" + digest[:16]


def file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _is_int(x: Any, low: int = 0) -> bool:
    return isinstance(x, int) and not isinstance(x, bool) and x >= low


def _is_hex(x: Any) -> bool:
    return isinstance(x, str) and len(x) == 64 and all(c in "0123456789abcdef" for c in x)


def _is_numbers(x: Any) -> bool:
    return isinstance(x, list) and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in x)


def _io_problem(entries: Any) -> str | None:
    if not isinstance(entries, list):
        return "is not a list"
    for i, e in enumerate(entries):
        ok = (isinstance(e, dict) and isinstance(e.get("name"), str) and isinstance(e.get("shape"), list)
              and len(e["shape"]) == 2 and all(_is_int(d) for d in e["shape"]) and _is_int(e.get("nnz")))
        if not ok:
            return f"[{i}] is not {{name, shape = [rows, cols], nnz}}"
    return None


def manifest_problem(m: Any) -> str | None:
    """What is wrong with the shape of a manifest (None when it has the shape the runtime reads).

    The checksum only proves the library matches the manifest; this proves the manifest is one
    the loader can use, so a valid-JSON manifest of the wrong shape is a corrupt build, rebuilt.
    """
    if not isinstance(m, dict):
        return "is not a JSON object"
    if m.get("schema") != MANIFEST_SCHEMA:
        return f"schema is {'missing' if 'schema' not in m else repr(m['schema'])}, not {MANIFEST_SCHEMA} (a build of another version)"
    if not _is_hex(m.get("hash")):
        return "hash is not a 64-digit hex string"
    prefix = prefix_for(m["hash"])
    checks = [
        ("prefix", m.get("prefix") == prefix, f"the string {prefix!r}"),
        ("library", m.get("library") == f"lib{prefix}.so", f"the file name 'lib{prefix}.so'"),
        ("library_size", _is_int(m.get("library_size"), 1), "a positive integer"),
        ("library_sha256", _is_hex(m.get("library_sha256")), "a 64-digit hex string"),
        ("key", isinstance(m.get("key"), dict), "a table"),
        ("robot", isinstance(m.get("robot"), dict), "a table"),
        ("n", _is_int(m.get("n"), 1), "a positive integer"),
        ("substeps", _is_int(m.get("substeps"), 1), "a positive integer"),
        ("chunk", _is_int(m.get("chunk"), 1), "a positive integer"),
        ("abi", isinstance(m.get("abi"), dict) and all(_is_int(m["abi"].get(k), 1) for k in ("int_size", "real_size")),
         "a table with integer int_size and real_size"),
        ("layouts", isinstance(m.get("layouts"), dict) and all(
            isinstance(m["layouts"].get(k), list) and all(
                isinstance(e, list) and len(e) == 2 and isinstance(e[0], str) and _is_int(e[1], 1)
                for e in m["layouts"][k])
            for k in ("theta", "memory", "substep", "control")),
         "a table of theta, memory, substep and control layouts ([[name, size], ...])"),
        ("functions", isinstance(m.get("functions"), dict) and len(m["functions"]) > 0, "a non-empty table"),
        ("probe", isinstance(m.get("probe"), dict) and isinstance(m["probe"].get("cases"), list)
         and isinstance(m["probe"].get("accumulated"), list),
         "a table {cases, accumulated} of lists"),
    ]
    for key, ok, expected in checks:
        if not ok:
            return f"{key} is {'missing' if key not in m else 'not ' + expected}"
    for name, info in m["functions"].items():
        if not isinstance(info, dict) or not isinstance(info.get("symbol"), str) or not info["symbol"].startswith(prefix):
            return f"functions.{name} has no symbol starting with {prefix!r}"
        for side in ("inputs", "outputs"):
            problem = _io_problem(info.get(side))
            if problem:
                return f"functions.{name}.{side} {problem}"
    return _probe_problem(m["probe"], m["functions"])


def _sizes(info: dict[str, Any], side: str) -> list[int]:
    return [e["shape"][0] * e["shape"][1] for e in info[side]]


def _probe_problem(probe: dict[str, Any], functions: dict[str, Any]) -> str | None:
    """What is wrong with the probe: every function needs a known answer (a case) or an accumulated
    check, and each case's values must have the sizes of its function's inputs and outputs."""
    covered = set()
    for i, case in enumerate(probe["cases"]):
        where = f"probe.cases[{i}]"
        if not isinstance(case, dict) or case.get("function") not in functions:
            return f"{where} names no function of the manifest"
        info = functions[case["function"]]
        for side in ("inputs", "outputs"):
            values = case.get(side)
            if not isinstance(values, list) or not all(_is_numbers(v) for v in values):
                return f"{where}.{side} is not a list of lists of finite numbers"
            if [len(v) for v in values] != _sizes(info, side):
                return f"{where}.{side} do not have the sizes of {case['function']}'s {side}"
        covered.add(case["function"])
    for i, acc in enumerate(probe["accumulated"]):
        where = f"probe.accumulated[{i}]"
        if not isinstance(acc, dict) or acc.get("function") not in functions or acc.get("step") not in functions:
            return f"{where} names no function and step of the manifest"
        info, step = functions[acc["function"]], functions[acc["step"]]
        values, carry = acc.get("inputs"), acc.get("carry")
        if not isinstance(values, list) or not all(_is_numbers(v) for v in values) or [len(v) for v in values] != _sizes(info, "inputs"):
            return f"{where}.inputs do not have the sizes of {acc['function']}'s inputs"
        n_in, n_out = len(step["inputs"]), len(step["outputs"])
        if (len(info["inputs"]) != n_in or len(info["outputs"]) != n_out or not isinstance(carry, list)
                or not all(isinstance(c, list) and len(c) == 2 and _is_int(c[0]) and _is_int(c[1])
                           and c[0] < n_out and c[1] < n_in for c in carry)):
            return f"{where} is not {{function, step, carry = [[output, input], ...], inputs}} of matching functions"
        for a, b in zip(info["outputs"], step["outputs"], strict=False):
            rows, cols = a["shape"]
            if rows != b["shape"][0] or b["shape"][1] == 0 or cols % b["shape"][1] != 0:
                return f"{where}: {acc['function']} output {a['name']!r} is no stack of {acc['step']}'s"
        covered.add(acc["function"])
    missing = sorted(set(functions) - covered)
    if missing:
        return f"probe has no known answer for {', '.join(missing[:5])}"
    return None


def verify_build(directory: Path, expected_hash: str | None = None) -> dict[str, Any]:
    """Return the manifest of a complete, untampered build, or raise CorruptBuild."""
    path = directory / MANIFEST_NAME
    try:
        manifest = json.loads(read_regular_bytes(path, "build manifest", MAX_MANIFEST_BYTES))
    except FileNotFoundError:
        raise MissingBuild(f"{path} is missing (no complete build here)") from None
    except (OSError, ValueError, RecursionError) as exc:
        raise CorruptBuild(f"{path} is unreadable or not JSON: {exc}") from None
    problem = manifest_problem(manifest)
    if problem:
        raise CorruptBuild(f"{path} has the wrong shape: {problem}")
    digest, library = manifest["hash"], manifest["library"]
    size, sha = manifest["library_size"], manifest["library_sha256"]
    if expected_hash is not None and digest != expected_hash:
        raise CorruptBuild(
            f"{path} is from other inputs (hash {digest[:16]}…, expected {expected_hash[:16]}…): "
            "stale build"
        )
    lib = directory / library
    if not lib.is_file():
        raise CorruptBuild(f"library {lib} is missing")
    actual_size = lib.stat().st_size
    if actual_size != size:
        raise CorruptBuild(f"library {lib} has {actual_size} bytes, manifest says {size} (truncated?)")
    if file_sha256(lib) != sha:
        raise CorruptBuild(f"library {lib} does not match its manifest checksum (corrupt)")
    return manifest
