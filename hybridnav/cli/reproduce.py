"""`hybridnav reproduce --plan {quick,cpu,paper} --out DIR`: the paper's pipeline end to end, resumable.

It runs the same sub-commands a user would (data generate, train ×4, eval offline, eval run,
eval report), printing each, so any step can be rerun or changed by hand. Every step resumes:
running the command again after an interruption continues where it stopped. Each stage's wall
time goes into DIR/reproduce.json as it finishes, summed over the runs that worked on it.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from importlib.resources import files
from pathlib import Path
from typing import Any

from hybridnav.cli.params import count, count_or_zero
from hybridnav.config import dump_toml, load_toml
from hybridnav.errors import HybridnavError
from hybridnav.io import atomic_write, read_json, write_json
from hybridnav.outputs import check_output_dir
from hybridnav.pretrained import PREFIX, manifest
from hybridnav.source_identity import checkout_commit

LOCAL_MODELS = ("viking", "gnm", "lbpm")
# GBPM is scored against the truth of these worlds (`hybridnav eval map`): no plan trains on them.
MAP_SCORE_WORLD_SEED, MAP_SCORE_WORLDS = 970000, 5
# `--extended`: the newer baselines, trained and scored the same way, with their agents in the closed loop.
EXTENDED_MODELS = ("vint", "nomad")
EXTENDED_AGENTS = "reproduce-extended-agents.toml"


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
            "ViKiNG",
            "NoMaD+GBPM",
        ),
    ),
}


def _run(parser: argparse.ArgumentParser, argv: list[str]) -> None:
    """Run one sub-command in this process; its HybridnavError propagates as reproduce's error."""
    print(f"\n$ hybridnav {' '.join(argv)}", flush=True)
    args = parser.parse_args(argv)
    args.func(args)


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
    configs = files("hybridnav.eval") / "configs"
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


class StageLog:
    """reproduce.json: the plan, and each stage's wall time and commit, saved after every stage."""

    def __init__(self, out: Path, plan_name: str, plan: Plan, seed: int, terrain: str) -> None:
        self.path = out / "reproduce.json"
        fix = f"delete it to run the plan from its start, or give another --out than {out}"
        previous = read_json(self.path, fix) if self.path.is_file() else {}
        same = previous.get("plan") == plan_name and previous.get("seed") == seed and previous.get("terrain") == terrain
        self.doc: dict[str, Any] = {
            "plan": plan_name,
            "seed": seed,
            "terrain": terrain,
            "plan_sizes": asdict(plan),
            "stages": previous.get("stages", {}) if same else {},
        }

    def run(self, stage: str, work: Callable[[], Any]) -> Any:
        start = time.perf_counter()
        result = work()
        entry = self.doc["stages"].setdefault(stage, {"wall_s": 0.0, "runs": 0})
        entry["wall_s"] = round(entry["wall_s"] + time.perf_counter() - start, 1)
        entry["runs"] += 1
        entry["done"] = True
        commits, commit = entry.setdefault("commits", []), checkout_commit()  # a resumed stage may end on newer code
        if commit not in commits:
            commits.append(commit)
        self.save()
        return result

    def done(self, stage: str) -> bool:
        """Whether an earlier run finished `stage` (for stages that are not resumable inside)."""
        return bool(self.doc["stages"].get(stage, {}).get("done"))

    def save(self, **extra: Any) -> None:
        self.doc.update(extra)
        self.doc["total_wall_s"] = round(sum(s["wall_s"] for s in self.doc["stages"].values()), 1)
        write_json(self.path, self.doc, sort_keys=False)


def _generate(data: Path, plan: Plan, seed: int, terrain: str) -> list[str]:
    return [
        "data",
        "generate",
        "--out",
        str(data),
        "--worlds",
        str(plan.worlds),
        "--steps",
        str(plan.steps),
        "--seed",
        str(seed),
        "--trajectories-per-world",
        str(plan.trajectories_per_world),
        "--world-param",
        f"size_m={plan.world_size_m}",
        "--world-param",
        f'terrain="{terrain}"',
        *[a for key, value in plan.explore_params for a in ("--explore-param", f"{key}={value}")],
    ]


def _routes(data: Path, plan: Plan) -> list[str]:
    return [
        *("data", "routes", "--data", str(data), "--routes", str(plan.map_routes)),
        *("--extra-worlds", str(plan.map_extra_worlds)),
    ]


