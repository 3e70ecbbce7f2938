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

Every key, with its type, default and meaning, is listed in docs/experiments.md, generated from the
dataclasses below and the components' signatures (hybridnav.eval.closed_loop.schema_doc). Tables are checked by
the one signature and type-hint checker components use (hybridnav.schema), so every default lives
once, in the dataclass or signature that uses it. Relative paths (checkpoints, plugin .py files,
world overrides) resolve against the experiment file's own folder, not the current directory; numbers
must be finite; every checkpoint and file named must exist, and a checkpoint must hold the model its
table declares (Experiment.check_inputs, hybridnav.eval.closed_loop.inputs). Every error names the file and the
key, so a typo fails in a second rather than an hour into a sweep.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import json
import sys
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Annotated, Any

import torch

from hybridnav.config import ComponentSpec, check_finite, load_toml, parse_component, resolve_path
from hybridnav.device import resolve_device
from hybridnav.errors import HybridnavError
from hybridnav.eval.closed_loop.code_identity import agent_code
from hybridnav.eval.closed_loop.inputs import checkpoint_input, component_inputs
from hybridnav.eval.closed_loop.specs import COMPONENT_KEYS, DIFFICULTY_BANDS, AgentSpec, EpisodeTask, ScenarioSpec
from hybridnav.interfaces import LearnedLocalModel
from hybridnav.nav.config import STACK_KEYS, StackConfig
from hybridnav.nav.runtime import onnxruntime_problem, runtime_refusal
from hybridnav.nav.topomap import TopomapConfig
from hybridnav.precision import check_bf16
from hybridnav.registry import get
from hybridnav.schema import Range, Schema, check_params, checked, schema_of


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
    episode_timeout_s: float

    def world_for(self, scenario: ScenarioSpec, seed: int) -> ComponentSpec:
        params = {**self.world.params, **scenario.world}
        base = int(params.get("world_seed", 0))
        if self.worlds > 1 or "world_seed" in params:
            params["world_seed"] = base + seed % self.worlds
        return ComponentSpec("world", self.world.name, params)

    def check_inputs(self) -> dict[str, dict[str, dict[str, Any]]]:
        """Check every file the experiment names, before any episode runs; returns each agent's inputs
        ({"component.param": provenance}) for its tasks. Checkpoints must hold the model declared."""
        where = f"{self.path}:"
        component_inputs(self.world, f"{where} [world]")
        for i, scenario in enumerate(self.scenarios):
            component_inputs(ComponentSpec("world", self.world.name, scenario.world), f"{where} scenarios[{i}].world")
        if self.reference_planner is not None:
            component_inputs(self.reference_planner, f"{where} [experiment] reference_planner")
        out = {}
        for i, agent in enumerate(self.agents):
            at = f"{where} agents[{i}]"
            found = {
                f"{key}.{param}": prov
                for key in COMPONENT_KEYS
                if getattr(agent, key) is not None
                for param, prov in component_inputs(getattr(agent, key), f"{at}.{key}").items()
            }
            for k, variant in enumerate(agent.variants()):
                mine = dict(found)
                if variant.checkpoint is not None:
                    key = "local_model.checkpoint" + (f"[{k}]" if agent.checkpoint_pool else "")
                    mine["local_model.checkpoint"] = checkpoint_input(
                        variant.checkpoint, f"{at}.{key}", "local_model", agent.local_model.name
                    )
                out[inputs_key(agent, variant)] = mine
        return out

    def tasks(
        self, record_dir: str | Path | None = None, inputs: dict[str, dict[str, dict[str, Any]]] | None = None
    ) -> list[EpisodeTask]:
        """The full grid in a fixed order, grouped by world, so each worker reuses the worlds it built.

        inputs: check_inputs()'s result, so the resume guard and the store see each file's content. Each task
        carries the code identity of its agent's components (hybridnav.eval.closed_loop.code_identity)."""
        out = []
        for agent in self.agents:
            code = agent_code(
                {
                    "world": self.world,
                    "reference_planner": self.reference_planner,
                    **{key: getattr(agent, key) for key in COMPONENT_KEYS},
                }
            )
            for scenario in self.scenarios:
                for index, seed in enumerate(self.seeds):
                    variant = agent.for_episode(index)
                    rec = None
                    if record_dir is not None:
                        rec = str(Path(record_dir) / f"{_safe(agent.name)}__{_safe(scenario.name)}__{seed}.rrd")
                    out.append(
                        EpisodeTask(
                            variant,
                            scenario,
                            self.world_for(scenario, seed),
                            seed,
                            self.reference_planner,
                            self.plugins,
                            rec,
                            wall_timeout_s=self.episode_timeout_s,
                            inputs=(inputs or {}).get(inputs_key(agent, variant), {}),
                            code=code,
                        )
                    )
        world_order: dict[str, int] = {}
        for task in out:
            world_order.setdefault(json.dumps(task.world.to_dict(), sort_keys=True, default=str), len(world_order))
        return sorted(out, key=lambda t: world_order[json.dumps(t.world.to_dict(), sort_keys=True, default=str)])


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name)


