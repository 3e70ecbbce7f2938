"""The one thing GNM, ViNT and NoMaD read of an image encoder besides its output: how wide that output is.

MobileNetEncoder, EfficientNetEncoder and ConvNetEncoder all derive from it, so a model can take any of them
(the `encoder` constructor key, hybridnav.models.convnet.image_encoder) and size its next layer from out_dim.
"""

from __future__ import annotations

from torch import nn


class ImageEncoder(nn.Module):
    """Frames stacked on channels (B, 3·n, H, W) → features (B, out_dim)."""

    out_dim: int
