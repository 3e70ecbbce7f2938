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
the Dual-BEV paper's 128×96 input replaces the published 85×64, as for GNM.

ViNT's deployed exploration uses an image-diffusion subgoal generator, which is not reproduced here: like
GNM, this ViNT is a goal-image model. `propose` returns ONE deterministic candidate whatever K is, its
gnss_offset NaN (not predicted), and goal=None raises. NoMaD (baselines/nomad.py) is the explorer.

The context frames are encoded one by one (as published), so a training batch encodes each distinct frame
once (the shared-frame batch layout, hybridnav.interfaces.LearnedLocalModel), not once per sample, and a
decision step keeps their tokens by frame id (`TokenCache`, `cache_size` frames): with a sliding context it
encodes the new frame only, plus the goal stack, which changes with every current frame.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Hashable, Sequence
from typing import Annotated, Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from hybridnav.errors import HybridnavError
from hybridnav.interfaces import LearnedLocalModel
from hybridnav.models.efficientnet import EfficientNetEncoder
from hybridnav.models.export import ExportableModule
from hybridnav.models.heads import (
    DistanceMean,
    DistanceStd,
    actions_from_raw,
    check_frames,
    masked_mse,
    propose_frames,
    waypoint_targets,
)
from hybridnav.models.tokens import TokenTransformer
from hybridnav.schema import Count, Fraction, ImageSize, NonNegativeInt, Positive, Range, WidthMult, checked
from hybridnav.types import Candidates, DecisionInput

Layers = Annotated[int, Range(ge=1, le=24, why="Transformer layers; each adds its weights and a step's time")]
Heads = Annotated[int, Range(ge=1, le=32, why="attention heads; the encoding size must divide by it")]
FFFactor = Annotated[int, Range(ge=1, le=16, why="feed-forward width as a multiple of the encoding")]
DepthMult = Annotated[float, Range(gt=0.0, le=4.0, why="EfficientNet block repeats scale with it")]
MLP_WIDTHS = (256, 128, 64, 32)  # ViNT's output layers after the flattened tokens


