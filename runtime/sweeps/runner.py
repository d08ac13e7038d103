"""Run a sweep: local process pool by default, Dask when given a scheduler.

Work goes out in chunks of paired samples (every strategy on the same sample).
Each finished chunk is written atomically to `DIR/chunks/`. A run is known by its
key (sample, strategy) and its run hash, which covers the sample index as well as
the scenario: two samples that draw the same scenario are still two runs.
`DIR/sweep.json` records the sweep's identity; `--resume` refuses a directory of
another sweep and skips the runs whose key and hash are already in a chunk. At the
end the chunks are merged, sorted by (sample, strategy), into the runs table; a
table with a duplicate or unplanned key is never written.
"""

from __future__ import annotations

import csv
import hashlib
import io
import itertools
import json
import math
import os
import threading
import time
import warnings
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from filelock import FileLock, Timeout

from nullimpact.errors import NullimpactError, interrupt_behind
from nullimpact.experiment.run import approach
from nullimpact.paths import NotRegularFile, read_regular_text
from nullimpact.reports.outputs import atomic_write, clean_leftovers, write_json
from nullimpact.reports.schema import METADATA_KEY, SCHEMA_VERSION, TEXT_COLUMNS, column_type
from nullimpact.reports.summary import run_summary
from nullimpact.sweeps.identity import check_identity, record_identity, sweep_identity
from nullimpact.sweeps.pool import ignore_further_interrupts, run_local
from nullimpact.sweeps.spec import SweepSpec, apply_parameters, sample_parameters
from nullimpact.vocab import NullFlow, SafetyMode, Status

if TYPE_CHECKING:
    from nullimpact.description.scenario import Scenario
    from nullimpact.experiment.run import RunResult

