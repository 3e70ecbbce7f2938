"""The simulated world as a Gymnasium environment, on the harness's own world, episodes and ending rules.

`reset(seed=s)` draws the episode the harness runs as its seed `s` (sample_episode, with the same reference
planner for the shortest path) and resets the world with the harness's reset seed; `step` applies one velocity
command for one world step and ends the episode through EpisodeOutcome, the rules the harness's loop uses. So the
same seed and the same commands give the same true trajectory and outcome through either (tests/test_gym_env.py
checks it). The goal in the observation is what the navigation stack hands its local planner: the GNSS goal
estimated through the robot's own fixes and odometry (GoalTracker), in the robot frame.

Observation keys, units and the reward are in docs/gymnasium.md. Registered ids live in hybridnav/gym.py.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from hybridnav.config import ComponentSpec, parse_component
from hybridnav.errors import HybridnavError
from hybridnav.eval.closed_loop.experiment import parse_scenario
from hybridnav.eval.closed_loop.outcome import EpisodeOutcome
from hybridnav.eval.closed_loop.scenarios import EpisodePlan, FreeSpace, derive_seed, sample_episode
from hybridnav.geometry import robot_to_world, world_to_robot
from hybridnav.nav.config import StackConfig
from hybridnav.nav.goals import GoalTracker
from hybridnav.types import Command, Observation

try:
    import gymnasium as gym
    from gymnasium import spaces
except ImportError as exc:  # an optional extra: say how to get it
    raise HybridnavError(
        "the Gymnasium environment needs gymnasium; install it with `pip install hybridnav[gym]`"
    ) from exc

PATCH_PX = 64  # the privileged cost patch: PATCH_PX × PATCH_PX cells of the true cost grid around the robot
TRAIL_COLOUR, GOAL_COLOUR, ROBOT_COLOUR = (40, 120, 255), (255, 200, 0), (230, 40, 40)


class NavigationEnv(gym.Env):
    """GNSS-goal navigation on `mujoco-outdoor`: one episode of a harness scenario per reset."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        terrain: str = "rough",
        difficulty: str | None = "easy",
        kind: str = "exploration",
        world: dict[str, Any] | None = None,
        scenario: dict[str, Any] | None = None,
        reference_planner: str | None = "grid-astar",
        privileged: bool = False,
        success_reward: float = 10.0,
        collision_penalty: float = 10.0,
        render_mode: str | None = None,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise HybridnavError(f"render_mode={render_mode!r}: the environment renders only 'rgb_array'")
        where = "hybridnav gymnasium environment"
        table = {"name": "mujoco-outdoor", **(world or {}), "terrain": terrain}
        self.world_spec: ComponentSpec = parse_component("world", table, f"{where} world", Path.cwd())
        scenario_table = {"name": "gymnasium", "kind": kind, "stop_on_collision": True, **(scenario or {})}
        if difficulty is not None and kind == "exploration":
            scenario_table.setdefault("difficulty", difficulty)
        self.scenario = parse_scenario(scenario_table, f"{where} scenario", self.world_spec, Path.cwd())
        self.world = self.world_spec.build()
        planner = ComponentSpec("global_planner", reference_planner).build() if reference_planner else None
        self.space = FreeSpace(self.world, planner)
        self.privileged = bool(privileged)
        self.success_reward, self.collision_penalty = float(success_reward), float(collision_penalty)
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": round(1.0 / float(self.world.dt))}
        self.stack_config = StackConfig()  # the navigation stack's default goal estimation
        cam = self.world.camera
        pos = spaces.Box(-np.inf, np.inf, (5,), np.float64)
        observations: dict[str, spaces.Space[Any]] = {
            "rgb": spaces.Box(0, 255, (cam.height, cam.width, 3), np.uint8),
            "depth": spaces.Box(0.0, np.inf, (cam.height, cam.width), np.float32),
            "odometry": pos,
            "gnss": spaces.Box(np.array([-90.0, -180.0]), np.array([90.0, 180.0]), (2,), np.float64),
            "goal": spaces.Box(-np.inf, np.inf, (2,), np.float64),
        }
        if self.privileged:
            observations["privileged_cost_patch"] = spaces.Box(0.0, 1.0, (PATCH_PX, PATCH_PX), np.float32)
        self.observation_space = spaces.Dict(observations)
        limits = np.array([self.world.max_speed, self.world.max_omega], dtype=np.float32)
        self.action_space = spaces.Box(-limits, limits, (2,), np.float32)
        self.plan: EpisodePlan | None = None

    # ------------------------------------------------------------------ episode
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Episode `seed` of the scenario, the harness's episode for that seed; no seed: a drawn one."""
        super().reset(seed=seed)
        if options:
            raise HybridnavError(f"reset options {sorted(options)}: the environment takes none; the seed picks it")
        episode = int(seed) if seed is not None else int(self.np_random.integers(2**31))
        plan = sample_episode(self.scenario, self.world, self.space, episode)
        obs, info = self.world.reset(
            seed=derive_seed("world", self.scenario.sampling_key(), episode),
            options={"start": tuple(float(v) for v in plan.start)},
        )
        self.plan, self.episode_seed = plan, episode
        self.outcome = EpisodeOutcome(plan, self.scenario)
        self.max_steps = self.outcome.max_steps(float(self.world.dt))
        self.steps = 0
        switch = self.stack_config.waypoint_switch_m
        radius = self.scenario.waypoint_radius_m if switch is None else min(switch, self.scenario.waypoint_radius_m)
        self.goals = GoalTracker(self.world.georef, plan.goals_latlon, radius, self.stack_config.gnss_window_s)
        self.pose = np.asarray(info["true_pose"], dtype=np.float64)
        self.trail = [self.pose[:2].copy()]
        self.rows = [(float(info["time"]), *self.pose)]
        extra = {
            "episode_seed": episode,
            "start": plan.start.copy(),
            "goals": plan.goals.copy(),
            "time_limit_s": self.outcome.time_limit_s,
            "max_steps": self.max_steps,
        }
        return self._observe(obs), {**info, **extra}

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        if self.plan is None:
            raise HybridnavError("step called before reset; call env.reset(seed=...) first")
        v, omega = (float(a) for a in np.asarray(action, dtype=np.float64).reshape(2))
        target = self.plan.goals[min(self.outcome.reached, len(self.plan.goals) - 1)]
        before, contacts = float(np.linalg.norm(self.pose[:2] - target)), self.outcome.collisions
        obs, info = self.world.step(Command(v, omega), render=True)
        self.pose = np.asarray(info["true_pose"], dtype=np.float64)
        self.steps += 1
        self.trail.append(self.pose[:2].copy())
        self.rows.append((float(info["time"]), *self.pose))
        terminated = self.outcome.update(self.pose, info)
        truncated = not terminated and self.steps >= self.max_steps
        reward = before - float(np.linalg.norm(self.pose[:2] - target))  # metres of progress to the waypoint
        reward += self.success_reward * self.outcome.success - self.collision_penalty * (
            self.outcome.collisions - contacts
        )
        info = {**info, "collisions": self.outcome.collisions, "waypoints_reached": self.outcome.reached}
        if terminated or truncated:
            traj = np.asarray(self.rows, dtype=np.float64)
            info.update(
                success=self.outcome.success,
                failure=self.outcome.failure,
                metrics=self.outcome.metrics(traj, float(self.world.max_speed)),
            )
        return self._observe(obs), float(reward), terminated, truncated, info

    def _observe(self, obs: Observation) -> dict[str, np.ndarray]:
        """The robot's view of one step, as observation_space lays it out."""
        pose = np.asarray(obs.pose, dtype=np.float64)
        goal = self.goals.update(pose, obs.gnss, float(obs.time))
        out: dict[str, np.ndarray] = {
            "rgb": np.array(obs.rgb, dtype=np.uint8, copy=True),
            "depth": np.array(obs.depth, dtype=np.float32, copy=True),
            "odometry": np.concatenate([pose, np.asarray(obs.velocity, dtype=np.float64)]),
            "gnss": np.asarray(obs.gnss, dtype=np.float64).copy(),
            "goal": world_to_robot(goal, pose),
        }
        if self.privileged:
            out["privileged_cost_patch"] = self.cost_patch()
        return out

    def cost_patch(self) -> np.ndarray:
        """The true cost in [0, 1] (1 lethal, off the map too) around the true pose, robot-aligned: up is forward,
        left is the robot's left, one cost-grid cell per pixel."""
        grid = self.world.cost_grid()
        offsets = (PATCH_PX / 2 - 0.5 - np.arange(PATCH_PX)) * grid.resolution
        forward, left = np.meshgrid(offsets, offsets, indexing="ij")
        points = robot_to_world(np.stack([forward.ravel(), left.ravel()], axis=1), self.pose)
        cost = np.nan_to_num(grid.sample(points, outside=1.0), nan=1.0)
        return np.asarray(np.clip(cost, 0.0, 1.0), dtype=np.float32).reshape(PATCH_PX, PATCH_PX)

    # ------------------------------------------------------------------ render
    def render(self) -> np.ndarray | None:
        """The overhead map with the goals, the path driven so far and the robot (an arrow along its heading)."""
        if self.render_mode != "rgb_array":
            return None
        overhead = self.world.overhead_map()
        image = np.ascontiguousarray(np.asarray(overhead.data)[..., :3], dtype=np.uint8).copy()

        def px(xy: np.ndarray) -> np.ndarray:
            rc = overhead.world_to_pixel(np.asarray(xy, dtype=np.float64).reshape(-1, 2))
            return np.asarray(np.round(rc[:, ::-1]), dtype=np.int32)

        scale = max(1, int(round(0.5 / overhead.resolution)))  # half a metre, in pixels
        if self.plan is not None:
            for goal in px(self.plan.goals):
                cv2.circle(image, tuple(int(v) for v in goal), 2 * scale, GOAL_COLOUR, -1)
            cv2.polylines(image, [px(np.asarray(self.trail))], False, TRAIL_COLOUR, max(1, scale // 2))
            nose = self.pose[:2] + 1.5 * np.array([math.cos(self.pose[2]), math.sin(self.pose[2])])
            centre, tip = px(self.pose[:2])[0], px(nose)[0]
            cv2.circle(image, tuple(int(v) for v in centre), scale, ROBOT_COLOUR, -1)
            cv2.arrowedLine(image, tuple(int(v) for v in centre), tuple(int(v) for v in tip), ROBOT_COLOUR, scale)
        return image

    def close(self) -> None:
        self.world.close()
