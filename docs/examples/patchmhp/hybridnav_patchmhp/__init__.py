"""PatchMHP, the learned-model example of docs/plugins.md: a small patch Transformer with multi-hypothesis
waypoint heads, trained, scored and driven by hybridnav with no edit to hybridnav.

The current view and the goal image are stacked on channels and cut into patches; one Transformer layer
mixes the patch tokens; their mean feeds a temporal-distance head and M waypoint hypotheses. Training
scores the best hypothesis only (a multi-hypothesis loss), so the M heads learn different ways forward.
Without a goal image (exploration) the goal channels are zeros, an input the model also sees in training:
each sample's goal is dropped with probability `goal_dropout`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from hybridnav.errors import HybridnavError
from hybridnav.interfaces import LearnedLocalModel
from hybridnav.models.heads import check_frames, propose_frames
from hybridnav.types import Candidates, DecisionInput


class PatchMHP(nn.Module, LearnedLocalModel):
    context_size = 0  # past frames the stack and the trainer hand us: none, only the current view
    # Per-profile constructor kwargs (hybridnav train --profile NAME), next to the class as the built-ins'
    # are in hybridnav/train/profiles.py; `tiny` falls back to `quick`, a profile not named gets the defaults.
    profiles = {"quick": {"width": 16}, "cpu": {"width": 32}}

    def __init__(
        self,
        width: int = 64,
        hypotheses: int = 4,
        horizon: int = 5,
        patch: int = 8,
        goal_dropout: float = 0.25,
        waypoint_spacing: float = 0.25,
        image_width: int = 128,  # `hybridnav train` sets both to the size it reads the frames at
        image_height: int = 96,
    ) -> None:
        super().__init__()
        if image_width % patch or image_height % patch or width % 4:
            raise HybridnavError(
                f"patch-mhp: image {image_width}×{image_height} must divide into {patch}-pixel patches and "
                f"width {width} by 4 heads"
            )
        self._config = {k: v for k, v in locals().items() if k not in ("self", "__class__")}
        self.hypotheses, self.horizon, self.goal_dropout = hypotheses, horizon, goal_dropout
        self.waypoint_spacing = waypoint_spacing
        self.image_width, self.image_height = image_width, image_height
        self.embed = nn.Conv2d(6, width, patch, stride=patch)  # current + goal: one token per patch
        self.position = nn.Parameter(torch.zeros(1, (image_width // patch) * (image_height // patch), width))
        layer = nn.TransformerEncoderLayer(width, 4, 2 * width, dropout=0.0, batch_first=True)
        self.mix = nn.TransformerEncoder(layer, 1, enable_nested_tensor=False)
        self.distance_head = nn.Linear(width, 1)
        self.waypoint_head = nn.Linear(width, hypotheses * horizon * 2)

    def config(self) -> dict[str, Any]:
        return dict(self._config)  # saved beside the weights: a checkpoint rebuilds the model from it

    def forward(self, current: torch.Tensor, goal: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """current, goal (B, 3, H, W) → distance (B,) in steps, hypotheses (B, M, horizon, 2) in spacing units."""
        tokens = self.embed(torch.cat([current, goal], dim=1)).flatten(2).transpose(1, 2) + self.position
        z = self.mix(tokens).mean(dim=1)
        distance = 10.0 + 5.0 * self.distance_head(z).squeeze(-1)  # a normalised head: labels are 0..20 steps
        steps = self.waypoint_head(z).reshape(-1, self.hypotheses, self.horizon, 2)
        return distance, torch.cumsum(steps, dim=2)  # per-step moves summed into waypoints

    def _images(self, batch: dict[str, Any]) -> tuple[torch.Tensor, torch.Tensor]:
        frames = batch["frames"]  # every distinct frame once; samples point into it with *_idx
        check_frames(frames, self.image_width, self.image_height, "patch-mhp")
        return frames[batch["current_idx"]], frames[batch["goal_idx"]]

    def loss(self, batch: dict[str, Any]) -> tuple[torch.Tensor, dict[str, float]]:
        current, goal = self._images(batch)
        shown = (torch.rand(len(current), device=current.device) >= self.goal_dropout).float()
        distance, hyps = self(current, goal * shown[:, None, None, None])
        # The distance is to the goal image: score it only where the model saw one.
        dist_loss = ((distance - batch["distance"]).pow(2) * shown).sum() / shown.sum().clamp(min=1.0)
        target = batch["waypoints"][:, None, :, :2] / self.waypoint_spacing  # (B, 1, horizon, 2)
        best = (hyps - target).pow(2).mean(dim=(2, 3)).min(dim=1).values  # the best hypothesis per sample
        mask = batch["action_mask"]  # 1 where the sample has action labels (goal 3..9 steps ahead)
        action_loss = (best * mask).sum() / mask.sum().clamp(min=1.0)
        loss = 0.05 * dist_loss + action_loss
        return loss, {"distance_mse": float(dist_loss.detach()), "best_of_m_mse": float(action_loss.detach())}

    def predict_distance(self, batch: dict[str, Any]) -> torch.Tensor:
        current, goal = self._images(batch)
        return self(current, goal)[0]

    @torch.no_grad()
    def propose(self, decision: DecisionInput, num_candidates: int) -> Candidates:
        """min(K, M) candidates, one per hypothesis: fewer than K is allowed, selectors take what they get.
        Without a goal image the distance is 0 for each (there is no goal to measure it to)."""
        device = self.position.device
        current = propose_frames(decision.current, 1, self.image_width, self.image_height, "patch-mhp", device)
        if decision.goal is None:
            goal = torch.zeros_like(current)
        else:
            goal = propose_frames(decision.goal, 1, self.image_width, self.image_height, "patch-mhp goal", device)
        was_training = self.training
        self.eval()
        distance, hyps = self(current, goal)
        self.train(was_training)
        k = min(num_candidates, self.hypotheses)
        xy = hyps[0, :k] * self.waypoint_spacing  # metres, robot frame (x forward, y left)
        moves = torch.diff(xy, dim=1, prepend=torch.zeros_like(xy[:, :1]))
        heading = F.normalize(moves, dim=-1)  # (cos, sin) along each step
        waypoints = torch.cat([xy, heading], dim=-1).cpu().numpy().astype(np.float64)
        d = np.zeros(k) if decision.goal is None else np.full(k, float(distance[0]))
        return Candidates(waypoints=waypoints, distance=d, gnss_offset=np.full((k, 2), np.nan))
