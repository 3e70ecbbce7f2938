"""Image tokens for ViNT and NoMaD (baselines/vint.py, nomad.py): a small pre-norm Transformer over them, the
frames a per-frame token encoder reads from a batch or a decision, and the tokens kept by frame id.

Both published models run `nn.TransformerEncoder` (pre-norm, GELU, feed-forward ×4, dropout 0.1) over one
token per context frame, one for the current frame and one for the goal, with sinusoidal positions. The
block here computes the same thing with explicit matrix products, so that it exports to ONNX through the
TorchScript exporter with no fused-kernel fast path in the way, and so that a key mask (NoMaD's goal
masking) is one additive term.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Hashable, Sequence
from typing import Annotated, Any

import torch
import torch.nn.functional as F
from torch import nn

from hybridnav.errors import HybridnavError
from hybridnav.lru import LRUCache
from hybridnav.models.heads import check_frames, propose_frames
from hybridnav.schema import Range
from hybridnav.types import DecisionInput

Layers = Annotated[int, Range(ge=1, le=24, why="Transformer layers; each adds its weights and a step's time")]
Heads = Annotated[int, Range(ge=1, le=32, why="attention heads; the encoding size must divide by it")]
FFFactor = Annotated[int, Range(ge=1, le=16, why="feed-forward width as a multiple of the encoding")]
DepthMult = Annotated[float, Range(gt=0.0, le=4.0, why="EfficientNet block repeats scale with it")]

MASKED = -1e9  # additive attention logit for a masked key: exp() underflows to exactly 0 in float32


def sinusoidal_positions(length: int, dim: int) -> torch.Tensor:
    """(length, dim) table: sin on even channels, cos on odd ones, wavelengths 2π … 10000·2π."""
    pos = torch.arange(length, dtype=torch.float32)[:, None]
    freq = torch.exp(torch.arange(0, dim, 2, dtype=torch.float32) * (-math.log(10000.0) / dim))
    table = torch.zeros(length, dim)
    table[:, 0::2] = torch.sin(pos * freq)
    table[:, 1::2] = torch.cos(pos * freq)[:, : dim // 2]
    return table


class PreNormBlock(nn.Module):
    """x + MHA(LN(x)), then + FF(LN(·)): the norm_first TransformerEncoderLayer, batch first."""

    def __init__(self, dim: int, heads: int, ff_factor: int, dropout: float) -> None:
        super().__init__()
        if dim % heads:
            raise HybridnavError(f"token transformer: encoding size {dim} is not divisible by {heads} heads")
        self.heads = heads
        self.norm1, self.norm2 = nn.LayerNorm(dim), nn.LayerNorm(dim)
        self.qkv = nn.Linear(dim, 3 * dim)
        self.out = nn.Linear(dim, dim)
        self.ff = nn.Sequential(
            nn.Linear(dim, ff_factor * dim), nn.GELU(), nn.Dropout(dropout), nn.Linear(ff_factor * dim, dim)
        )
        self.drop1, self.drop2 = nn.Dropout(dropout), nn.Dropout(dropout)

    def forward(self, x: torch.Tensor, key_bias: torch.Tensor | None = None) -> torch.Tensor:
        b, t, d = x.shape
        q, k, v = self.qkv(self.norm1(x)).reshape(b, t, 3, self.heads, d // self.heads).permute(2, 0, 3, 1, 4)
        logits = q @ k.transpose(-2, -1) / math.sqrt(d // self.heads)  # (B, heads, T, T)
        if key_bias is not None:
            logits = logits + key_bias[:, None, None, :]
        attended = (F.softmax(logits, dim=-1) @ v).transpose(1, 2).reshape(b, t, d)
        x = x + self.drop1(self.out(attended))
        return x + self.drop2(self.ff(self.norm2(x)))


class TokenTransformer(nn.Module):
    """(B, T, D) tokens (+ sinusoidal positions) → (B, T, D) through `layers` pre-norm blocks.

    keep (B, T), optional: 1 for a token others may attend to, 0 for a masked one (its own output is still
    computed, as nn.TransformerEncoder's src_key_padding_mask does; callers drop it afterwards)."""

    positions: torch.Tensor

    def __init__(self, dim: int, tokens: int, layers: int, heads: int, ff_factor: int, dropout: float) -> None:
        super().__init__()
        self.register_buffer("positions", sinusoidal_positions(tokens, dim)[None], persistent=False)
        self.blocks = nn.ModuleList(PreNormBlock(dim, heads, ff_factor, dropout) for _ in range(layers))

    def forward(self, tokens: torch.Tensor, keep: torch.Tensor | None = None) -> torch.Tensor:
        x = tokens + self.positions[:, : tokens.shape[1]]
        key_bias = None if keep is None else (1.0 - keep.to(x.dtype)) * MASKED
        for block in self.blocks:
            x = block(x, key_bias)
        return x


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


def cached_tokens(
    cache: LRUCache[Hashable, torch.Tensor],
    frames: torch.Tensor,
    ids: Sequence[Hashable] | None,
    encode: Callable[[torch.Tensor], torch.Tensor],
) -> torch.Tensor:
    """(F, E) tokens of frames (F, 3, H, W) named `ids`, the new ones encoded in one batch: a decision step with
    a sliding context window encodes its new frame only. Without ids there is nothing to key on: all are encoded.
    Tokens are valid for the weights they came from; the models clear the cache whenever those change."""
    if ids is None or cache.size == 0:
        return encode(frames)
    ids = list(ids)
    if len(ids) != len(frames):
        raise HybridnavError(f"decision: {len(ids)} frame ids for {len(frames)} frames; give one id per frame")
    return torch.stack(cache.lookup(ids, lambda missing: dict(zip(missing, encode(frames[missing])))))


def clear_tokens(model: nn.Module) -> None:
    """Empty a model's token cache, if it has one yet (weights change during construction too)."""
    cache = model.__dict__.get("token_cache")
    if cache is not None:
        cache.clear()
