"""GBPM's labelled worlds from a data directory: overhead maps, where robots drove, and the data split.

A world's label is its coverage: every cell within the robot's half-width of a driven track, from two
sources in the same directory:
- the recordings' own poses (ground truth when the file has it, else the recorded positions), or for a
  robot's own recordings their GNSS tracks over the user's georeferenced overhead image (load_gnss_coverage);
- camera-free map routes (`hybridnav data routes`, hybridnav.data.map_routes): hundreds of drives per
  world, which the paper's premise needs ("the more easily accessible areas will be covered by a larger
  number of trajectories"), and which may come from worlds no camera recording was made in.

Sides follow the data directory's split.json (hybridnav.data.split), the one the local models use: its
validation worlds choose GBPM's kept epoch, its test worlds are never read, and worlds with map routes but
no recording train. Without a split that has a validation side, every world is "train" and GBPMTiles
holds out its own.
"""

from __future__ import annotations

import json
import logging
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from hybridnav.data.files import dataset_files
from hybridnav.data.generate import MANIFEST, read_manifest
from hybridnav.data.map_routes import ROUTES_DIR, read_routes
from hybridnav.data.raster_io import read_grid_json, read_rgb, write_raster_png
from hybridnav.data.recon import EXTRAS
from hybridnav.data.segments import valid_latlon
from hybridnav.data.split import load_or_create_split, split_group
from hybridnav.errors import HybridnavError, where
from hybridnav.io import atomic_write
from hybridnav.progress import progress
from hybridnav.types import RasterMap

log = logging.getLogger(__name__)


# Cells of candidate bounding boxes processed per vectorised chunk (bounds memory to ~100 MB).
_CHUNK_CELLS = 2_000_000


def _segments(polyline: np.ndarray, max_segment: float) -> tuple[np.ndarray, np.ndarray]:
    """Segment end points (a, b) of one polyline, plus every point as a zero-length segment.

    Rows with NaN break the polyline; steps longer than max_segment are treated as jumps (a reset
    or a GNSS glitch), not as driven ground.
    """
    p = np.asarray(polyline, dtype=np.float64).reshape(-1, 2)
    finite = np.isfinite(p).all(axis=1)
    a, b = p[:-1], p[1:]
    keep = finite[:-1] & finite[1:] & (np.linalg.norm(b - a, axis=1) <= max_segment)
    pts = p[finite]
    return np.concatenate([a[keep], pts]), np.concatenate([b[keep], pts])


def coverage_mask(
    grid: RasterMap, polylines: Sequence[np.ndarray], half_width: float, max_segment: float = 5.0
) -> np.ndarray:
    """(H, W) bool: cells whose centre is within `half_width` metres of any driven segment.

    The radius is at least half a cell diagonal, so every cell the driven centre line crosses is
    marked however coarse the map (a path never breaks into dots).
    Exact point-to-segment distances over each segment's bounding box, fully vectorised.
    """
    h, w = grid.shape
    mask = np.zeros((h, w), dtype=bool)
    if not polylines:
        return mask
    pairs = [_segments(p, max_segment) for p in polylines]
    a = np.concatenate([s[0] for s in pairs])
    b = np.concatenate([s[1] for s in pairs])
    if len(a) == 0:
        return mask
    # Continuous (col, row) pixel coordinates with cell centres on integers.
    pa, pb = (grid.world_to_pixel(xy)[:, ::-1] - 0.5 for xy in (a, b))
    # A micro-pixel of slack so a cell exactly at the radius counts despite float round-off (0.3/0.1 < 3).
    rad = max(half_width / grid.resolution, math.sqrt(0.5)) + 1e-6
    lo = np.ceil(np.minimum(pa, pb) - rad).astype(np.int64)
    hi = np.floor(np.maximum(pa, pb) + rad).astype(np.int64)
    lo = np.maximum(lo, 0)
    hi = np.minimum(hi, [w - 1, h - 1])
    inside = (lo <= hi).all(axis=1)
    if not inside.any():
        return mask
    pa, pb, lo, hi = pa[inside], pb[inside], lo[inside], hi[inside]
    span = hi - lo + 1
    cells = span[:, 0] * span[:, 1]
    csum = np.cumsum(cells)
    cuts = np.searchsorted(csum, np.arange(1, math.ceil(csum[-1] / _CHUNK_CELLS)) * _CHUNK_CELLS)
    for sl in (slice(int(i), int(j)) for i, j in zip([0, *cuts], [*cuts, len(cells)]) if j > i):
        n = cells[sl]
        seg = np.repeat(np.arange(n.size), n)
        local = np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)
        bw = span[sl, 0][seg]
        col = lo[sl, 0][seg] + local % bw
        row = lo[sl, 1][seg] + local // bw
        sa, d = pa[sl][seg], (pb[sl] - pa[sl])[seg]
        q = np.stack([col, row], axis=1) - sa
        dd = (d * d).sum(axis=1)
        t = np.clip((q * d).sum(axis=1) / np.maximum(dd, 1e-12), 0.0, 1.0)  # zero-length: q·d = 0
        off = q - t[:, None] * d
        hit = (off * off).sum(axis=1) <= rad * rad
        mask[row[hit], col[hit]] = True
    return mask


