"""Prior traversals for topological-map navigation: node images along the route a driver takes over the true cost.

visualnav builds its topological map by driving the robot along the route once and saving the camera image every
`--dt` seconds (`deployment/src/create_topomap.py`, docs/facts.md). Here the driver plans as the ceiling agent
does: the experiment's reference planner over the world's true cost grid, turned into a cost map the way the
ceiling's stack turns the ground-truth probabilities into one (hybridnav.nav.stack.cost_from_probability), from
the start through every goal. It drives that route at `traversal_speed_m_s`, slowed by the world's speed factor
where the ground is slow, and records a node every `traversal_dt_s`; the last node is the final goal. A node's
image is the robot's own front camera there, facing along the route, rendered by World.reset at that pose as
the goal images are: no physics is stepped, and the episode's own reset comes after.

Node poses depend only on the world, the episode's plan and the scenario, never on the agent, so every agent gets
the same nodes; a worker keeps the last few episodes' poses and images.
"""

from __future__ import annotations

import math
import weakref

import numpy as np

from hybridnav.costmap import cost_to_probability
from hybridnav.eval.closed_loop.scenarios import ROBOT_CLEARANCE_M, EpisodePlan, FreeSpace
from hybridnav.eval.closed_loop.specs import ScenarioSpec
from hybridnav.interfaces import World
from hybridnav.lru import LRUCache
from hybridnav.nav.config import StackConfig
from hybridnav.nav.stack import cost_from_probability
from hybridnav.types import RasterMap

PLAN_BUDGET_S = 5.0  # the reference planner's budget per leg, as for the reference route
STEP_M = 0.05  # the driven route is integrated in steps this long
HEADING_BASE_M = 0.5  # a node faces along the route from this far behind it to this far ahead (grid routes zigzag)
SLOWEST = 0.05  # speed factors are floored here: a route over ground that stops the robot still ends
_KEEP = 4  # episodes per world whose traversal a worker keeps

_costs: weakref.WeakKeyDictionary[FreeSpace, RasterMap] = weakref.WeakKeyDictionary()
_poses: weakref.WeakKeyDictionary[FreeSpace, LRUCache[bytes, np.ndarray]] = weakref.WeakKeyDictionary()
_views: weakref.WeakKeyDictionary[World, LRUCache[bytes, list[np.ndarray]]] = weakref.WeakKeyDictionary()


def driver_cost(space: FreeSpace) -> RasterMap:
    """The ceiling's cost map of the world (true probabilities, the robot's clearance inflated), once per world."""
    if space not in _costs:
        prob = space.grid.with_data(cost_to_probability(space.grid.data, "traversal driver"))
        _costs[space] = cost_from_probability(prob, StackConfig(robot_radius_m=ROBOT_CLEARANCE_M))
    return _costs[space]


def driver_route(plan: EpisodePlan, space: FreeSpace) -> np.ndarray:
    """(N, 2) the route the driver takes: the reference planner on the ceiling's cost map leg by leg, falling back
    on the free-ground reference route (or the straight line) where that finds none."""
    points = [np.asarray(plan.start[:2], dtype=np.float64), *np.asarray(plan.goals, dtype=np.float64)]
    legs = []
    for a, b in zip(points[:-1], points[1:]):
        route = space.planner.plan(driver_cost(space), a.copy(), b.copy(), PLAN_BUDGET_S) if space.planner else None
        if route is not None and route.found and len(route.waypoints) >= 2:
            leg = np.asarray(route.waypoints, dtype=np.float64)
        else:
            found = space.shortest(a, b)
            leg = np.asarray(found[2], dtype=np.float64) if found is not None else np.array([a, b])
        legs.append(np.vstack([a[None], leg[1:-1], b[None]]))  # the leg starts and ends exactly at its points
    return np.vstack([legs[0], *(leg[1:] for leg in legs[1:])])


def node_poses(route: np.ndarray, world: World, dt_s: float, speed_m_s: float) -> np.ndarray:
    """(N, 3) x, y, yaw where a driver along `route` at speed_m_s (times the ground's speed factor) is every dt_s,
    and at the route's end; nodes the world calls blocked are left out."""
    seg = np.linalg.norm(np.diff(route, axis=0), axis=1)
    s_knots = np.r_[0.0, np.cumsum(seg)]
    total = float(s_knots[-1])
    s = np.linspace(0.0, total, max(2, int(math.ceil(total / STEP_M)) + 1))
    xy = np.column_stack([np.interp(s, s_knots, route[:, 0]), np.interp(s, s_knots, route[:, 1])])
    factor = getattr(world, "speed_factor", None)
    f = np.ones(len(s)) if factor is None else np.asarray(factor(xy), dtype=np.float64).reshape(len(s))
    speed = speed_m_s * np.clip(np.nan_to_num(f, nan=1.0), SLOWEST, None)
    t = np.r_[0.0, np.cumsum(np.diff(s) / (0.5 * (speed[1:] + speed[:-1])))]
    ticks = np.arange(0.0, t[-1] - 0.5 * dt_s, dt_s)  # a tick closer than half a step to the end is the end's
    s_nodes = np.r_[np.interp(ticks, t, s), total]

    def at(d: np.ndarray) -> np.ndarray:
        d = np.clip(d, 0.0, total)
        return np.column_stack([np.interp(d, s_knots, route[:, 0]), np.interp(d, s_knots, route[:, 1])])

    ahead, behind = at(s_nodes + HEADING_BASE_M), at(s_nodes - HEADING_BASE_M)
    yaw = np.arctan2(ahead[:, 1] - behind[:, 1], ahead[:, 0] - behind[:, 0])
    poses = np.column_stack([at(s_nodes), yaw])
    is_free = getattr(world, "is_free", None)
    if is_free is not None:
        keep = np.asarray(is_free(poses[:, :2]), dtype=bool).reshape(-1)
        keep[-1] = True  # the goal stands on free ground by construction
        poses = poses[keep]
    return poses


def traversal_poses(plan: EpisodePlan, scenario: ScenarioSpec, world: World, space: FreeSpace) -> np.ndarray:
    """The episode's traversal node poses (N, 3), the same for every agent."""
    key = np.r_[plan.start, plan.goals.reshape(-1), scenario.traversal_dt_s, scenario.traversal_speed_m_s].tobytes()

    def make() -> np.ndarray:
        return node_poses(driver_route(plan, space), world, scenario.traversal_dt_s, scenario.traversal_speed_m_s)

    return _poses.setdefault(space, LRUCache(_KEEP)).get(key, make)


def traversal_views(world: World, poses: np.ndarray, reset_seed: int) -> list[np.ndarray]:
    """The front camera's (H, W, 3) uint8 image at each node pose, rendered by resetting the world there."""

    def render() -> list[np.ndarray]:
        views = []
        for x, y, yaw in np.asarray(poses, dtype=np.float64):
            obs, _ = world.reset(seed=reset_seed, options={"start": (float(x), float(y), float(yaw))})
            views.append(np.array(obs.rgb, copy=True))
        return views

    key = np.asarray(poses, dtype=np.float64).tobytes() + str(reset_seed).encode()
    return _views.setdefault(world, LRUCache(_KEEP)).get(key, render)
