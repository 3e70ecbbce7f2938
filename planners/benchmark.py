"""Planner benchmark: random start–goal pairs on generated worlds, scored on the TRUE cost map.

Each world gives its ground-truth cost grid (and overhead image). Planners plan on a cost map built
from a probability map: the truth (p = 1 − cost) and, with a GBPM checkpoint, the GBPM's prediction.
Whatever map a route was planned on, it is scored on the true cost map, and divided by the exact
grid optimum there (so a GBPM route's ratio also measures the map's quality). Results go to OMPL's
benchmark database (Planner Arena), Markdown + CSV tables, and one PNG of routes per world and map.
"""

from __future__ import annotations

import csv
import inspect
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from hybridnav.errors import HybridnavError
from hybridnav.progress import bar
from hybridnav.registry import create, get
from hybridnav.types import RasterMap
from hybridnav.planners.costmap import CostTransform, cost_from_true_cost
from hybridnav.planners.grid import GridAStarPlanner
from hybridnav.planners.ompl_benchmark_db import STATUS_NAMES, BenchmarkDB
from hybridnav.planners.route_metrics import RouteEvaluator

DEFAULT_PLANNERS = ["grid-astar", "ompl-rrtstar", "ompl-informed-rrtstar", "ompl-bitstar", "ompl-prmstar",
                    "ompl-fmtstar", "ompl-rrtconnect"]


@dataclass
class BenchmarkConfig:
    out: Path
    worlds: int = 2
    pairs: int = 5
    time_budget: float = 1.0
    planners: list[str] = field(default_factory=lambda: list(DEFAULT_PLANNERS))
    gbpm: str | None = None
    source: str = "world"  # "world" (MujocoOutdoorWorld) or "synthetic" (smooth random cost)
    seed: int = 0
    world_size_m: float = 200.0
    min_distance_m: float = 40.0
    transform: CostTransform = field(default_factory=CostTransform)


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
    return WorldMaps(f"synthetic{seed}", RasterMap(cost, resolution, -half, half), RasterMap(rgb, resolution, -half, half))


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


def sample_pairs(truth_cost: RasterMap, count: int, min_distance: float, rng: np.random.Generator,
                 grid: GridAStarPlanner) -> list[tuple[np.ndarray, np.ndarray, Any]]:
    """Start–goal pairs on free cells that the true map connects, at least `min_distance` apart."""
    free = np.argwhere(np.isfinite(truth_cost.data))
    if len(free) < 2:
        raise HybridnavError("benchmark world has fewer than two free cells; try another --seed or world size")
    pairs: list[tuple[np.ndarray, np.ndarray, Any]] = []
    for _ in range(200 * count):
        if len(pairs) == count:
            break
        s, g = truth_cost.pixel_to_world(free[rng.choice(len(free), 2, replace=False)])
        if np.linalg.norm(g - s) < min_distance:
            continue
        optimum = grid.plan(truth_cost, s, g, 0.0)
        if optimum.found:
            pairs.append((s, g, optimum))
    if len(pairs) < count:
        raise HybridnavError(f"found only {len(pairs)} of {count} connected start–goal pairs at least "
                             f"{min_distance} m apart; lower --min-distance or use another --seed")
    return pairs


