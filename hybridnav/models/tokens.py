"""A small pre-norm Transformer over image tokens, shared by ViNT and NoMaD (baselines/vint.py, nomad.py).

Both published models run `nn.TransformerEncoder` (pre-norm, GELU, feed-forward ×4, dropout 0.1) over one
token per context frame, one for the current frame and one for the goal, with sinusoidal positions. The
block here computes the same thing with explicit matrix products, so that it exports to ONNX through the
TorchScript exporter with no fused-kernel fast path in the way, and so that a key mask (NoMaD's goal
masking) is one additive term.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from hybridnav.errors import HybridnavError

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