def _map_quality(out: Path, plan: Plan, terrain: str, checkpoint: str) -> list[str]:
    return [
        *("eval", "map", "--models", f"gbpm={checkpoint}", "--out", str(out / "map")),
        *("--world-seed", str(MAP_SCORE_WORLD_SEED), "--worlds", str(MAP_SCORE_WORLDS)),
        *("--size-m", str(plan.world_size_m), "--terrain", terrain),
    ]


def _append_map_section(report: Path, map_quality: Path) -> None:
    """Table I and the closed loop's report get the map GBPM made, scored against the truth, so a reader sees
    whether the GBPM rows had a map worth the name."""
    if not (report.is_file() and map_quality.is_file()):
        return
    section = map_quality.read_text(encoding="utf-8").replace("# Global maps against the truth", "## The learned map")
    text = report.read_text(encoding="utf-8")
    report.write_text(text.rstrip() + f"\n\n{section}\nFrom {map_quality}.\n", encoding="utf-8")


def _train_all(args: argparse.Namespace, plan: Plan, out: Path, log: StageLog, models: tuple[str, ...]) -> None:
    """Every local model once per training seed, GBPM once: Table I scores local models, and the global map
    is not the comparison."""
    seeds = [args.seed + k for k in range(args.train_seeds)]
    for seed in seeds:
        for model in (*models, "gbpm") if seed == args.seed else models:
            train = [
                "train",
                model,
                "--data",
                str(out / "data"),
                "--out",
                str(model_dir(out, model, seed, args.seed)),
                "--seed",
                str(seed),
                "--device",
                args.device,
                "--profile",
                str(plan.train_profile),
            ]
            stage = f"train {model}" + ("" if seed == args.seed else f" seed {seed}")
            log.run(stage, lambda train=train: _run(args.parser, train))