@dataclass(frozen=True)
class SweepRow:
    """One run of a sweep, as a row of the runs table (docs/output-schema.md). The field order is
    the table's column order; swept parameters are added as `param:<path>` columns."""

    sample: int
    strategy: str
    null_flow: str
    run_hash: str
    status: str
    message: str
    alpha_deg: float
    wall_angle_deg: float
    wall_distance: float
    wall_stiffness: float
    kappa: float
    kn: float
    n_episodes: int = 0
    first_impact_time: float | None = None
    peak1: float | None = None
    peak2: float | None = None
    peak3: float | None = None
    max_force: float | None = None
    final_force: float | None = None
    impulse1: float | None = None
    impulse2: float | None = None
    predicted_impulse1: float | None = None
    predicted_peak1: float | None = None
    pre_impact_speed: float | None = None
    pre_impact_normal_speed: float | None = None
    index_normal_at_onset: float | None = None
    index_velocity_at_onset: float | None = None
    time_to_contact: float | None = None
    mean_approach_speed: float | None = None
    path_speed_max: float | None = None
    path_speed_at_contact: float | None = None
    simulated_s: float | None = None
    params: Mapping[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """The row as stored in chunks and tables: the columns, then `param:<path>` per parameter."""
        row = {name: getattr(self, name) for name in COLUMNS}
        row.update({f"param:{path}": value for path, value in self.params.items()})
        return row


COLUMNS = tuple(f.name for f in fields(SweepRow) if f.name != "params")
"""Columns of the result table (swept parameters not listed here are added as `param:<path>`)."""



class SweepTableError(NullimpactError):
    """The merged chunks do not form the planned table (a duplicate or unplanned run)."""


def run_hash(sample: int, scenario_digest: str) -> str:
    """A run's identity: its sample index and its scenario (repeated draws stay distinct)."""
    return hashlib.sha256(f"{sample}:{scenario_digest}".encode()).hexdigest()


def plan_runs(spec: SweepSpec) -> list[dict[str, Any]]:
    """Every run of the sweep: sample index, strategy, null flow, scenario (dict) and its run hash."""
    base = spec.base.to_dict()
    runs = []
    for i, params in enumerate(sample_parameters(spec)):
        for strategy, flow in itertools.product(spec.strategies, spec.flows):
            pairing = {"strategy": strategy, "gains.null_flow": flow}
            sc = apply_parameters(base, {**params, **pairing}, source=f"{spec.name} sample {i}")
            runs.append({"sample": i, "strategy": strategy, "null_flow": flow, "params": params,
                         "scenario": sc.to_dict(), "run_hash": run_hash(i, sc.digest())})
    return runs


def run_key(r: dict) -> tuple:
    """The runs table's key: (sample, strategy, null flow)."""
    return r["sample"], r["strategy"], r.get("null_flow")


def chunked(runs: list[dict], size: int) -> Iterator[list[dict]]:
    for start in range(0, len(runs), size):
        yield runs[start : start + size]


# ---- worker side ---------------------------------------------------------------

_WORKER: dict[str, Any] = {}


def path_speeds(result: RunResult) -> tuple[float | None, float | None]:
    """The paced path's largest speed ṡ and its speed at the last control sample before the first
    contact (m/s); (None, None) when the path is not paced (`safety.mode = "off"`): its speed is the
    nominal one. At contact: None if the run never touched."""
    if result.scenario.safety.mode != SafetyMode.LIMIT:
        return None, None
    speed = result.raw.z[:, result.model.memory_layout.offsets()["path"][0] + 1]
    if not speed.size:
        return None, None
    reach = approach(result)
    at = None
    if reach is not None:  # the memory after period k is the state the sample at t_ctrl[k] produced
        before = np.flatnonzero(result.raw.t_ctrl <= reach.time_to_contact)
        at = float(speed[before[-1]]) if before.size else 0.0
    return float(speed.max()), at


def _row(run: dict, sc: Scenario, summary: dict | None, status: str, message: str,
         paced: tuple[float | None, float | None] = (None, None)) -> dict[str, Any]:
    n = [sc.wall.normal[0], sc.wall.normal[1]]
    start = sc.trajectory.start
    eps = summary["episodes"] if summary else []
    e1 = eps[0] if eps else {}
    return SweepRow(
        sample=run["sample"], strategy=run["strategy"], null_flow=run["null_flow"], run_hash=run["run_hash"],
        status=status, message=message,
        alpha_deg=sc.trajectory.alpha_deg,
        wall_angle_deg=math.degrees(math.atan2(n[1], n[0])),
        wall_distance=sum((a - b) * c for a, b, c in zip(start, sc.wall.point, sc.wall.normal, strict=False)),
        wall_stiffness=sc.wall.stiffness, kappa=sc.gains.kappa, kn=sc.gains.kn,
        n_episodes=len(eps),
        first_impact_time=summary.get("first_impact_time") if summary else None,
        peak1=e1.get("peak_force"), peak2=eps[1]["peak_force"] if len(eps) > 1 else None,
        peak3=eps[2]["peak_force"] if len(eps) > 2 else None,
        max_force=summary.get("max_force") if summary else None,
        final_force=summary.get("final_force") if summary else None,
        impulse1=e1.get("impulse"), impulse2=eps[1]["impulse"] if len(eps) > 1 else None,
        predicted_impulse1=e1.get("predicted_impulse"), predicted_peak1=e1.get("predicted_peak"),
        pre_impact_speed=e1.get("pre_impact_speed"), pre_impact_normal_speed=e1.get("pre_impact_normal_speed"),
        index_normal_at_onset=e1.get("index_normal_at_onset"),
        index_velocity_at_onset=e1.get("index_velocity_at_onset"),
        time_to_contact=summary.get("time_to_contact_s") if summary else None,
        mean_approach_speed=summary.get("mean_approach_speed") if summary else None,
        path_speed_max=paced[0], path_speed_at_contact=paced[1],
        simulated_s=summary.get("simulated_s") if summary else None,
        params=run["params"],
    ).to_dict()


def run_chunk(runs: list[dict]) -> list[dict[str, Any]]:
    """Worker entry point: simulate a chunk; a failing run becomes a row, never an exception."""
    from nullimpact.description.scenario import scenario_from_dict
    from nullimpact.experiment.run import model_for, resolve_q0, run_scenario
    from nullimpact.plants import plant_for

    sims = _WORKER.setdefault("simulators", {})
    q0_cache = _WORKER.setdefault("q0", {})
    rows = []
    for run in runs:
        sc = scenario_from_dict(run["scenario"], source=f"run {run['run_hash'][:12]}")
        try:
            model = model_for(sc)
            sim = sims.get((id(model), sc.plant)) or sims.setdefault((id(model), sc.plant), plant_for(model, sc))
            key = (sc.robot, sc.trajectory.start, tuple(sc.initial_index_direction()), sc.q0)
            if key not in q0_cache:  # none / velocity / velocity+force share their start
                q0_cache[key] = resolve_q0(model, sc)
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                res = run_scenario(sc, sim, q0=q0_cache[key])
            summary = run_summary(res)
            notes = "; ".join(str(w.message) for w in caught)
            message = "; ".join(m for m in (summary["message"], notes) if m)
            rows.append(_row(run, sc, summary, summary["status"], message, path_speeds(res)))
        except NullimpactError as exc:
            rows.append(_row(run, sc, None, "failed", str(exc)))
        except Exception as exc:  # noqa: BLE001 - a sweep records every failure and goes on
            rows.append(_row(run, sc, None, "error", f"{type(exc).__name__}: {exc}"))
    return rows


# ---- files -----------------------------------------------------------------------


def _columns(rows: Iterable[dict]) -> list[str]:
    extra = sorted({k for r in rows for k in r if k not in COLUMNS})
    return list(COLUMNS) + extra


def write_rows_csv(path: Path, rows: list[dict]) -> None:
    cols = _columns(rows)

    def write(fh):
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n")
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if r.get(k) is None else (repr(r[k]) if isinstance(r[k], float) else r[k])) for k in cols})
        fh.write(buf.getvalue())

    atomic_write(path, write)


