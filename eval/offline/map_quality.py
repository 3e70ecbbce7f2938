"""A global map scored against the world's truth: ranking, per hazard, calibration, spread, and the routes it gives.

A map's own training metric cannot say whether it is right: the shipped GBPM of 2026-12-23 was "chosen" at a
validation AUROC of 0.50 and put out 0.316 on every cell. The simulator knows what every cell is, so a map is
scored here on what it is for:
- AUROC of traversable vs untraversable cells (threshold-free, as the cost transform uses the map);
- per truth class (hybridnav.eval.offline.truth_classes), the mean probability and the AUROC against open ground, so
  a map that is right on average but blind to deep mud says so;
- calibration: expected calibration error of p as the chance a cell is traversable (10 equal-width bins);
- spread: the standard deviation of p over the map, and its 5–95% range, beside 0 for a constant map;
- routes: A* on the map's cost (inflated as the stack inflates it) between random pairs, scored on the truth:
  the share of route length on untraversable cells, how many routes touch one, and the length against the true
  map's route.
The truth only scores here; nothing in this module feeds training or the choice of an epoch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hybridnav.costmap import CostTransform, cells_to_lethal, inflate
from hybridnav.eval.offline.truth_classes import CLASS_NAMES, TRAVERSABLE_CLASSES, TerrainClass
from hybridnav.models.gbpm import coverage_auroc
from hybridnav.nav.config import StackConfig
from hybridnav.planners.grid import GridAStarPlanner
from hybridnav.planners.route_metrics import densify
from hybridnav.types import RasterMap

CALIBRATION_BINS = 10
# Pairs 30–80 m apart: long enough that the straight line meets hazards (13% of its length on untraversable
# cells in the rough 120 m worlds) and a map's routing decides the outcome, short enough for a 120 m world.
ROUTE_MIN_M, ROUTE_MAX_M = 30.0, 80.0
ROBOT_RADIUS_M = StackConfig().robot_radius_m  # the stack's cost-map inflation, so routes are planned as it plans


@dataclass(frozen=True)
class RouteScore:
    pairs: int
    found: int  # routes the map's cost admitted
    untraversable_share: float  # of route length, over found routes
    touching: float  # share of found routes with any length on an untraversable cell
    length_ratio: float  # median, map route / true map's route, over pairs both found
    straight_untraversable_share: float  # the straight line's share, for scale
    by_class: dict[str, float]  # share of route length on each untraversable class (they sum to the share)


def auroc_between(high: np.ndarray, low: np.ndarray) -> float:
    """Chance that a value from `high` exceeds one from `low` (ties half); NaN when either is empty."""
    values = np.concatenate([np.ravel(high), np.ravel(low)])
    labels = np.concatenate([np.ones(np.size(high), bool), np.zeros(np.size(low), bool)])
    return coverage_auroc(values, labels)


def class_scores(prob: np.ndarray, classes: np.ndarray) -> dict[str, tuple[float, float, int]]:
    """Per truth class: (mean p, AUROC of open ground against the class, cells)."""
    open_ground = prob[classes == TerrainClass.OPEN]
    out = {}
    for cls, name in CLASS_NAMES.items():
        cells = prob[classes == cls]
        if cls == TerrainClass.OPEN or cells.size == 0:
            out[name] = (float(cells.mean()) if cells.size else math.nan, math.nan, int(cells.size))
            continue
        out[name] = (float(cells.mean()), auroc_between(open_ground, cells), int(cells.size))
    return out


def calibration_error(prob: np.ndarray, traversable: np.ndarray, bins: int = CALIBRATION_BINS) -> float:
    """Expected calibration error: Σ_bins (cells in bin / cells) · |mean p − share traversable|."""
    p = np.ravel(prob).astype(np.float64)
    t = np.ravel(traversable).astype(np.float64)
    idx = np.clip((p * bins).astype(np.int64), 0, bins - 1)
    count = np.bincount(idx, minlength=bins)
    gap = np.abs(np.bincount(idx, p, bins) - np.bincount(idx, t, bins))
    return float(gap.sum() / max(count.sum(), 1))


def spread(prob: np.ndarray) -> tuple[float, float]:
    """(standard deviation, 95th − 5th percentile) of p over the map: 0 and 0 for a constant."""
    p = np.ravel(prob).astype(np.float64)
    lo, hi = np.percentile(p, [5.0, 95.0])
    return float(p.std()), float(hi - lo)


def route_pairs(
    classes: RasterMap, n: int, rng: np.random.Generator, robot_radius: float = ROBOT_RADIUS_M
) -> list[tuple[np.ndarray, np.ndarray]]:
    """`n` start/goal pairs ROUTE_MIN_M–ROUTE_MAX_M apart, on cells farther than the robot's radius from any
    truly untraversable cell (where the robot's centre can be)."""
    clearance = cells_to_lethal(~np.isin(classes.data, TRAVERSABLE_CLASSES)) * classes.resolution
    free = np.argwhere(clearance > robot_radius + classes.resolution)
    pairs: list[tuple[np.ndarray, np.ndarray]] = []
    for _ in range(200 * n):
        if len(pairs) >= n or len(free) < 2:
            break
        a, b = (classes.pixel_to_world(free[rng.integers(len(free))]) for _ in range(2))
        if ROUTE_MIN_M <= float(np.linalg.norm(b - a)) <= ROUTE_MAX_M:
            pairs.append((a, b))
    return pairs


def _class_shares(route: np.ndarray, classes: RasterMap) -> np.ndarray:
    """Share of the route's length on each TerrainClass (off the map counts as the boundary fence)."""
    pts = densify(route, classes.resolution / 4)
    cls = classes.sample(pts, outside=float(TerrainClass.WALL)).astype(np.int64)
    return np.bincount(cls, minlength=len(TerrainClass)) / max(len(cls), 1)


def _untraversable_share(route: np.ndarray, classes: RasterMap) -> float:
    shares = _class_shares(route, classes)
    return float(1.0 - shares[list(TRAVERSABLE_CLASSES)].sum())


def _route_length(route: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(route, axis=0), axis=1).sum())


