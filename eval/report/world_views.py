"""What a generated world looks like (`hybridnav world render`): front RGB, depth, the overhead map, the cost grid,
the hazards, and the camera facing each kind of hazard."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np

from hybridnav.errors import HybridnavError
from hybridnav.outputs import check_output_dir

DEPTH_VIEW_MAX_M = 30.0
# Hazard codes (hybridnav.sim.rough) as BGR: none, tall grass / reeds, deep mud / water, steep slope / ditch edge.
HAZARD_BGR = np.array([[40, 40, 40], [60, 200, 230], [200, 90, 30], [40, 40, 230]], dtype=np.uint8)
HAZARD_VIEW_M = 5.0  # how far from a hazard the hazard views stand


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


def _hazard_views(world: object, hazard: object) -> np.ndarray | None:
    """Front RGB beside depth, one row per hazard code found, each seen from HAZARD_VIEW_M away.

    A random start rarely faces a hazard, so these views are what shows how reeds, deep mud
    and ditches look to the camera; returns None when no hazard has a free viewpoint.
    """
    rng = np.random.default_rng(0)
    rows = []
    for code in (1, 2, 3):
        cells = np.argwhere(hazard.data == code)
        for i in rng.permutation(len(cells))[:300]:
            target = hazard.pixel_to_world(cells[i])
            bearing = rng.uniform(-math.pi, math.pi)
            start = target + HAZARD_VIEW_M * np.array([math.cos(bearing), math.sin(bearing)])
            line = start + np.linspace(0.0, 1.0, 20)[:, None] * (target - start)
            if world.is_free(start[None])[0] and world.layout.clearance(line).min() > 0.3:
                obs, _ = world.reset(options={"start": (start[0], start[1], bearing + math.pi)})
                rows.append(np.hstack([cv2.cvtColor(obs.rgb, cv2.COLOR_RGB2BGR), depth_to_color(obs.depth)]))
                break
    return np.vstack(rows) if rows else None


def render_world(
    out: str | Path,
    seed: int = 0,
    size: float = 200.0,
    resolution: float = 0.25,
    width: int = 128,
    height: int = 96,
    terrain: str = "rough",
) -> dict[str, Path]:
    """`hybridnav world render`: the views of world `seed` written into `out`, printed; returns their paths."""
    from hybridnav.data.raster_io import write_raster_png
    from hybridnav.sim.world import MujocoOutdoorWorld

    out = check_output_dir(out)
    out.mkdir(parents=True, exist_ok=True)
    world = MujocoOutdoorWorld(
        world_seed=seed,
        size_m=size,
        overhead_resolution=resolution,
        image_width=width,
        image_height=height,
        terrain=terrain,
    )
    try:
        obs, info = world.reset(seed=seed)
        overhead = world.overhead_map()
        cost = world.cost_grid()
        hazard = world.hazard_grid()
        views = _hazard_views(world, hazard) if terrain != "flat" else None
    finally:
        world.close()
    paths = {
        "front_rgb": out / "front_rgb.png",
        "depth": out / "depth.png",
        "depth_npy": out / "depth.npy",
        "overhead": out / "overhead.png",
        "overhead_grid": out / "overhead.json",
        "cost_grid": out / "cost_grid.png",
        "hazard_grid": out / "hazard_grid.png",
    }
    if views is not None:
        paths["hazard_views"] = out / "hazard_views.png"
        _write(paths["hazard_views"], views)
    _write(paths["front_rgb"], cv2.cvtColor(obs.rgb, cv2.COLOR_RGB2BGR))
    _write(paths["depth"], depth_to_color(obs.depth))
    np.save(paths["depth_npy"], obs.depth)
    # The JSON sidecar places the map in the world, so `hybridnav gbpm predict overhead.png` needs no grid flags.
    write_raster_png(paths["overhead"], overhead, {"world_seed": seed, "size_m": size})
    _write(paths["cost_grid"], cv2.applyColorMap((255 * cost.data).astype(np.uint8), cv2.COLORMAP_INFERNO))
    _write(paths["hazard_grid"], HAZARD_BGR[hazard.data])
    x, y, yaw = info["true_pose"]
    print(
        f"world seed {seed} ({terrain}): {size:g} m, robot at ({x:.1f}, {y:.1f}) "
        f"yaw {np.degrees(yaw):.0f} deg on {info['terrain']}; overhead {overhead.shape[1]}x{overhead.shape[0]} px "
        f"at {overhead.resolution} m/px"
    )
    for name, path in paths.items():
        print(f"{name:10s} {path}")
    return paths
