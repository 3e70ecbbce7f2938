"""TrainingData for the local models (LBPM, GNM, ViKiNG): one data dir → the same samples for all.

Every local model is trained and scored on the same SampleIndex: context 5 (the paper's P), goals
0..20 steps ahead, horizon 5 (or a model's own horizon for its waypoint labels). A model that looks
at fewer context frames (ViKiNG: none) gets the most recent ones of the same samples, so the three
models see identical (current, goal, label) sets and their Table I rows are comparable.

The split is by recording (data_dir/split.json, see hybridnav.data.split): pieces that a reader
cut out of one file at bad rows share a recording and always land on the same side. Training reads
the train and validation sides only; the test side is Table I's (eval/offline/temporal_distance.py).
"""

from __future__ import annotations

import json
import logging
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from hybridnav.data.formats import open_dataset
from hybridnav.data.samples import ACTION_DISTANCES, SampleIndex, frames_needed
from hybridnav.data.split import Split, load_or_create_split
from hybridnav.errors import HybridnavError
from hybridnav.registry import create
from hybridnav.train.trainer import batches_of
from hybridnav.types import CameraModel, Trajectory

log = logging.getLogger("hybridnav.data")

CONTEXT_SIZE = 5  # the paper's P: every sample has 5 context frames, whatever the model uses
MAX_DISTANCE = 20  # far/close goes to 20 steps (Table I)
HORIZON = 5
VAL_SEED = 1  # validation goals: fixed, whatever the training seed
DATASETS = ("recon-hdf5", "generated", "visualnav")


def read_trajectories(
    data_dir: str | Path, dataset: str | None = None, image_width: int = 128, image_height: int = 96
) -> list[Trajectory]:
    """All trajectories of a dataset, decoded at the model input size (RECON's 640×480 is resized)."""
    if dataset is None:
        reader = open_dataset(data_dir, image_width, image_height)
    elif dataset in DATASETS:
        reader = create("dataset", dataset, path=str(data_dir), image_width=image_width, image_height=image_height)
    else:
        raise HybridnavError(f"--dataset '{dataset}' is not a dataset format; use one of {', '.join(DATASETS)}")
    return list(reader.trajectories())


def common_camera(trajectories: list[Trajectory], where: str | Path) -> CameraModel:
    """The one camera every trajectory was recorded with; a BEV lift needs it (and needs it to agree)."""
    cameras = {json.dumps(t.camera.to_dict(), sort_keys=True) for t in trajectories}
    if len(cameras) != 1:
        raise HybridnavError(
            f"{where}: trajectories use {len(cameras)} different camera models; train a lifting "
            f"model on data from one camera (split the dataset directory by camera)"
        )
    return trajectories[0].camera


def recording(name: str) -> str:
    """The file a trajectory came from: readers name cut pieces `<recording>#<k>`."""
    return name.split("#", 1)[0]


@dataclass(frozen=True)
class SplitTrajectories:
    """The data dir's trajectories on the three sides of its split.json (hybridnav.data.split)."""

    train: list[Trajectory]
    val: list[Trajectory]
    test: list[Trajectory]


def split_trajectories(
    data_dir: str | Path, trajectories: list[Trajectory], need_val: bool = False
) -> SplitTrajectories:
    """Train, validation and test trajectories by recording, using (or creating) data_dir/split.json.

    Trajectories too short for any sample are left out with a warning: they would count as a recording in
    the split and give nothing. The split's seed is the file's, never a training seed."""
    need = frames_needed(CONTEXT_SIZE, HORIZON)
    short = [t.name for t in trajectories if len(t) < need]
    if short:
        log.warning(
            "%s: %d trajectories have fewer than %d frames and give no samples; left out: %s",
            data_dir,
            len(short),
            need,
            ", ".join(short[:5]) + (", …" if len(short) > 5 else ""),
        )
        trajectories = [t for t in trajectories if len(t) >= need]
    names = sorted({recording(t.name) for t in trajectories})

    def sides(split: Split) -> SplitTrajectories:
        side = {name: which for which in ("train", "val", "test") for name in getattr(split, which)}
        pick = lambda which: [t for t in trajectories if side.get(recording(t.name)) == which]  # noqa: E731
        return SplitTrajectories(pick("train"), pick("val"), pick("test"))

    def check(split: Split) -> None:  # before a new split.json is written
        out = sides(split)
        if not out.train or not out.test:
            raise HybridnavError(
                f"{Path(data_dir) / 'split.json'}: the split leaves {len(out.train)} train and {len(out.test)} "
                f"test trajectories; a dataset needs at least two recordings"
            )
        if need_val and not out.val:
            raise HybridnavError(
                f"{Path(data_dir) / 'split.json'}: no validation recordings, so no epoch can be chosen; a dataset "
                "needs at least three recordings (train, validation, test); add data or delete split.json to re-split"
            )

    return sides(load_or_create_split(data_dir, names, check=check))


def subsample(n: int, limit: int | None) -> np.ndarray:
    """At most `limit` indices spread evenly over 0..n-1, so a small profile still covers every trajectory."""
    if limit is None or limit >= n:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, max(limit, 1)).round().astype(np.int64))


def fit_context(batch: dict[str, Any], context_size: int) -> dict[str, Any]:
    """Keep the most recent `context_size` context frames (ViKiNG: none) of a 5-frame batch."""
    ctx = batch["context_idx"]
    if context_size == ctx.shape[1]:
        return batch
    if context_size > ctx.shape[1]:
        raise HybridnavError(
            f"model wants {context_size} context frames, the samples have {ctx.shape[1]}; "
            f"the shared sample index uses {CONTEXT_SIZE}"
        )
    return {**batch, "context_idx": ctx[:, ctx.shape[1] - context_size :]}


