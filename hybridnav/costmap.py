"""Probability map → cost map (cost per metre), inflation, exact segment integrals, Nav2 export.

Transform (`CostTransform`): cost per metre = 1 + w·(−log p), lethal (np.inf) where p < p_lethal.
Why −log p rather than 1 − p: the integral of −log p along a route is −log of the product of the
per-metre traversal probabilities, so minimising it picks the route most likely to be passable
everywhere (independent cells), and a nearly-impossible cell (p → 0) costs without bound instead of
at most 1. The constant 1 is the path-length term: a fully traversable map (p = 1) gives pure
length. Edge values: p = 1 → 1 (base), p < p_lethal (p = 0 included) → np.inf; the largest finite
cost is 1 + w·(−log p_lethal). The lethal threshold is low (0.05 by default) because a GBPM trained on
trajectory coverage is unsure, not certain, about terrain nobody drove on; only confident "no"
is treated as a wall.

Exact integrals (`CostField`): the map is piecewise constant (nearest cell, as `RasterMap.sample`),
so a straight segment's integral is Σ cost(cell)·(length inside cell). A compiled grid traversal
(Amanatides–Woo) visits exactly the crossed cells, so there is no sampling error and no lethal cell
is missed between samples; it is compiled because a numpy version (crossing parameters, sort, one gather)
was tens of times slower per call and bounded how many edges OMPL could try (docs/speed.md, "Costs the code
is built around").
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numba
import numpy as np

from hybridnav.distance import exact_distance
from hybridnav.errors import HybridnavError
from hybridnav.types import GeoReference, RasterMap

# Nav2 costmap_2d values.
NAV2_FREE = 0
NAV2_MAX_SCALED = 252
NAV2_INSCRIBED = 253
NAV2_LETHAL = 254
NAV2_UNKNOWN = 255


def cost_to_probability(cost: np.ndarray, where: str) -> np.ndarray:
    """1 − cost, clipped to [0, 1] so costs ≥ 1 (lethal) map to exactly 0; NaN is refused."""
    cost = np.asarray(cost, dtype=np.float32)
    if cost.ndim != 2:
        raise HybridnavError(f"{where}: cost grid must be 2-D (H, W), got shape {cost.shape}")
    if not np.isfinite(cost).all():
        raise HybridnavError(f"{where}: cost grid has NaN or inf cells; the world must give costs in [0, 1]")
    return np.clip(1.0 - cost, 0.0, 1.0)


@dataclass(frozen=True)
class CostTransform:
    """p ∈ [0, 1] (1 = traversable hint) → cost per metre; see the module docstring for the choice."""

    weight: float = 1.0
    p_lethal: float = 0.05

    def __post_init__(self) -> None:
        if not (self.weight >= 0.0 and math.isfinite(self.weight)):
            raise HybridnavError(f"cost transform: weight must be a finite number >= 0, got {self.weight}")
        if not 0.0 <= self.p_lethal < 1.0:
            raise HybridnavError(f"cost transform: p_lethal must be in [0, 1), got {self.p_lethal}")

    @property
    def max_cost(self) -> float:
        """Largest finite cost per metre (just above the lethal threshold)."""
        return 1.0 + self.weight * -math.log(max(self.p_lethal, 1e-6))

    def cost(self, p: np.ndarray) -> np.ndarray:
        p = np.asarray(p, dtype=np.float64)
        out = 1.0 + self.weight * -np.log(np.clip(p, max(self.p_lethal, 1e-6), 1.0))
        out[p < self.p_lethal] = np.inf
        out[p <= 0.0] = np.inf  # p = 0 is lethal even with p_lethal = 0
        return out

    def __call__(self, prob: RasterMap, where: str = "probability map") -> RasterMap:
        data = np.asarray(prob.data)
        if data.ndim != 2:
            raise HybridnavError(f"{where}: probability map must be 2-D (H, W), got shape {data.shape}")
        bad = ~np.isfinite(data)
        if bad.any():
            raise HybridnavError(
                f"{where}: {int(bad.sum())} cells are NaN/inf; a probability map must be finite "
                "in [0, 1] (fill unknown cells, e.g. with 0.5, before planning)"
            )
        if data.min() < -1e-6 or data.max() > 1 + 1e-6:
            raise HybridnavError(
                f"{where}: values span [{data.min():.3g}, {data.max():.3g}], expected "
                "probabilities in [0, 1]; pass the global model's output, not logits or an image"
            )
        return prob.with_data(self.cost(data))


def cost_from_true_cost(cost_grid: RasterMap, transform: CostTransform | None = None) -> RasterMap:
    """The world's ground-truth cost in [0, 1] (1 lethal) as planner cost: p = 1 − cost, then the transform."""
    prob = cost_to_probability(cost_grid.data, "world cost_grid")
    return (transform or CostTransform())(cost_grid.with_data(prob), "world cost_grid")


