"""NoMaD (Sridhar et al., "NoMaD: Goal Masked Diffusion Policies for Navigation and Exploration", ICRA 2024),
as configured in visualnav-transformer's `train/config/nomad.yaml` (docs/facts.md).

Architecture:
- a ViNT-style encoder (baselines/vint.py; the token helpers both use are hybridnav.models.tokens) of size 256,
  with GroupNorm in place of BatchNorm in both EfficientNet-B0s: tokens of the P = 3 context frames, the
  current frame and the goal (current + goal stacked on channels), sinusoidal positions, a 4-layer pre-norm
  Transformer (4 heads, FF ×4);
- goal masking: with the goal masked no token attends to the goal token, and the encoding is the mean of
  the other P + 1 output tokens; without, the mean of all P + 2;
- a distance head on the encoding (256 → 64 → 16 → 1, ReLU), as NoMaD's DenseNetwork (hidden widths kept ≥ 16
  at narrower encodings);
- a 1-D conditional U-Net (down dims [64, 128, 256], hybridnav.models.diffusion) that predicts the noise
  added to the action sequence: H = 8 (x, y) deltas in waypoint-spacing units, normalised to [−1, 1] with
  visualnav-transformer's action statistics (min (−2.5, −4), max (5, 4));
- 10 DDPM steps with the squared-cosine schedule, ε-prediction, x̂₀ clipped to [−1, 1].
Loss: α·w·MSE(distance) over the samples whose goal is not masked + (1 − α)·masked MSE(ε̂, ε) over the
samples with action labels, α = 1e-4 and w = 1 as published; each training sample's goal is masked with
probability 0.5. NoMaD predicts no heading (learn_angle: False): (cos, sin) of a waypoint is the direction of
the step that reaches it. The published model is pretrained on a large multi-robot data set and supervises
actions for goals 3–20 steps away; here it trains from scratch on this project's samples, with their action
mask (2 < d < 10) like every other model, at the Dual-BEV paper's 128×96 instead of 96×96.

`propose`: K candidates are K diffusion samples. With a goal image the encoding is goal-conditioned and every
candidate carries the predicted temporal distance to that goal. With goal=None the goal is masked
(exploration): there is no goal to measure a distance to, so every candidate's distance is 0 and a selector
ranks them on the map and the goal direction alone. The K samples go through each of the 10 denoising steps
as one batch: 10 U-Net calls per decision whatever K is. Observation tokens are kept by frame id, as ViNT's.
gnss_offset is NaN (not predicted). Sampling uses the global torch RNG, so seed_everything(seed) makes it
repeatable.
"""

from __future__ import annotations

from collections.abc import Hashable, Sequence
from typing import Annotated, Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from hybridnav.errors import HybridnavError
from hybridnav.interfaces import LearnedLocalModel
from hybridnav.lru import LRUCache
from hybridnav.models.diffusion import ConditionalUNet1D, DDPMSchedule
from hybridnav.models.efficientnet import EfficientNetEncoder
from hybridnav.models.export import ExportableModule
from hybridnav.models.heads import DistanceHead, DistanceMean, DistanceStd, masked_mse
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

# visualnav-transformer's data_config.yaml action_stats: per-step (x, y) deltas in waypoint-spacing units.
ACTION_MIN = (-2.5, -4.0)
ACTION_MAX = (5.0, 4.0)


