"""GBPM training data: overhead-map tiles with trajectory-coverage masks.

The paper's label is where robots drove: exploration favours easy ground, so coverage is a free,
if noisy, traversability label. A cell is foreground when its centre lies within the robot's
half-width of a driven segment (segments, not just the recorded points, so the label has no gaps
at speed); everything else is background.

Tiles are drawn at random per epoch (a share of them centred on driven cells, since most of a map
was never visited), flipped and rotated together with their mask, and fully determined by
(epoch, seed). The validation split is whole held-out worlds (the last seeds), or with a single world
its eastern strip (val_fraction of its width, at least one tile); the trainer keeps the epoch that scores
best there. GBPM is tested where it is used: in the closed loop, on worlds no recording was driven in.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import torch

from hybridnav.data.files import dataset_files
from hybridnav.data.generate import MANIFEST, read_manifest
from hybridnav.data.raster_io import read_grid_json, read_rgb, write_raster_png
from hybridnav.data.recon import EXTRAS
from hybridnav.errors import HybridnavError, where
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
    """One world's overhead image (RGB uint8) and its coverage label on the same grid."""

    name: str
    overhead: RasterMap
    mask: np.ndarray  # (H, W) bool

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


@dataclass(frozen=True)
class _Region:
    """Rows [r0, r1) × cols [c0, c1) of one world that a split may draw tiles from."""

    world: int
    r0: int
    r1: int
    c0: int
    c1: int


def _augment(image: np.ndarray, mask: np.ndarray, k: int, flip: bool) -> tuple[np.ndarray, np.ndarray]:
    """The same rot90/flip on image and mask, so labels stay on their pixels."""
    image, mask = np.rot90(image, k), np.rot90(mask, k)
    if flip:
        image, mask = image[:, ::-1], mask[:, ::-1]
    return image, mask