def cells_to_lethal(lethal: np.ndarray) -> np.ndarray:
    """Cells from each cell centre to the nearest lethal cell centre, exact Euclidean (inf when none is lethal).

    The one distance transform of planning, of the episodes' difficulty and of map quality's route pairs, so all
    measure clearance alike.
    (The rough world's own free-space test, hybridnav.sim.rough.lethal_distance, keeps its 5×5-mask transform:
    it decides where generated episodes start, and changing it would move every generated world's starts.)"""
    return exact_distance((~lethal).astype(np.uint8))  # bit-repeatable, unlike OpenCV's exact mode


def lethal_distance(cost: RasterMap) -> np.ndarray:
    """Metres from each cell centre to the nearest lethal cell centre (inf when the map has none)."""
    return cells_to_lethal(~np.isfinite(cost.data)) * cost.resolution


def inflate(
    cost: RasterMap, robot_radius: float, cost_scaling_factor: float = 10.0, inflation_radius: float | None = None
) -> RasterMap:
    """Nav2-style inflation in cost-per-metre units.

    Cells within `robot_radius` of a lethal cell become lethal (the robot's centre cannot go there);
    beyond it the cost is raised to at least c_min + (c_max − c_min)·exp(−k·(d − r)) up to
    `inflation_radius` (default: where that bonus falls below 1 % of its peak), the same decay as
    Nav2's 252·exp(−k·(d − r)) with 252 mapped to the map's cost range.
    """
    if robot_radius < 0 or cost_scaling_factor <= 0:
        raise HybridnavError(
            f"inflate: need robot_radius >= 0 and cost_scaling_factor > 0, got {robot_radius}, {cost_scaling_factor}"
        )
    d = lethal_distance(cost)
    finite = cost.data[np.isfinite(cost.data)]
    if finite.size == 0:
        return cost.with_data(cost.data.copy())
    c_min, c_max = float(finite.min()), float(finite.max())
    if inflation_radius is None:
        inflation_radius = robot_radius + math.log(100.0) / cost_scaling_factor
    out = cost.data.astype(np.float64, copy=True)
    band = (d > robot_radius) & (d <= inflation_radius)
    bonus = c_min + (c_max - c_min) * np.exp(-cost_scaling_factor * (d[band] - robot_radius))
    out[band] = np.maximum(out[band], bonus)
    out[d <= robot_radius] = np.inf
    return cost.with_data(out)


