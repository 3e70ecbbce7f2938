"""Experiment files for closed-loop sweeps: agents × scenarios × seeds, validated before anything runs.

    [experiment]
    name = "quick"
    seeds = 5                 # a count (0..4) or an explicit list
    worlds = 1                # distinct terrains; seed s runs in terrain s % worlds
    plugins = []              # modules (dotted names or .py paths) that register extra components
    reference_planner = "grid-astar"   # exact planner for goal reachability and SPL's d_start
    episode_timeout_s = 1800  # wall-clock seconds before a hung episode is failed (0: never)

    [world]
    name = "mujoco-outdoor"
    size_m = 80

    [[agents]]
    name = "lbpm+gbpm"
    local_model = { name = "lbpm", checkpoint = "runs/lbpm" }
    global_model = { name = "gbpm", checkpoint = "runs/gbpm" }
    global_planner = "grid-astar"      # optional
    selector = { name = "fusion", k = 0.5 }
    tracker = "mpc"

    [[scenarios]]
    name = "easy"
    kind = "exploration"
    difficulty = "easy"
    time_limit_s = 60
    world = { gnss_noise_m = 1.0 }     # degradation knobs override [world]

Every error names the file and the key, so a typo fails in a second rather than an hour into a sweep.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import json
import os
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from hybridnav.config import ComponentSpec, check_params, check_table, load_toml, parse_component
from hybridnav.errors import HybridnavError
from hybridnav.nav.config import STACK_KEYS, StackConfig
from hybridnav.nav.stack import check_components

# MuJoCo picks its GL backend when first imported, which loading a world component does: offscreen
# EGL unless the user chose otherwise (sweep workers import this module first too).
os.environ.setdefault("MUJOCO_GL", "egl")

# Straight-line start→goal bands of the paper's single-target exploration (Table II), in metres.
DIFFICULTY_BANDS: dict[str, tuple[float, float]] = {"easy": (4.0, 10.0), "medium": (10.0, 20.0), "hard": (20.0, 30.0)}
SCENARIO_KINDS = ("exploration", "route")


COMPONENT_KEYS = ("local_model", "global_model", "global_planner", "selector", "tracker")


@dataclass(frozen=True)
class AgentSpec:
    """One navigation stack: registry components plus the settings that glue them (StackConfig)."""

    name: str
    local_model: ComponentSpec
    selector: ComponentSpec
    tracker: ComponentSpec
    checkpoint: str | None = None  # trained local-model directory; None = random init (flagged in reports)
    global_model: ComponentSpec | None = None
    global_planner: ComponentSpec | None = None
    goal_image: bool = False  # give the local model the camera view at each goal (GNM needs one)
    stack: StackConfig = field(default_factory=StackConfig)

    def __post_init__(self) -> None:
        try:
            check_components(self.global_model, self.global_planner)
        except HybridnavError as exc:
            raise HybridnavError(f"agent '{self.name}': {exc}") from exc

    def to_dict(self) -> dict[str, Any]:
        """Everything that defines the agent, flat as in the experiment file (it seeds the agent's weights)."""
        d: dict[str, Any] = {"name": self.name}
        for key in COMPONENT_KEYS:
            spec = getattr(self, key)
            d[key] = spec.to_dict() if spec is not None else None
        d["local_model"] = {**d["local_model"], **({"checkpoint": self.checkpoint} if self.checkpoint else {})}
        return {**d, **asdict(self.stack), "goal_image": self.goal_image}


@dataclass(frozen=True)
class ScenarioSpec:
    """How episodes are drawn; `world` holds degradation knobs that override the experiment's world."""

    name: str
    kind: str = "exploration"
    difficulty: str | None = None
    min_distance_m: float = 4.0
    max_distance_m: float = 10.0
    route_length_m: float = 65.0
    leg_min_m: float = 8.0
    leg_max_m: float = 16.0
    min_turn_deg: float = 60.0
    canopy_target: float = 0.3  # share of the route to lay under tree canopy (hidden from the overhead map)
    time_limit_s: float = 60.0
    success_radius_m: float = 2.0
    waypoint_radius_m: float = 2.0
    stop_on_collision: bool = False
    world: dict[str, Any] = field(default_factory=dict)

    def sampling_key(self) -> str:
        """What decides start and goals; scenarios differing only in degradation knobs draw the same episodes."""
        keys = ("kind", "min_distance_m", "max_distance_m", "route_length_m", "leg_min_m", "leg_max_m", "min_turn_deg",
                "canopy_target")
        return json.dumps({k: getattr(self, k) for k in keys}, sort_keys=True)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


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

    @property
    def key(self) -> tuple[str, str, int]:
        return self.agent.name, self.scenario.name, self.seed

    def config_hash(self) -> str:
        """Changes whenever anything that can change this episode's result changes."""
        blob = json.dumps({
            "agent": self.agent.to_dict(), "scenario": self.scenario.to_dict(), "world": self.world.to_dict(),
            "reference_planner": self.reference_planner.to_dict() if self.reference_planner else None,
        }, sort_keys=True, default=str)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class Experiment:
    name: str
    path: str
    seeds: tuple[int, ...]
    worlds: int
    plugins: tuple[str, ...]
    world: ComponentSpec
    agents: tuple[AgentSpec, ...]
    scenarios: tuple[ScenarioSpec, ...]
    reference_planner: ComponentSpec | None
    episode_timeout_s: float = 1800.0

    def world_for(self, scenario: ScenarioSpec, seed: int) -> ComponentSpec:
        params = {**self.world.params, **scenario.world}
        base = int(params.get("world_seed", 0))
        if self.worlds > 1 or "world_seed" in params:
            params["world_seed"] = base + seed % self.worlds
        return ComponentSpec("world", self.world.name, params)

    def tasks(self, record_dir: str | Path | None = None) -> list[EpisodeTask]:
        """The full grid in a fixed order, grouped by world, so each worker reuses the worlds it built."""
        out = []
        for agent in self.agents:
            for scenario in self.scenarios:
                for seed in self.seeds:
                    rec = None
                    if record_dir is not None:
                        rec = str(Path(record_dir) / f"{_safe(agent.name)}__{_safe(scenario.name)}__{seed}.rrd")
                    out.append(EpisodeTask(agent, scenario, self.world_for(scenario, seed), seed,
                                           self.reference_planner, self.plugins, rec,
                                           wall_timeout_s=self.episode_timeout_s))
        world_order: dict[str, int] = {}
        for task in out:
            world_order.setdefault(json.dumps(task.world.to_dict(), sort_keys=True, default=str), len(world_order))
        return sorted(out, key=lambda t: world_order[json.dumps(t.world.to_dict(), sort_keys=True, default=str)])


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name)


