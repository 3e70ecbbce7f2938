"""`hybridnav plugins`: every component kind with its registered names."""

from __future__ import annotations

import argparse

from hybridnav.registry import KINDS, names


def run(args: argparse.Namespace) -> int:
    for kind in KINDS:
        print(f"{kind:15s} {', '.join(names(kind)) or '(none)'}")
    return 0


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("plugins", help="list registered components by kind")
    p.set_defaults(func=run)