def _parse(value: str) -> Any:
    if value == "":
        return None
    try:
        return int(value)
    except ValueError:
        pass
    try:
        return float(value)
    except ValueError:
        return value


def read_rows_csv(path: Path) -> list[dict[str, Any]]:
    """The rows of a CSV table this sweep wrote (a FIFO or device is refused unread: NotRegularFile)."""
    with io.StringIO(read_regular_text(path, "sweep table"), newline="") as fh:
        rows = [{k: _parse(v) for k, v in r.items()} for r in csv.DictReader(fh)]
    for r in rows:  # text columns stay text: "" is an empty message, "12" a string
        for key in TEXT_COLUMNS:
            if key in r:
                r[key] = "" if r[key] is None else str(r[key])
    return rows


KEY_COLUMNS = ("sample", "strategy", "run_hash", "status")
"""Columns every chunk row must fill: without them a row cannot be matched to its planned run."""


class DamagedChunk(ValueError):
    """A chunk file that is not a table of rows this sweep wrote (cut short, overwritten, a directory)."""


def read_chunk(path: Path) -> list[dict[str, Any]]:
    """The rows of one chunk file, or DamagedChunk saying what is wrong with it.

    Chunks are written atomically, so a damaged one was damaged from outside: every row must
    have every field of the header, its key columns filled and numbers in the numeric columns."""
    try:
        with io.StringIO(read_regular_text(path, "chunk"), newline="") as fh:
            reader = csv.DictReader(fh)
            header = reader.fieldnames
            raw = list(reader)
    except IsADirectoryError:
        raise DamagedChunk("a directory, not a file") from None
    except NotRegularFile as exc:  # a FIFO or device: reading it would block or never end
        raise DamagedChunk(str(exc)) from None
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise DamagedChunk(str(exc).splitlines()[0] if str(exc) else type(exc).__name__) from None
    missing = [c for c in KEY_COLUMNS if c not in (header or ())]
    if missing:
        raise DamagedChunk(f"no {missing[0]} column")
    numeric = set(COLUMNS) - set(TEXT_COLUMNS)
    for line, r in enumerate(raw, start=2):
        if None in r or any(x is None for x in r.values()):
            raise DamagedChunk(f"line {line} has {'more' if None in r else 'fewer'} fields than the header")
        row = {k: _parse(x) for k, x in r.items()}
        if not isinstance(row["sample"], int) or any(row[c] in (None, "") for c in KEY_COLUMNS):
            raise DamagedChunk(f"line {line} lacks its sample, strategy, run hash or status")
        bad = next((c for c in numeric if isinstance(row.get(c), str)), None)
        if bad is not None:
            raise DamagedChunk(f"line {line}: {bad} = {row[bad]!r} is not a number")
    return read_rows_csv(path)


