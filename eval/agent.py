"""A closed-loop agent: registry components glued together at a decision rate and a control rate.

The world steps at its own dt. The camera is only rendered when a frame is needed (a decision or a
context capture), because rendering dominates the cost of a step. Context frames are kept at the
training data's spacing (RECON's 4 Hz), whatever the decision rate, so the model sees what it was
trained on. The GNSS goal becomes a world-frame goal through the robot's own GNSS fixes: the
average offset between GNSS and odometry, so GNSS noise gives a noisy goal estimate that improves
over the episode, as it would on a robot.

The tracker runs at most once per world step (control_hz above 1/dt needs a world with a smaller dt).
Route navigation hands the agent several GNSS waypoints: it moves to the next one once its own
estimate is within the waypoint radius, and the planner replans for each new target, when the
robot strays more than replan_distance_m from its route, or (while no route exists) every 2 s.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
import torch

from hybridnav.eval.experiment import AgentSpec
from hybridnav.errors import HybridnavError
from hybridnav.geometry import robot_to_world
from hybridnav.interfaces import SelectionContext, World
from hybridnav.types import Candidates, Command, Observation, RasterMap, Route

MODEL_WIDTH, MODEL_HEIGHT = 128, 96  # the models' input size (the paper's 128×96)
_EPS = 1e-6
NO_ROUTE_RETRY_S = 2.0  # while the planner finds no route, ask again this often


def cost_from_probability(prob: RasterMap, spec: AgentSpec) -> RasterMap:
    """The planners' cost map (cost per metre, inf lethal, inflated by the robot's radius)."""
    from hybridnav.planners.costmap import CostTransform, inflate

    cost = CostTransform(spec.cost_weight, spec.p_lethal)(prob, f"agent '{spec.name}' global map")
    return inflate(cost, spec.robot_radius_m) if spec.robot_radius_m > 0 else cost


def point_to_polyline(p: np.ndarray, line: np.ndarray) -> float:
    """Distance from a point to a polyline; how far the robot has strayed from its route."""
    if len(line) == 0:
        return float("inf")
    if len(line) == 1:
        return float(np.linalg.norm(p - line[0]))
    a, b = line[:-1], line[1:]
    ab = b - a
    t = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12), 0.0, 1.0)
    return float(np.min(np.linalg.norm(a + t[:, None] * ab - p, axis=1)))


def image_tensor(rgb: np.ndarray) -> Any:
    """(H, W, 3) uint8 camera frame → (3, 96, 128) float tensor in [0, 1], resized if the camera differs."""
    if rgb.shape[:2] != (MODEL_HEIGHT, MODEL_WIDTH):
        rgb = cv2.resize(rgb, (MODEL_WIDTH, MODEL_HEIGHT), interpolation=cv2.INTER_AREA)
    return torch.from_numpy(np.ascontiguousarray(rgb)).permute(2, 0, 1).float().div_(255.0)


def build_local_model(spec: AgentSpec) -> Any:
    if spec.checkpoint is not None:
        from hybridnav.train.checkpoint import load_model

        model = load_model(spec.checkpoint)
    else:
        model = spec.local_model.build()
    if isinstance(model, torch.nn.Module):
        model.eval()
    return model


@dataclass
class Decision:
    """What the agent decided at one decision step; the recorder and tests read it."""

    time: float
    pose: np.ndarray
    goal: np.ndarray
    candidates: Candidates
    chosen: int
    path: np.ndarray  # (H+1, 2) world frame, starting at the robot


@dataclass
class Timings:
    inference_ms: list[float] = field(default_factory=list)  # local model, per decision
    selection_ms: list[float] = field(default_factory=list)
    planning_ms: list[float] = field(default_factory=list)  # global planner, per (re)plan
    global_map_ms: float = 0.0


class Agent:
    """Built once per worker and agent, reset per episode (weights are independent of the episode)."""

    def __init__(self, spec: AgentSpec) -> None:
        self.spec = spec
        self.local = build_local_model(spec)
        self.context_size = int(getattr(self.local, "context_size", 0))
        self.global_model = spec.global_model.build() if spec.global_model else None
        self.planner = spec.global_planner.build() if spec.global_planner else None
        self.selector = spec.selector.build()
        self.tracker = spec.tracker.build()
        # Only a learned model without a checkpoint is "untrained"; a plugin with no weights is not.
        self.random_init = spec.checkpoint is None and isinstance(self.local, torch.nn.Module)

    # ------------------------------------------------------------------ episode lifecycle
    def reset(self, world: World, goals_latlon: np.ndarray, obs: Observation, waypoint_radius: float = 2.0,
              goal_images: list[np.ndarray] | None = None) -> None:
        """Start an episode towards a sequence of GNSS goals (one for exploration, several for a route).

        goal_images (one per goal) switch the local model from exploration (latents from the prior) to
        image-goal navigation; without them the goal reaches the agent through GNSS only.
        """
        self.waypoint_radius = float(waypoint_radius)
        self.goal_images = [image_tensor(g) for g in goal_images] if goal_images is not None else None
        self.georef = world.georef
        self.dt = float(world.dt)
        self.goals_enu = np.atleast_2d(self.georef.to_enu(np.asarray(goals_latlon, dtype=np.float64)))
        self.target = 0
        self.gnss_offsets: list[np.ndarray] = []
        self.frames: list[tuple[float, Any]] = []
        self.decision_period = 1.0 / self.spec.decision_hz
        self.control_period = max(1.0 / self.spec.control_hz, self.dt)
        t0 = float(obs.time)
        self.next_decision = self.next_control = self.next_capture = t0
        self.path: np.ndarray | None = None
        self.command_now = Command(0.0, 0.0)
        self.route: Route | None = None
        self.route_target = -1
        self.last_plan_time = -np.inf
        self.replans = 0
        self.decision_count = 0
        self.last_decision: Decision | None = None
        self.timings = Timings()
        self.tracker.reset()
        self.prob_map: RasterMap | None = None
        self.cost_map: RasterMap | None = None
        if self.global_model is not None:
            start = time.perf_counter()
            self.global_model.observe_world(world)
            self.prob_map = self.global_model.predict(world.overhead_map())  # static map: once per episode
            if self.planner is not None:
                self.cost_map = cost_from_probability(self.prob_map, self.spec)
            self.timings.global_map_ms = (time.perf_counter() - start) * 1e3

    def render_next(self, next_time: float) -> bool:
        """Whether the coming world step must render the camera (a capture or a decision is due then)."""
        return next_time + _EPS >= min(self.next_capture, self.next_decision)

    def act(self, obs: Observation) -> Command:
        """Called after every world step with the newest observation; returns the command to apply."""
        t = float(obs.time)
        if t + _EPS >= self.next_capture:
            self.frames.append((t, image_tensor(obs.rgb)))
            self._trim_frames(t)
            while self.next_capture <= t + _EPS:
                self.next_capture += self.spec.context_spacing_s
        if t + _EPS >= self.next_decision:
            self._decide(obs)
            while self.next_decision <= t + _EPS:
                self.next_decision += self.decision_period
        if t + _EPS >= self.next_control and self.path is not None:
            self.command_now = self.tracker.command(np.asarray(obs.pose, dtype=np.float64),
                                                    np.asarray(obs.velocity, dtype=np.float64), self.path)
            while self.next_control <= t + _EPS:
                self.next_control += self.control_period
        return self.command_now

    # ------------------------------------------------------------------ decision step
    def goal_estimate(self) -> np.ndarray:
        """Current target in the world frame: its GNSS position corrected by the mean GNSS−odometry offset."""
        offset = np.mean(self.gnss_offsets, axis=0) if self.gnss_offsets else np.zeros(2)
        return self.goals_enu[self.target] - offset

    def _trim_frames(self, t: float) -> None:
        horizon = (self.context_size + 1) * self.spec.context_spacing_s + self.decision_period
        while len(self.frames) > 1 and self.frames[1][0] < t - horizon:
            self.frames.pop(0)

    def _context(self, t: float) -> Any:
        """P frames nearest t − P·spacing … t − spacing; the first frame pads the start of an episode."""
        import torch

        times = np.array([ft for ft, _ in self.frames])
        picks = []
        for k in range(self.context_size, 0, -1):
            want = t - k * self.spec.context_spacing_s
            picks.append(self.frames[int(np.argmin(np.abs(times - want)))][1])  # nearest captured frame
        if not picks:
            return torch.zeros((0, 3, MODEL_HEIGHT, MODEL_WIDTH))
        return torch.stack(picks)

    def _plan(self, pose: np.ndarray, goal: np.ndarray, t: float) -> None:
        assert self.planner is not None and self.cost_map is not None
        self.last_plan_time = t
        start = time.perf_counter()
        route = self.planner.plan(self.cost_map, pose[:2].copy(), goal.copy(), self.spec.planning_time_s)
        self.timings.planning_ms.append((time.perf_counter() - start) * 1e3)
        self.route, self.route_target = route, self.target
        self.replans += 1

    def _decide(self, obs: Observation) -> None:
        import torch

        pose = np.asarray(obs.pose, dtype=np.float64)
        self.gnss_offsets.append(self.georef.to_enu(np.asarray(obs.gnss, dtype=np.float64)) - pose[:2])
        goal = self.goal_estimate()
        # Route navigation: move on to the next GNSS waypoint once the robot believes it reached this one.
        while self.target < len(self.goals_enu) - 1 and np.linalg.norm(goal - pose[:2]) <= self.waypoint_radius:
            self.target += 1
            goal = self.goal_estimate()
        t = float(obs.time)
        if self.planner is not None:
            if self.route is None or self.route_target != self.target:
                self._plan(pose, goal, t)
            elif not self.route.found:  # no route yet: retry now and then, not at every decision
                if t - self.last_plan_time >= NO_ROUTE_RETRY_S:
                    self._plan(pose, goal, t)
            elif point_to_polyline(pose[:2], self.route.waypoints) > self.spec.replan_distance_m:
                self._plan(pose, goal, t)
        # The current frame is this step's image (rendered for the decision), captured or not.
        current = self.frames[-1][1] if abs(self.frames[-1][0] - t) < _EPS else image_tensor(obs.rgb)
        context = self._context(t)
        start = time.perf_counter()
        with torch.inference_mode():
            goal_image = self.goal_images[self.target] if self.goal_images is not None else None
            candidates = self.local.propose(context, current, goal_image, self.spec.num_candidates)
        mid = time.perf_counter()
        chosen = int(self.selector.select(candidates, SelectionContext(pose, goal, self.prob_map, self.route)))
        end = time.perf_counter()
        self.timings.inference_ms.append((mid - start) * 1e3)
        self.timings.selection_ms.append((end - mid) * 1e3)
        if not 0 <= chosen < len(candidates):
            raise HybridnavError(f"selector '{self.spec.selector.name}' returned index {chosen} for "
                                 f"{len(candidates)} candidates")
        waypoints = np.asarray(candidates.waypoints[chosen], dtype=np.float64)
        self.path = np.vstack([pose[None, :2], robot_to_world(waypoints[:, :2], pose)])
        self.decision_count += 1
        self.last_decision = Decision(t, pose.copy(), goal.copy(), candidates, chosen, self.path)