SEEDS_LIMIT = "per experiment: a larger sweep would not finish; split it"
WORLDS_LIMIT = "each distinct world takes seconds to build in every worker that runs it"


@checked
@dataclass(frozen=True)
class ExperimentSettings:
    """The [experiment] table."""

    name: str = ""
    """Label of the sweep in the store and reports; empty: the file's name."""
    seeds: Annotated[int, Range(ge=1, le=100_000, why=SEEDS_LIMIT)] | list[int] = 3
    """A count (seeds 0 … n−1) or an explicit list of distinct seeds; every agent × scenario runs each."""
    worlds: Annotated[int, Range(ge=1, le=10_000, why=WORLDS_LIMIT)] = 1
    """Distinct terrains; seed s runs in terrain world_seed + s % worlds."""
    plugins: list[str] = field(default_factory=list)
    """Modules that register extra components, imported in every worker: dotted names, or .py files relative
    to this file."""
    reference_planner: str | dict[str, Any] = "grid-astar"
    """Exact global planner that checks goals are reachable and gives SPL's shortest path; an empty string
    checks straight lines only."""
    episode_timeout_s: Annotated[float, Range(ge=0.0, why="0: never")] = 1800.0
    """Wall-clock seconds before a hung episode is stored as failed (0: never; otherwise at least 1)."""

    def __post_init__(self) -> None:
        if isinstance(self.seeds, list):
            if not self.seeds or len(set(self.seeds)) != len(self.seeds):
                raise HybridnavError("key 'seeds' must be a non-empty list of distinct ints")
            if len(self.seeds) > 100_000 or min(self.seeds) < 0:
                raise HybridnavError(
                    f"key 'seeds': a list needs at most 100000 seeds, each ≥ 0 ({SEEDS_LIMIT}), got "
                    f"{len(self.seeds)} seeds from {min(self.seeds)}"
                )
        if 0 < self.episode_timeout_s < 1:  # even an empty world takes longer to build: every episode would fail
            raise HybridnavError(
                f"key 'episode_timeout_s' is {self.episode_timeout_s:g} s, too short for any episode to finish; "
                "use 0 (no limit) or at least 1 s"
            )


@dataclass(frozen=True)
class ExperimentFile:
    """The tables of an experiment file."""

    world: str | dict[str, Any]
    """[world]: the world component, a registry name or a table with its parameters."""
    agents: list[dict[str, Any]]
    """[[agents]]: one table per agent, keys below."""
    scenarios: list[dict[str, Any]]
    """[[scenarios]]: one table per scenario, keys below."""
    experiment: dict[str, Any] = field(default_factory=dict)
    """[experiment]: sweep settings, keys below."""


def agent_schema() -> Schema:
    """An [[agents]] table's keys: AgentSpec's own (components as names or tables), StackConfig's and
    TopomapConfig's."""
    own = schema_of(AgentSpec).without("stack", "topomap", "checkpoint", "checkpoint_pool")
    keys = {
        name: replace(key, type=str | dict[str, Any]) if name in COMPONENT_KEYS else key
        for name, key in own.keys.items()
    }
    return Schema({**keys, **schema_of(StackConfig).keys, **schema_of(TopomapConfig).keys})


TOPOMAP_KEYS = tuple(schema_of(TopomapConfig).keys)


def import_plugins(plugins: tuple[str, ...] | list[str]) -> None:
    """Import modules that call hybridnav.registry.register, in this process (every worker calls this too).

    Paths are resolved at load time, so workers started elsewhere (Ray) find the same files.
    """
    for ref in plugins:
        name = None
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
        except (Exception, SystemExit) as exc:  # a plugin's own SyntaxError or sys.exit() must not end the run quietly
            if name is not None:
                sys.modules.pop(name, None)  # half executed: the next import must run it again, not skip it
            cause = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
            raise HybridnavError(f"plugin '{ref}' could not be imported ({cause}); fix [experiment] plugins") from exc


