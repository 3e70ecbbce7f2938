"""`hybridnav gbpm predict MAP.png --out DIR`: a trained GBPM over an overhead image of any size.

The georeference comes from --resolution/--x-min/--y-max or from a sidecar MAP.json (the format this command
writes). The work is hybridnav.eval.offline.gbpm_map.predict_overhead; this module only parses the flags.
"""

from __future__ import annotations

import argparse

from hybridnav.cli.params import count, count_or_zero, finite, positive
from hybridnav.eval.offline.gbpm_map import DEFAULT_CHECKPOINT


def run_predict(args: argparse.Namespace) -> int:
    from hybridnav.eval.offline.gbpm_map import predict_overhead

    predict_overhead(
        args.map,
        args.out,
        args.checkpoint,
        args.resolution,
        args.x_min,
        args.y_max,
        args.tile,
        args.overlap,
        args.batch_size,
        args.device,
        args.bf16,
    )
    return 0


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("gbpm", help="global BEV planning model: overhead map → traversability-hint probability")
    verbs = p.add_subparsers(dest="gbpm_command", required=True)
    pr = verbs.add_parser("predict", help="tiled GBPM inference over an overhead image, keeping its georeference")
    pr.add_argument("map", help="overhead image (PNG/JPEG); its grid comes from MAP.json or the flags below")
    pr.add_argument("--out", required=True, help="output directory for <map>_gbpm.{png,npy,json}")
    pr.add_argument(
        "--checkpoint",
        default=DEFAULT_CHECKPOINT,
        help=f"`hybridnav train gbpm` output directory (default {DEFAULT_CHECKPOINT})",
    )
    pr.add_argument("--resolution", type=positive, help="metres per pixel")
    pr.add_argument("--x-min", type=finite, help="world x (east, m) of the western edge")
    pr.add_argument("--y-max", type=finite, help="world y (north, m) of the northern edge")
    pr.add_argument("--tile", type=count, default=256, help="tile side in pixels (multiple of 2^depth)")
    pr.add_argument("--overlap", type=count_or_zero, default=64, help="overlap between tiles in pixels, blended")
    pr.add_argument("--batch-size", type=count, default=4, help="tiles per forward pass")
    pr.add_argument("--device", default="auto", help="auto, cpu or cuda")
    pr.add_argument(
        "--bf16",
        action="store_true",
        help="bf16 autocast + channels_last (faster on CPUs with AMX; refused on a CPU without bf16 instructions)",
    )
    pr.set_defaults(func=run_predict)
