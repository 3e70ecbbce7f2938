"""Local worker processes, shared by the closed-loop sweeps and data generation.

Workers are spawned, not forked (fork would copy torch, MuJoCo and EGL state), start with their thread
pools sized to their share of the cores, and exit when their parent is gone.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import os
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager

THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS", "LP_NUM_THREADS")


@contextmanager
def worker_threads(n: int) -> Iterator[None]:
    """Spawned workers inherit these at start: N workers × all-core BLAS/llvmpipe pools oversubscribe
    the CPU (Ray does the same for its workers). Variables the user set are left alone."""
    added = [v for v in THREAD_VARS if v not in os.environ]
    os.environ.update({v: str(n) for v in added})
    try:
        yield
    finally:
        for v in added:
            os.environ.pop(v, None)


PARENT_POLL_S = 1.0


def die_with_parent(parent_pid: int) -> None:
    """Worker initializer: exit as soon as the parent is gone.

    A pool's workers outlive a parent killed with SIGKILL (it gets no chance to stop them) and keep
    using CPU as orphans. A daemon thread checks once a second whether the worker has been re-parented
    and then exits at once; polling works on every POSIX system, where prctl(PR_SET_PDEATHSIG) is
    Linux-only and tied to the thread that started the worker.
    """

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(PARENT_POLL_S)
        os._exit(1)

    threading.Thread(target=watch, name="die-with-parent", daemon=True).start()


def local_workers(workers: int) -> int:
    """`workers`, capped at this machine's CPU cores with a note: more processes only queue for a core, each
    holding its own world and models (--workers 1000 on 2 cores started 21 and ran 5x slower than 1)."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    if workers <= cores:
        return workers
    print(
        f"note: --workers {workers}: this machine has {cores} CPU core(s), so {cores} worker(s) run; "
        "more would only wait for a core",
        file=sys.stderr,
    )
    return cores


def spawn_pool(workers: int) -> cf.ProcessPoolExecutor:
    """A pool of `workers` spawned processes that die with this one. Size their thread pools first, with
    worker_threads: the variables are read when each worker starts."""
    return cf.ProcessPoolExecutor(
        max_workers=workers, mp_context=mp.get_context("spawn"), initializer=die_with_parent, initargs=(os.getpid(),)
    )
