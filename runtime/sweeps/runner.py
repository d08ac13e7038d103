"""Run a sweep: local process pool by default, Dask when given a scheduler.

Work goes out in chunks of paired samples (every strategy on the same sample).
Each finished chunk is written atomically to `DIR/chunks/`; `--resume` skips runs
whose scenario hash is already there. At the end the chunks are merged, sorted by
(sample, strategy), into `DIR/runs.parquet` (pyarrow) or `DIR/runs.csv`.
"""

from __future__ import annotations

import csv
import io
import itertools
import math
import multiprocessing as mp
import os
import time
import warnings
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any

from symbolic.errors import NullimpactError

from runtime.reports.outputs import atomic_write
from runtime.sweeps.spec import SweepSpec, apply_parameters, sample_parameters

COLUMNS = (
    "sample", "strategy", "null_flow", "run_hash", "status", "message",
    "alpha_deg", "wall_angle_deg", "wall_distance", "wall_stiffness", "kappa", "kn",
    "n_episodes", "first_impact_time", "peak1", "peak2", "peak3", "max_force", "final_force",
    "impulse1", "impulse2", "predicted_impulse1", "predicted_peak1",
    "pre_impact_speed", "pre_impact_normal_speed", "index_normal_at_onset", "index_velocity_at_onset",
)
"""Columns of the result table (swept parameters not listed here are added as `param:<path>`)."""

THREAD_ENV = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def plan_runs(spec: SweepSpec) -> list[dict[str, Any]]:
    """Every run of the sweep: sample index, strategy, null flow, scenario (dict) and its hash."""
    base = spec.base.to_dict()
    runs = []
    for i, params in enumerate(sample_parameters(spec)):
        for strategy, flow in itertools.product(spec.strategies, spec.flows):
            pairing = {"strategy": strategy, "gains.null_flow": flow}
            sc = apply_parameters(base, {**params, **pairing}, source=f"{spec.name} sample {i}")
            runs.append({"sample": i, "strategy": strategy, "params": params, "scenario": sc.to_dict(), "run_hash": sc.digest()})
    return runs


def chunked(runs: list[dict], size: int) -> Iterator[list[dict]]:
    for start in range(0, len(runs), size):
        yield runs[start : start + size]


# ---- worker side ---------------------------------------------------------------

_WORKER: dict[str, Any] = {}


def _row(run: dict, sc, summary: dict | None, status: str, message: str) -> dict[str, Any]:
    n = [sc.wall.normal[0], sc.wall.normal[1]]
    start = sc.trajectory.start
    row = {
        "sample": run["sample"], "strategy": run["strategy"], "null_flow": sc.gains.null_flow,
        "run_hash": run["run_hash"],
        "status": status, "message": message,
        "alpha_deg": sc.trajectory.alpha_deg,
        "wall_angle_deg": math.degrees(math.atan2(n[1], n[0])),
        "wall_distance": (start[0] - sc.wall.point[0]) * n[0] + (start[1] - sc.wall.point[1]) * n[1],
        "wall_stiffness": sc.wall.stiffness, "kappa": sc.gains.kappa, "kn": sc.gains.kn,
    }
    eps = summary["episodes"] if summary else []
    e1 = eps[0] if eps else {}
    row.update({
        "n_episodes": len(eps),
        "first_impact_time": summary.get("first_impact_time") if summary else None,
        "peak1": e1.get("peak_force"), "peak2": eps[1]["peak_force"] if len(eps) > 1 else None,
        "peak3": eps[2]["peak_force"] if len(eps) > 2 else None,
        "max_force": summary.get("max_force") if summary else None,
        "final_force": summary.get("final_force") if summary else None,
        "impulse1": e1.get("impulse"), "impulse2": eps[1]["impulse"] if len(eps) > 1 else None,
        "predicted_impulse1": e1.get("predicted_impulse"), "predicted_peak1": e1.get("predicted_peak"),
        "pre_impact_speed": e1.get("pre_impact_speed"), "pre_impact_normal_speed": e1.get("pre_impact_normal_speed"),
        "index_normal_at_onset": e1.get("index_normal_at_onset"),
        "index_velocity_at_onset": e1.get("index_velocity_at_onset"),
    })
    for path, value in run["params"].items():
        row[f"param:{path}"] = value
    return row


def run_chunk(runs: list[dict]) -> list[dict[str, Any]]:
    """Worker entry point: simulate a chunk; a failing run becomes a row, never an exception."""
    from runtime.experiment.run import model_for, resolve_q0, run_scenario
    from runtime.experiment.scenario import scenario_from_dict
    from runtime.simulate import Simulator

    sims = _WORKER.setdefault("simulators", {})
    q0_cache = _WORKER.setdefault("q0", {})
    rows = []
    for run in runs:
        sc = scenario_from_dict(run["scenario"], source=f"run {run['run_hash'][:12]}")
        try:
            model = model_for(sc)
            sim = sims.get(id(model)) or sims.setdefault(id(model), Simulator(model))
            key = (sc.robot, sc.trajectory.start, tuple(sc.initial_index_direction()), sc.q0)
            if key not in q0_cache:  # none / velocity / velocity+force share their start
                q0_cache[key] = resolve_q0(model, sc)
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                res = run_scenario(sc, sim, q0=q0_cache[key])
            summary = res.summary()
            notes = "; ".join(str(w.message) for w in caught)
            message = "; ".join(m for m in (summary["message"], notes) if m)
            rows.append(_row(run, sc, summary, summary["status"], message))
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
    with open(path, newline="") as fh:
        rows = [{k: _parse(v) for k, v in r.items()} for r in csv.DictReader(fh)]
    for r in rows:  # strings that only look numeric stay strings where the schema says so
        for key in ("strategy", "null_flow", "run_hash", "status", "message"):
            if key in r and r[key] is not None:
                r[key] = str(r[key])
    return rows