@dataclass
class CoverageWorld:
    """One world's overhead image (RGB uint8) and its coverage label on the same grid, and the side of the
    data split it belongs to: "train", or "val" for the worlds the kept epoch is chosen on."""

    name: str
    overhead: RasterMap
    mask: np.ndarray  # (H, W) bool
    side: str = "train"

    def __post_init__(self) -> None:
        data = self.overhead.data
        if data.ndim != 3 or data.shape[2] != 3 or data.dtype != np.uint8:
            raise HybridnavError(
                f"{self.name}: overhead map must be RGB uint8 (H, W, 3), got {data.dtype} {data.shape}"
            )
        if self.mask.shape != data.shape[:2]:
            raise HybridnavError(
                f"{self.name}: coverage mask {self.mask.shape} does not match overhead {data.shape[:2]}"
            )
        if self.side not in ("train", "val"):
            raise HybridnavError(f"{self.name}: side {self.side!r} must be 'train' or 'val'")


OVERHEAD_DIR = "gbpm_overhead"  # inside the data dir: one PNG + grid JSON per world seed
MAX_LETHAL_FRACTION = 0.05  # driven points on lethal ground beyond this: the seed is not the world driven in


def _read_poses(path: Path) -> tuple[int | None, np.ndarray]:
    """(world seed, (T, 2) positions) of one generated file; ground-truth poses when present, as the
    overhead map is drawn in the true world frame, not in drifting odometry."""
    try:
        with h5py.File(path, "r") as f:
            extras = f.get(EXTRAS)
            seed = int(extras.attrs["world_seed"]) if extras is not None and "world_seed" in extras.attrs else None
            key = f"{EXTRAS}/true_pose" if f"{EXTRAS}/true_pose" in f else "jackal/position"
            if key not in f:
                raise HybridnavError(f"{where(path, key)}: missing key; a trajectory needs its positions")
            xy = np.asarray(f[key][()], dtype=np.float64)
    except (OSError, KeyError, RuntimeError, ValueError) as exc:  # h5py's ways of saying "truncated"
        raise HybridnavError(f"{path}: not a readable HDF5 file ({exc}); re-generate it or remove it") from exc
    if xy.ndim != 2 or xy.shape[1] < 2:
        raise HybridnavError(f"{where(path, key)}: shape {xy.shape}, expected (T, 2+); re-generate the file")
    return seed, xy[:, :2]


def _provenance(manifest: dict[str, Any], seed: int) -> dict[str, Any]:
    return {"world": manifest.get("world"), "world_params": manifest.get("world_params", {}), "world_seed": seed}


def overhead_png(root: Path, seed: int) -> Path:
    return root / OVERHEAD_DIR / f"world{seed:06d}.png"


def cached_overhead(root: Path, manifest: dict[str, Any], seed: int) -> RasterMap | None:
    """The cached overhead map of world `seed` when it names the same world and parameters, or names none
    (an image the user put there)."""
    png = overhead_png(root, seed)
    if png.is_file() and png.with_suffix(".json").is_file():
        meta, res, x0, y1, georef = read_grid_json(png.with_suffix(".json"))
        if "world" not in meta or {k: meta.get(k) for k in _provenance(manifest, seed)} == _provenance(manifest, seed):
            return RasterMap(read_rgb(png), res, x0, y1, georef)
    return None