def _set_aside(path: Path) -> Path:
    """Rename a damaged chunk out of the chunk-*.csv pattern, never over an earlier one."""
    for i in itertools.count():
        target = path.with_name(f"{path.name}.damaged" + (f"-{i}" if i else ""))
        if not target.exists():
            os.replace(path, target)
            return target
    raise AssertionError("unreachable")


def existing_rows(out: Path, echo: Callable[[str], object] = print) -> list[dict[str, Any]]:
    """The rows of every chunk in `out`. A damaged chunk is set aside (renamed to
    chunk-N.csv.damaged, kept for inspection) with one line, and its runs count as not done,
    so the resume runs them again: they are deterministic, so nothing is lost."""
    rows: list[dict[str, Any]] = []
    for path in sorted((out / "chunks").glob("chunk-*.csv")):
        try:
            rows += read_chunk(path)
        except DamagedChunk as exc:
            kept = _set_aside(path)
            echo(f"warning: damaged chunk {path} ({exc}); kept as {kept.name}, its runs are run again")
    return rows


def merge_rows(rows: list[dict], runs: list[dict]) -> list[dict]:
    """The chunk rows as the planned table: one row per planned key, in plan order.

    A row whose key is not planned, or whose run hash differs from the plan's, is
    another sweep's and is refused. A key written twice (two processes resuming the
    same directory) holds the same deterministic run; the first copy is kept.
    """
    planned = {run_key(r): r["run_hash"] for r in runs}
    by_key: dict[tuple, dict] = {}
    for row in rows:
        key = run_key(row)
        if planned.get(key) != row["run_hash"]:
            raise SweepTableError(f"a chunk holds a run that is not in this sweep (sample {key[0]}, "
                                  f"strategy {key[1]}, null flow {key[2]}, run hash {str(row['run_hash'])[:12]}…)")
        by_key.setdefault(key, row)
    return [by_key[k] for k in planned if k in by_key]


def check_unique_keys(rows: list[dict]) -> None:
    """The table's key (sample, strategy, null flow) is unique."""
    seen: set[tuple] = set()
    for r in rows:
        key = run_key(r)
        if key in seen:
            raise SweepTableError(f"duplicate run (sample {key[0]}, strategy {key[1]}) of null flow {key[2]} "
                                  "in the runs table")
        seen.add(key)


def _typed_table(rows: list[dict], metadata: dict[str, Any] | None):
    """A pyarrow table with the schema's column types and the metadata under METADATA_KEY."""
    import pyarrow as pa

    data = {c: [r.get(c) for r in rows] for c in _columns(rows)}
    data["schema_version"] = [SCHEMA_VERSION] * len(rows)
    arrays, fields = [], []
    for name, values in data.items():
        kind = column_type(name, values)
        if kind == "string":
            values = [None if x is None else str(x) for x in values]
        typ = pa.string() if kind == "string" else pa.from_numpy_dtype(np.dtype(kind))
        arrays.append(pa.array(values, type=typ))
        fields.append(pa.field(name, typ))
    meta = {METADATA_KEY: json.dumps(metadata or {}, sort_keys=True).encode()}
    return pa.Table.from_arrays(arrays, schema=pa.schema(fields, metadata=meta))


