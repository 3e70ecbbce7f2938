"""Table I: `hybridnav eval offline --data DIR --models NAME=CKPT ... --out DIR`.

Metrics, on the test split of the data dir (the split the models were trained against):

- far/close accuracy, pairwise as in drive-any-robot: every anchor (a test observation with its
  5 context frames) gets a close goal, d ~ U{0..10} steps ahead on the same trajectory, and a far
  goal, d ~ U{11..20} ahead or (with probability 0.05, ViNT's rate) a negative drawn from another
  test trajectory. A pair is correct when d_pred(far) > d_pred(close); ties are wrong. Anchors
  are the test frames for which both goals exist. Both goal sets are SampleIndexes over the test
  trajectories with fixed seeds, so every model is scored on the same pairs.
- distance accuracy ≤ k (k = 3, 2, 1): the share of POSITIVE test samples (goal on the same
  trajectory, label d ∈ 0..20) with |d_pred − d_label| ≤ k, d_pred unrounded. Negatives are left
  out because their label (20) is a convention, not a temporal distance. These are the samples of
  the trainer's test split (hybridnav.train.local_data).
- 95% intervals: percentile bootstrap over test RECORDINGS (clusters), not samples, because
  samples along one trajectory are strongly correlated; with one test recording no interval can be
  drawn, and the table says so instead of printing a zero-width one.

Output: table1.md and table1.csv in the paper's layout (rows ViKiNG, GNM, LBPM, then ViNT, NoMaD and
any other model; columns far/close, ≤3, ≤2, ≤1), each figure with its interval and the paper's own figure
beside it, each model's checkpoint provenance (hybridnav.eval.provenance: directory, epoch, weights
hash, config), plus table1.json with the raw counts. A label that names a registered local model
(`GNM=…`, `viking=…`) must point at a checkpoint of that model: its row stands beside that model's
published figures.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from hybridnav.checkpoint import load_model, read_config
from hybridnav.data.samples import SampleIndex, frames_needed
from hybridnav.device import resolve_device
from hybridnav.errors import HybridnavError
from hybridnav.eval.offline.actions import ACTION_HEADER, ACTION_NOTE, action_table
from hybridnav.eval.offline.seeds import group_summary, seed_label, seed_table
from hybridnav.eval.provenance import (
    SHORT_HASH,
    CheckpointProvenance,
    checkpoint_provenance,
    provenance_line,
    require_model,
)
from hybridnav.eval.stats import bootstrap_ci
from hybridnav.eval.table import fmt_interval, markdown_table
from hybridnav.interfaces import require_learned
from hybridnav.io import atomic_write, write_csv_rows
from hybridnav.pretrained import seen_worlds, world_of
from hybridnav.registry import names
from hybridnav.train.action_scores import action_samples, reference_figures, score_actions
from hybridnav.train.local_data import (
    CONTEXT_SIZE,
    HORIZON,
    MAX_DISTANCE,
    read_trajectories,
    recording,
    split_trajectories,
)
from hybridnav.train.temporal_distance import THRESHOLDS, FarClosePairs, far_close_correct, predict, within
from hybridnav.types import Trajectory

COLUMNS = ("far_close", "le3", "le2", "le1")
HEADERS = {"far_close": "far/close (%)", "le3": "≤3 (%)", "le2": "≤2 (%)", "le1": "≤1 (%)"}
# Dual-BEV Nav Table I (percent), keyed by registry name.
PAPER = {
    "viking": {"far_close": 92.30, "le3": 62.92, "le2": 49.25, "le1": 30.82},
    "gnm": {"far_close": 95.00, "le3": 71.43, "le2": 58.22, "le1": 38.87},
    "lbpm": {"far_close": 97.77, "le3": 81.62, "le2": 68.85, "le1": 45.77},
}
# Table I's rows, then the later visual models Dual-BEV Nav does not report (no paper figures beside them).
TABLE1_RANK = ("viking", "gnm", "lbpm", "vint", "nomad")


def cluster_share(hits: np.ndarray, groups: np.ndarray, seed: int = 0) -> tuple[float, float, float]:
    """(share, low, high) in percent, the interval from a bootstrap over groups (recordings)."""
    hits, groups = np.asarray(hits, dtype=np.float64), np.asarray(groups)
    if hits.size == 0:
        return float("nan"), float("nan"), float("nan")
    _, inverse = np.unique(groups, return_inverse=True)
    rows = np.stack([np.bincount(inverse, weights=hits), np.bincount(inverse).astype(np.float64)], axis=1)
    est, lo, hi = bootstrap_ci(rows, stat=lambda r: r[:, 0].sum() / r[:, 1].sum(), seed=seed)
    return 100.0 * est, 100.0 * lo, 100.0 * hi


def score_model(
    model: nn.Module,
    test_index: SampleIndex,
    pairs: FarClosePairs,
    test: Sequence[Trajectory],
    device: torch.device,
    name: str,
    seed: int = 0,
) -> dict[str, Any]:
    """Every Table I figure (percent, with intervals) and the counts behind it, for one model."""
    model.eval()
    positives = np.flatnonzero(~test_index.negative)
    pred = predict(model, test_index, positives, device, desc=f"{name} distance")
    label = test_index.distance[positives]
    groups = np.array([recording(test[i].name) for i in test_index.traj_index[positives]])
    pred_close = predict(model, pairs.close, pairs.close_rows, device, desc=f"{name} close goals")
    pred_far = predict(model, pairs.far, pairs.far_rows, device, desc=f"{name} far goals")
    result: dict[str, Any] = {
        "far_close": cluster_share(far_close_correct(pred_far, pred_close), pairs.groups(test), seed),
        "n_pairs": int(len(pairs.close_rows)),
        "n_far_negatives": int(pairs.far.negative[pairs.far_rows].sum()),
        "n_samples": int(len(positives)),
        "mean_abs_error": float(np.mean(np.abs(pred - label))),
    }
    for k in THRESHOLDS:
        result[f"le{k}"] = cluster_share(within(pred, label, k), groups, seed)
    return result


def parse_models(specs: Sequence[str]) -> dict[str, list[Path]]:
    """NAME=CKPT_DIR pairs → ordered dict of checkpoint lists; a bare CKPT_DIR is labelled by its registry
    name. A label given several times names one checkpoint per training seed of the same model."""
    models: dict[str, list[Path]] = {}
    for spec in specs:
        label, sep, path = spec.partition("=")
        if not sep and not Path(spec).exists():
            raise HybridnavError(
                f"--models '{spec}': no such checkpoint folder; write NAME=CHECKPOINT_DIR (e.g. gnm=runs/gnm), or the "
                "path of a `hybridnav train` output"
            )
        if not sep:
            label, path = read_config(spec)["name"], spec
        if not label or not path:
            raise HybridnavError(f"--models '{spec}': expected NAME=CHECKPOINT_DIR, e.g. gnm=runs/gnm")
        if Path(path) in models.get(label, []):
            raise HybridnavError(f"--models: {label}={path} given twice; name each checkpoint once")
        models.setdefault(label, []).append(Path(path))
    if not models:
        raise HybridnavError("--models: give at least one NAME=CHECKPOINT_DIR")
    return models


def _order(rows: dict[str, dict[str, Any]]) -> list[str]:
    rank = {name: i for i, name in enumerate(TABLE1_RANK)}
    return sorted(rows, key=lambda label: (rank.get(rows[label]["registry_name"], len(rank)), list(rows).index(label)))


def _refuse_seen_worlds(models: dict[str, list[Path]], test: list[Trajectory], every_recording: bool) -> None:
    """Refuse to score a shipped checkpoint on recordings from worlds it was trained or chosen on (its manifest's
    world seeds): `data generate`'s default seed 0 gives exactly the shipped models' training worlds."""
    for label, paths in models.items():
        for path in paths:
            seen = seen_worlds(str(path))
            overlap = sorted({t.name for t in test if world_of(t.name) in seen})
            if overlap:
                side = "every recording" if every_recording else "the test side of the split"
                raise HybridnavError(
                    f"--models {label}={path}: {len(overlap)} recording(s) of {side} come from worlds it was trained "
                    f"or chosen on (first: {overlap[0]}; its worlds: docs/pretrained.md, hybridnav pretrained list); "
                    "generate data with another --seed, e.g. `hybridnav data generate --seed 7`"
                )


def write_tables(
    rows: dict[str, dict[str, Any]],
    out: Path,
    notes: list[str],
    references: dict[str, dict[str, float]] | None = None,
    recordings: int = 2,
) -> None:
    """table1.md (paper layout with a side column of the paper's figures, then the actions table), table1.csv,
    actions.csv and table1.json. With fewer than two test `recordings` no interval is printed: the bootstrap
    resamples recordings, and one recording resampled is itself, an interval of zero width that means nothing."""
    out.mkdir(parents=True, exist_ok=True)
    order = _order(rows)
    lines = [
        "# Table I: temporal distance prediction (test split)",
        "",
    ]
    cells = []
    for label in order:
        row = rows[label]
        paper = PAPER.get(row["registry_name"])
        side = " / ".join(f"{paper[c]:.2f}" for c in COLUMNS) if paper else "—"
        figures = (fmt_interval(row[c]) if recordings > 1 else f"{row[c][0]:.2f}" for c in COLUMNS)
        cells.append([label, *figures, side])
    lines += markdown_table(["model", *(HEADERS[c] for c in COLUMNS), "paper (far/close, ≤3, ≤2, ≤1)"], cells)
    legend = (
        "Figures are percent with 95% bootstrap intervals over test recordings."
        if recordings > 1
        else f"Figures are percent, with no interval: the test side holds {recordings} recording, and the 95% "
        "bootstrap resamples recordings (samples along one are strongly correlated), so it needs two or more."
    )
    lines += ["", legend, ""]
    lines += [f"- {note}" for note in notes]
    seeds = group_summary(rows, COLUMNS)
    lines += seed_table(seeds, COLUMNS, HEADERS)
    action_rows = action_table({k: rows[k] for k in order}, references or {}) if references else []
    if action_rows:
        lines += ["", "## Actions: proposed waypoints against the recorded future", ""]
        lines += markdown_table(ACTION_HEADER, action_rows) + ["", ACTION_NOTE]
    lines += ["", "Checkpoints:", ""]
    lines += [
        f"- {label}: {provenance_line(CheckpointProvenance(**rows[label]['provenance']))}; "
        f"{rows[label]['n_pairs']} far/close pairs ({rows[label]['n_far_negatives']} negatives), "
        f"{rows[label]['n_samples']} distance samples, MAE {rows[label]['mean_abs_error']:.2f} steps"
        for label in order
    ]
    atomic_write(out / "table1.md", lambda tmp: tmp.write_text("\n".join(lines) + "\n", encoding="utf-8"))

    write_csv_rows(out / "table1.csv", _table_csv_rows(rows, order))
    write_csv_rows(out / "actions.csv", [ACTION_HEADER[:-1] + ["verdict"], *action_rows])
    doc = {"rows": {k: rows[k] for k in order}, "seeds": seeds, "notes": notes, "action_references": references}
    # last: a run whose table1.json exists has every other file of the table whole beside it
    text = json.dumps(doc, indent=2, default=str)
    atomic_write(out / "table1.json", lambda tmp: tmp.write_text(text, encoding="utf-8"))


def _table_csv_rows(rows: dict[str, dict[str, Any]], order: Sequence[str]) -> list[list[Any]]:
    """Table I's rows with their intervals, the paper's figures and each checkpoint's provenance, header first."""
    header = (
        ["model", "registry_name"]
        + [f"{c}{s}" for c in COLUMNS for s in ("", "_low", "_high")]
        + [f"paper_{c}" for c in COLUMNS]
        + ["n_pairs", "n_samples", "checkpoint", "epoch", "weights_sha256", "train_seed"]
    )
    out: list[list[Any]] = [header]
    for label in order:
        row, paper = rows[label], PAPER.get(rows[label]["registry_name"], {})
        prov = row["provenance"]
        out.append(
            [label, row["registry_name"]]
            + [f"{v:.4f}" for c in COLUMNS for v in row[c]]
            + [paper.get(c, "") for c in COLUMNS]
            + [row["n_pairs"], row["n_samples"]]
            + [prov["checkpoint_dir"], prov["epoch"], prov["weights_sha256"][:SHORT_HASH], prov.get("seed", "")]
        )
    return out


def _row_labels(models: dict[str, list[Path]], provs: dict[Path, CheckpointProvenance]) -> dict[str, tuple[str, Path]]:
    """Table row label → (group label, checkpoint). One checkpoint keeps its label; several become one row
    per training seed, each of which must hold the same model, trained with a different seed."""
    out: dict[str, tuple[str, Path]] = {}
    for label, paths in models.items():
        if len(paths) == 1:
            out[label] = (label, paths[0])
            continue
        names_seen = {provs[p].name for p in paths}
        if len(names_seen) > 1:
            raise HybridnavError(
                f"--models {label}=…: the checkpoints hold {', '.join(sorted(names_seen))}; one label's "
                "checkpoints are training seeds of one model, give the others their own labels"
            )
        for path in paths:
            row = seed_label(label, provs[path].seed)
            if row in out:
                raise HybridnavError(
                    f"--models {label}={path}: a second checkpoint trained with seed {provs[path].seed}; "
                    f"one label's checkpoints must differ in their training seed"
                )
            out[row] = (label, path)
    return out


def checked_local_models(
    models: dict[str, list[Path]], use: str
) -> tuple[dict[str, tuple[str, Path]], dict[str, CheckpointProvenance]]:
    """Every --models checkpoint read and checked in full before any data is read: each row's (label, checkpoint)
    and provenance. Only learned local models are taken, and a label that names a registered local model must
    hold that model."""
    by_path = {p: checkpoint_provenance(p) for paths in models.values() for p in paths}
    labels = _row_labels(models, by_path)
    provs = {row: by_path[path] for row, (_, path) in labels.items()}
    for label, prov in provs.items():
        path = labels[label][1]
        if prov.kind != "local_model":
            raise HybridnavError(
                f"{prov.checkpoint_dir}/config.json: kind is '{prov.kind}', {use} "
                "takes learned local models (lbpm, gnm, viking, vint, nomad, plugins) only"
            )
        declared = labels[label][0].lower()  # a label that names a model (GNM, viking) claims to be it
        if declared in names("local_model"):
            require_model(
                prov,
                ("local_model",),
                declared,
                f"--models {labels[label][0]}={path}",
                f"pass {prov.name}={path}, or a label that names no model (mine={path})",
            )
    return labels, provs


def run_offline(
    data_dir: str | Path,
    models: dict[str, Path] | dict[str, list[Path]],
    out_dir: str | Path,
    dataset: str | None = None,
    device: str = "auto",
    seed: int = 0,
    every_recording: bool = False,
) -> dict[str, dict[str, Any]]:
    """Score every checkpoint on the data dir's test split and write Table I; returns the rows. A label
    with a list of checkpoints (one per training seed) gives a row per seed and their mean. With
    `every_recording` the whole data dir is the test set: data generated apart from every training run
    (`reproduce --plan pretrained`), which has no train side to split off."""
    dev = resolve_device(device)
    models = {k: [Path(p) for p in v] if isinstance(v, (list, tuple)) else [Path(v)] for k, v in models.items()}
    labels, provs = checked_local_models(models, "Table I")
    # Each model reads the frames at the size it was trained at; samples and pairs depend only on the
    # trajectories' poses and lengths, so every model is still scored on the same pairs.
    by_size: dict[tuple[int, int], tuple[SampleIndex, FarClosePairs, list[Trajectory]]] = {}
    actions: dict[tuple[int, int], tuple[SampleIndex, np.ndarray]] = {}
    rows: dict[str, dict[str, Any]] = {}
    for label, (group, path) in labels.items():
        prov = provs[label]
        size = (int(prov.config.get("image_width", 128)), int(prov.config.get("image_height", 96)))
        if size not in by_size:
            trajectories = read_trajectories(data_dir, dataset, image_width=size[0], image_height=size[1])
            test = (
                [t for t in trajectories if len(t) >= frames_needed(CONTEXT_SIZE, HORIZON)]
                if every_recording
                else split_trajectories(data_dir, trajectories).test
            )
            test_index = SampleIndex(
                test, context_size=CONTEXT_SIZE, max_distance=MAX_DISTANCE, horizon=HORIZON, seed=seed + 1
            )
            _refuse_seen_worlds(models, test, every_recording)
            by_size[size] = (test_index, FarClosePairs.build(test, seed=seed + 7), test)
            actions[size] = action_samples(test, CONTEXT_SIZE, seed + 11)
        test_index, pairs, test = by_size[size]
        model = require_learned(load_model(path, dev), prov.name, "Table I (`hybridnav eval offline`)")
        rows[label] = {
            **score_model(model, test_index, pairs, test, dev, label, seed),
            "actions": score_actions(model, *actions[size], seed, label),
            "registry_name": prov.name,
            "provenance": prov.to_dict(),
            **({"group": group, "train_seed": prov.seed} if len(models[group]) > 1 else {}),
        }
    split = "every recording, held out from training" if every_recording else f"split {Path(data_dir) / 'split.json'}"
    notes = [
        f"data: {data_dir} ({len(test)} test trajectories from {len({recording(t.name) for t in test})} "
        f"recordings; {split})"
    ]
    # The references read only poses, which every image size shares.
    references = reference_figures(*next(iter(actions.values()))) if actions else {}
    write_tables(rows, Path(out_dir), notes, references, len({recording(t.name) for t in test}))
    return rows


def table_one(
    data_dir: str | Path,
    models: Sequence[str],
    out_dir: str | Path,
    dataset: str | None = None,
    device: str = "auto",
    seed: int = 0,
    every_recording: bool = False,
) -> dict[str, dict[str, Any]]:
    """`hybridnav eval offline`: run_offline on NAME=CKPT specs, refusing an --out that would overwrite the
    data, and printing the table; returns the rows."""
    from hybridnav.outputs import check_not_an_input, check_output_dir

    check_output_dir(out_dir)
    check_not_an_input(out_dir, {"--data": data_dir})
    rows = run_offline(data_dir, parse_models(models), out_dir, dataset, device, seed, every_recording)
    out = Path(out_dir)
    print((out / "table1.md").read_text(encoding="utf-8"))
    print(f"wrote {out / 'table1.md'}, {out / 'table1.csv'} and {out / 'table1.json'}")
    return rows
