"""The reproduction plans: each plan's sizes, and the experiment it runs with every learned model pointed at the
checkpoints the plan trained (or, for a plan that trains nothing, at the shipped ones).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from importlib.resources import files
from pathlib import Path
from typing import Any

from hybridnav.config import load_toml
from hybridnav.errors import HybridnavError
from hybridnav.pretrained import PREFIX, manifest

LOCAL_MODELS = ("viking", "gnm", "lbpm")
# GBPM is scored against the truth of these worlds (`hybridnav eval map`): no plan trains on them.
MAP_SCORE_WORLD_SEED, MAP_SCORE_WORLDS = 970000, 5
# `--extended`: the newer baselines, trained and scored the same way, with their agents in the closed loop.
EXTENDED_MODELS = ("vint", "nomad")
EXTENDED_AGENTS = "reproduce-extended-agents.toml"


SHIP_WORLDS = 48  # 4x the cpu plan's 12: 8 validation and test worlds as there, 40 for training


@dataclass(frozen=True)
class Plan:
    """Sizes of one reproduction: the dataset, the training profile and the closed-loop experiment."""

    worlds: int
    steps: int
    trajectories_per_world: int
    world_size_m: float
    train_profile: str | None  # in hybridnav/train/profiles.py; None: no training, the shipped weights
    experiment: str  # file in eval/configs
    explore_params: tuple[tuple[str, float], ...] = ()  # exploration-driver settings of `data generate`
    # "[section] key" settings over the experiment file's, and the agents kept (all when empty)
    closed_loop: tuple[tuple[str, str, Any], ...] = ()
    agents: tuple[str, ...] = ()
    # GBPM's label (docs/gbpm.md): camera-free routes per recorded world, and worlds with routes only (24 of
    # them gave the cpu plan's GBPM no measurable gain: AUROC 0.906 against 0.914 without)
    map_routes: int = 300
    map_extra_worlds: int = 0
    extended: bool = False  # train ViNT and NoMaD too, as `--extended` does


PLANS = {
    # Minutes on 2 CPU cores: checks that every stage works, not a result to report. Twelve
    # recordings, so the 20% test split holds more than one and the intervals do not collapse.
    "quick": Plan(
        worlds=4,
        steps=120,
        trajectories_per_world=3,
        world_size_m=60,
        train_profile="quick",
        experiment="reproduce-quick.toml",
        map_routes=60,
    ),
    # Under an hour on 2 CPU cores, with models that learn: 12 worlds × 4 recordings × 300 frames
    # (2 worlds for validation and 2 for test, 8 recordings each, held out by the split), the cpu training
    # profile, and 30 episodes per agent and scenario in worlds no recording was driven in.
    # The driver picks goals 2–6 m away, so recordings turn often: a robot that only follows long
    # smooth paths gives futures its observation already predicts, and then the latent, and the
    # candidates drawn from its prior, have nothing to vary (docs/reproducing.md).
    "cpu": Plan(
        worlds=12,
        steps=300,
        trajectories_per_world=4,
        world_size_m=120,
        train_profile="cpu",
        experiment="reproduce-cpu.toml",
        explore_params=(("goal_min", 2.0), ("goal_max", 6.0)),
    ),
    # The paper's training settings (30 epochs, batch 32) on a RECON-sized share of generated data,
    # and the closed-loop sweep with many more trials than the paper's 5 per cell. Hours on a GPU.
    "paper": Plan(
        worlds=20, steps=600, trajectories_per_world=5, world_size_m=200, train_profile="paper", experiment="paper.toml"
    ),
    # No training: the checkpoints shipped in hybridnav/pretrained (the cpu plan's) on recordings and worlds
    # no training run used, beside the classical rows, in under 10 minutes on 2 CPU cores. The data's world
    # seeds come from --seed + 1 and are checked against the shipped models' training worlds; the closed loop
    # runs the cpu plan's agents in 5 other worlds (910000+).
    "pretrained": Plan(
        worlds=2,
        steps=300,
        trajectories_per_world=3,
        world_size_m=120,
        train_profile=None,
        experiment="reproduce-cpu.toml",
        explore_params=(("goal_min", 2.0), ("goal_max", 6.0)),
        closed_loop=(
            ("experiment", "name", "reproduce-pretrained"),
            ("experiment", "seeds", 12),
            ("world", "world_seed", 910000),
        ),
        agents=(
            "ceiling: oracle map + A* + DWA",
            "DWA alone",
            "GBPM + A* + DWA",
            "LBPM+GBPM",
            "GNM",
            "GNM (topological map)",
            "ViKiNG",
            "NoMaD+GBPM",
        ),
    ),
}


# The weights everyone starts from (`pretrained export` ships them): the cpu plan's recipe and models on SHIP_WORLDS
# worlds, every model (ViNT and NoMaD too), epochs for that much data (the ship profile), and the cpu plan's
# closed loop. The size is the data curve's (docs/reproducing.md, "The learning curve in data").
PLANS["ship"] = replace(PLANS["cpu"], worlds=SHIP_WORLDS, train_profile="ship", extended=True)


def model_dir(out: Path, model: str, seed: int, first_seed: int) -> Path:
    """Where `reproduce` trains one model with one training seed: OUT/<model> for the plan's own seed (the
    checkpoints the closed loop runs), OUT/<model>-seed<S> for the further seeds of --train-seeds."""
    return out / (model if seed == first_seed else f"{model}-seed{seed}")


def experiment_with_checkpoints(
    name: str,
    out: Path,
    terrain: str,
    seeds: list[int] | None = None,
    extended: bool = False,
    plan: Plan | None = None,
) -> dict[str, Any]:
    """The plan's experiment with every learned model pointed at the checkpoint trained under `out`, on the
    terrain the data was recorded on. With several training seeds a local model gets their checkpoints as a
    pool (episode j runs seed j mod N), so the closed loop's intervals cover retraining too. `extended` adds
    the agents of EXTENDED_AGENTS. A plan without training points them at the shipped `pretrained:<model>`
    instead, and its `closed_loop` settings and `agents` apply."""
    seeds = seeds or [0]
    configs = Path(str(files("hybridnav.eval") / "configs"))  # a folder: the package installs as files
    doc = load_toml(configs / name)
    if extended:
        doc["agents"] = [*doc["agents"], *load_toml(configs / EXTENDED_AGENTS)["agents"]]
    doc.setdefault("world", {})["terrain"] = terrain
    shipped = plan is not None and plan.train_profile is None
    if plan is not None:
        for section, key, value in plan.closed_loop:
            doc.setdefault(section, {})[key] = value
        if plan.agents:
            doc["agents"] = [a for a in doc["agents"] if a["name"] in plan.agents]
    local_models = (*LOCAL_MODELS, *EXTENDED_MODELS)
    for agent in doc["agents"]:
        for key in ("local_model", "global_model"):
            table = agent.get(key)
            if isinstance(table, str):
                table = {"name": table}
            if not isinstance(table, dict) or table.get("name") not in (*local_models, "gbpm"):
                continue
            model = table["name"]
            if shipped:
                dirs = [f"{PREFIX}{model}"]
            else:
                dirs = [
                    str(model_dir(out, model, s, seeds[0])) for s in (seeds if model in local_models else seeds[:1])
                ]
            agent[key] = {**table, "checkpoint": dirs[0] if len(dirs) == 1 else dirs}
    return doc


def held_out_seed(seed: int, worlds: int) -> int:
    """The data seed of a plan without training: --seed + 1, refused if its worlds are any the shipped models
    trained, validated or were tested on (manifest.json's world seeds), so Table I is on unseen worlds."""
    from hybridnav.data.generate import world_seed

    used = {w for e in manifest()["checkpoints"].values() for side in e["data"]["world_seeds"].values() for w in side}
    mine = {world_seed(seed + 1, i) for i in range(worlds)}
    if mine & used:
        raise HybridnavError(
            f"--seed {seed}: the plan's worlds ({min(mine)}–{max(mine)}) include ones the shipped models were trained "
            f"or chosen on; pick another --seed"
        )
    return seed + 1