class GBPMTiles:
    """TrainingData for the trainer: {"image": (B, 3, t, t) float [0, 1], "mask": (B, 1, t, t) float}."""

    def __init__(
        self,
        data_dir: str | Path,
        tile: int = 128,
        tiles_per_epoch: int = 512,
        val_fraction: float = 0.2,
        foreground_fraction: float = 0.5,
        augment: bool = True,
        robot_half_width: float = 0.3,
    ) -> None:
        self._setup(
            load_coverage_worlds(data_dir, robot_half_width),
            tile,
            tiles_per_epoch,
            val_fraction,
            foreground_fraction,
            augment,
        )

    @classmethod
    def from_worlds(
        cls,
        worlds: Sequence[CoverageWorld],
        tile: int = 128,
        tiles_per_epoch: int = 512,
        val_fraction: float = 0.2,
        foreground_fraction: float = 0.5,
        augment: bool = True,
    ) -> GBPMTiles:
        """Tiles over worlds already in memory (tests, or maps that did not come from a data dir)."""
        self = cls.__new__(cls)
        self._setup(worlds, tile, tiles_per_epoch, val_fraction, foreground_fraction, augment)
        return self

    def _setup(
        self,
        worlds: Sequence[CoverageWorld],
        tile: int,
        tiles_per_epoch: int,
        val_fraction: float,
        foreground_fraction: float,
        augment: bool,
    ) -> None:
        if not worlds:
            raise HybridnavError("GBPMTiles: no worlds with trajectories; generate data with `hybridnav data generate`")
        if tile < 1 or tiles_per_epoch < 1:
            raise HybridnavError(f"GBPMTiles: tile ({tile}) and tiles_per_epoch ({tiles_per_epoch}) must be ≥ 1")
        if not 0.0 <= val_fraction < 1.0 or not 0.0 <= foreground_fraction <= 1.0:
            raise HybridnavError(
                f"GBPMTiles: val_fraction ({val_fraction}) must be in [0, 1) and "
                f"foreground_fraction ({foreground_fraction}) in [0, 1]"
            )
        self.worlds = list(worlds)
        self.tile, self.tiles_per_epoch = tile, tiles_per_epoch
        self.foreground_fraction, self.augment = foreground_fraction, augment
        self.train_regions, self.val_regions = self._split(val_fraction)
        for region in self.train_regions + self.val_regions:
            if region.r1 - region.r0 < tile or region.c1 - region.c0 < tile:
                name = self.worlds[region.world].name
                raise HybridnavError(
                    f"{name}: split region {region.r1 - region.r0}x{region.c1 - region.c0} px is "
                    f"smaller than the tile ({tile} px); lower the tile size or val_fraction"
                )
        self._fg = [
            np.argwhere(self.worlds[r.world].mask[r.r0 : r.r1, r.c0 : r.c1]) + (r.r0, r.c0) for r in self.train_regions
        ]

    def _split(self, val_fraction: float) -> tuple[list[_Region], list[_Region]]:
        whole = [_Region(i, 0, w.mask.shape[0], 0, w.mask.shape[1]) for i, w in enumerate(self.worlds)]
        if val_fraction == 0.0:
            return whole, []
        if len(whole) > 1:
            n_val = min(len(whole) - 1, max(1, round(val_fraction * len(whole))))
            return whole[:-n_val], whole[-n_val:]
        r = whole[0]
        cut = r.c1 - max(self.tile, round(val_fraction * r.c1))  # the strip holds at least one tile
        return [_Region(0, r.r0, r.r1, 0, cut)], [_Region(0, r.r0, r.r1, cut, r.c1)]

    def _crop(self, region: _Region, r: int, c: int) -> tuple[np.ndarray, np.ndarray]:
        world = self.worlds[region.world]
        t = self.tile
        return world.overhead.data[r : r + t, c : c + t], world.mask[r : r + t, c : c + t]

    def _draw(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """One random training tile: region by area, origin uniform or around a driven cell."""
        t = self.tile
        areas = np.array([(g.r1 - g.r0 - t + 1) * (g.c1 - g.c0 - t + 1) for g in self.train_regions], dtype=float)
        i = int(rng.choice(len(areas), p=areas / areas.sum()))
        g, fg = self.train_regions[i], self._fg[i]
        if len(fg) and rng.random() < self.foreground_fraction:
            centre = fg[rng.integers(len(fg))] + rng.integers(-(t // 4), t // 4 + 1, size=2)
            r = int(np.clip(centre[0] - t // 2, g.r0, g.r1 - t))
            c = int(np.clip(centre[1] - t // 2, g.c0, g.c1 - t))
        else:
            r = int(rng.integers(g.r0, g.r1 - t + 1))
            c = int(rng.integers(g.c0, g.c1 - t + 1))
        image, mask = self._crop(g, r, c)
        if self.augment:
            image, mask = _augment(image, mask, int(rng.integers(4)), bool(rng.integers(2)))
        return image, mask

    @staticmethod
    def _batch(tiles: list[tuple[np.ndarray, np.ndarray]]) -> dict[str, torch.Tensor]:
        image = np.stack([np.ascontiguousarray(im) for im, _ in tiles]).astype(np.float32) / 255.0
        mask = np.stack([np.ascontiguousarray(m) for _, m in tiles]).astype(np.float32)
        return {
            "image": torch.from_numpy(image).permute(0, 3, 1, 2).contiguous(),
            "mask": torch.from_numpy(mask)[:, None],
        }

    def num_train_batches(self, batch_size: int) -> int:
        return math.ceil(self.tiles_per_epoch / batch_size)

    def train_batches(self, epoch: int, batch_size: int, seed: int) -> Iterator[dict[str, torch.Tensor]]:
        rng = np.random.default_rng([seed, epoch])
        tiles = [self._draw(rng) for _ in range(self.tiles_per_epoch)]
        for i in range(0, len(tiles), batch_size):
            yield self._batch(tiles[i : i + batch_size])

    def val_tiles(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """Every held-out region covered by a fixed grid of tiles (the last row/column flush with the edge)."""
        t = self.tile
        out = []
        for g in self.val_regions:
            rows = sorted({*range(g.r0, g.r1 - t + 1, t), g.r1 - t})
            cols = sorted({*range(g.c0, g.c1 - t + 1, t), g.c1 - t})
            out.extend(self._crop(g, r, c) for r in rows for c in cols)
        return out

    def val_batches(self, batch_size: int) -> Iterator[dict[str, torch.Tensor]]:
        tiles = self.val_tiles()
        for i in range(0, len(tiles), batch_size):
            yield self._batch(tiles[i : i + batch_size])


# ------------------------------------------------------------------------------------ from a data directory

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


def _world_overhead(root: Path, manifest: dict[str, Any], seed: int, positions: list[np.ndarray]) -> RasterMap:
    """The world's overhead map from the cache, or rendered from its seed and cached.

    A cache entry is reused when it names the same world and parameters, or names none (an image
    the user put there). A fresh render is checked against the trajectories: if they run over
    lethal ground the recorded seed cannot be the world they were driven in.
    """
    from hybridnav.registry import create

    png = root / OVERHEAD_DIR / f"world{seed:06d}.png"
    provenance = {"world": manifest.get("world"), "world_params": manifest.get("world_params", {}), "world_seed": seed}
    if png.is_file() and png.with_suffix(".json").is_file():
        meta, res, x0, y1, georef = read_grid_json(png.with_suffix(".json"))
        if "world" not in meta or {k: meta.get(k) for k in provenance} == provenance:
            return RasterMap(read_rgb(png), res, x0, y1, georef)
    if not isinstance(provenance["world"], str):
        raise HybridnavError(
            f"{where(root / MANIFEST, 'world')}: missing; the overhead map of world {seed} cannot be "
            f"rendered, put it in {png} with a grid JSON beside it"
        )
    world = create("world", provenance["world"], **{**provenance["world_params"], "world_seed": seed})
    try:
        overhead, cost = world.overhead_map(), world.cost_grid()
    finally:
        getattr(world, "close", lambda: None)()
    pts = np.concatenate(positions)
    lethal = float(np.mean(cost.sample(pts[np.isfinite(pts).all(axis=1)], outside=1.0) >= 1.0))
    if lethal > MAX_LETHAL_FRACTION:
        raise HybridnavError(
            f"{root}: {lethal:.0%} of the positions recorded for world_seed {seed} lie on obstacles "
            "of that world; the files' world seed is not the world they were driven in, regenerate "
            "the data"
        )
    write_raster_png(png, overhead, {**provenance, "lethal_fraction": lethal})
    return overhead


def load_coverage_worlds(data_dir: str | Path, half_width: float = 0.3) -> list[CoverageWorld]:
    """Every world of a `hybridnav data generate` directory with its coverage mask, by seed."""
    root = Path(data_dir)
    manifest = read_manifest(root) if root.is_dir() else None
    if manifest is None:
        raise HybridnavError(f"{root / MANIFEST}: missing; pass a directory written by `hybridnav data generate`")
    by_seed: dict[int, list[np.ndarray]] = {}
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
    if not by_seed:
        raise HybridnavError(
            f"{root}: no file with a world seed and positions; regenerate with `hybridnav data generate`"
        )
    worlds = []
    for seed in progress(sorted(by_seed), desc="gbpm overhead maps", total=len(by_seed), unit="world"):
        overhead = _world_overhead(root, manifest, seed, by_seed[seed])
        worlds.append(
            CoverageWorld(f"{root}/world{seed:06d}", overhead, coverage_mask(overhead, by_seed[seed], half_width))
        )
    return worlds
