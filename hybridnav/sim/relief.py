"""Seeded ground relief for `terrain="rough"`: rolling slopes, steep knolls, ditches, graded trails.

Depth alone cannot tell a drivable slope from a bank the robot cannot climb, and a ditch is a
negative obstacle that a "points above the ground" costmap never sees, so these are the
hazards that make geometry-only planning fail outdoors (docs/terrain.md gives the figures and
their sources). The robot follows the relief kinematically: `Relief.attitude` turns the ground
under its footprint into the z, pitch and roll that the world writes into the robot's joints.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from hybridnav.distance import exact_distance
from hybridnav.sim.scene import ROBOT_HALF
from hybridnav.sim.terrain import Ground, Layout, _chaikin, box_sdf
from hybridnav.types import RasterMap

RELIEF_RESOLUTION = 0.25  # m per elevation cell: one cell is a ditch's steep edge; render cost grows as 1/res²
# Clearpath's Jackal (the RECON robot) is specified to climb grades up to 32 degrees (docs/terrain.md).
SLOPE_LIMIT_DEG = 32.0
# Static stability of a Jackal-sized box: wheel contacts 0.19 m either side and 0.20 m fore/aft of a
# centre of mass 0.20 m up (ROBOT_HALF/ROBOT_Z in scene.py) tip over at atan(half-track / cg height).
CG_HEIGHT_M = 0.20
TIP_ROLL_DEG = math.degrees(math.atan2(0.19, CG_HEIGHT_M))  # 43.5
TIP_PITCH_DEG = math.degrees(math.atan2(0.20, CG_HEIGHT_M))  # 45.0
STEP_LIMIT_M = 0.12  # a height jump across one cell the wheels (0.1 m radius) cannot climb: a ditch edge
TRAIL_GRADE_DEG = 10.0  # trails are graded to at most about this, so they stay drivable everywhere
FOOTPRINT_SAMPLES = 3  # the plane fit uses a 3 x 3 lattice over the footprint, corners included


@dataclass(frozen=True)
class Ditch:
    points: np.ndarray  # (N, 2) centreline, world frame
    width: float  # m, rim to rim
    depth: float  # m below the surrounding ground


@dataclass(frozen=True)
class Relief:
    """Elevation (float32 m, north-up, cell centres) plus the queries the world and its cost map need."""

    elevation: RasterMap
    ditches: tuple[Ditch, ...] = ()

    def height(self, xy: np.ndarray) -> np.ndarray:
        """Bilinear ground height at points (..., 2); outside the raster the edge value is held."""
        return _bilinear(self.elevation, np.asarray(xy, dtype=np.float64))

    def gradient(self, xy: np.ndarray) -> np.ndarray:
        """(..., 2) dz/dx, dz/dy by central differences of `height` one cell apart."""
        xy = np.asarray(xy, dtype=np.float64)
        e = self.elevation.resolution / 2.0
        dx = (self.height(xy + (e, 0.0)) - self.height(xy - (e, 0.0))) / (2 * e)
        dy = (self.height(xy + (0.0, e)) - self.height(xy - (0.0, e))) / (2 * e)
        return np.stack([dx, dy], axis=-1)

    def slope_deg(self, xy: np.ndarray) -> np.ndarray:
        g = self.gradient(xy)
        return np.degrees(np.arctan(np.hypot(g[..., 0], g[..., 1])))

    def attitude(self, x: float, y: float, yaw: float) -> tuple[float, float, float]:
        """(z, pitch, roll) of a rigid chassis resting on the ground under its footprint.

        A least-squares plane through a lattice over the footprint stands in for the four wheels:
        it is what a suspension-less chassis settles on, and it lets a ditch edge under the front
        half pitch the robot nose-down. pitch > 0 is nose up, roll > 0 is the left side up;
        z is the plane's height under the centre.
        """
        c, s = math.cos(yaw), math.sin(yaw)
        u, v = _LATTICE[:, 0], _LATTICE[:, 1]
        pts = np.column_stack([x + c * u - s * v, y + s * u + c * v])
        h = self.height(pts)
        coef = _FIT @ h  # z0, dz/du, dz/dv
        norm = math.sqrt(1.0 + coef[1] ** 2 + coef[2] ** 2)
        return float(coef[0]), float(math.atan(coef[1])), float(math.asin(coef[2] / norm))

    def step_height(self) -> np.ndarray:
        """Per-cell largest height jump to a 4-neighbour (m): large across a ditch's edge."""
        z = self.elevation.data
        jump = np.zeros_like(z)
        dv, dh = np.abs(np.diff(z, axis=0)), np.abs(np.diff(z, axis=1))
        jump[:-1] = np.maximum(jump[:-1], dv)
        jump[1:] = np.maximum(jump[1:], dv)
        jump[:, :-1] = np.maximum(jump[:, :-1], dh)
        jump[:, 1:] = np.maximum(jump[:, 1:], dh)
        return jump

    def slope_raster(self) -> np.ndarray:
        """Per-cell slope (deg) from the elevation's central differences."""
        gy, gx = np.gradient(self.elevation.data.astype(np.float64), self.elevation.resolution)
        return np.degrees(np.arctan(np.hypot(gx, gy))).astype(np.float32)

    def terrain_hazard(self) -> np.ndarray:
        """Cells the robot cannot cross: slopes beyond the climb limit, or a step it cannot climb."""
        return (self.slope_raster() > SLOPE_LIMIT_DEG) | (self.step_height() > STEP_LIMIT_M)


