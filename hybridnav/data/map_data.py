"""`hybridnav data routes`: map routes for every world of a generated data directory, and for extra worlds.

Each world is built once: its cost grid lays the routes (hybridnav.data.map_routes) and its overhead map is
rendered into the cache GBPM reads (hybridnav.data.coverage_worlds), so training builds no world again.
Extra worlds carry routes and an overhead map but no camera recording: a GBPM label costs seconds per world,
so the map can learn from more terrain than the local models' recordings cover. Their seeds continue the
data directory's own sequence (world_seed(seed, worlds + k)), so they are distinct from every recorded world
and from other data seeds.

Resumable: a world's file is written atomically once its routes are driven, and its randomness depends on
(seed, world seed) alone, so a rerun drives exactly the missing worlds; a file driven with other settings is
refused rather than mixed in.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from hybridnav.data.coverage_worlds import cache_overhead, cached_overhead
from hybridnav.data.generate import MANIFEST, WORLDS_PER_SEED, read_manifest, world_seed
from hybridnav.data.map_routes import RouteConfig, drive_routes, read_routes, route_file, route_meta, write_routes
from hybridnav.errors import HybridnavError
from hybridnav.interfaces import World
from hybridnav.progress import bar

ROUTE_STREAM = 0x40A7E5  # the routes' random stream, apart from the recordings'


def route_world_seeds(manifest: dict[str, Any], extra_worlds: int) -> list[int]:
    """The recorded worlds' seeds, then `extra_worlds` more from the same sequence."""
    seed, recorded = int(manifest["seed"]), [int(w["seed"]) for w in manifest["worlds"]]
    first = len(manifest["worlds"])
    if first + extra_worlds > WORLDS_PER_SEED:
        raise HybridnavError(
            f"--extra-worlds {extra_worlds}: {first} recorded + {extra_worlds} extra worlds exceed the "
            f"{WORLDS_PER_SEED} world seeds of one data seed; use fewer"
        )
    return [*recorded, *(world_seed(seed, first + k) for k in range(extra_worlds))]


def generate_routes(
    root: Path, cfg: RouteConfig, extra_worlds: int, make_world: Callable[[int], World] | None = None
) -> dict[str, int]:
    """Drive (or finish driving) every world's routes; returns counts of worlds driven and kept."""
    from hybridnav.registry import create

    cfg.check("hybridnav data routes")
    manifest = read_manifest(root) if root.is_dir() else None
    if manifest is None:
        raise HybridnavError(f"{root / MANIFEST}: missing; pass a directory written by `hybridnav data generate`")
    if not isinstance(manifest.get("world"), str) or "seed" not in manifest:
        raise HybridnavError(
            f"{root / MANIFEST}: keys 'world' and 'seed' are missing, so there is no world to drive routes in "
            "(imported recordings give GBPM their own tracks); run `hybridnav train gbpm` on the directory as it is"
        )
    params = dict(manifest.get("world_params", {}))
    build = make_world or (lambda ws: create("world", manifest["world"], **{**params, "world_seed": ws}))
    seeds = route_world_seeds(manifest, extra_worlds)
    counts = {"driven": 0, "kept": 0}
    progress = bar("map routes", total=len(seeds), unit="world")
    for ws in seeds:
        path, meta = route_file(root, ws), route_meta(ws, manifest["world"], params, cfg, int(manifest["seed"]))
        if path.is_file():
            stored, _ = read_routes(path)
            if {k: stored.get(k) for k in meta} != meta:
                raise HybridnavError(
                    f"{path}: driven with other settings than this run's (routes, goals or world); rerun with "
                    f"the same settings, or delete {path.parent} to drive them again"
                )
            counts["kept"] += 1
        else:
            world = build(ws)
            try:
                routes = drive_routes(world.cost_grid(), cfg, np.random.default_rng([ws, ROUTE_STREAM]))
                if cached_overhead(root, manifest, ws) is None:
                    cache_overhead(root, manifest, ws, world, routes)
            finally:
                getattr(world, "close", lambda: None)()
            write_routes(path, routes, meta)
            counts["driven"] += 1
        progress.update(1)
    progress.close()
    return counts
