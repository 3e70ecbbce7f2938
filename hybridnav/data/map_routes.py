"""Camera-free routes for GBPM's labels: hundreds of drives per world, on poses alone.

The paper learns its global map from where robots drove: "the more easily accessible areas will be covered
by a larger number of trajectories". A few camera recordings per world cover under 1% of a map, too sparse
to learn from or to validate on (docs/gbpm.md has the measurements). A route for the map needs no camera:
the recording explorer's own planner (`PlanningGrid`: the world's cost, lethal ground inflated by the robot's
radius, cheap ground preferred) lays it between two random free points, and the route is where the robot
would drive. No frame is rendered and no physics is stepped, so a world's routes cost seconds. The explorer's
carrot controller stays within a few decimetres of such a path, inside the label's robot half-width. What
GBPM learns from is only where these routes went, as it would be from a fleet's logs.

Files: DIR/map_routes/world<seed>.npz, one per world, with every route's positions concatenated (`points`,
float32 metres, world frame) and `offsets` (route r is points[offsets[r]:offsets[r + 1]]), and a `meta`
JSON string saying how they were driven, so a rerun with other settings is refused rather than mixed.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hybridnav.data.explore import ExploreConfig, PlanningGrid
from hybridnav.errors import HybridnavError
from hybridnav.io import atomic_write
from hybridnav.types import RasterMap

ROUTES_DIR = "map_routes"
FORMAT = "hybridnav-map-routes/1"


@dataclass(frozen=True)
class RouteConfig:
    """How a world's routes are driven. Goal distances are the recording explorer's defaults (8–35 m), so
    routes cross the map rather than circle a start; the cpu plan's recordings use 2–6 m goals for the local
    models' sake, which would cover a map only in blobs."""

    routes: int = 300
    goal_min: float = 8.0
    goal_max: float = 35.0

    def check(self, where: str) -> None:
        if self.routes < 1:
            raise HybridnavError(f"{where}: routes ({self.routes}) must be ≥ 1")
        if not 0.0 < self.goal_min <= self.goal_max or not math.isfinite(self.goal_max):
            raise HybridnavError(f"{where}: need 0 < goal_min ({self.goal_min}) ≤ goal_max ({self.goal_max})")


def route_file(root: Path, world_seed: int) -> Path:
    return root / ROUTES_DIR / f"world{world_seed:06d}.npz"


def drive_routes(cost: RasterMap, cfg: RouteConfig, rng: np.random.Generator) -> list[np.ndarray]:
    """`cfg.routes` drives between random free points of one world's cost grid; deterministic given rng.

    Pairs with no path (an enclosed pocket) are drawn again, up to 20 tries per route, so a world that is
    mostly walls gets fewer routes rather than a hang.
    """
    grid = PlanningGrid(cost, ExploreConfig(goal_min=cfg.goal_min, goal_max=cfg.goal_max))
    free_cells = np.argwhere(~grid.lethal)
    if len(free_cells) == 0:
        return []
    routes: list[np.ndarray] = []
    for _ in range(20 * cfg.routes):
        if len(routes) >= cfg.routes:
            break
        cell = free_cells[rng.integers(len(free_cells))] + rng.uniform(-0.5, 0.5, 2)
        start = grid.grid.pixel_to_world(cell)
        dist, angle = rng.uniform(cfg.goal_min, cfg.goal_max), rng.uniform(-math.pi, math.pi)
        goal = start + dist * np.array([math.cos(angle), math.sin(angle)])
        if not grid.free(goal):
            continue
        path = grid.plan(start, goal)
        if path is not None and len(path) >= 2:
            routes.append(path)
    return routes


def write_routes(path: Path, routes: list[np.ndarray], meta: dict[str, Any]) -> None:
    points = np.concatenate(routes).astype(np.float32) if routes else np.zeros((0, 2), np.float32)
    offsets = np.cumsum([0, *(len(r) for r in routes)]).astype(np.int64)
    text = np.array(json.dumps({"format": FORMAT, **meta}, sort_keys=True))

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as f:
            np.savez_compressed(f, points=points, offsets=offsets, meta=text)

    atomic_write(path, write)


def read_routes(path: Path) -> tuple[dict[str, Any], list[np.ndarray]]:
    """(meta, routes) of one world's file; a damaged or foreign file is one line naming it and the fix."""
    fix = f"delete it and rerun `hybridnav data routes --data {path.parent.parent}`"
    try:
        with np.load(path, allow_pickle=False) as f:
            meta = json.loads(str(f["meta"]))
            points, offsets = np.asarray(f["points"], np.float64), np.asarray(f["offsets"], np.int64)
    except (OSError, KeyError, ValueError) as exc:
        raise HybridnavError(f"{path}: not a readable map-routes file ({exc}); {fix}") from exc
    if meta.get("format") != FORMAT:
        raise HybridnavError(f"{path}: key 'format' is {meta.get('format')!r}, expected {FORMAT!r}; {fix}")
    ok = (
        points.ndim == 2
        and points.shape[1] == 2
        and offsets.ndim == 1
        and len(offsets) >= 1
        and offsets[0] == 0
        and offsets[-1] == len(points)
        and bool(np.all(np.diff(offsets) >= 0))
    )
    if not ok or not np.isfinite(points).all():
        raise HybridnavError(f"{path}: keys 'points'/'offsets' are inconsistent or not finite; {fix}")
    return meta, [points[a:b] for a, b in zip(offsets[:-1], offsets[1:])]


def route_meta(world_seed: int, world: str, world_params: dict[str, Any], cfg: RouteConfig, seed: int) -> dict:
    """What a route file must match to be reused: the world it was driven in and how."""
    return {
        "world_seed": world_seed,
        "world": world,
        "world_params": world_params,
        "seed": seed,
        "config": asdict(cfg),
    }
