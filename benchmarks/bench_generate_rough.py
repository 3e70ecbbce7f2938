"""`hybridnav data generate` on the rough terrain, the whole command, against how it ran before issue 34's cuts.

Three variants of the same command (the cpu plan's recipe: 120 m rough worlds, goals 2-6 m, 4 Hz frames), each
a fresh process, run in turn (reference, one worker, two workers, reference, ...) so load on a shared CPU hits
all alike:
- reference: one process and MuJoCo's default 28 x 16 facets on round geoms, as data generation ran before;
- 1 worker: the rough world's 16 x 10 facets (hybridnav.sim.scene.ROUGH_FACETS), one process;
- 2 workers: the same with `--workers 2`, what the plans run.
Frames per wall second are the command's frames over its wall time (imports and world builds included, as a user
waits for them); the ratios are of medians, against the reference.

    MUJOCO_GL=egl OMP_WAIT_POLICY=PASSIVE .venv/bin/python benchmarks/bench_generate_rough.py [--worlds 4] [--repeats 3]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

# The reference: the command run in-process with the facets MuJoCo draws by default.
REFERENCE = (
    "import sys, hybridnav.sim.scene as scene; scene.ROUGH_FACETS = (28, 16); "
    "from hybridnav.cli.main import main; sys.exit(main(sys.argv[1:]))"
)
CURRENT = "import sys; from hybridnav.cli.main import main; sys.exit(main(sys.argv[1:]))"


def recipe(out: Path, worlds: int, steps: int, trajectories: int) -> list[str]:
    return [
        *("data", "generate", "--out", str(out), "--worlds", str(worlds), "--steps", str(steps)),
        *("--trajectories-per-world", str(trajectories), "--seed", "7"),
        *("--world-param", "size_m=120", "--world-param", "terrain=rough", "--world-param", "dt=0.125"),
        *("--explore-param", "goal_min=2.0", "--explore-param", "goal_max=6.0"),
    ]


def timed(code: str, argv: list[str]) -> float:
    start = time.perf_counter()
    subprocess.run([sys.executable, "-c", code, *argv], check=True, capture_output=True, env=os.environ.copy())
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--worlds", type=int, default=4)
    parser.add_argument("--steps", type=int, default=150)
    parser.add_argument("--trajectories-per-world", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    frames = args.worlds * args.steps * args.trajectories_per_world
    variants = {
        "reference (1 process, 28 x 16 facets)": (REFERENCE, []),
        "1 worker, 16 x 10 facets": (CURRENT, ["--workers", "1"]),
        "2 workers, 16 x 10 facets": (CURRENT, ["--workers", "2"]),
    }
    walls: dict[str, list[float]] = {name: [] for name in variants}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.repeats):
            for k, (name, (code, extra)) in enumerate(variants.items()):
                out = Path(tmp) / f"r{r}v{k}"
                walls[name].append(
                    timed(code, [*recipe(out, args.worlds, args.steps, args.trajectories_per_world), *extra])
                )
    shape = f"{args.worlds} worlds x {args.trajectories_per_world} x {args.steps}"
    print(f"{frames} frames ({shape}), median of {args.repeats}")
    ref = float(np.median(walls[next(iter(variants))]))
    for name, w in walls.items():
        median = float(np.median(w))
        runs = ", ".join(f"{frames / x:.1f}" for x in w)
        print(f"{name:40s} {frames / median:6.1f} frames/s  ({ref / median:.2f}x the reference; runs {runs})")


if __name__ == "__main__":
    main()
