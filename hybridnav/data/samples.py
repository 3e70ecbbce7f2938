"""Training samples over trajectories, the way visualnav-transformer's ViNT_Dataset draws them.

Every sample is fixed when the index is built (one seeded RNG draws all goals up front), so
sample i means the same (current, goal, labels) in every epoch, on every machine and in every
evaluation; that is what makes Table I figures reproducible.

Per sample at trajectory frame t:
- context o_{t-P..t-1} (oldest first) and current o_t, so t >= P;
- H future waypoints t+1..t+H in the robot frame at t, so t + H <= T - 1;
- a goal at offset d ~ U{min_distance .. min(max_distance, T-1-t)} in the same trajectory, or
  with probability `negative_prob` a negative: a random frame of ANOTHER trajectory, labelled
  max_distance (ViNT's negative mining);
- the goal's GNSS offset in the robot frame, computed from the lat/lon fixes (so GNSS noise
  reaches the label as it would on a robot), never from ground-truth positions. For negatives it
  is still the true offset between the two fixes (possibly kilometres, across worlds); it is no
  navigation target, so losses mask it with ~negative.

Trajectories with a georeference (ours) carry positions in local ENU, so odometry yaw is already
an ENU heading. Real RECON odometry has an arbitrary rotation against ENU; it is estimated per
trajectory by a least-squares fit of the odometry track onto the GNSS track.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

import numpy as np
import torch

from hybridnav.errors import HybridnavError
from hybridnav.geometry import world_to_robot, wrap_angle
from hybridnav.types import GeoReference, Trajectory

log = logging.getLogger(__name__)
_WARNED_ALONE: set[str] = set()  # trajectories warned about as the only one of an index, in this process


def frames_needed(context_size: int, horizon: int) -> int:
    """The shortest trajectory that yields a sample: P context frames, the current one and H future ones."""
    return context_size + 1 + horizon


# A track shorter than this gives no usable odometry-to-ENU rotation (GNSS noise dominates).
MIN_TRACK_FOR_ALIGNMENT_M = 3.0


def odometry_to_enu_rotation(traj: Trajectory) -> float:
    """Angle that rotates the trajectory's odometry frame onto local ENU (0 if it already is ENU)."""
    if traj.georef is not None:
        return 0.0
    enu = GeoReference(float(traj.gnss[0, 0]), float(traj.gnss[0, 1])).to_enu(traj.gnss)
    odo = traj.positions - traj.positions.mean(axis=0)
    enu = enu - enu.mean(axis=0)
    if np.linalg.norm(odo, axis=1).max() < MIN_TRACK_FOR_ALIGNMENT_M:
        log.warning(
            "%s: track under %.0f m, odometry heading taken as ENU for GNSS offsets",
            traj.source or traj.name,
            MIN_TRACK_FOR_ALIGNMENT_M,
        )
        return 0.0
    # 2-D Kabsch: the rotation maximising sum(enu_i · R odo_i).
    cross = float(np.sum(odo[:, 0] * enu[:, 1] - odo[:, 1] * enu[:, 0]))
    dot = float(np.sum(odo[:, 0] * enu[:, 0] + odo[:, 1] * enu[:, 1]))
    return float(np.arctan2(cross, dot))


def _check(traj: Trajectory) -> None:
    n = len(traj)
    where = traj.source or traj.name
    for key, arr, shape in (
        ("positions", traj.positions, (n, 2)),
        ("yaw", traj.yaw, (n,)),
        ("gnss", traj.gnss, (n, 2)),
    ):
        if arr.shape != shape:
            raise HybridnavError(f"{where}[{key}]: shape {arr.shape}, expected {shape}; rewrite the trajectory")
        if not np.all(np.isfinite(arr)):
            raise HybridnavError(f"{where}[{key}]: non-finite values; the reader must drop or split such records")
    if traj.images.shape[0] != n or traj.images.ndim != 4 or traj.images.shape[-1] != 3:
        raise HybridnavError(f"{where}[images]: shape {traj.images.shape}, expected ({n}, H, W, 3)")


