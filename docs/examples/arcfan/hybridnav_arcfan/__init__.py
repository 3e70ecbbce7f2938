"""A local planner that needs no training: K constant-curvature arcs fanned around the heading.

It is the classical lattice planner's candidate set, useful as a floor in ablations: any learned
local model should beat it once a selector has a map to score the arcs with. It implements only
LocalPlanner, so `hybridnav train` and Table I refuse it, and it reads no images.
"""

from __future__ import annotations

from collections.abc import Hashable, Sequence
from typing import Any

import numpy as np

from hybridnav.errors import HybridnavError
from hybridnav.interfaces import LocalPlanner, LocalScene
from hybridnav.types import Candidates


class ArcFan(LocalPlanner):
    context_size = 0  # looks at no past frames
    image_size = None  # nor at the current one: the stack skips image work for it

    def __init__(self, horizon: int = 5, spacing_m: float = 0.5, max_curvature: float = 0.8) -> None:
        if horizon < 1 or spacing_m <= 0:
            raise HybridnavError("local_model 'arc-fan': keys 'horizon' ≥ 1 and 'spacing_m' > 0 are required")
        self.horizon, self.spacing_m, self.max_curvature = horizon, spacing_m, max_curvature

    def propose(self, context: Any, current: Any, goal: Any | None, num_candidates: int, *,
                frame_ids: Sequence[Hashable] | None = None, goal_id: Hashable | None = None,
                scene: LocalScene | None = None) -> Candidates:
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