EXPERIMENT_FIELDS = {"name": str, "seeds": int | list[int], "worlds": int, "plugins": list[str],
                     "reference_planner": str | dict | None, "episode_timeout_s": float}
AGENT_FIELDS = {"name": str, "local_model": str | dict, "global_model": str | dict, "global_planner": str | dict,
                "selector": str | dict, "tracker": str | dict, "decision_hz": float, "control_hz": float,
                "num_candidates": int, "context_spacing_s": float, "replan_distance_m": float,
                "planning_time_s": float, "cost_weight": float, "p_lethal": float, "robot_radius_m": float,
                "goal_image": bool}
SCENARIO_FIELDS = {"name": str, "kind": str, "difficulty": str, "min_distance_m": float, "max_distance_m": float,
                   "route_length_m": float, "leg_min_m": float, "leg_max_m": float, "min_turn_deg": float,
                   "canopy_target": float,
                   "time_limit_s": float, "success_radius_m": float, "waypoint_radius_m": float,
                   "stop_on_collision": bool, "world": dict}


def import_plugins(plugins: tuple[str, ...] | list[str]) -> None:
    """Import modules that call hybridnav.registry.register, in this process (every worker calls this too).

    Paths are resolved at load time, so workers started elsewhere (Ray) find the same files.
    """
    for ref in plugins:
        try:
            if ref.endswith(".py"):
                path = Path(ref).resolve()
                name = "hybridnav_plugin_" + hashlib.sha1(str(path.resolve()).encode()).hexdigest()[:10]
                if name in sys.modules:
                    continue
                spec = importlib.util.spec_from_file_location(name, path)
                if spec is None or spec.loader is None or not path.is_file():
                    raise FileNotFoundError(str(path))
                module = importlib.util.module_from_spec(spec)
                sys.modules[name] = module
                spec.loader.exec_module(module)
            else:
                importlib.import_module(ref)
        except (ImportError, FileNotFoundError) as exc:
            raise HybridnavError(f"plugin '{ref}' could not be imported ({exc}); fix [experiment] plugins") from exc


def _positive(table: dict[str, Any], key: str, where: str) -> None:
    if key in table and not table[key] > 0:
        raise HybridnavError(f"{where}: key '{key}' must be > 0, got {table[key]!r}")


def _agent(table: Any, where: str) -> AgentSpec:
    check_table(table, AGENT_FIELDS, where, required=("name", "local_model", "selector", "tracker"))
    local = table["local_model"]
    local = {"name": local} if isinstance(local, str) else dict(local)
    checkpoint = local.pop("checkpoint", None)
    if checkpoint is not None and not isinstance(checkpoint, str):
        raise HybridnavError(f"{where}.local_model: key 'checkpoint' must be str (a checkpoint directory)")
    if checkpoint is not None:
        extra = sorted(k for k in local if k != "name")
        if extra:
            raise HybridnavError(f"{where}.local_model: a checkpoint rebuilds its own parameters; remove key "
                                 f"'{extra[0]}' or drop 'checkpoint'")
        checkpoint = str(Path(checkpoint).resolve())
    specs: dict[str, ComponentSpec | None] = {}
    for key in COMPONENT_KEYS:
        value = local if key == "local_model" else table.get(key)
        specs[key] = parse_component(key, value, f"{where}.{key}") if value is not None else None
    try:
        stack = StackConfig(**{k: table[k] for k in STACK_KEYS if k in table})
        return AgentSpec(name=table["name"], checkpoint=checkpoint, goal_image=table.get("goal_image", False),
                         stack=stack, **specs)  # type: ignore[arg-type]
    except HybridnavError as exc:
        raise HybridnavError(f"{where}: {exc}") from exc