def cache_overhead(
    root: Path, manifest: dict[str, Any], seed: int, world: Any, positions: list[np.ndarray]
) -> RasterMap:
    """Render world `seed`'s overhead map and cache it, after checking the tracks against it: if they run
    over lethal ground, the recorded seed cannot be the world they were driven in."""
    overhead, cost = world.overhead_map(), world.cost_grid()
    pts = np.concatenate(positions) if positions else np.zeros((0, 2))
    pts = pts[np.isfinite(pts).all(axis=1)]
    lethal = float(np.mean(cost.sample(pts, outside=1.0) >= 1.0)) if len(pts) else 0.0
    if lethal > MAX_LETHAL_FRACTION:
        raise HybridnavError(
            f"{root}: {lethal:.0%} of the positions recorded for world_seed {seed} lie on obstacles "
            "of that world; the files' world seed is not the world they were driven in, regenerate "
            "the data"
        )
    write_raster_png(overhead_png(root, seed), overhead, {**_provenance(manifest, seed), "lethal_fraction": lethal})
    return overhead


def _world_overhead(root: Path, manifest: dict[str, Any], seed: int, positions: list[np.ndarray]) -> RasterMap:
    """The world's overhead map from the cache, or rendered from its seed and cached."""
    from hybridnav.registry import create

    cached = cached_overhead(root, manifest, seed)
    if cached is not None:
        return cached
    provenance = _provenance(manifest, seed)
    if not isinstance(provenance["world"], str):
        raise HybridnavError(
            f"{where(root / MANIFEST, 'world')}: missing; the overhead map of world {seed} cannot be "
            f"rendered, put it in {overhead_png(root, seed)} with a grid JSON beside it"
        )
    world = create("world", provenance["world"], **{**provenance["world_params"], "world_seed": seed})
    try:
        return cache_overhead(root, manifest, seed, world, positions)
    finally:
        getattr(world, "close", lambda: None)()


def _recordings(root: Path) -> tuple[dict[int, list[np.ndarray]], dict[int, str], list[str]]:
    """Positions per world seed from the readable recordings, each world's split group name, and the
    recordings' names."""
    by_seed: dict[int, list[np.ndarray]] = {}
    group: dict[int, str] = {}
    names: list[str] = []
    for path in dataset_files(root, ("*.hdf5", "*.h5"), "RECON .hdf5"):
        try:
            seed, xy = _read_poses(path)
        except HybridnavError as exc:
            log.warning("%s; skipped", exc)
            continue
        if seed is None:
            log.warning("%s: no %s.attrs[world_seed], so no overhead map to pair it with; skipped", path, EXTRAS)
            continue
        by_seed.setdefault(seed, []).append(xy)
        group[seed] = split_group(path.stem)
        names.append(path.stem)
    return by_seed, group, names


def _sides(root: Path, group: dict[int, str], names: list[str]) -> dict[int, str]:
    """train / val / test per recorded world, from the split the local models use (made here if none yet)."""
    split = load_or_create_split(root, sorted(names))
    side = {split_group(n): which for which in ("train", "val", "test") for n in getattr(split, which)}
    return {seed: side.get(name, "train") for seed, name in group.items()}


def load_coverage_worlds(data_dir: str | Path, half_width: float = 0.3) -> list[CoverageWorld]:
    """Every world of a data directory with its coverage mask and split side, by seed; test worlds left out."""
    root = Path(data_dir)
    manifest = read_manifest(root) if root.is_dir() else None
    if manifest is None:
        raise HybridnavError(f"{root / MANIFEST}: missing; pass a directory written by `hybridnav data generate`")
    by_seed, group, names = _recordings(root)
    sides = _sides(root, group, names) if group else {}
    for path in sorted((root / ROUTES_DIR).glob("world*.npz")):
        meta, routes = read_routes(path)
        by_seed.setdefault(int(meta["world_seed"]), []).extend(routes)
    if not by_seed:
        raise HybridnavError(
            f"{root}: no file with a world seed and positions; regenerate with `hybridnav data generate`"
        )
    held_out = sorted(s for s in by_seed if sides.get(s) == "test")
    if held_out:
        log.info("gbpm: %d test world(s) of %s left out (read only by the tables)", len(held_out), root)
    worlds = []
    seeds = [s for s in sorted(by_seed) if s not in held_out]
    for seed in progress(seeds, desc="gbpm overhead maps", total=len(seeds), unit="world"):
        overhead = _world_overhead(root, manifest, seed, by_seed[seed])
        mask = coverage_mask(overhead, by_seed[seed], half_width)
        worlds.append(CoverageWorld(f"{root}/world{seed:06d}", overhead, mask, sides.get(seed, "train")))
    return worlds


