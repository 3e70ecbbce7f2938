"""`hybridnav reproduce --out DIR [--quick]`: the paper's pipeline end to end, resumable.

It runs the same sub-commands a user would (data generate, train ×4, eval offline, eval run,
eval report), printing each, so any step can be rerun or changed by hand. Every step resumes:
running the command again after an interruption continues where it stopped.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import dataclass
from importlib.resources import files
from pathlib import Path
from typing import Any

from hybridnav.config import load_toml

LOCAL_MODELS = ("viking", "gnm", "lbpm")


@dataclass(frozen=True)
class Plan:
    """Sizes of one reproduction: the dataset, the training profile and the closed-loop experiment."""

    worlds: int
    steps: int
    trajectories_per_world: int
    world_size_m: float
    train_profile: str  # in hybridnav/train/profiles.py
    experiment: str  # file in eval/configs


PLANS = {
    # Minutes on 2 CPU cores: checks that every stage works, not a result to report. Twelve
    # recordings, so the 20% test split holds more than one and the intervals do not collapse.
    "quick": Plan(worlds=4, steps=120, trajectories_per_world=3, world_size_m=60, train_profile="small",
                  experiment="reproduce-quick.toml"),
    # The paper's training settings (30 epochs, batch 32) on a RECON-sized share of generated data,
    # and the closed-loop sweep with many more trials than the paper's 5 per cell. Hours on a GPU.
    "paper": Plan(worlds=20, steps=600, trajectories_per_world=5, world_size_m=200, train_profile="paper",
                  experiment="paper.toml"),
}


def _run(parser: argparse.ArgumentParser, argv: list[str]) -> None:
    """Run one sub-command in this process; its HybridnavError propagates as reproduce's error."""
    print(f"\n$ hybridnav {' '.join(argv)}", flush=True)
    args = parser.parse_args(argv)
    args.func(args)


def experiment_with_checkpoints(name: str, out: Path) -> dict[str, Any]:
    """The plan's experiment with every learned model pointed at the checkpoint trained under `out`."""
    doc = load_toml(files("hybridnav.eval") / "configs" / name)
    for agent in doc["agents"]:
        for key in ("local_model", "global_model"):
            table = agent.get(key)
            if isinstance(table, str):
                table = {"name": table}
            if isinstance(table, dict) and table.get("name") in (*LOCAL_MODELS, "gbpm"):
                agent[key] = {**table, "checkpoint": str(out / table["name"])}
    return doc


def run(args: argparse.Namespace) -> int:
    from hybridnav.cli.eval import sweep_line
    from hybridnav.eval.experiment import parse_experiment
    from hybridnav.eval.report import write_report
    from hybridnav.eval.sweep import run_sweep

    plan = PLANS["quick" if args.quick else "paper"]
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    data = out / "data"
    _run(args.parser, ["data", "generate", "--out", str(data), "--worlds", str(plan.worlds), "--steps", str(plan.steps),
          "--seed", str(args.seed), "--trajectories-per-world", str(plan.trajectories_per_world),
          "--world-param", f"size_m={plan.world_size_m}"])
    for model in (*LOCAL_MODELS, "gbpm"):
        _run(args.parser, ["train", model, "--data", str(data), "--out", str(out / model), "--seed", str(args.seed),
              "--device", args.device, "--profile", plan.train_profile])
    _run(args.parser, ["eval", "offline", "--data", str(data), "--out", str(out / "table1"), "--seed", str(args.seed),
          "--device", args.device, "--models", *[f"{m}={out / m}" for m in LOCAL_MODELS]])
    label = out / plan.experiment
    experiment = parse_experiment(experiment_with_checkpoints(plan.experiment, out), label)
    print(f"\n$ hybridnav eval run {label} --out {out / 'closed-loop'} --workers {args.workers}", flush=True)
    summary = run_sweep(experiment, out / "closed-loop", args.executor, args.workers, args.record)
    print(sweep_line(summary))
    report = write_report(out / "closed-loop", out / "report")
    (out / "reproduce.json").write_text(json.dumps(
        {"plan": "quick" if args.quick else "paper", "seed": args.seed, "plan_sizes": plan.__dict__,
         "table1": str(out / "table1" / "table1.md"), "report": str(report),
         "closed_loop": {k: v for k, v in summary.items() if k != "failures"},
         "elapsed_s_this_run": time.perf_counter() - start}, indent=2), encoding="utf-8")
    print(f"\nTable I: {out / 'table1' / 'table1.md'}\nTables II and III, ablations, plots: {report}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("reproduce", help="data → train LBPM, GNM, ViKiNG, GBPM → Table I → Tables II/III → report")
    p.add_argument("--out", required=True, help="output directory (rerun the same command to resume)")
    p.add_argument("--quick", action="store_true", help="minutes on 2 CPU cores (tiny data and models)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=2, help="closed-loop worker processes (0: in this process)")
    p.add_argument("--executor", choices=["local", "ray"], default="local")
    p.add_argument("--device", default="auto", help="training/inference device: auto, cpu or cuda")
    p.add_argument("--record", action="store_true", help="write a rerun .rrd per closed-loop episode")
    p.set_defaults(func=run)
