"""Entry point: the sub-command modules' parsers under one root, and user errors as one line.

All argparse code lives in this package; each module registers its verb with register(subparsers)
and sets a `func(args) -> int | None` default that turns the parsed flags into one library call.
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import NoReturn

from hybridnav.cli import bench, data, eval, gbpm, plugins, pretrained, replay, reproduce, train, world
from hybridnav.errors import HybridnavError
from hybridnav.gl import choose_gl_backend

COMMANDS = (plugins, world, data, train, gbpm, bench, eval, replay, reproduce, pretrained)


class Parser(argparse.ArgumentParser):
    """Argument errors as the one line every other input error is (subcommands inherit the class)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"hybridnav: error: {self.prog}: {message} (see `{self.prog} -h`)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="hybridnav", description="Dual-BEV Nav comparison framework")
    sub = parser.add_subparsers(dest="command", required=True)
    for module in COMMANDS:
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    choose_gl_backend()
    # OpenMP's default busy-waiting keeps idle threads spinning, which on a CPU shared with other work made a
    # training batch many times slower (docs/speed.md, "Costs the code is built around"). Set before any command imports
    # torch; a user's value wins.
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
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