def write_table(out: Path, rows: list[dict], fmt: str = "parquet", metadata: dict[str, Any] | None = None) -> Path:
    """The runs table, typed: runs.parquet (metadata inside) or runs.csv (metadata in
    runs.meta.json); written atomically, the other format's file removed."""
    import pyarrow.parquet as pq

    check_unique_keys(rows)
    out = Path(out)
    if fmt == "csv":
        path = out / "runs.csv"
        write_rows_csv(path, [{**r, "schema_version": SCHEMA_VERSION} for r in rows])
        write_json(out / "runs.meta.json", metadata or {})
        (out / "runs.parquet").unlink(missing_ok=True)
    else:
        path = out / "runs.parquet"
        table = _typed_table(rows, metadata)
        atomic_write(path, lambda fh: pq.write_table(table, fh), mode="wb")
        for name in ("runs.csv", "runs.meta.json"):
            (out / name).unlink(missing_ok=True)
    return path


def build_keys(runs: list[dict]) -> list[str]:
    """The build hashes of the libraries the runs use (one per robot and substep count)."""
    from nullimpact.build.key import BuildOptions, build_key, key_hash
    from nullimpact.model import robot_from_manifest

    seen: dict[str, str] = {}
    for r in runs:
        robot, substeps = r["scenario"]["robot"], r["scenario"]["timing"]["substeps"]
        exact = r["scenario"]["gains"]["null_flow"] == NullFlow.STABLE_EXACT
        k = json.dumps([robot, substeps, exact], sort_keys=True)
        if k not in seen:
            try:
                options = BuildOptions(substeps=substeps, stable_exact=exact)
                seen[k] = key_hash(build_key(robot_from_manifest(robot, "sweep"), options))
            except NullimpactError as exc:  # e.g. the compiler is gone: the table is still worth writing
                seen[k] = f"unknown ({exc})"
    return list(seen.values())


def table_metadata(spec: SweepSpec, identity: dict[str, Any], runs: list[dict]) -> dict[str, Any]:
    """What the runs table says about itself: enough to cite and to rerun the study."""
    return {
        "schema_version": SCHEMA_VERSION,
        "code_version": identity["code_version"],
        "seed": spec.seed,
        "sampling": spec.sampling,
        "sweep": identity,
        "sweep_file": {"path": spec.source, "text": spec.source_text},
        "build_keys": build_keys(runs),
    }


# ---- driver ----------------------------------------------------------------------


def _execute_local(tasks: list[list[dict]], workers: int, on_done: Callable[[list[dict]], None]) -> None:
    run_local(run_chunk, tasks, workers, on_done)


SCHEDULER_TIMEOUT_S = 10.0
"""How long `--scheduler` may take to answer (docs/sweeps-and-studies.md)."""


def _connect_dask(client_class: Any, address: str, timeout: float = SCHEDULER_TIMEOUT_S) -> Any:
    """A Dask client of the scheduler at `address`, or one NullimpactError within `timeout` seconds.

    distributed's own timeout bounds the TCP connect but not the wait for the scheduler's reply, so a
    peer that accepts and never answers would hang the sweep: the client is made in a daemon thread
    and abandoned when the deadline passes (its loop thread is a daemon too, so it never holds the exit)."""
    _check_tls(address)
    result: dict[str, Any] = {}

    def connect() -> None:
        try:
            result["client"] = client_class(address, timeout=f"{timeout:g}s")
        except BaseException as exc:  # reported in the caller's thread (a MemoryError too: see below)
            result["error"] = exc

    thread = threading.Thread(target=connect, name="nullimpact-dask-connect", daemon=True)
    thread.start()
    thread.join(timeout + 2.0)  # distributed's own timeout first, when it applies
    if thread.is_alive():
        raise NullimpactError(f"cannot reach the Dask scheduler at {address}: no answer within {timeout:g} s "
                              "(is it a Dask scheduler, and is its port the scheduler's?)")
    exc = result.get("error")
    if exc is None:
        return result["client"]
    if isinstance(exc, (KeyboardInterrupt, SystemExit)):
        raise exc
    if isinstance(exc, MemoryError):  # a peer that is no scheduler: its first bytes read as a frame length of exabytes
        raise NullimpactError(f"cannot reach the Dask scheduler at {address}: the peer's answer is not Dask's protocol "
                              "(it announced a message too large to allocate); is the address a Dask scheduler's?") from None
    # Anything else distributed or the peer raises (OSError, a timeout, a malformed address, a garbled or HTTP
    # reply, CommClosedError, TypeError of a TLS setup): one line, never a traceback.
    detail = _first_line(exc)
    if not isinstance(exc, (OSError, TimeoutError)):
        detail += " (with a well-formed address, the peer does not speak Dask's protocol: is it a Dask scheduler's port?)"
    raise NullimpactError(f"cannot reach the Dask scheduler at {address}: {detail}") from None


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    first = text.splitlines()[0][:300] if text else ""
    return f"{type(exc).__name__}: {first}" if first and not isinstance(exc, (OSError, TimeoutError)) else (first or type(exc).__name__)


