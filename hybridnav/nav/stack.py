"""The navigation stack: component objects glued together at a decision rate and a control rate.

An observation flows one way: stack → local planner → selector → tracker → command. The stack's
per-episode input is what a robot has (observations, its camera, the georeference of its odometry
frame, its loop's tick and GNSS goals), plus an overhead map for a global model and, for ablation
upper bounds only, PrivilegedInputs. It owns the planner's cost map, takes the input size and
frame ids its local planner needs, and hands the tracker its control period.

The stack is called after every observation (one world step); the tracker runs at most once per
step, so control_hz above 1/step needs a faster loop. The planner replans for each new target,
when the robot strays more than replan_distance_m from its route, when the target's GNSS
estimate has moved more than GOAL_DRIFT_M from where the route was planned to (the first fixes
are the noisiest, and a route to a goal 1.5 m off may end on the far side of a wall from the
real one), or (while no route exists) every NO_ROUTE_RETRY_S.

Built with a TopomapConfig, the stack follows the mission's prior traversal instead of one goal image: the
local planner proposes once per node near where it last localised the robot (hybridnav.nav.topomap), and the
stack stops once the model localises to the last node.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from hybridnav.costmap import CostField, CostTransform, inflate
from hybridnav.errors import HybridnavError
from hybridnav.geometry import path_length, point_to_polyline, robot_to_world, world_to_robot
from hybridnav.interfaces import GlobalModel, GlobalPlanner, LocalPlanner, PrivilegedObserver, Selector, Tracker
from hybridnav.nav.config import StackConfig
from hybridnav.nav.frames import EPS, FrameHistory, image_tensor
from hybridnav.nav.goals import GoalTracker
from hybridnav.nav.runtime import DecisionRuntime
from hybridnav.nav.topomap import DistanceToGoal, TopologicalMap, TopomapConfig
from hybridnav.types import (
    CameraModel,
    Candidates,
    Command,
    DecisionInput,
    GeoReference,
    LocalScene,
    Observation,
    PrivilegedInputs,
    RasterMap,
    Route,
    SelectionContext,
)

NO_ROUTE_RETRY_S = 2.0  # while the planner finds no route, ask again this often
GOAL_DRIFT_M = 1.0  # replan once the goal estimate has moved this far from the route's goal (half the 2 m radius)


@dataclass(frozen=True)
class Robot:
    """What the robot knows about itself for one episode."""

    camera: CameraModel  # the camera its observations come from
    georef: GeoReference  # where its odometry frame lies on Earth (GNSS ↔ metres)
    step_s: float  # seconds between two observations, i.e. between two act() calls


@dataclass(frozen=True)
class Mission:
    """Where to go: GNSS waypoints, the last one the goal, and optionally what each one looks like."""

    goals_latlon: np.ndarray  # (M, 2) lat, lon
    waypoint_radius_m: float = 2.0  # an intermediate waypoint counts as reached this close (by the robot's estimate)
    goal_images: Sequence[np.ndarray] | None = None  # (H, W, 3) uint8 view at each goal: image-goal navigation
    # (H, W, 3) uint8 node images of a prior traversal to the goal, in order: topological-map navigation
    traversal: Sequence[np.ndarray] | None = None


@dataclass
class Decision:
    """What the stack decided at one decision step; the recorder and tests read it."""

    time: float
    pose: np.ndarray
    goal: np.ndarray
    candidates: Candidates
    chosen: int
    path: np.ndarray  # (H+1, 2) world frame, starting at the robot


@dataclass
class EpisodeStats:
    """What the stack measured over one episode: decision and planning times, candidate spread, routes."""

    inference_ms: list[float] = field(default_factory=list)  # local planner, per decision
    selection_ms: list[float] = field(default_factory=list)
    planning_ms: list[float] = field(default_factory=list)  # global planner, per (re)plan
    global_map_ms: float = 0.0
    candidate_spread_m: list[float] = field(default_factory=list)  # Candidates.spread() per decision
    route_found: list[bool] = field(default_factory=list)  # per (re)plan: whether a route came back
    # The first plan's (from the start: the same query for every planner) length and ∫cost ds on the stack's cost
    # map, one cost for every planner whatever its own objective; NaN while it has found none.
    first_route_length_m: float = float("nan")
    first_route_cost: float = float("nan")


def check_components(global_model: object | None, global_planner: object | None) -> None:
    """The one rule on which components go together: a global planner plans on the global model's map."""
    if global_planner is not None and global_model is None:
        raise HybridnavError(
            "global_planner needs a global_model (its cost map comes from the predicted "
            "probability map); add a global_model"
        )