def run_benchmark(cfg: BenchmarkConfig) -> Path:
    """Run (or resume) the benchmark into cfg.out; returns the Markdown summary's path."""
    for name in cfg.planners:
        get("global_planner", name)  # unknown names fail here, listing the known ones
    if not cfg.time_budget > 0:
        raise HybridnavError(f"--time-budget must be > 0 s, got {cfg.time_budget}")
    if cfg.source not in ("world", "synthetic"):
        raise HybridnavError(f"--source must be 'world' or 'synthetic', got {cfg.source!r}")
    cfg.out.mkdir(parents=True, exist_ok=True)
    gbpm = _load_gbpm(cfg.gbpm) if cfg.gbpm else None
    sources = ["ground-truth"] + (["gbpm"] if gbpm else [])
    planners = {name: create("global_planner", name) for name in cfg.planners}
    db = BenchmarkDB(cfg.out / "results.db")
    grid = GridAStarPlanner()
    total = cfg.worlds * len(sources) * len(planners) * cfg.pairs
    progress = bar("planner benchmark", total=total, unit="plan", initial=0)
    make_world: Callable[[int, float], WorldMaps] = mujoco_world if cfg.source == "world" else synthetic_world
    try:
        for w in range(cfg.worlds):
            world_seed = cfg.seed + w
            maps = make_world(world_seed, cfg.world_size_m)
            truth_cost = cost_from_true_cost(maps.truth, cfg.transform)
            evaluator = RouteEvaluator(truth_cost)
            pairs = sample_pairs(truth_cost, cfg.pairs, cfg.min_distance_m, np.random.default_rng(world_seed), grid)
            for source in sources:
                plan_map = truth_cost if source == "ground-truth" else cfg.transform(gbpm.predict(maps.overhead), "GBPM map")
                exp = db.experiment(f"{maps.name}-{source}", cfg.time_budget, cfg.pairs, world_seed,
                                    setup=f"{cfg.source} world seed {world_seed} ({cfg.world_size_m} m), pairs >= "
                                          f"{cfg.min_distance_m} m apart, planning map {source}"
                                          f"{f' ({cfg.gbpm})' if source == 'gbpm' else ''}, scored on the "
                                          f"ground-truth cost; cost transform {cfg.transform}",
                                    properties={"world seed": world_seed, "map source": source,
                                                "map cells": int(truth_cost.data.size)})
                for name, planner in planners.items():
                    pid = db.planner_config(name, _settings(planner))
                    for i, (s, g, optimum) in enumerate(pairs):
                        if not db.has_run(exp, pid, i):
                            _one_run(db, exp, pid, i, planner, plan_map, s, g, optimum, evaluator, cfg.time_budget)
                        progress.update(1)
                _draw_routes(cfg.out / f"routes_{maps.name}_{source}.png", maps.overhead, truth_cost,
                             db.routes(f"{maps.name}-{source}"), pairs)
    finally:
        progress.close()
        db.close()
    return write_tables(cfg.out, BenchmarkDB(cfg.out / "results.db"), sources)


def _settings(planner: Any) -> dict[str, Any]:
    """The constructor parameters a planner was built with (its plannerConfigs settings)."""
    params = inspect.signature(type(planner)).parameters
    return {name: getattr(planner, name) for name in params if hasattr(planner, name)}


def _load_gbpm(checkpoint: str) -> Any:
    from hybridnav.models.gbpm import GBPMGlobalModel

    return GBPMGlobalModel(checkpoint=checkpoint)


def _one_run(db: BenchmarkDB, exp: int, pid: int, pair: int, planner: Any, plan_map: RasterMap, s: np.ndarray,
             g: np.ndarray, optimum: Any, evaluator: RouteEvaluator, budget: float) -> None:
    route = planner.plan(plan_map, s, g, budget)
    stats = getattr(planner, "last_stats", {}) or {}
    status = stats.get("status", "Exact solution" if route.found else "Infeasible")
    simplification = float(stats.get("simplification_time", 0.0))
    values: dict[str, Any] = {
        "time": route.planning_time - simplification, "simplification time": simplification,
        "status": STATUS_NAMES.index(status) if status in STATUS_NAMES else 0,
        "solved": route.found, "approximate solution": status == "Approximate solution",
        "best cost": route.cost, "graph states": stats.get("graph_states"), "optimal cost": optimum.cost,
        "pair": pair, "start x": s[0], "start y": s[1], "goal x": g[0], "goal y": g[1],
    }
    if route.found:
        m = evaluator(route.waypoints)
        values.update({"correct solution": math.isfinite(m.cost), "solution length": m.length,
                       "solution smoothness": m.smoothness, "solution clearance": m.clearance,
                       "solution segments": len(route.waypoints) - 1, "true cost": m.cost,
                       "cost ratio": m.cost / optimum.cost, "mean cost": m.mean_cost, "max cost": m.max_cost})
    else:
        values["correct solution"] = False
    db.add_run(exp, pid, values, route.waypoints)


SUMMARY_COLUMNS = ["map", "planner", "runs", "success", "time_s", "cost_ratio_median", "cost_ratio_mean",
                   "length_m", "smoothness", "clearance_m", "mean_cost", "max_cost"]