def run(args: argparse.Namespace) -> int:
    from hybridnav.cli.eval import failed_line, sweep_line
    from hybridnav.device import resolve_device
    from hybridnav.eval.closed_loop.experiment import parse_experiment
    from hybridnav.eval.closed_loop.sweep import run_sweep
    from hybridnav.eval.report import write_report

    if args.quick and args.plan not in (None, "quick"):
        raise HybridnavError(f"--quick and --plan {args.plan} disagree; give one of them")
    plan_name = "quick" if args.quick else args.plan or "paper"
    plan = PLANS[plan_name]
    shipped = plan.train_profile is None
    if shipped and args.train_seeds != 1:
        raise HybridnavError(f"--plan {plan_name} trains nothing; drop --train-seeds")
    if shipped and not manifest()["checkpoints"]:
        raise HybridnavError(
            f"--plan {plan_name}: this install ships no checkpoints (hybridnav/pretrained/manifest.json); "
            "`hybridnav pretrained export --run DIR` makes them from a cpu-plan run"
        )
    if shipped:  # the newer baselines whenever they are shipped; their rows need no training here
        args.extended = all(m in manifest()["checkpoints"] for m in EXTENDED_MODELS)
    if args.seed < 0:
        raise HybridnavError(f"--seed {args.seed}: must be ≥ 0 (world seeds are seed*1000 + i); pick another --seed")
    data_seed = held_out_seed(args.seed, plan.worlds) if shipped else args.seed
    resolve_device(args.device)  # refused here, not after the data are generated
    out = check_output_dir(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    log = StageLog(out, plan_name, plan, args.seed, args.terrain)
    label = out / (plan.experiment.replace(".toml", "-extended.toml") if args.extended else plan.experiment)
    if shipped:
        label = out / f"reproduce-{plan_name}.toml"
    seeds = [args.seed + k for k in range(args.train_seeds)]
    doc = experiment_with_checkpoints(plan.experiment, out, args.terrain, seeds, args.extended, plan)
    local_models = (*LOCAL_MODELS, *EXTENDED_MODELS) if args.extended else LOCAL_MODELS
    extra = " (extended)" if args.extended and not shipped else ""  # timed apart: the plan's own time stays known
    table_dir = out / ("table1-extended" if extra else "table1")
    experiment = parse_experiment(doc, label)
    # The file actually run, checkpoints filled in, so `hybridnav eval run` on it redoes the closed loop.
    atomic_write(label, lambda tmp: tmp.write_text(dump_toml(doc), encoding="utf-8"))
    data = out / "data"
    log.run("data", lambda: _run(args.parser, _generate(data, plan, data_seed, args.terrain)))
    if not shipped:
        log.run("map routes", lambda: _run(args.parser, _routes(data, plan)))
        _train_all(args, plan, out, log, local_models)
    gbpm = f"{PREFIX}gbpm" if shipped else str(model_dir(out, "gbpm", args.seed, args.seed))
    if not log.done("map quality"):
        log.run("map quality", lambda: _run(args.parser, _map_quality(out, plan, args.terrain, gbpm)))
    table1 = ("table1" if len(seeds) == 1 else f"table1 ({len(seeds)} training seeds)") + extra
    if log.done(table1):
        print(f"\nTable I: kept from an earlier run ({table_dir / 'table1.md'})", flush=True)
    else:
        checkpoints = (
            [f"{m}={PREFIX}{m}" for m in local_models]
            if shipped
            else [f"{m}={model_dir(out, m, seed, args.seed)}" for m in local_models for seed in seeds]
        )
        offline = [
            *("eval", "offline", "--data", str(data), "--out", str(table_dir), "--seed", str(args.seed)),
            *("--device", args.device, *(["--every-recording"] if shipped else []), "--models", *checkpoints),
        ]
        log.run(table1, lambda: _run(args.parser, offline))
        _append_map_section(table_dir / "table1.md", out / "map" / "map_quality.md")
    print(f"\n$ hybridnav eval run {label} --out {out / 'closed-loop'} --workers {args.workers}", flush=True)
    summary = log.run(
        "closed loop" + extra,
        lambda: run_sweep(experiment, out / "closed-loop", args.executor, args.workers, args.record),
    )
    print(sweep_line(summary))
    report = log.run("report" + extra, lambda: write_report(out / "closed-loop", out / "report"))
    _append_map_section(Path(report), out / "map" / "map_quality.md")
    log.save(
        table1=str(table_dir / "table1.md"),
        map_quality=str(out / "map" / "map_quality.md"),
        report=str(report),
        closed_loop={k: v for k, v in summary.items() if k != "failures"},
    )
    print(
        f"\nTable I: {table_dir / 'table1.md'}\nGBPM against the truth: {out / 'map' / 'map_quality.md'}\n"
        f"Tables II and III, ablations, plots: {report}\nstage times: {log.path}"
    )
    failed = failed_line(summary, f"`hybridnav eval run {label} --out {out / 'closed-loop'} --retry-failed`")
    if failed:  # the tables are written, but a crashed episode is not a result
        print(failed)
        return 1
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("reproduce", help="data → train LBPM, GNM, ViKiNG, GBPM → Table I → Tables II/III → report")
    p.add_argument("--out", required=True, help="output directory (rerun the same command to resume)")
    p.add_argument(
        "--plan",
        choices=sorted(PLANS),
        default=None,
        help="pretrained: minutes, no training, the shipped weights on unseen worlds; quick: minutes, checks every "
        "stage runs; cpu: under an hour on 2 CPU cores, models that learn; paper: the paper's settings, for a GPU "
        "(default)",
    )
    p.add_argument("--quick", action="store_true", help="same as --plan quick")
    p.add_argument(
        "--extended",
        action="store_true",
        help="also train ViNT and NoMaD and add their agents to the closed loop (outside the cpu plan's hour; "
        "on an existing OUT it reuses every finished stage)",
    )
    p.add_argument(
        "--seed", type=int, default=0, help="seed of the data, the split's samples and the first training run"
    )
    p.add_argument(
        "--train-seeds",
        type=count,
        default=1,
        metavar="N",
        help="train every local model N times, with seeds SEED..SEED+N-1: Table I gives each seed's row and their "
        "mean with an interval across seeds, and the closed loop pools the seeds (episode j runs seed j mod N)",
    )
    p.add_argument(
        "--terrain",
        choices=["rough", "flat"],
        default="rough",
        help="world terrain for the data and the closed loop (flat: the world every earlier figure used)",
    )
    p.add_argument("--workers", type=count_or_zero, default=2, help="closed-loop worker processes (0: in this process)")
    p.add_argument("--executor", choices=["local", "ray"], default="local")
    p.add_argument("--device", default="auto", help="training/inference device: auto, cpu or cuda")
    p.add_argument("--record", action="store_true", help="write a rerun .rrd per closed-loop episode")
    p.set_defaults(func=run)
