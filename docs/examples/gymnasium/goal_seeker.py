"""A scripted policy, run through the Gymnasium environment and then as a local-planner plugin (docs/gymnasium.md).

`goal_seeker` maps the goal in the robot frame to a velocity command: turn towards it, and drive forward as much
as it lies ahead. `GoalSeeker` is the same policy as a local planner: it rolls the policy forward from the robot
for `horizon` steps of 0.25 s (the spacing of the stack's waypoints) and proposes that path, which the stack's
tracker then follows. An experiment loads this file with `[experiment] plugins = ["goal_seeker.py"]`.
"""

from __future__ import annotations

import math

import numpy as np

from hybridnav.geometry import world_to_robot
from hybridnav.interfaces import LocalPlanner
from hybridnav.registry import register
from hybridnav.types import RECORD_DT, Candidates, DecisionInput


def goal_seeker(goal: np.ndarray, max_speed: float = 1.0, gain: float = 1.5, max_omega: float = 1.5) -> np.ndarray:
    """(v, ω) in m/s and rad/s towards a goal (x forward, y left, metres)."""
    bearing = math.atan2(float(goal[1]), float(goal[0]))
    return np.array([max_speed * max(0.0, math.cos(bearing)), float(np.clip(gain * bearing, -max_omega, max_omega))])


@register("local_model", "goal-seeker")
class GoalSeeker(LocalPlanner):
    context_size = 0
    image_size = None  # plans from decision.scene (the goal), reads no images

    def __init__(self, horizon: int = 8, max_speed: float = 1.0) -> None:
        self.horizon, self.max_speed = horizon, max_speed

    def propose(self, decision: DecisionInput, num_candidates: int) -> Candidates:
        goal, pose, points = np.asarray(decision.scene.goal, dtype=np.float64), np.zeros(3), []
        for _ in range(self.horizon):
            v, omega = goal_seeker(world_to_robot(goal, pose), self.max_speed)
            pose = pose + RECORD_DT * np.array([v * math.cos(pose[2]), v * math.sin(pose[2]), omega])
            points.append([pose[0], pose[1], math.cos(pose[2]), math.sin(pose[2])])
        waypoints = np.asarray(points)[None]
        return Candidates(waypoints, np.zeros(1), goal[None].copy())
