"""The versioned layout of what a study leaves behind: the runs table and summary.json.

`SCHEMA_VERSION` is written into every summary.json, every row of the runs table
(a column) and the Parquet metadata. It changes when a key or column is added,
removed or renamed, or changes type, unit or meaning; the JSON Schema files in
`runtime/reports/schemas/` (shipped with the package) describe the current version.
"""

from __future__ import annotations

import json
from importlib import resources
from typing import Any

SCHEMA_VERSION = 3
# 2: spatial runs (beta_deg, robot, torque_ratio, status joint_limit); the runs table gained `null_flow`
# 3: summary.json gained time_to_contact_s and mean_approach_speed, the runs table time_to_contact,
#    mean_approach_speed, path_speed_max, path_speed_at_contact and simulated_s (the safety study); status velocity_limit

INTEGER_COLUMNS = ("sample", "n_episodes", "schema_version")
TEXT_COLUMNS = ("strategy", "null_flow", "run_hash", "status", "message")
"""Typed columns of the runs table; every other fixed column is float64, and a swept
`param:<path>` column is int64, float64 or text after its values."""

METADATA_KEY = b"nullimpact"
"""Parquet key-value metadata: JSON with the sweep, seed, code version and build keys."""


def column_type(name: str, values: list[Any]) -> str:
    """'int64', 'float64' or 'string' for a column of the runs table."""
    if name in INTEGER_COLUMNS:
        return "int64"
    if name in TEXT_COLUMNS:
        return "string"
    if name.startswith("param:"):
        present = [x for x in values if x is not None]
        if present and all(isinstance(x, int) and not isinstance(x, bool) for x in present):
            return "int64"
        if all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in present):
            return "float64"
        return "string"
    return "float64"


def json_schema(name: str) -> dict[str, Any]:
    """A shipped JSON Schema: 'summary' (summary.json of a run) or 'sweep_row' (one row of the runs table)."""
    text = resources.files("nullimpact.reports").joinpath("schemas", f"{name}.schema.json").read_text(encoding="utf-8")
    return json.loads(text)
