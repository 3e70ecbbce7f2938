"""MobileNetV2-style image encoder in plain PyTorch (no torchvision), as GNM and ViKiNG use it.

GNM stacks several frames along the channel axis, so the first convolution takes 3·num_images
channels; everything after it is the standard MobileNetV2 (Sandler et al. 2018) stack of inverted
residual blocks. `width_mult` scales every layer, which is what makes a CPU-sized profile possible.
The encoder starts from random init: no pretrained weights can be fetched here, and GNM trains it
from scratch anyway because stacked-channel inputs do not match ImageNet weights.
"""

from __future__ import annotations

import torch
from torch import nn

from hybridnav.errors import HybridnavError
from hybridnav.models.image_encoder import ImageEncoder

# (expansion t, output channels c, repeats n, first stride s) of MobileNetV2.
INVERTED_RESIDUAL_SETTING: tuple[tuple[int, int, int, int], ...] = (
    (1, 16, 1, 1),
    (6, 24, 2, 2),
    (6, 32, 3, 2),
    (6, 64, 4, 2),
    (6, 96, 3, 1),
    (6, 160, 3, 2),
    (6, 320, 1, 1),
)


def make_divisible(value: float, divisor: int = 8) -> int:
    """Round channels to a multiple of `divisor` without losing more than 10% (MobileNet's rule)."""
    rounded = max(divisor, int(value + divisor / 2) // divisor * divisor)
    return rounded + divisor if rounded < 0.9 * value else rounded


def conv_bn_relu(cin: int, cout: int, kernel: int = 3, stride: int = 1, groups: int = 1) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, kernel, stride, (kernel - 1) // 2, groups=groups, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU6(inplace=True),
    )


class InvertedResidual(nn.Module):
    """Expand (1×1) → depthwise (3×3) → linear project (1×1), with a skip when shapes allow."""

    def __init__(self, cin: int, cout: int, stride: int, expand_ratio: int) -> None:
        super().__init__()
        hidden = int(round(cin * expand_ratio))
        self.use_skip = stride == 1 and cin == cout
        layers: list[nn.Module] = [conv_bn_relu(cin, hidden, kernel=1)] if expand_ratio != 1 else []
        layers += [
            conv_bn_relu(hidden, hidden, stride=stride, groups=hidden),
            nn.Conv2d(hidden, cout, 1, bias=False),
            nn.BatchNorm2d(cout),
        ]
        self.block = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.block(x) if self.use_skip else self.block(x)


class MobileNetEncoder(ImageEncoder):
    """(B, 3·num_images, H, W) → (B, out_dim) globally average-pooled features."""

    def __init__(self, num_images: int = 1, width_mult: float = 1.0, last_channel: int = 1280) -> None:
        super().__init__()
        if num_images < 1 or width_mult <= 0 or last_channel < 1:
            raise HybridnavError(
                f"MobileNetEncoder: need num_images >= 1, width_mult > 0 and last_channel >= 1, "
                f"got {num_images}, {width_mult}, {last_channel}"
            )
        self.in_channels = 3 * num_images
        cin = make_divisible(32 * width_mult)
        # torchvision's rule: the head never shrinks below last_channel, it only grows with width > 1.
        self.out_dim = make_divisible(last_channel * max(1.0, width_mult))
        layers: list[nn.Module] = [conv_bn_relu(self.in_channels, cin, stride=2)]
        for t, c, n, s in INVERTED_RESIDUAL_SETTING:
            cout = make_divisible(c * width_mult)
            for i in range(n):
                layers.append(InvertedResidual(cin, cout, s if i == 0 else 1, t))
                cin = cout
        layers.append(conv_bn_relu(cin, self.out_dim, kernel=1))
        self.features = nn.Sequential(*layers)
        self.pool = nn.AdaptiveAvgPool2d(1)
        init_weights(self)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.pool(self.features(x)).flatten(1)


def init_weights(module: nn.Module) -> None:
    """MobileNetV2's init: Kaiming fan-out convolutions, unit BatchNorm."""
    for m in module.modules():
        if isinstance(m, nn.Conv2d):
            nn.init.kaiming_normal_(m.weight, mode="fan_out")
            if m.bias is not None:
                nn.init.zeros_(m.bias)
        elif isinstance(m, nn.BatchNorm2d):
            nn.init.ones_(m.weight)
            nn.init.zeros_(m.bias)
