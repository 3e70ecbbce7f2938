"""`--record`: one rerun .rrd per episode, on a `sim_time` timeline, to see why an episode went wrong.

Entities: `camera/rgb` (decision frames), `bev/features` (the local model's BEV, when it exposes
one), `maps/gbpm` (the global model's probability map) with the candidates drawn on it, and in the
world frame `world/candidates`, `world/chosen`, `world/route`, `world/goals`, `world/trail` and the
robot's pose `world/robot`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from hybridnav.types import Observation, RasterMap

TIMELINE = "sim_time"
Z = 0.05  # draw paths just above the ground plane


def feature_image(features: np.ndarray) -> np.ndarray:
    """(C, H, W) or (H, W, C) or (H, W) features → (H, W) uint8 magnitude, for a glance at the BEV."""
    f = np.asarray(features, dtype=np.float32)
    f = f.reshape(f.shape[-3:]) if f.ndim > 3 else f
    if f.ndim == 3:
        axis = 0 if f.shape[0] <= f.shape[-1] else -1
        f = np.linalg.norm(f, axis=axis)
    lo, hi = float(np.nanmin(f)), float(np.nanmax(f))
    return ((f - lo) / (hi - lo) * 255.0).astype(np.uint8) if hi > lo else np.zeros(f.shape, np.uint8)


def _xyz(xy: np.ndarray) -> np.ndarray:
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    return np.column_stack([xy, np.full(len(xy), Z)])


class EpisodeRecorder:
    def __init__(self, path: str | Path, name: str) -> None:
        import rerun as rr

        self.rr = rr
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        self.rec = rr.RecordingStream("hybridnav", recording_id=name)
        self.rec.save(str(path))
        self.trail: list[np.ndarray] = []
        self.prob_map: RasterMap | None = None
        self.planner: Any = None

    def episode_start(self, world: Any, stack: Any, plan: Any) -> None:
        rr, rec = self.rr, self.rec
        self.planner = stack.local_planner
        self.planner.recording_extras = True  # the BEV features logged below
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        rec.log("world/goals", rr.Points3D(_xyz(plan.goals), radii=0.4, colors=[255, 200, 0]), static=True)
        self.prob_map = stack.prob_map
        if self.prob_map is not None:
            prob = np.clip(np.nan_to_num(np.asarray(self.prob_map.data, dtype=np.float32)), 0.0, 1.0)
            rec.log("maps/gbpm", rr.Image((prob * 255).astype(np.uint8)), static=True)

    def _pixels(self, xy: np.ndarray) -> np.ndarray:
        assert self.prob_map is not None
        rc = self.prob_map.world_to_pixel(np.asarray(xy).reshape(-1, 2))
        return rc[:, ::-1]  # (col, row) = image (x, y)

    def step(self, obs: Observation, true_pose: np.ndarray, stack: Any, decided: bool) -> None:
        rr, rec = self.rr, self.rec
        rec.set_time(TIMELINE, duration=float(obs.time))
        x, y, yaw = (float(v) for v in true_pose)
        rec.log(
            "world/robot",
            rr.Transform3D(translation=[x, y, 0.0], rotation_axis_angle=rr.RotationAxisAngle([0, 0, 1], radians=yaw)),
        )
        rec.log("world/robot/body", rr.Boxes3D(half_sizes=[[0.35, 0.25, 0.15]], colors=[40, 120, 255]))
        self.trail.append(np.array([x, y]))
        rec.log("world/trail", rr.LineStrips3D([_xyz(np.array(self.trail))], colors=[40, 120, 255]))
        route = stack.route
        if route is not None and route.found:
            rec.log("world/route", rr.LineStrips3D([_xyz(route.waypoints)], colors=[0, 200, 80], radii=0.08))
        decision = stack.last_decision
        if not decided or decision is None:
            return
        rec.log("camera/rgb", rr.Image(obs.rgb))
        cands = decision.candidates
        from hybridnav.geometry import robot_to_world

        strips = [
            np.vstack([decision.pose[None, :2], robot_to_world(np.asarray(w)[:, :2], decision.pose)])
            for w in cands.waypoints
        ]
        rec.log("world/candidates", rr.LineStrips3D([_xyz(s) for s in strips], colors=[230, 60, 60], radii=0.03))
        rec.log("world/chosen", rr.LineStrips3D([_xyz(decision.path)], colors=[60, 230, 60], radii=0.07))
        if "bev" in cands.extras:
            rec.log("bev/features", rr.Image(feature_image(cands.extras["bev"])))
        if self.prob_map is not None:
            rec.log("maps/gbpm/candidates", rr.LineStrips2D([self._pixels(s) for s in strips], colors=[230, 60, 60]))
            rec.log("maps/gbpm/chosen", rr.LineStrips2D([self._pixels(decision.path)], colors=[60, 230, 60]))

    def close(self) -> None:
        if self.planner is not None:
            self.planner.recording_extras = False
        self.rec.flush()
        self.rec.disconnect()
