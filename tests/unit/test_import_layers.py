"""Imports run one way: no module imports a module of a higher layer (docs/design.md, "Layers").

Read from the source (every `import` statement, function-level ones included), not from a
running process, so a lazy import that runs back up a layer is caught too.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

LAYERS: tuple[tuple[str, ...], ...] = (
    ("nullimpact.errors", "nullimpact.paths", "nullimpact.vocab"),
    ("nullimpact.build",),
    ("nullimpact.description", "nullimpact.budget"),
    ("nullimpact.symbolic",),
    ("nullimpact.model", "nullimpact.loader", "nullimpact.verdict", "nullimpact.plants", "nullimpact.oracle"),
    ("nullimpact.experiment", "nullimpact.export"),
    ("nullimpact.reports",),
    ("nullimpact.studies", "nullimpact.sweeps"),
    ("nullimpact.bench", "nullimpact.commands"),
)
"""Lowest first. A module may import its own layer and those below it."""

KNOWN_BACK_EDGES = {
    # A user's URDF without a split gets one measured on its Jacobian, which takes CasADi; the
    # description asks for it only then, lazily (docs/design.md, "What is still crossed").
    ("nullimpact.description.builtin", "nullimpact.symbolic.models.task_split"),
}


def module_name(path: Path) -> str:
    rel = path.relative_to(ROOT)
    parts = list(rel.with_suffix("").parts)
    base = ["nullimpact", "symbolic"] if parts[0] == "symbolic" else ["nullimpact"]
    parts = base + parts[1:]
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def layer_of(module: str) -> int | None:
    best = None
    for rank, prefixes in enumerate(LAYERS):
        for p in prefixes:
            if (module == p or module.startswith(p + ".")) and (best is None or len(p) > best[1]):
                best = (rank, len(p))
    return None if best is None else best[0]


def imports_of(path: Path, name: str) -> set[str]:
    tree = ast.parse(path.read_text())
    found: set[str] = set()
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")
                base = ".".join(parts[: len(parts) - node.level + 1] + ([base] if base else []))
            found.add(base)
            found.update(f"{base}.{a.name}" for a in node.names)  # `from pkg import module`
    return {m for m in found if m.startswith("nullimpact")}


def _known(name: str, target: str) -> bool:
    return any(name == a and (target == b or target.startswith(b + ".")) for a, b in KNOWN_BACK_EDGES)


def back_edges() -> list[tuple[str, str]]:
    edges = []
    for folder in ("runtime", "symbolic"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            name = module_name(path)
            if name == "nullimpact":
                continue  # the curated front door imports from everywhere, lazily
            own = layer_of(name)
            assert own is not None, f"{name} belongs to no layer: add it to LAYERS"
            for target in imports_of(path, name):
                rank = layer_of(target)
                if rank is not None and rank > own and not _known(name, target):
                    edges.append((name, target))
    return edges


def test_no_module_imports_a_higher_layer():
    assert back_edges() == []


def test_the_checker_sees_a_back_edge(tmp_path):
    """The check can fail: a lazy import from the build contract up into the runtime is found."""
    probe = tmp_path / "probe.py"
    probe.write_text("def f():\n    from nullimpact.model import Model\n    from . import key\n")
    found = imports_of(probe, "nullimpact.build.probe")
    assert {"nullimpact.model", "nullimpact.build.key"} <= found
    assert (layer_of("nullimpact.build.probe"), layer_of("nullimpact.model")) == (1, 4)
    assert not _known("nullimpact.build.probe", "nullimpact.model")
