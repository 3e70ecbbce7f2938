"""ViKiNG's local model (Shah & Levine, "ViKiNG: Vision-Based Kilometer-Scale Navigation with
Geographic Hints", RSS 2022), reproduced from the paper's description because no code was released.

What the paper fixes, and this follows:
- the CURRENT observation only (no context frames);
- a latent goal model with an information bottleneck: the goal image (with the current view) is
  encoded into a Gaussian posterior q(z | o_w, o_t), regularised by KL to the prior N(0, I); the
  decoder predicts the temporal distance, the actions and the GNSS offset to the goal from
  (o_t, z). Sampling the prior at deployment proposes subgoals when there is no goal image, which
  is how ViKiNG explores toward a GPS goal.
What the paper leaves open, and is chosen here:
- encoders: the same MobileNetV2-style trunk as GNM (hybridnav.models.mobilenet), so the Table I
  comparison isolates context and the BEV lift rather than the trunk;
- loss weights as GNM's (α = 0.5: 0.005·MSE(distance) + 0.5·(masked MSE(actions) + MSE(offset)))
  plus β·KL with β = 1e-3, so the three models are trained on comparable objectives;
- GNSS offsets are scaled by offset_scale (5 m) so their error has the size of a waypoint error.
The overhead-map heuristic of ViKiNG's planner is the `heuristic` selector in planners/.
"""

from __future__ import annotations

from typing import Annotated, Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from hybridnav.errors import HybridnavError
from hybridnav.interfaces import LearnedLocalModel
from hybridnav.models.export import ExportableModule
from hybridnav.models.heads import (
    DistanceHead,
    DistanceMean,
    DistanceStd,
    actions_from_raw,
    check_frames,
    masked_mse,
    propose_frames,
    waypoint_targets,
)
from hybridnav.models.mobilenet import MobileNetEncoder
from hybridnav.models.vib import GaussianLatent, kl_to_standard_normal
from hybridnav.schema import (
    Count,
    Fraction,
    ImageSize,
    NonNegative,
    Positive,
    Range,
    WidthMult,
    checked,
    constructor_kwargs,
)
from hybridnav.types import Candidates, DecisionInput


