"""What a sweep is, recorded in its output directory so `--resume` can check it.

`DIR/sweep.json` holds everything that decides the planned runs: the name, the
sampling plan (sampler, sample count, seed), the strategies, the swept
parameters and the cases, the base scenario, the robot and the code version. A resume whose
sweep differs in any of them is refused with the fields that differ, so chunks of
two sweeps are never merged. The chunk size is not part of it: it groups the same
runs differently.
"""

from __future__ import annotations

import json
from dataclasses import asdict
from importlib import metadata
from pathlib import Path
from typing import Any

from nullimpact.errors import NullimpactError
from nullimpact.paths import read_regular_bytes
from nullimpact.reports.outputs import write_json
from nullimpact.sweeps.spec import SweepSpec

IDENTITY_FILE = "sweep.json"


class SweepMismatch(NullimpactError):
    """`--resume` into a directory that holds another sweep's results."""


def code_version() -> str:
    try:
        return metadata.version("nullimpact")
    except metadata.PackageNotFoundError:
        return "unknown"


def sweep_identity(spec: SweepSpec, n_samples: int) -> dict[str, Any]:
    """The fields that decide a sweep's runs (JSON-ready)."""
    base = spec.base.to_dict()
    robot = base.pop("robot")
    cases = {"cases": [[c.label, dict(c.values)] for c in spec.cases]} if spec.cases else {}  # none: as before
    return canonical({
        "name": spec.name,
        "sampling": spec.sampling,
        "samples": n_samples,
        "seed": None if spec.sampling == "grid" else spec.seed,  # a grid draws nothing
        "strategies": list(spec.strategies),
        "null_flows": list(spec.flows),
        "parameters": [{k: (list(x) if isinstance(x, tuple) else x) for k, x in asdict(d).items()}
                       for d in spec.dimensions],
        "base": base,
        "robot": robot,
        "code_version": code_version(),
        **cases,
    })


def canonical(value: Any) -> Any:
    """`value` as JSON reads it back: tuples become lists, keys strings, so an identity made in
    this process compares equal to the same identity read from sweep.json."""
    return json.loads(json.dumps(value))


def _differences(old: Any, new: Any, path: str = "") -> list[str]:
    """Key paths where two JSON values differ, with both values when they are short."""
    if isinstance(old, dict) and isinstance(new, dict):
        out = []
        for key in sorted(set(old) | set(new), key=str):
            sub = f"{path}.{key}" if path else str(key)
            if key not in old or key not in new:
                out.append(f"{sub} {'only in the new sweep' if key in new else 'only in the old one'}")
            else:
                out += _differences(old[key], new[key], sub)
        return out
    if isinstance(old, list) and isinstance(new, list) and len(old) == len(new) and old != new:
        return [d for i, (a, b) in enumerate(zip(old, new, strict=False)) for d in _differences(a, b, f"{path}[{i}]")]
    if old == new:
        return []
    shown = f"{json.dumps(old)} -> {json.dumps(new)}"
    return [f"{path}: {shown}" if len(shown) <= 80 else f"{path} differs"]


def record_identity(out: Path, identity: dict[str, Any]) -> None:
    write_json(Path(out) / IDENTITY_FILE, identity)


def check_identity(out: Path, identity: dict[str, Any]) -> None:
    """Refuse to resume `out` unless it was started by the same sweep."""
    path = Path(out) / IDENTITY_FILE
    try:
        old = json.loads(read_regular_bytes(path, "sweep identity"))
    except FileNotFoundError:
        raise SweepMismatch(
            f"cannot resume {out}: it holds chunks but no {IDENTITY_FILE} (written by an older version), "
            "so they cannot be checked against this sweep; choose another --out"
        ) from None
    except (OSError, ValueError) as exc:
        raise SweepMismatch(f"cannot resume {out}: {path} is unreadable ({exc}); choose another --out") from None
    diffs = _differences(canonical(old), canonical(identity))
    if diffs:
        shown = "; ".join(diffs[:6]) + (f"; … {len(diffs) - 6} more" if len(diffs) > 6 else "")
        raise SweepMismatch(
            f"cannot resume {out}: it holds another sweep ({shown}); "
            "rerun with the original sweep, or choose another --out"
        )
