"""GNSS: a per-world georeference and a noisy lat/lon fix."""

from __future__ import annotations

import numpy as np

from hybridnav.types import GeoReference

# RECON was recorded around Berkeley, CA; worlds are placed nearby so lat/lon look familiar.
_ANCHOR = (37.915, -122.334)


def world_georeference(world_seed: int) -> GeoReference:
    """Where a world's ENU origin sits on Earth; a few km apart per seed."""
    rng = np.random.default_rng([int(world_seed), 0x6E55])
    dlat, dlon = rng.uniform(-0.05, 0.05, 2)
    return GeoReference(_ANCHOR[0] + float(dlat), _ANCHOR[1] + float(dlon))


class GnssSensor:
    """Isotropic Gaussian horizontal error of `noise_m` (1 sigma per axis), drawn from its own stream."""

    def __init__(self, georef: GeoReference, noise_m: float, rng: np.random.Generator) -> None:
        self.georef = georef
        self.noise_m = noise_m
        self.rng = rng

    def fix(self, xy: np.ndarray) -> np.ndarray:
        error = self.rng.normal(0.0, self.noise_m, 2) if self.noise_m > 0 else np.zeros(2)
        return self.georef.to_latlon(np.asarray(xy, dtype=np.float64)[:2] + error)
