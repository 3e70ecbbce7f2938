"""When an episode ends and how it went: the one set of rules the harness and the Gymnasium environment share.

The rules are the paper's: the final goal counts as reached within the success radius of the true position,
after every intermediate waypoint has been passed within its own radius; an episode that touched an obstacle
on its way does not succeed; a robot that rolled over or sank in cannot go on; `stop_on_collision` ends the
episode at its first contact. Both drivers feed the same true poses and step facts through `update`, so an
episode driven by the same commands ends at the same step with the same outcome whichever drives it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from hybridnav.eval.closed_loop.metrics import episode_metrics, failure_reason
from hybridnav.eval.closed_loop.scenarios import EpisodePlan
from hybridnav.eval.closed_loop.specs import ScenarioSpec


@dataclass
class EpisodeOutcome:
    """Progress of one episode along its plan, updated after every world step."""

    plan: EpisodePlan
    scenario: ScenarioSpec
    collisions: int = 0
    touching: bool = False
    reached: int = 0  # waypoints passed; len(plan.goals) once the final goal is reached
    success: bool = False
    last_info: dict[str, Any] | None = None

    @property
    def time_limit_s(self) -> float:
        return self.scenario.episode_time_limit(self.plan.shortest_path_m)

    def max_steps(self, dt: float) -> int:
        """World steps the episode may take before it runs out of time."""
        return int(math.ceil(self.time_limit_s / dt - 1e-9))

    def update(self, pose: np.ndarray, info: dict[str, Any]) -> bool:
        """Take one step's true pose and facts; True when the episode ends here (anything but the time limit)."""
        self.last_info = info
        hit = bool(info["collision"])
        self.collisions += int(hit and not self.touching)  # count contacts, not the steps spent touching
        self.touching = hit
        goals, final, radius = self.plan.goals, len(self.plan.goals) - 1, self.scenario.waypoint_radius_m
        while self.reached < final and np.linalg.norm(pose[:2] - goals[self.reached]) <= radius:
            self.reached += 1
        if self.reached == final and np.linalg.norm(pose[:2] - goals[final]) <= self.scenario.success_radius_m:
            self.reached, self.success = final + 1, self.collisions == 0
            return True
        if self.collisions and self.scenario.stop_on_collision:
            return True
        return bool(info.get("tipped") or info.get("stuck"))  # the robot cannot go on: rolled over, or sunk in

    @property
    def failure(self) -> str:
        return failure_reason(self.success, self.collisions, self.last_info or {})

    def metrics(
        self,
        traj: np.ndarray,
        max_speed_mps: float | None,
        inference_ms: list[float] | None = None,
        planning_ms: list[float] | None = None,
    ) -> dict[str, Any]:
        """The report's per-episode metrics that depend on the drive alone, from the true (T, 4) t, x, y, yaw
        trajectory; the harness adds what its navigation stack measured."""
        plan = self.plan
        metrics = episode_metrics(
            traj[:, 1:3],
            float(traj[-1, 0] - traj[0, 0]),
            self.success,
            self.collisions,
            plan.shortest_path_m,
            plan.goals[-1],
            inference_ms or [],
            planning_ms or [],
            self.scenario.success_radius_m,
            max_speed_mps,
        )
        metrics.update(
            {
                "failure": self.failure,
                "time_limit_s": self.time_limit_s,
                **plan.difficulty,
                "goal_distance_m": plan.goal_distance_m,
                "shortest_path_source": plan.shortest_path_source,
                "waypoints_reached": int(self.reached),
                "waypoints_total": int(len(plan.goals)),
                "canopy_fraction": plan.canopy_fraction,
            }
        )
        return metrics
