"""Load a finished sweep or study back into Python: `load_study(DIR)`.

Returns the runs table as a pandas DataFrame (typed columns, one row per
(sample, strategy)) and the study's metadata: the sweep, the sweep file, the seed,
the code version and the build keys. pandas is an optional extra
(`pip install 'nullimpact[data]'`); it is imported only here.
"""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any, NamedTuple

from nullimpact.errors import NullimpactError
from nullimpact.paths import read_regular_bytes
from nullimpact.reports.schema import INTEGER_COLUMNS, METADATA_KEY, SCHEMA_VERSION, TEXT_COLUMNS


class StudyLoadError(NullimpactError):
    """A directory that holds no runs table, a damaged table or metadata file, or another schema version."""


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


def _damaged(path: Path, exc: BaseException) -> StudyLoadError:
    """One line for a file that exists but cannot be read as what it should be."""
    detail = str(exc).strip().splitlines()[0][:200] if str(exc).strip() else type(exc).__name__
    return StudyLoadError(f"cannot read {path}: {detail} (damaged or not written by nullimpact; rerun the sweep "
                          "with --resume to rewrite it)")


def _json_object(text: str | bytes, path: Path) -> dict[str, Any]:
    try:
        data = json.loads(text)
    except (ValueError, UnicodeDecodeError) as exc:
        raise _damaged(path, exc) from None
    if not isinstance(data, dict):
        raise StudyLoadError(f"cannot read {path}: expected a JSON object, found {type(data).__name__}")
    return data


def _read_parquet(parquet: Path) -> tuple[Any, dict[str, Any]]:
    import pyarrow.parquet as pq

    try:
        import pyarrow as pa

        table = pq.read_table(pa.BufferReader(read_regular_bytes(parquet, "runs table")))
        raw = (table.schema.metadata or {}).get(METADATA_KEY)
        metadata = _json_object(raw, parquet) if raw else {}
        return table.to_pandas(), metadata
    except StudyLoadError:
        raise
    except Exception as exc:  # pyarrow's errors on a damaged file are of many kinds (ArrowInvalid, OSError, …)
        raise _damaged(parquet, exc) from None


def _read_csv(pd: Any, csv: Path, meta_path: Path) -> tuple[Any, dict[str, Any]]:
    metadata: dict[str, Any] = {}
    if meta_path.exists():
        try:
            text = read_regular_bytes(meta_path, "study metadata")
        except (OSError, ValueError) as exc:
            raise _damaged(meta_path, exc) from None
        metadata = _json_object(text, meta_path)
    dtypes = {c: "int64" for c in INTEGER_COLUMNS} | {c: str for c in TEXT_COLUMNS}  # as Parquet's
    try:
        data = read_regular_bytes(csv, "runs table")
        columns = pd.read_csv(io.BytesIO(data), nrows=0, encoding="utf-8").columns
        runs = pd.read_csv(io.BytesIO(data), dtype=dtypes, keep_default_na=False, encoding="utf-8",
                           na_values={c: [""] for c in columns if c not in TEXT_COLUMNS})
    except Exception as exc:  # pandas: EmptyDataError, ParserError, UnicodeDecodeError, a bad dtype (ValueError), …
        raise _damaged(csv, exc) from None
    return runs, metadata


def load_study(directory: str | Path) -> Study:
    """The runs (DataFrame) and metadata (dict) of the sweep or study in `directory`.

    Every failure is a StudyLoadError naming the file: a missing or damaged table, damaged
    metadata, or another schema version."""
    pd = _pandas()
    directory = Path(directory)
    parquet, csv = directory / "runs.parquet", directory / "runs.csv"
    if parquet.exists():  # a FIFO or directory of that name is refused by the reader, not skipped
        runs, metadata = _read_parquet(parquet)
        table_path = parquet
    elif csv.exists():
        runs, metadata = _read_csv(pd, csv, directory / "runs.meta.json")
        table_path = csv
    else:
        raise StudyLoadError(f"{directory} holds no runs.parquet or runs.csv (is it a sweep's --out?)")
    _check_version(metadata.get("schema_version"), table_path if table_path == parquet else directory / "runs.meta.json")
    if "schema_version" in runs and len(runs):
        try:
            version: Any = int(runs["schema_version"].iloc[0])
        except (TypeError, ValueError, OverflowError):
            version = runs["schema_version"].iloc[0]
        _check_version(version, table_path)
    return Study(runs, metadata)
