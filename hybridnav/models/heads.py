"""Output heads and losses shared by every learned local model (LBPM, GNM, ViKiNG, ViNT, NoMaD).

They live here, not in one model, so the paper's model and its baselines decode and score
waypoints and distances identically: a difference in Table I then comes from the models, not the plumbing.
"""

from __future__ import annotations

from typing import Annotated, Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from hybridnav.errors import HybridnavError
from hybridnav.schema import Range

# The distance heads predict (d − mean) / std; the published models are mean 0, std 1.
DistanceMean = Annotated[float, Range(ge=0, le=100, why="temporal steps the distance head's zero stands for")]
DistanceStd = Annotated[float, Range(gt=0, le=100, why="temporal steps one unit of the distance head stands for")]


class DistanceHead(nn.Linear):
    """The last layer of a distance head: features (B, F) → temporal distance (B,) in steps, mean + std · Wz + b.

    A Linear itself, not a module holding one, so that its weights keep the state-dict keys of the published
    layouts (GNM's `distance_head.weight`, NoMaD's `distance_net.4.weight`) and every shipped checkpoint loads."""

    def __init__(self, features: int, mean: float = 0.0, std: float = 1.0) -> None:
        super().__init__(features, 1)
        self.mean, self.std = mean, std

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        return self.mean + self.std * super().forward(z).squeeze(-1)


def masked_mean(per_sample: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """The mean of per-sample losses over the samples with mask 1 (0 when none are masked in)."""
    return (per_sample * mask).sum() / mask.sum().clamp(min=1.0)


def masked_mse(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean squared error over samples with mask 1 (0 when none are masked in)."""
    return masked_mean((pred - target).pow(2).flatten(1).mean(dim=1), mask)


def actions_from_raw(raw: torch.Tensor, horizon: int) -> torch.Tensor:
    """(B, H·4) head output → (B, H, 4) waypoints: cumulative x, y; unit-length (cos, sin)."""
    raw = raw.reshape(raw.shape[0], horizon, 4)
    return torch.cat([torch.cumsum(raw[..., :2], dim=1), F.normalize(raw[..., 2:], dim=-1)], dim=-1)


def waypoint_targets(waypoints: torch.Tensor, spacing: float) -> torch.Tensor:
    """Metric (x, y, cos, sin) labels → x, y in units of the waypoint spacing (GNM's normalisation)."""
    return torch.cat([waypoints[..., :2] / spacing, waypoints[..., 2:]], dim=-1)


HeadingWeight = Annotated[
    float, Range(ge=0.0, le=10.0, why="weight of the (cos, sin) heading terms in the action loss; 1 as published")
]


def waypoint_loss(
    actions: torch.Tensor, waypoints: torch.Tensor, spacing: float, mask: torch.Tensor, heading_weight: float = 1.0
) -> torch.Tensor:
    """GNM's masked action MSE over (x, y, cos, sin) in spacing units, its heading terms weighted.

    heading_weight 1 is the published loss (the plain mean over the four terms). The cpu profile sets 0: with
    the headings in the loss, or the positions' share of it halved, the heads of GNM and ViNT stayed on the
    average straight path for more epochs than the profile trains, where the positions alone learned to turn
    (docs/reproducing.md, "Why the heads learn only the mean"). Nothing downstream reads a candidate's heading:
    the trackers follow its positions."""
    weights = torch.tensor([1.0, 1.0, heading_weight, heading_weight], dtype=actions.dtype, device=actions.device)
    # a weighted mean, so that dropping the headings leaves the positions' weight against the distance term as it was
    squared = (actions - waypoint_targets(waypoints, spacing)).pow(2) * weights
    return masked_mean(squared.sum(dim=-1).mean(dim=-1) / weights.sum(), mask)


def check_frames(frames: torch.Tensor, width: int, height: int, who: str) -> None:
    """Fail with the fix when images are not (N, 3, height, width) float, e.g. unresized RECON frames."""
    if frames.ndim != 4 or frames.shape[1] != 3 or tuple(frames.shape[2:]) != (height, width):
        raise HybridnavError(
            f"{who}: input frames have shape {tuple(frames.shape)}, expected (N, 3, {height}, {width}); read the "
            f"dataset at image_width={width}, image_height={height} (RGB, channels first)"
        )
    if not frames.is_floating_point():
        raise HybridnavError(f"{who}: input frames are {frames.dtype}, expected float in [0, 1]; divide uint8 by 255")


def as_frames(images: Any, device: torch.device | str = "cpu") -> torch.Tensor:
    """Images for propose(): a float (…, 3, H, W) tensor in [0, 1], or uint8 (…, H, W, 3) arrays as from
    Observation.rgb, → float (…, 3, H, W) tensor on `device`."""
    if isinstance(images, torch.Tensor):
        if images.dtype == torch.uint8:
            images = images.movedim(-1, -3).float() / 255.0
        return images.to(device)
    if isinstance(images, (list, tuple)):
        images = np.stack([np.asarray(im) for im in images])
    array = np.asarray(images)
    if array.dtype == np.uint8:
        return torch.from_numpy(np.ascontiguousarray(array)).movedim(-1, -3).float().div(255.0).to(device)
    return torch.as_tensor(array, dtype=torch.float32, device=device)


def propose_frames(
    images: Any, count: int, width: int, height: int, who: str, device: torch.device | str = "cpu"
) -> torch.Tensor:
    """propose() input (one image or a stack, tensor or uint8 array) → checked (count, 3, H, W) tensor."""
    frames = as_frames(images, device)
    frames = frames.reshape(1, *frames.shape) if frames.ndim == 3 else frames
    check_frames(frames, width, height, who)
    if frames.shape[0] != count:
        raise HybridnavError(f"{who}: got {frames.shape[0]} images, the model takes {count}")
    return frames