def _footprint_lattice() -> np.ndarray:
    """(9, 2) robot-frame points (forward, left) over the chassis footprint, corners included."""
    t = np.linspace(-1.0, 1.0, FOOTPRINT_SAMPLES)
    uu, vv = np.meshgrid(t * ROBOT_HALF[0], t * ROBOT_HALF[1], indexing="ij")
    return np.column_stack([uu.ravel(), vv.ravel()])


_LATTICE = _footprint_lattice()
_FIT = np.linalg.pinv(np.column_stack([np.ones(len(_LATTICE)), _LATTICE]))  # least-squares plane, precomputed


def _bilinear(grid: RasterMap, xy: np.ndarray) -> np.ndarray:
    rc = grid.world_to_pixel(xy) - 0.5  # continuous index of cell centres
    h, w = grid.shape
    r = np.clip(rc[..., 0], 0.0, h - 1.0)
    c = np.clip(rc[..., 1], 0.0, w - 1.0)
    r0 = np.minimum(np.floor(r).astype(np.int64), h - 2)
    c0 = np.minimum(np.floor(c).astype(np.int64), w - 2)
    fr, fc = r - r0, c - c0
    z = grid.data
    top = z[r0, c0] * (1 - fc) + z[r0, c0 + 1] * fc
    bottom = z[r0 + 1, c0] * (1 - fc) + z[r0 + 1, c0 + 1] * fc
    return (top * (1 - fr) + bottom * fr).astype(np.float64)


def _octaves(rng: np.random.Generator, n: int, size_m: float) -> np.ndarray:
    """Rolling ground: smooth noise summed over wavelengths (m) with amplitudes (m) that keep most of
    the ground well under the climb limit; the steep ground comes from knolls and ditches instead."""
    z = np.zeros((n, n), dtype=np.float32)
    for wavelength, amplitude in ((60.0, 1.4), (24.0, 0.45), (9.0, 0.1), (3.5, 0.02)):
        cells = max(2, int(round(size_m / wavelength)))
        coarse = rng.standard_normal((cells + 1, cells + 1)).astype(np.float32)
        z += amplitude * cv2.resize(coarse, (n, n), interpolation=cv2.INTER_CUBIC)
    return z


def _smoothstep(t: np.ndarray) -> np.ndarray:
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _distance_m(mask: np.ndarray, res: float) -> np.ndarray:
    """Distance (m) from each cell to the nearest cell where mask is False (0 outside the mask)."""
    return cv2.distanceTransform(mask.astype(np.uint8), cv2.DIST_L2, 5).astype(np.float32) * res


