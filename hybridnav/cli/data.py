"""`hybridnav data generate`, `data routes`, `data inspect` and `data import-bag`."""

from __future__ import annotations

import argparse

from hybridnav.cli.params import count, count_or_zero, key_value, positive
from hybridnav.data.bags.topics import topic_keys
from hybridnav.errors import HybridnavError


def run_generate(args: argparse.Namespace) -> int:
    from hybridnav.data.make_dataset import generate_dataset

    generate_dataset(
        args.out,
        args.worlds,
        args.steps,
        args.seed,
        args.trajectories_per_world,
        args.world,
        dict(args.world_param or []),
        dict(args.explore_param or []),
        args.workers,
    )
    return 0


def run_routes(args: argparse.Namespace) -> int:
    from hybridnav.data.make_dataset import generate_map_routes

    generate_map_routes(args.data, args.routes, args.extra_worlds, args.goal_min, args.goal_max)
    return 0


def run_inspect(args: argparse.Namespace) -> int:
    from hybridnav.data.summary import summarize

    summary = summarize(args.path, args.image_width, args.image_height)
    print("\n".join(summary.lines()))
    if summary.trajectories == 0:
        raise HybridnavError(f"{args.path}: no usable trajectories; see the problems above")
    return 0


def run_import_bag(args: argparse.Namespace) -> int:
    if args.keys:
        from hybridnav.data.bags.topics import TopicsFile
        from hybridnav.eval.closed_loop.schema_doc import attribute_docs, key_table
        from hybridnav.schema import schema_of

        print("\n".join(key_table(schema_of(TopicsFile), attribute_docs(TopicsFile))))
        return 0
    if not args.bags or args.topics is None or args.out is None:
        raise HybridnavError("import-bag needs BAG..., --topics FILE.toml and --out DIR (see --help)")
    from hybridnav.data.bags.importer import import_bag_files

    import_bag_files(args.bags, args.topics, args.out)
    return 0


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("data", help="generate, inspect and import datasets")
    verbs = p.add_subparsers(dest="verb", required=True)
    g = verbs.add_parser("generate", help="explore worlds and write RECON-format trajectories (resumable)")
    g.add_argument("--out", required=True, help="output directory (rerun the same command to resume)")
    g.add_argument("--worlds", type=count, required=True, help="number of worlds (world seeds seed*1000 + i)")
    g.add_argument("--steps", type=count, required=True, help="frames per trajectory, recorded at 4 Hz")
    g.add_argument("--seed", type=count_or_zero, default=0, help="≥ 0; world seeds are seed*1000 + i")
    g.add_argument("--trajectories-per-world", type=count, default=1)
    g.add_argument("--world", default="mujoco-outdoor", help="world registry name")
    g.add_argument(
        "--world-param",
        type=key_value,
        action="append",
        metavar="KEY=VALUE",
        help="world constructor parameter, repeatable (e.g. size_m=60)",
    )
    g.add_argument(
        "--explore-param",
        type=key_value,
        action="append",
        metavar="KEY=VALUE",
        help="exploration driver setting, repeatable (e.g. goal_max=10; see hybridnav/data/explore.py)",
    )
    g.add_argument(
        "--workers",
        type=count,
        default=1,
        help="worlds recorded at a time, each in its own process (the recordings are the same for any number)",
    )
    g.set_defaults(func=run_generate)
    r = verbs.add_parser(
        "routes",
        help="camera-free routes for GBPM's coverage labels, in every world of a generated directory (resumable)",
        description="Drive hundreds of routes per world on poses alone (no camera, no physics), with the "
        "exploration driver's planner, and cache each world's overhead map: the dense coverage GBPM learns "
        "from (docs/gbpm.md). --extra-worlds adds worlds with routes but no camera recording; they train GBPM only.",
    )
    r.add_argument("--data", required=True, help="directory written by `hybridnav data generate`")
    r.add_argument("--routes", type=count, default=300, help="routes per world (default 300)")
    r.add_argument("--extra-worlds", type=count_or_zero, default=0, help="worlds with routes only (default 0)")
    r.add_argument("--goal-min", type=positive, default=8.0, help="shortest route goal distance, m (default 8)")
    r.add_argument("--goal-max", type=positive, default=35.0, help="longest route goal distance, m (default 35)")
    r.set_defaults(func=run_routes)
    i = verbs.add_parser("inspect", help="summary of a dataset, with its validation problems")
    i.add_argument("path", help="generated directory, RECON .hdf5 file/directory, or visualnav directory")
    i.add_argument("--image-width", type=count, default=128)
    i.add_argument("--image-height", type=count, default=96)
    i.set_defaults(func=run_inspect)
    b = verbs.add_parser(
        "import-bag",
        help="convert ROS 1 / ROS 2 bags into RECON-format .hdf5 files",
        description="Resample each bag's camera, odometry and GNSS (and optionally IMU and cmd_vel) to rate_hz, "
        "undistort the camera, cut the recording at dropped frames, odometry gaps and bad GNSS fixes, and write "
        "RECON files that `data inspect`, the trainers and `eval offline` read.",
        epilog=f"topics file keys: {', '.join(topic_keys())}. Required: camera, camera_info, odometry, gnss. "
        "Their types, defaults, ranges and meanings: `hybridnav data import-bag --keys` (or docs/data.md).",
    )
    b.add_argument("bags", nargs="*", metavar="BAG", help="ROS 1 .bag file or ROS 2 bag folder (sqlite3 or MCAP)")
    b.add_argument("--topics", help="TOML file naming the bag's topics (keys below)")
    b.add_argument("--out", help="output directory for the .hdf5 files")
    b.add_argument("--keys", action="store_true", help="print the topics file's key reference (Markdown) and exit")
    b.set_defaults(func=run_import_bag)