TLS_SETTINGS = ("DASK_DISTRIBUTED__COMM__TLS__CA_FILE", "DASK_DISTRIBUTED__COMM__TLS__CLIENT__CERT",
                "DASK_DISTRIBUTED__COMM__TLS__CLIENT__KEY")
"""The environment variables (Dask's config keys `distributed.comm.tls.*`) that give the client its TLS context."""


def _check_tls(address: str) -> None:
    """Refuse a `tls://` address when Dask's configuration gives the client no TLS context (else distributed
    fails deep in its connector with a TypeError)."""
    if not address.lower().startswith("tls://"):
        return
    try:
        from distributed.security import Security

        context = Security().get_connection_args("client").get("ssl_context")
    except Exception as exc:  # a configured file that is missing or not a certificate
        raise NullimpactError(f"--scheduler {address}: the Dask TLS configuration is unusable: {_first_line(exc)}") from None
    if context is None:
        raise NullimpactError(
            f"--scheduler {address}: a tls:// scheduler needs a TLS security context, and none is configured; set "
            f"{', '.join(TLS_SETTINGS[:-1])} and {TLS_SETTINGS[-1]} (or distributed.comm.tls.* in the Dask config), "
            "or use a tcp:// address")


def _execute_dask(tasks: list[list[dict]], address: str, on_done: Callable[[list[dict]], None]) -> None:
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise NullimpactError(
            "--scheduler needs Dask: pip install 'nullimpact[cluster]' (dask and distributed)"
        ) from None
    client = _connect_dask(Client, address)
    try:
        futures = client.map(run_chunk, tasks, pure=False)
        for fut in as_completed(futures):
            on_done(fut.result())
    except BaseException:
        ignore_further_interrupts()  # closing the client must not be cut by a second Ctrl-C
        raise
    finally:
        client.close()


def _require_plants(spec: SweepSpec) -> None:
    """Refuse up front (one ConfigError) a sweep whose runs need MuJoCo where it is missing,
    instead of failing every run."""
    plants = {spec.base.plant}
    for dim in spec.dimensions:
        if dim.path == "plant" and dim.values is not None:
            plants.update(dim.values)
    if "mujoco" in plants:
        from nullimpact.plants import require_mujoco

        require_mujoco()


def run_sweep(
    spec: SweepSpec,
    out: Path,
    workers: int | None = None,
    scheduler: str | None = None,
    resume: bool = False,
    progress: bool = True,
    echo=print,
    table_format: str = "parquet",
    table_dir: Path | None = None,
) -> dict[str, Any]:
    """Run (or continue) a sweep into `out`; returns counts, timing and the table path.

    The runs table goes to `table_dir` (default `out`): the CLI stages it with the
    report so that table, summary.md and figures are replaced as one set.
    """
    out = Path(out)
    chunks_dir = out / "chunks"
    chunks_dir.mkdir(parents=True, exist_ok=True)
    lock = FileLock(str(out / ".sweep.lock"))
    try:
        lock.acquire(timeout=0)
    except Timeout:
        raise NullimpactError(f"another sweep is writing to {out}; wait for it or choose another --out") from None
    try:
        return _run_locked(spec, out, workers, scheduler, resume, progress, echo, table_format, table_dir or out)
    finally:
        lock.release()


