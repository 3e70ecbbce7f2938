"""A finished `reproduce --plan cpu` run's chosen checkpoints → the shipped set and its manifest.

The manifest is what a user reads before trusting a shipped row: per checkpoint the model and config, the
sha256 of the shipped weights, the plan, run and epoch it came from with the validation score that chose it,
the terrain, data recipe and training world seeds, the commit, and its validation and Table I figures. The
world seeds let `reproduce --plan pretrained` prove that its own worlds are ones no training saw.

fp16 storage halves the set. It changes the weights by at most one fp16 rounding, and docs/pretrained.md
records Table I from the stored weights beside the run's own, which is what decides whether it is kept.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import load_file

from hybridnav.checkpoint import (
    CONFIG,
    TRAINER,
    WEIGHTS,
    kept_epoch_record,
    read_config,
    resolve,
    trainer_info,
    write_weights,
)
from hybridnav.errors import HybridnavError
from hybridnav.io import file_sha256, read_json, write_json
from hybridnav.map_checks import constant_map_problem
from hybridnav.pretrained import FORMAT, MANIFEST, PREFIX, world_of
from hybridnav.source_identity import checkout_commit

SHIPPED = ("lbpm", "gnm", "viking", "vint", "nomad", "gbpm")  # what a cpu plan (--extended) trains
# The plans whose runs `pretrained export` accepts, and the command that remakes a set from each (the cpu plan
# trains ViNT and NoMaD only with --extended).
SHIPPING_PLANS = {
    "ship": "hybridnav reproduce --plan ship --out runs/ship && hybridnav pretrained export --run runs/ship",
    "cpu": "hybridnav reproduce --plan cpu --extended --out runs/cpu && hybridnav pretrained export --run runs/cpu",
}
RETRAIN = SHIPPING_PLANS["ship"]
_TRAINER_KEYS = ("epoch", "epochs", "seed", "selection", "settings")  # what provenance reads; not the optimiser


def _commit(run: Path, log: dict[str, Any], stage: str) -> str | None:
    """The commit a stage first ran at (reproduce.json records each stage's); for a run that predates that
    record, the checkout the run folder sits in (None outside git)."""
    commits = log.get("stages", {}).get(stage, {}).get("commits") or [checkout_commit(run)]
    return commits[0]


def _table1_rows(run: Path) -> dict[str, Any]:
    """Table I rows (eval offline's table1.json) by registry name, from the extended table when there is one."""
    for folder in ("table1-extended", "table1"):
        path = run / folder / "table1.json"
        if path.is_file():
            rows = read_json(path, "rerun the plan's Table I stage").get("rows", {})
            return {row["registry_name"]: row for row in rows.values()}
    return {}


def _figures(row: dict[str, Any] | None) -> dict[str, Any] | None:
    """Table I's figures of one row: percent as [value, low, high], and the counts behind them."""
    if row is None:
        return None
    keys = ("far_close", "le3", "le2", "le1", "n_pairs", "n_samples", "mean_abs_error")
    return {k: row[k] for k in keys if k in row}


def _world_seeds(names: list[str]) -> list[int]:
    return sorted({w for n in names if (w := world_of(n)) is not None})


def _gbpm_data(run: Path, recipe: dict[str, Any]) -> dict[str, Any]:
    """GBPM's manifest `data` from map_worlds.json beside its checkpoint: its own worlds (route-only worlds train
    it and the split's test worlds never reach it, so the local models' split would misstate them) and the
    recipe plus how its map routes were driven."""
    sides = read_json(run / "gbpm" / "map_worlds.json", "retrain GBPM with this version (`hybridnav train gbpm`)")
    worlds = {"train": sorted(sides.get("train", [])), "val": sorted(sides.get("val", [])), "test": []}
    return {"recipe": {**recipe, "map_routes": sides.get("map_routes", [])}, "world_seeds": worlds}


def copy_checkpoint(ckpt: Path, dest: Path, fp16: bool, retrain: str) -> dict[str, Any]:
    """Write `ckpt` as a shipped checkpoint directory `dest`: its weights (fp16 on request), config.json
    with the new hash and the retrain command, and the trainer facts provenance reads. Returns config.json."""
    meta = read_config(ckpt)
    state = load_file(str(ckpt / WEIGHTS))
    if fp16:
        state = {k: v.to(torch.float16) if v.is_floating_point() else v for k, v in state.items()}
    tmp = dest.with_name(f".{dest.name}.tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    write_weights(state, tmp / WEIGHTS)
    meta = {**meta, "weights_sha256": file_sha256(tmp / WEIGHTS), "retrain": retrain}
    meta["weights_dtype"] = "float16" if fp16 else "float32"
    (tmp / CONFIG).write_text(json.dumps(meta, indent=2, sort_keys=True), encoding="utf-8")
    info = trainer_info(ckpt)
    trainer = {k: v for k, v in info.items() if k in _TRAINER_KEYS}
    # The kept epoch's own record, so checks that read its figures (the near-constant map guard) work shipped.
    kept = kept_epoch_record(info)
    trainer["history"] = [kept] if kept else []
    (tmp / TRAINER).write_text(json.dumps(trainer, indent=2, sort_keys=True), encoding="utf-8")
    shutil.rmtree(dest, ignore_errors=True)
    os.replace(tmp, dest)
    return meta


def write_manifest(dest: Path, doc: dict[str, Any]) -> None:
    """The one writer of the shipped set's manifest.json (atomically: a reader sees the old or the new one)."""
    write_json(dest / MANIFEST, doc, newline=True)


def export(
    run: Path,
    dest: Path,
    fp16: bool,
    only: tuple[str, ...] = (),
    check: Callable[[dict[str, Any]], dict[str, Any]] | None = None,
) -> dict[str, Any]:
    """Replace the shipped set in `dest` with `run`'s chosen checkpoints; returns the manifest written.

    `only` replaces just those models and keeps every other shipped entry as it was (its weights and its
    manifest record), so one retrained model can be shipped without retraining the rest. `check(manifest)`
    scores the new set on the check set (`hybridnav pretrained check --figures` compares against it): it runs
    once the manifest is written, since it loads the set through it, and its result is the manifest's "check"."""
    log = read_json(run / "reproduce.json", f"{run} is not a finished `hybridnav reproduce` run")
    if log.get("plan") not in SHIPPING_PLANS:
        raise HybridnavError(
            f"{run / 'reproduce.json'}: key 'plan' is {log.get('plan')!r}; the shipped set comes from the ship plan "
            f"(`{RETRAIN}`) or the cpu plan"
        )
    data = read_json(run / "data" / "manifest.json", "the run's data folder is incomplete")
    split = read_json(run / "data" / "split.json", "train a model on the run's data first")
    table1 = _table1_rows(run)
    unknown = sorted(set(only) - set(SHIPPED))
    if unknown:
        raise HybridnavError(f"--only {', '.join(unknown)}: not a shipped model; models: {', '.join(SHIPPED)}")
    found = [m for m in SHIPPED if (run / m).is_dir() and (not only or m in only)]
    if not found or (only and len(found) < len(only)):
        missing = sorted(set(only or SHIPPED) - set(found))
        raise HybridnavError(f"{run}: no trained model folder for {', '.join(missing)}; run the plan to its end")
    kept, previous = {}, {}
    if only:
        previous = read_json(dest / MANIFEST, "export the whole set first (without --only)")
        kept = {m: e for m, e in previous.get("checkpoints", {}).items() if m not in found}
    if "gbpm" in found:
        problem = constant_map_problem(run / "gbpm")
        if problem:
            raise HybridnavError(f"pretrained export refuses it: {problem}")
    recipe: dict[str, Any] = {
        k: data[k] for k in ("seed", "steps", "world", "world_params", "trajectories_per_world") if k in data
    }
    recipe.update({k: data[k] for k in ("explore_params", "world_generator") if k in data})
    gbpm_data = _gbpm_data(run, recipe) if "gbpm" in found else {}  # read before anything is written
    # The run by its name, and each checkpoint within it: an absolute path says only where one machine kept it.
    source = {"plan": log["plan"], "run": run.resolve().name, "terrain": log.get("terrain")}
    worlds = {side: _world_seeds(split.get(side, [])) for side in ("train", "val", "test")}
    entries = {}
    dest.mkdir(parents=True, exist_ok=True)
    for model in found:
        ckpt = resolve(run / model)
        trainer = trainer_info(ckpt)  # before the copy, which keeps only what provenance reads
        meta = copy_checkpoint(ckpt, dest / model, fp16, SHIPPING_PLANS[log["plan"]])
        chosen = kept_epoch_record(trainer)
        entries[model] = {
            "reference": f"{PREFIX}{model}",
            "kind": meta["kind"],
            "model": meta["name"],
            "config": meta["config"],
            "sha256": meta["weights_sha256"],
            "weights_dtype": meta["weights_dtype"],
            "bytes": (dest / model / WEIGHTS).stat().st_size,
            "source": {
                **source,
                "commit": _commit(run, log, f"train {model}"),
                "checkpoint": ckpt.relative_to(run).as_posix(),
                "source_sha256": read_config(ckpt)["weights_sha256"],
                "epoch": trainer.get("epoch"),
                "epochs": trainer.get("epochs"),
                "training_seed": trainer.get("seed"),
                "selection": trainer.get("selection"),
            },
            "trained_with": meta.get("trained_with"),
            "data": gbpm_data if model == "gbpm" else {"recipe": recipe, "world_seeds": worlds},
            "figures": {
                "validation": {k: v for k, v in chosen.items() if k.startswith("val_")},
                "table1": _figures(table1.get(meta["name"])) if meta["kind"] == "local_model" else None,
            },
        }
    doc = {"format": FORMAT, "retrain": SHIPPING_PLANS[log["plan"]], "checkpoints": {**kept, **entries}}
    for said in ("notes", "world_generator_history"):  # what was said of the entries kept as they were still holds
        if kept and previous.get(said):
            doc[said] = previous[said]
    write_manifest(dest, doc)
    if check is not None:
        doc["check"] = check(doc)
        write_manifest(dest, doc)
    return doc
