"""ViNT (Shah et al., "ViNT: A Foundation Model for Visual Navigation", CoRL 2023), as configured in
visualnav-transformer's `train/config/vint.yaml` (docs/facts.md).

Architecture:
- observation tokens: each of the P = 5 context frames and the current frame through an EfficientNet-B0
  (3 channels, 1280 features after B0's head and the average pool) → Linear to the encoding (512);
- goal token: the current frame and the goal stacked on channels (6 channels) → a second EfficientNet-B0
  → Linear 512;
- the P + 2 tokens, with sinusoidal positions, through a 4-layer pre-norm Transformer (4 heads, FF ×4,
  GELU, dropout 0.1); the output tokens flattened → Linear 512 → 256 → 128 → 64 → 32 (ReLU each);
- heads distance Linear(32 → 1) and actions Linear(32 → H·4), x, y cumulatively summed (deltas →
  waypoints) and (cos, sin) normalised, as GNM's (hybridnav.models.heads.actions_from_raw).
Loss: GNM's, α·w·MSE(distance) + (1 − α)·masked MSE(actions), α = 0.5, w = 1e-2, actions in units of the
waypoint spacing. The trunk is the project's own EfficientNet (hybridnav.models.efficientnet), trained from
scratch on this project's data, where the published model is pretrained on a large multi-robot data set;
the Dual-BEV paper's 128×96 input replaces the published 85×64, as for GNM. `encoder = "convnet"` swaps both
EfficientNets for hybridnav.models.convnet's plain CNN, as GNM's does (the cpu profile's choice).

ViNT's deployed exploration uses an image-diffusion subgoal generator, which is not reproduced here: like
GNM, this ViNT is a goal-image model. `propose` returns ONE deterministic candidate whatever K is, its
gnss_offset NaN (not predicted), and goal=None raises. NoMaD (baselines/nomad.py) is the explorer.

The context frames are encoded one by one (as published), so a training batch encodes each distinct frame
once (the shared-frame batch layout, hybridnav.interfaces.LearnedLocalModel), not once per sample, and a
decision step keeps their tokens by frame id (hybridnav.lru.LRUCache, `cache_size` frames): with a sliding context it
encodes the new frame only, plus the goal stack, which changes with every current frame.
"""

from __future__ import annotations

from collections.abc import Hashable
from typing import Annotated, Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from hybridnav.errors import HybridnavError
from hybridnav.interfaces import LearnedLocalModel
from hybridnav.lru import LRUCache
from hybridnav.models.convnet import image_encoder
from hybridnav.models.efficientnet import EfficientNetEncoder, round_channels
from hybridnav.models.export import ExportableModule
from hybridnav.models.heads import (
    DistanceHead,
    DistanceMean,
    DistanceStd,
    HeadingWeight,
    actions_from_raw,
    waypoint_loss,
)
from hybridnav.models.tokens import (
    DepthMult,
    FFFactor,
    Heads,
    Layers,
    TokenTransformer,
    cached_tokens,
    clear_tokens,
    propose_inputs,
    split_frames,
)
from hybridnav.schema import (
    Count,
    Fraction,
    ImageSize,
    NonNegativeInt,
    Positive,
    Range,
    WidthMult,
    checked,
    constructor_kwargs,
)
from hybridnav.types import Candidates, DecisionInput

MLP_WIDTHS = (256, 128, 64, 32)  # ViNT's output layers after the flattened tokens


