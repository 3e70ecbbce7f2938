"""A local model that needs no training: K constant-curvature arcs fanned around the heading.

It is the classical lattice planner's candidate set, useful as a floor in ablations: any learned
local model should beat it once a selector has a map to score the arcs with.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hybridnav.errors import HybridnavError
from hybridnav.interfaces import LocalModel
from hybridnav.types import Candidates


class ArcFan(LocalModel):
    context_size = 0  # looks at no frames at all

    def __init__(self, horizon: int = 5, spacing_m: float = 0.5, max_curvature: float = 0.8) -> None:
        if horizon < 1 or spacing_m <= 0:
            raise HybridnavError("local_model 'arc-fan': keys 'horizon' ≥ 1 and 'spacing_m' > 0 are required")
        self.horizon, self.spacing_m, self.max_curvature = horizon, spacing_m, max_curvature

    def propose(self, context: Any, current: Any, goal: Any | None, num_candidates: int) -> Candidates:
        kappa = np.linspace(-self.max_curvature, self.max_curvature, num_candidates)[:, None]
        s = self.spacing_m * np.arange(1, self.horizon + 1)[None, :]  # arc length of each waypoint
        theta = kappa * s
        safe = np.where(np.abs(kappa) < 1e-9, 1.0, kappa)
        x = np.where(np.abs(kappa) < 1e-9, s, np.sin(theta) / safe)
        y = np.where(np.abs(kappa) < 1e-9, 0.0, (1.0 - np.cos(theta)) / safe)
        waypoints = np.stack([x, y, np.cos(theta), np.sin(theta)], axis=-1)
        # Temporal distance: the steps to the arc's end at the 4 Hz data rate and 1 m/s.
        distance = np.full(num_candidates, s[0, -1] / 0.25)
        return Candidates(waypoints, distance, waypoints[:, -1, :2].copy())

    def loss(self, batch: dict[str, Any]) -> tuple[Any, dict[str, float]]:
        raise HybridnavError("local_model 'arc-fan' has no parameters to train; use it in closed loop only")

    def predict_distance(self, batch: dict[str, Any]) -> Any:
        raise HybridnavError("local_model 'arc-fan' predicts no distance to goal images; leave it out of Table I")

    def config(self) -> dict[str, Any]:
        return {"horizon": self.horizon, "spacing_m": self.spacing_m, "max_curvature": self.max_curvature}
