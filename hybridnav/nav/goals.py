"""GNSS goals in the robot's odometry frame, estimated the way a robot can.

The GNSS goal becomes a world-frame goal through the robot's own GNSS fixes: the average offset
between GNSS and odometry, so GNSS noise gives a noisy goal estimate that improves over the
episode. Route navigation hands several GNSS waypoints: the robot moves on to the next one once
its own estimate says it is within the waypoint radius.
"""

from __future__ import annotations

import numpy as np

from hybridnav.types import GeoReference


class GoalTracker:
    def __init__(self, georef: GeoReference, goals_latlon: np.ndarray, waypoint_radius_m: float) -> None:
        self.georef = georef
        self.goals = np.atleast_2d(georef.to_enu(np.asarray(goals_latlon, dtype=np.float64)))
        self.waypoint_radius_m = float(waypoint_radius_m)
        self.target = 0  # index of the waypoint being driven to
        self.offsets: list[np.ndarray] = []

    def estimate(self) -> np.ndarray:
        """Current target in the world frame: its GNSS position corrected by the mean GNSS−odometry offset."""
        offset = np.mean(self.offsets, axis=0) if self.offsets else np.zeros(2)
        return self.goals[self.target] - offset

    def update(self, pose: np.ndarray, gnss: np.ndarray) -> np.ndarray:
        """Add a GNSS fix taken at odometry `pose`, advance past waypoints believed reached; the target estimate."""
        self.offsets.append(self.georef.to_enu(np.asarray(gnss, dtype=np.float64)) - pose[:2])
        goal = self.estimate()
        while self.target < len(self.goals) - 1 and np.linalg.norm(goal - pose[:2]) <= self.waypoint_radius_m:
            self.target += 1
            goal = self.estimate()
        return goal
