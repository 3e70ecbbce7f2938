"""The temporal-distance figures of Table I, on any split: what training chooses its epoch on (validation) and
what `eval offline` reports (test), computed by one set of functions so the two cannot disagree.

Definitions (far/close pairs, distance accuracy ≤ k) are in hybridnav.eval.offline.temporal_distance's docstring,
which scores them on the test split with intervals.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from hybridnav.data.samples import SampleIndex
from hybridnav.errors import HybridnavError
from hybridnav.progress import progress
from hybridnav.train.local_data import CONTEXT_SIZE, HORIZON, LocalTrainingData, fit_context, recording
from hybridnav.train.trainer import batches_of, to_device
from hybridnav.types import Trajectory

CLOSE_MAX = 10  # close: d in [0, 10]; far: d in (10, 20] or a negative
FAR_MAX = 20
FAR_NEGATIVE_PROB = 0.05
THRESHOLDS = (3, 2, 1)
# far/close pairs in the per-epoch validation score: the kept epoch is chosen on it, so its sampling error
# (about 1 point at 80%) has to stay below the gaps between epochs. Table I uses every test pair.
VAL_PAIRS = 2048


def far_close_correct(pred_far: np.ndarray, pred_close: np.ndarray) -> np.ndarray:
    """Per pair: 1 when the far goal is predicted farther than the close one (ties count as wrong)."""
    return (np.asarray(pred_far) > np.asarray(pred_close)).astype(np.float64)


def within(pred: np.ndarray, label: np.ndarray, k: float) -> np.ndarray:
    """Per sample: 1 when |d_pred − d_label| ≤ k."""
    return (np.abs(np.asarray(pred, dtype=np.float64) - np.asarray(label, dtype=np.float64)) <= k).astype(np.float64)


@dataclass
class FarClosePairs:
    """Aligned close/far samples: row i of `close` and row i of `far` share one anchor observation."""

    close: SampleIndex
    far: SampleIndex
    close_rows: np.ndarray
    far_rows: np.ndarray

    @classmethod
    def build(cls, test: Sequence[Trajectory], seed: int = 0) -> FarClosePairs:
        common = dict(context_size=CONTEXT_SIZE, horizon=HORIZON)
        close = SampleIndex(test, max_distance=CLOSE_MAX, negative_prob=0.0, seed=seed, **common)
        far = SampleIndex(
            test,
            min_distance=CLOSE_MAX + 1,
            max_distance=FAR_MAX,
            negative_prob=FAR_NEGATIVE_PROB,
            seed=seed + 1,
            **common,
        )
        key = lambda ix: ix.traj_index * (1 << 32) + ix.time  # noqa: E731 - (trajectory, time) of each anchor
        shared, close_rows, far_rows = np.intersect1d(key(close), key(far), return_indices=True)
        if shared.size == 0:
            raise HybridnavError(
                "far/close pairs: no test trajectory is long enough for a goal 11+ steps ahead "
                f"(needs more than {CONTEXT_SIZE + CLOSE_MAX + 1} frames); add longer test data"
            )
        return cls(close, far, close_rows, far_rows)

    def groups(self, trajectories: Sequence[Trajectory]) -> np.ndarray:
        return np.array([recording(trajectories[i].name) for i in self.close.traj_index[self.close_rows]])


def predict(
    model: nn.Module,
    index: SampleIndex,
    rows: np.ndarray,
    device: torch.device,
    batch_size: int = 64,
    desc: str = "predict",
) -> np.ndarray:
    """model.predict_distance over index samples `rows`, in order, as float64."""
    context = int(getattr(model, "context_size", CONTEXT_SIZE))
    out = []
    with torch.no_grad():
        for chunk in progress(list(batches_of(rows.tolist(), batch_size)), desc=desc, unit="batch"):
            batch = to_device(fit_context(index.batch(np.asarray(chunk)), context), device)
            out.append(model.predict_distance(batch).float().cpu().numpy().reshape(-1))
    return np.concatenate(out).astype(np.float64) if out else np.zeros(0)


def distance_metrics(model: nn.Module, data: LocalTrainingData, device: torch.device) -> dict[str, float]:
    """Per-epoch Table I figures on the validation split, for the trainer's curves and its choice of epoch:
    distance accuracy ≤ 1, 2, 3 over its (sub-sampled) positive samples, and far/close over at most
    VAL_PAIRS fixed pairs. Never the test split: Table I reads that once, from the chosen epoch."""
    ids = data.val_ids[~data.val.negative[data.val_ids]]
    pred = predict(model, data.val, ids, device, desc="validation distance")
    label = data.val.distance[ids]
    out = {f"val_le{k}": float(within(pred, label, k).mean()) for k in THRESHOLDS}
    out["val_mae"] = float(np.mean(np.abs(pred - label)))
    pairs = FarClosePairs.build(data.val.trajectories)
    rows = np.random.default_rng(0).permutation(len(pairs.close_rows))[:VAL_PAIRS]
    pred_close = predict(model, pairs.close, pairs.close_rows[rows], device, desc="validation close goals")
    pred_far = predict(model, pairs.far, pairs.far_rows[rows], device, desc="validation far goals")
    out["val_far_close"] = float(far_close_correct(pred_far, pred_close).mean())
    return out
