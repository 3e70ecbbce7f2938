"""GNM (Shah et al., "GNM: A General Navigation Model to Drive Any Robot", 2023), as published.

Architecture (drive-any-robot / visualnav-transformer `models/gnm/gnm.py`; docs/facts.md):
- observation branch: context (P = 5) + current frames stacked on channels (18 ch) → MobileNetV2
  → 1280 → Linear 1024 + ReLU;
- goal branch: the same 6 frames + the goal (21 ch) → MobileNetV2 → 1280 → 1024 → 1024 (ReLU each);
- trunk 2048 → 256 → 32 (ReLU), heads distance Linear(32→1) and actions Linear(32→H·4), with
  x, y cumulatively summed (deltas → waypoints) and (cos, sin) normalised to unit length.
Loss: α·1e-2·MSE(distance) + (1−α)·masked MSE(actions), α = 0.5, actions in units of the
metric waypoint spacing (0.25 m), as GNM normalises them. Only the input size differs from the
published configs (128×96 instead of 85×64), as the Dual-BEV paper did for all models.

`encoder = "convnet"` swaps both MobileNetV2s for hybridnav.models.convnet's plain CNN, as wide at its output
(last_channel): the cpu profile's choice, because at its sizes MobileNetV2 never learned to steer.

GNM is deterministic and always needs a goal image: it has no exploration mode and predicts no
GNSS offset. `propose` therefore returns ONE candidate whatever K is (K copies would pretend a
choice the selector does not have), its gnss_offset is NaN (not predicted), and goal=None raises.
"""

from __future__ import annotations

from typing import Annotated, Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from hybridnav.data.batch import gather
from hybridnav.errors import HybridnavError
from hybridnav.interfaces import LearnedLocalModel
from hybridnav.models.convnet import image_encoder
from hybridnav.models.export import ExportableModule
from hybridnav.models.heads import (
    DistanceHead,
    DistanceMean,
    DistanceStd,
    HeadingWeight,
    actions_from_raw,
    check_frames,
    propose_frames,
    waypoint_loss,
)
from hybridnav.models.mobilenet import MobileNetEncoder
from hybridnav.schema import Count, Fraction, ImageSize, Positive, Range, WidthMult, checked, constructor_kwargs
from hybridnav.types import Candidates, DecisionInput