class CostField:
    """A cost map prepared for many exact segment queries (the planners' hot path).

    Rows/cols are continuous pixel coordinates: u = (x − x_min)/res (column), v = (y_max − y)/res (row).
    """

    def __init__(self, cost: RasterMap, where: str = "cost map") -> None:
        data = np.asarray(cost.data, dtype=np.float64)
        if data.ndim != 2 or data.size == 0:
            raise HybridnavError(f"{where}: cost map must be a non-empty 2-D array, got shape {data.shape}")
        if np.isnan(data).any() or (data < 0).any():
            raise HybridnavError(
                f"{where}: cost map has NaN or negative cells; costs must be >= 0 "
                "with np.inf for lethal (build it with hybridnav.costmap.CostTransform)"
            )
        self.map = cost
        self.data = data
        self.lethal = ~np.isfinite(data)
        self.h, self.w = data.shape
        self.res = float(cost.resolution)
        self.x_min, self.y_max = float(cost.x_min), float(cost.y_max)
        self.x_max = self.x_min + self.w * self.res
        self.y_min = self.y_max - self.h * self.res
        finite = data[~self.lethal]
        self.min_cost = float(finite.min()) if finite.size else math.inf
        segment_integral(data, 0.0, 0.0, 0.0, 0.0, self.res)  # load the compiled kernel before any timing

    def inside(self, x: float, y: float) -> bool:
        return self.x_min <= x < self.x_max and self.y_min < y <= self.y_max

    def cell(self, x: float, y: float) -> tuple[int, int]:
        r = min(max(int(math.floor((self.y_max - y) / self.res)), 0), self.h - 1)
        c = min(max(int(math.floor((x - self.x_min) / self.res)), 0), self.w - 1)
        return r, c

    def state_free(self, x: float, y: float) -> bool:
        if not self.inside(x, y):
            return False
        r, c = self.cell(x, y)
        return not self.lethal[r, c]

    def endpoint_problem(self, name: str, p: np.ndarray) -> str | None:
        """Why a route cannot start or end at p (off the map, or in a lethal cell), or None when it can."""
        if not self.inside(float(p[0]), float(p[1])):
            return f"{name} {np.asarray(p).tolist()} is outside the map {self.map.extent}"
        if self.lethal[self.cell(float(p[0]), float(p[1]))]:
            return f"{name} {np.asarray(p).tolist()} is in a lethal cell"
        return None

    def endpoints_problem(self, start: np.ndarray, goal: np.ndarray) -> str | None:
        """The first of the start's and the goal's endpoint_problem, or None when a route may join them."""
        return self.endpoint_problem("start", start) or self.endpoint_problem("goal", goal)

    def uv(self, xy: np.ndarray) -> np.ndarray:
        """Continuous (col, row) pixel coordinates of world points (N, 2)."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        return np.stack([(xy[:, 0] - self.x_min) / self.res, (self.y_max - xy[:, 1]) / self.res], axis=1)

    def segment_cost(self, x0: float, y0: float, x1: float, y1: float) -> float:
        """∫ cost ds along the segment (np.inf when it crosses a lethal cell over a positive length)."""
        return segment_integral(
            self.data,
            (x0 - self.x_min) / self.res,
            (self.y_max - y0) / self.res,
            (x1 - self.x_min) / self.res,
            (self.y_max - y1) / self.res,
            self.res,
        )

    def segment_free(self, x0: float, y0: float, x1: float, y1: float) -> bool:
        if not (self.inside(x0, y0) and self.inside(x1, y1)):
            return False
        if x0 == x1 and y0 == y1:
            return not self.lethal[self.cell(x0, y0)]
        return math.isfinite(self.segment_cost(x0, y0, x1, y1))

    def path_cost(self, waypoints: np.ndarray) -> float:
        """Exact integral along a polyline; inf if it leaves the map or crosses a lethal cell."""
        pts = np.asarray(waypoints, dtype=np.float64).reshape(-1, 2)
        if len(pts) == 0 or not self.map.contains(pts).all():
            return math.inf
        if len(pts) == 1:
            return math.inf if self.lethal[self.cell(float(pts[0, 0]), float(pts[0, 1]))] else 0.0
        return float(_polyline_integral(self.data, self.uv(pts), self.res))


@numba.njit(cache=True, nogil=True, inline="always")
def _axis_walk(p0: float, cell: int, d: float) -> tuple[int, float, float]:
    """One axis of the cell traversal: (cell step, segment fraction per cell, fraction to the first border)."""
    if d > 0:
        return 1, 1.0 / d, (cell + 1 - p0) / d
    if d < 0:
        return -1, -1.0 / d, (p0 - cell) / -d
    return 0, math.inf, math.inf


@numba.njit(cache=True, nogil=True)
def segment_integral(data: np.ndarray, u0: float, v0: float, u1: float, v1: float, res: float) -> float:
    """Amanatides–Woo traversal: visit each cell the segment crosses with the length inside it.

    u is the column and v the row coordinate in pixels. Cells touched at a single point (the segment
    passing exactly through a corner) have zero length and are skipped, as in the exact integral.
    """
    h, w = data.shape
    du, dv = u1 - u0, v1 - v0
    length = math.hypot(du, dv) * res
    if length == 0.0:
        return 0.0
    c = min(max(int(math.floor(u0)), 0), w - 1)
    r = min(max(int(math.floor(v0)), 0), h - 1)
    step_c, dt_c, t_c = _axis_walk(u0, c, du)
    step_r, dt_r, t_r = _axis_walk(v0, r, dv)
    t = 0.0
    total = 0.0
    while True:
        t_next = min(t_c, t_r, 1.0)
        if t_next - t > 1e-12:
            value = data[r, c]
            if not math.isfinite(value):
                return math.inf
            total += value * (t_next - t)
        if t_next >= 1.0:
            break
        if t_c < t_r:
            c += step_c
            t_c += dt_c
        elif t_r < t_c:
            r += step_r
            t_r += dt_r
        else:
            c += step_c
            r += step_r
            t_c += dt_c
            t_r += dt_r
        c = min(max(c, 0), w - 1)
        r = min(max(r, 0), h - 1)
        t = t_next
    return total * length


@numba.njit(cache=True, nogil=True)
def _polyline_integral(data: np.ndarray, uv: np.ndarray, res: float) -> float:
    total = 0.0
    for i in range(uv.shape[0] - 1):
        total += segment_integral(data, uv[i, 0], uv[i, 1], uv[i + 1, 0], uv[i + 1, 1], res)
        if not math.isfinite(total):
            return math.inf
    return total


# ---------------------------------------------------------------- Nav2 export


def to_nav2_values(
    cost: RasterMap,
    robot_radius: float = 0.0,
    unknown: np.ndarray | None = None,
    scale: tuple[float, float] | None = None,
) -> tuple[np.ndarray, tuple[float, float]]:
    """uint8 costmap_2d values: 0 free (cost ≤ lo), 1..252 linear in (lo, hi], 253 inscribed, 254 lethal, 255 unknown.

    `scale` = (lo, hi) in cost per metre, default the map's finite range; returned so a reader can invert it.
    253 marks free cells within `robot_radius` of a lethal one, so export the map before `inflate`
    (which makes those cells lethal) to keep Nav2's inscribed/lethal distinction.
    """
    data = np.asarray(cost.data, dtype=np.float64)
    lethal = ~np.isfinite(data)
    finite = data[~lethal]
    lo, hi = scale if scale is not None else ((float(finite.min()), float(finite.max())) if finite.size else (1.0, 1.0))
    span = hi - lo if hi > lo else 1.0
    scaled = np.ceil(NAV2_MAX_SCALED * np.clip((np.where(lethal, lo, data) - lo) / span, 0.0, 1.0))
    out = scaled.astype(np.uint8)
    if robot_radius > 0:
        out[(lethal_distance(cost) <= robot_radius) & ~lethal] = NAV2_INSCRIBED
    out[lethal] = NAV2_LETHAL
    if unknown is not None:
        if unknown.shape != data.shape:
            raise HybridnavError(f"Nav2 export: unknown mask shape {unknown.shape} differs from the map {data.shape}")
        out[unknown.astype(bool)] = NAV2_UNKNOWN
    return out, (lo, hi)


def save_nav2(
    cost: RasterMap,
    path: str | Path,
    robot_radius: float = 0.0,
    unknown: np.ndarray | None = None,
    scale: tuple[float, float] | None = None,
) -> Path:
    """Write `<stem>.png` + `<stem>.yaml` like a Nav2 map_server map (mode raw), keeping the georeference.

    The YAML's values are written as JSON (valid YAML) so it reads back without a YAML dependency;
    `origin` is the lower-left corner as map_server expects, `cost_scale` and `georef` are extras.
    """
    path = Path(path)
    values, (lo, hi) = to_nav2_values(cost, robot_radius, unknown, scale)
    path.parent.mkdir(parents=True, exist_ok=True)
    png = path.with_suffix(".png")
    if not cv2.imwrite(str(png), values):
        raise HybridnavError(f"{png}: could not write the costmap image; check the folder is writable")
    x_min, _, y_min, _ = cost.extent
    meta: dict[str, Any] = {
        "image": png.name,
        "mode": "raw",
        "resolution": cost.resolution,
        "origin": [x_min, y_min, 0.0],
        "negate": 0,
        "occupied_thresh": 0.65,
        "free_thresh": 0.196,
        "cost_scale": [lo, hi],
        "robot_radius": robot_radius,
    }
    if cost.georef is not None:
        meta["georef"] = [cost.georef.lat0, cost.georef.lon0]
    yaml_path = path.with_suffix(".yaml")
    yaml_path.write_text("".join(f"{k}: {json.dumps(v)}\n" for k, v in meta.items()))
    return yaml_path


def _read_map_yaml(path: Path) -> dict[str, Any]:
    meta: dict[str, Any] = {}
    for n, line in enumerate(path.read_text().splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        key, sep, value = line.partition(":")
        if not sep:
            raise HybridnavError(f"{path}:{n}: expected 'key: value', got {line!r}; fix or regenerate the map YAML")
        value = value.strip()
        try:
            meta[key.strip()] = json.loads(value)
        except json.JSONDecodeError:
            meta[key.strip()] = value  # plain YAML scalar such as `image: map.png`
    return meta


def load_nav2(yaml_path: str | Path) -> tuple[RasterMap, tuple[float, float] | None]:
    """Read a map written by `save_nav2` (or a raw-mode map_server map): uint8 values + scale if known."""
    yaml_path = Path(yaml_path)
    if not yaml_path.is_file():
        raise HybridnavError(f"{yaml_path}: no such map YAML; pass the .yaml written by save_nav2")
    meta = _read_map_yaml(yaml_path)
    for key in ("image", "resolution", "origin"):
        if key not in meta:
            raise HybridnavError(f"{yaml_path}[{key}]: missing; a Nav2 map YAML needs image, resolution and origin")
    image = cv2.imread(str(yaml_path.parent / str(meta["image"])), cv2.IMREAD_UNCHANGED)
    if image is None or image.ndim != 2:
        raise HybridnavError(f"{yaml_path}[image]: {meta['image']} is missing or not a single-channel image")
    res = float(meta["resolution"])
    x0, y0 = float(meta["origin"][0]), float(meta["origin"][1])
    georef = GeoReference(*map(float, meta["georef"])) if "georef" in meta else None
    scale = tuple(map(float, meta["cost_scale"])) if "cost_scale" in meta else None
    return RasterMap(image, res, x0, y0 + image.shape[0] * res, georef), scale  # type: ignore[arg-type]


def nav2_to_cost(values: RasterMap, scale: tuple[float, float]) -> RasterMap:
    """Invert `to_nav2_values` up to its quantisation: 253/254 → inf, 255 (unknown) → NaN."""
    v = np.asarray(values.data)
    lo, hi = scale
    out = lo + (hi - lo) * v.astype(np.float64) / NAV2_MAX_SCALED
    out[(v == NAV2_INSCRIBED) | (v == NAV2_LETHAL)] = np.inf
    out[v == NAV2_UNKNOWN] = np.nan
    return values.with_data(out)
