"""Small fake components for the evaluation tests, registered when this module is imported.

Sweep workers import it through `[experiment] plugins = [".../fake_components.py"]`, the same way
a user's plugin module would be imported. The world is a kinematic unicycle in a square with round
obstacles; images are cheap functions of the pose, so episodes take milliseconds.
"""

from __future__ import annotations

import math
import os
import time
from typing import Any

import numpy as np
import torch

from hybridnav.geometry import robot_to_world, world_to_robot
from hybridnav.interfaces import (
    GlobalModel,
    GlobalPlanner,
    LearnedLocalModel,
    LocalPlanner,
    PrivilegedObserver,
    Selector,
    Tracker,
    World,
)
from hybridnav.nav.frames import image_tensor
from hybridnav.registry import register
from hybridnav.types import (
    CameraModel,
    Candidates,
    Command,
    DecisionInput,
    GeoReference,
    Observation,
    PrivilegedInputs,
    RasterMap,
    Route,
    SelectionContext,
)

FAKES = __file__


@register("world", "fake-world")
class FakeWorld(World):
    def __init__(
        self,
        size_m: float = 40.0,
        world_seed: int = 0,
        gnss_noise_m: float = 0.0,
        resolution: float = 0.2,
        obstacles: int = 6,
    ) -> None:
        self.camera = CameraModel(32, 24, 30.0, 30.0, 16.0, 12.0)
        self.georef = GeoReference(47.0, 8.0)
        self.dt = 0.1
        self.size_m, self.gnss_noise_m = size_m, gnss_noise_m
        rng = np.random.default_rng(world_seed)
        half = size_m / 2
        self.circles = np.column_stack(
            [rng.uniform(-half + 5, half - 5, (obstacles, 2)), rng.uniform(1.0, 2.0, obstacles)]
        )
        n = int(round(size_m / resolution))
        self.grid = RasterMap(np.zeros((n, n), np.float32), resolution, -half, half, self.georef)
        rows, cols = np.indices((n, n))
        xy = self.grid.pixel_to_world(np.stack([rows, cols], -1))
        cost = np.zeros((n, n), np.float32)
        for cx, cy, r in self.circles:
            cost[np.hypot(xy[..., 0] - cx, xy[..., 1] - cy) <= r] = 1.0
        self.grid = self.grid.with_data(cost)

    def _obs(self, render: bool) -> Observation:
        if render:
            x, y, yaw = self.pose
            base = np.array([(x % 7) * 30, (y % 5) * 40, (yaw % 3.0) * 80], dtype=np.float64)
            self.rgb = np.clip(base[None, None, :] + np.arange(24)[:, None, None] * 3, 0, 255).astype(np.uint8)
            self.rgb = np.repeat(self.rgb, 32, axis=1)
        gnss = self.georef.to_latlon(self.pose[:2] + self.rng.normal(0.0, self.gnss_noise_m, 2))
        return Observation(self.rgb, self.pose.copy(), gnss, self.time, velocity=self.vel.copy())

    def _info(self, collision: bool) -> dict[str, Any]:
        return {"true_pose": self.pose.copy(), "collision": collision, "time": self.time, "speed_factor": 1.0}

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Observation, dict]:
        self.rng = np.random.default_rng(seed)
        self.pose = np.array((options or {}).get("start", (0.0, 0.0, 0.0)), dtype=np.float64)
        self.time, self.vel = 0.0, np.zeros(2)
        return self._obs(True), self._info(False)

    def step(self, command: Command, render: bool = True) -> tuple[Observation, dict]:
        v, w = float(np.clip(command.v, -1.5, 1.5)), float(np.clip(command.omega, -2.0, 2.0))
        nxt = self.pose + self.dt * np.array([v * math.cos(self.pose[2]), v * math.sin(self.pose[2]), w])
        hit = bool(self.grid.sample(nxt[:2], outside=1.0) >= 1.0)
        if not hit:
            self.pose = nxt
        self.pose[2] = (self.pose[2] + math.pi) % (2 * math.pi) - math.pi
        self.vel = np.array([0.0 if hit else v, w])
        self.time = round(self.time + self.dt, 9)
        return self._obs(render), self._info(hit)

    def overhead_map(self) -> RasterMap:
        rgb = np.stack([np.full(self.grid.shape, 90), np.full(self.grid.shape, 160), np.full(self.grid.shape, 60)], -1)
        rgb[self.grid.data >= 1.0] = (30, 80, 30)
        return self.grid.with_data(rgb.astype(np.uint8))

    def cost_grid(self) -> RasterMap:
        return self.grid