def _read_latlong(path: Path) -> np.ndarray:
    """(T, 2) valid GNSS fixes (lat, lon) of one RECON file; NaN rows where the fix is missing."""
    try:
        with h5py.File(path, "r") as f:
            if "gps/latlong" not in f:
                raise HybridnavError(f"{where(path, 'gps/latlong')}: missing; a GNSS track needs its fixes")
            latlon = np.asarray(f["gps/latlong"][()], dtype=np.float64)
    except (OSError, KeyError, RuntimeError, ValueError) as exc:
        raise HybridnavError(f"{path}: not a readable HDF5 file ({exc}); re-import it or remove it") from exc
    if latlon.ndim != 2 or latlon.shape[1] != 2:
        raise HybridnavError(f"{where(path, 'gps/latlong')}: shape {latlon.shape}, expected (T, 2); re-import it")
    return np.where(valid_latlon(latlon)[:, None], latlon, np.nan)


def load_gnss_coverage(data_dir: str | Path, overhead: RasterMap, half_width: float = 0.3) -> list[CoverageWorld]:
    """A robot's own recordings (e.g. `hybridnav data import-bag`) over its own overhead image: one world whose
    label is where the GNSS tracks ran. The image's georeference places the fixes; GBPMTiles then holds out a
    strip of it for validation (there is one world, so no world-level split)."""
    root = Path(data_dir)
    if overhead.georef is None:
        raise HybridnavError(
            "--overhead: the image has no georeference (lat0, lon0 in its grid JSON), so GNSS fixes cannot be "
            "placed on it; write the JSON `hybridnav gbpm predict` reads"
        )
    tracks = []
    for path in dataset_files(root, ("*.hdf5", "*.h5"), "RECON .hdf5"):
        xy = overhead.georef.to_enu(_read_latlong(path))
        tracks.append(xy)
    inside = sum(int(overhead.contains(t[np.isfinite(t).all(axis=1)]).sum()) for t in tracks)
    if inside == 0:
        raise HybridnavError(
            f"{root}: no GNSS fix of its recordings lies on the --overhead image; check the image's grid JSON "
            "(resolution, x_min, y_max, lat0, lon0) against where the robot drove"
        )
    return [CoverageWorld(f"{root}/overhead", overhead, coverage_mask(overhead, tracks, half_width))]


MAP_WORLDS = "map_worlds.json"  # in a GBPM training folder: the world seeds it trained and was chosen on


def route_settings(data_dir: str | Path) -> list[dict[str, Any]]:
    """The distinct settings the data directory's map routes were driven with ([] without map routes)."""
    seen: list[dict[str, Any]] = []
    for path in sorted((Path(data_dir) / ROUTES_DIR).glob("world*.npz")) if Path(data_dir).is_dir() else []:
        config = read_routes(path)[0].get("config")
        if config not in seen:
            seen.append(config)
    return seen


def write_map_worlds(out: Path, worlds: Sequence[CoverageWorld], routes: list[dict[str, Any]]) -> None:
    """{"train": [...], "val": [...], "map_routes": [...]} beside a GBPM checkpoint, for its provenance: GBPM's
    worlds are not the local models' split (route-only worlds train it, test worlds never reach it), and its
    label depends on how the routes were driven."""
    sides: dict[str, Any] = {"train": [], "val": [], "map_routes": routes}
    for w in worlds:
        match = re.search(r"world(\d+)$", w.name)
        if match:
            sides[w.side].append(int(match.group(1)))
    out.mkdir(parents=True, exist_ok=True)
    atomic_write(out / MAP_WORLDS, lambda tmp: tmp.write_text(json.dumps(sides, indent=2), encoding="utf-8"))