ACTION_DISTANCES = (2, 10)  # GNM's and ViNT's supervised goals for actions: 2 < d < 10 steps ahead


class SampleIndex:
    """A fixed list of (context, current, goal, labels) samples over trajectories."""

    def __init__(
        self,
        trajectories: Sequence[Trajectory],
        context_size: int = 5,
        max_distance: int = 20,
        min_distance: int = 0,
        horizon: int = 5,
        negative_prob: float = 0.05,
        seed: int = 0,
        min_action_distance: int = ACTION_DISTANCES[0],
        max_action_distance: int = ACTION_DISTANCES[1],
    ) -> None:
        """negative_prob 0.05 ≈ ViNT's 1/21 (offset 0 of 0..20 becomes a negative).

        Actions are supervised only for min_action_distance < d < max_action_distance (GNM's
        2..10), as in ViNT: far goals do not determine the next few waypoints.
        """
        if not 0 <= min_distance <= max_distance:
            raise HybridnavError(
                f"SampleIndex: need 0 <= min_distance <= max_distance, got {min_distance}, {max_distance}"
            )
        if context_size < 0 or horizon < 1:
            raise HybridnavError(f"SampleIndex: need context_size >= 0 and horizon >= 1, got {context_size}, {horizon}")
        if not 0.0 <= negative_prob <= 1.0:
            raise HybridnavError(f"SampleIndex: negative_prob must be in [0, 1], got {negative_prob}")
        self.trajectories = list(trajectories)
        for traj in self.trajectories:
            _check(traj)
        sizes = {traj.images.shape[1:] for traj in self.trajectories}
        if len(sizes) > 1:
            raise HybridnavError(
                f"SampleIndex: trajectories have different image sizes {sorted(sizes)}; "
                "read them all at one image_width/image_height"
            )
        self.context_size = context_size
        self.max_distance = max_distance
        self.min_distance = min_distance
        self.horizon = horizon
        self.negative_prob = negative_prob
        self.seed = seed
        self.min_action_distance = min_action_distance
        self.max_action_distance = max_action_distance
        self.has_depth = any(traj.depth is not None for traj in self.trajectories)
        self._rotation = [odometry_to_enu_rotation(traj) for traj in self.trajectories]
        self._draw(np.random.default_rng(seed))
        self._label()

    def _draw(self, rng: np.random.Generator) -> None:
        """Draw every sample's goal once; the order is trajectories, then time."""
        p, h = self.context_size, self.horizon
        if self.negative_prob > 0 and len(self.trajectories) == 1 and self.trajectories[0].name not in _WARNED_ALONE:
            _WARNED_ALONE.add(self.trajectories[0].name)  # once: Table I alone builds four indexes over it
            log.warning(
                "SampleIndex: one trajectory only (%s), so no negatives can be drawn from another one",
                self.trajectories[0].name,
            )
        traj_i, time, goal_traj, goal_time, negative = [], [], [], [], []
        for i, traj in enumerate(self.trajectories):
            n = len(traj)
            for t in range(p, n - h):
                last = min(self.max_distance, n - 1 - t)
                if last < self.min_distance:
                    continue
                neg = len(self.trajectories) > 1 and rng.random() < self.negative_prob
                if neg:
                    other = int(rng.integers(len(self.trajectories) - 1))
                    other += other >= i
                    g_traj, g_time = other, int(rng.integers(len(self.trajectories[other])))
                else:
                    g_traj, g_time = i, t + int(rng.integers(self.min_distance, last + 1))
                traj_i.append(i), time.append(t), goal_traj.append(g_traj), goal_time.append(g_time)
                negative.append(neg)
        self.traj_index = np.asarray(traj_i, dtype=np.int64)
        self.time = np.asarray(time, dtype=np.int64)
        self.goal_traj = np.asarray(goal_traj, dtype=np.int64)
        self.goal_time = np.asarray(goal_time, dtype=np.int64)
        self.negative = np.asarray(negative, dtype=bool)
        self.distance = np.where(self.negative, self.max_distance, self.goal_time - self.time).astype(np.float32)

    def _label(self) -> None:
        """Waypoints, GNSS offsets and action masks for all samples, computed once."""
        b, h = len(self), self.horizon
        self.waypoints = np.zeros((b, h, 4), dtype=np.float32)
        self.gnss_offset = np.zeros((b, 2), dtype=np.float32)
        for row in range(b):
            traj, t = self.trajectories[self.traj_index[row]], int(self.time[row])
            pose = np.array([traj.positions[t, 0], traj.positions[t, 1], traj.yaw[t]])
            future = slice(t + 1, t + h + 1)
            dyaw = wrap_angle(traj.yaw[future] - pose[2])
            self.waypoints[row, :, :2] = world_to_robot(traj.positions[future], pose)
            self.waypoints[row, :, 2], self.waypoints[row, :, 3] = np.cos(dyaw), np.sin(dyaw)
            here = traj.gnss[t]
            goal_fix = self.trajectories[self.goal_traj[row]].gnss[self.goal_time[row]]
            enu = GeoReference(float(here[0]), float(here[1])).to_enu(goal_fix)
            heading = pose[2] + self._rotation[self.traj_index[row]]
            self.gnss_offset[row] = world_to_robot(enu, np.array([0.0, 0.0, heading]))
        d = self.distance
        self.action_mask = ((d > self.min_action_distance) & (d < self.max_action_distance) & ~self.negative).astype(
            np.float32
        )

    def __len__(self) -> int:
        return int(self.time.shape[0])

    def batch(self, indices: Sequence[int] | np.ndarray) -> dict[str, torch.Tensor]:
        """Samples as the shared-frame layout of hybridnav.interfaces.LearnedLocalModel.

        Each distinct (trajectory, frame) appears once in "frames"; neighbouring samples share
        most context frames, so a per-frame encoder does ~B + P work instead of B·(P + 2).
        """
        idx = np.asarray(indices, dtype=np.int64).reshape(-1)
        if idx.size and (idx.min() < 0 or idx.max() >= len(self)):
            raise HybridnavError(f"SampleIndex.batch: index out of range 0..{len(self) - 1}")
        p = self.context_size
        ctx_time = self.time[idx, None] + np.arange(-p, 0)[None, :]  # (B, P) oldest first
        keys = np.concatenate(
            [
                np.stack([np.repeat(self.traj_index[idx], p), ctx_time.reshape(-1)], axis=1),
                np.stack([self.traj_index[idx], self.time[idx]], axis=1),
                np.stack([self.goal_traj[idx], self.goal_time[idx]], axis=1),
            ]
        )
        unique, inverse = np.unique(keys, axis=0, return_inverse=True)
        inverse = inverse.reshape(-1)
        b = idx.size
        if len(unique):
            images = np.stack([self.trajectories[tr].images[tm] for tr, tm in unique])
        else:  # an empty batch still has the frame size, so shapes check out downstream
            h, w = self.trajectories[0].images.shape[1:3] if self.trajectories else (0, 0)
            images = np.zeros((0, h, w, 3), dtype=np.uint8)
        out = {
            "frames": torch.from_numpy(images).permute(0, 3, 1, 2).float().div_(255.0).contiguous(),
            "context_idx": torch.from_numpy(inverse[: b * p].reshape(b, p).astype(np.int64)),
            "current_idx": torch.from_numpy(inverse[b * p : b * p + b].astype(np.int64)),
            "goal_idx": torch.from_numpy(inverse[b * p + b :].astype(np.int64)),
            "distance": torch.from_numpy(self.distance[idx]),
            "waypoints": torch.from_numpy(self.waypoints[idx]),
            "gnss_offset": torch.from_numpy(self.gnss_offset[idx]),
            "action_mask": torch.from_numpy(self.action_mask[idx]),
            "negative": torch.from_numpy(self.negative[idx]),
        }
        if self.has_depth:
            h, w = images.shape[1:3]
            depth = np.full((len(unique), h, w), np.nan, dtype=np.float32)
            for k, (tr, tm) in enumerate(unique):
                if self.trajectories[tr].depth is not None:
                    depth[k] = self.trajectories[tr].depth[tm]
            out["depth"] = torch.from_numpy(depth)
        return out
