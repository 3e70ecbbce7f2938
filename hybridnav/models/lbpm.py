"""LBPM, the paper's local BEV planning model: BEV perception encoder + task-driven goal decoder.

Per frame: EfficientNet trunk → LSS lift (76 depth bins, stride 8) → fast BEV pooling with the
plan precomputed for the fixed camera → 100×100×C BEV → a per-frame BEV stem (stride 4, 25×25).
The P context stems and the current one are stacked on channels and fused by a small BEV CNN
into the observation embedding. Posterior p(z | o_w, o_{t−P:t}) = GaussianLatent([goal, obs]) in
navigation mode, prior N(0, I) in exploration mode; the decoder maps (obs, z) to temporal
distance, H waypoints (x, y cumulative in metres, unit (cos, sin)) and the goal's GNSS offset
(metres, robot frame).

How the goal enters the posterior (`goal_encoder`) is the one place the paper leaves open, and it
decides whether the model learns: one module per variant in hybridnav.models.goal_encoders, "stacked"
(ViKiNG's current and goal images stacked on channels) by default; what each variant was measured to do
is in docs/training-and-table1.md. The BEV layers use GroupNorm (`bev_norm`): BatchNorm's running
statistics of mostly empty BEV grids made train- and eval-mode predictions disagree.

Loss (VIB, eq. 2 of the paper): MSE(d) + λ·(MSE(waypoints | action_mask) + MSE(gnss | positive))
+ β·KL(posterior ‖ N(0, I)) (free bits per dimension when free_bits > 0) [+ λ_depth·CE(depth bins)
with depth_supervision] [+ λ_cov·best-of-M prior decodings with coverage_samples = M, see
_coverage_loss]. Distances enter the loss divided by max_distance and GNSS offsets divided
by gnss_scale, so every term is O(1); the GNSS term skips negatives, whose goal lies on another
trajectory.

Decision step: each frame is encoded once and cached (hybridnav.models.frame_cache), and pooled straight
into the stem's 4×4 patches (pool_patchify: the patchify convolution folded into the pooling, equal up to
float summation order), so it never builds the 100×100 grid; only the recorded BEV summary needs that grid,
and it is computed only while `recording_extras`.

Deployment runtime (`set_runtime`): "torch" runs the decision step in eager PyTorch; "onnxruntime"
runs its convolutional parts (trunk and lift, BEV stem, fusion convolutions, goal encoder) as
exported ONNX graphs, built on the first step after a weight change (hybridnav.models.export).
Training always runs in torch.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import numpy as np
import torch
from torch import nn

from hybridnav.bev.grid import BEVGrid, DepthBins, feature_camera
from hybridnav.bev.lift import NORMS, LiftHead, conv_bn_act, depth_loss
from hybridnav.bev.pooling import PatchPlan, PoolPlan, bev_pool, patch_plan, pool_patchify, pool_plan
from hybridnav.camera import FrontCameraSpec
from hybridnav.errors import HybridnavError
from hybridnav.interfaces import LearnedLocalModel
from hybridnav.lru import LRUCache
from hybridnav.models.efficientnet import EfficientNetTrunk
from hybridnav.models.export import ExportableModule
from hybridnav.models.frame_cache import CachedFrame, FrameEncoder, FrameKey, frame_digest
from hybridnav.models.goal_encoders import GOAL_ENCODERS, FrameEncoding, GoalEncoderSizes, bev_fusion, split_bev_fusion
from hybridnav.models.heads import actions_from_raw, check_frames, propose_frames
from hybridnav.models.vib import GaussianLatent, kl_to_standard_normal
from hybridnav.schema import (
    Count,
    ImageSize,
    NonNegative,
    NonNegativeInt,
    Positive,
    Range,
    WidthMult,
    checked,
    constructor_kwargs,
)
from hybridnav.types import CameraModel, Candidates, DecisionInput

LIFT_STRIDE = 8
STEM_STRIDE = 4
LABELS = ("distance", "waypoints", "gnss_offset", "action_mask", "negative")


def waypoint_errors(waypoints: torch.Tensor, batch: dict[str, Any]) -> torch.Tensor:
    """Per-sample squared waypoint error (…, B), 0 where action_mask is 0; leading dimensions broadcast."""
    err = (waypoints - batch["waypoints"].to(waypoints.dtype)).pow(2).flatten(-2).mean(-1)
    return err * batch["action_mask"].to(waypoints.dtype)


@checked
class LBPM(ExportableModule, nn.Module, LearnedLocalModel):
    """Local BEV planning model (Dual-BEV Nav, section III-A)."""

    def __init__(
        self,
        context_size: Annotated[int, Range(ge=0, le=100, why="past frames per decision")] = 5,
        horizon: Annotated[int, Range(ge=1, le=100, why="waypoints per candidate")] = 5,
        latent_dim: Count = 32,
        bev_channels: Count = 64,
        width_mult: WidthMult = 1.0,
        depth_mult: WidthMult = 1.0,
        image_width: ImageSize = 128,
        image_height: ImageSize = 96,
        camera: dict[str, Any] | None = None,
        lambda_action: NonNegative = 1.0,
        beta_kl: NonNegative = 1e-3,
        depth_supervision: bool = False,
        lambda_depth: NonNegative = 1.0,
        max_distance: Positive = 20.0,
        gnss_scale: Positive = 10.0,
        embed_dim: Count = 256,
        lift_channels: Count = 128,
        fuse_channels: Count = 128,
        drop_path_rate: Annotated[float, Range(ge=0.0, lt=1.0)] = 0.0,
        trunk_weights: str | Path | None = None,
        cache_size: NonNegativeInt = 16,
        goal_encoder: str = "stacked",
        bev_norm: str = "group",
        free_bits: NonNegative = 0.0,
        coverage_samples: Annotated[int, Range(ge=0, le=1000, why="0: off; else at least 2")] = 0,
        lambda_coverage: NonNegative = 1.0,
    ) -> None:
        super().__init__()
        if goal_encoder not in GOAL_ENCODERS or bev_norm not in NORMS:
            raise HybridnavError(
                f"lbpm: need goal_encoder in {tuple(GOAL_ENCODERS)} and bev_norm in {NORMS}; "
                f"got {goal_encoder!r}, {bev_norm!r}"
            )
        if coverage_samples == 1:
            raise HybridnavError("lbpm: key 'coverage_samples' = 1 draws no pair to compare; use 0 (off) or >= 2")
        self._config = constructor_kwargs(locals())
        self._config["trunk_weights"] = None  # a checkpoint carries the trained trunk itself
        self.context_size, self.horizon = context_size, horizon
        self.image_width, self.image_height = image_width, image_height
        self.lambda_action, self.beta_kl, self.lambda_depth = lambda_action, beta_kl, lambda_depth
        self.free_bits = free_bits
        self.coverage_samples, self.lambda_coverage = coverage_samples, lambda_coverage
        self.depth_supervision = depth_supervision
        self.max_distance, self.gnss_scale = max_distance, gnss_scale
        self.grid, self.bins = BEVGrid(), DepthBins()
        try:
            # Default: the simulated world's front camera (what generated data is rendered with).
            self.camera = (
                FrontCameraSpec(image_width, image_height).model() if camera is None else CameraModel.from_dict(camera)
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise HybridnavError(
                f"lbpm: key 'camera' is not a CameraModel.to_dict() table ({exc}); "
                "give width, height, fx, fy, cx, cy and a 4x4 cam_to_robot"
            ) from exc
        self._config["camera"] = self.camera.to_dict()  # checkpoints keep the geometry they were trained with
        self.feature_camera = feature_camera(self.camera, image_width, image_height, LIFT_STRIDE)
        self._plans: dict[str, PoolPlan] = {"cpu": pool_plan([self.feature_camera], self.grid, self.bins)}
        self._patch_plans: dict[str, PatchPlan] = {}

        self.trunk = EfficientNetTrunk(width_mult, depth_mult, drop_path_rate)
        if trunk_weights:
            self.trunk.load_weights(trunk_weights)
        self.lift = LiftHead(self.trunk.out_channels, self.bins.count, bev_channels, lift_channels)
        # Patchify 100×100 → 25×25 first: the stem runs once per frame and the fusion on the small grid.
        self.bev_stem = nn.Sequential(
            nn.Conv2d(bev_channels, bev_channels, STEM_STRIDE, STEM_STRIDE, bias=False),
            *conv_bn_act(bev_channels, bev_channels, 1, norm=bev_norm)[1:],
            conv_bn_act(bev_channels, bev_channels, norm=bev_norm),
        )
        self.fuse = bev_fusion((context_size + 1) * bev_channels, fuse_channels, embed_dim, bev_norm)
        sizes = GoalEncoderSizes(
            embed_dim, bev_channels, fuse_channels, bev_norm, width_mult, self.trunk.out_channels[-1]
        )
        self.goal_net = GOAL_ENCODERS[goal_encoder](sizes)
        self.posterior = GaussianLatent(2 * embed_dim, latent_dim)
        self.decoder = nn.Sequential(nn.Linear(embed_dim + latent_dim, 256), nn.SiLU(), nn.Linear(256, 256), nn.SiLU())
        self.head = nn.Linear(256, 1 + 4 * horizon + 2)
        self._cache: LRUCache[FrameKey, CachedFrame] = LRUCache(cache_size)

    def config(self) -> dict[str, Any]:
        return dict(self._config)

    # ----- cache bookkeeping: cached features are only valid for the weights they came from -----
    @property
    def cache_stats(self) -> dict[str, int]:
        return self._cache.stats

    def clear_cache(self) -> None:
        """Forget cached frame features: the next step starts cold, as an episode's first one does."""
        self._cache.clear()

    def weights_changed(self) -> None:  # cached features came from the old weights too
        self._cache.clear()
        super().weights_changed()

    def _plan(self, device: torch.device) -> PoolPlan:
        key = str(device)
        if key not in self._plans:
            self._plans[key] = self._plans["cpu"].to(device)
        return self._plans[key]

    def _patch_plan(self, device: torch.device) -> PatchPlan:
        key = str(device)
        if key not in self._patch_plans:
            self._patch_plans[key] = patch_plan(self._plan(device), STEM_STRIDE)
        return self._patch_plans[key]

    # ----- per-frame encoders -----
    def _pool(self, logits: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        """Lift outputs of n frames → BEV (n, C, NX, NY): the depth softmax splats the context into cells."""
        depth = logits.softmax(dim=1)
        bev = bev_pool(depth.unsqueeze(1), context.unsqueeze(1), self._plan(logits.device))
        return bev.to(context.dtype)

    def _decode(self, obs: torch.Tensor, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        out = self.head(self.decoder(torch.cat([obs, z], dim=-1)))
        distance = out[:, 0] * self.max_distance
        waypoints = actions_from_raw(out[:, 1 : 1 + 4 * self.horizon], self.horizon)
        return distance, waypoints, out[:, 1 + 4 * self.horizon :] * self.gnss_scale

    # ----- training batches (shared-frame layout, each distinct frame encoded once) -----
    def _check_batch(self, batch: dict[str, Any], labels: bool) -> None:
        needed = ("frames", "context_idx", "current_idx", "goal_idx") + (LABELS if labels else ())
        missing = [k for k in needed if k not in batch]
        if missing:
            raise HybridnavError(
                f"lbpm: batch is missing key '{missing[0]}'; build batches with "
                "hybridnav.data.samples (keys: " + ", ".join(needed) + ")"
            )
        check_frames(batch["frames"], self.image_width, self.image_height, "lbpm")
        ctx = batch["context_idx"]
        if ctx.ndim != 2 or ctx.shape[1] != self.context_size:
            raise HybridnavError(
                f"lbpm: batch['context_idx'] has shape {tuple(ctx.shape)}, the model takes "
                f"{self.context_size} context frames; build the SampleIndex with "
                f"context_size={self.context_size}"
            )

    def _encode_batch(self, batch: dict[str, Any]) -> dict[str, torch.Tensor]:
        frames = batch["frames"]
        ctx, cur, goal = batch["context_idx"].long(), batch["current_idx"].long(), batch["goal_idx"].long()
        obs_idx = torch.cat([ctx, cur[:, None]], dim=1)  # (B, P+1), oldest first, current last
        used = torch.unique(torch.cat([obs_idx.reshape(-1), goal]))
        lifted = used if self.goal_net.lifts_goal else torch.unique(obs_idx)  # frames that go through the BEV
        pos = torch.full((frames.shape[0],), -1, dtype=torch.long, device=frames.device)
        pos[used] = torch.arange(used.numel(), device=frames.device)
        feats = self.trunk(frames[used])
        logits, context = self.lift([f[pos[lifted]] for f in feats])
        codes = self.bev_stem(self._pool(logits, context))
        code_pos = torch.full_like(pos, -1)
        code_pos[lifted] = torch.arange(lifted.numel(), device=frames.device)
        obs = self.fuse(codes[code_pos[obs_idx]].flatten(1, 2))  # (B, P+1, C, h, w) stacked on channels
        current = FrameEncoding(frames[cur], codes[code_pos[cur]])
        goal_code = codes[code_pos[goal]] if self.goal_net.lifts_goal else None
        pooled = feats[-1].mean(dim=(2, 3))[pos[goal]]
        goal_emb = self.goal_net(self.goal_net.front_input(current, FrameEncoding(frames[goal], goal_code, pooled)))
        return {"obs": obs, "goal": goal_emb, "depth_logits": logits, "obs_frames": lifted}

    def _errors(
        self, decoded: tuple[torch.Tensor, torch.Tensor, torch.Tensor], batch: dict[str, Any]
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Per-sample squared errors (…, B) of distance, waypoints and GNSS offset; masked-out terms are 0.

        The leading dimensions broadcast, so K decodings of every sample are scored in one call.
        """
        distance, waypoints, gnss = decoded
        target_d = batch["distance"].to(distance.dtype)
        d_err = (distance / self.max_distance - target_d / self.max_distance).pow(2)
        a_err = waypoint_errors(waypoints, batch)
        gnss_label = batch["gnss_offset"].to(gnss.dtype)
        positive = ((~batch["negative"].bool()) & torch.isfinite(gnss_label).all(dim=-1)).to(gnss.dtype)
        x_err = ((gnss - torch.nan_to_num(gnss_label)) / self.gnss_scale).pow(2).mean(-1) * positive
        return d_err, a_err, x_err

    def _coverage_loss(self, obs: torch.Tensor, batch: dict[str, Any]) -> torch.Tensor:
        """Best of M prior samples: the error of the prior decoding whose waypoints come closest to the label
        (the best-of-many objective of Bhattacharyya et al., CVPR 2018, on prior samples as in Social GAN's
        variety loss, Gupta et al., CVPR 2018).

        Why: the VIB loss decodes the *posterior* sample, so nothing asks prior samples to differ. When the
        direction a robot takes is roughly predictable from its view, the decoder reads it from the view and
        exploration candidates all go one way (measured: docs/training-and-table1.md).
        Scoring only the best of M prior decodings makes some region of the prior explain every future the
        same view was followed by, so K prior candidates cover the alternatives a selector chooses among.
        Only the waypoints are scored: prior samples carry no goal, so asking them for the goal's temporal
        distance or offset would pull the decoder's distance head (Table I) towards noise.
        """
        m, b = self.coverage_samples, obs.shape[0]
        z = torch.randn(m, b, self.posterior.latent_dim, dtype=obs.dtype, device=obs.device)
        waypoints = self._decode(obs.expand(m, -1, -1).reshape(m * b, -1), z.reshape(m * b, -1))[1]
        a_err = waypoint_errors(waypoints.reshape(m, b, *waypoints.shape[1:]), batch)  # (M, B)
        mask = batch["action_mask"].to(a_err.dtype)
        return a_err.min(dim=0).values.sum() / mask.sum().clamp(min=1.0)

    def loss(self, batch: dict[str, Any]) -> tuple[torch.Tensor, dict[str, float]]:
        self._check_batch(batch, labels=True)
        enc = self._encode_batch(batch)
        z, mu, logvar = self.posterior(torch.cat([enc["goal"], enc["obs"]], dim=-1))
        d_err, a_err, x_err = self._errors(self._decode(enc["obs"], z), batch)
        mask = batch["action_mask"].to(a_err.dtype)
        positive = ((~batch["negative"].bool()) & torch.isfinite(batch["gnss_offset"]).all(dim=-1)).to(x_err.dtype)
        d_loss = d_err.mean()
        a_loss = a_err.sum() / mask.sum().clamp(min=1.0)
        x_loss = x_err.sum() / positive.sum().clamp(min=1.0)
        kl = kl_to_standard_normal(mu, logvar, self.free_bits)
        loss = d_loss + self.lambda_action * (a_loss + x_loss) + self.beta_kl * kl
        parts = {
            "distance_mse": float(d_loss.detach()),
            "action_mse": float(a_loss.detach()),
            "gnss_mse": float(x_loss.detach()),
            "kl": float(kl.detach()),
        }
        if self.coverage_samples:
            c_loss = self._coverage_loss(enc["obs"], batch)
            loss = loss + self.lambda_coverage * c_loss
            parts["coverage"] = float(c_loss.detach())
        if self.depth_supervision:
            if "depth" not in batch:
                raise HybridnavError(
                    "lbpm: depth_supervision=true but the batch has no 'depth'; generate the data "
                    "with depth images or set depth_supervision = false"
                )
            depth = batch["depth"][enc["obs_frames"]]
            if tuple(depth.shape[1:]) != (self.image_height, self.image_width):
                raise HybridnavError(
                    f"lbpm: batch['depth'] has shape {tuple(batch['depth'].shape)}, expected "
                    f"(N, {self.image_height}, {self.image_width}) like the frames"
                )
            dl = depth_loss(enc["depth_logits"], depth.float(), self.bins, LIFT_STRIDE)
            loss = loss + self.lambda_depth * dl
            parts["depth_ce"] = float(dl.detach())
        return loss, parts

    def predict_distance(self, batch: dict[str, Any]) -> torch.Tensor:
        """Distance decoded from the posterior mean (no sampling noise in what Table I scores)."""
        self._check_batch(batch, labels=False)
        enc = self._encode_batch(batch)
        _, mu, _ = self.posterior(torch.cat([enc["goal"], enc["obs"]], dim=-1))
        return self._decode(enc["obs"], mu)[0]

    # ----- deployment -----
    def deploy_parts(self) -> dict[str, tuple[nn.Module, nn.Module | None]]:
        """The stem's patchify convolution is not a part: the decision step folds it into the pooling
        (pool_patchify), and "stem" is the rest of the stem. The tails hold what ONNX cannot express and small
        linear layers."""
        parts: dict[str, tuple[nn.Module, nn.Module | None]] = {
            "frame": (FrameEncoder(self.trunk, self.lift), None),
            "stem": (self.bev_stem[1:], None),
            "fuse": split_bev_fusion(self.fuse),
        }
        goal = self.goal_net.deploy_part()
        if goal is not None:
            parts["goal"] = goal
        return parts

    def deploy_examples(self) -> dict[str, tuple[torch.Tensor, ...]]:
        c, n = self.bev_stem[0].in_channels, self.grid.nx // STEM_STRIDE
        image = torch.zeros(1, 3, self.image_height, self.image_width)
        frame = FrameEncoding(image, torch.zeros(1, c, n, n), torch.zeros(1, self.trunk.out_channels[-1]))
        return {
            "frame": (image,),
            "stem": (torch.zeros(1, c, n, n),),
            "fuse": (torch.zeros(1, (self.context_size + 1) * c, n, n),),
            "goal": (self.goal_net.front_input(frame, frame),),
        }

    def _encode_frames(self, frames: torch.Tensor, keys: list[FrameKey], rows: list[int]) -> dict[int, CachedFrame]:
        """frames[rows] through the trunk, and those with "obs" keys on through the lift and BEV stem."""
        logits, context, pooled = self.run_part("frame", frames[rows])
        fresh = {i: CachedFrame(pooled=pooled[r]) for r, i in enumerate(rows) if keys[i][0] == "goal"}
        obs_rows = [r for r, i in enumerate(rows) if keys[i][0] == "obs"]
        if obs_rows:
            depth, plan = logits[obs_rows].softmax(dim=1), self._patch_plan(logits.device)
            codes = self.run_part("stem", pool_patchify(depth, context[obs_rows], self.bev_stem[0].weight, plan))
            # (n, NX, NY): where the lift put feature energy, for recordings only (it needs the BEV grid)
            summary = (
                self._pool(logits[obs_rows], context[obs_rows]).float().norm(dim=1) if self.recording_extras else None
            )
            for n, r in enumerate(obs_rows):
                fresh[rows[r]] = CachedFrame(codes[n], None if summary is None else summary[n])
        return fresh

    _digest = staticmethod(frame_digest)  # a staticmethod on the class, so that tests can replace it

    @torch.no_grad()
    def propose(
        self,
        decision: DecisionInput,
        num_candidates: int,
        *,
        seed: int | None = None,
        generator: torch.Generator | None = None,
    ) -> Candidates:
        """K candidates: posterior samples toward the goal, or prior samples (exploration) when there is none.

        frame_ids (one per context frame + current, e.g. timestamps) and goal_id key the feature cache;
        without them frames are keyed by a digest of their pixels. seed / generator fix the latents.
        """
        context, current, goal = decision.context, decision.current, decision.goal
        frame_ids, goal_id = decision.frame_ids, decision.goal_id
        if num_candidates < 1:
            raise HybridnavError(f"lbpm.propose: num_candidates must be >= 1, got {num_candidates}")
        device = next(self.parameters()).device
        obs = torch.cat(
            [
                propose_frames(
                    context, self.context_size, self.image_width, self.image_height, "lbpm.propose context", device
                )
                if self.context_size
                else torch.zeros(0, 3, self.image_height, self.image_width, device=device),
                propose_frames(current, 1, self.image_width, self.image_height, "lbpm.propose current", device),
            ]
        )
        if frame_ids is not None and len(frame_ids) != obs.shape[0]:
            raise HybridnavError(
                f"lbpm.propose: frame_ids has {len(frame_ids)} ids, expected {obs.shape[0]} "
                "(context frames then the current one)"
            )
        ids = list(frame_ids) if frame_ids is not None else [self._digest(f) for f in obs]
        keys: list[FrameKey] = [("obs", i) for i in ids]
        frames = obs
        if goal is not None:
            goal_frame = propose_frames(goal, 1, self.image_width, self.image_height, "lbpm.propose goal", device)
            kind = self.goal_net.goal_cache  # a lifted goal is cached like any observation ("obs")
            if kind is not None:
                keys.append((kind, goal_id if goal_id is not None else self._digest(goal_frame[0])))
                frames = torch.cat([obs, goal_frame])
        if generator is None and seed is not None:
            generator = torch.Generator(device=device).manual_seed(seed)
        with self.evaluating():
            enc = self._cache.lookup(keys, lambda rows: self._encode_frames(frames, keys, rows))
            codes = torch.stack([e.code for e in enc[: obs.shape[0]]])
            obs_emb = self.run_part("fuse", codes.flatten(0, 1).unsqueeze(0)).expand(num_candidates, -1)
            if goal is None:
                z = self.posterior.prior(num_candidates, generator=generator, device=device)
            else:
                goal_enc = (enc[-1] if kind is not None else CachedFrame()).encoding(goal_frame)
                current = FrameEncoding(obs[-1:], codes[-1:])
                goal_emb = self.goal_net.step_embedding(current, goal_enc, self.run_part)
                _, mu, logvar = self.posterior(torch.cat([goal_emb, obs_emb[:1]], dim=-1))
                eps = torch.randn(num_candidates, mu.shape[-1], generator=generator, device=device)
                z = mu + eps * torch.exp(0.5 * logvar)
            distance, waypoints, gnss = self._decode(obs_emb, z)
            bev = enc[obs.shape[0] - 1].summary
        return Candidates(
            waypoints=waypoints.double().cpu().numpy(),
            distance=distance.double().cpu().numpy(),
            gnss_offset=gnss.double().cpu().numpy(),
            extras={} if bev is None else {"bev": bev.cpu().numpy().astype(np.float32)},
        )