def existing_rows(out: Path) -> list[dict[str, Any]]:
    return [row for path in sorted((out / "chunks").glob("chunk-*.csv")) for row in read_rows_csv(path)]


def sort_rows(rows: list[dict], strategies: tuple[str, ...]) -> list[dict]:
    order = {s: i for i, s in enumerate(strategies)}
    return sorted(rows, key=lambda r: (r["sample"], order.get(r["strategy"], 99), str(r.get("null_flow", ""))))


def write_table(out: Path, rows: list[dict]) -> Path:
    """runs.parquet when pyarrow is installed, else runs.csv (atomic either way)."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        path = out / "runs.csv"
        write_rows_csv(path, rows)
        return path
    cols = _columns(rows)
    table = pa.table({c: [r.get(c) for r in rows] for c in cols})
    path = out / "runs.parquet"
    atomic_write(path, lambda fh: pq.write_table(table, fh), mode="wb")
    return path


# ---- driver ----------------------------------------------------------------------


def _execute_local(tasks: list[list[dict]], workers: int, on_done: Callable[[list[dict]], None]) -> None:
    saved = {k: os.environ.get(k) for k in THREAD_ENV}
    for k in THREAD_ENV:  # spawned workers import numpy with one BLAS thread
        os.environ[k] = "1"
    try:
        ctx = mp.get_context("spawn")
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
            pending = {pool.submit(run_chunk, t) for t in tasks}
            try:
                while pending:
                    done, pending = wait(pending, return_when=FIRST_COMPLETED)
                    for fut in done:
                        on_done(fut.result())
            except BaseException:
                for fut in pending:
                    fut.cancel()
                raise
    finally:
        for k, val in saved.items():
            if val is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = val


def _execute_dask(tasks: list[list[dict]], address: str, on_done: Callable[[list[dict]], None]) -> None:
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise NullimpactError(
            "--scheduler needs Dask: pip install 'nullimpact[cluster]' (dask and distributed)"
        ) from None
    try:
        client = Client(address, timeout="10s")
    except (OSError, TimeoutError, ValueError) as exc:  # ValueError: a malformed address
        raise NullimpactError(f"cannot reach the Dask scheduler at {address}: {exc}") from None
    try:
        futures = client.map(run_chunk, tasks, pure=False)
        for fut in as_completed(futures):
            on_done(fut.result())
    finally:
        client.close()


def run_sweep(
    spec: SweepSpec,
    out: Path,
    workers: int | None = None,
    scheduler: str | None = None,
    resume: bool = False,
    progress: bool = True,
    echo=print,
) -> dict[str, Any]:
    """Run (or continue) a sweep into `out`; returns counts, timing and the table path."""
    out = Path(out)
    chunks_dir = out / "chunks"
    if chunks_dir.exists() and any(chunks_dir.iterdir()) and not resume:
        raise NullimpactError(f"{out} already holds sweep results; pass --resume to continue it or choose another --out")
    chunks_dir.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    runs = plan_runs(spec)
    done_hashes = {r["run_hash"] for r in existing_rows(out)} if resume else set()
    todo = [r for r in runs if r["run_hash"] not in done_hashes]
    per_task = spec.chunk * len(spec.strategies) * len(spec.flows)
    tasks = list(chunked(todo, per_task))
    next_id = len(list(chunks_dir.glob("chunk-*.csv")))
    counts = {"ok": 0}
    bar = _progress_bar(len(todo), progress)
    written = [next_id]

    def on_done(rows: list[dict]) -> None:
        write_rows_csv(chunks_dir / f"chunk-{written[0]:06d}.csv", rows)
        written[0] += 1
        for r in rows:
            counts[r["status"]] = counts.get(r["status"], 0) + 1
        if bar is not None:
            bar.update(len(rows))
            bar.set_postfix(failed=sum(v for k, v in counts.items() if k != "ok"), refresh=False)

    workers = workers or os.cpu_count() or 1
    try:
        if not tasks:
            pass
        elif scheduler:
            _execute_dask(tasks, scheduler, on_done)
        else:
            _execute_local(tasks, workers, on_done)
    except KeyboardInterrupt:
        kept = written[0]
        raise KeyboardInterrupt(f"{kept} chunk files kept in {chunks_dir}; rerun with --resume to continue") from None
    finally:
        if bar is not None:
            bar.close()
    elapsed = time.perf_counter() - start
    rows = sort_rows(existing_rows(out), spec.strategies)
    table = write_table(out, rows)
    bad = {k: v for k, v in counts.items() if k != "ok" and v}
    echo(
        f"{len(todo)} runs in {elapsed:.1f} s ({len(todo) / elapsed if elapsed > 0 else 0:.0f} runs/s, "
        f"{'scheduler ' + scheduler if scheduler else f'{workers} worker' + 's' * (workers != 1)}): {counts['ok']} ok"
        + "".join(f", {v} {k}" for k, v in sorted(bad.items()))
        + (f"; {len(done_hashes)} already done" if done_hashes else "")
        + f"; table {table}"
    )
    return {"runs": len(todo), "skipped": len(runs) - len(todo), "seconds": elapsed, "counts": counts,
            "table": str(table), "rows": rows}


def _progress_bar(total: int, enabled: bool):
    if not enabled or total == 0:
        return None
    try:
        from tqdm import tqdm
    except ImportError:
        return None
    return tqdm(total=total, unit="run", smoothing=0.1, dynamic_ncols=True)
