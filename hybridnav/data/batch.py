"""Dense image stacks from the shared-frame batch layout, for models that stack channels (GNM)."""

from __future__ import annotations

from typing import Any

import torch


def gather(batch: dict[str, Any]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(context (B, P, 3, H, W) oldest first, current (B, 3, H, W), goal (B, 3, H, W)).

    Per-frame encoders should index encoded features with the *_idx tensors instead: this copies
    every shared frame once per sample that uses it.
    """
    frames = batch["frames"]
    return frames[batch["context_idx"]], frames[batch["current_idx"]], frames[batch["goal_idx"]]