@checked
class GNM(ExportableModule, nn.Module, LearnedLocalModel):
    """Stacked-frame goal-conditioned distance and action model."""

    def __init__(
        self,
        context_size: Annotated[int, Range(ge=0, le=100, why="past frames per decision")] = 5,
        horizon: Annotated[int, Range(ge=1, le=100, why="waypoints per candidate")] = 5,
        width_mult: WidthMult = 1.0,
        last_channel: Count = 1280,
        obs_encoding_size: Count = 1024,
        goal_encoding_size: Count = 1024,
        alpha: Fraction = 0.5,
        distance_weight: Positive = 1e-2,
        distance_mean: DistanceMean = 0.0,
        distance_std: DistanceStd = 1.0,
        waypoint_spacing: Positive = 0.25,
        image_width: ImageSize = 128,
        image_height: ImageSize = 96,
        encoder: str = "published",
        heading_weight: HeadingWeight = 1.0,
    ) -> None:
        super().__init__()
        self._config = constructor_kwargs(locals())
        self.context_size = context_size
        self.horizon = horizon
        self.alpha, self.distance_weight, self.heading_weight = alpha, distance_weight, heading_weight
        self.waypoint_spacing = waypoint_spacing
        self.image_width, self.image_height = image_width, image_height
        self.obs_encoder, self.goal_encoder = (
            image_encoder(
                "gnm", encoder, lambda k: MobileNetEncoder(k, width_mult, last_channel), n, width_mult, last_channel
            )
            for n in (context_size + 1, context_size + 2)
        )
        self.compress_obs = nn.Sequential(nn.Linear(self.obs_encoder.out_dim, obs_encoding_size), nn.ReLU())
        self.compress_goal = nn.Sequential(
            nn.Linear(self.goal_encoder.out_dim, goal_encoding_size),
            nn.ReLU(),
            nn.Linear(goal_encoding_size, goal_encoding_size),
            nn.ReLU(),
        )
        self.trunk = nn.Sequential(
            nn.Linear(obs_encoding_size + goal_encoding_size, 256), nn.ReLU(), nn.Linear(256, 32), nn.ReLU()
        )
        self.distance_head = DistanceHead(32, distance_mean, distance_std)
        self.action_head = nn.Linear(32, horizon * 4)  # the MLP keeps PyTorch's default init, as published

    def config(self) -> dict[str, Any]:
        return dict(self._config)

    def deploy_parts(self) -> dict[str, tuple[nn.Module, nn.Module | None]]:
        return {"forward": (self, None)}  # one graph: both encoders and the heads

    def deploy_examples(self) -> dict[str, tuple[torch.Tensor, ...]]:
        size = (self.image_height, self.image_width)
        return {"forward": (torch.zeros(1, 3 * (self.context_size + 1), *size), torch.zeros(1, 3, *size))}

    def forward(self, obs_stack: torch.Tensor, goal: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """obs_stack (B, 3·(P+1), H, W), goal (B, 3, H, W) → distance (B,), actions (B, H, 4) in spacing units."""
        obs = self.compress_obs(self.obs_encoder(obs_stack))
        goal_feat = self.compress_goal(self.goal_encoder(torch.cat([obs_stack, goal], dim=1)))
        z = self.trunk(torch.cat([obs, goal_feat], dim=1))
        return self.distance_head(z), actions_from_raw(self.action_head(z), self.horizon)

    def _inputs(self, batch: dict[str, Any]) -> tuple[torch.Tensor, torch.Tensor]:
        check_frames(batch["frames"], self.image_width, self.image_height, "gnm")
        if batch["context_idx"].shape[1] != self.context_size:
            raise HybridnavError(
                f"gnm: batch has {batch['context_idx'].shape[1]} context frames, the model takes "
                f"{self.context_size}; build the SampleIndex with context_size={self.context_size}"
            )
        context, current, goal = gather(batch)
        return torch.cat([context.flatten(1, 2), current], dim=1), goal

    def loss(self, batch: dict[str, Any]) -> tuple[torch.Tensor, dict[str, float]]:
        distance, actions = self(*self._inputs(batch))
        dist_loss = F.mse_loss(distance, batch["distance"].float())
        action_loss = waypoint_loss(
            actions, batch["waypoints"], self.waypoint_spacing, batch["action_mask"].float(), self.heading_weight
        )
        loss = self.alpha * self.distance_weight * dist_loss + (1.0 - self.alpha) * action_loss
        return loss, {"distance_mse": float(dist_loss.detach()), "action_mse": float(action_loss.detach())}

    def predict_distance(self, batch: dict[str, Any]) -> torch.Tensor:
        return self(*self._inputs(batch))[0]

    @torch.no_grad()
    def propose(self, decision: DecisionInput, num_candidates: int) -> Candidates:
        """One deterministic candidate toward the goal image (see the module docstring for why one).
        Frame ids and the scene go unused: GNM caches nothing and reads only the frames."""
        context, current, goal = decision.context, decision.current, decision.goal
        if goal is None:
            raise HybridnavError(
                "gnm: goal=None asks for exploration, which GNM does not have (it needs a goal "
                "image); give it a goal image, or use lbpm/viking for exploration"
            )
        device = next(self.parameters()).device
        frames = torch.cat(
            [
                propose_frames(images, count, self.image_width, self.image_height, f"gnm.propose {name}", device)
                for name, images, count in (
                    ("context", context, self.context_size),
                    ("current", current, 1),
                    ("goal", goal, 1),
                )
            ]
        )
        with self.evaluating():
            distance, actions = self.run_part("forward", frames[:-1].reshape(1, -1, *frames.shape[-2:]), frames[-1:])
        waypoints = actions.cpu().numpy().astype(np.float64)
        waypoints[..., :2] *= self.waypoint_spacing
        return Candidates(
            waypoints=waypoints, distance=distance.cpu().numpy().astype(np.float64), gnss_offset=np.full((1, 2), np.nan)
        )