def route_scores(
    prob: RasterMap,
    true_prob: RasterMap,
    classes: RasterMap,
    pairs: list[tuple[np.ndarray, np.ndarray]],
    transform: CostTransform,
    robot_radius: float = ROBOT_RADIUS_M,
) -> RouteScore:
    """A* (grid-astar, the planner benchmark's exact reference) on the map's cost and on the true map's, each
    inflated by the robot's radius as the navigation stack inflates its global cost map."""
    planner = GridAStarPlanner()
    cost, true_cost = (
        inflate(transform(p), robot_radius) if robot_radius > 0 else transform(p) for p in (prob, true_prob)
    )
    shares, ratios, straight, per_class = [], [], [], []
    for start, goal in pairs:
        straight.append(_untraversable_share(np.stack([start, goal]), classes))
        route = planner.plan(cost, start, goal)
        if not route.found:
            continue
        shares.append(_untraversable_share(route.waypoints, classes))
        per_class.append(_class_shares(route.waypoints, classes))
        truth = planner.plan(true_cost, start, goal)
        if truth.found:
            ratios.append(_route_length(route.waypoints) / max(_route_length(truth.waypoints), 1e-9))
    return RouteScore(
        pairs=len(pairs),
        found=len(shares),
        untraversable_share=float(np.mean(shares)) if shares else math.nan,
        touching=float(np.mean(np.asarray(shares) > 0)) if shares else math.nan,
        length_ratio=float(np.median(ratios)) if ratios else math.nan,
        straight_untraversable_share=float(np.mean(straight)) if straight else math.nan,
        by_class={
            CLASS_NAMES[c]: float(np.mean([p[c] for p in per_class])) if per_class else math.nan
            for c in TerrainClass
            if c not in TRAVERSABLE_CLASSES
        },
    )
