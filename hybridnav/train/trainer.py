"""One trainer for every learned model (LBPM, GNM, ViKiNG, GBPM), so they are trained the same way.

A model only has to provide `loss(batch) -> (scalar, parts)` and `config()`; data only has to follow
TrainingData. Each epoch ends with a validation evaluation and an atomic checkpoint (see checkpoint.py);
the epoch with the best validation score (a Selection) is kept as the chosen checkpoint, the one every
table and closed-loop run loads. The trainer never sees a test split: choosing an epoch on the figures
it is then reported with would flatter it.

Resume gives the same weights as an uninterrupted run because nothing depends on hidden state
carried across epochs: the data order is a function of (epoch, seed), and the torch RNG (dropout,
latent sampling) is reseeded from (seed, epoch) at the start of every epoch. The optimizer state is
restored from the checkpoint; the weights come from the same file the next epoch would have used.
"""

from __future__ import annotations

import contextlib
import json
import math
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import torch
from torch import nn

from hybridnav.checkpoint import (
    has_checkpoint,
    load_training_state,
    load_weights,
    read_config,
    save_checkpoint,
)
from hybridnav.device import resolve_device
from hybridnav.errors import HybridnavError
from hybridnav.interfaces import require_learned
from hybridnav.lock import writer_lock
from hybridnav.precision import check_bf16
from hybridnav.progress import bar
from hybridnav.source_identity import trained_with
from hybridnav.train.curves import write_curves
from hybridnav.train.schedule import LR_SCHEDULES, lr_at

Batch = dict[str, Any]
Evaluate = Callable[[nn.Module, "TrainingData", torch.device], dict[str, float]]


class TrainingData(Protocol):
    """Train/validation batches for one model; batches are dicts of CPU tensors.

    Data whose batch order has settings of its own may also define `sampling() -> dict`; fit saves
    it with the run and refuses to resume with other values.
    """

    def train_batches(self, epoch: int, batch_size: int, seed: int) -> Iterable[Batch]:
        """This epoch's shuffled batches; the same (epoch, seed) must give the same batches."""

    def val_batches(self, batch_size: int) -> Iterable[Batch]:
        """The validation split in a fixed order."""

    def num_train_batches(self, batch_size: int) -> int: ...


def to_device(batch: Batch, device: torch.device, channels_last: bool = False) -> Batch:
    out: Batch = {}
    for key, value in batch.items():
        if isinstance(value, torch.Tensor):
            value = value.to(device, non_blocking=True)
            if channels_last and value.ndim == 4 and value.is_floating_point():
                value = value.contiguous(memory_format=torch.channels_last)
        out[key] = value
    return out


def _epoch_seed(seed: int, epoch: int) -> int:
    return (seed * 1_000_003 + epoch * 7919 + 17) % (2**63 - 1)


def autocast_context(device: torch.device, bf16: bool) -> contextlib.AbstractContextManager[Any]:
    """bf16 autocast on `device` when asked, else a no-op (fp32)."""
    if not bf16:
        return contextlib.nullcontext()
    return torch.autocast(device_type=device.type, dtype=torch.bfloat16)


def evaluate_loss(
    model: nn.Module,
    data: TrainingData,
    device: torch.device,
    batch_size: int,
    bf16: bool = False,
    channels_last: bool = False,
) -> dict[str, float]:
    """Mean loss and loss parts over the validation split, weighted by batch size."""
    model.eval()
    totals: dict[str, float] = {}
    count = 0
    with torch.no_grad(), autocast_context(device, bf16):
        for batch in data.val_batches(batch_size):
            n = _batch_len(batch)
            loss, parts = model.loss(to_device(batch, device, channels_last))
            for key, value in {"loss": float(loss), **{k: float(v) for k, v in parts.items()}}.items():
                totals[key] = totals.get(key, 0.0) + value * n
            count += n
    return {f"val_{k}": v / count for k, v in totals.items()} if count else {}


@dataclass(frozen=True)
class Selection:
    """Which per-epoch validation figure chooses the kept epoch; the earliest epoch wins a tie."""

    metric: str = "val_loss"
    higher_is_better: bool = False

    def best(self, history: Sequence[dict[str, Any]]) -> dict[str, Any] | None:
        """The best epoch's record; None when no epoch has the metric (a history from before validation)."""
        scored = [r for r in history if isinstance(r.get(self.metric), (int, float)) and math.isfinite(r[self.metric])]
        if not scored:
            return None
        sign = 1.0 if self.higher_is_better else -1.0
        return max(scored, key=lambda r: (sign * r[self.metric], -r["epoch"]))

    def describe(self, record: dict[str, Any]) -> dict[str, Any]:
        return {"metric": self.metric, "value": record[self.metric], "epoch": record["epoch"]}


