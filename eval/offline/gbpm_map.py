"""GBPM over an overhead image of any size, written with the image's georeference beside it, so the probability
map can be fed to a cost map or a planner without guessing where it lies (`hybridnav gbpm predict`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hybridnav.errors import HybridnavError
from hybridnav.outputs import check_output_dir

DEFAULT_CHECKPOINT = "runs/gbpm"


def predict_overhead(
    image: str | Path,
    out: str | Path,
    checkpoint: str = DEFAULT_CHECKPOINT,
    resolution: float | None = None,
    x_min: float | None = None,
    y_max: float | None = None,
    tile: int = 256,
    overlap: int = 64,
    batch_size: int = 4,
    device: str = "auto",
    bf16: bool = False,
) -> Path:
    """`hybridnav gbpm predict`: GBPM's probability map of `image` as <stem>_gbpm.{png,npy,json} in `out`, on
    the image's grid (the flags, else its sidecar JSON); returns the PNG's path."""
    from hybridnav.data.raster_io import load_overhead, write_raster_png
    from hybridnav.models.gbpm import GBPMGlobalModel
    from hybridnav.pretrained import is_pretrained

    check_output_dir(out)
    overhead = load_overhead(Path(image), resolution, x_min, y_max)
    if not is_pretrained(checkpoint) and not Path(checkpoint).exists():
        raise HybridnavError(
            f"--checkpoint {checkpoint}: no such directory; train one with "
            f"`hybridnav train gbpm --data DIR --out {checkpoint}` or pass --checkpoint DIR"
        )
    model = GBPMGlobalModel(
        checkpoint=checkpoint,
        tile=tile,
        overlap=overlap,
        device=device,
        batch_size=batch_size,
        bf16=bf16,
    )
    prob = model.predict(overhead, progress_desc="gbpm tiles")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    stem = f"{Path(image).stem}_gbpm"
    np.save(out / f"{stem}.npy", np.asarray(prob.data, dtype=np.float32))
    write_raster_png(
        out / f"{stem}.png",
        prob.with_data(np.round(prob.data * 255.0).astype(np.uint8)),
        {
            "source": str(image),
            "checkpoint": str(checkpoint),
            "values": f"traversability-hint probability in [0, 1]; {stem}.npy holds it as float32, "
            "the PNG as round(255 p)",
        },
    )
    print(
        f"wrote {out / stem}.png, .npy and .json ({prob.shape[1]}x{prob.shape[0]} px at {prob.resolution} m/px, "
        f"mean probability {float(np.mean(prob.data)):.3f})"
    )
    return out / f"{stem}.png"
