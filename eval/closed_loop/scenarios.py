"""Drawing episodes: start pose and GNSS goals, deterministic in (scenario, seed) on a given world.

Start and goals stand on free ground (the true cost grid, eroded by the robot's clearance) and every
goal is reachable on that grid, checked with the experiment's reference (exact grid) planner, whose
route length is also SPL's shortest-path distance. Scenarios that differ only in degradation knobs
(GNSS noise, overhead occlusion, …) draw the same episodes, so their results pair up.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from hybridnav.errors import HybridnavError
from hybridnav.eval.closed_loop.difficulty import DifficultyField
from hybridnav.eval.closed_loop.specs import ScenarioSpec
from hybridnav.interfaces import GlobalPlanner, World
from hybridnav.sim.terrain import under_canopy

ROBOT_CLEARANCE_M = 0.4  # half the robot's width: centres closer than this to an obstacle collide
LETHAL_COST = 0.999  # cost-grid cells at or above this are obstacles
EDGE_MARGIN_M = 3.0
MAX_TRIES = 400
MAX_TURN_DEG = 120.0  # sharper than this reads as doubling back, not as a turn


def derive_seed(*parts: object) -> int:
    """A 63-bit seed from any labels, stable across processes and Python versions (unlike hash())."""
    digest = hashlib.sha256("\x1f".join(str(p) for p in parts).encode()).digest()
    return int.from_bytes(digest[:8], "little") >> 1


@dataclass
class EpisodePlan:
    start: np.ndarray  # (3,) x, y, yaw in the world frame
    goals: np.ndarray  # (M, 2) world frame; the last is the final goal
    goals_latlon: np.ndarray  # (M, 2) what the robot is given
    shortest_path_m: float  # d_start for SPL
    shortest_path_source: str  # "grid planner" or "straight line"
    goal_distance_m: float  # straight line start → final goal (Table II's bands)
    canopy_fraction: float = 0.0  # share of the route under tree canopy (route scenarios)
    difficulty: dict[str, float] = field(default_factory=dict)  # BARN-style measures (eval/closed_loop/difficulty.py)
    traversal: np.ndarray | None = None  # (N, 3) node poses of a prior traversal, for topological agents


class FreeSpace:
    """Free-ground mask of a world plus the reference route length between points on it."""

    def __init__(self, world: World, planner: GlobalPlanner | None) -> None:
        grid = world.cost_grid()
        lethal = ~(np.nan_to_num(np.asarray(grid.data, dtype=np.float64), nan=1.0) < LETHAL_COST)
        radius = max(1, int(math.ceil(ROBOT_CLEARANCE_M / grid.resolution)))
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
        blocked = cv2.dilate(lethal.astype(np.uint8), kernel) > 0
        margin = int(math.ceil(EDGE_MARGIN_M / grid.resolution))
        blocked[:margin, :] = blocked[-margin:, :] = True
        blocked[:, :margin] = blocked[:, -margin:] = True
        self.grid = grid
        self.free = ~blocked
        self.cost = grid.with_data(np.where(blocked, np.inf, 1.0))  # 1 per metre: route length = path length
        self.planner = planner
        hazard = world.hazard_grid() if hasattr(world, "hazard_grid") else None
        self.difficulty = DifficultyField(grid, hazard)  # once per world: its distance transforms are shared
        if not self.free.any():
            raise HybridnavError("world has no free ground to place a robot on; check the world's cost_grid()")

    def is_free(self, xy: np.ndarray) -> np.ndarray:
        return self.grid.with_data(self.free).sample(np.asarray(xy, dtype=np.float64), outside=0.0) > 0.5

    def segment_free(self, a: np.ndarray, b: np.ndarray) -> bool:
        n = max(2, int(np.linalg.norm(b - a) / (self.grid.resolution * 0.5)) + 1)
        pts = a[None] + np.linspace(0.0, 1.0, n)[:, None] * (b - a)[None]
        return bool(self.is_free(pts).all())

    def sample_point(self, rng: np.random.Generator) -> np.ndarray:
        """Uniform over free ground by rejection in fixed-size batches: the draws do not depend on the
        grid's resolution, so worlds that differ only in map resolution get the same episodes."""
        x0, x1, y0, y1 = self.grid.extent
        lo, hi = np.array([x0, y0]) + EDGE_MARGIN_M, np.array([x1, y1]) - EDGE_MARGIN_M
        for _ in range(64):
            pts = rng.uniform(lo, hi, size=(64, 2))
            free = self.is_free(pts)
            if free.any():
                return pts[int(np.argmax(free))]
        raise HybridnavError("no free ground found in 4096 random draws; check the world's cost_grid()")

    def shortest(self, a: np.ndarray, b: np.ndarray) -> tuple[float, str, np.ndarray] | None:
        """(route length a → b on free ground, how it was found, the route), or None if unreachable."""
        if self.segment_free(a, b):
            return float(np.linalg.norm(b - a)), "straight line (free)", np.array([a, b])
        if self.planner is None:
            return None
        route = self.planner.plan(self.cost, a.copy(), b.copy(), 5.0)
        return (route.length, "grid planner", np.asarray(route.waypoints)) if route.found else None


