"""The manifest of a build and its checks: what the runtime trusts about a library.

A build lives in `<root>/<prefix>/` with `<prefix>.c`, `<prefix>.h`, `lib<prefix>.so` and
`manifest.json`; `prefix = "ni_" + hash[:16]`, the hash being the build key's
(`nullimpact.build.key`). The manifest is written last, so its presence (with a matching
library checksum) marks a complete build.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

from nullimpact.errors import NullimpactError

MANIFEST_NAME = "manifest.json"


class CorruptBuild(NullimpactError):
    """A build directory is incomplete, tampered with or from other inputs."""


class MissingBuild(CorruptBuild):
    """No build at all where one was looked for (nothing to warn about: just build it)."""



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
    return isinstance(x, list) and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in x)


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
        ("probe", isinstance(m.get("probe"), dict) and isinstance(m["probe"].get("function"), str)
         and isinstance(m["probe"].get("inputs"), list) and all(_is_numbers(x) for x in m["probe"]["inputs"])
         and isinstance(m["probe"].get("outputs"), list) and all(_is_numbers(x) for x in m["probe"]["outputs"]),
         "a table {function, inputs, outputs} with lists of numbers"),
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
    return None


def verify_build(directory: Path, expected_hash: str | None = None) -> dict[str, Any]:
    """Return the manifest of a complete, untampered build, or raise CorruptBuild."""
    path = directory / MANIFEST_NAME
    try:
        manifest = json.loads(path.read_text())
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
