"""One closed-loop episode, and the worker entry point that runs one EpisodeTask.

Workers keep built worlds and agents between episodes (building a world renders its overhead map;
loading a model reads a checkpoint), so a sweep pays for them once per worker. Agents are built
under a seed derived from their config, so their weights do not depend on which worker built them,
and every episode reseeds every RNG from (agent, scenario, seed): the same seed gives the same
metrics in any worker, in any order.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import signal
import threading
import time
import traceback
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace
from typing import Any

import cv2
import numpy as np

from hybridnav.errors import HybridnavError
from hybridnav.eval.closed_loop.agent import Agent, build_agent
from hybridnav.eval.closed_loop.experiment import import_plugins
from hybridnav.eval.closed_loop.outcome import EpisodeOutcome
from hybridnav.eval.closed_loop.scenarios import EpisodePlan, FreeSpace, derive_seed, sample_episode
from hybridnav.eval.closed_loop.specs import AgentSpec, EpisodeTask, ScenarioSpec
from hybridnav.eval.closed_loop.traversal import traversal_poses, traversal_views
from hybridnav.gl import choose_gl_backend
from hybridnav.interfaces import World
from hybridnav.lru import LRUCache
from hybridnav.nav.stack import Mission, NavigationStack, Robot
from hybridnav.seeding import seed_everything
from hybridnav.types import PrivilegedInputs, Route

TRAJECTORY_PERIOD_S = 0.5  # stored trajectories are downsampled to this spacing
OVERHEAD_MAX_PX = 768  # overhead thumbnails sent to the store for trajectory plots
_CACHE_WORLDS, _CACHE_AGENTS = 3, 8

_worlds: LRUCache[str, tuple[World, FreeSpace]] = LRUCache(_CACHE_WORLDS)
_agents: LRUCache[str, Agent] = LRUCache(_CACHE_AGENTS)
_prepared = False


def goal_views(world: World, plan: EpisodePlan, reset_seed: int) -> list[np.ndarray]:
    """The camera image at each goal, facing the way the robot would arrive (an image-goal's o_w)."""
    views, previous = [], plan.start[:2]
    for goal in plan.goals:
        yaw = math.atan2(goal[1] - previous[1], goal[0] - previous[0])
        obs, _ = world.reset(seed=reset_seed, options={"start": (float(goal[0]), float(goal[1]), yaw)})
        views.append(np.array(obs.rgb, copy=True))
        previous = goal
    return views


def run_episode(
    world: World, agent: Agent, plan: EpisodePlan, scenario: ScenarioSpec, reset_seed: int, recorder: Any = None
) -> tuple[dict[str, Any], np.ndarray]:
    """Drive one episode; returns (metrics, true trajectory (T, 4) as t, x, y, yaw).

    The stack gets what a robot has; the world's truth reaches it only as PrivilegedInputs, and only
    when one of its components asks for them (an oracle global model)."""
    stack = agent.stack
    images = goal_views(world, plan, reset_seed) if agent.spec.goal_image else None
    nodes = topological_nodes(world, agent, plan, reset_seed)
    obs, info = world.reset(seed=reset_seed, options={"start": tuple(float(v) for v in plan.start)})
    now = {"info": info}  # the latest step's truth, read by a PrivilegedObserver's true_pose
    stack.reset(
        obs,
        Robot(world.camera, world.georef, float(world.dt)),
        Mission(plan.goals_latlon, scenario.waypoint_radius_m, images, nodes),
        overhead=world.overhead_map() if stack.needs_overhead else None,
        privileged=PrivilegedInputs(world.cost_grid(), true_pose=lambda: np.asarray(now["info"]["true_pose"]))
        if stack.needs_privileged
        else None,
    )
    if recorder is not None:
        recorder.episode_start(world, stack, plan)
    dt = float(world.dt)
    pose = np.asarray(info.get("true_pose", obs.pose), dtype=np.float64)
    rows = [(float(info.get("time", obs.time)), *pose)]
    outcome = EpisodeOutcome(plan, scenario)
    for _ in range(outcome.max_steps(dt)):
        decisions_before = stack.decision_count
        command = stack.act(obs)
        if recorder is not None:
            recorder.step(obs, pose, stack, stack.decision_count != decisions_before)
        obs, info = world.step(command, render=stack.wants_image(float(obs.time) + dt))
        now["info"] = info
        pose = np.asarray(info["true_pose"], dtype=np.float64)
        rows.append((float(info["time"]), *pose))
        if outcome.update(pose, info):
            break
    traj = np.asarray(rows, dtype=np.float64)
    if recorder is not None:
        recorder.step(obs, pose, stack, False)
        recorder.close()
    timings = stack.timings
    metrics = outcome.metrics(traj, getattr(world, "max_speed", None), timings.inference_ms, timings.planning_ms)
    metrics.update(
        {
            "decisions": int(stack.decision_count),
            "replans": int(stack.replans),
            "global_map_ms": timings.global_map_ms,
            "selection_ms_median": float(np.median(timings.selection_ms)) if timings.selection_ms else float("nan"),
            "planning_ms_p95": float(np.percentile(timings.planning_ms, 95)) if timings.planning_ms else float("nan"),
            # the first plan (from the start, the same for every planner) and how often a plan found a route
            "route_found_rate": float(np.mean(timings.route_found)) if timings.route_found else float("nan"),
            "route_length_m": timings.first_route_length_m,
            "route_cost": timings.first_route_cost,
            "route_xy": route_polyline(stack.first_route),
            # What the selector had to choose between: mean pairwise end-point distance of the K candidates.
            "candidate_spread_m": float(np.nanmean(timings.candidate_spread_m))
            if timings.candidate_spread_m
            else float("nan"),
            "random_init": bool(agent.random_init),
            "learned_local_model": bool(agent.learned),
            # what "auto" resolved to: floats, and so chaotic episodes, depend on it
            "local_runtime": stack.local_runtime,
            **topological_metrics(stack, plan, traj),
        }
    )
    return metrics, traj


def topological_nodes(world: World, agent: Agent, plan: EpisodePlan, reset_seed: int) -> list[np.ndarray] | None:
    """The traversal's node images for a topological agent (None for the others)."""
    if not agent.spec.topological_map:
        return None
    if plan.traversal is None:
        raise HybridnavError(
            f"agent '{agent.spec.name}' follows a topological map but the episode has no traversal; "
            "set traversal = true in the scenario"
        )
    return traversal_views(world, plan.traversal, reset_seed)


def topological_metrics(stack: NavigationStack, plan: EpisodePlan, traj: np.ndarray) -> dict[str, Any]:
    """Localisation against the truth, for a topological agent: the node it last localised to and the node nearest
    its true final position, of how many, and how many nodes off it was on average over its decisions (against
    the node nearest its true position at each decision, traj's rows being (t, x, y, yaw))."""
    if stack.topomap is None or plan.traversal is None:
        return {}
    nodes = np.asarray(plan.traversal, dtype=np.float64)[:, :2]

    def nearest(xy: np.ndarray) -> np.ndarray:
        return np.argmin(np.linalg.norm(xy[:, None, :] - nodes[None], axis=-1), axis=1)

    times, localised = np.array(stack.topomap.localised, dtype=np.float64).reshape(-1, 2).T
    rows = np.clip(np.searchsorted(traj[:, 0], times - 1e-6), 0, len(traj) - 1)
    error = np.abs(localised - nearest(traj[rows, 1:3]))
    return {
        "topomap_nodes": len(nodes),
        "topomap_node": int(stack.topomap.node),
        "topomap_true_node": int(nearest(traj[-1:, 1:3])[0]),
        "topomap_node_error": float(error.mean()) if error.size else float("nan"),
    }


ROUTE_POINTS = 60  # at most this many route vertices are stored, for the report's plots


def route_polyline(route: Route | None) -> list[list[float]] | None:
    """The first global route as [[x, y], ...] rounded to 0.1 m (every k-th vertex, ends kept), or None."""
    if route is None or not route.found or len(route.waypoints) == 0:
        return None
    xy = np.asarray(route.waypoints, dtype=np.float64)
    keep = np.unique(np.r_[np.arange(0, len(xy), max(1, -(-len(xy) // ROUTE_POINTS))), len(xy) - 1])
    return np.round(xy[keep], 1).tolist()


def downsample(traj: np.ndarray, period: float = TRAJECTORY_PERIOD_S) -> list[list[float]]:
    """Keep one row per `period` seconds plus the last, rounded to mm: enough to draw, small to store."""
    if len(traj) == 0:
        return []
    keep = [0]
    for i in range(1, len(traj)):
        if traj[i, 0] - traj[keep[-1], 0] >= period - 1e-9:
            keep.append(i)
    if keep[-1] != len(traj) - 1:
        keep.append(len(traj) - 1)
    return np.round(traj[keep], 3).tolist()


# ---------------------------------------------------------------------------------------- worker side
def _prepare_process(plugins: tuple[str, ...]) -> None:
    """Headless GL before any world imports MuJoCo, one torch thread per worker (workers are the
    parallelism), plugin components. Ray workers do not inherit the parent's environment."""
    global _prepared
    if not _prepared:
        import torch

        choose_gl_backend()
        torch.set_num_threads(1)
        _prepared = True
    import_plugins(plugins)


def _world(task: EpisodeTask) -> tuple[World, FreeSpace]:
    def make() -> tuple[World, FreeSpace]:
        world = task.world.build()
        planner = task.reference_planner.build() if task.reference_planner else None
        return world, FreeSpace(world, planner)

    key = json.dumps(
        [task.world.to_dict(), task.reference_planner.to_dict() if task.reference_planner else None],
        sort_keys=True,
        default=str,
    )
    return _worlds.get(key, make)


def agent_key(spec: AgentSpec) -> str:
    return json.dumps(spec.to_dict(), sort_keys=True, default=str)


def _agent(spec: AgentSpec) -> Agent:
    def make() -> Agent:
        seed_everything(derive_seed("agent", agent_key(spec)))
        return build_agent(spec)

    return _agents.get(agent_key(spec), make)


def world_key(task: EpisodeTask) -> str:
    return hashlib.sha1(json.dumps(task.world.to_dict(), sort_keys=True, default=str).encode()).hexdigest()[:12]


def _overhead_thumbnail(world: World) -> dict[str, Any]:
    overhead = world.overhead_map()
    img = np.asarray(overhead.data)
    scale = min(1.0, OVERHEAD_MAX_PX / max(img.shape[:2]))
    if scale < 1.0:
        img = cv2.resize(img, (int(img.shape[1] * scale), int(img.shape[0] * scale)), interpolation=cv2.INTER_AREA)
    if img.dtype != np.uint8:
        img = np.clip(img * (255.0 if img.max() <= 1.0 else 1.0), 0, 255).astype(np.uint8)
    ok, png = cv2.imencode(".png", cv2.cvtColor(img, cv2.COLOR_RGB2BGR) if img.ndim == 3 else img)
    return {
        "png": png.tobytes() if ok else b"",
        "x_min": overhead.x_min,
        "y_max": overhead.y_max,
        "resolution": overhead.resolution / scale,
    }


class EpisodeTimeout(Exception):
    pass


@contextmanager
def wall_clock_limit(seconds: float) -> Iterator[None]:
    """Raise EpisodeTimeout in this thread after `seconds` of wall-clock time, so a hung component
    fails its episode instead of stalling the sweep. A no-op off the main thread (SIGALRM) or at 0."""
    if seconds <= 0 or threading.current_thread() is not threading.main_thread():
        yield
        return

    def expire(signum: int, frame: Any) -> None:
        raise EpisodeTimeout(f"episode exceeded its wall-clock limit of {seconds:g} s ([experiment] episode_timeout_s)")

    previous = signal.signal(signal.SIGALRM, expire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, previous)


def run_task(task: EpisodeTask) -> dict[str, Any]:
    """Run one episode; never raises (a failure is a result the sweep stores and reports)."""
    start = time.perf_counter()
    result: dict[str, Any] = {"pid": os.getpid(), "world_key": world_key(task)}
    try:
        with wall_clock_limit(task.wall_timeout_s):
            _run_task(task, result)
    except Exception as exc:  # a crashing component must not stop the sweep: report it instead
        tb = traceback.format_exception(type(exc), exc, exc.__traceback__)
        result.update(status="failed", error=f"{type(exc).__name__}: {exc}", traceback="".join(tb[-6:]))
    result["wall_s"] = time.perf_counter() - start
    return result


def _run_task(task: EpisodeTask, result: dict[str, Any]) -> None:
    """Build (or reuse) the world and agent, draw the episode, drive it; fills `result`."""
    _prepare_process(task.plugins)
    world, space = _world(task)
    agent = _agent(task.agent)
    plan = sample_episode(task.scenario, world, space, task.seed)
    if task.agent.topological_map and task.scenario.traversal:
        plan = replace(plan, traversal=traversal_poses(plan, task.scenario, world, space))
    seed_everything(derive_seed("run", task.agent.name, task.scenario.name, task.seed))
    recorder = None
    if task.record_path:
        from hybridnav.eval.closed_loop.recording import EpisodeRecorder

        recorder = EpisodeRecorder(task.record_path, f"{task.agent.name} / {task.scenario.name} / {task.seed}")
    metrics, traj = run_episode(
        world, agent, plan, task.scenario, derive_seed("world", task.scenario.sampling_key(), task.seed), recorder
    )
    metrics.update({"kind": task.scenario.kind, "difficulty": task.scenario.difficulty})
    result.update(
        status="ok",
        metrics=metrics,
        trajectory=downsample(traj),
        goals=np.round(plan.goals, 3).tolist(),
        start=np.round(plan.start, 3).tolist(),
    )
    if task.send_overhead:
        result["overhead"] = _overhead_thumbnail(world)