@checked
class NoMaD(ExportableModule, nn.Module, LearnedLocalModel):
    """Goal-masked ViNT encoder + distance head + diffusion action head: explores and reaches goals."""

    def __init__(
        self,
        context_size: Annotated[int, Range(ge=0, le=100, why="past frames per decision")] = 3,
        horizon: Annotated[int, Range(ge=1, le=64, why="waypoints per candidate")] = 8,
        width_mult: WidthMult = 1.0,
        depth_mult: DepthMult = 1.0,
        head_channels: Count = 1280,
        encoding_size: Count = 256,
        num_layers: Layers = 4,
        num_heads: Heads = 4,
        ff_factor: FFFactor = 4,
        dropout: Fraction = 0.1,
        down_dims: Sequence[int] = (64, 128, 256),
        step_embedding: Count = 256,
        diffusion_steps: Annotated[int, Range(ge=1, le=1000, why="denoising U-Net calls per decision")] = 10,
        goal_mask_prob: Fraction = 0.5,
        alpha: Fraction = 1e-4,
        distance_weight: Positive = 1.0,
        distance_mean: DistanceMean = 0.0,
        distance_std: DistanceStd = 1.0,
        waypoint_spacing: Positive = 0.25,
        image_width: ImageSize = 128,
        image_height: ImageSize = 96,
        cache_size: NonNegativeInt = 16,
    ) -> None:
        super().__init__()
        down_dims = [int(d) for d in down_dims]
        self._config = constructor_kwargs(locals())
        self.token_cache: LRUCache[Hashable, torch.Tensor] = LRUCache(cache_size)
        if not down_dims or min(down_dims) < 1:
            raise HybridnavError(f"nomad: down_dims must be one or more positive widths, got {down_dims}")
        multiple = 2 ** (len(down_dims) - 1)
        if horizon % multiple:
            raise HybridnavError(
                f"nomad: horizon {horizon} must divide by {multiple}: the U-Net halves the sequence at each of "
                f"its {len(down_dims) - 1} down steps (down_dims {down_dims}); use horizon="
                f"{horizon + multiple - horizon % multiple}"
            )
        self.context_size, self.horizon = context_size, horizon
        self.goal_mask_prob, self.alpha, self.distance_weight = goal_mask_prob, alpha, distance_weight
        self.waypoint_spacing = waypoint_spacing
        self.image_width, self.image_height = image_width, image_height
        self.obs_encoder = EfficientNetEncoder(1, width_mult, depth_mult, head_channels, norm="group")
        self.goal_encoder = EfficientNetEncoder(2, width_mult, depth_mult, head_channels, norm="group")
        self.compress_obs = nn.Linear(self.obs_encoder.out_dim, encoding_size)
        self.compress_goal = nn.Linear(self.goal_encoder.out_dim, encoding_size)
        self.transformer = TokenTransformer(encoding_size, context_size + 2, num_layers, num_heads, ff_factor, dropout)
        # NoMaD's DenseNetwork: E → E/4 → E/16 → 1; below the published E = 256 its hidden widths stay ≥ 16, since
        # a 2-unit ReLU layer (E = 32) dies easily and leaves the distance constant.
        hidden = (max(16, encoding_size // 4), max(16, encoding_size // 16))
        self.distance_net = nn.Sequential(
            nn.Linear(encoding_size, hidden[0]),
            nn.ReLU(),
            nn.Linear(hidden[0], hidden[1]),
            nn.ReLU(),
            DistanceHead(hidden[1], distance_mean, distance_std),
        )
        self.noise_net = ConditionalUNet1D(2, encoding_size, down_dims, step_embedding)
        self.schedule = DDPMSchedule(diffusion_steps)
        self.register_buffer("action_min", torch.tensor(ACTION_MIN), persistent=False)
        self.register_buffer("action_max", torch.tensor(ACTION_MAX), persistent=False)

    def config(self) -> dict[str, Any]:
        return dict(self._config)

    def weights_changed(self) -> None:  # cached tokens came from the old weights too
        super().weights_changed()
        clear_tokens(self)

    # The vision encoder: tokens, then the Transformer and the (masked) mean over its outputs.
    def fuse(self, tokens: torch.Tensor, goal_masked: torch.Tensor) -> torch.Tensor:
        """tokens (B, P+2, E) with the goal last, goal_masked (B,) 1 = masked → encoding (B, E)."""
        keep = torch.ones(tokens.shape[:2], dtype=tokens.dtype, device=tokens.device)
        keep = torch.cat([keep[:, :-1], 1.0 - goal_masked.to(tokens.dtype)[:, None]], dim=1)
        out = self.transformer(tokens, keep)
        return (out * keep[..., None]).sum(dim=1) / keep.sum(dim=1, keepdim=True)

    def distance(self, encoding: torch.Tensor) -> torch.Tensor:
        return self.distance_net(encoding)

    def _encode_batch(self, batch: dict[str, Any], goal_masked: torch.Tensor) -> torch.Tensor:
        distinct, where, goal_stack = split_frames(
            batch, self.context_size, self.image_width, self.image_height, "nomad"
        )
        obs_tokens = self.compress_obs(self.obs_encoder(distinct))[where]
        tokens = torch.cat([obs_tokens, self.compress_goal(self.goal_encoder(goal_stack))[:, None]], dim=1)
        return self.fuse(tokens, goal_masked)

    # Actions ↔ the diffusion's [−1, 1] space.
    def normalise_actions(self, waypoints: torch.Tensor) -> torch.Tensor:
        """Metric waypoints (B, H, ≥2) → per-step deltas in spacing units, scaled to [−1, 1] (B, H, 2)."""
        xy = waypoints[..., :2].float() / self.waypoint_spacing
        deltas = torch.diff(xy, dim=1, prepend=torch.zeros_like(xy[:, :1]))
        return (deltas - self.action_min) / (self.action_max - self.action_min) * 2.0 - 1.0

    def waypoints_from(self, sample: torch.Tensor) -> torch.Tensor:
        """[−1, 1] deltas (K, H, 2) → metric waypoints (K, H, 4): x, y summed, (cos, sin) along each step."""
        deltas = (sample.clamp(-1.0, 1.0) + 1.0) / 2.0 * (self.action_max - self.action_min) + self.action_min
        xy = torch.cumsum(deltas, dim=1) * self.waypoint_spacing
        heading = F.normalize(deltas, dim=-1)
        still = deltas.norm(dim=-1, keepdim=True) < 1e-6  # no motion: no direction, keep facing forward
        heading = torch.where(still, torch.tensor([1.0, 0.0], device=sample.device), heading)
        return torch.cat([xy, heading], dim=-1)

    def loss(self, batch: dict[str, Any]) -> tuple[torch.Tensor, dict[str, float]]:
        b = batch["current_idx"].shape[0]
        device = batch["frames"].device
        goal_masked = (torch.rand(b, device=device) < self.goal_mask_prob).float()
        encoding = self._encode_batch(batch, goal_masked)
        seen = 1.0 - goal_masked  # the distance is only defined to a goal the encoder saw
        dist_err = (self.distance(encoding) - batch["distance"].float()).pow(2)
        dist_loss = (dist_err * seen).sum() / seen.sum().clamp(min=1.0)
        x0 = self.normalise_actions(batch["waypoints"])
        noise = torch.randn_like(x0)
        t = torch.randint(0, self.schedule.steps, (b,), device=device)
        eps = self.noise_net(self.schedule.add_noise(x0, noise, t), t, encoding)
        diffusion_loss = masked_mse(eps, noise, batch["action_mask"].float())
        loss = self.alpha * self.distance_weight * dist_loss + (1.0 - self.alpha) * diffusion_loss
        return loss, {"distance_mse": float(dist_loss.detach()), "diffusion_mse": float(diffusion_loss.detach())}

    def predict_distance(self, batch: dict[str, Any]) -> torch.Tensor:
        goal_seen = torch.zeros(batch["current_idx"].shape[0], device=batch["frames"].device)
        return self.distance(self._encode_batch(batch, goal_seen))

    def deploy_parts(self) -> dict[str, tuple[nn.Module, nn.Module | None]]:
        return {
            "obs": (nn.Sequential(self.obs_encoder, self.compress_obs), None),
            "goal": (nn.Sequential(self.goal_encoder, self.compress_goal), None),
            "fuse": (_Fuse(self), None),
            "denoise": (self.noise_net, None),
        }

    def deploy_examples(self) -> dict[str, tuple[torch.Tensor, ...]]:
        size = (self.image_height, self.image_width)
        e = self.compress_obs.out_features
        return {
            "obs": (torch.zeros(1, 3, *size),),
            "goal": (torch.zeros(1, 6, *size),),
            "fuse": (torch.zeros(1, self.context_size + 2, e), torch.zeros(1)),
            "denoise": (torch.zeros(1, self.horizon, 2), torch.zeros(1), torch.zeros(1, e)),
        }

    @torch.no_grad()
    def sample_actions(self, encoding: torch.Tensor, num_samples: int) -> torch.Tensor:
        """`num_samples` denoised action sequences (K, H, 2) in [−1, 1] for one encoding (1, E): the K
        samples share each of the schedule's U-Net calls."""
        cond = encoding.expand(num_samples, -1).contiguous()
        x = torch.randn(num_samples, self.horizon, 2, device=encoding.device)
        for t in reversed(range(self.schedule.steps)):
            steps = torch.full((num_samples,), float(t), device=encoding.device)  # float: exported graphs take float
            x = self.schedule.step(self.run_part("denoise", x, steps, cond), t, x)
        return x

    def _decision_encoding(self, decision: DecisionInput) -> torch.Tensor:
        """The fused encoding (1, E) of one decision: goal-conditioned with a goal image, goal-masked without."""
        obs, goal_stack = propose_inputs(self, decision, "nomad")
        obs_tokens = cached_tokens(self.token_cache, obs, decision.frame_ids, lambda f: self.run_part("obs", f))[None]
        if goal_stack is None:  # goal masked: its token is never attended to, so any value does
            goal_token, masked = torch.zeros_like(obs_tokens[:, :1]), torch.ones(1, device=obs.device)
        else:
            goal_token, masked = self.run_part("goal", goal_stack)[:, None], torch.zeros(1, device=obs.device)
        return self.run_part("fuse", torch.cat([obs_tokens, goal_token], dim=1), masked)

    @torch.no_grad()
    def propose(self, decision: DecisionInput, num_candidates: int) -> Candidates:
        """K diffusion samples, goal-conditioned with a goal image, goal-masked without (see the module docstring)."""
        if num_candidates < 1:
            raise HybridnavError(f"nomad.propose: num_candidates must be >= 1, got {num_candidates}")
        with self.evaluating():
            encoding = self._decision_encoding(decision)
            sample = self.sample_actions(encoding, num_candidates)
            if decision.goal is None:
                distance = torch.zeros(num_candidates)
            else:
                distance = self.distance(encoding).expand(num_candidates)
        return Candidates(
            waypoints=self.waypoints_from(sample).cpu().numpy().astype(np.float64),
            distance=distance.cpu().numpy().astype(np.float64),
            gnss_offset=np.full((num_candidates, 2), np.nan),
        )

    @torch.no_grad()
    def goal_distance(self, decision: DecisionInput) -> float:
        """The temporal distance to decision.goal without sampling actions. Topological localisation asks it of
        every node in its window and samples actions for the subgoal only, as navigate.py runs NoMaD's distance
        head alone over the nodes (hybridnav.nav.topomap.DistanceToGoal)."""
        if decision.goal is None:
            raise HybridnavError("nomad.goal_distance: the decision has no goal image; give DecisionInput.goal")
        with self.evaluating():
            return float(self.distance(self._decision_encoding(decision)).reshape(-1)[0])


class _Fuse(nn.Module):
    """NoMaD.fuse as a module, the form an exported part takes."""

    def __init__(self, model: NoMaD) -> None:
        super().__init__()
        self.model = model

    def forward(self, tokens: torch.Tensor, goal_masked: torch.Tensor) -> torch.Tensor:
        return self.model.fuse(tokens, goal_masked)