def _run_locked(spec: SweepSpec, out: Path, workers: int | None, scheduler: str | None, resume: bool,
                progress: bool, echo, table_format: str, table_dir: Path) -> dict[str, Any]:
    chunks_dir = out / "chunks"
    clean_leftovers(chunks_dir)
    start = time.perf_counter()
    _require_plants(spec)
    runs = plan_runs(spec)
    identity = sweep_identity(spec, len(runs) // (len(spec.strategies) * len(spec.flows)))
    chunk_files = sorted(chunks_dir.glob("chunk-*.csv"))
    if chunk_files and not resume:
        raise NullimpactError(f"{out} already holds sweep results; pass --resume to continue it or choose another --out")
    if chunk_files:
        check_identity(out, identity)
    else:
        record_identity(out, identity)
    done = merge_rows(existing_rows(out, echo), runs) if chunk_files else []
    done_keys = {run_key(r) for r in done}
    todo = [r for r in runs if run_key(r) not in done_keys]
    per_task = spec.chunk * len(spec.strategies) * len(spec.flows)
    tasks = list(chunked(todo, per_task))
    next_id = 1 + max((int(p.stem[6:]) for p in chunk_files if p.stem[6:].isdigit()), default=-1)
    counts: dict[str, int] = {Status.OK: 0}
    bar = _progress_bar(len(todo), progress)
    written = [next_id]

    def on_done(rows: list[dict]) -> None:
        write_rows_csv(chunks_dir / f"chunk-{written[0]:06d}.csv", rows)
        written[0] += 1
        for r in rows:
            counts[r["status"]] = counts.get(r["status"], 0) + 1
        if bar is not None:
            bar.update(len(rows))
            bar.set_postfix(failed=sum(v for k, v in counts.items() if k != Status.OK), refresh=False)

    workers = workers or os.cpu_count() or 1
    try:
        if not tasks:
            pass
        elif scheduler:
            _execute_dask(tasks, scheduler, on_done)
        else:
            _execute_local(tasks, workers, on_done)
    except BaseException as exc:
        if interrupt_behind(exc) is None:
            raise
        kept = written[0]
        raise KeyboardInterrupt(f"{kept} chunk files kept in {chunks_dir}; rerun with --resume to continue") from None
    finally:
        if bar is not None:
            bar.close()
    elapsed = time.perf_counter() - start
    rows = merge_rows(existing_rows(out, echo), runs)
    if len(rows) != len(runs):
        raise SweepTableError(f"{len(runs) - len(rows)} planned runs have no row in {chunks_dir}")
    table = write_table(table_dir, rows, table_format, table_metadata(spec, identity, runs))
    bad = {k: v for k, v in counts.items() if k != Status.OK and v}
    echo(
        f"{len(todo)} runs in {elapsed:.1f} s ({len(todo) / elapsed if elapsed > 0 else 0:.0f} runs/s, "
        f"{'scheduler ' + scheduler if scheduler else f'{workers} worker' + 's' * (workers != 1)}): {counts['ok']} ok"
        + "".join(f", {v} {k}" for k, v in sorted(bad.items()))
        + (f"; {len(done)} already done" if done else "")
        + f"; table {out / table.name}"  # where it ends up: a staged table moves into `out` with its report
    )
    return {"runs": len(todo), "skipped": len(runs) - len(todo), "seconds": elapsed, "counts": counts,
            "table": str(table), "rows": rows, "sampling": spec.sampling, "seed": spec.seed}


def _progress_bar(total: int, enabled: bool):
    if not enabled or total == 0:
        return None
    try:
        from tqdm import tqdm
    except ImportError:
        return None
    return tqdm(total=total, unit="run", smoothing=0.1, dynamic_ncols=True)
