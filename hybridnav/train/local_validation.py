"""A local model's per-epoch validation: Table I's distance figures and, beside them, its actions.

The distance head chooses the kept epoch (Table I's far/close). The actions are logged too, because they are
what the closed loop drives on and they learn on their own schedule: on the cpu recipe a head's sideways
prediction can stay near r = 0 for every epoch of one run and reach r = 0.8 in another (docs/reproducing.md,
"The learning curve in data"), and only a per-epoch figure shows which run, and which epoch, turned.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from hybridnav.seeding import preserved_rng
from hybridnav.train.action_scores import action_samples, score_actions
from hybridnav.train.local_data import LocalTrainingData
from hybridnav.train.temporal_distance import distance_metrics

VAL_ACTION_SAMPLES = 200  # of the validation recordings' anchors: ~2 s of GNM's proposals per epoch on a CPU


def action_metrics(model: Any, data: LocalTrainingData) -> dict[str, float]:
    """val_ade, val_fde and val_sideways_r of the model's first candidate, by the same scorer as Table I's actions
    (hybridnav.train.action_scores), on a fixed subset of the validation recordings."""
    with preserved_rng():
        index, rows = action_samples(data.val.trajectories, int(getattr(model, "context_size", 0)), seed=0)
        rows = rows[np.linspace(0, len(rows) - 1, min(len(rows), VAL_ACTION_SAMPLES)).round().astype(int)]
        single = score_actions(model, index, np.unique(rows), 0, "validation").get("single", {})
    return {f"val_{k}": float(single[k]) for k in ("ade", "fde", "sideways_r") if k in single}


def local_metrics(model: Any, data: LocalTrainingData, device: torch.device) -> dict[str, float]:
    """Everything the trainer logs of a local model per epoch (it chooses the epoch on val_far_close)."""
    return {**distance_metrics(model, data, device), **action_metrics(model, data)}
