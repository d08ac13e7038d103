"""The local process pool of a sweep: workers that never outlive their parent, and a
Ctrl-C that stays quiet however often it is pressed.

- Workers are spawned with SIGINT ignored (a disposition kept through exec, and
  Python then installs no KeyboardInterrupt handler), so a Ctrl-C sent to the whole
  process group reaches only the parent, even while a worker is still importing;
  the parent stops them.
- Each worker asks the kernel for SIGKILL when its parent dies (Linux
  prctl(PR_SET_PDEATHSIG)); elsewhere a watchdog thread polls the parent PID. So a
  `kill -9` of the parent takes the workers with it, and the resource tracker,
  whose pipe they held, exits on its own.
- On the first interrupt the parent ignores further SIGINTs, terminates the
  workers and returns; atexit handlers then run without being interrupted again.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from contextlib import contextmanager
from typing import Any

from nullimpact.build.child import arm_parent_death_signal

THREAD_ENV = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def _die_with_parent(parent: int, use_prctl: bool = True) -> None:
    """Worker initializer: exit when `parent` is gone (`use_prctl=False`: the watchdog only)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    armed = use_prctl and arm_parent_death_signal()
    if os.getppid() != parent:  # the parent died before the request was armed
        os._exit(1)
    if not armed:
        def watch() -> None:
            while os.getppid() == parent:
                time.sleep(0.5)
            os._exit(1)

        threading.Thread(target=watch, name="parent-watchdog", daemon=True).start()


@contextmanager
def _children_ignore_sigint() -> Iterator[None]:
    """Processes spawned in this block start with SIGINT ignored.

    SIGINT is blocked as well while it is ignored: Linux keeps a blocked signal
    pending even when its action is SIG_IGN, so a Ctrl-C pressed meanwhile is
    delivered to the restored handler when the block ends, not lost.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    handler = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, handler)
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)


@contextmanager
def _single_thread_blas() -> Iterator[None]:
    saved = {k: os.environ.get(k) for k in THREAD_ENV}
    for k in THREAD_ENV:  # spawned workers import numpy with one BLAS thread
        os.environ[k] = "1"
    try:
        yield
    finally:
        for k, val in saved.items():
            if val is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = val


def ignore_further_interrupts() -> None:
    """After the first Ctrl-C: the rest are ignored while we clean up and exit."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)


def _stop(pool: ProcessPoolExecutor) -> None:
    """Terminate the workers now (their chunks are lost anyway) and reap them."""
    processes = list(getattr(pool, "_processes", {}).values())
    for p in processes:
        try:
            p.terminate()
        except (OSError, ValueError):
            pass
    pool.shutdown(wait=True, cancel_futures=True)
    for p in processes:
        p.join(timeout=5)


def run_local(fn: Callable[[Any], Any], tasks: list[Any], workers: int, on_done: Callable[[Any], None]) -> None:
    """`on_done(fn(task))` for every task, in completion order, on `workers` processes."""
    ctx = mp.get_context("spawn")
    with _single_thread_blas(), _children_ignore_sigint():
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_die_with_parent,
                                   initargs=(os.getpid(),))
        pending = {pool.submit(fn, t) for t in tasks}  # all workers are spawned here
    try:
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                on_done(fut.result())
    except BaseException:
        ignore_further_interrupts()
        _stop(pool)
        raise
    pool.shutdown(wait=True)
