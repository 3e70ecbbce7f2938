"""What one agent, one scenario and one episode of a sweep are: the dataclasses an experiment file fills.

Their fields are the keys of `[[agents]]` and `[[scenarios]]` (docs/experiments.md is generated from them), so
each default lives here once.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field, replace
from typing import Annotated, Any

from hybridnav.config import ComponentSpec
from hybridnav.errors import HybridnavError
from hybridnav.eval.closed_loop.inputs import identity
from hybridnav.nav.config import StackConfig
from hybridnav.nav.stack import check_components
from hybridnav.nav.topomap import TopomapConfig
from hybridnav.schema import Fraction, NonNegative, Positive, Range, checked

# Straight-line start→goal bands of the paper's single-target exploration (Table II), in metres.
DIFFICULTY_BANDS: dict[str, tuple[float, float]] = {"easy": (4.0, 10.0), "medium": (10.0, 20.0), "hard": (20.0, 30.0)}
SCENARIO_KINDS = ("exploration", "route")


EPISODE_LIMIT = "simulated seconds; a longer episode takes hours of wall-clock time"
TIME_LIMITS = ("fixed", "route")

TRAVERSAL_KEYS = ("traversal", "traversal_dt_s", "traversal_speed_m_s")
COMPONENT_KEYS = ("local_model", "global_model", "global_planner", "selector", "tracker")


@dataclass(frozen=True)
class AgentSpec:
    """One navigation stack: registry components plus the settings that glue them (StackConfig)."""

    name: str
    """Unique label of the agent in the store and the reports."""
    local_model: ComponentSpec
    """Local planner: a registry name or a table of its parameters; `checkpoint = "DIR"` there loads trained
    weights instead, and must hold this model; `checkpoint = "pretrained:lbpm"` names the weights shipped with
    hybridnav (docs/pretrained.md). `checkpoint = ["DIR0", "DIR1", …]` pools several training
    seeds' checkpoints: the experiment's j-th seed runs DIR(j mod N), so the agent's intervals cover
    retraining too, and the report names each checkpoint with its number of episodes."""
    selector: ComponentSpec
    """Picks one of the local planner's candidates."""
    tracker: ComponentSpec
    """Follows the chosen path at control_hz."""
    checkpoint: str | None = None  # trained local-model directory; None = random init (flagged in reports)
    checkpoint_pool: tuple[str, ...] = ()  # several training seeds' checkpoints; episode j runs pool[j % N]
    global_model: ComponentSpec | None = None
    """Overhead map → traversability probability; none: the stack plans without a map."""
    global_planner: ComponentSpec | None = None
    """Route over the global model's cost map (needs a global_model)."""
    goal_image: bool = False
    """Give the local planner the camera view at each goal (GNM needs one)."""
    topological_map: bool = False
    """Follow each episode's prior traversal as a topological map, as visualnav deploys GNM, ViNT and NoMaD: the
    local planner is asked for every node image near where it last localised the robot, and drives to the next
    node (hybridnav/nav/topomap.py). Needs a local planner that takes goal images and scenarios with
    `traversal = true`."""
    random_init: bool = False
    """Allow a learned local model (lbpm, gnm, viking) without a checkpoint, on untrained weights, on purpose
    (reports flag it); without it such an agent is refused. A checkpoint, when given, is loaded all the same."""
    stack: StackConfig = field(default_factory=StackConfig)
    topomap: TopomapConfig = field(default_factory=TopomapConfig)

    def __post_init__(self) -> None:
        try:
            check_components(self.global_model, self.global_planner)
        except HybridnavError as exc:
            raise HybridnavError(f"agent '{self.name}': {exc}") from exc
        if self.topological_map and self.goal_image:
            raise HybridnavError(
                f"agent '{self.name}': keys 'topological_map' and 'goal_image' exclude each other (a topological "
                "map's goals are its node images); drop goal_image"
            )

    def for_episode(self, index: int) -> AgentSpec:
        """The agent that runs the experiment's `index`-th seed: with a checkpoint pool, the one checkpoint
        of it that episode uses (round robin, so every training seed drives a share of every cell and the
        cell's interval covers training variance; paired comparisons stay paired, one result per seed)."""
        if not self.checkpoint_pool:
            return self
        return replace(self, checkpoint=self.checkpoint_pool[index % len(self.checkpoint_pool)], checkpoint_pool=())

    def variants(self) -> list[AgentSpec]:
        """Every single-checkpoint agent this one runs as."""
        return [self.for_episode(i) for i in range(max(1, len(self.checkpoint_pool)))]

    def to_dict(self) -> dict[str, Any]:
        """Everything that defines the agent, flat as in the experiment file (it seeds the agent's weights)."""
        d: dict[str, Any] = {"name": self.name}
        for key in COMPONENT_KEYS:
            spec = getattr(self, key)
            d[key] = spec.to_dict() if spec is not None else None
        d["local_model"] = {**d["local_model"], **({"checkpoint": self.checkpoint} if self.checkpoint else {})}
        # The topological keys only when set, so an agent without them keeps the hash its stored episodes carry.
        topo = {"topological_map": True, **asdict(self.topomap)} if self.topological_map else {}
        return {**d, **asdict(self.stack), "goal_image": self.goal_image, **topo}


