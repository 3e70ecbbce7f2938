"""Planner benchmark: random start–goal pairs on generated worlds, scored on the TRUE cost map.

Each world gives its ground-truth cost grid (and overhead image). Planners plan on a cost map built
from a probability map: the truth (p = 1 − cost) and, with a GBPM checkpoint, the GBPM's prediction.
Whatever map a route was planned on, it is scored on the true cost map and divided by the continuous
reference there (hybridnav.planners.continuous_optimum) and by the exact 8-connected grid optimum,
so a GBPM route's ratio also measures the map's quality. Every time budget of the sweep is its own
experiment. Results go to OMPL's benchmark database (Planner Arena, with progress curves), Markdown
+ CSV tables (hybridnav.eval.planner_benchmark.tables), and one PNG of routes per world and map.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from hybridnav.costmap import CostTransform, cost_from_true_cost
from hybridnav.errors import HybridnavError
from hybridnav.eval.planner_benchmark import DEFAULT_PLANNERS
from hybridnav.eval.planner_benchmark.ompl_db import OUTCOME_NAMES, STATUS_NAMES, BenchmarkDB
from hybridnav.eval.planner_benchmark.peak_memory import PeakRSS
from hybridnav.eval.planner_benchmark.tables import write_tables
from hybridnav.planners.continuous_optimum import continuous_optimum
from hybridnav.planners.grid import GridAStarPlanner
from hybridnav.planners.route_metrics import RouteEvaluator
from hybridnav.progress import bar
from hybridnav.registry import create, get
from hybridnav.types import RasterMap


@dataclass
class BenchmarkConfig:
    out: Path
    worlds: int = 2
    pairs: int = 5
    time_budgets: list[float] = field(default_factory=lambda: [1.0])
    planners: list[str] = field(default_factory=lambda: list(DEFAULT_PLANNERS))
    gbpm: str | None = None
    source: str = "world"  # "world" (MujocoOutdoorWorld) or "synthetic" (smooth random cost)
    seed: int = 0
    world_size_m: float = 200.0
    min_distance_m: float = 40.0
    transform: CostTransform = field(default_factory=CostTransform)


@dataclass(frozen=True)
class Pair:
    start: np.ndarray
    goal: np.ndarray
    grid_optimum: float  # exact 8-connected optimum on the true map
    optimum: float  # the continuous reference on the true map


@dataclass
class WorldMaps:
    name: str
    truth: RasterMap  # ground-truth cost in [0, 1], 1 lethal
    overhead: RasterMap  # RGB, same grid


def synthetic_world(seed: int, size_m: float, resolution: float = 0.25) -> WorldMaps:
    """Smooth random terrain cost (≈10 % lethal) with a grey-green overhead image, for a quick run."""
    n = int(round(size_m / resolution))
    rng = np.random.default_rng(seed)
    z = cv2.GaussianBlur(rng.standard_normal((n, n)).astype(np.float32), (0, 0), n / 40)
    z = (z - z.min()) / max(float(z.max() - z.min()), 1e-9)
    cost = np.clip(1.15 * (1.0 - z) - 0.05, 0.0, 1.0).astype(np.float32)
    cost[cost >= 0.92] = 1.0
    rgb = (np.stack([0.35 + 0.4 * cost, 0.6 - 0.3 * cost, 0.25 + 0.1 * cost], axis=-1) * 255).astype(np.uint8)
    half = size_m / 2
    return WorldMaps(
        f"synthetic{seed}", RasterMap(cost, resolution, -half, half), RasterMap(rgb, resolution, -half, half)
    )


def mujoco_world(seed: int, size_m: float) -> WorldMaps:
    try:
        from hybridnav.sim.world import MujocoOutdoorWorld
    except ImportError as exc:
        raise HybridnavError(f"hybridnav.sim.world could not be imported ({exc}); use --source synthetic") from exc
    world = MujocoOutdoorWorld(world_seed=seed, size_m=size_m)
    try:
        return WorldMaps(f"world{seed}", world.cost_grid(), world.overhead_map())
    finally:
        world.close()


def sample_pairs(
    truth_cost: RasterMap, count: int, min_distance: float, rng: np.random.Generator, grid: GridAStarPlanner
) -> list[Pair]:
    """Start–goal pairs on free cells that the true map connects, at least `min_distance` apart."""
    free = np.argwhere(np.isfinite(truth_cost.data))
    if len(free) < 2:
        raise HybridnavError("benchmark world has fewer than two free cells; try another --seed or world size")
    pairs: list[Pair] = []
    for _ in range(200 * count):
        if len(pairs) == count:
            break
        s, g = truth_cost.pixel_to_world(free[rng.choice(len(free), 2, replace=False)])
        if np.linalg.norm(g - s) < min_distance:
            continue
        optimum = grid.plan(truth_cost, s, g, 0.0)
        if optimum.found:
            pairs.append(Pair(s, g, optimum.cost, continuous_optimum(truth_cost, s, g).cost))
    if len(pairs) < count:
        raise HybridnavError(
            f"found only {len(pairs)} of {count} connected start–goal pairs at least "
            f"{min_distance} m apart; lower --min-distance or use another --seed"
        )
    return pairs


def run_benchmark(cfg: BenchmarkConfig) -> Path:
    """Run (or resume) the benchmark into cfg.out; returns the Markdown summary's path."""
    for name in cfg.planners:
        get("global_planner", name)  # unknown names fail here, listing the known ones
    if not cfg.time_budgets or not all(b > 0 and math.isfinite(b) for b in cfg.time_budgets):
        raise HybridnavError(f"--time-budgets must be seconds > 0, got {cfg.time_budgets}")
    if cfg.source not in ("world", "synthetic"):
        raise HybridnavError(f"--source must be 'world' or 'synthetic', got {cfg.source!r}")
    diagonal = cfg.world_size_m * math.sqrt(2.0)
    if cfg.min_distance_m >= diagonal:
        raise HybridnavError(
            f"--min-distance {cfg.min_distance_m:g}: no two points of a {cfg.world_size_m:g} m world are that far "
            f"apart (its diagonal is {diagonal:.0f} m); lower --min-distance or raise --world-size"
        )
    gbpm = _load_gbpm(cfg.gbpm) if cfg.gbpm else None
    sources = ["ground-truth"] + (["gbpm"] if gbpm else [])
    planners = {name: create("global_planner", name) for name in cfg.planners}
    _warm_up(planners)
    db: BenchmarkDB | None = None  # opened once the first world has its pairs: a refusal leaves no results.db
    grid = GridAStarPlanner()
    total = cfg.worlds * len(sources) * len(cfg.time_budgets) * len(planners) * cfg.pairs
    progress = bar("planner benchmark", total=total, unit="plan", initial=0)
    make_world: Callable[[int, float], WorldMaps] = mujoco_world if cfg.source == "world" else synthetic_world
    try:
        for w in range(cfg.worlds):
            world_seed = cfg.seed + w
            maps = make_world(world_seed, cfg.world_size_m)
            truth_cost = cost_from_true_cost(maps.truth, cfg.transform)
            evaluator = RouteEvaluator(truth_cost)
            pairs = sample_pairs(truth_cost, cfg.pairs, cfg.min_distance_m, np.random.default_rng(world_seed), grid)
            if db is None:
                cfg.out.mkdir(parents=True, exist_ok=True)
                db = BenchmarkDB(cfg.out / "results.db")
            for source in sources:
                plan_map = (
                    truth_cost if source == "ground-truth" else cfg.transform(gbpm.predict(maps.overhead), "GBPM map")
                )
                setup = (
                    f"{cfg.source} world seed {world_seed} ({cfg.world_size_m} m), pairs >= {cfg.min_distance_m} m "
                    f"apart, planning map {source}{f' ({cfg.gbpm})' if source == 'gbpm' else ''}, scored on the "
                    f"ground-truth cost; cost transform {cfg.transform}"
                )
                for budget in cfg.time_budgets:
                    exp = db.experiment(
                        f"{maps.name}-{source}-{budget:g}s",
                        budget,
                        cfg.pairs,
                        world_seed,
                        setup=setup,
                        properties={
                            "world seed": world_seed,
                            "map source": source,
                            "map cells": int(truth_cost.data.size),
                        },
                    )
                    for name, planner in planners.items():
                        pid = db.planner_config(name, _settings(planner))
                        for i, pair in enumerate(pairs):
                            if not db.has_run(exp, pid, i):
                                _one_run(db, exp, pid, i, planner, plan_map, pair, evaluator, budget)
                            progress.update(1)
                _draw_routes(
                    cfg.out / f"routes_{maps.name}_{source}.png",
                    maps.overhead,
                    truth_cost,
                    db.routes(f"{maps.name}-{source}-{max(cfg.time_budgets):g}s"),
                    pairs,
                )
        rows = db.rows() if db is not None else []
    finally:
        progress.close()
        if db is not None:
            db.close()
    return write_tables(cfg.out, rows, sources)


