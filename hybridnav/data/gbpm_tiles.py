"""GBPM training data: overhead-map tiles with trajectory-coverage masks.

The paper's label is where robots drove: exploration favours easy ground, so coverage is a free,
if noisy, traversability label. A cell is foreground when its centre lies within the robot's
half-width of a driven segment (segments, not just the recorded points, so the label has no gaps
at speed); everything else is background.

Tiles are drawn at random per epoch (a share of them centred on driven cells, since most of a map
was never visited), flipped and rotated together with their mask, and fully determined by
(epoch, seed). Validation is the data split's validation worlds when the worlds carry sides (a data
directory with split.json, hybridnav.data.coverage_worlds); otherwise whole held-out worlds (the last ones),
or with a single world its eastern strip (val_fraction of its width, at least one tile). The trainer keeps
the epoch that scores best there. GBPM is scored against the truth by `hybridnav eval map`, on worlds no
training used.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from hybridnav.data.coverage_worlds import CoverageWorld, load_coverage_worlds
from hybridnav.errors import HybridnavError

log = logging.getLogger(__name__)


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
        if any(w.side == "val" for w in self.worlds):  # the data split's validation worlds
            return [r for r in whole if self.worlds[r.world].side == "train"], [
                r for r in whole if self.worlds[r.world].side == "val"
            ]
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
