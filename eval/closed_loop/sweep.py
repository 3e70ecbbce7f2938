"""Closed-loop sweeps: every agent × scenario × seed, resumable, into a result store.

`run_sweep(experiment, out_dir, ...)` is what `hybridnav eval run` and `hybridnav reproduce` call.
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from hybridnav.config import load_toml
from hybridnav.errors import HybridnavError
from hybridnav.eval.closed_loop.episode import world_key
from hybridnav.eval.closed_loop.executors import make_executor
from hybridnav.eval.closed_loop.experiment import Experiment, parse_experiment
from hybridnav.eval.closed_loop.specs import EpisodeTask
from hybridnav.eval.closed_loop.store import ResultStore
from hybridnav.lock import writer_lock
from hybridnav.progress import bar


def with_overhead_requests(tasks: list[EpisodeTask], stored: set[str]) -> list[EpisodeTask]:
    """Ask the first task of each world the store lacks to send its overhead map (for trajectory plots)."""
    out, asked = [], set(stored)
    for task in tasks:
        key = world_key(task)
        if key not in asked:
            task = replace(task, send_overhead=True)
            asked.add(key)
        out.append(task)
    return out


def run_sweep(
    experiment: Experiment | str | Path,
    out_dir: str | Path,
    executor: str = "local",
    workers: int = 1,
    record: bool = False,
    ray_address: str | None = None,
    retry_failed: bool = False,
    restart: bool = False,
) -> dict[str, Any]:
    """Run what the store in `out_dir` lacks; returns counts and throughput of this invocation, and how many
    of the grid's episodes the store holds as failed. Episodes stored by other code (a component's source or
    version changed) are refused, or with `restart` run again and replaced; the others are kept."""
    if not isinstance(experiment, Experiment):  # its inputs are checked on the next line
        experiment = parse_experiment(load_toml(experiment), Path(experiment))
    inputs = experiment.check_inputs()  # a missing or mislabelled checkpoint fails here, not once per episode
    if workers < 0:
        raise HybridnavError(f"--workers must be ≥ 0 (0 runs episodes in this process), got {workers}")
    out = Path(out_dir)
    with writer_lock(out, "result store"):  # before any episode: a second sweep into OUT is refused
        record_dir = out / "recordings" if record else None
        if record_dir is not None:
            record_dir.mkdir(exist_ok=True)
        tasks = experiment.tasks(record_dir, inputs)
        runner = make_executor(executor, workers, ray_address)
        with ResultStore(out) as store:
            done = store.done(tasks, retry_failed, restart)
            store.set_meta(
                "experiment",
                {
                    "name": experiment.name,
                    "path": experiment.path,
                    "agents": [a.name for a in experiment.agents],
                    "scenarios": [s.name for s in experiment.scenarios],
                    "seeds": list(experiment.seeds),
                },
            )
            pending = with_overhead_requests([t for t in tasks if t.key not in done], store.world_keys())
            counts = {"ok": 0, "failed": 0}
            failures: list[str] = []
            progress = bar(f"eval {experiment.name}", total=len(tasks), unit="episode", initial=len(done))

            def on_result(task: EpisodeTask, result: dict[str, Any]) -> None:
                store.put(task, result)
                counts[result["status"]] += 1
                if result["status"] != "ok":
                    failures.append(f"{task.key}: {result.get('error')}")
                    progress.write(f"episode {task.key} failed: {result.get('error')}")
                progress.update(1)
                progress.set_postfix(ok=counts["ok"], failed=counts["failed"])

            start = time.perf_counter()
            try:
                runner.run(pending, on_result)
            finally:
                progress.close()
            elapsed = time.perf_counter() - start
            statuses = store.statuses()
    ran = counts["ok"] + counts["failed"]
    return {
        "store": str(store.path),
        "total": len(tasks),
        "skipped": len(done),
        "ran": ran,
        **counts,
        # episodes of this grid whose stored run failed, this invocation's and earlier ones'
        "failed_in_store": sum(statuses.get(t.key, "ok") != "ok" for t in tasks),
        "failures": failures,
        "elapsed_s": elapsed,
        # None, not nan, when this invocation ran nothing (a resumed, complete sweep): there is no rate.
        "episodes_per_min": 60.0 * ran / elapsed if ran and elapsed > 0 else None,
    }


def sweep_line(summary: dict[str, Any]) -> str:
    """One line on what a sweep invocation did; the rate only when this invocation ran episodes."""
    rate = f"; {summary['episodes_per_min']:.2f} episodes/min" if summary["episodes_per_min"] else ""
    return (
        f"{summary['ran']} episodes run ({summary['ok']} ok, {summary['failed']} failed), "
        f"{summary['skipped']} already stored, {summary['total']} in the grid{rate}"
    )


def failed_line(summary: dict[str, Any], rerun: str) -> str | None:
    """The line that says a store holds crashed episodes (None when it holds none); `rerun` is the command
    that runs them again."""
    if not summary["failed_in_store"]:
        return None
    return (
        f"{summary['failed_in_store']} of {summary['total']} episodes in the store failed "
        f"({summary['failed']} in this run); their errors are in the report's Failed runs table; "
        f"{rerun} runs them again"
    )


def validate_experiment(config: str | Path) -> list[str]:
    """`hybridnav eval validate`: the experiment file and every checkpoint and file it names checked, running
    nothing; one line on its size, then one per input with its hash, and a warning for a near-constant map."""
    from hybridnav.map_checks import constant_map_problem

    experiment = parse_experiment(load_toml(config), Path(config))
    inputs = experiment.check_inputs()
    episodes = len(experiment.agents) * len(experiment.scenarios) * len(experiment.seeds)
    lines = [
        f"{config}: valid; {len(experiment.agents)} agents × {len(experiment.scenarios)} scenarios × "
        f"{len(experiment.seeds)} seeds = {episodes} episodes"
    ]
    for agent, found in inputs.items():
        for key, prov in found.items():
            epoch = f", epoch {prov['epoch']}" if prov.get("epoch") is not None else ""
            sha = prov.get("weights_sha256") or prov.get("sha256")
            lines.append(f"  {agent} {key}: {prov['path']}" + (f" (sha256 {sha[:12]}{epoch})" if sha else ""))
            problem = constant_map_problem(prov["path"]) if prov.get("name") == "gbpm" else None
            if problem:
                lines.append(f"  warning: {agent} {key}: {problem}")
    return lines


def sweep_command(
    config: str | Path,
    out: str | Path,
    executor: str = "local",
    workers: int = 1,
    record: bool = False,
    ray_address: str | None = None,
    retry_failed: bool = False,
    restart: bool = False,
) -> int:
    """`hybridnav eval run`: run_sweep, then one line on what it did and one per failed episode; returns 1 when
    the store holds crashed episodes (the tables would be written, but a crashed episode is not a result)."""
    from hybridnav.outputs import check_output_dir

    check_output_dir(out)
    summary = run_sweep(config, out, executor, workers, record, ray_address, retry_failed, restart)
    print(f"{sweep_line(summary)}; store {summary['store']}")
    for line in summary["failures"]:
        print(f"failed: {line}")
    failed = failed_line(summary, "the same command with --retry-failed")
    if failed:
        print(failed)
        return 1
    return 0
