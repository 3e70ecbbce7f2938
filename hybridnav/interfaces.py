"""One small interface per component kind (Nav2-style); the registry builds them by name.

Implementations subclass these and register under a kind. They stay swappable because the
agent and the evaluation harness only ever call the methods below.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hybridnav.types import Candidates, CameraModel, Command, GeoReference, Observation, RasterMap, Route


class World(ABC):
    """A gymnasium-style simulated world: reset(seed=...) / step(command) → (observation, info).

    info always carries "true_pose" (3,), "collision" (bool) and "time" (s).
    """

    camera: CameraModel
    georef: GeoReference
    dt: float  # seconds simulated by one step

    @abstractmethod
    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Observation, dict[str, Any]]:
        """Start an episode. options may hold "start": (x, y, yaw) in the world frame."""

    @abstractmethod
    def step(self, command: Command, render: bool = True) -> tuple[Observation, dict[str, Any]]:
        """Advance dt. render=False skips the camera (rendering dominates cost); obs.rgb is then the last frame."""

    @abstractmethod
    def overhead_map(self) -> RasterMap:
        """Top-down RGB image of the whole world, as a satellite would see it (canopies occlude)."""

    @abstractmethod
    def cost_grid(self) -> RasterMap:
        """Ground-truth cost in [0, 1]: 0 is easy ground, 1 is lethal, between slows the robot."""


@dataclass
class Trajectory:
    """One driven sequence, images already decoded at the dataset's output size."""

    name: str
    images: np.ndarray  # (T, H, W, 3) uint8
    positions: np.ndarray  # (T, 2) world/odometry frame metres
    yaw: np.ndarray  # (T,)
    gnss: np.ndarray  # (T, 2) lat, lon
    camera: CameraModel
    dt: float = 0.25
    depth: np.ndarray | None = None  # (T, H, W) float32 metres
    georef: GeoReference | None = None
    source: str = ""  # file it came from, for error messages

    def __len__(self) -> int:
        return int(self.positions.shape[0])


class Dataset(ABC):
    """Trajectories read from disk; bad records are skipped with a warning, never half-loaded."""

    @abstractmethod
    def trajectories(self) -> Iterator[Trajectory]: ...


class LocalModel(ABC):
    """A learned local planner. Concrete classes are also torch.nn.Modules.

    Batches are dicts of tensors. Neighbouring samples share frames, so images come once in
    "frames" (N, 3, H, W) float in [0, 1], referenced by "context_idx" (B, P), "current_idx" (B,)
    and "goal_idx" (B,); per-frame encoders encode each distinct frame once. Labels: "distance"
    (B,) steps, "waypoints" (B, H, 4) metres in the robot frame, "gnss_offset" (B, 2) metres,
    "action_mask" (B,), "negative" (B,); optional "depth" (N, H, W) metres (NaN where unknown).
    """

    context_size: int

    @abstractmethod
    def loss(self, batch: dict[str, Any]) -> tuple[Any, dict[str, float]]:
        """Training objective as (scalar tensor, named parts for logging)."""

    @abstractmethod
    def predict_distance(self, batch: dict[str, Any]) -> Any:
        """Temporal distance (B,) to the batch's goal image; what Table I scores."""

    @abstractmethod
    def propose(self, context: Any, current: Any, goal: Any | None, num_candidates: int) -> Candidates:
        """K candidates for one robot. goal None means exploration: latents from the prior."""

    @abstractmethod
    def config(self) -> dict[str, Any]:
        """Constructor keyword arguments, saved beside the weights so a checkpoint rebuilds it."""


class GlobalModel(ABC):
    """Overhead image → traversability-hint probability per pixel (same grid, same georeference)."""

    @abstractmethod
    def predict(self, overhead: RasterMap) -> RasterMap: ...

    def observe_world(self, world: World) -> None:
        """Called once per episode before predict; only oracles that read the true world use it."""


class GlobalPlanner(ABC):
    """Cost map (cost per metre ≥ 0, np.inf lethal) + start + goal → route, or a route with found=False."""

    @abstractmethod
    def plan(self, cost: RasterMap, start: np.ndarray, goal: np.ndarray, time_budget: float) -> Route: ...


@dataclass
class SelectionContext:
    """Everything a selector may look at; each selector uses the parts it needs."""

    pose: np.ndarray  # (3,) robot pose in the world frame at decision time
    goal: np.ndarray  # (2,) goal in the world frame (from GNSS)
    prob_map: RasterMap | None = None  # global model output
    route: Route | None = None  # global planner output
    extras: dict[str, Any] = field(default_factory=dict)


class Selector(ABC):
    """Pick one of the local model's candidates."""

    @abstractmethod
    def select(self, candidates: Candidates, context: SelectionContext) -> int: ...


class Tracker(ABC):
    """Turn a path (world frame) into a velocity command at the control rate. Never raises in the loop."""

    @abstractmethod
    def reset(self) -> None: ...

    @abstractmethod
    def command(self, pose: np.ndarray, velocity: np.ndarray, path: np.ndarray) -> Command: ...


__all__ = [
    "World", "Trajectory", "Dataset", "LocalModel", "GlobalModel", "GlobalPlanner",
    "SelectionContext", "Selector", "Tracker", "Observation",
]
