"""`hybridnav reproduce --plan {quick,cpu,paper,pretrained} --out DIR`: the paper's pipeline end to end, resumable.

The work is hybridnav.reproduce.pipeline.reproduce; this module only turns the flags into its arguments.
"""

from __future__ import annotations

import argparse

from hybridnav.cli.params import count, count_or_zero
from hybridnav.errors import HybridnavError
from hybridnav.reproduce.plans import PLANS


def run(args: argparse.Namespace) -> int:
    from hybridnav.reproduce.pipeline import reproduce

    if args.quick and args.plan not in (None, "quick"):
        raise HybridnavError(f"--quick and --plan {args.plan} disagree; give one of them")
    plan = "quick" if args.quick else args.plan or "paper"
    return reproduce(
        plan,
        args.out,
        args.seed,
        args.train_seeds,
        args.terrain,
        args.extended,
        args.workers,
        args.executor,
        args.device,
        args.record,
    )


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("reproduce", help="data → train LBPM, GNM, ViKiNG, GBPM → Table I → Tables II/III → report")
    p.add_argument("--out", required=True, help="output directory (rerun the same command to resume)")
    p.add_argument(
        "--plan",
        choices=sorted(PLANS),
        default=None,
        help="pretrained: minutes, no training, the shipped weights on unseen worlds; quick: minutes, checks every "
        "stage runs; cpu: under an hour on 2 CPU cores, models that learn; ship: the shipped weights' recipe, every "
        "model on 4x the cpu plan's worlds, hours on 2 CPU cores; paper: the paper's settings, for a GPU (default)",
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
    p.add_argument(
        "--workers",
        type=count_or_zero,
        default=2,
        help="worker processes for data generation and the closed loop (0: the closed loop in this process)",
    )
    p.add_argument("--executor", choices=["local", "ray"], default="local")
    p.add_argument("--device", default="auto", help="training/inference device: auto, cpu or cuda")
    p.add_argument("--record", action="store_true", help="write a rerun .rrd per closed-loop episode")
    p.set_defaults(func=run)