def mirrored(batch: dict[str, Any]) -> dict[str, Any]:
    """The batch seen in a mirror: images and depth flipped left-right, and every label's sideways part negated
    (the waypoints' y and heading sine, the GNSS offset's y).

    Why: a robot that turns left past a tree could as well have turned right past its mirror image, so the
    flip doubles the turns a model sees and takes away any left-right bias of 40 minutes of driving. It is
    exact for a camera centred on the robot's axis, as the simulator's is. The probes that first made the
    action heads turn all trained with it (docs/reproducing.md, "Why the heads learn only the mean")."""
    out = dict(batch)
    out["frames"] = batch["frames"].flip(-1)
    if "depth" in batch:
        out["depth"] = batch["depth"].flip(-1)
    sideways = torch.tensor([1.0, -1.0, 1.0, -1.0], dtype=batch["waypoints"].dtype)
    out["waypoints"] = batch["waypoints"] * sideways
    out["gnss_offset"] = batch["gnss_offset"] * sideways[:2].to(batch["gnss_offset"].dtype)
    return out


class LocalTrainingData:
    """Train and validation SampleIndexes; shuffled per (epoch, seed), validation in a fixed order."""

    def __init__(
        self,
        train: SampleIndex,
        val: SampleIndex,
        model_context: int = CONTEXT_SIZE,
        max_train_samples: int | None = None,
        max_val_samples: int | None = None,
        neighbour_run: int = 1,
        mirror: bool = False,
    ) -> None:
        if neighbour_run < 1:
            raise HybridnavError(f"--neighbour-run must be ≥ 1 (1 shuffles single samples), got {neighbour_run}")
        self.train, self.val = train, val
        self.model_context = model_context
        self.neighbour_run = neighbour_run
        self.mirror = mirror
        self.train_ids = subsample(len(train), max_train_samples)
        self.val_ids = subsample(len(val), max_val_samples)
        if len(self.train_ids) < 2 or len(self.val_ids) < 1:
            raise HybridnavError(
                f"the split gives {len(self.train_ids)} train and {len(self.val_ids)} validation samples; "
                f"trajectories need more than {CONTEXT_SIZE + HORIZON} frames, add data"
            )

    @classmethod
    def from_trajectories(
        cls,
        train: list[Trajectory],
        val: list[Trajectory],
        seed: int = 0,
        horizon: int = HORIZON,
        action_distances: tuple[int, int] | None = None,
        **kwargs: Any,
    ) -> LocalTrainingData:
        """Samples with waypoint labels `horizon` steps long (the model's own; Table I scores distance only,
        on HORIZON-step samples, so models of any horizon share its pairs). The training goals are drawn
        with the training seed; the validation goals with a fixed one, so every seed is scored on the same
        samples. action_distances (lo, hi): actions are supervised for goals lo < d < hi steps ahead; None is
        GNM's published 2 < d < 10."""
        index: dict[str, Any] = dict(context_size=CONTEXT_SIZE, max_distance=MAX_DISTANCE, horizon=horizon)
        if action_distances is not None:
            index.update(min_action_distance=int(action_distances[0]), max_action_distance=int(action_distances[1]))
        return cls(SampleIndex(train, seed=seed, **index), SampleIndex(val, seed=VAL_SEED, **index), **kwargs)

    def _batch(self, index: SampleIndex, ids: np.ndarray) -> dict[str, torch.Tensor]:
        return fit_context(index.batch(ids), self.model_context)

    def num_train_batches(self, batch_size: int) -> int:
        # a trailing batch of one is dropped: BatchNorm cannot train on a single sample
        full, rest = divmod(len(self.train_ids), batch_size)
        return full + (rest >= 2)

    def sampling(self) -> dict[str, Any]:
        """What, besides the optimiser settings, fixes the batch order: a resume must keep it. The
        default (i.i.d. samples) is left out, so runs saved before the option existed still resume."""
        out: dict[str, Any] = {} if self.neighbour_run == 1 else {"neighbour_run": self.neighbour_run}
        supervised = (self.train.min_action_distance, self.train.max_action_distance)
        if supervised != ACTION_DISTANCES:
            out["action_distances"] = list(supervised)
        if self.mirror:
            out["mirror"] = True
        return out

    def train_batches(self, epoch: int, batch_size: int, seed: int) -> Iterator[dict[str, torch.Tensor]]:
        """Shuffled per (seed, epoch). With neighbour_run = n, runs of n consecutive samples (same
        trajectory, neighbouring times) are shuffled instead of single samples: their context windows
        overlap, so a per-frame encoder (LBPM, ViKiNG) encodes far fewer distinct frames per batch, at the
        price of less independent samples within a batch."""
        rng = np.random.default_rng([seed, epoch])
        if self.neighbour_run == 1:
            order = rng.permutation(self.train_ids)
        else:
            runs = np.array_split(
                self.train_ids, np.arange(self.neighbour_run, len(self.train_ids), self.neighbour_run)
            )
            order = np.concatenate([runs[i] for i in rng.permutation(len(runs))])
        flips = rng.random(len(order) // batch_size + 1) < 0.5 if self.mirror else None
        for n, chunk in enumerate(batches_of(order.tolist(), batch_size)):
            if len(chunk) >= 2:
                batch = self._batch(self.train, np.asarray(chunk))
                yield mirrored(batch) if flips is not None and flips[n] else batch

    def val_batches(self, batch_size: int) -> Iterator[dict[str, torch.Tensor]]:
        for chunk in batches_of(self.val_ids.tolist(), batch_size):
            yield self._batch(self.val, np.asarray(chunk))
