"""Data-generation frames per second against a render-only loop, same process, same world.

- reference: the world stepped at the record rate (two dt = 0.125 s steps per 4 Hz frame, the
  camera rendered on the second), with a fixed command: the floor any generator pays;
- generation: the exploration driver (goal picking, path search, following) + JPEG encoding +
  the atomic HDF5 write of the RECON file with depth: what `hybridnav data generate` does.
The ratio generation/reference says how much the data pipeline adds on top of rendering, and
the breakdown says where it goes.

    MUJOCO_GL=egl .venv/bin/python benchmarks/bench_datagen.py [--frames 400] [--size 200]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from hybridnav.data.explore import ExploreConfig, Explorer
from hybridnav.data.images import encode_jpeg
from hybridnav.data.recon import write_recon
from hybridnav.types import Command


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=400)
    parser.add_argument("--size", type=float, default=200.0, help="world size in metres")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    os.environ.setdefault("MUJOCO_GL", "egl")
    from hybridnav.sim.world import MujocoOutdoorWorld

    record_dt = ExploreConfig().record_dt
    t0 = time.perf_counter()
    world = MujocoOutdoorWorld(world_seed=args.seed, size_m=args.size, dt=record_dt / 2)
    world.reset(seed=0)
    build_s = time.perf_counter() - t0
    substeps = 2

    # Reference: render-only loop at the record rate.
    obs, _ = world.reset(seed=1)
    t0 = time.perf_counter()
    for _ in range(args.frames):
        for k in range(substeps):
            obs, _ = world.step(Command(0.6, 0.3), render=k == substeps - 1)
    render_s = time.perf_counter() - t0

    # Generation: explore + JPEG + HDF5, as `hybridnav data generate` runs it.
    explorer = Explorer(world, ExploreConfig())
    t0 = time.perf_counter()
    rec = explorer.record(args.frames, np.random.default_rng(args.seed), world_seed=args.seed)
    explore_s = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        write_recon(Path(tmp) / "bench.hdf5", rec)
        write_s = time.perf_counter() - t0
        size_mb = (Path(tmp) / "bench.hdf5").stat().st_size / 1e6
    gen_s = explore_s + write_s

    t0 = time.perf_counter()
    for _ in range(args.frames):
        encode_jpeg(obs.rgb)
    jpeg_s = time.perf_counter() - t0

    n = args.frames
    print(f"world {args.size:.0f} m, {n} frames of {world.camera.width}x{world.camera.height} at 4 Hz "
          f"(world build {build_s:.1f} s, not counted)")
    print(f"reference  render-only loop   {n / render_s:7.1f} frames/s  ({1e3 * render_s / n:6.2f} ms/frame)")
    print(f"generation explore+JPEG+HDF5  {n / gen_s:7.1f} frames/s  ({1e3 * gen_s / n:6.2f} ms/frame)")
    print(f"ratio      generation / reference = {render_s / gen_s:.2f}x throughput "
          f"({gen_s / render_s:.2f}x time)")
    driver_s = explore_s - jpeg_s - render_s  # what is left once rendering and JPEG are taken out
    print(f"breakdown  JPEG {1e3 * jpeg_s / n:.2f} ms/frame, HDF5 write {1e3 * write_s / n:.2f} ms/frame "
          f"({size_mb:.1f} MB, {1e3 * size_mb / n:.0f} kB/frame), driver (goals, path search, control) "
          f"≈ {1e3 * driver_s / n:.2f} ms/frame")
    world.close()


if __name__ == "__main__":
    main()
