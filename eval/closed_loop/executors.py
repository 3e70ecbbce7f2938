"""Where episodes run: in this process, in local worker processes, or on a Ray cluster.

Each executor takes the pending tasks and calls `on_result(task, result)` in the parent as each one
finishes, so the parent stays the store's only writer. A task that raises comes back as a failed
result from run_task itself; a worker that dies outright (segfault, OOM kill, os._exit) is caught
here and turned into a failed result, and the sweep goes on.
"""

from __future__ import annotations

import concurrent.futures as cf
import os
from collections.abc import Callable
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from hybridnav.errors import HybridnavError
from hybridnav.eval.closed_loop import EXECUTORS
from hybridnav.eval.closed_loop.episode import run_task
from hybridnav.eval.closed_loop.specs import EpisodeTask
from hybridnav.workers import local_workers, spawn_pool, worker_threads

OnResult = Callable[[EpisodeTask, dict[str, Any]], None]


def _died(task: EpisodeTask, why: str) -> dict[str, Any]:
    return {"status": "failed", "error": f"worker process died while running {task.key}: {why}", "wall_s": 0.0}


class InlineExecutor:
    """Runs in this process: no isolation, but it sees in-process registrations (tests, debugging)."""

    def run(self, tasks: list[EpisodeTask], on_result: OnResult) -> None:
        for task in tasks:
            on_result(task, run_task(task))


class LocalExecutor:
    """A spawn-context process pool; at most `workers` tasks in flight so a dead worker has few suspects.

    When a worker dies the pool breaks and every in-flight task fails with it. Those tasks are rerun
    one at a time in a fresh pool: the one that kills its worker alone is the culprit and is stored as
    failed; the others complete normally. No task runs more than twice.
    """

    def __init__(self, workers: int) -> None:
        self.workers = max(1, workers)

    def run(self, tasks: list[EpisodeTask], on_result: OnResult) -> None:
        with worker_threads(max(1, (os.cpu_count() or 1) // self.workers)):
            suspects = self._run_batch(tasks, on_result, self.workers)
            for task in suspects:  # isolate: one task per fresh single-worker pool
                for again in self._run_batch([task], on_result, 1):
                    on_result(again, _died(again, "it killed its worker when run alone"))

    def _run_batch(self, tasks: list[EpisodeTask], on_result: OnResult, workers: int) -> list[EpisodeTask]:
        """Run tasks; return those caught in flight when the pool broke (not yet reported)."""
        queue = list(reversed(tasks))
        suspects: list[EpisodeTask] = []
        while queue:
            pool = spawn_pool(workers)
            running: dict[cf.Future, EpisodeTask] = {}
            broken = False
            try:
                while (queue or running) and not broken:
                    while queue and len(running) < workers:
                        task = queue.pop()
                        running[pool.submit(run_task, task)] = task
                    finished, _ = cf.wait(running, return_when=cf.FIRST_COMPLETED)
                    for future in finished:
                        task = running.pop(future)
                        try:
                            result = future.result()
                        except BrokenProcessPool:
                            broken = True
                            suspects.append(task)
                            continue
                        on_result(task, result)
                if broken:  # everything still in flight went down with the pool
                    for future, task in running.items():
                        if future.done() and not future.exception():
                            on_result(task, future.result())
                        else:
                            suspects.append(task)
                    running.clear()
            finally:
                pool.shutdown(wait=True, cancel_futures=True)
        return suspects


class RayExecutor:
    """Ray tasks: `address` (or RAY_ADDRESS) joins a running cluster, else a local instance is started.

    On a cluster every node needs hybridnav installed, and checkpoints and plugin files at the same
    paths (a shared filesystem), since tasks carry paths, not files.
    """

    def __init__(self, workers: int, address: str | None = None) -> None:
        try:
            import ray
        except ImportError as exc:
            raise HybridnavError("--executor ray needs Ray: pip install 'hybridnav[ray]'") from exc
        self.ray = ray
        self.workers = max(1, workers)
        self.address = address or os.environ.get("RAY_ADDRESS")
        self.started = False

    def _init(self) -> None:
        if self.ray.is_initialized():
            return
        kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
        if self.address:
            self.ray.init(address=self.address, **kwargs)
        else:
            self.ray.init(num_cpus=self.workers, **kwargs)
        self.started = True

    def run(self, tasks: list[EpisodeTask], on_result: OnResult) -> None:
        ray = self.ray
        self._init()
        remote = ray.remote(num_cpus=1, max_retries=0)(run_task)
        capacity = self.workers if not self.address else max(self.workers, int(ray.cluster_resources().get("CPU", 1)))
        queue = list(reversed(tasks))
        running: dict[Any, EpisodeTask] = {}
        try:
            while queue or running:
                while queue and len(running) < capacity:
                    task = queue.pop()
                    running[remote.remote(task)] = task
                done, _ = ray.wait(list(running), num_returns=1)
                for ref in done:
                    task = running.pop(ref)
                    try:
                        result = ray.get(ref)
                    except ray.exceptions.RayError as exc:  # worker crash, node loss, unpicklable result
                        result = _died(task, f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}")
                    on_result(task, result)
        finally:
            if self.started:
                ray.shutdown()


def make_executor(name: str, workers: int, ray_address: str | None = None) -> Any:
    if name == "local":
        return InlineExecutor() if workers == 0 else LocalExecutor(local_workers(workers))
    if name == "ray":
        return RayExecutor(workers, ray_address)
    raise HybridnavError(f"unknown executor '{name}'; choose one of: {', '.join(EXECUTORS)}")