@checked
class ViKiNG(ExportableModule, nn.Module, LearnedLocalModel):
    """Current view + latent goal → temporal distance, waypoints, GNSS offset."""

    context_size = 0  # ViKiNG sees only the current observation

    def __init__(
        self,
        horizon: Annotated[int, Range(ge=1, le=100, why="waypoints per candidate")] = 5,
        width_mult: WidthMult = 1.0,
        last_channel: Count = 1280,
        encoding_size: Count = 512,
        latent_dim: Count = 64,
        hidden_size: Count = 256,
        beta: NonNegative = 1e-3,
        alpha: Fraction = 0.5,
        distance_weight: Positive = 1e-2,
        distance_mean: DistanceMean = 0.0,
        distance_std: DistanceStd = 1.0,
        waypoint_spacing: Positive = 0.25,
        offset_scale: Positive = 5.0,
        image_width: ImageSize = 128,
        image_height: ImageSize = 96,
    ) -> None:
        super().__init__()
        self._config = constructor_kwargs(locals())
        self.horizon, self.beta, self.alpha = horizon, beta, alpha
        self.distance_weight = distance_weight
        self.waypoint_spacing, self.offset_scale = waypoint_spacing, offset_scale
        self.image_width, self.image_height = image_width, image_height
        self.obs_encoder = MobileNetEncoder(1, width_mult, last_channel)
        self.goal_encoder = MobileNetEncoder(2, width_mult, last_channel)  # current + goal stacked
        self.compress_obs = nn.Sequential(nn.Linear(self.obs_encoder.out_dim, encoding_size), nn.ReLU())
        self.compress_goal = nn.Sequential(nn.Linear(self.goal_encoder.out_dim, encoding_size), nn.ReLU())
        self.latent = GaussianLatent(encoding_size, latent_dim)
        self.decoder = nn.Sequential(
            nn.Linear(encoding_size + latent_dim, hidden_size),
            nn.ReLU(),
            nn.Linear(hidden_size, hidden_size),
            nn.ReLU(),
        )
        self.distance_head = DistanceHead(hidden_size, distance_mean, distance_std)
        self.action_head = nn.Linear(hidden_size, horizon * 4)
        self.offset_head = nn.Linear(hidden_size, 2)  # MLP layers keep PyTorch's default init, like GNM's

    def config(self) -> dict[str, Any]:
        return dict(self._config)

    def deploy_parts(self) -> dict[str, tuple[nn.Module, nn.Module | None]]:
        return {
            "obs": (nn.Sequential(self.obs_encoder, self.compress_obs), None),
            "goal": (nn.Sequential(self.goal_encoder, self.compress_goal), self.latent),
        }

    def deploy_examples(self) -> dict[str, tuple[torch.Tensor, ...]]:
        size = (self.image_height, self.image_width)
        return {"obs": (torch.zeros(1, 3, *size),), "goal": (torch.zeros(1, 6, *size),)}

    def posterior(self, current: torch.Tensor, goal: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(z, mu, logvar) of q(z | goal, current); z is mu in eval mode."""
        return self.latent(self.compress_goal(self.goal_encoder(torch.cat([current, goal], dim=1))))

    def decode(self, obs_feat: torch.Tensor, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """→ distance (B,), actions (B, H, 4) in spacing units, offset (B, 2) in offset_scale units."""
        h = self.decoder(torch.cat([obs_feat, z], dim=1))
        return (
            self.distance_head(h),
            actions_from_raw(self.action_head(h), self.horizon),
            self.offset_head(h),
        )

    def _inputs(self, batch: dict[str, Any]) -> tuple[torch.Tensor, torch.Tensor]:
        frames = batch["frames"]
        check_frames(frames, self.image_width, self.image_height, "viking")
        return frames[batch["current_idx"]], frames[batch["goal_idx"]]

    def loss(self, batch: dict[str, Any]) -> tuple[torch.Tensor, dict[str, float]]:
        current, goal = self._inputs(batch)
        z, mu, logvar = self.posterior(current, goal)
        distance, actions, offset = self.decode(self.compress_obs(self.obs_encoder(current)), z)
        dist_loss = F.mse_loss(distance, batch["distance"].float())
        action_loss = masked_mse(
            actions, waypoint_targets(batch["waypoints"], self.waypoint_spacing), batch["action_mask"].float()
        )
        # A negative's goal is on another trajectory: its GNSS offset says nothing the image could show.
        offset_loss = masked_mse(
            offset, batch["gnss_offset"].float() / self.offset_scale, (~batch["negative"].bool()).float()
        )
        kl = kl_to_standard_normal(mu, logvar)
        loss = (
            self.alpha * self.distance_weight * dist_loss
            + (1.0 - self.alpha) * (action_loss + offset_loss)
            + self.beta * kl
        )
        return loss, {
            "distance_mse": float(dist_loss.detach()),
            "action_mse": float(action_loss.detach()),
            "offset_mse": float(offset_loss.detach()),
            "kl": float(kl.detach()),
        }

    def predict_distance(self, batch: dict[str, Any]) -> torch.Tensor:
        current, goal = self._inputs(batch)
        _, mu, _ = self.posterior(current, goal)
        return self.decode(self.compress_obs(self.obs_encoder(current)), mu)[0]

    def _one_frame(self, image: Any, device: torch.device, who: str) -> torch.Tensor:
        return propose_frames(image, 1, self.image_width, self.image_height, who, device)

    @torch.no_grad()
    def propose(self, decision: DecisionInput, num_candidates: int) -> Candidates:
        """K candidates: prior samples when goal is None (exploration), else the posterior mean first and
        K−1 posterior samples. `context` is ignored: ViKiNG conditions on the current view only.
        Sampling uses the global torch RNG, so seed_everything(seed) makes it repeatable. Frame ids and
        the scene go unused: one frame per call leaves nothing worth caching."""
        current, goal = decision.current, decision.goal
        if num_candidates < 1:
            raise HybridnavError(f"viking.propose: num_candidates must be >= 1, got {num_candidates}")
        device = next(self.parameters()).device
        cur = self._one_frame(current, device, "viking.propose current")
        with self.evaluating():
            obs_feat = self.run_part("obs", cur).expand(num_candidates, -1)
            if goal is None:
                z = self.latent.prior(num_candidates, device=device)
            else:
                goal_t = self._one_frame(goal, device, "viking.propose goal")
                _, mu, logvar = self.run_part("goal", torch.cat([cur, goal_t], dim=1))  # self.posterior, deployed
                noise = torch.randn(num_candidates, mu.shape[1], device=device)
                noise[0] = 0.0
                z = mu + noise * torch.exp(0.5 * logvar)
            distance, actions, offset = self.decode(obs_feat, z)
        waypoints = actions.cpu().numpy().astype(np.float64)
        waypoints[..., :2] *= self.waypoint_spacing
        return Candidates(
            waypoints=waypoints,
            distance=distance.cpu().numpy().astype(np.float64),
            gnss_offset=offset.cpu().numpy().astype(np.float64) * self.offset_scale,
            extras={"latent": z.cpu().numpy()},
        )
