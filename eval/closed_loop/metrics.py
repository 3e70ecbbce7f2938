"""Per-episode closed-loop metrics, from the true trajectory (never the robot's own estimate).

SPL follows Anderson et al. 2018: success · ℓ / max(ℓ, path length). ℓ is the shortest path to where
success begins: the geodesic start → goal on the true cost grid (the reference grid planner's route,
or the straight line when it is free; the episode records which) minus the success radius, clipped
at 0. Measured to the goal point instead, every successful path between d − r and d would score 1,
and with 2 m radii on 4–10 m goals SPL would tell efficient paths from wasteful ones poorly
(docs/metrics.md has the definition and its sources).

The BARN score (the BARN Challenge, Xiao et al. 2022, arXiv:2208.10473, as computed by the challenge's
run.py) rewards time: success · OT / clip(AT, 2·OT, 8·OT), with OT = the reference path's length at the
robot's top speed and AT the time taken. SPL cannot tell a fast robot from a slow one on the same path.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hybridnav.geometry import path_length


def spl(success: bool, shortest_m: float, path_m: float, success_radius_m: float) -> float:
    """One episode's SPL; shortest_m is the geodesic to the goal itself, success_radius_m the disk around it."""
    if not success:
        return 0.0
    to_disk = max(0.0, shortest_m - success_radius_m)
    if to_disk <= 0.0:
        return 1.0
    return float(to_disk / max(to_disk, path_m))


def barn_score(success: bool, shortest_m: float, time_s: float, max_speed_mps: float) -> float:
    """One episode's BARN score in [0, 0.5]: 0.5 at twice the optimal time or faster, 0.125 at 8× or slower."""
    if not success:
        return 0.0
    optimal = shortest_m / max_speed_mps
    if optimal <= 0.0:
        return 0.5
    return float(optimal / np.clip(time_s, 2.0 * optimal, 8.0 * optimal))


def displacement(xy: np.ndarray) -> float:
    """Net distance from the start to where the episode ended (the paper's Table III)."""
    xy = np.asarray(xy, dtype=np.float64)
    return float(np.linalg.norm(xy[-1] - xy[0])) if len(xy) else 0.0


def summary_ms(values: list[float]) -> tuple[float, float]:
    """(mean, median) in ms; NaN when there was nothing to time (e.g. no planner)."""
    if not values:
        return float("nan"), float("nan")
    arr = np.asarray(values, dtype=np.float64)
    return float(arr.mean()), float(np.median(arr))


def episode_metrics(
    xy: np.ndarray,
    duration_s: float,
    success: bool,
    collisions: int,
    shortest_m: float,
    goal: np.ndarray,
    inference_ms: list[float],
    planning_ms: list[float],
    success_radius_m: float,
    max_speed_mps: float | None = None,
) -> dict[str, Any]:
    """Metrics of one episode; `xy` is the true (T, 2) trajectory at the world's step rate. The BARN score
    needs the robot's top speed; a world that does not say (max_speed_mps None) gets none."""
    length = path_length(xy)
    inf_mean, inf_median = summary_ms(inference_ms)
    plan_mean, plan_median = summary_ms(planning_ms)
    return {
        "success": bool(success),
        "collisions": int(collisions),
        "displacement_m": displacement(xy),
        "path_length_m": length,
        "avg_velocity_mps": length / duration_s if duration_s > 0 else 0.0,
        "spl": spl(success, shortest_m, length, success_radius_m),
        "shortest_path_m": float(shortest_m),
        "final_goal_distance_m": float(np.linalg.norm(np.asarray(xy[-1]) - np.asarray(goal))),
        "episode_time_s": float(duration_s),
        "max_speed_mps": None if max_speed_mps is None else float(max_speed_mps),
        "barn_score": None if max_speed_mps is None else barn_score(success, shortest_m, duration_s, max_speed_mps),
        "inference_ms_mean": inf_mean,
        "inference_ms_median": inf_median,
        "planning_ms_mean": plan_mean,
        "planning_ms_median": plan_median,
    }


FAILURES = ("none", "collision", "stuck", "tipped", "timeout")


def failure_reason(success: bool, collisions: int, info: dict[str, Any]) -> str:
    """Why an episode failed, first cause first: a robot that tipped over or sank in has also run out of time,
    and one that touched an obstacle on its way to the goal fails on the contact (the paper's rule)."""
    if success:
        return "none"
    if info.get("tipped"):
        return "tipped"
    if info.get("stuck"):
        return "stuck"
    return "collision" if collisions else "timeout"