def _warm_up(planners: dict[str, Any]) -> None:
    """One unrecorded plan each on a tiny free map: loads the compiled kernels (~1 s on a process's first
    plan) so no run's time includes the start-up."""
    tiny = RasterMap(np.ones((8, 8)), 1.0, 0.0, 8.0)
    for planner in planners.values():
        planner.plan(tiny, np.array([1.5, 1.5]), np.array([6.5, 6.5]), 0.01)


def _settings(planner: Any) -> dict[str, Any]:
    """The constructor parameters a planner was built with (its plannerConfigs settings)."""
    params = inspect.signature(type(planner)).parameters
    return {name: getattr(planner, name) for name in params if hasattr(planner, name)}


def _load_gbpm(checkpoint: str) -> Any:
    from hybridnav.models.gbpm import GBPMGlobalModel

    return GBPMGlobalModel(checkpoint=checkpoint)


def _one_run(
    db: BenchmarkDB,
    exp: int,
    pid: int,
    index: int,
    planner: Any,
    plan_map: RasterMap,
    pair: Pair,
    evaluator: RouteEvaluator,
    budget: float,
) -> None:
    with PeakRSS() as peak:
        route = planner.plan(plan_map, pair.start, pair.goal, budget)
    stats = getattr(planner, "last_stats", {}) or {}
    status = stats.get("status", "Exact solution" if route.found else "Infeasible")
    simplification = float(stats.get("simplification_time", 0.0))
    samples = stats.get("progress", [])
    if not samples and route.found:  # a planner without progress samples: one, at its solution
        samples = [
            {"time": route.planning_time, "best cost": route.cost, "iterations": None, "waypoints": route.waypoints}
        ]
    first = next((p["time"] for p in samples if math.isfinite(p["best cost"])), None)
    m = evaluator(route.waypoints) if route.found else None
    outcome = "not found" if m is None else "valid" if math.isfinite(m.cost) else "invalid on truth"
    values: dict[str, Any] = {
        "time": route.planning_time - simplification,
        "simplification time": simplification,
        "memory": peak.mb,
        "status": STATUS_NAMES.index(status) if status in STATUS_NAMES else 0,
        "solved": route.found,
        "approximate solution": status == "Approximate solution",
        "correct solution": outcome == "valid",
        "outcome": OUTCOME_NAMES.index(outcome),
        "best cost": route.cost,
        "graph states": stats.get("graph_states"),
        "optimal cost": pair.optimum,
        "grid optimal cost": pair.grid_optimum,
        "first solution time": first if route.found else None,
        "pair": index,
        "start x": pair.start[0],
        "start y": pair.start[1],
        "goal x": pair.goal[0],
        "goal y": pair.goal[1],
    }
    if m is not None:
        values.update(
            {
                "solution length": m.length,
                "solution smoothness": m.smoothness,
                "solution clearance": m.clearance,
                "solution segments": len(route.waypoints) - 1,
                "true cost": m.cost,
                "cost ratio": m.cost / pair.optimum,
                "grid cost ratio": m.cost / pair.grid_optimum,
                "mean cost": m.mean_cost,
                "max cost": m.max_cost,
            }
        )
    progress = [
        {
            "time": p["time"],
            "best cost": p["best cost"],
            "iterations": p["iterations"],
            "cost ratio": evaluator.cost(p["waypoints"]) / pair.optimum if p["waypoints"] is not None else None,
        }
        for p in samples
    ]
    db.add_run(exp, pid, values, route.waypoints, progress)


