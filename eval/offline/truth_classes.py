"""What each cell of a world truly is, for scoring learned maps against it (never for training them).

A map that scores well on average can still miss the one hazard that strands a robot, so map quality is
reported per class. The classes follow the hazards' physics (docs/terrain.md): reeds and shallow mud slow
the robot but can be driven; deep mud, banks beyond the climb limit, shrubs, trunks, buildings, walls and the
boundary fence cannot. Banks and trunks under a crown cannot be seen from above at all, and walls and the fence
are a cell or two thick, which is why each is kept apart rather than folded into one "untraversable" figure.
"""

from __future__ import annotations

import dataclasses
from enum import IntEnum
from typing import Any

import numpy as np

from hybridnav.errors import HybridnavError
from hybridnav.sim.rough import HAZARD_DEEP_MUD, HAZARD_TALL_GRASS, HAZARD_TERRAIN
from hybridnav.sim.terrain import Ground, Layout, rasterize_footprints
from hybridnav.types import RasterMap

LETHAL_COST = 0.99  # cost-grid values at or above this cannot be crossed (the explorer's threshold)


class TerrainClass(IntEnum):
    """Per-cell truth classes; a later class overrides an earlier one where both apply."""

    OPEN = 0  # grass, dirt and gravel paths
    REEDS = 1  # tall grass with reed clumps: looks like a wall to depth, drivable
    SHALLOW_MUD = 2  # slow, drivable
    DEEP_MUD = 3  # looks flat, the robot sinks in
    BANK = 4  # slope beyond the climb limit or a step it cannot climb
    SHRUB = 5
    TRUNK = 6
    BUILDING = 7
    WALL = 8  # walls and the world's boundary fence: a cell or two thick, the fence on the map's edge
    OTHER_LETHAL = 9  # lethal in the cost grid but none of the above (edges of inflated footprints)


CLASS_NAMES = {
    TerrainClass.OPEN: "open ground",
    TerrainClass.REEDS: "reeds",
    TerrainClass.SHALLOW_MUD: "shallow mud",
    TerrainClass.DEEP_MUD: "deep mud",
    TerrainClass.BANK: "banks",
    TerrainClass.SHRUB: "shrubs",
    TerrainClass.TRUNK: "trunks",
    TerrainClass.BUILDING: "buildings",
    TerrainClass.WALL: "walls and fence",
    TerrainClass.OTHER_LETHAL: "other lethal",
}
TRAVERSABLE_CLASSES = (TerrainClass.OPEN, TerrainClass.REEDS, TerrainClass.SHALLOW_MUD)


def _footprints(layout: Layout, grid: RasterMap, **keep: tuple) -> np.ndarray:
    """Cells of one kind of footprint: the layout with every other kind removed, inflated as the cost grid is."""
    only = dataclasses.replace(layout, **{k: keep.get(k, ()) for k in ("trees", "bushes", "blocks")})
    return rasterize_footprints(only, grid, inflate=grid.resolution / 2)


def world_terrain_classes(world: Any) -> RasterMap:
    """TerrainClass per cell of a `mujoco-outdoor` world's cost grid (its layout, rough terrain and hazards)."""
    layout = getattr(world, "layout", None)
    if not isinstance(layout, Layout):
        raise HybridnavError(
            f"world {type(world).__name__}: has no terrain layout to score a map against; `hybridnav eval map` "
            "needs the mujoco-outdoor world"
        )
    hazards = world.hazard_grid() if getattr(world, "rough", None) is not None else None
    cost = world.cost_grid()
    return cost.with_data(terrain_classes(layout, hazards, cost))


def terrain_classes(layout: Layout, hazards: RasterMap | None, cost: RasterMap) -> np.ndarray:
    """(H, W) uint8 TerrainClass on the cost grid. `hazards` is the world's hazard grid (None on flat terrain).

    Cells the cost grid calls lethal are never left in a traversable class, and cells it calls drivable
    never in a lethal one, so the classes partition the grid the same way the main traversable/untraversable
    score does.
    """
    h, w = cost.shape
    rr, cc = np.mgrid[0:h, 0:w]
    ground = layout.ground_class(cost.pixel_to_world(np.stack([rr, cc], axis=-1)))
    out = np.full((h, w), int(TerrainClass.OPEN), dtype=np.uint8)
    out[ground == int(Ground.TALL_GRASS)] = TerrainClass.REEDS
    out[ground == int(Ground.MUD)] = TerrainClass.SHALLOW_MUD
    if hazards is not None:
        out[hazards.data == HAZARD_TALL_GRASS] = TerrainClass.REEDS
        out[hazards.data == HAZARD_DEEP_MUD] = TerrainClass.DEEP_MUD
        out[hazards.data == HAZARD_TERRAIN] = TerrainClass.BANK
    out[_footprints(layout, cost, bushes=layout.bushes)] = TerrainClass.SHRUB
    out[_footprints(layout, cost, trees=layout.trees)] = TerrainClass.TRUNK
    buildings = tuple(b for b in layout.blocks if b.kind == "building")
    out[_footprints(layout, cost, blocks=tuple(b for b in layout.blocks if b.kind != "building"))] = TerrainClass.WALL
    out[_footprints(layout, cost, blocks=buildings)] = TerrainClass.BUILDING
    lethal = np.asarray(cost.data) >= LETHAL_COST
    out[lethal & np.isin(out, TRAVERSABLE_CLASSES)] = TerrainClass.OTHER_LETHAL
    out[~lethal & ~np.isin(out, TRAVERSABLE_CLASSES)] = TerrainClass.OPEN
    return out