@register("local_model", "fake-fan")
class FakeFan(LearnedLocalModel, torch.nn.Module):
    """A fan of arcs; a tiny random linear layer perturbs them, so weights and prior samples matter."""

    def __init__(self, context_size: int = 2, horizon: int = 5, crash: str = "", delay_s: float = 0.0) -> None:
        torch.nn.Module.__init__(self)
        self.context_size, self.horizon, self.crash, self.delay_s = context_size, horizon, crash, delay_s
        self.mix = torch.nn.Linear(3, 2)

    def propose(self, decision: DecisionInput, num_candidates: int) -> Candidates:
        context, current = decision.context, decision.current
        assert context.shape == (self.context_size, 3, 96, 128) and current.shape == (3, 96, 128)
        if self.crash == "raise":
            raise RuntimeError("fake model crashed")
        if self.crash == "exit":
            os._exit(3)
        if self.delay_s:
            time.sleep(self.delay_s)
        feats = torch.cat([context.mean(dim=(0, 2, 3)), current.mean(dim=(1, 2))])[:3]
        jitter = self.mix(feats).detach().numpy() * 0.01 + torch.randn(2).numpy() * 0.01
        curv = np.linspace(-0.6, 0.6, num_candidates) + jitter[0]
        s = np.linspace(0.5, 2.5, self.horizon)
        wp = np.zeros((num_candidates, self.horizon, 4))
        for k, c in enumerate(curv):
            th = c * s
            wp[k, :, 0] = np.where(abs(c) > 1e-6, np.sin(th) / np.where(abs(c) > 1e-6, c, 1), s)
            wp[k, :, 1] = np.where(abs(c) > 1e-6, (1 - np.cos(th)) / np.where(abs(c) > 1e-6, c, 1), 0.0)
            wp[k, :, 2], wp[k, :, 3] = np.cos(th), np.sin(th)
        return Candidates(
            wp,
            np.abs(curv) * 5 + 3,
            np.zeros((num_candidates, 2)),
            {"bev": np.random.default_rng(0).random((4, 10, 10))},
        )

    def loss(self, batch: dict) -> tuple[Any, dict]:
        raise NotImplementedError

    def predict_distance(self, batch: dict) -> Any:
        raise NotImplementedError

    def config(self) -> dict[str, Any]:
        return {"context_size": self.context_size, "horizon": self.horizon}


@register("selector", "fake-toward-goal")
class TowardGoal(Selector):
    """The candidate whose end lands nearest the goal and off lethal cells of the probability map."""

    def select(self, candidates: Candidates, context: SelectionContext) -> int:
        ends = robot_to_world(candidates.waypoints[:, -1, :2], context.pose)
        score = np.linalg.norm(ends - context.goal, axis=1)
        if context.prob_map is not None:
            pts = robot_to_world(candidates.waypoints[:, :, :2].reshape(-1, 2), context.pose)
            blocked = (context.prob_map.sample(pts, outside=0.0) <= 0.0).reshape(len(candidates), -1).any(1)
            score = score + 100.0 * blocked
        return int(np.argmin(score))


@register("tracker", "fake-pursuit")
class Pursuit(Tracker):
    def __init__(self, speed: float = 1.2) -> None:
        self.speed = speed

    def reset(self, control_period: float) -> None:
        pass

    def track(self, pose: np.ndarray, velocity: np.ndarray, path: np.ndarray) -> Command:
        local = world_to_robot(path[-1], pose)
        heading = math.atan2(local[1], local[0])
        return Command(self.speed * max(0.0, math.cos(heading)), float(np.clip(2.0 * heading, -2.0, 2.0)))


@register("global_model", "fake-truth")
class Truth(GlobalModel, PrivilegedObserver):
    def observe_privileged(self, truth: PrivilegedInputs) -> None:
        self.cost = truth.cost_grid

    def predict(self, overhead: RasterMap) -> RasterMap:
        return overhead.with_data(1.0 - self.cost.data)


@register("global_planner", "fake-grid")
class Grid(GlobalPlanner):
    """The real grid optimum, with a switch to make it fail on purpose."""

    def __init__(self, fail: bool = False) -> None:
        from hybridnav.planners.grid import GridAStarPlanner

        self.fail = fail
        self.exact = GridAStarPlanner()

    def plan(self, cost: RasterMap, start: np.ndarray, goal: np.ndarray, time_budget: float) -> Route:
        if self.fail:
            return Route.none("configured to fail")
        return self.exact.plan(cost, start, goal, time_budget)


@register("local_model", "fake-place-oracle")
class PlaceOracle(LocalPlanner):
    """An image-goal model whose predicted temporal distance is honest: it knows where each image it was shown was
    taken (a perfect place recogniser, `learn`), and predicts the steps from its odometry pose to the goal image's
    place at `step_m` per 0.25 s step, with waypoints straight there. Tests of the topological-map protocol drive
    it, so a failure is the protocol's, not a model's."""

    image_width, image_height = 32, 24  # FakeWorld's camera
    context_size = 0

    def __init__(self, step_m: float = 0.3) -> None:
        self.step_m = step_m
        self.places: list[tuple[torch.Tensor, np.ndarray]] = []
        self.asked: list[int] = []  # the place of every goal image asked about, in order

    def learn(self, images: list[np.ndarray], poses: np.ndarray) -> None:
        self.places = [(image_tensor(img, self.image_size), np.asarray(p[:2], float)) for img, p in zip(images, poses)]

    def propose(self, decision: DecisionInput, num_candidates: int) -> Candidates:
        gaps = [float((decision.goal - img).abs().sum()) for img, _ in self.places]
        place = int(np.argmin(gaps))
        self.asked.append(place)
        goal = world_to_robot(self.places[place][1], np.asarray(decision.scene.pose, dtype=float))
        reach = float(np.linalg.norm(goal))
        heading = math.atan2(goal[1], goal[0])
        s = np.minimum(self.step_m * np.arange(1, 6), reach)
        wp = np.column_stack([s * math.cos(heading), s * math.sin(heading), np.full(5, math.cos(heading))])
        wp = np.column_stack([wp, np.full(5, math.sin(heading))])[None]
        return Candidates(wp, np.array([reach / self.step_m]), np.full((1, 2), np.nan))
