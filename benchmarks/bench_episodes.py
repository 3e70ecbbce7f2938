"""Closed-loop episodes per minute: in-process (reference), local worker processes, and Ray.

Runs the same small sweep (the real mujoco-outdoor world, an untrained LBPM, fusion selector, MPC)
with each executor into a fresh store, and prints episodes/min with the ratio to the in-process run
of the same invocation. Worker start-up (imports, world build) is included, as a user would see it.

    .venv/bin/python benchmarks/bench_episodes.py --episodes 6 --workers 2
"""

from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

from hybridnav.gl import choose_gl_backend

choose_gl_backend()

import numpy as np  # noqa: E402

from hybridnav.eval.store import ResultStore  # noqa: E402
from hybridnav.eval.sweep import run_sweep  # noqa: E402

CONFIG = """
[experiment]
name = "bench"
seeds = {episodes}
reference_planner = "grid-astar"

[world]
name = "mujoco-outdoor"
size_m = {size}

[[agents]]
name = "lbpm+oracle"
local_model = {{ name = "lbpm", width_mult = 0.5 }}
global_model = "ground-truth"
global_planner = "grid-astar"
selector = {{ name = "fusion", k = 0.5 }}
tracker = "mpc"

[[scenarios]]
name = "medium"
difficulty = "medium"
time_limit_s = {time_limit}
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=6)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--time-limit", type=float, default=10.0, help="simulated seconds per episode")
    parser.add_argument("--size", type=float, default=60.0, help="world size in metres")
    parser.add_argument("--skip-ray", action="store_true")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        config = Path(tmp) / "bench.toml"
        config.write_text(CONFIG.format(episodes=args.episodes, size=args.size, time_limit=args.time_limit))
        runs = [("in-process (reference)", "local", 0), (f"local, {args.workers} workers", "local", args.workers)]
        if args.workers != 1:
            runs.append(("local, 1 worker", "local", 1))
        if not args.skip_ray:
            runs.append((f"ray (local instance), {args.workers} workers", "ray", args.workers))
        results = []
        for i, (label, executor, workers) in enumerate(runs):
            summary = run_sweep(config, Path(tmp) / f"out{i}", executor=executor, workers=workers)
            if summary["failed"]:
                raise SystemExit(f"{label}: {summary['failures'][0]}")
            with ResultStore(Path(tmp) / f"out{i}") as store:
                wall = float(np.median([r.wall_s for r in store.rows()]))
            results.append((label, summary["episodes_per_min"], summary["elapsed_s"], wall))
    reference = results[0][1]
    print(f"\n{args.episodes} episodes of {args.time_limit:g} s simulated, world {args.size:g} m, "
          f"{os.cpu_count()} CPUs")
    print("end-to-end includes worker start-up (imports, world build, JIT); median = one episode inside a worker")
    for label, rate, elapsed, wall in results:
        print(f"{label:40s} {rate:7.2f} episodes/min end-to-end ({elapsed:6.1f} s, x{rate / reference:.2f})  "
              f"median episode {wall:5.2f} s")


if __name__ == "__main__":
    main()
