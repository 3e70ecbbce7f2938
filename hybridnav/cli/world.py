"""`hybridnav world render`: look at a generated world (front RGB, depth, overhead map, cost grid, hazards).

The work is hybridnav.eval.report.world_views.render_world; this module only parses the flags.
"""

from __future__ import annotations

import argparse

from hybridnav.cli.params import count, positive


def run(args: argparse.Namespace) -> int:
    from hybridnav.eval.report.world_views import render_world

    render_world(args.out, args.seed, args.size, args.resolution, args.width, args.height, args.terrain)
    return 0


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("world", help="simulated world tools")
    verbs = p.add_subparsers(dest="verb", required=True)
    r = verbs.add_parser("render", help="write front RGB, depth, overhead map, cost and hazard grids as PNG files")
    r.add_argument("--seed", type=int, default=0, help="world seed (also the episode seed of the view)")
    r.add_argument("--out", required=True, help="output directory")
    r.add_argument("--size", type=positive, default=200.0, help="world size in metres (default 200)")
    r.add_argument("--resolution", type=positive, default=0.25, help="overhead map resolution, m/px (default 0.25)")
    r.add_argument("--width", type=count, default=128, help="front image width (default 128)")
    r.add_argument("--height", type=count, default=96, help="front image height (default 96)")
    r.add_argument(
        "--terrain",
        choices=("flat", "rough"),
        default="rough",
        help="relief, ditches, deep mud, reeds and thickets with real sensors (rough, the default), or flat "
        "ground; rough also writes hazard_views.png, the camera facing each kind of hazard",
    )
    r.set_defaults(func=run)
