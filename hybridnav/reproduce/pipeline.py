"""`reproduce(plan, out)`: data → training → map quality → Table I → closed loop → report, resumable.

Each stage calls the library function the matching command calls (generate_dataset, train_model, run_map_eval,
table_one, run_sweep, write_report) and first prints that command, so any stage can be rerun or changed by hand.
Every stage resumes: running again after an interruption continues where it stopped. Each stage's wall time goes
into OUT/reproduce.json as it finishes, summed over the runs that worked on it (hybridnav.reproduce.stage_log).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

from hybridnav.config import dump_toml
from hybridnav.errors import HybridnavError
from hybridnav.io import atomic_write
from hybridnav.outputs import check_output_dir
from hybridnav.pretrained import PREFIX, manifest
from hybridnav.reproduce.plans import (
    EXTENDED_MODELS,
    LOCAL_MODELS,
    MAP_SCORE_WORLD_SEED,
    MAP_SCORE_WORLDS,
    PLANS,
    Plan,
    experiment_with_checkpoints,
    held_out_seed,
    model_dir,
)
from hybridnav.reproduce.stage_log import StageLog


@dataclass(frozen=True)
class Step:
    """One stage's work, and the `hybridnav` command line that does the same work."""

    argv: list[str]
    work: Callable[[], Any]


def run_step(step: Step) -> Any:
    """Print the stage's command, then do its work in this process; its HybridnavError is reproduce's error."""
    print(f"\n$ hybridnav {' '.join(step.argv)}", flush=True)
    return step.work()


def _generate(data: Path, plan: Plan, seed: int, terrain: str, workers: int) -> Step:
    from hybridnav.data.make_dataset import generate_command, generate_dataset

    kwargs: dict[str, Any] = {
        "out": data,
        "worlds": plan.worlds,
        "steps": plan.steps,
        "seed": seed,
        "trajectories_per_world": plan.trajectories_per_world,
        "world_params": {"size_m": plan.world_size_m, "terrain": terrain},
        "explore_params": dict(plan.explore_params),
    }
    argv = ["data", "generate", *generate_command(**kwargs), "--workers", str(workers)]
    return Step(argv, lambda: generate_dataset(**kwargs, workers=workers))


def _routes(data: Path, plan: Plan) -> Step:
    from hybridnav.data.make_dataset import generate_map_routes

    argv = ["data", "routes", "--data", str(data), "--routes", str(plan.map_routes)]
    argv += ["--extra-worlds", str(plan.map_extra_worlds)]
    return Step(argv, lambda: generate_map_routes(data, plan.map_routes, plan.map_extra_worlds))


def _train(model: str, data: Path, out: Path, seed: int, device: str, profile: str) -> Step:
    from hybridnav.train.run import TrainSettings, train_model

    argv = ["train", model, "--data", str(data), "--out", str(out), "--seed", str(seed), "--device", device]
    settings = TrainSettings(profile=profile, seed=seed, device=device)
    return Step([*argv, "--profile", profile], lambda: train_model(model, data, out, settings))


def _map_quality(out: Path, plan: Plan, terrain: str, checkpoint: str) -> Step:
    from hybridnav.eval.offline.map_eval import run_map_eval

    models, params = [f"gbpm={checkpoint}"], {"size_m": float(plan.world_size_m), "terrain": terrain}
    argv = [
        *("eval", "map", "--models", *models, "--out", str(out / "map")),
        *("--world-seed", str(MAP_SCORE_WORLD_SEED), "--worlds", str(MAP_SCORE_WORLDS)),
        *("--size-m", str(plan.world_size_m), "--terrain", terrain),
    ]
    return Step(
        argv, lambda: run_map_eval(models, out / "map", MAP_SCORE_WORLD_SEED, MAP_SCORE_WORLDS, world_params=params)
    )


def _table_one(data: Path, out: Path, seed: int, device: str, every_recording: bool, models: list[str]) -> Step:
    from hybridnav.eval.offline.temporal_distance import table_one

    argv = [
        *("eval", "offline", "--data", str(data), "--out", str(out), "--seed", str(seed)),
        *("--device", device, *(["--every-recording"] if every_recording else []), "--models", *models),
    ]
    return Step(argv, lambda: table_one(data, models, out, None, device, seed, every_recording))


def _append_map_section(report: Path, map_quality: Path) -> None:
    """Table I and the closed loop's report get the map GBPM made, scored against the truth, so a reader sees
    whether the GBPM rows had a map worth the name."""
    if not (report.is_file() and map_quality.is_file()):
        return
    section = map_quality.read_text(encoding="utf-8").replace("# Global maps against the truth", "## The learned map")
    text = report.read_text(encoding="utf-8")
    report.write_text(text.rstrip() + f"\n\n{section}\nFrom {map_quality}.\n", encoding="utf-8")


