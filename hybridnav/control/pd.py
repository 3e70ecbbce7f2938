"""GNM's deployment controller: registry tracker `pd`.

visualnav-transformer's `deployment/src/navigate.py` hands its controller the predicted waypoint with
0-based index `--waypoint` 2 (the third, 0.75 s ahead at 4 Hz), and `pd_controller.py` drives towards it
with a proportional law: v = dx/DT, ω = arctan(dy/dx)/DT in the robot frame, DT the frame period, v
clipped to [0, max_v], ω to ±max_w of the robot; a waypoint on the robot turns towards its heading, one
straight to the side turns ±π/(2·DT). Because the target lies about three frame periods ahead, v = dx/DT
asks for about three times the predicted speed, and the robot's own limit decides the speed: the published
controller relies on that clip. Here the limits default to the ones the training data were driven with
(the explorer's `max_speed` and `max_omega`, 1.2 m/s and 1.2 rad/s, hybridnav/data/explore.py), not the
simulated robot's 1.5 m/s top speed, so a policy is not driven faster than anything it was trained on.

Adapted to a world-frame path: the stack's path starts at the robot and continues with the candidate's
waypoints, so the target is `waypoint_index` + 1 vertices after the vertex nearest the robot (at decision
time, the candidate's waypoint `waypoint_index`, as in navigate.py). One deviation: GNM's waypoints are
always predicted ahead, but a world-frame path can lie behind the robot, where arctan(dy/dx) steers the
wrong way, so a target behind makes the robot turn on the spot towards it, and a path's end behind it stops
it. Meant for candidate waypoints spaced about one decision period apart, not for dense routes.
"""

from __future__ import annotations

import math
from typing import Annotated

import numpy as np

from hybridnav.geometry import world_to_robot, wrap_angle
from hybridnav.interfaces import Tracker
from hybridnav.schema import NonNegativeInt, Positive, Range, checked
from hybridnav.types import Command


@checked
class PDTracker(Tracker):
    def __init__(
        self,
        dt: Positive = 0.25,
        waypoint_index: NonNegativeInt = 2,
        v_max: Annotated[float, Range(gt=0.0, le=10.0)] = 1.2,
        omega_max: Annotated[float, Range(gt=0.0, le=10.0)] = 1.2,
        eps: Positive = 1e-8,
    ) -> None:
        self.dt = dt
        self.waypoint_index = int(waypoint_index)
        self.v_max = v_max
        self.omega_max = omega_max
        self.eps = eps

    def reset(self, control_period: float) -> None:
        """Stateless, like GNM's controller; `dt` stays GNM's waypoint period, not the control period."""

    def track(self, pose: np.ndarray, velocity: np.ndarray, path: np.ndarray) -> Command:
        p = np.asarray(path, dtype=np.float64)
        if (
            p.ndim != 2
            or len(p) == 0
            or p.shape[1] < 2
            or not (np.isfinite(p[:, :2]).all() and np.isfinite(pose).all())
        ):
            return Command(0.0, 0.0)
        return self._command(pose, p[:, :2])

    def _command(self, pose: np.ndarray, path: np.ndarray) -> Command:
        nearest = int(np.argmin(np.linalg.norm(path - pose[:2], axis=1)))
        i = min(nearest + 1 + self.waypoint_index, len(path) - 1)
        dx, dy = world_to_robot(path[i], pose)
        if abs(dx) < self.eps and abs(dy) < self.eps:
            if i == 0:
                return Command(0.0, 0.0)
            d = path[i] - path[i - 1]
            v, w = 0.0, float(wrap_angle(math.atan2(d[1], d[0]) - pose[2])) / self.dt
        elif dx < 0.0 and i == len(path) - 1:  # passed the end of the path: done
            v, w = 0.0, 0.0
        elif abs(dx) < self.eps or dx < 0.0:
            v, w = 0.0, math.copysign(math.pi / (2 * self.dt), dy if dy != 0.0 else 1.0)
        else:
            v, w = dx / self.dt, math.atan(dy / dx) / self.dt
        return Command(float(np.clip(v, 0.0, self.v_max)), float(np.clip(w, -self.omega_max, self.omega_max)))
