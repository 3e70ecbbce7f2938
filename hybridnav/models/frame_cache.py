"""LBPM's decision step, frame by frame: the part that encodes a frame, and the cache that keeps each frame's
encodings across steps, so that a frame is encoded once.

Everything LBPM computes from ONE frame (the per-frame BEV stem output, its BEV summary while an episode is
recorded, and the goal's encoding where the goal encoder reads one, see GoalEncoder.goal_cache) is kept in an
LRU (hybridnav.lru.LRUCache) keyed by the caller's frame id, or by a digest of the image bytes when no id is
given. A step with a sliding context window and a fixed goal then runs the trunk, lift and pooling on the new
frame only. Cached encodings are only valid for the weights they came from, so LBPM clears the cache whenever
those change.
"""

from __future__ import annotations

import hashlib
from collections.abc import Hashable
from typing import NamedTuple

import torch
from torch import nn

from hybridnav.bev.lift import LiftHead
from hybridnav.models.efficientnet import EfficientNetTrunk
from hybridnav.models.goal_encoders import FrameEncoding

FrameKey = tuple[str, Hashable]  # ("obs", id): a lifted frame; ("goal", id): a goal read as pooled trunk features


class FrameEncoder(nn.Module):
    """One batch of frames through the trunk and the lift, as the decision step runs (and exports) it."""

    def __init__(self, trunk: EfficientNetTrunk, lift: LiftHead) -> None:
        super().__init__()
        self.trunk, self.lift = trunk, lift

    def forward(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """→ (depth logits, context features, pooled stride-32 features)."""
        feats = self.trunk(images)
        logits, context = self.lift(feats)
        return logits, context, feats[-1].mean(dim=(2, 3))


class CachedFrame(NamedTuple):
    """What the decision step keeps of one frame; None where it does not apply to the frame's kind."""

    code: torch.Tensor | None = None  # (C, 25, 25) BEV stem output, of every "obs" frame
    summary: torch.Tensor | None = None  # (NX, NY) BEV energy of an "obs" frame, while an episode is recorded
    pooled: torch.Tensor | None = None  # pooled stride-32 trunk features, of a "goal" frame

    def encoding(self, image: torch.Tensor) -> FrameEncoding:
        """This frame, whose pixels are `image` (1, 3, H, W), as a batch of one for a goal encoder."""
        code, pooled = (None if t is None else t.unsqueeze(0) for t in (self.code, self.pooled))
        return FrameEncoding(image, code, pooled)


def frame_digest(frame: torch.Tensor) -> str:
    """A frame's key when the caller gives no id: a hash of its pixels (the numpy view makes no copy)."""
    return hashlib.blake2b(frame.detach().cpu().contiguous().numpy(), digest_size=16).hexdigest()