def _knolls(rng: np.random.Generator, n: int, size_m: float, res: float) -> np.ndarray:
    """Raised knolls and terraces 1-2.5 m high whose banks (1.5-2.5 m wide) exceed the climb limit."""
    field = cv2.resize(
        rng.standard_normal((max(2, int(size_m / 12.0)) + 1,) * 2).astype(np.float32),
        (n, n),
        interpolation=cv2.INTER_CUBIC,
    )
    mask = field > np.quantile(field[::5, ::5], 0.93)
    height = float(rng.uniform(1.0, 2.5))
    bank = float(rng.uniform(1.5, 2.5))
    return height * _smoothstep(_distance_m(mask, res) / bank)


def _make_ditches(rng: np.random.Generator, layout: Layout) -> list[Ditch]:
    """A few straight-ish drainage ditches; they may cross each other but fade out at trails.

    Each is drawn from a point in the inner world outwards both ways and cut where it would leave
    the inner world, so no ditch hugs the boundary fence.
    """
    half = layout.half
    inner = half - 8.0
    count = max(1, int(round(layout.size_m**2 / 2500.0)))
    ditches = []
    for _ in range(count):
        centre = rng.uniform(-0.5 * inner, 0.5 * inner, 2)
        heading = rng.uniform(-math.pi, math.pi)
        length = float(rng.uniform(0.3, 0.6)) * layout.size_m
        t = np.linspace(-length / 2, length / 2, 7)[:, None]
        ctrl = centre + t * np.array([math.cos(heading), math.sin(heading)])
        normal = np.array([-math.sin(heading), math.cos(heading)])
        ctrl = ctrl + rng.normal(0.0, 0.05 * length, len(ctrl))[:, None] * normal
        width, depth = float(rng.uniform(1.0, 2.0)), float(rng.uniform(0.5, 1.0))
        ctrl = ctrl[np.abs(ctrl).max(axis=1) < inner]
        if len(ctrl) >= 2:
            ditches.append(Ditch(_chaikin(ctrl), width, depth))
    return ditches


def _line_distance(grid: RasterMap, poly: np.ndarray) -> np.ndarray:
    """Distance (m) from every cell centre to a polyline, through a rasterised line and a distance
    transform: exact to about half a cell, and independent of the cell count times segment count."""
    shift = 4
    canvas = np.full(grid.shape, 255, dtype=np.uint8)
    rc = grid.world_to_pixel(poly) - 0.5
    pts = np.round(rc[:, ::-1] * (1 << shift)).astype(np.int32)
    cv2.polylines(canvas, [pts], False, 0, 1, cv2.LINE_8, shift)
    return (exact_distance(canvas) * grid.resolution).astype(np.float32)


def _trail_distance(layout: Layout, grid: RasterMap) -> np.ndarray:
    """Distance (m) from cell centres to the nearest trail edge (negative on a trail)."""
    d = np.full(grid.shape, np.inf, dtype=np.float32)
    for path in layout.paths:
        d = np.minimum(d, _line_distance(grid, path.points) - path.width / 2)
    return d


def _grade_trails(z: np.ndarray, trail_d: np.ndarray, res: float) -> np.ndarray:
    """Blend a heavily smoothed copy of the ground along the trails, like a graded road bed; where the
    trail cuts through a knoll this leaves a cutting with banks beside it, as real trails have."""
    sigma = 8.0 / res
    graded = cv2.GaussianBlur(z, (0, 0), sigma)
    graded = cv2.GaussianBlur(graded, (0, 0), sigma)
    w = 1.0 - _smoothstep((trail_d - 1.0) / 3.0)  # 1 on the trail and 1 m beside it, 0 beyond 4 m
    return (w * graded + (1.0 - w) * z).astype(np.float32)