def _agent(table: Any, where: str, base: Path) -> AgentSpec:
    table = agent_schema().check(table, where)
    local = table["local_model"]
    local = {"name": local} if isinstance(local, str) else dict(local)
    checkpoint = local.pop("checkpoint", None)
    pool = checkpoint if isinstance(checkpoint, list) else []
    if pool and (len(pool) < 2 or not all(isinstance(c, str) for c in pool) or len(set(pool)) < len(pool)):
        raise HybridnavError(
            f"{where}.local_model: key 'checkpoint' as a list pools several training seeds' checkpoints; give "
            f"two or more distinct directories (got {pool!r}), or one string"
        )
    if checkpoint is not None and not pool and not isinstance(checkpoint, str):
        raise HybridnavError(
            f"{where}.local_model: key 'checkpoint' must be str (a checkpoint directory) or a list of them"
        )
    if checkpoint is not None:
        extra = sorted(k for k in local if k != "name")
        if extra:
            raise HybridnavError(
                f"{where}.local_model: a checkpoint rebuilds its own parameters; remove key "
                f"'{extra[0]}' or drop 'checkpoint'"
            )
        pool = [resolve_path(c, base) for c in pool]
        checkpoint = pool[0] if pool else resolve_path(checkpoint, base)
    specs = {
        key: parse_component(key, local if key == "local_model" else table[key], f"{where}.{key}", base)
        for key in COMPONENT_KEYS
        if key in table
    }
    _check_weights(specs["local_model"].name, checkpoint, bool(table.get("random_init")), where)
    rest = {k: v for k, v in table.items() if k not in COMPONENT_KEYS and k not in STACK_KEYS + TOPOMAP_KEYS}
    try:
        topomap = TopomapConfig(**{k: v for k, v in table.items() if k in TOPOMAP_KEYS})
        if not table.get("topological_map"):
            stray = [k for k in TOPOMAP_KEYS if k in table]
            if stray:
                raise HybridnavError(
                    f"key '{stray[0]}' applies only with topological_map = true; set that or drop the key"
                )
        else:
            check_takes_goal_image(specs["local_model"].name)
        stack = StackConfig(**{k: v for k, v in table.items() if k in STACK_KEYS})
        if stack.local_runtime == "onnxruntime":  # refused here, not in every worker an hour in
            name = specs["local_model"].name
            local_class = get("local_model", name)
            problem = onnxruntime_problem(stack, local_class if isinstance(local_class, type) else object, name)
            if problem:
                raise runtime_refusal(problem)
        # bf16 without bf16 arithmetic is refused here, before an hour of emulated episodes (local models run on
        # the CPU in the harness; the gbpm global model on its `device`)
        if stack.local_precision == "bf16":
            check_bf16(torch.device("cpu"), "key 'local_precision' = \"bf16\"")
        glob = specs.get("global_model")
        if glob is not None and glob.params.get("bf16") is True:
            check_bf16(resolve_device(str(glob.params.get("device", "auto"))), "global_model: key 'bf16'")
        return AgentSpec(
            checkpoint=checkpoint, checkpoint_pool=tuple(pool), stack=stack, topomap=topomap, **specs, **rest
        )
    except HybridnavError as exc:
        raise HybridnavError(f"{where}: {exc}") from exc


def inputs_key(agent: AgentSpec, variant: AgentSpec) -> str:
    """check_inputs' key for one single-checkpoint variant of an agent: its name, and with a checkpoint pool
    the variant's checkpoint too."""
    return f"{agent.name} @ {variant.checkpoint}" if agent.checkpoint_pool else agent.name


def check_takes_goal_image(name: str) -> None:
    """A topological agent's local model must take images, goal images included: it is asked for every node. A
    planner declares that it reads none with `image_size = None` on its class (LocalPlanner)."""
    factory = get("local_model", name)
    if isinstance(factory, type) and getattr(factory, "image_size", True) is None:
        raise HybridnavError(
            f"key 'topological_map' = true needs a local_model that takes a goal image, and '{name}' reads no "
            "images (image_size = None); use an image-goal model (gnm, vint, nomad, your own) or drop topological_map"
        )


