"""Training curves beside each checkpoint: curves.csv, curves.png and curves.rrd, rewritten every epoch.

The viewer is rerun (curves.rrd: `rerun runs/cpu/lbpm/curves.rrd`), not TensorBoard: rerun is already a
dependency for the closed-loop recordings, so one viewer shows both, and TensorBoard's event writer
would add the tensorboard package to every install. All three files are rebuilt from the whole
history each epoch, so a resumed run writes exactly what an uninterrupted one would.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from hybridnav.io import atomic_write, write_csv_rows

CSV_NAME, PNG_NAME, RRD_NAME = "curves.csv", "curves.png", "curves.rrd"
# Per-epoch metrics that are not losses: shares in [0, 1] and errors in their own units, each in a panel.
_SHARE_PREFIXES = ("val_le", "val_far_close", "val_spearman", "val_iou", "val_auc", "val_auroc", "val_spread")
# GBPM's mean probability on driven and undriven cells (hybridnav.models.gbpm): shares, not losses.
_SHARE_PREFIXES += ("train_fg_prob", "train_bg_prob", "val_fg_prob", "val_bg_prob")
_ERROR_PREFIXES = ("val_mae",)
_METRIC_PREFIXES = _SHARE_PREFIXES + _ERROR_PREFIXES


def _numeric(history: Sequence[dict[str, Any]]) -> list[str]:
    """The numeric columns in a fixed order: train_* first, then val_*, then the rest, each alphabetical.

    Not the order the keys first appear in: a resumed run reads its earlier epochs back from trainer.json
    (written with sorted keys) while a fresh run's rows keep fit()'s insertion order, and the two must
    write the same bytes."""
    keys = {
        key
        for row in history
        for key, value in row.items()
        if key != "epoch" and isinstance(value, (int, float)) and not isinstance(value, bool)
    }
    return sorted(keys, key=lambda k: (not k.startswith("train_"), not k.startswith("val_"), k))


def _is_metric(key: str) -> bool:
    return key.startswith(_METRIC_PREFIXES)


def write_curves(
    out_dir: str | Path, history: Sequence[dict[str, Any]], title: str, chosen_epoch: int | None = None
) -> None:
    """Write the three curve files for `history` (one dict per epoch, as fit() keeps it); `chosen_epoch`
    is the one kept so far (a `chosen` column, and a vertical line in the plot)."""
    out = Path(out_dir)
    keys = _numeric(history)
    _write_csv(out / CSV_NAME, history, keys, chosen_epoch)
    _write_png(out / PNG_NAME, history, keys, title, chosen_epoch)
    _write_rrd(out / RRD_NAME, history, keys, title)


def _write_csv(path: Path, history: Sequence[dict[str, Any]], keys: list[str], chosen_epoch: int | None) -> None:
    rows = [
        [row.get("epoch"), int(row.get("epoch") == chosen_epoch), *(row.get(k, "") for k in keys)] for row in history
    ]
    write_csv_rows(path, [["epoch", "chosen", *keys], *rows])


def _write_png(
    path: Path, history: Sequence[dict[str, Any]], keys: list[str], title: str, chosen_epoch: int | None
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    losses = [k for k in keys if (k.startswith(("train_", "val_")) and not _is_metric(k) and not k.endswith("seconds"))]
    shares = [k for k in keys if k.startswith(_SHARE_PREFIXES)]
    errors = [k for k in keys if k.startswith(_ERROR_PREFIXES)]
    fig, axes = plt.subplots(1, 3, figsize=(16, 4.5))
    epochs = [row.get("epoch") for row in history]
    for ax, group, label in (
        (axes[0], losses, "loss (log scale)"),
        (axes[1], shares, "share or probability (0–1)"),
        (axes[2], errors, "validation error (steps)"),
    ):
        for key in group:
            values = [row.get(key, math.nan) for row in history]
            ax.plot(epochs, values, marker="o", ls="--" if key.startswith("train_") else "-", label=key)
        if chosen_epoch is not None:
            ax.axvline(chosen_epoch, color="k", lw=0.8, alpha=0.6, label=f"kept: epoch {chosen_epoch}")
        ax.set_xlabel("epoch")
        ax.set_ylabel(label)
        if group:
            ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    if losses and all(row.get(k, 1.0) > 0 for row in history for k in losses if isinstance(row.get(k), float)):
        axes[0].set_yscale("log")
    fig.suptitle(title)
    fig.tight_layout()
    atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=90, format="png"))
    plt.close(fig)


def _write_rrd(path: Path, history: Sequence[dict[str, Any]], keys: list[str], title: str) -> None:
    import rerun as rr

    rec = rr.RecordingStream("hybridnav-training", recording_id=title)
    for row in history:
        rec.set_time("epoch", sequence=int(row["epoch"]))
        for key in keys:
            value = row.get(key)
            if isinstance(value, (int, float)) and math.isfinite(value):
                rec.log(f"{'metrics' if _is_metric(key) else 'loss'}/{key}", rr.Scalars(float(value)))
    atomic_write(path, lambda tmp: rec.save(str(tmp)))