def reproduce(
    plan_name: str,
    out: str | Path,
    seed: int = 0,
    train_seeds: int = 1,
    terrain: str = "rough",
    extended: bool = False,
    workers: int = 2,
    executor: str = "local",
    device: str = "auto",
    record: bool = False,
) -> int:
    """Run (or resume) plan `plan_name` of PLANS into `out`; returns 1 when closed-loop episodes crashed, else 0.
    `train_seeds` trains every local model that many times (seeds seed..seed+N-1); `extended` adds ViNT and
    NoMaD."""
    from hybridnav.device import resolve_device
    from hybridnav.eval.closed_loop.experiment import parse_experiment
    from hybridnav.eval.closed_loop.sweep import failed_line, run_sweep, sweep_line
    from hybridnav.eval.report import write_report

    plan = PLANS[plan_name]
    shipped = plan.train_profile is None
    if shipped and train_seeds != 1:
        raise HybridnavError(f"--plan {plan_name} trains nothing; drop --train-seeds")
    if shipped and not manifest()["checkpoints"]:
        raise HybridnavError(
            f"--plan {plan_name}: this install ships no checkpoints (hybridnav/pretrained/manifest.json); "
            "`hybridnav pretrained export --run DIR` makes them from a cpu-plan run"
        )
    if shipped:  # the newer baselines whenever they are shipped; their rows need no training here
        extended = all(m in manifest()["checkpoints"] for m in EXTENDED_MODELS)
    extended = extended or plan.extended
    if seed < 0:
        raise HybridnavError(f"--seed {seed}: must be ≥ 0 (world seeds are seed*1000 + i); pick another --seed")
    data_seed = held_out_seed(seed, plan.worlds) if shipped else seed
    resolve_device(device)  # refused here, not after the data are generated
    out = check_output_dir(out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    log = StageLog(out, plan_name, plan, seed, terrain)
    label = out / (plan.experiment.replace(".toml", "-extended.toml") if extended else plan.experiment)
    if shipped:
        label = out / f"reproduce-{plan_name}.toml"
    seeds = [seed + k for k in range(train_seeds)]
    doc = experiment_with_checkpoints(plan.experiment, out, terrain, seeds, extended, plan)
    local_models = (*LOCAL_MODELS, *EXTENDED_MODELS) if extended else LOCAL_MODELS
    extra = " (extended)" if extended and not shipped else ""  # timed apart: the plan's own time stays known
    table_dir = out / ("table1-extended" if extra else "table1")
    experiment = parse_experiment(doc, label)
    # The file actually run, checkpoints filled in, so `hybridnav eval run` on it redoes the closed loop.
    atomic_write(label, lambda tmp: tmp.write_text(dump_toml(doc), encoding="utf-8"))
    data = out / "data"
    log.run("data", lambda: run_step(_generate(data, plan, data_seed, terrain, max(1, workers))))
    if not shipped:
        log.run("map routes", lambda: run_step(_routes(data, plan)))
        # Every local model once per training seed, GBPM once: Table I scores local models, and the global map
        # is not the comparison.
        for s in seeds:
            for model in (*local_models, "gbpm") if s == seed else local_models:
                step = _train(model, data, model_dir(out, model, s, seed), s, device, str(plan.train_profile))
                log.run(f"train {model}" + ("" if s == seed else f" seed {s}"), partial(run_step, step))
    gbpm = f"{PREFIX}gbpm" if shipped else str(model_dir(out, "gbpm", seed, seed))
    if not log.done("map quality"):
        log.run("map quality", lambda: run_step(_map_quality(out, plan, terrain, gbpm)))
    table1 = ("table1" if len(seeds) == 1 else f"table1 ({len(seeds)} training seeds)") + extra
    if log.done(table1):
        print(f"\nTable I: kept from an earlier run ({table_dir / 'table1.md'})", flush=True)
    else:
        checkpoints = (
            [f"{m}={PREFIX}{m}" for m in local_models]
            if shipped
            else [f"{m}={model_dir(out, m, s, seed)}" for m in local_models for s in seeds]
        )
        log.run(table1, lambda: run_step(_table_one(data, table_dir, seed, device, shipped, checkpoints)))
        _append_map_section(table_dir / "table1.md", out / "map" / "map_quality.md")
    print(f"\n$ hybridnav eval run {label} --out {out / 'closed-loop'} --workers {workers}", flush=True)
    summary = log.run(
        "closed loop" + extra,
        lambda: run_sweep(experiment, out / "closed-loop", executor, workers, record),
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