@checked
@dataclass(frozen=True)
class ScenarioSpec:
    """How episodes are drawn; `world` holds degradation knobs that override the experiment's world."""

    name: str
    """Unique label of the scenario in the store and the reports."""
    kind: str = "exploration"
    """Either `exploration` (one GNSS goal) or `route` (GNSS waypoints with sharp turns)."""
    difficulty: str | None = None
    """Table II band of the start–goal distance: `easy` 4–10 m, `medium` 10–20 m, `hard` 20–30 m; sets
    min/max_distance_m unless they are given."""
    min_distance_m: NonNegative = 4.0
    """Exploration: shortest straight-line start–goal distance."""
    max_distance_m: Positive = 10.0
    """Exploration: longest straight-line start–goal distance."""
    route_length_m: Positive = 65.0
    """Route: total length of the straight legs."""
    leg_min_m: Positive = 8.0
    """Route: shortest leg."""
    leg_max_m: Positive = 16.0
    """Route: longest leg."""
    min_turn_deg: Annotated[float, Range(ge=0.0, le=120.0)] = 60.0
    """Route: sharpest turns are at least this (up to 120°)."""
    canopy_target: Fraction = 0.3
    """Route: share of the route to lay under tree canopy (hidden from the overhead map), in [0, 1]."""
    time_limit_s: Annotated[float, Range(gt=0.0, le=3600.0, why=EPISODE_LIMIT)] = 60.0
    """Simulated seconds before an episode ends unsuccessful (`time_limit = "fixed"`), and the ceiling of a
    route-based limit."""
    time_limit: str = "fixed"
    """`fixed`: every episode gets time_limit_s. `route`: each episode its own, from its reference route (the
    reference planner's shortest path over the world's true free ground): its length at route_speed_m_s, at
    least time_limit_floor_s and at most time_limit_s. BARN scores against the optimal traversal time; a fixed
    limit per band fails the 4–30 m straight lines that the rough terrain turns into 60–100 m detours."""
    route_speed_m_s: Annotated[float, Range(gt=0.0, le=10.0)] = 0.5
    """`time_limit = "route"`: the speed the reference route is allowed at (a third of the Jackal's 1.5 m/s: the
    rough ground's slow classes, turns and replanning; docs/classical.md has the calibration)."""
    time_limit_floor_s: Annotated[float, Range(gt=0.0, le=3600.0, why=EPISODE_LIMIT)] = 20.0
    """`time_limit = "route"`: the shortest limit any episode gets (start-up, the first turn towards the goal)."""
    success_radius_m: Positive = 2.0
    """The final goal counts as reached this close (true position)."""
    waypoint_radius_m: Positive = 2.0
    """Intermediate waypoints count as reached this close (by the robot's estimate for the stack, by the true
    position for the metric)."""
    stop_on_collision: bool = False
    """End the episode at its first collision."""
    world: dict[str, Any] = field(default_factory=dict)
    """World parameters overriding [world] in this scenario (degradation knobs such as gnss_noise_m)."""
    traversal: bool = False
    """Give each episode a prior traversal for agents with `topological_map = true`: the front camera's view every
    traversal_dt_s along the route a driver takes from the start through every goal over the world's true cost
    (the ceiling's map and the experiment's reference planner), rendered once per episode, the same for every
    agent (eval/closed_loop/traversal.py). It changes nothing for other agents."""
    traversal_dt_s: Annotated[float, Range(gt=0.0, le=60.0)] = 1.0
    """Traversal: seconds of driving between two node images, visualnav's create_topomap.py --dt (docs/facts.md)."""
    traversal_speed_m_s: Annotated[float, Range(gt=0.0, le=10.0)] = 1.2
    """Traversal: the driver's speed on open ground, the generated training data's top speed
    (hybridnav/data/explore.py); slow ground slows it by the world's speed factor, so nodes lie closer there."""

    def __post_init__(self) -> None:
        if self.kind not in SCENARIO_KINDS:
            raise HybridnavError(f"key 'kind' must be one of {', '.join(SCENARIO_KINDS)}, got {self.kind!r}")
        if self.difficulty is not None and self.difficulty not in DIFFICULTY_BANDS:
            raise HybridnavError(
                f"key 'difficulty' must be one of {', '.join(DIFFICULTY_BANDS)}, got {self.difficulty!r}"
            )
        if self.min_distance_m >= self.max_distance_m:
            raise HybridnavError("key 'min_distance_m' must be below 'max_distance_m'")
        if self.leg_min_m > self.leg_max_m:
            raise HybridnavError("key 'leg_min_m' must not exceed 'leg_max_m'")
        if self.time_limit not in TIME_LIMITS:
            raise HybridnavError(f"key 'time_limit' must be one of {', '.join(TIME_LIMITS)}, got {self.time_limit!r}")
        if self.time_limit == "route" and self.time_limit_floor_s > self.time_limit_s:
            raise HybridnavError(
                f"key 'time_limit_floor_s' ({self.time_limit_floor_s}) exceeds 'time_limit_s' ({self.time_limit_s}), "
                "the route-based limit's ceiling; raise time_limit_s or lower the floor"
            )

    def episode_time_limit(self, reference_route_m: float) -> float:
        """Simulated seconds one episode may run, given its reference route's length (see `time_limit`)."""
        if self.time_limit == "fixed":
            return self.time_limit_s
        return min(self.time_limit_s, max(self.time_limit_floor_s, reference_route_m / self.route_speed_m_s))

    def sampling_key(self) -> str:
        """What decides start and goals; scenarios differing only in degradation knobs draw the same episodes."""
        keys = (
            "kind",
            "min_distance_m",
            "max_distance_m",
            "route_length_m",
            "leg_min_m",
            "leg_max_m",
            "min_turn_deg",
            "canopy_target",
        )
        return json.dumps({k: getattr(self, k) for k in keys}, sort_keys=True)

    def to_dict(self, traversal: bool | None = None) -> dict[str, Any]:
        """Every key; the traversal keys only with `traversal` (default: when this scenario records one). An
        agent that follows no traversal is not changed by them, so its episodes' hash leaves them out."""
        d = asdict(self)
        if not (self.traversal if traversal is None else traversal):
            for key in TRAVERSAL_KEYS:
                d.pop(key)
        return d


