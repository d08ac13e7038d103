"""The memory budget: a run or a sweep whose estimate exceeds it is refused before anything is allocated.

Sizes valid in type can be absurd in scale (`run --duration 1e9` would need petabytes of logs).
The estimate is checked against `NULLIMPACT_MAX_MEMORY` (GB, default 2), which the commands'
`--max-memory GB` option sets, so pool workers inherit the same budget.
"""

from __future__ import annotations

import os

from nullimpact.description import validation as v
from nullimpact.errors import ConfigError

ENV = "NULLIMPACT_MAX_MEMORY"
DEFAULT_GB = 2.0
MAX_GB = 1e6  # a petabyte: beyond any machine, so a typo (1e300) is still refused

SWEEP_RUN_BYTES = 8 * 1024
"""Memory per (sample, strategy) run of a sweep: its planned scenario (~3.1 KB measured with
tracemalloc on the unknown-wall study), its result row and its share of the final table."""


def check_gb(value: object, source: str) -> float:
    """A budget in GB, as given to --max-memory or in NULLIMPACT_MAX_MEMORY."""
    return v.number(value, source, "memory budget", gt=0, le=MAX_GB, unit="GB")


def set_budget(gb: float) -> None:
    """Use `gb` for this process and the workers it starts."""
    os.environ[ENV] = repr(check_gb(gb, "option --max-memory"))


def budget_bytes() -> float:
    raw = os.environ.get(ENV)
    if not raw:
        return DEFAULT_GB * 1e9
    try:
        gb = float(raw)
    except ValueError:
        raise ConfigError(f"{ENV} = {v.show(raw)}: expected a number of GB") from None
    return check_gb(gb, ENV) * 1e9


def _size(nbytes: float) -> str:
    for unit, scale in (("PB", 1e15), ("TB", 1e12), ("GB", 1e9), ("MB", 1e6)):
        if nbytes >= scale:
            return f"{nbytes / scale:.3g} {unit}"
    return f"{nbytes / 1e3:.3g} kB"


def check_memory(nbytes: float, what: str) -> None:
    """Refuse `what` (a phrase: "run --duration ... needs") if it needs more than the budget."""
    limit = budget_bytes()
    if nbytes > limit:
        raise ConfigError(
            f"{what} about {_size(nbytes)}, over the memory budget of {_size(limit)}; "
            f"raise it with --max-memory GB (or {ENV}) if the machine has the memory"
        )
