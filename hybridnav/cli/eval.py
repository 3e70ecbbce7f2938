"""`hybridnav eval {offline,run,map,validate,report,keys}`: Table I, closed-loop sweeps, maps against the truth,
reports, the file reference.

The verbs only parse arguments; each is one call into the harness's Python API in hybridnav.eval (table_one,
sweep_command around run_sweep, validate_experiment, run_map_eval, write_report, experiment_reference);
hybridnav.reproduce calls the same functions for its stages.
"""

from __future__ import annotations

import argparse

from hybridnav.cli.params import count_or_zero, finite, key_value
from hybridnav.eval.closed_loop import EXECUTORS
from hybridnav.outputs import check_output_dir


def run_offline(args: argparse.Namespace) -> int:
    from hybridnav.eval.offline.temporal_distance import table_one

    table_one(args.data, args.models, args.out, args.dataset, args.device, args.seed, args.every_recording)
    return 0


def run_sweep(args: argparse.Namespace) -> int:
    from hybridnav.eval.closed_loop.sweep import sweep_command

    return sweep_command(
        args.config,
        args.out,
        args.executor,
        args.workers,
        args.record,
        args.ray_address,
        args.retry_failed,
        args.restart,
    )


def run_validate(args: argparse.Namespace) -> int:
    from hybridnav.eval.closed_loop.sweep import validate_experiment

    print("\n".join(validate_experiment(args.config)))
    return 0


def run_map(args: argparse.Namespace) -> int:
    from hybridnav.eval.offline.map_eval import run_map_eval

    params = {"size_m": args.size_m, "terrain": args.terrain, **dict(args.world_param or [])}
    run_map_eval(
        args.models,
        args.out,
        args.world_seed,
        args.worlds,
        args.world,
        params,
        args.pairs,
        args.cost_weight,
        args.p_lethal,
        args.seed,
    )
    return 0


def run_report(args: argparse.Namespace) -> int:
    from hybridnav.eval.report import write_report

    check_output_dir(args.out)
    print(f"report written to {write_report(args.dir, args.out)}")
    return 0


def run_keys(args: argparse.Namespace) -> int:
    from hybridnav.eval.closed_loop.schema_doc import experiment_reference, plugin_reference

    print(plugin_reference() if args.plugins else experiment_reference(), end="")
    return 0


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("eval", help="offline metrics (Table I), closed-loop sweeps, reports")
    verbs = p.add_subparsers(dest="eval_command", required=True)

    o = verbs.add_parser("offline", help="Table I: far/close and distance accuracy of local models on the test split")
    o.add_argument("--data", required=True, help="dataset directory (generated, RECON .hdf5 or visualnav)")
    o.add_argument(
        "--models",
        required=True,
        nargs="+",
        metavar="NAME=CKPT_DIR",
        help="checkpoints to score, e.g. gnm=runs/gnm viking=runs/viking lbpm=runs/lbpm; a label given several "
        "times names one checkpoint per training seed (a row per seed, and their mean with an interval)",
    )
    o.add_argument("--out", required=True, help="directory for table1.md, table1.csv and table1.json")
    o.add_argument(
        "--dataset",
        choices=["recon-hdf5", "generated", "visualnav"],
        default=None,
        help="dataset format (default: detected)",
    )
    o.add_argument("--device", default="auto", help="auto (CUDA when available), cpu or cuda")
    o.add_argument("--seed", type=int, default=0, help="seed of the test samples and far/close pairs (default 0)")
    o.add_argument(
        "--every-recording",
        action="store_true",
        help="score every recording of --data, not its split's test side: for data no model trained on",
    )
    o.set_defaults(func=run_offline)

    r = verbs.add_parser("run", help="closed-loop sweep: agents × scenarios × seeds into a resumable store")
    r.add_argument("config", help="experiment TOML (keys: docs/experiments.md; example: eval/configs/quick.toml)")
    r.add_argument("--out", required=True, help="directory for the result store (rerun to resume)")
    r.add_argument("--executor", choices=EXECUTORS, default="local")
    r.add_argument(
        "--workers",
        type=count_or_zero,
        default=1,
        help="worker processes (local) or concurrent tasks (ray); 0 runs in this process",
    )
    r.add_argument("--ray-address", default=None, help="join this Ray cluster (default: $RAY_ADDRESS, else local)")
    r.add_argument("--record", action="store_true", help="write a rerun .rrd per episode under OUT/recordings")
    r.add_argument("--retry-failed", action="store_true", help="run failed episodes again")
    r.add_argument(
        "--restart",
        action="store_true",
        help="run again, replacing them, the stored episodes whose components' code (source or version) changed; "
        "episodes of unchanged components are kept (without it such a resume is refused)",
    )
    r.set_defaults(func=run_sweep)

    v = verbs.add_parser(
        "validate", help="check an experiment file and every checkpoint and file it names, running nothing"
    )
    v.add_argument("config", help="experiment TOML")
    v.set_defaults(func=run_validate)

    m = verbs.add_parser(
        "map",
        help="global maps (GBPM, plugins) scored against the truth of worlds no training used",
        description="AUROC of traversable vs untraversable cells, per hazard class, calibration, the map's spread, "
        "and A* routes on its cost scored on the truth, beside the ground-truth map and a constant (docs/gbpm.md).",
    )
    m.add_argument(
        "--models",
        nargs="+",
        default=[],
        metavar="LABEL=CKPT|NAME",
        help="GBPM checkpoints as LABEL=DIR (gbpm=pretrained:gbpm) or registered global models by name; "
        "ground-truth and a constant map are always scored",
    )
    m.add_argument("--out", required=True, help="directory for map_quality.md, map_quality.csv and pictures/")
    m.add_argument("--world-seed", type=int, default=970000, help="first world seed (default 970000)")
    m.add_argument("--worlds", type=count_or_zero, default=5, help="worlds, seeds from --world-seed on (default 5)")
    m.add_argument("--world", default="mujoco-outdoor", help="world registry name")
    m.add_argument("--size-m", type=finite, default=120.0, help="world side in metres (default 120, the plans')")
    m.add_argument("--terrain", choices=["rough", "flat"], default="rough")
    m.add_argument("--world-param", type=key_value, action="append", metavar="KEY=VALUE", help="more world settings")
    m.add_argument("--pairs", type=count_or_zero, default=50, help="route start/goal pairs per world (default 50)")
    m.add_argument("--cost-weight", type=finite, default=1.0, help="cost transform weight w (default 1)")
    m.add_argument("--p-lethal", type=finite, default=0.05, help="lethal below this probability (default 0.05)")
    m.add_argument("--seed", type=int, default=0, help="seed of the route pairs")
    m.set_defaults(func=run_map)

    rep = verbs.add_parser("report", help="Tables II/III, ablations and plots from a sweep's result store")
    rep.add_argument("dir", help="the --out directory of `hybridnav eval run`")
    rep.add_argument("--out", required=True, help="directory for report.md, CSV tables and PNG plots")
    rep.set_defaults(func=run_report)

    k = verbs.add_parser("keys", help="every key of an experiment file, as Markdown (docs/experiments.md)")
    k.add_argument(
        "--plugins",
        action="store_true",
        help="the parameters of the installed plugin components instead (docs/experiments.md has the built-ins)",
    )
    k.set_defaults(func=run_keys)
