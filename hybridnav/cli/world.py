"""`hybridnav world render`: look at a generated world (front RGB, depth, overhead map, cost grid)."""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from hybridnav.errors import HybridnavError

DEPTH_VIEW_MAX_M = 30.0


def depth_to_color(depth: np.ndarray) -> np.ndarray:
    """Colour-mapped BGR view of metric depth: near is warm, far is cool, sky is black."""
    finite = np.isfinite(depth)
    scaled = np.clip(np.log1p(np.where(finite, depth, 0.0)) / np.log1p(DEPTH_VIEW_MAX_M), 0.0, 1.0)
    bgr = cv2.applyColorMap((255 * (1.0 - scaled)).astype(np.uint8), cv2.COLORMAP_TURBO)
    bgr[~finite] = 0
    return bgr


def _write(path: Path, image_bgr: np.ndarray) -> None:
    if not cv2.imwrite(str(path), image_bgr):
        raise HybridnavError(f"{path}: could not write the image; check that --out is a writable directory")


def run(args: argparse.Namespace) -> int:
    from hybridnav.data.raster_io import write_raster_png
    from hybridnav.sim.world import MujocoOutdoorWorld

    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise HybridnavError(f"{out}: cannot create the output directory ({exc.strerror}); "
                             "pass a writable --out") from exc
    world = MujocoOutdoorWorld(world_seed=args.seed, size_m=args.size, overhead_resolution=args.resolution,
                               image_width=args.width, image_height=args.height)
    try:
        obs, info = world.reset(seed=args.seed)
        overhead = world.overhead_map()
        cost = world.cost_grid()
    finally:
        world.close()
    paths = {
        "front_rgb": out / "front_rgb.png",
        "depth": out / "depth.png",
        "depth_npy": out / "depth.npy",
        "overhead": out / "overhead.png",
        "overhead_grid": out / "overhead.json",
        "cost_grid": out / "cost_grid.png",
    }
    _write(paths["front_rgb"], cv2.cvtColor(obs.rgb, cv2.COLOR_RGB2BGR))
    _write(paths["depth"], depth_to_color(obs.depth))
    np.save(paths["depth_npy"], obs.depth)
    # The JSON sidecar places the map in the world, so `hybridnav gbpm predict overhead.png` needs no grid flags.
    write_raster_png(paths["overhead"], overhead, {"world_seed": args.seed, "size_m": args.size})
    _write(paths["cost_grid"], cv2.applyColorMap((255 * cost.data).astype(np.uint8), cv2.COLORMAP_INFERNO))
    x, y, yaw = info["true_pose"]
    print(f"world seed {args.seed}: {args.size:g} m, robot at ({x:.1f}, {y:.1f}) yaw {np.degrees(yaw):.0f} deg "
          f"on {info['terrain']}; overhead {overhead.shape[1]}x{overhead.shape[0]} px at {overhead.resolution} m/px")
    for name, path in paths.items():
        print(f"{name:10s} {path}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("world", help="simulated world tools")
    verbs = p.add_subparsers(dest="verb", required=True)
    r = verbs.add_parser("render", help="write front RGB, depth, overhead map and cost grid as PNG files")
    r.add_argument("--seed", type=int, default=0, help="world seed (also the episode seed of the view)")
    r.add_argument("--out", required=True, help="output directory")
    r.add_argument("--size", type=float, default=200.0, help="world size in metres (default 200)")
    r.add_argument("--resolution", type=float, default=0.25, help="overhead map resolution, m/px (default 0.25)")
    r.add_argument("--width", type=int, default=128, help="front image width (default 128)")
    r.add_argument("--height", type=int, default=96, help="front image height (default 96)")
    r.set_defaults(func=run)