_COLOURS = [
    (255, 225, 25),
    (230, 25, 75),
    (60, 180, 75),
    (0, 130, 200),
    (245, 130, 48),
    (145, 30, 180),
    (70, 240, 240),
    (240, 50, 230),
    (210, 245, 60),
    (128, 128, 0),
    (0, 0, 128),
]


def _draw_routes(
    path: Path, overhead: RasterMap, cost: RasterMap, routes: list[tuple[str, np.ndarray]], pairs: list[Pair]
) -> None:
    """Routes over the overhead image (lethal cells tinted red), one colour per planner, with a legend.

    Starts are white dots, goals white stars.
    """
    img = np.ascontiguousarray(overhead.data[..., :3], dtype=np.uint8).copy()
    if img.shape[:2] != cost.shape:
        img = cv2.resize(img, (cost.shape[1], cost.shape[0]), interpolation=cv2.INTER_AREA)
    lethal = ~np.isfinite(cost.data)
    img[lethal] = (0.5 * img[lethal] + 0.5 * np.array([255, 0, 0])).astype(np.uint8)
    scale = max(1, int(np.ceil(800 / max(img.shape[:2]))))
    img = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)

    def px(xy: np.ndarray) -> np.ndarray:
        rc = cost.world_to_pixel(xy) * scale
        return np.round(rc[..., ::-1]).astype(np.int32)

    names = list(dict.fromkeys(name for name, _ in routes))
    for name, wp in routes:
        if len(wp) >= 2:
            cv2.polylines(
                img, [px(wp).reshape(-1, 1, 2)], False, _COLOURS[names.index(name) % len(_COLOURS)], 2, cv2.LINE_AA
            )
    for pair in pairs:
        cv2.circle(img, tuple(px(pair.start).tolist()), 6, (255, 255, 255), -1)
        cv2.drawMarker(img, tuple(px(pair.goal).tolist()), (255, 255, 255), cv2.MARKER_STAR, 14, 2)
    for i, name in enumerate(names):
        y = 22 + 22 * i
        cv2.rectangle(img, (8, y - 14), (230, y + 6), (0, 0, 0), -1)
        cv2.putText(img, name, (32, y), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (255, 255, 255), 1, cv2.LINE_AA)
        cv2.line(img, (12, y - 4), (28, y - 4), _COLOURS[i % len(_COLOURS)], 3)
    if not cv2.imwrite(str(path), cv2.cvtColor(img, cv2.COLOR_RGB2BGR)):
        raise HybridnavError(f"{path}: could not write the routes image; check the --out folder is writable")