def _check_weights(name: str, checkpoint: str | None, random_init: bool, where: str) -> None:
    """A learned local model without a checkpoint would run on random weights: refused unless meant."""
    factory = get("local_model", name)
    learned = isinstance(factory, type) and issubclass(factory, LearnedLocalModel)
    if learned and checkpoint is None and not random_init:
        raise HybridnavError(
            f"{where}.local_model: '{name}' is a learned model with no checkpoint, so it would run on random "
            f'weights; set checkpoint = "DIR" (from `hybridnav train {name}`) or random_init = true to mean it'
        )


def parse_scenario(table: Any, where: str, world: ComponentSpec, base: Path) -> ScenarioSpec:
    """One [[scenarios]] table as a ScenarioSpec: keys checked, a difficulty band filled in, its world overrides
    resolved like [world]'s (the Gymnasium environment builds its scenario here too)."""
    table = dict(schema_of(ScenarioSpec).check(table, where))
    if table.get("difficulty") in DIFFICULTY_BANDS:
        lo, hi = DIFFICULTY_BANDS[table["difficulty"]]
        table.setdefault("min_distance_m", lo)
        table.setdefault("max_distance_m", hi)
    try:
        spec = ScenarioSpec(**table)
    except HybridnavError as exc:
        raise HybridnavError(f"{where}: {exc}") from exc
    merged = parse_component("world", {"name": world.name, **world.params, **spec.world}, f"{where}.world", base)
    return replace(spec, world={k: merged.params[k] for k in spec.world})  # its paths resolved like [world]'s


def load_experiment(path: str | Path) -> Experiment:
    """Parse and fully validate an experiment file: components checked against the registry, and every
    checkpoint and file it names checked to exist and hold what it is declared as."""
    experiment = parse_experiment(load_toml(path), Path(path))
    experiment.check_inputs()
    return experiment


def parse_experiment(doc: dict[str, Any], path: Path) -> Experiment:
    """Validate an experiment given as the TOML's tables (e.g. built by `hybridnav reproduce`); `path`
    names it in errors, and relative paths in it resolve against its folder. The files it names are
    not read here (`hybridnav reproduce` validates before it trains them): Experiment.check_inputs,
    which run_sweep calls first, checks them."""
    base = path.resolve().parent
    check_finite(doc, str(path))
    schema_of(ExperimentFile).check(doc, str(path))
    where = f"{path}: [experiment]"
    settings = schema_of(ExperimentSettings).check(doc.get("experiment", {}), where)
    try:
        head = ExperimentSettings(**settings)
    except HybridnavError as exc:
        raise HybridnavError(f"{where}: {exc}") from exc
    plugins = tuple(resolve_path(p, base) if p.endswith(".py") else p for p in head.plugins)
    import_plugins(plugins)
    seeds = tuple(range(head.seeds)) if isinstance(head.seeds, int) else tuple(head.seeds)
    world = parse_component("world", doc["world"], f"{path}: [world]", base)
    if head.worlds > 1:
        check_params(get("world", world.name), {**world.params, "world_seed": 0}, f"{where} worlds")
    ref = head.reference_planner
    reference = parse_component("global_planner", ref, f"{where} reference_planner", base) if ref else None
    agents = tuple(_agent(t, f"{path}: agents[{i}]", base) for i, t in enumerate(doc["agents"]))
    scenarios = tuple(parse_scenario(t, f"{path}: scenarios[{i}]", world, base) for i, t in enumerate(doc["scenarios"]))
    for label, items in (("agents", agents), ("scenarios", scenarios)):
        if not items:
            raise HybridnavError(f"{path}: '{label}' is empty; add at least one [[{label}]] table")
        names = [x.name for x in items]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise HybridnavError(f"{path}: {label} names must be unique; repeated: {', '.join(sorted(dup))}")
    check_traversals(agents, scenarios, path)
    return Experiment(
        head.name or path.stem,
        str(path),
        seeds,
        head.worlds,
        plugins,
        world,
        agents,
        scenarios,
        reference,
        float(head.episode_timeout_s),
    )


def check_traversals(agents: tuple[AgentSpec, ...], scenarios: tuple[ScenarioSpec, ...], path: Path) -> None:
    """Every agent runs every scenario, so a topological agent needs a traversal in all of them."""
    for i, agent in enumerate(agents):
        bare = next((s for s in scenarios if not s.traversal), None) if agent.topological_map else None
        if bare is not None:
            raise HybridnavError(
                f"{path}: agents[{i}] '{agent.name}' has topological_map = true but scenario '{bare.name}' has no "
                "traversal to follow; set traversal = true in that [[scenarios]] table or drop topological_map"
            )