def _canopies(world: World) -> np.ndarray:
    """(N, 3) x, y, canopy radius of the world's trees, from its layout when it has one."""
    layout = getattr(world, "layout", None)
    return layout.canopies() if layout is not None else np.zeros((0, 3))


def _exploration(
    spec: ScenarioSpec, space: FreeSpace, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, float, str, np.ndarray]:
    for _ in range(MAX_TRIES):
        start = space.sample_point(rng)
        d = rng.uniform(spec.min_distance_m, spec.max_distance_m)
        bearing = rng.uniform(-math.pi, math.pi)
        goal = start + d * np.array([math.cos(bearing), math.sin(bearing)])
        if not space.is_free(goal):
            continue
        found = space.shortest(start, goal)
        if found is None:
            continue
        return start, goal[None], found[0], found[1], found[2]
    raise HybridnavError(
        f"scenario '{spec.name}': no reachable start/goal pair {spec.min_distance_m}-"
        f"{spec.max_distance_m} m apart in {MAX_TRIES} tries; use a larger world or a shorter band"
    )


def _route(
    spec: ScenarioSpec, space: FreeSpace, canopies: np.ndarray, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Straight free legs with sharp turns between them, a `canopy_target` share of them under canopy.

    Straight legs keep each turn exactly as sharp as drawn, and make the shortest path the route itself.
    """
    min_turn, max_turn = math.radians(spec.min_turn_deg), math.radians(max(spec.min_turn_deg, MAX_TURN_DEG))
    anchors = canopies[:, :2] if len(canopies) else None
    for _ in range(MAX_TRIES // 8):
        start = space.sample_point(rng)
        if anchors is not None:  # begin near a tree so the canopy part is not left to chance
            near = anchors[rng.integers(len(anchors))] + rng.normal(0.0, 4.0, size=2)
            if space.is_free(near):
                start = near
        points, heading, total, covered = [start], rng.uniform(-math.pi, math.pi), 0.0, 0.0
        for _leg in range(64):
            if total >= spec.route_length_m - 1e-6:
                break
            best, best_score = None, -1.0
            for _ in range(32):
                turn = rng.uniform(min_turn, max_turn) * rng.choice([-1.0, 1.0]) if len(points) > 1 else 0.0
                h = heading + turn if len(points) > 1 else rng.uniform(-math.pi, math.pi)
                length = min(rng.uniform(spec.leg_min_m, spec.leg_max_m), spec.route_length_m - total)
                end = points[-1] + length * np.array([math.cos(h), math.sin(h)])
                if length < 0.5 * spec.leg_min_m or not space.segment_free(points[-1], end):
                    continue
                samples = points[-1][None] + np.linspace(0, 1, 20)[:, None] * (end - points[-1])[None]
                cover = float(under_canopy(samples, canopies).mean())
                # Steer the covered share towards the target: seek canopy while below it, open ground above.
                wants_canopy = covered < spec.canopy_target * max(total + length, 1e-6)
                score = (cover if wants_canopy else 1.0 - cover) + rng.uniform(0.0, 0.05)
                if score > best_score:
                    best, best_score, best_h, best_len, best_cover = end, score, h, length, cover
            if best is None:
                break
            points.append(best)
            heading, total = best_h, total + best_len
            covered += best_len * best_cover
        if total >= spec.route_length_m - 1e-6 and len(points) >= 3 and (anchors is None or covered > 0.0):
            route = np.array(points)
            dense = np.concatenate(
                [
                    a[None] + np.linspace(0, 1, 40, endpoint=False)[:, None] * (b - a)[None]
                    for a, b in zip(route[:-1], route[1:])
                ]
            )
            return route[0], route[1:], total, float(under_canopy(dense, canopies).mean())
    raise HybridnavError(
        f"scenario '{spec.name}': could not lay a {spec.route_length_m} m route with turns of "
        f"≥{spec.min_turn_deg}° on free ground; use a larger world or shorter legs"
    )


def sample_episode(spec: ScenarioSpec, world: World, space: FreeSpace, seed: int) -> EpisodePlan:
    """The episode for (scenario sampling parameters, seed) on this world; independent of the agent and
    of degradation knobs, so paired comparisons see the same starts and goals."""
    rng = np.random.default_rng(derive_seed("episode", spec.sampling_key(), seed))
    canopy = 0.0
    if spec.kind == "route":
        start, goals, shortest, canopy = _route(spec, space, _canopies(world), rng)
        source = "route legs (straight, free)"
        optimal = np.vstack([start[None], goals])
        first = goals[0] - start
        yaw = math.atan2(first[1], first[0])
    else:
        start, goals, shortest, source, optimal = _exploration(spec, space, rng)
        yaw = rng.uniform(-math.pi, math.pi)  # exploration: the goal may be behind the robot
    return EpisodePlan(
        np.array([start[0], start[1], yaw]),
        goals,
        world.georef.to_latlon(goals),
        shortest,
        source,
        float(np.linalg.norm(goals[-1] - start)),
        canopy,
        {f"difficulty_{k}": v for k, v in space.difficulty.episode(optimal, start, goals[-1]).items()},
    )