@dataclass(frozen=True)
class EpisodeTask:
    """Everything a worker needs to run one episode, picklable and self-contained."""

    agent: AgentSpec
    scenario: ScenarioSpec
    world: ComponentSpec  # [world] with this scenario's overrides and this seed's terrain
    seed: int
    reference_planner: ComponentSpec | None
    plugins: tuple[str, ...] = ()
    record_path: str | None = None
    send_overhead: bool = False  # the store lacks this world's overhead map: send a thumbnail back
    wall_timeout_s: float = 0.0  # a hung episode fails after this many wall-clock seconds (0: never)
    inputs: dict[str, dict[str, Any]] = field(default_factory=dict)  # "component.param" → provenance of a file
    code: dict[str, dict[str, Any]] = field(default_factory=dict)  # role → version and source hash (code_identity)

    @property
    def key(self) -> tuple[str, str, int]:
        return self.agent.name, self.scenario.name, self.seed

    def config_hash(self, by_content: bool = True) -> str:
        """Changes whenever anything that can change this episode's result changes.

        Files the agent names count by their content (inputs), not their path; by_content=False gives
        the hash stores written before inputs were hashed by content carry."""
        agent = self.agent.to_dict()
        if by_content:
            for key, content in identity(self.inputs).items():
                component, param = key.split(".", 1)
                agent[component] = {**agent[component], param: content}
        blob = json.dumps(
            {
                "agent": agent,
                "scenario": self.scenario.to_dict(traversal=self.agent.topological_map),
                "world": self.world.to_dict(),
                "reference_planner": self.reference_planner.to_dict() if self.reference_planner else None,
            },
            sort_keys=True,
            default=str,
        )
        return hashlib.sha256(blob.encode()).hexdigest()[:16]
