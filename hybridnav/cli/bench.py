"""`hybridnav bench planners`: the global-planner benchmark (OMPL database, tables, route images)."""

from __future__ import annotations

import argparse
from pathlib import Path

from hybridnav.cli.params import count, finite, positive
from hybridnav.errors import HybridnavError
from hybridnav.eval.planner_benchmark import DEFAULT_PLANNERS
from hybridnav.outputs import check_output_dir


def _budgets(text: str) -> list[float]:
    """Comma-separated seconds; an empty entry ("1,,2") is refused rather than dropped, since it is a typo."""
    fix = f"--time-budgets: expected comma-separated seconds such as 0.25,0.5,1,2, got {text!r}"
    parts = [b.strip() for b in text.split(",")]
    if not all(parts):
        raise HybridnavError(f"{fix}: an entry is empty")
    try:
        return [float(b) for b in parts]
    except ValueError:
        raise HybridnavError(fix) from None


def run_planners(args: argparse.Namespace) -> int:
    from hybridnav.costmap import CostTransform  # numba and the planners: not for every command's start
    from hybridnav.eval.planner_benchmark.benchmark import BenchmarkConfig, run_benchmark

    check_output_dir(args.out)
    cfg = BenchmarkConfig(
        out=Path(args.out),
        worlds=args.worlds,
        pairs=args.pairs,
        time_budgets=_budgets(args.time_budgets),
        planners=[p.strip() for p in args.planners.split(",") if p.strip()],
        gbpm=args.gbpm,
        source=args.source,
        seed=args.seed,
        world_size_m=args.world_size,
        min_distance_m=args.min_distance,
        transform=CostTransform(weight=args.cost_weight, p_lethal=args.p_lethal),
    )
    summary = run_benchmark(cfg)
    print(summary.read_text(), end="")
    print(f"wrote {summary}, {summary.with_suffix('.csv')}, {cfg.out / 'results.db'} (Planner Arena) and route PNGs")
    return 0


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("bench", help="benchmarks (planners)")
    verbs = p.add_subparsers(dest="bench_command", required=True)
    b = verbs.add_parser(
        "planners",
        help="global planners on random start-goal pairs of generated worlds",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    b.add_argument("--worlds", type=count, default=2, help="number of worlds (seeds seed..seed+N-1)")
    b.add_argument("--pairs", type=count, default=5, help="start-goal pairs per world")
    b.add_argument("--out", required=True, help="output folder; an existing results.db there is resumed")
    b.add_argument(
        "--time-budgets",
        "--time-budget",
        default="1",
        help="seconds per plan, comma-separated for a sweep (each budget is its own experiment)",
    )
    b.add_argument("--planners", default=",".join(DEFAULT_PLANNERS), help="comma-separated global_planner names")
    b.add_argument("--gbpm", default=None, help="GBPM checkpoint dir: also plan on the GBPM map")
    b.add_argument(
        "--source",
        choices=["world", "synthetic"],
        default="world",
        help="MuJoCo outdoor worlds, or smooth random cost maps (fast)",
    )
    b.add_argument("--seed", type=int, default=0, help="first world seed")
    b.add_argument("--world-size", type=positive, default=200.0, help="world side length in metres")
    b.add_argument("--min-distance", type=positive, default=40.0, help="minimum start-goal distance (m)")
    b.add_argument("--cost-weight", type=finite, default=1.0, help="w in cost = 1 + w*(-log p)")
    b.add_argument("--p-lethal", type=finite, default=0.05, help="probabilities below this are lethal")
    b.set_defaults(func=run_planners)
