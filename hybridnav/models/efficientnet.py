"""EfficientNet-B0 trunk in plain PyTorch (Tan & Le 2019): MBConv blocks with squeeze-excite and swish.

No torchvision or timm (they do not install beside this CPU torch). Module names follow timm's
efficientnet_b0 (conv_stem, bn1, blocks.i.j.{conv_pw, bn1, conv_dw, bn2, se, conv_pwl, bn3}) so
a state dict converted from it has a chance of loading; that mapping has not been checked against
a real file. The classifier head (conv_head, 1280 channels) is left out: the lift and the goal
embedding read the stride-8/16/32 stage outputs, as LSS does.

`width_mult` / `depth_mult` scale channels and repeats with the paper's rounding, so a CPU
profile can run a fraction of B0. `in_channels` takes frames stacked on channels (ViNT's goal encoder
reads the current view and the goal as 6 channels); `EfficientNetEncoder` adds B0's 1×1 head and the
average pool, the one-vector-per-image form ViNT and NoMaD use.
"""

from __future__ import annotations

import math
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from hybridnav.errors import HybridnavError
from hybridnav.models.image_encoder import ImageEncoder

# (expand ratio, kernel, stride, output channels, repeats) per stage of B0.
B0_STAGES: tuple[tuple[int, int, int, int, int], ...] = (
    (1, 3, 1, 16, 1),
    (6, 3, 2, 24, 2),
    (6, 5, 2, 40, 2),
    (6, 3, 2, 80, 3),
    (6, 5, 1, 112, 3),
    (6, 5, 2, 192, 4),
    (6, 3, 1, 320, 1),
)
# Stages whose output is the last one at stride 8, 16 and 32.
FEATURE_STAGES = (2, 4, 6)


