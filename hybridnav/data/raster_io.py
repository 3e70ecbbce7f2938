"""Georeferenced rasters on disk: a PNG plus a JSON sidecar that places its pixels in the world.

The overhead map (`world render`), the GBPM's training cache and its predictions all use it, so any
of them can be read back by another command without grid flags.
"""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from hybridnav.errors import HybridnavError, where
from hybridnav.io import atomic_write, read_json
from hybridnav.types import GeoReference, RasterMap


def raster_meta(raster: RasterMap) -> dict[str, Any]:
    """A RasterMap's grid as JSON: what another tool needs to place its pixels in the world."""
    georef = None if raster.georef is None else {"lat0": raster.georef.lat0, "lon0": raster.georef.lon0}
    return {
        "resolution": raster.resolution,
        "x_min": raster.x_min,
        "y_max": raster.y_max,
        "height": raster.shape[0],
        "width": raster.shape[1],
        "georef": georef,
    }


def read_grid_json(path: Path) -> tuple[dict[str, Any], float, float, float, GeoReference | None]:
    """(whole JSON, resolution, x_min, y_max, georef) of a grid sidecar, every key checked."""
    meta = read_json(path, "fix or delete it (a JSON object with resolution, x_min, y_max)")
    values = []
    for key in ("resolution", "x_min", "y_max"):
        value = meta.get(key)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise HybridnavError(f"{where(path, key)}: missing or not a finite number; write it in metres")
        values.append(float(value))
    if values[0] <= 0:
        raise HybridnavError(f"{where(path, 'resolution')}: must be > 0 metres per pixel")
    georef = None
    if meta.get("georef") is not None:
        g = meta["georef"]
        if not isinstance(g, dict) or not all(isinstance(g.get(k), (int, float)) for k in ("lat0", "lon0")):
            raise HybridnavError(f'{where(path, "georef")}: expected {{"lat0": deg, "lon0": deg}} or null')
        georef = GeoReference(float(g["lat0"]), float(g["lon0"]))
    return meta, values[0], values[1], values[2], georef


MIN_IMAGE_PX = 16  # a side below this holds no terrain a map could learn or show
MAX_IMAGE_PIXELS = 64_000_000  # 8000 × 8000: about 0.8 GB as float RGB, before any tile is run


def _size_line(path: Path, size: str) -> str:
    return (
        f"{path}: {size}; an overhead map needs sides of at least {MIN_IMAGE_PX} px and at most "
        f"{MAX_IMAGE_PIXELS:,} pixels: crop or downsample it"
    )


def _refuse_by_header(path: Path) -> None:
    """Refuse an image too large from its header alone: decoding a 20000 × 20000 PNG first took gigabytes and
    minutes inside OpenCV, where Ctrl-C is not seen. Pillow reads the size without decoding; what it cannot
    read is left to OpenCV, whose refusal names it."""
    from PIL import Image

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            with Image.open(path) as image:
                w, h = image.size
    except Image.DecompressionBombError:  # Pillow's own limit, far above ours: certainly too large
        raise HybridnavError(_size_line(path, f"over {(Image.MAX_IMAGE_PIXELS or 0) * 2:,} px by its header")) from None
    except (OSError, ValueError):
        return
    if w * h > MAX_IMAGE_PIXELS:
        raise HybridnavError(_size_line(path, f"{w}×{h} px"))


def read_rgb(path: Path) -> np.ndarray:
    """An overhead image as (H, W, 3) uint8 RGB, refused in one line when it is not 8-bit colour or is too small
    or too large to be a map: a grey or 16-bit image converted silently would be a different input."""
    _refuse_by_header(path)
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise HybridnavError(f"{path}: not a readable image (truncated or not PNG/JPEG); pass an RGB overhead image")
    if image.dtype != np.uint8:
        raise HybridnavError(f"{path}: a {image.dtype} image; overhead maps are 8-bit RGB, convert it to 8 bits")
    if image.ndim == 2 or image.shape[2] not in (3, 4):
        raise HybridnavError(f"{path}: a greyscale image; overhead maps are RGB, GBPM reads colour")
    h, w = image.shape[:2]
    if min(h, w) < MIN_IMAGE_PX or h * w > MAX_IMAGE_PIXELS:
        raise HybridnavError(_size_line(path, f"{w}×{h} px"))
    return np.ascontiguousarray(image[:, :, 2::-1])


def write_raster_png(path: Path, raster: RasterMap, extra: dict[str, Any]) -> None:
    """PNG + grid JSON beside it, each written atomically so a killed run leaves no half cache."""
    data = raster.data[:, :, ::-1] if raster.data.ndim == 3 else raster.data
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(data))
    if not ok:
        raise HybridnavError(f"{path}: PNG encoding failed for an array of {raster.data.dtype} {raster.data.shape}")
    atomic_write(path, lambda tmp: tmp.write_bytes(buf.tobytes()))
    text = json.dumps({**raster_meta(raster), **extra}, indent=1)
    atomic_write(path.with_suffix(".json"), lambda tmp: tmp.write_text(text, encoding="utf-8"))


def load_overhead(path: Path, resolution: float | None, x_min: float | None, y_max: float | None) -> RasterMap:
    """The image as RGB uint8 on its grid: explicit flags win, else the sidecar PATH.json."""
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