def _carve_ditches(z: np.ndarray, grid: RasterMap, ditches: list[Ditch], trail_d: np.ndarray) -> np.ndarray:
    """Cut each ditch with a flat bottom and near-vertical edges one cell wide, fading out near trails
    (a culvert), so every trail stays drivable."""
    cut = np.zeros_like(z)
    fade = _smoothstep((trail_d - 1.0) / 2.5)
    for d in ditches:
        dist = _line_distance(grid, d.points)
        profile = np.clip((d.width / 2 - dist) / grid.resolution + 0.5, 0.0, 1.0)
        cut = np.maximum(cut, d.depth * profile)
    return z - (cut * fade).astype(np.float32)


def _level_deep_mud(z: np.ndarray, mud: np.ndarray, res: float) -> np.ndarray:
    """Standing water and deep mud lie level: each patch takes its low point's height, and the ground
    around it eases down to that level over 3 m so the patch sits in a shallow hollow."""
    count, labels, stats, _ = cv2.connectedComponentsWithStats(mud.astype(np.uint8), connectivity=8)
    out = z.copy()
    pad = int(math.ceil(3.0 / res)) + 1
    h, w = z.shape
    for k in range(1, count):
        x0, y0, bw, bh = stats[k, :4]
        r0, r1, c0, c1 = max(y0 - pad, 0), min(y0 + bh + pad, h), max(x0 - pad, 0), min(x0 + bw + pad, w)
        patch = labels[r0:r1, c0:c1] == k
        win = out[r0:r1, c0:c1]
        level = float(np.quantile(win[patch], 0.1))
        near = cv2.distanceTransform((~patch).astype(np.uint8), cv2.DIST_L2, 5) * res
        blend = _smoothstep(near / 3.0)
        out[r0:r1, c0:c1] = np.where(near < 3.0, level + (win - level) * blend, win)
    return out.astype(np.float32)


def _taper_edges(z: np.ndarray, centres: np.ndarray, layout: Layout) -> np.ndarray:
    """Ease the ground to its mean level over the outer 12 m, so the boundary fence stands on the flat."""
    edge = layout.half - np.abs(centres).max(axis=-1)
    mean = float(z.mean())
    return (mean + (z - mean) * _smoothstep((edge - 1.0) / 12.0)).astype(np.float32)


def _pads(z: np.ndarray, centres: np.ndarray, layout: Layout) -> np.ndarray:
    """Level pads under buildings and walls, so none of them floats or sinks on a slope."""
    out = z
    for b in layout.blocks:
        if b.kind == "boundary":
            continue
        d = box_sdf(centres, np.array([b.x, b.y, b.half_x, b.half_y, b.yaw]))
        inside = d < 0.5
        if not inside.any():
            continue
        level = float(np.median(out[inside]))
        w = _smoothstep((d - 0.5) / 3.0)
        out = level + (out - level) * w
    return out.astype(np.float32)


def generate_relief(layout: Layout, seed_tag: int = 0x2E11EF) -> Relief:
    """The relief for one layout; the layout's ground raster must already hold its DEEP_MUD patches."""
    res = RELIEF_RESOLUTION
    rng = np.random.default_rng([layout.seed, seed_tag])
    n = int(math.ceil(layout.size_m / res - 1e-9))
    grid = RasterMap(np.zeros((n, n), dtype=np.float32), res, -layout.half, layout.half)
    rr, cc = np.mgrid[0:n, 0:n]
    centres = grid.pixel_to_world(np.stack([rr, cc], axis=-1))
    z = _octaves(rng, n, layout.size_m) + _knolls(rng, n, layout.size_m, res)
    z = _taper_edges(z, centres, layout)
    trail_d = _trail_distance(layout, grid)
    z = _grade_trails(z, trail_d, res)
    ditches = _make_ditches(rng, layout)
    z = _carve_ditches(z, grid, ditches, trail_d)
    mud = layout.ground.sample(centres, outside=0.0) == int(Ground.DEEP_MUD)
    z = _level_deep_mud(z, mud, res)
    z = _pads(z, centres, layout)
    return Relief(grid.with_data(z.astype(np.float32)), tuple(ditches))
