"""A plain four-stage CNN image encoder, the `encoder = "convnet"` choice of GNM, ViNT and NoMaD.

Why it exists: at the cpu plan's 64×48 frames and 40 minutes of driving, the published encoders
(MobileNetV2 for GNM, EfficientNet-B0 for ViNT and NoMaD), trained from scratch, learn the robot's speed but
never the sideways comparison of the current and the goal view, so every action head predicted the average
straight path. The same models with this encoder in their place, on the same data and loss, learn to turn
within a few epochs (the probes are in docs/reproducing.md, "Why the heads learn only the mean"). The
published encoders stay the default, and the paper profile keeps them.

Each stage halves the resolution with a strided 3×3 convolution and refines with a second one (BatchNorm,
ReLU), so a 3×3 kernel at stage k spans 2^k pixels of the input: the two views' horizontal offset is
compared at every scale before the average pool.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import nn

from hybridnav.errors import HybridnavError
from hybridnav.models.image_encoder import ImageEncoder
from hybridnav.models.mobilenet import make_divisible

STAGE_CHANNELS = (32, 64, 128)  # the last stage is out_dim wide


def _stage(cin: int, cout: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, 2, 1, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
        nn.Conv2d(cout, cout, 3, 1, 1, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    )


class ConvNetEncoder(ImageEncoder):
    """(B, 3·num_images, H, W) → (B, out_dim) average-pooled features, as MobileNetEncoder's interface."""

    def __init__(self, num_images: int = 1, width_mult: float = 1.0, out_dim: int = 256) -> None:
        super().__init__()
        if num_images < 1 or width_mult <= 0 or out_dim < 1:
            raise HybridnavError(
                f"ConvNetEncoder: need num_images >= 1, width_mult > 0 and out_dim >= 1, "
                f"got {num_images}, {width_mult}, {out_dim}"
            )
        self.in_channels = 3 * num_images
        self.out_dim = out_dim
        widths = [make_divisible(c * width_mult) for c in STAGE_CHANNELS] + [out_dim]
        stages, cin = [], self.in_channels
        for cout in widths:
            stages.append(_stage(cin, cout))
            cin = cout
        self.features = nn.Sequential(*stages)
        self.pool = nn.AdaptiveAvgPool2d(1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        pooled: torch.Tensor = self.pool(self.features(x))
        return pooled.flatten(1)


ENCODER_KINDS: tuple[str, ...] = ("published", "convnet")


def image_encoder(
    who: str, kind: str, published: Callable[[int], ImageEncoder], num_images: int, width_mult: float, out_dim: int
) -> ImageEncoder:
    """The model's published encoder for `num_images` frames (`published(num_images)`), or a ConvNetEncoder as
    wide at its output."""
    if kind not in ENCODER_KINDS:
        raise HybridnavError(
            f"{who}: encoder must be one of {', '.join(ENCODER_KINDS)}, got {kind!r}; 'convnet' is the plain CNN "
            "that learns to steer at the cpu profile's sizes (hybridnav.models.convnet)"
        )
    return published(num_images) if kind == "published" else ConvNetEncoder(num_images, width_mult, out_dim)
