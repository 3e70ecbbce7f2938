"""DDPM pieces for NoMaD (baselines/nomad.py): the noise schedule and a 1-D conditional U-Net.

The schedule is the one visualnav-transformer builds with `diffusers.DDPMScheduler(num_train_timesteps=10,
beta_schedule="squaredcos_cap_v2", clip_sample=True, prediction_type="epsilon")` and the "fixed_small"
variance diffusers defaults to (docs/facts.md). It is written out here, not imported: the arithmetic NoMaD
uses is a few closed-form lines, while diffusers is 63 MB and 2-3 s of import on this project's CPU
(docs/training-and-table1.md, "ViNT and NoMaD"). tests/test_vint_nomad.py checks every coefficient and a full
denoising chain against diffusers' own scheduler wherever diffusers is installed.

The U-Net follows the layout of diffusion_policy's ConditionalUnet1D that NoMaD uses: per level two residual
blocks of Conv1d → GroupNorm → Mish with the conditioning (diffusion-step embedding and observation
encoding) added as a FiLM bias, a stride-2 convolution down between levels and a transposed convolution up,
skip connections from the down path.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn

from hybridnav.errors import HybridnavError


def squaredcos_betas(steps: int, max_beta: float = 0.999) -> torch.Tensor:
    """β_t of the cosine schedule (Nichol & Dhariwal 2021): 1 − ᾱ(t+1)/ᾱ(t), ᾱ(s) = cos²((s/T + 0.008)/1.008 · π/2)."""

    def alpha_bar(s: float) -> float:
        return math.cos((s + 0.008) / 1.008 * math.pi / 2) ** 2

    return torch.tensor(
        [min(1.0 - alpha_bar((i + 1) / steps) / alpha_bar(i / steps), max_beta) for i in range(steps)],
        dtype=torch.float32,
    )


class DDPMSchedule:
    """Forward noising and the ancestral reverse step of a DDPM with ε-prediction and clipped x̂₀."""

    def __init__(self, steps: int, clip: float = 1.0) -> None:
        if steps < 1:
            raise HybridnavError(f"diffusion: need at least one diffusion step, got {steps}")
        self.steps, self.clip = steps, clip
        self.betas = squaredcos_betas(steps)
        self.alphas_cumprod = torch.cumprod(1.0 - self.betas, dim=0)

    def add_noise(self, x0: torch.Tensor, noise: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """x_t = √ᾱ_t·x₀ + √(1 − ᾱ_t)·ε, one t per sample (B,)."""
        ac = self.alphas_cumprod.to(x0.device)[t].reshape(-1, *([1] * (x0.ndim - 1)))
        return ac.sqrt() * x0 + (1.0 - ac).sqrt() * noise

    def step(self, eps: torch.Tensor, t: int, x: torch.Tensor, noise: torch.Tensor | None = None) -> torch.Tensor:
        """x_{t−1} from x_t and the predicted ε: the posterior mean around the clipped x̂₀, plus
        √β̃_t·noise for t > 0 (β̃_t = (1 − ᾱ_{t−1})/(1 − ᾱ_t)·β_t, diffusers' "fixed_small")."""
        ac_t = float(self.alphas_cumprod[t])
        ac_prev = float(self.alphas_cumprod[t - 1]) if t > 0 else 1.0
        alpha_t = ac_t / ac_prev
        x0 = ((x - math.sqrt(1.0 - ac_t) * eps) / math.sqrt(ac_t)).clamp(-self.clip, self.clip)
        mean = (math.sqrt(ac_prev) * (1.0 - alpha_t) * x0 + math.sqrt(alpha_t) * (1.0 - ac_prev) * x) / (1.0 - ac_t)
        if t == 0:
            return mean
        variance = max((1.0 - ac_prev) / (1.0 - ac_t) * (1.0 - alpha_t), 1e-20)
        return mean + math.sqrt(variance) * (torch.randn_like(x) if noise is None else noise)


def step_embedding(t: torch.Tensor, dim: int) -> torch.Tensor:
    """(B,) diffusion steps → (B, dim) sinusoidal features (sin half, then cos half)."""
    half = dim // 2
    freq = torch.exp(torch.arange(half, device=t.device, dtype=torch.float32) * (-math.log(10000.0) / (half - 1)))
    angle = t.float()[:, None] * freq[None]
    return torch.cat([angle.sin(), angle.cos()], dim=-1)


class Mish(nn.Module):
    """x·tanh(softplus(x)), spelled out so the ONNX export needs no Mish operator."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x * torch.tanh(F.softplus(x))


def conv_block(cin: int, cout: int, kernel: int, groups: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv1d(cin, cout, kernel, padding=kernel // 2), nn.GroupNorm(groups, cout), Mish())


class FiLMResBlock(nn.Module):
    """Two conv blocks with the conditioning added as a per-channel bias between them, and a residual."""

    def __init__(self, cin: int, cout: int, cond_dim: int, kernel: int, groups: int) -> None:
        super().__init__()
        self.block1, self.block2 = conv_block(cin, cout, kernel, groups), conv_block(cout, cout, kernel, groups)
        self.cond = nn.Sequential(Mish(), nn.Linear(cond_dim, cout))
        self.skip = nn.Conv1d(cin, cout, 1) if cin != cout else nn.Identity()

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        return self.block2(self.block1(x) + self.cond(cond)[:, :, None]) + self.skip(x)


class ConditionalUNet1D(nn.Module):
    """Noise prediction ε(x_t, t, c): x_t (B, T, C) → (B, T, C), conditioned on c (B, cond_dim).

    T must divide by 2^(len(down_dims) − 1): each level but the last halves it."""

    def __init__(
        self,
        input_dim: int,
        cond_dim: int,
        down_dims: Sequence[int] = (64, 128, 256),
        step_dim: int = 256,
        kernel: int = 5,
        groups: int = 8,
    ) -> None:
        super().__init__()
        dims = [input_dim, *down_dims]
        if any(d % groups for d in down_dims):
            raise HybridnavError(
                f"nomad: every down_dims entry must divide by {groups} (GroupNorm), got {list(down_dims)}"
            )
        self.step_dim = step_dim
        self.step_mlp = nn.Sequential(nn.Linear(step_dim, 4 * step_dim), Mish(), nn.Linear(4 * step_dim, step_dim))
        c = step_dim + cond_dim
        levels = list(zip(dims[:-1], dims[1:]))
        self.down = nn.ModuleList(
            nn.ModuleList(
                [
                    FiLMResBlock(cin, cout, c, kernel, groups),
                    FiLMResBlock(cout, cout, c, kernel, groups),
                    nn.Conv1d(cout, cout, 3, 2, 1) if i < len(levels) - 1 else nn.Identity(),
                ]
            )
            for i, (cin, cout) in enumerate(levels)
        )
        last = dims[-1]
        self.mid = nn.ModuleList([FiLMResBlock(last, last, c, kernel, groups) for _ in range(2)])
        self.up = nn.ModuleList(
            nn.ModuleList(
                [
                    FiLMResBlock(2 * cout, cin, c, kernel, groups),
                    FiLMResBlock(cin, cin, c, kernel, groups),
                    nn.ConvTranspose1d(cin, cin, 4, 2, 1),
                ]
            )
            for cin, cout in reversed(levels[1:])
        )
        self.final = nn.Sequential(
            conv_block(down_dims[0], down_dims[0], kernel, groups), nn.Conv1d(down_dims[0], input_dim, 1)
        )
        self.multiple = 2 ** (len(levels) - 1)

    def forward(self, sample: torch.Tensor, timestep: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        c = torch.cat([self.step_mlp(step_embedding(timestep, self.step_dim)), cond], dim=-1)
        x = sample.transpose(1, 2)  # (B, C, T)
        skips = []
        for res1, res2, down in self.down:
            x = res2(res1(x, c), c)
            skips.append(x)
            x = down(x)
        for res in self.mid:
            x = res(x, c)
        for res1, res2, up in self.up:
            x = up(res2(res1(torch.cat([x, skips.pop()], dim=1), c), c))
        return self.final(x).transpose(1, 2)