def _batch_len(batch: Batch) -> int:
    for key in ("distance", "current_idx"):
        if isinstance(batch.get(key), torch.Tensor):
            return int(batch[key].shape[0])
    first = next(v for v in batch.values() if isinstance(v, torch.Tensor))
    return int(first.shape[0])


def _hyper(
    model_name: str, lr: float, batch_size: int, seed: int, bf16: bool, lr_schedule: str, epochs: int
) -> dict[str, Any]:
    hyper = {"model_name": model_name, "lr": lr, "batch_size": batch_size, "seed": seed, "bf16": bf16}
    if lr_schedule != "constant":  # absent means constant, so checkpoints from before schedules still resume
        # A decaying rate is a function of the planned length, so a run can only resume towards it.
        hyper.update(lr_schedule=lr_schedule, planned_epochs=epochs)
    return hyper


def _resume(
    model: nn.Module, optimizer: torch.optim.Optimizer, out: Path, kind: str, hyper: dict[str, Any]
) -> tuple[int, list[dict[str, Any]]]:
    meta = read_config(out)
    config = json.loads(json.dumps(model.config()))  # as saved: tuples become lists
    if meta["kind"] != kind or meta["name"] != hyper["model_name"] or meta["config"] != config:
        raise HybridnavError(
            f"{out}: holds a {meta['name']} checkpoint with config {meta['config']}, not {hyper['model_name']} "
            f"with {config}; use another --out directory (or delete this one) to train a different model"
        )
    state = load_training_state(out)
    keys = sorted(set(hyper) | set(state.trainer.get("settings", hyper)))  # a setting absent now counts too
    saved = {k: state.trainer.get(k) for k in keys}
    now = {k: hyper.get(k) for k in keys}
    if saved != now:
        diff = ", ".join(f"{k}: saved {saved[k]!r} vs now {now[k]!r}" for k in keys if saved[k] != now[k])
        raise HybridnavError(
            f"{state.checkpoint_dir}/trainer.json: resume needs the same settings ({diff}); "
            f"pass the saved values or use another --out directory"
        )
    load_weights(model, state.checkpoint_dir)  # the last epoch, not the chosen one
    if state.optimizer is None:
        raise HybridnavError(
            f"{state.checkpoint_dir}: optimizer.pt missing, so resume cannot continue exactly; "
            f"delete {out} to train from scratch"
        )
    optimizer.load_state_dict(state.optimizer)
    return int(state.trainer["epoch"]), list(state.trainer.get("history", []))


