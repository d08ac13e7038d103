"""Make gcc's time linear in the size of the large generated kernels.

CasADi writes an SX function as one basic block over thousands of scalar locals. gcc's
register allocation on such a block grows about as its square whatever -O level is asked:
the 28,767-instruction `null_stable_direction` kernel of a planar 8-link arm takes 17-22 s
at -O1..-O3. Held in one local array instead, and compiled with the tree passes that turn the
array back into scalars switched off, the same kernel compiles in 5 s and runs 7% slower
(measured in one run: 6.5 → 7.0 µs per call). The arithmetic is untouched: the same
operations in the same order, and -std=c99 keeps floating-point contraction off at every
level, so the results are bit-identical.

Only kernels off the hot path of the paper scenario are rewritten: those named by the caller
(the `stable-exact` flow's, `stable_kernels`) and any above LARGE_KERNEL_LINES, which occur only for
large arms, where gcc's time would otherwise dominate the build.
"""

from __future__ import annotations

import re
from collections.abc import Iterable

LARGE_KERNEL_LINES = 20_000
"""A kernel with more C lines (one per SX instruction) is rewritten whatever its name."""

PRAGMA_OPEN = """#if defined(__GNUC__) && !defined(__clang__) && defined(__OPTIMIZE__)
#pragma GCC push_options
#pragma GCC optimize ("O1", "no-tree-sra", "no-tree-fre", "no-tree-dominator-opts")
#endif
"""
PRAGMA_CLOSE = """#if defined(__GNUC__) && !defined(__clang__) && defined(__OPTIMIZE__)
#pragma GCC pop_options
#endif
"""

_FUNCTION = re.compile(r"/\* (?P<name>[A-Za-z0-9_]+):\([^\n]*\*/\nstatic int casadi_f\d+\([^\n]*\{\n.*?\n\}\n", re.S)
_DECLARATION = re.compile(r"^  casadi_real a\d+(?:, a\d+)*;\n", re.M)
_LOCAL = re.compile(r"\ba(\d+)\b")


def _to_array(body: str) -> str | None:
    """The function with its scalar locals a0..aN as one array a[N+1] (None: it has none)."""
    declared = _DECLARATION.findall(body)
    if not declared:
        return None
    count = 1 + max(int(i) for line in declared for i in _LOCAL.findall(line))
    body = _DECLARATION.sub("", body)
    open_brace = body.index("{\n") + 2
    body = body[:open_brace] + f"  casadi_real a[{count}];\n" + body[open_brace:]
    return body[:open_brace] + _LOCAL.sub(lambda m: f"a[{int(m.group(1))}]", body[open_brace:])


def cheapen_large_kernels(c_source: str, names: Iterable[str]) -> tuple[str, list[str]]:
    """`c_source` with the kernels `names` and every one above LARGE_KERNEL_LINES rewritten as
    described above; returns the new source and the names rewritten."""
    wanted = set(names)
    done: list[str] = []

    def rewrite(match: re.Match) -> str:
        text = match.group(0)
        if match.group("name") not in wanted and text.count("\n") <= LARGE_KERNEL_LINES:
            return text
        body = _to_array(text)
        if body is None:
            return text
        done.append(match.group("name"))
        return PRAGMA_OPEN + body + PRAGMA_CLOSE

    return _FUNCTION.sub(rewrite, c_source), done