def cost_from_probability(prob: RasterMap, config: StackConfig) -> RasterMap:
    """The planner's cost map: cost per metre, inf lethal, inflated by the robot's radius."""
    cost = CostTransform(config.cost_weight, config.p_lethal)(prob, "navigation stack global map")
    return inflate(cost, config.robot_radius_m) if config.robot_radius_m > 0 else cost


class NavigationStack:
    """Built once from components, reset per episode (weights and solvers do not depend on the episode)."""

    def __init__(
        self,
        local_planner: LocalPlanner,
        selector: Selector,
        tracker: Tracker,
        global_model: GlobalModel | None = None,
        global_planner: GlobalPlanner | None = None,
        config: StackConfig | None = None,
        topomap: TopomapConfig | None = None,
    ) -> None:
        check_components(global_model, global_planner)
        self.local_planner, self.selector, self.tracker = local_planner, selector, tracker
        self.global_model, self.global_planner = global_model, global_planner
        self.config = config or StackConfig()
        self.topomap_config = topomap  # set: follow the mission's traversal (hybridnav.nav.topomap)
        self.decision = DecisionRuntime(self.config, local_planner)
        self.local_runtime = self.decision.runtime
        size = local_planner.image_size
        self.frames = (
            FrameHistory(int(local_planner.context_size), self.config.context_spacing_s, size)
            if size is not None
            else None
        )
        self.truth_readers = [
            c
            for c in (local_planner, selector, tracker, global_model, global_planner)
            if isinstance(c, PrivilegedObserver)
        ]
        self.episode = -1

    @property
    def needs_overhead(self) -> bool:
        """Whether reset() needs an overhead map (the global model's input)."""
        return self.global_model is not None

    @property
    def needs_privileged(self) -> bool:
        """Whether reset() needs PrivilegedInputs: only when a component reads simulator truth (an oracle)."""
        return bool(self.truth_readers)

    # ------------------------------------------------------------------ episode lifecycle
    def reset(
        self,
        first: Observation,
        robot: Robot,
        mission: Mission,
        overhead: RasterMap | None = None,
        privileged: PrivilegedInputs | None = None,
    ) -> None:
        """Start an episode at observation `first`, towards the mission's GNSS goals."""
        if self.truth_readers:
            if privileged is None:
                names = ", ".join(type(c).__name__ for c in self.truth_readers)
                raise HybridnavError(
                    f"{names} read(s) simulator truth; pass privileged=PrivilegedInputs(...) to "
                    "reset() (simulation only), or use components that work from what a robot has"
                )
            for component in self.truth_readers:
                component.observe_privileged(privileged)
        self.episode += 1
        self.robot = robot
        switch = self.config.waypoint_switch_m
        self.goals = GoalTracker(
            robot.georef,
            mission.goals_latlon,
            mission.waypoint_radius_m if switch is None else min(switch, mission.waypoint_radius_m),
            self.config.gnss_window_s,
        )
        self.goal_images = None
        if mission.goal_images is not None and self.frames is not None:
            self.goal_images = [image_tensor(g, self.frames.size) for g in mission.goal_images]
        self.topomap = self._topological_map(mission)
        self.decision_period = 1.0 / self.config.decision_hz
        self.control_period = max(1.0 / self.config.control_hz, float(robot.step_s))
        t0 = float(first.time)
        if self.frames is not None:
            self.frames.reset(self.episode, t0, self.decision_period)
        self.next_decision = self.next_control = t0
        self.path: np.ndarray | None = None
        self.command_now = Command(0.0, 0.0)
        self.route: Route | None = None
        self.route_target = -1
        self.route_goal = np.full(2, np.nan)  # the goal estimate the route was planned to
        self.last_plan_time = -np.inf
        self.replans = 0
        self.decision_count = 0
        self.last_decision: Decision | None = None
        self.timings = EpisodeStats()
        self.tracker.reset(self.control_period)
        self.prob_map: RasterMap | None = None
        self.cost_map: RasterMap | None = None
        self.cost_field: CostField | None = None
        self.first_route: Route | None = None  # the plan from the start: what a planner ablation compares
        if self.global_model is not None:
            self._global_map(overhead)

    def _topological_map(self, mission: Mission) -> TopologicalMap | None:
        if self.topomap_config is None:
            return None
        if self.frames is None or not mission.traversal:
            raise HybridnavError(
                f"topological-map navigation needs a local planner that takes images (got "
                f"{type(self.local_planner).__name__}) and a mission with a traversal (Mission(traversal=[...])); "
                "give both, or build the stack without topomap"
            )
        return TopologicalMap([image_tensor(n, self.frames.size) for n in mission.traversal], self.topomap_config)

    def _global_map(self, overhead: RasterMap | None) -> None:
        """The global model's probability map (the overhead map is static: once per episode) and its cost map."""
        assert self.global_model is not None
        if overhead is None:
            raise HybridnavError(
                f"global model {type(self.global_model).__name__} needs an overhead map; pass overhead= to reset()"
            )
        start = time.perf_counter()
        self.prob_map = self.global_model.predict(overhead)
        if self.global_planner is not None:
            self.cost_map = cost_from_probability(self.prob_map, self.config)
            self.cost_field = CostField(self.cost_map, "navigation stack cost map")
        self.timings.global_map_ms = (time.perf_counter() - start) * 1e3

    def wants_image(self, t: float) -> bool:
        """Whether the observation at time t needs a camera image (a capture or a decision is due then),
        so a simulator can skip rendering the others, which dominates its cost."""
        due = self.next_decision if self.frames is None else min(self.frames.next_capture, self.next_decision)
        return t + EPS >= due

    def act(self, obs: Observation) -> Command:
        """Called with every new observation; returns the command to apply until the next one."""
        t = float(obs.time)
        if self.frames is not None and self.frames.due(t):
            self.frames.capture(t, obs.rgb)
        if t + EPS >= self.next_decision:
            self._decide(obs)
            while self.next_decision <= t + EPS:
                self.next_decision += self.decision_period
        if t + EPS >= self.next_control and self.path is not None:
            self.command_now = self.tracker.command(
                np.asarray(obs.pose, dtype=np.float64), np.asarray(obs.velocity, dtype=np.float64), self.path
            )
            while self.next_control <= t + EPS:
                self.next_control += self.control_period
        return self.command_now

    def goal_estimate(self) -> np.ndarray:
        """The current target in the odometry frame, as the robot estimates it from GNSS."""
        return self.goals.estimate()

    # ------------------------------------------------------------------ decision step
    def _plan(self, pose: np.ndarray, goal: np.ndarray, t: float) -> None:
        assert self.global_planner is not None and self.cost_map is not None and self.cost_field is not None
        self.last_plan_time = t
        start = time.perf_counter()
        route = self.global_planner.plan(self.cost_map, pose[:2].copy(), goal.copy(), self.config.planning_time_s)
        self.timings.planning_ms.append((time.perf_counter() - start) * 1e3)
        self.timings.route_found.append(bool(route.found))
        self.route, self.route_target, self.route_goal = route, self.goals.target, goal.copy()
        if self.first_route is None:
            self.first_route = route
            if route.found:
                self.timings.first_route_length_m = path_length(route.waypoints)
                self.timings.first_route_cost = self.cost_field.path_cost(route.waypoints)
        self.replans += 1

    def _route(self, pose: np.ndarray, goal: np.ndarray, t: float) -> None:
        if self.route is None or self.route_target != self.goals.target:
            self._plan(pose, goal, t)
        elif not self.route.found:  # no route yet: retry now and then, not at every decision
            if t - self.last_plan_time >= NO_ROUTE_RETRY_S:
                self._plan(pose, goal, t)
        elif (
            point_to_polyline(pose[:2], self.route.waypoints) > self.config.replan_distance_m
            or np.linalg.norm(goal - self.route_goal) > GOAL_DRIFT_M
        ):
            self._plan(pose, goal, t)

    def _decision_input(self, obs: Observation, pose: np.ndarray, goal: np.ndarray, t: float) -> DecisionInput:
        """What the local planner decides from: frames and their ids for a planner that takes images, the scene
        (depth, camera, goal in the robot frame, odometry, velocity) for all."""
        scene = LocalScene(
            self.robot.camera,
            world_to_robot(goal, pose),
            obs.depth,
            t,
            pose.copy(),
            np.asarray(obs.velocity, dtype=np.float64),
        )
        if self.frames is None:
            return DecisionInput(scene=scene)
        # The current frame is this step's image (rendered for the decision), captured or not.
        current, current_id = self.frames.current(t, obs.rgb)
        context, context_ids = self.frames.context(t)
        goal_image, goal_id = None, None
        if self.goal_images is not None:
            target = self.goals.target
            goal_image, goal_id = self.goal_images[target], (self.episode, "goal", target)
        return DecisionInput(current, context, goal_image, [*context_ids, current_id], goal_id, scene)

    def _propose(self, decision: DecisionInput) -> Candidates:
        k = self.config.num_candidates
        with self.decision.running():
            if self.topomap is None:
                return self.local_planner.propose(decision, k)
            episode, planner = self.episode, self.local_planner
            distance = planner.goal_distance if isinstance(planner, DistanceToGoal) else None
            node = lambda i: (episode, "node", i)  # noqa: E731
            return self.topomap.propose(lambda d: planner.propose(d, k), decision, node, distance)

    def _decide(self, obs: Observation) -> None:
        if self.topomap is not None and self.topomap.at_goal:  # the model believes it has arrived: stays stopped
            return
        pose = np.asarray(obs.pose, dtype=np.float64)
        goal = self.goals.update(pose, obs.gnss, float(obs.time))
        t = float(obs.time)
        if self.global_planner is not None:
            self._route(pose, goal, t)
        decision = self._decision_input(obs, pose, goal, t)
        start = time.perf_counter()
        candidates = self._propose(decision)
        mid = time.perf_counter()
        chosen = int(self.selector.select(candidates, SelectionContext(pose, goal, self.prob_map, self.route)))
        end = time.perf_counter()
        self.timings.inference_ms.append((mid - start) * 1e3)
        self.timings.candidate_spread_m.append(candidates.spread())
        self.timings.selection_ms.append((end - mid) * 1e3)
        if not 0 <= chosen < len(candidates):
            raise HybridnavError(
                f"selector {type(self.selector).__name__} returned index {chosen} for {len(candidates)} candidates"
            )
        waypoints = np.asarray(candidates.waypoints[chosen], dtype=np.float64)
        self.path = np.vstack([pose[None, :2], robot_to_world(waypoints[:, :2], pose)])
        self.decision_count += 1
        self.last_decision = Decision(t, pose.copy(), goal.copy(), candidates, chosen, self.path)
        if self.topomap is not None and self.topomap.at_goal:
            self.path, self.command_now = None, Command(0.0, 0.0)
