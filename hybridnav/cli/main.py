"""Entry point: dispatch to sub-command modules and turn user errors into one line."""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from hybridnav.errors import HybridnavError

# Each module defines register(subparsers) and sets a `func(args) -> int | None` default.
COMMAND_MODULES = ["plugins", "world", "data", "train", "gbpm", "bench", "eval", "reproduce"]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="hybridnav", description="Dual-BEV Nav comparison framework")
    sub = parser.add_subparsers(dest="command", required=True)
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(f"hybridnav.cli.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"hybridnav.cli.{name}":
                continue  # sub-command not built yet in this tree
            raise
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except HybridnavError as exc:
        print(f"hybridnav: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("hybridnav: interrupted; run the same command again to resume", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
