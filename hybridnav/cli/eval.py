"""`hybridnav eval {offline,run,report}`: each verb is registered by its module in eval/."""

from __future__ import annotations

import argparse
import importlib

# module in eval/ → it defines register(subparsers) for its verb
EVAL_VERBS = ["hybridnav.eval.offline", "hybridnav.eval.sweep", "hybridnav.eval.report"]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("eval", help="offline metrics (Table I), closed-loop sweeps, reports")
    verbs = p.add_subparsers(dest="eval_command", required=True)
    for name in EVAL_VERBS:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:
                continue  # verb not built yet in this tree
            raise
        module.register(verbs)