def _scenario(table: Any, where: str, world: ComponentSpec) -> ScenarioSpec:
    check_table(table, SCENARIO_FIELDS, where, required=("name",))
    table = dict(table)
    kind = table.get("kind", "exploration")
    if kind not in SCENARIO_KINDS:
        raise HybridnavError(f"{where}: key 'kind' must be one of {', '.join(SCENARIO_KINDS)}, got {kind!r}")
    difficulty = table.get("difficulty")
    if difficulty is not None:
        if difficulty not in DIFFICULTY_BANDS:
            raise HybridnavError(f"{where}: key 'difficulty' must be one of {', '.join(DIFFICULTY_BANDS)}, "
                                 f"got {difficulty!r}")
        lo, hi = DIFFICULTY_BANDS[difficulty]
        table.setdefault("min_distance_m", lo)
        table.setdefault("max_distance_m", hi)
    for key in ("time_limit_s", "success_radius_m", "waypoint_radius_m", "route_length_m", "leg_min_m", "leg_max_m"):
        _positive(table, key, where)
    if table.get("min_distance_m", 4.0) >= table.get("max_distance_m", 10.0):
        raise HybridnavError(f"{where}: key 'min_distance_m' must be below 'max_distance_m'")
    if not 0.0 <= table.get("canopy_target", 0.3) <= 1.0:
        raise HybridnavError(f"{where}: key 'canopy_target' must be a share in [0, 1]")
    if table.get("leg_min_m", 8.0) > table.get("leg_max_m", 16.0):
        raise HybridnavError(f"{where}: key 'leg_min_m' must not exceed 'leg_max_m'")
    from hybridnav.registry import get

    check_params(get("world", world.name), {**world.params, **table.get("world", {})}, f"{where}.world")
    return ScenarioSpec(**table)


def load_experiment(path: str | Path) -> Experiment:
    """Parse and fully validate an experiment file (components checked against the registry)."""
    return parse_experiment(load_toml(path), Path(path))


def parse_experiment(doc: dict[str, Any], path: Path) -> Experiment:
    """Validate an experiment given as the TOML's tables (e.g. built by `hybridnav reproduce`);
    `path` names it in errors and relative paths in it resolve against the working directory."""
    check_table(doc, {"experiment": dict, "world": str | dict, "agents": list, "scenarios": list}, str(path),
                required=("world", "agents", "scenarios"))
    head = check_table(doc.get("experiment", {}), EXPERIMENT_FIELDS, f"{path}: [experiment]")
    plugins = tuple(str(Path(p).resolve()) if p.endswith(".py") else p for p in head.get("plugins", []))
    import_plugins(plugins)
    seeds_value = head.get("seeds", 3)
    if isinstance(seeds_value, int):
        if seeds_value < 1:
            raise HybridnavError(f"{path}: [experiment] key 'seeds' must be ≥ 1 (a count) or a list of ints")
        seeds = tuple(range(seeds_value))
    else:
        seeds = tuple(seeds_value)
        if not seeds or len(set(seeds)) != len(seeds):
            raise HybridnavError(f"{path}: [experiment] key 'seeds' must be a non-empty list of distinct ints")
    worlds = head.get("worlds", 1)
    if worlds < 1:
        raise HybridnavError(f"{path}: [experiment] key 'worlds' must be ≥ 1")
    world = parse_component("world", doc["world"], f"{path}: [world]")
    if worlds > 1:
        from hybridnav.registry import get

        check_params(get("world", world.name), {**world.params, "world_seed": 0}, f"{path}: [experiment] worlds")
    ref = head.get("reference_planner", "grid-astar")
    reference = parse_component("global_planner", ref, f"{path}: [experiment] reference_planner") if ref else None

    agents = tuple(_agent(t, f"{path}: agents[{i}]") for i, t in enumerate(doc["agents"]))
    scenarios = tuple(_scenario(t, f"{path}: scenarios[{i}]", world) for i, t in enumerate(doc["scenarios"]))
    for label, items in (("agents", agents), ("scenarios", scenarios)):
        if not items:
            raise HybridnavError(f"{path}: '{label}' is empty; add at least one [[{label}]] table")
        names = [x.name for x in items]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise HybridnavError(f"{path}: {label} names must be unique; repeated: {', '.join(sorted(dup))}")
    timeout = head.get("episode_timeout_s", 1800.0)
    if timeout < 0:
        raise HybridnavError(f"{path}: [experiment] key 'episode_timeout_s' must be ≥ 0 (0 disables it)")
    return Experiment(head.get("name", path.stem), str(path), seeds, worlds, plugins, world, agents, scenarios,
                      reference, float(timeout))
