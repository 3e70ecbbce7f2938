"""Checkpoint provenance: which weights stand behind a table row, and whether they are what was declared.

Table I (`eval offline`) and the closed-loop report both name, for every learned model, the
checkpoint directory, the epoch it was saved at (and the validation figure it was chosen on), a hash
of its weights and its constructor config, all read here once, so the two tables cannot describe the
same checkpoint differently.
A checkpoint whose saved registry name is not the model a row claims to be is refused: otherwise
a GNM run under the label `viking` would sit beside ViKiNG's published figures.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from hybridnav.checkpoint import resolve, trainer_info, verify_checkpoint
from hybridnav.errors import HybridnavError
from hybridnav.pretrained import is_pretrained

SHORT_HASH = 12  # hex digits of sha256 shown in tables: enough to tell checkpoints apart by eye


@dataclass(frozen=True)
class CheckpointProvenance:
    path: str  # as the experiment or --models named it
    checkpoint_dir: str  # the epoch directory chosen.json (else latest.json) pointed at when it was read
    kind: str
    name: str  # registry (or network) name saved with the weights
    epoch: int | None
    weights_sha256: str  # of model.safetensors, checked against the file when read
    config: dict[str, Any]
    epochs: int | None = None  # the run's planned epochs
    selection: dict[str, Any] | None = None  # how the epoch was chosen: {"metric", "value", "epoch"}
    seed: int | None = None  # the training seed

    @property
    def short_hash(self) -> str:
        return self.weights_sha256[:SHORT_HASH]

    def identity(self) -> dict[str, Any]:
        """What results depend on: the model and its weights, not where the directory happens to be."""
        return {"kind": self.kind, "name": self.name, "config": self.config, "weights_sha256": self.weights_sha256}

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def location(self) -> str:
        """The checkpoint directory for a table cell, after the shipped name when it was named as one."""
        return f"{self.path} ({self.checkpoint_dir})" if is_pretrained(self.path) else self.checkpoint_dir

    def config_text(self) -> str:
        """The constructor config on one line, sorted, for a table cell."""
        return ", ".join(f"{k}={json.dumps(v, sort_keys=True)}" for k, v in sorted(self.config.items()))


def checkpoint_provenance(path: str | Path) -> CheckpointProvenance:
    """Read a checkpoint's provenance, checked in full (hybridnav.checkpoint.verify_checkpoint: rebuilt and its
    weights loaded), so a corrupt, pickled or ill-fitting checkpoint fails now, not in every episode."""
    ckpt = resolve(path)
    meta = verify_checkpoint(ckpt)
    trainer = trainer_info(ckpt)
    epoch, epochs, selection, seed = (trainer.get(k) for k in ("epoch", "epochs", "selection", "seed"))
    return CheckpointProvenance(
        str(path),
        str(ckpt),
        meta["kind"],
        meta["name"],
        int(epoch) if isinstance(epoch, int) else None,
        meta["weights_sha256"],
        meta["config"],
        int(epochs) if isinstance(epochs, int) else None,
        selection if isinstance(selection, dict) and selection.get("epoch") == epoch else None,
        int(seed) if isinstance(seed, int) else None,
    )


def epoch_text(prov: CheckpointProvenance) -> str:
    """ "epoch 3 of 6, chosen on val_far_close 0.912", or what is known of it."""
    epoch = "?" if prov.epoch is None else str(prov.epoch)
    text = f"epoch {epoch}" + ("" if prov.epochs is None else f" of {prov.epochs}")
    if prov.selection:
        text += f", chosen on {prov.selection['metric']} {float(prov.selection['value']):.4g}"
    return text


def require_model(prov: CheckpointProvenance, kinds: tuple[str, ...], name: str, where: str, fix: str) -> None:
    """Refuse a checkpoint that holds another model than the one declared for it."""
    if prov.kind not in kinds or prov.name != name:
        raise HybridnavError(f"{where}: {prov.checkpoint_dir} holds a '{prov.name}' {prov.kind}, not '{name}'; {fix}")


def provenance_line(prov: CheckpointProvenance) -> str:
    """One checkpoint as Table I and the closed-loop report name it."""
    return (
        f"{prov.path} → {prov.checkpoint_dir} ({prov.name}, {epoch_text(prov)}, weights sha256 {prov.short_hash}, "
        f"config {prov.config_text() or 'none'})"
    )
