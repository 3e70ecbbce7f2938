"""Front-camera frame rate, overhead-map render time and physics step time of mujoco-outdoor.

Reference runs in the same process: shadows on vs off (their measured frame times: docs/speed.md) and far-geom
culling on vs off (MuJoCo has no frustum culling, so every geom is drawn).
A frame is timed as step(render=True) minus step(render=False) on the same drive.

    MUJOCO_GL=egl .venv/bin/python benchmarks/bench_render.py [--size 200] [--frames 200] [--terrain rough]
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

from hybridnav.gl import choose_gl_backend

choose_gl_backend()

import mujoco  # noqa: E402

from hybridnav.sim.world import MujocoOutdoorWorld  # noqa: E402
from hybridnav.types import Command  # noqa: E402


def drive_ms(world: MujocoOutdoorWorld, frames: int, render: bool) -> tuple[float, float]:
    """Median wall and CPU ms per step over a fixed wandering drive from the same start.

    CPU time (all threads, llvmpipe's included) is the steadier figure on a shared machine.
    """
    world.reset(seed=0)
    wall, cpu = [], []
    for k in range(frames):
        command = Command(1.2, 0.6 * math.sin(0.05 * k))
        start, start_cpu = time.perf_counter(), time.process_time()
        world.step(command, render=render)
        wall.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
    return statistics.median(wall) * 1e3, statistics.median(cpu) * 1e3


def drawn_geoms(world: MujocoOutdoorWorld) -> int:
    """Geoms the front view actually submits to OpenGL after culling."""
    world.reset(seed=0)
    renderer = world._renderer
    cam = mujoco.MjvCamera()
    cam.type, cam.fixedcamid = mujoco.mjtCamera.mjCAMERA_FIXED, world._front_cam
    scene = mujoco.MjvScene(world.model, maxgeom=10000)
    mujoco.mjv_updateScene(world.model, world.data, renderer._option, None, cam, mujoco.mjtCatBit.mjCAT_ALL, scene)
    return int(scene.ngeom)


def variant(label: str, frames: int, **params: object) -> float:
    """Prints wall and CPU ms per frame; returns CPU ms, the figure the ratios use."""
    world = MujocoOutdoorWorld(**params)
    try:
        (wall_r, cpu_r), (wall_n, cpu_n) = drive_ms(world, frames, True), drive_ms(world, frames, False)
        frame, frame_cpu = max(wall_r - wall_n, 1e-6), max(cpu_r - cpu_n, 1e-6)
        print(
            f"{label:34s} wall {frame:7.2f} ms/frame ({1e3 / frame:6.1f} fps)  cpu {frame_cpu:7.2f} ms  "
            f"step w/o render {wall_n:5.2f} ms  geoms {world.model.ngeom} drawn {drawn_geoms(world)}"
        )
        return frame_cpu
    finally:
        world.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=float, default=200.0, help="world size in metres")
    ap.add_argument("--frames", type=int, default=200, help="frames per variant")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--terrain", choices=("flat", "rough"), default="flat")
    args = ap.parse_args()
    base = {"world_seed": args.seed, "size_m": args.size, "terrain": args.terrain}

    print(f"front camera 128x96, world {args.size:g} m ({args.terrain}), {args.frames} frames per variant (median)")
    default = variant("default (shadows off, culling on)", args.frames, **base)
    shadows = variant("shadows on, culling on", args.frames, shadows=True, **base)
    no_cull = variant("shadows off, culling off", args.frames, cull_distance_m=math.inf, **base)
    print(f"ratio shadows on / off (cpu)  {shadows / default:5.2f}x")
    print(f"ratio culling off / on (cpu)  {no_cull / default:5.2f}x")

    for resolution in (0.5, 0.25):
        world = MujocoOutdoorWorld(overhead_resolution=resolution, **base)
        start = time.perf_counter()
        overhead = world.overhead_map()
        render_s = time.perf_counter() - start
        start = time.perf_counter()
        world.cost_grid()
        cost_s = time.perf_counter() - start
        h, w = overhead.shape
        print(
            f"overhead map {w}x{h} px at {resolution} m/px: {render_s * 1e3:7.1f} ms   cost grid {cost_s * 1e3:6.1f} ms"
        )
        world.close()

    start = time.perf_counter()
    world = MujocoOutdoorWorld(**base)
    build_s = time.perf_counter() - start
    world.reset(seed=0)
    model, data = world.model, world.data
    n = 5000
    start = time.perf_counter()
    for _ in range(n):
        mujoco.mj_step(model, data)
    step_ms = (time.perf_counter() - start) / n * 1e3
    print(
        f"world build {build_s * 1e3:.0f} ms; mj_step {step_ms:.4f} ms "
        f"({world._substeps} per {world.dt} s world step); frame cpu / mj_step = {default / step_ms:.0f}x"
    )
    world.close()


if __name__ == "__main__":
    main()