def round_channels(channels: float, width_mult: float, divisor: int = 8) -> int:
    """EfficientNet's channel rounding: nearest multiple of 8, never below 90% of the target."""
    scaled = channels * width_mult
    rounded = max(divisor, int(scaled + divisor / 2) // divisor * divisor)
    return rounded + divisor if rounded < 0.9 * scaled else rounded


def round_repeats(repeats: int, depth_mult: float) -> int:
    return max(1, int(math.ceil(repeats * depth_mult)))


class SqueezeExcite(nn.Module):
    def __init__(self, channels: int, reduced: int) -> None:
        super().__init__()
        self.conv_reduce = nn.Conv2d(channels, reduced, 1)
        self.act = nn.SiLU(inplace=True)
        self.conv_expand = nn.Conv2d(reduced, channels, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # The 1x1 convs act on a 1x1 map: as matrix products they skip the slow generic conv path
        # (about a quarter of a one-image CPU step), while the weights keep timm's conv layout.
        s = F.linear(x.mean((2, 3)), self.conv_reduce.weight.flatten(1), self.conv_reduce.bias)
        s = F.linear(self.act(s), self.conv_expand.weight.flatten(1), self.conv_expand.bias)
        return x * s.sigmoid()[:, :, None, None]


class MBConv(nn.Module):
    """Inverted residual: 1x1 expand → depthwise k×k → squeeze-excite → 1x1 project (+ skip)."""

    def __init__(self, cin: int, cout: int, expand: int, kernel: int, stride: int, drop_path: float) -> None:
        super().__init__()
        mid = cin * expand
        self.has_expand = expand != 1
        if self.has_expand:
            self.conv_pw = nn.Conv2d(cin, mid, 1, bias=False)
            self.bn1 = nn.BatchNorm2d(mid)
        self.conv_dw = nn.Conv2d(mid, mid, kernel, stride, kernel // 2, groups=mid, bias=False)
        self.bn2 = nn.BatchNorm2d(mid)
        self.se = SqueezeExcite(mid, max(1, int(cin * 0.25)))
        self.conv_pwl = nn.Conv2d(mid, cout, 1, bias=False)
        self.bn3 = nn.BatchNorm2d(cout)
        self.act = nn.SiLU(inplace=True)
        self.residual = stride == 1 and cin == cout
        self.drop_path = drop_path

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.act(self.bn1(self.conv_pw(x))) if self.has_expand else x
        y = self.se(self.act(self.bn2(self.conv_dw(y))))
        y = self.bn3(self.conv_pwl(y))
        if not self.residual:
            return y
        if self.training and self.drop_path > 0.0:
            # Stochastic depth: drop the whole residual branch per sample, rescale the survivors.
            keep = 1.0 - self.drop_path
            mask = x.new_empty(x.shape[0], 1, 1, 1).bernoulli_(keep) / keep
            y = y * mask
        return x + y


class EfficientNetTrunk(nn.Module):
    """Image (B, 3, H, W) in [0, 1] → [stride-8, stride-16, stride-32 features]."""

    def __init__(
        self, width_mult: float = 1.0, depth_mult: float = 1.0, drop_path_rate: float = 0.0, in_channels: int = 3
    ) -> None:
        super().__init__()
        if in_channels < 3 or in_channels % 3:
            raise HybridnavError(f"EfficientNetTrunk: in_channels must be RGB frames stacked (3·n), got {in_channels}")
        stem = round_channels(32, width_mult)
        self.conv_stem = nn.Conv2d(in_channels, stem, 3, 2, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(stem)
        self.act = nn.SiLU(inplace=True)
        total = sum(round_repeats(r, depth_mult) for *_, r in B0_STAGES)
        blocks, cin, index = [], stem, 0
        for expand, kernel, stride, cout, repeats in B0_STAGES:
            cout = round_channels(cout, width_mult)
            stage = []
            for r in range(round_repeats(repeats, depth_mult)):
                stage.append(MBConv(cin, cout, expand, kernel, stride if r == 0 else 1, drop_path_rate * index / total))
                cin, index = cout, index + 1
            blocks.append(nn.Sequential(*stage))
        self.blocks = nn.Sequential(*blocks)
        self.out_channels = [round_channels(B0_STAGES[s][3], width_mult) for s in FEATURE_STAGES]
        # ImageNet statistics: inputs arrive in [0, 1], and pretrained weights expect this normalisation.
        frames = in_channels // 3
        mean, std = torch.tensor([0.485, 0.456, 0.406]), torch.tensor([0.229, 0.224, 0.225])
        self.register_buffer("mean", mean.repeat(frames).view(1, in_channels, 1, 1), persistent=False)
        self.register_buffer("std", std.repeat(frames).view(1, in_channels, 1, 1), persistent=False)
        self._init_weights()

    def _init_weights(self) -> None:
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
                if m.bias is not None:
                    nn.init.zeros_(m.bias)

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        x = self.act(self.bn1(self.conv_stem((x - self.mean) / self.std)))
        feats = []
        for s, stage in enumerate(self.blocks):
            x = stage(x)
            if s in FEATURE_STAGES:
                feats.append(x)
        return feats

    def load_weights(self, path: str | Path) -> None:
        """Load a local state dict (.safetensors, or a torch file read with weights_only=True)."""
        path = Path(path)
        if not path.is_file():
            raise HybridnavError(f"{path}: trunk weights file not found; pass an existing .safetensors or .pt file")
        try:
            if path.suffix == ".safetensors":
                from safetensors.torch import load_file

                state = load_file(str(path))
            else:
                state = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as exc:  # corrupt or truncated file: the libraries raise assorted types
            raise HybridnavError(
                f"{path}: cannot read trunk weights ({type(exc).__name__}: {exc}); re-export the file as safetensors"
            ) from exc
        if not isinstance(state, dict):
            raise HybridnavError(f"{path}: expected a state dict of tensors, got {type(state).__name__}")
        ours = self.state_dict()
        state = {k: v for k, v in state.items() if k in ours or not k.startswith(("conv_head", "bn2", "classifier"))}
        missing = sorted(set(ours) - set(state))
        unexpected = sorted(set(state) - set(ours))
        wrong = sorted(k for k in set(ours) & set(state) if tuple(ours[k].shape) != tuple(state[k].shape))
        if missing or unexpected or wrong:
            first = (missing or unexpected or wrong)[0]
            raise HybridnavError(
                f"{path}[{first}]: weights do not match this trunk ({len(missing)} missing, {len(unexpected)} "
                f"unexpected, {len(wrong)} wrong shape keys); check width_mult/depth_mult and the key names"
            )
        self.load_state_dict(state)


def batchnorm_to_groupnorm(module: nn.Module, channels_per_group: int = 16) -> nn.Module:
    """Every BatchNorm2d in `module` replaced by a GroupNorm of about `channels_per_group` channels a group
    (NoMaD's encoders do this: diffusion training at small batches, and no train/eval statistics gap)."""
    for name, child in module.named_children():
        if isinstance(child, nn.BatchNorm2d):
            groups = max(1, child.num_features // channels_per_group)
            while child.num_features % groups:  # narrow widths: the nearest smaller count that divides
                groups -= 1
            setattr(module, name, nn.GroupNorm(groups, child.num_features))
        else:
            batchnorm_to_groupnorm(child, channels_per_group)
    return module


class EfficientNetEncoder(ImageEncoder):
    """`num_images` frames stacked on channels (B, 3·n, H, W) → one vector (B, out_dim): the B0 trunk, B0's
    1×1 conv head (1280 channels at width 1) and an average pool, as efficientnet-pytorch's
    extract_features + _avg_pooling give ViNT and NoMaD. norm "group" swaps BatchNorm for GroupNorm."""

    def __init__(
        self,
        num_images: int = 1,
        width_mult: float = 1.0,
        depth_mult: float = 1.0,
        head_channels: int = 1280,
        norm: str = "batch",
    ) -> None:
        super().__init__()
        if norm not in ("batch", "group"):
            raise HybridnavError(f"EfficientNetEncoder: norm must be 'batch' or 'group', got {norm!r}")
        self.trunk = EfficientNetTrunk(width_mult, depth_mult, in_channels=3 * num_images)
        self.out_dim = round_channels(head_channels, width_mult)
        self.conv_head = nn.Conv2d(self.trunk.out_channels[-1], self.out_dim, 1, bias=False)
        nn.init.kaiming_normal_(self.conv_head.weight, mode="fan_out", nonlinearity="relu")
        self.bn_head = nn.BatchNorm2d(self.out_dim)
        self.act = nn.SiLU(inplace=True)
        if norm == "group":
            batchnorm_to_groupnorm(self)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(self.bn_head(self.conv_head(self.trunk(x)[-1]))).mean((2, 3))
