"""`hybridnav gbpm predict MAP.png --out DIR`: a trained GBPM over an overhead image of any size.

The georeference comes from --resolution/--x-min/--y-max or from a sidecar MAP.json (the format
this command writes), and is written beside the result, so the probability map can be fed to a
cost map or a planner without guessing where it lies.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from hybridnav.cli.params import count, count_or_zero, finite, positive
from hybridnav.errors import HybridnavError
from hybridnav.outputs import check_output_dir
from hybridnav.types import RasterMap

DEFAULT_CHECKPOINT = "runs/gbpm"


def load_overhead(path: Path, resolution: float | None, x_min: float | None, y_max: float | None) -> RasterMap:
    """The image as RGB uint8 on its grid: explicit flags win, else the sidecar PATH.json."""
    from hybridnav.data.raster_io import read_grid_json, read_rgb

    if not path.is_file():
        raise HybridnavError(f"{path}: no such file; pass an overhead image (PNG/JPEG)")
    rgb = read_rgb(path)
    flags = (resolution, x_min, y_max)
    sidecar = path.with_suffix(".json")
    if all(v is not None for v in flags):
        if not resolution > 0:  # type: ignore[operator]
            raise HybridnavError(f"--resolution must be > 0 metres per pixel, got {resolution}")
        georef = read_grid_json(sidecar)[4] if sidecar.is_file() else None
        return RasterMap(rgb, float(resolution), float(x_min), float(y_max), georef)  # type: ignore[arg-type]
    if any(v is not None for v in flags):
        raise HybridnavError(
            f"--resolution, --x-min and --y-max go together; pass all three, or none to use {sidecar.name}"
        )
    if not sidecar.is_file():
        raise HybridnavError(
            f"{path}: no georeference; put {sidecar.name} beside it (resolution, x_min, y_max) "
            "or pass --resolution, --x-min and --y-max"
        )
    _, res, x0, y1, georef = read_grid_json(sidecar)
    return RasterMap(rgb, res, x0, y1, georef)


def run_predict(args: argparse.Namespace) -> int:
    from hybridnav.data.raster_io import write_raster_png
    from hybridnav.models.gbpm import GBPMGlobalModel
    from hybridnav.pretrained import is_pretrained

    check_output_dir(args.out)
    overhead = load_overhead(Path(args.map), args.resolution, args.x_min, args.y_max)
    if not is_pretrained(args.checkpoint) and not Path(args.checkpoint).exists():
        raise HybridnavError(
            f"--checkpoint {args.checkpoint}: no such directory; train one with "
            f"`hybridnav train gbpm --data DIR --out {args.checkpoint}` or pass --checkpoint DIR"
        )
    model = GBPMGlobalModel(
        checkpoint=args.checkpoint,
        tile=args.tile,
        overlap=args.overlap,
        device=args.device,
        batch_size=args.batch_size,
        bf16=args.bf16,
    )
    prob = model.predict(overhead, progress_desc="gbpm tiles")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    stem = f"{Path(args.map).stem}_gbpm"
    np.save(out / f"{stem}.npy", np.asarray(prob.data, dtype=np.float32))
    write_raster_png(
        out / f"{stem}.png",
        prob.with_data(np.round(prob.data * 255.0).astype(np.uint8)),
        {
            "source": str(args.map),
            "checkpoint": str(args.checkpoint),
            "values": f"traversability-hint probability in [0, 1]; {stem}.npy holds it as float32, "
            "the PNG as round(255 p)",
        },
    )
    print(
        f"wrote {out / stem}.png, .npy and .json ({prob.shape[1]}x{prob.shape[0]} px at {prob.resolution} m/px, "
        f"mean probability {float(np.mean(prob.data)):.3f})"
    )
    return 0


def register(sub: argparse._SubParsersAction) -> None:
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