@checked
class ViNT(ExportableModule, nn.Module, LearnedLocalModel):
    """EfficientNet tokens of the context, the current view and the goal → Transformer → distance, waypoints."""

    def __init__(
        self,
        context_size: Annotated[int, Range(ge=0, le=100, why="past frames per decision")] = 5,
        horizon: Annotated[int, Range(ge=1, le=100, why="waypoints per candidate")] = 5,
        width_mult: WidthMult = 1.0,
        depth_mult: DepthMult = 1.0,
        head_channels: Count = 1280,
        encoding_size: Count = 512,
        num_layers: Layers = 4,
        num_heads: Heads = 4,
        ff_factor: FFFactor = 4,
        dropout: Fraction = 0.1,
        alpha: Fraction = 0.5,
        distance_weight: Positive = 1e-2,
        distance_mean: DistanceMean = 0.0,
        distance_std: DistanceStd = 1.0,
        waypoint_spacing: Positive = 0.25,
        image_width: ImageSize = 128,
        image_height: ImageSize = 96,
        cache_size: NonNegativeInt = 16,
        encoder: str = "published",
        heading_weight: HeadingWeight = 1.0,
    ) -> None:
        super().__init__()
        self._config = constructor_kwargs(locals())
        self.token_cache: LRUCache[Hashable, torch.Tensor] = LRUCache(cache_size)
        self.context_size, self.horizon = context_size, horizon
        self.alpha, self.distance_weight, self.heading_weight = alpha, distance_weight, heading_weight
        self.waypoint_spacing = waypoint_spacing
        self.image_width, self.image_height = image_width, image_height
        self.obs_encoder, self.goal_encoder = (  # one frame; the current frame and the goal stacked
            image_encoder(
                "vint",
                encoder,
                lambda k: EfficientNetEncoder(k, width_mult, depth_mult, head_channels),
                n,
                width_mult,
                round_channels(head_channels, width_mult),
            )
            for n in (1, 2)
        )
        self.compress_obs = nn.Linear(self.obs_encoder.out_dim, encoding_size)
        self.compress_goal = nn.Linear(self.goal_encoder.out_dim, encoding_size)
        tokens = context_size + 2
        self.transformer = TokenTransformer(encoding_size, tokens, num_layers, num_heads, ff_factor, dropout)
        widths = (tokens * encoding_size, encoding_size, *MLP_WIDTHS)
        self.mlp = nn.Sequential(*(m for a, b in zip(widths[:-1], widths[1:]) for m in (nn.Linear(a, b), nn.ReLU())))
        self.distance_head = DistanceHead(MLP_WIDTHS[-1], distance_mean, distance_std)
        self.action_head = nn.Linear(MLP_WIDTHS[-1], horizon * 4)

    def config(self) -> dict[str, Any]:
        return dict(self._config)

    def weights_changed(self) -> None:  # cached tokens came from the old weights too
        super().weights_changed()
        clear_tokens(self)

    # The decision step's parts: per-frame tokens, the goal token, and the Transformer with its heads.
    def encode_obs(self, frames: torch.Tensor) -> torch.Tensor:
        """(N, 3, H, W) → (N, E) observation tokens."""
        return self.compress_obs(self.obs_encoder(frames))

    def encode_goal(self, stack: torch.Tensor) -> torch.Tensor:
        """(B, 6, H, W) current and goal stacked → (B, E) goal tokens."""
        return self.compress_goal(self.goal_encoder(stack))

    def decode(self, tokens: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, P+2, E) tokens → distance (B,) in steps, actions (B, H, 4) in spacing units."""
        z = self.mlp(self.transformer(tokens).flatten(1))
        return self.distance_head(z), actions_from_raw(self.action_head(z), self.horizon)

    def deploy_parts(self) -> dict[str, tuple[nn.Module, nn.Module | None]]:
        return {
            "obs": (nn.Sequential(self.obs_encoder, self.compress_obs), None),
            "goal": (nn.Sequential(self.goal_encoder, self.compress_goal), None),
            "decode": (_Decoder(self), None),
        }

    def deploy_examples(self) -> dict[str, tuple[torch.Tensor, ...]]:
        size = (self.image_height, self.image_width)
        tokens = torch.zeros(1, self.context_size + 2, self.compress_obs.out_features)
        return {"obs": (torch.zeros(1, 3, *size),), "goal": (torch.zeros(1, 6, *size),), "decode": (tokens,)}

    def _forward_batch(self, batch: dict[str, Any]) -> tuple[torch.Tensor, torch.Tensor]:
        distinct, where, goal_stack = split_frames(
            batch, self.context_size, self.image_width, self.image_height, "vint"
        )
        obs_tokens = self.encode_obs(distinct)[where]  # (B, P+1, E)
        tokens = torch.cat([obs_tokens, self.encode_goal(goal_stack)[:, None]], dim=1)
        return self.decode(tokens)

    def loss(self, batch: dict[str, Any]) -> tuple[torch.Tensor, dict[str, float]]:
        distance, actions = self._forward_batch(batch)
        dist_loss = F.mse_loss(distance, batch["distance"].float())
        action_loss = waypoint_loss(
            actions, batch["waypoints"], self.waypoint_spacing, batch["action_mask"].float(), self.heading_weight
        )
        loss = self.alpha * self.distance_weight * dist_loss + (1.0 - self.alpha) * action_loss
        return loss, {"distance_mse": float(dist_loss.detach()), "action_mse": float(action_loss.detach())}

    def predict_distance(self, batch: dict[str, Any]) -> torch.Tensor:
        return self._forward_batch(batch)[0]

    @torch.no_grad()
    def propose(self, decision: DecisionInput, num_candidates: int) -> Candidates:
        """One deterministic candidate toward the goal image (see the module docstring for why one)."""
        if decision.goal is None:
            raise HybridnavError(
                "vint: goal=None asks for exploration, which this ViNT does not have (its subgoal diffusion "
                "model is not reproduced); give it a goal image, or use nomad/lbpm/viking for exploration"
            )
        obs, goal_stack = propose_inputs(self, decision, "vint")
        assert goal_stack is not None  # a goal image was given, checked above
        with self.evaluating():
            obs_tokens = cached_tokens(self.token_cache, obs, decision.frame_ids, lambda f: self.run_part("obs", f))
            tokens = torch.cat([obs_tokens[None], self.run_part("goal", goal_stack)[:, None]], dim=1)
            distance, actions = self.run_part("decode", tokens)
        waypoints = actions.cpu().numpy().astype(np.float64)
        waypoints[..., :2] *= self.waypoint_spacing
        return Candidates(
            waypoints=waypoints, distance=distance.cpu().numpy().astype(np.float64), gnss_offset=np.full((1, 2), np.nan)
        )


class _Decoder(nn.Module):
    """ViNT.decode as a module, the form an exported part takes."""

    def __init__(self, model: ViNT) -> None:
        super().__init__()
        self.model = model

    def forward(self, tokens: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.model.decode(tokens)