def fit(
    model: nn.Module,
    data: TrainingData,
    out_dir: str | Path,
    *,
    model_name: str,
    kind: str = "local_model",
    epochs: int = 30,
    lr: float = 5e-4,
    batch_size: int = 32,
    seed: int = 0,
    device: str = "auto",
    evaluate: Evaluate | None = None,
    resume: bool = True,
    bf16: bool = False,
    channels_last: bool = False,
    lr_schedule: str = "constant",
    select: Selection = Selection(),
    data_world_generator: str | None = None,
) -> list[dict[str, Any]]:
    """Train with Adam (the paper's lr 5e-4, batch 32, 30 epochs), checkpointing every epoch.

    kind/model_name say how load_model rebuilds the model: a registry kind and name
    ("local_model", "gnm"), or kind "network" for trainable networks listed in checkpoint.NETWORKS
    (e.g. "gbpm"). evaluate(model, data, device) adds model-specific test metrics to the history.
    With resume, an existing checkpoint in out_dir is continued from its last complete epoch; the
    settings must match. bf16 autocast + channels_last roughly halve CPU step time (docs/facts.md)
    but change the numbers, so they are part of the saved settings. `select` names the validation figure
    that chooses the kept epoch (chosen.json). `data_world_generator` is the generator hash of the data's
    manifest, recorded in every checkpoint so loading can warn once the simulator has changed. Returns the
    per-epoch history.
    """
    if epochs < 1 or batch_size < 1 or not lr > 0:
        raise HybridnavError(f"fit: epochs ({epochs}), batch size ({batch_size}) and lr ({lr}) must be positive")
    if lr_schedule not in LR_SCHEDULES:
        raise HybridnavError(f"fit: unknown lr schedule '{lr_schedule}'; schedules: {', '.join(LR_SCHEDULES)}")
    if kind == "local_model":
        require_learned(model, model_name, "`hybridnav train`")
    dev = resolve_device(device)
    if bf16:
        check_bf16(dev, "bf16 training (--bf16)")
    if dev.type == "cuda":
        torch.backends.cudnn.deterministic = True
        torch.backends.cudnn.benchmark = False
    out = Path(out_dir)
    with writer_lock(out, "training folder"):  # one trainer per folder: two would race on latest.json
        model.to(dev)
        if channels_last:
            model.to(memory_format=torch.channels_last)
        optimizer = torch.optim.Adam(model.parameters(), lr=lr)
        # Data that can order batches in more than one way says how (LocalTrainingData.sampling).
        hyper = {
            **_hyper(model_name, lr, batch_size, seed, bf16, lr_schedule, epochs),
            **getattr(data, "sampling", dict)(),
        }
        start, history = 0, []
        if resume and has_checkpoint(out):
            start, history = _resume(model, optimizer, out, kind, hyper)
            print(f"resuming {model_name} from {out} after epoch {start}/{epochs}")
        n_batches = data.num_train_batches(batch_size)
        if n_batches < 1:
            raise HybridnavError(
                f"fit: the training split has no batches at batch size {batch_size}; add data or lower --batch-size"
            )
        for epoch in range(start, epochs):
            torch.manual_seed(_epoch_seed(seed, epoch))
            model.train()
            t0 = time.perf_counter()
            sums: dict[str, float] = {}
            steps = 0
            progress = bar(f"{model_name} epoch {epoch + 1}/{epochs}", total=n_batches, unit="batch")
            try:
                for batch in data.train_batches(epoch, batch_size, seed):
                    for group in optimizer.param_groups:
                        group["lr"] = lr_at(lr_schedule, lr, epoch * n_batches + steps, epochs * n_batches)
                    with autocast_context(dev, bf16):
                        loss, parts = model.loss(to_device(batch, dev, channels_last))
                    value = float(loss.detach())
                    if not math.isfinite(value):
                        raise HybridnavError(
                            f"{model_name}: training loss became {value} at epoch {epoch + 1} step "
                            f"{steps + 1}; lower --lr (now {lr}) or check the data for NaN labels"
                        )
                    optimizer.zero_grad(set_to_none=True)
                    loss.backward()
                    optimizer.step()
                    for key, part in {"loss": value, **{k: float(v) for k, v in parts.items()}}.items():
                        sums[key] = sums.get(key, 0.0) + part
                    steps += 1
                    progress.update(1)
                    progress.set_postfix(loss=f"{sums['loss'] / steps:.4g}")
            finally:
                progress.close()
            record: dict[str, Any] = {
                "epoch": epoch + 1,
                "train_seconds": time.perf_counter() - t0,
                "lr_end": optimizer.param_groups[0]["lr"],
            }
            record.update({f"train_{k}": v / max(steps, 1) for k, v in sums.items()})
            record.update(evaluate_loss(model, data, dev, batch_size, bf16, channels_last))
            if evaluate is not None:
                model.eval()
                with torch.no_grad():
                    record.update(evaluate(model, data, dev))
            if not isinstance(record.get(select.metric), float) or not math.isfinite(record[select.metric]):
                raise HybridnavError(
                    f"{model_name}: epoch {epoch + 1} gave no finite {select.metric} to choose the kept epoch "
                    f"by (got {record.get(select.metric)}); check the validation split of the data"
                )
            history.append(record)
            best = select.best(history)
            save_checkpoint(
                out,
                model,
                model_name,
                kind,
                optimizer=optimizer,
                trainer={
                    **hyper,
                    "settings": sorted(hyper),
                    "epoch": epoch + 1,
                    "epochs": epochs,
                    "history": history,
                    "selection": select.describe(best),
                },
                tag=f"epoch_{epoch + 1:04d}",
                chosen=best is record,
                trained_with=trained_with(model, data_world_generator),
            )
            write_curves(out, history, f"{model_name} ({out})", chosen_epoch=best["epoch"])
            print(" ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in record.items()))
    model.eval()
    return history


def batches_of(indices: list[int], batch_size: int) -> Iterator[list[int]]:
    """Consecutive chunks of `indices`; the last one may be short."""
    for i in range(0, len(indices), batch_size):
        yield indices[i : i + batch_size]