def split_frames(
    batch: dict[str, Any], context_size: int, width: int, height: int, who: str
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(distinct observation frames (U, 3, H, W), their index per sample (B, P+1) oldest first, goal stack
    (B, 6, H, W) of current and goal): what a per-frame token encoder reads from a shared-frame batch."""
    frames = batch["frames"]
    check_frames(frames, width, height, who)
    if batch["context_idx"].shape[1] != context_size:
        raise HybridnavError(
            f"{who}: batch has {batch['context_idx'].shape[1]} context frames, the model takes "
            f"{context_size}; build the SampleIndex with context_size={context_size}"
        )
    obs_idx = torch.cat([batch["context_idx"], batch["current_idx"][:, None]], dim=1)
    distinct, where = torch.unique(obs_idx, return_inverse=True)
    goal_stack = torch.cat([frames[batch["current_idx"]], frames[batch["goal_idx"]]], dim=1)
    return frames[distinct], where, goal_stack


class TokenCache:
    """Observation tokens by frame id, least recently used first out: a decision step with a sliding context
    window encodes its new frame only. Tokens are valid for the weights they came from; the models clear the
    cache whenever those change (ExportableModule.weights_changed)."""

    def __init__(self, size: int) -> None:
        self.size = size
        self.entries: OrderedDict[Hashable, torch.Tensor] = OrderedDict()
        self.stats = {"hits": 0, "misses": 0}

    def clear(self) -> None:
        self.entries.clear()

    def tokens(
        self, frames: torch.Tensor, ids: Sequence[Hashable] | None, encode: Callable[[torch.Tensor], torch.Tensor]
    ) -> torch.Tensor:
        """(F, E) tokens of frames (F, 3, H, W) named `ids` (None: no ids, encode them all)."""
        if ids is None or self.size == 0:
            return encode(frames)
        ids = list(ids)
        if len(ids) != len(frames):
            raise HybridnavError(f"decision: {len(ids)} frame ids for {len(frames)} frames; give one id per frame")
        missing = [i for i, k in enumerate(ids) if k not in self.entries]
        self.stats["hits"] += len(ids) - len(missing)
        self.stats["misses"] += len(missing)
        fresh = dict(zip(missing, encode(frames[missing]))) if missing else {}
        out = []
        for i, k in enumerate(ids):
            if i in fresh:
                self.entries[k] = fresh[i]
            else:
                self.entries.move_to_end(k)
            out.append(self.entries[k])
        while len(self.entries) > self.size:
            self.entries.popitem(last=False)
        return torch.stack(out)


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
    ) -> None:
        super().__init__()
        self._config = {k: v for k, v in locals().items() if k not in ("self", "__class__")}
        self.token_cache = TokenCache(cache_size)
        self.context_size, self.horizon = context_size, horizon
        self.alpha, self.distance_weight = alpha, distance_weight
        self.distance_mean, self.distance_std = distance_mean, distance_std
        self.waypoint_spacing = waypoint_spacing
        self.image_width, self.image_height = image_width, image_height
        self.obs_encoder = EfficientNetEncoder(1, width_mult, depth_mult, head_channels)
        self.goal_encoder = EfficientNetEncoder(2, width_mult, depth_mult, head_channels)  # current + goal
        self.compress_obs = nn.Linear(self.obs_encoder.out_dim, encoding_size)
        self.compress_goal = nn.Linear(self.goal_encoder.out_dim, encoding_size)
        tokens = context_size + 2
        self.transformer = TokenTransformer(encoding_size, tokens, num_layers, num_heads, ff_factor, dropout)
        widths = (tokens * encoding_size, encoding_size, *MLP_WIDTHS)
        self.mlp = nn.Sequential(*(m for a, b in zip(widths[:-1], widths[1:]) for m in (nn.Linear(a, b), nn.ReLU())))
        self.distance_head = nn.Linear(MLP_WIDTHS[-1], 1)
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
        distance = self.distance_mean + self.distance_std * self.distance_head(z).squeeze(-1)
        return distance, actions_from_raw(self.action_head(z), self.horizon)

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
        action_loss = masked_mse(
            actions, waypoint_targets(batch["waypoints"], self.waypoint_spacing), batch["action_mask"].float()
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
        with self.evaluating():
            obs_tokens = self.token_cache.tokens(obs, decision.frame_ids, lambda f: self.run_part("obs", f))
            tokens = torch.cat([obs_tokens[None], self.run_part("goal", goal_stack)[:, None]], dim=1)
            distance, actions = self.run_part("decode", tokens)
        waypoints = actions.cpu().numpy().astype(np.float64)
        waypoints[..., :2] *= self.waypoint_spacing
        return Candidates(
            waypoints=waypoints, distance=distance.cpu().numpy().astype(np.float64), gnss_offset=np.full((1, 2), np.nan)
        )


def clear_tokens(model: nn.Module) -> None:
    """Empty a model's TokenCache, if it has one yet (weights change during construction too)."""
    cache = model.__dict__.get("token_cache")
    if cache is not None:
        cache.clear()


class _Decoder(nn.Module):
    """ViNT.decode as a module, the form an exported part takes."""

    def __init__(self, model: ViNT) -> None:
        super().__init__()
        self.model = model

    def forward(self, tokens: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.model.decode(tokens)


def propose_inputs(model: Any, decision: DecisionInput, who: str) -> tuple[torch.Tensor, torch.Tensor | None]:
    """(context + current frames (P+1, 3, H, W) oldest first, current and goal stacked (1, 6, H, W), or None
    without a goal) from one decision, checked against the model's image size and context."""
    device = next(model.parameters()).device
    w, h = model.image_width, model.image_height
    parts = [propose_frames(decision.current, 1, w, h, f"{who}.propose current", device)]
    if model.context_size:
        parts.insert(0, propose_frames(decision.context, model.context_size, w, h, f"{who}.propose context", device))
    obs = torch.cat(parts)
    if decision.goal is None:
        return obs, None
    goal = propose_frames(decision.goal, 1, w, h, f"{who}.propose goal", device)
    return obs, torch.cat([obs[-1:], goal], dim=1)
