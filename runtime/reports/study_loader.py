"""Load a finished sweep or study back into Python: `load_study(DIR)`.

Returns the runs table as a pandas DataFrame (typed columns, one row per
(sample, strategy)) and the study's metadata: the sweep, the sweep file, the seed,
the code version and the build keys. pandas is an optional extra
(`pip install 'nullimpact[data]'`); it is imported only here.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, NamedTuple

from nullimpact.errors import NullimpactError
from nullimpact.reports.schema import INTEGER_COLUMNS, METADATA_KEY, SCHEMA_VERSION, TEXT_COLUMNS


class StudyLoadError(NullimpactError):
    """A directory that holds no runs table, or one of an unknown schema version."""


class Study(NamedTuple):
    runs: Any  # pandas.DataFrame
    metadata: dict[str, Any]


def _pandas():
    try:
        import pandas as pd
    except ImportError:
        raise StudyLoadError(
            "load_study needs pandas: pip install 'nullimpact[data]' (or pip install pandas)"
        ) from None
    return pd


def _check_version(version: Any, where: Path) -> None:
    if version != SCHEMA_VERSION:
        raise StudyLoadError(
            f"{where} has schema_version {version!r}; this nullimpact reads version {SCHEMA_VERSION} "
            "(docs/output-schema.md); load it with the version that wrote it"
        )


def load_study(directory: str | Path) -> Study:
    """The runs (DataFrame) and metadata (dict) of the sweep or study in `directory`."""
    pd = _pandas()
    directory = Path(directory)
    parquet, csv = directory / "runs.parquet", directory / "runs.csv"
    if parquet.is_file():
        import pyarrow.parquet as pq

        try:
            table = pq.read_table(parquet)
        except (OSError, ValueError) as exc:  # pyarrow's errors derive from these
            raise StudyLoadError(f"cannot read {parquet}: {exc}") from None
        raw = (table.schema.metadata or {}).get(METADATA_KEY)
        metadata = json.loads(raw) if raw else {}
        runs = table.to_pandas()
    elif csv.is_file():
        meta_path = directory / "runs.meta.json"
        metadata = json.loads(meta_path.read_text()) if meta_path.is_file() else {}
        dtypes = {c: "int64" for c in INTEGER_COLUMNS} | {c: str for c in TEXT_COLUMNS}  # as Parquet's
        runs = pd.read_csv(csv, dtype=dtypes, keep_default_na=False, na_values={
            c: [""] for c in pd.read_csv(csv, nrows=0).columns if c not in TEXT_COLUMNS})
    else:
        raise StudyLoadError(f"{directory} holds no runs.parquet or runs.csv (is it a sweep's --out?)")
    _check_version(metadata.get("schema_version"), directory)
    if "schema_version" in runs and len(runs):
        _check_version(int(runs["schema_version"].iloc[0]), directory)
    return Study(runs, metadata)