def summarise(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per (planning map, planner): success = solved with a route valid on the true map."""
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in rows:
        source = "gbpm" if r["experiment"].endswith("-gbpm") else "ground-truth"
        groups.setdefault((source, r["planner"]), []).append(r)
    out = []
    for (source, planner), rs in sorted(groups.items()):
        ok = [r for r in rs if r["solved"] and r["correct_solution"]]

        def mean(key: str, items: list[dict[str, Any]] = ok) -> float:
            vals = [r[key] for r in items if r[key] is not None]
            return float(np.mean(vals)) if vals else math.nan

        ratios = [r["cost_ratio"] for r in ok if r["cost_ratio"] is not None]
        out.append({"map": source, "planner": planner, "runs": len(rs), "success": len(ok) / len(rs),
                    "time_s": mean("time", rs), "cost_ratio_median": float(np.median(ratios)) if ratios else math.nan,
                    "cost_ratio_mean": mean("cost_ratio"), "length_m": mean("solution_length"),
                    "smoothness": mean("solution_smoothness"), "clearance_m": mean("solution_clearance"),
                    "mean_cost": mean("mean_cost"), "max_cost": mean("max_cost")})
    return out


def write_tables(out: Path, db: BenchmarkDB, sources: list[str]) -> Path:
    summary = summarise(db.rows())
    db.conn.close()
    with open(out / "summary.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=SUMMARY_COLUMNS)
        writer.writeheader()
        writer.writerows(summary)
    fmt = {"success": "{:.0%}", "time_s": "{:.3f}", "cost_ratio_median": "{:.3f}", "cost_ratio_mean": "{:.3f}",
           "length_m": "{:.1f}", "smoothness": "{:.4f}", "clearance_m": "{:.2f}", "mean_cost": "{:.3f}",
           "max_cost": "{:.3f}"}
    lines = ["# Planner benchmark", "",
             f"Planning maps: {', '.join(sources)}." + ("" if "gbpm" in sources else
                                                         " Ground-truth map only: no GBPM checkpoint was given (--gbpm)."),
             "Every route is scored on the ground-truth cost map; cost ratio = route cost / exact 8-connected grid "
             "optimum there (a continuous route can go below 1, down to ~0.92). Success = an exact solution that is "
             "valid on the true map. time = planning time (s) without simplification. Means are over successful "
             "runs; smoothness is OMPL's (squared turning angle per metre, 0 = straight); clearance = min distance "
             "to a lethal cell (m); mean/max cost per metre along the route (Nav2's planner benchmark reports both). "
             f"Generated {time.strftime('%Y-%m-%d %H:%M')}; open results.db in Planner Arena.", "",
             "| " + " | ".join(SUMMARY_COLUMNS) + " |", "|" + "---|" * len(SUMMARY_COLUMNS)]
    for row in summary:
        cells = [fmt[k].format(row[k]) if k in fmt and not (isinstance(row[k], float) and math.isnan(row[k]))
                 else ("–" if isinstance(row[k], float) and math.isnan(row[k]) else str(row[k])) for k in SUMMARY_COLUMNS]
        lines.append("| " + " | ".join(cells) + " |")
    path = out / "summary.md"
    path.write_text("\n".join(lines) + "\n")
    return path


_COLOURS = [(255, 225, 25), (230, 25, 75), (60, 180, 75), (0, 130, 200), (245, 130, 48), (145, 30, 180), (70, 240, 240),
            (240, 50, 230), (210, 245, 60), (128, 128, 0), (0, 0, 128)]


def _draw_routes(path: Path, overhead: RasterMap, cost: RasterMap, routes: list[tuple[str, np.ndarray]],
                 pairs: list[tuple[np.ndarray, np.ndarray, Any]]) -> None:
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
            cv2.polylines(img, [px(wp).reshape(-1, 1, 2)], False, _COLOURS[names.index(name) % len(_COLOURS)], 2,
                          cv2.LINE_AA)
    for s, g, _ in pairs:
        cv2.circle(img, tuple(px(s).tolist()), 6, (255, 255, 255), -1)
        cv2.drawMarker(img, tuple(px(g).tolist()), (255, 255, 255), cv2.MARKER_STAR, 14, 2)
    for i, name in enumerate(names):
        y = 22 + 22 * i
        cv2.rectangle(img, (8, y - 14), (230, y + 6), (0, 0, 0), -1)
        cv2.putText(img, name, (32, y), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (255, 255, 255), 1, cv2.LINE_AA)
        cv2.line(img, (12, y - 4), (28, y - 4), _COLOURS[i % len(_COLOURS)], 3)
    if not cv2.imwrite(str(path), cv2.cvtColor(img, cv2.COLOR_RGB2BGR)):
        raise HybridnavError(f"{path}: could not write the routes image; check the --out folder is writable")
