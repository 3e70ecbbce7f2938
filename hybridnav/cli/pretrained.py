"""`hybridnav pretrained list|export|check`: the trained weights shipped inside the package.

`export` turns a finished cpu-plan run into the shipped set (hybridnav/pretrained/, built by
hybridnav.train.export) and scores it on the check set of hybridnav.eval.offline.shipped_check, which `check`
compares against.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def run_export(args: argparse.Namespace) -> int:
    from hybridnav.eval.offline.shipped_check import export_figures
    from hybridnav.pretrained import ROOT
    from hybridnav.train.export import export

    run = Path(args.run)
    doc = export(run, ROOT, fp16=not args.fp32, only=tuple(args.only or ()), check=lambda d: export_figures(run, d))
    total = sum(e["bytes"] for e in doc["checkpoints"].values())
    print(f"shipped {len(doc['checkpoints'])} checkpoints from {run} in {ROOT} ({total / 1e6:.1f} MB)")
    return run_list(args)


def run_check(args: argparse.Namespace) -> int:
    from hybridnav.eval.offline.shipped_check import check_shipped

    return check_shipped(args.figures)


def run_list(args: argparse.Namespace) -> int:
    from hybridnav.eval.offline.shipped_check import shipped_table

    print("\n".join(shipped_table()))
    return 0


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("pretrained", help="the trained checkpoints shipped with hybridnav: list, check, export")
    verbs = p.add_subparsers(dest="pretrained_command", required=True)
    verbs.add_parser("list", help="the shipped checkpoints, where each came from and its figures").set_defaults(
        func=run_list
    )
    c = verbs.add_parser("check", help="each shipped checkpoint's hash against the manifest, and that it loads")
    c.add_argument(
        "--figures",
        action="store_true",
        help="also regenerate the check set (about a minute) and compare far/close with the recorded interval",
    )
    c.set_defaults(func=run_check)
    e = verbs.add_parser(
        "export", help="replace the shipped set with a finished ship (or cpu) plan run's chosen checkpoints"
    )
    e.add_argument(
        "--run", required=True, help="the --out of `hybridnav reproduce --plan ship` (or `--plan cpu --extended`)"
    )
    e.add_argument("--fp32", action="store_true", help="store fp32 weights (default fp16: half the size)")
    e.add_argument(
        "--only",
        nargs="+",
        metavar="MODEL",
        help="replace only these shipped models (e.g. gbpm), keeping the others and their manifest entries",
    )
    e.set_defaults(func=run_export)
