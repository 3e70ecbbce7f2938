"""Closed-loop throughput of an LBPM+GBPM agent: simulated seconds per wall second, per executor.

The agent is the cpu plan's (LBPM and GBPM at the `cpu` profile's sizes, fusion selector, MPC), with
untrained weights saved as checkpoints first: speed does not depend on what the weights are, and an
untrained agent drives until the time limit, so every episode simulates the same span. Runs the same
sweep with each executor into a fresh store and prints

- `N.Nx real time`: simulated seconds of all episodes / wall seconds of the sweep, worker start-up
  (imports, world build) included, as a user sees it;
- the same inside the workers (per-episode wall times), which is what more episodes per sweep tend to;
- the 2-worker / 1-worker ratio, and Ray with 2 local workers.

    OMP_WAIT_POLICY=PASSIVE .venv/bin/python benchmarks/bench_episodes.py --episodes 8 [--runtime torch]
    [--precision bf16]
"""

from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

from hybridnav.gl import choose_gl_backend

choose_gl_backend()

import numpy as np  # noqa: E402
import torch  # noqa: E402

from hybridnav.checkpoint import save_checkpoint  # noqa: E402
from hybridnav.eval.closed_loop.store import ResultStore  # noqa: E402
from hybridnav.eval.closed_loop.sweep import run_sweep  # noqa: E402
from hybridnav.models.gbpm import GBPM  # noqa: E402
from hybridnav.nav.config import LOCAL_RUNTIMES  # noqa: E402
from hybridnav.registry import create  # noqa: E402
from hybridnav.train.profiles import get_profile  # noqa: E402

CONFIG = """
[experiment]
name = "bench"
seeds = {episodes}
reference_planner = "grid-astar"

[world]
name = "mujoco-outdoor"
size_m = {size}
terrain = "{terrain}"

[[agents]]
name = "LBPM+GBPM"
local_model = {{ name = "lbpm", checkpoint = "{lbpm}" }}
global_model = {{ name = "gbpm", checkpoint = "{gbpm}" }}
selector = {{ name = "fusion", k = 0.5, w_goal = 1.0, subgoal = "endpoint" }}
tracker = "mpc"
local_precision = "{precision}"
local_runtime = "{runtime}"

[[scenarios]]
name = "hard"
difficulty = "hard"
time_limit_s = {time_limit}
"""


def checkpoints(tmp: Path) -> tuple[Path, Path]:
    """Untrained cpu-profile LBPM and GBPM, saved the way `hybridnav train` saves them."""
    profile = get_profile("cpu")
    width, height = profile.image_size
    torch.manual_seed(0)
    lbpm = create(
        "local_model", "lbpm", **{**profile.model_kwargs("lbpm"), "image_width": width, "image_height": height}
    )
    save_checkpoint(tmp / "lbpm", lbpm, "lbpm")
    save_checkpoint(tmp / "gbpm", GBPM(**profile.model_kwargs("gbpm")), "gbpm", kind="network")
    return tmp / "lbpm", tmp / "gbpm"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=8)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--time-limit", type=float, default=20.0, help="simulated seconds per episode")
    parser.add_argument("--size", type=float, default=120.0, help="world size in metres (the cpu plan's)")
    parser.add_argument("--precision", choices=["fp32", "bf16"], default="fp32", help="the stack's local_precision")
    parser.add_argument("--runtime", choices=LOCAL_RUNTIMES, default="auto", help="the stack's local_runtime")
    parser.add_argument("--terrain", choices=["rough", "flat"], default="rough", help="the world's terrain")
    parser.add_argument("--skip-ray", action="store_true")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        lbpm, gbpm = checkpoints(Path(tmp))
        config = Path(tmp) / "bench.toml"
        config.write_text(
            CONFIG.format(
                episodes=args.episodes,
                size=args.size,
                time_limit=args.time_limit,
                lbpm=lbpm,
                gbpm=gbpm,
                precision=args.precision,
                runtime=args.runtime,
                terrain=args.terrain,
            )
        )
        runs = [("local, 1 worker", "local", 1), (f"local, {args.workers} workers", "local", args.workers)]
        if not args.skip_ray:
            runs.append((f"ray (local instance), {args.workers} workers", "ray", args.workers))
        results = []
        for i, (label, executor, workers) in enumerate(runs):
            summary = run_sweep(config, Path(tmp) / f"out{i}", executor=executor, workers=workers)
            if summary["failed"]:
                raise SystemExit(f"{label}: {summary['failures'][0]}")
            with ResultStore(Path(tmp) / f"out{i}") as store:
                rows = store.rows()
            simulated = float(sum(r.metrics["episode_time_s"] for r in rows))
            inside = simulated / (float(np.sum([r.wall_s for r in rows])) / workers)
            results.append((label, simulated / summary["elapsed_s"], inside, summary["elapsed_s"]))
    print(
        f"\n{args.episodes} episodes of up to {args.time_limit:g} s simulated (Hard goals), {args.terrain} world "
        f"{args.size:g} m, "
        f"LBPM+GBPM at cpu-profile sizes, local_precision {args.precision}, local_runtime {args.runtime}, "
        f"{os.cpu_count()} CPUs, "
        f"load average {os.getloadavg()[0]:.1f}"
    )
    for label, end_to_end, inside, elapsed in results:
        print(
            f"{label:36s} {end_to_end:5.1f}x real time end-to-end ({elapsed:6.1f} s)   "
            f"{inside:5.1f}x inside the workers"
        )
    for label, end_to_end, inside, _ in results[1:]:
        print(
            f"{label} / local, 1 worker: throughput ratio {end_to_end / results[0][1]:.2f} end-to-end, "
            f"{inside / results[0][2]:.2f} inside the workers"
        )


if __name__ == "__main__":
    main()
