"""`hybridnav eval map`: global models scored against the truth of worlds no training used.

Every model named, plus two fixed rows: `ground-truth` (the sanity row, which must score 1.0) and a constant
0.5 map (the reference a map that learned nothing scores). Each world is built once and every model predicts
on its overhead image; the metrics are hybridnav.eval.offline.map_quality's. Writes map_quality.md (the table, with
each checkpoint's provenance and the worlds), map_quality.csv (one row per model and world), and a PNG per
world with the overhead image, the truth and each model's map side by side.
"""

from __future__ import annotations

import csv
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hybridnav.costmap import CostTransform, cost_to_probability
from hybridnav.errors import HybridnavError
from hybridnav.eval.offline.map_quality import (
    auroc_between,
    calibration_error,
    class_scores,
    route_pairs,
    route_scores,
    spread,
)
from hybridnav.eval.offline.truth_classes import TRAVERSABLE_CLASSES, world_terrain_classes
from hybridnav.eval.provenance import checkpoint_provenance, provenance_line
from hybridnav.eval.table import markdown_table
from hybridnav.interfaces import GlobalModel, PrivilegedObserver
from hybridnav.models.constant import ConstantGlobalModel
from hybridnav.progress import bar
from hybridnav.registry import create
from hybridnav.types import PrivilegedInputs, RasterMap

CONSTANT = "constant 0.5 (reference)"
TRUTH = "ground-truth"
# The classes the targets name, in the table's order; reeds and shallow mud are drivable.
TABLE_CLASSES = ("deep mud", "buildings", "shrubs", "trunks", "banks", "walls and fence", "reeds", "shallow mud")


@dataclass(frozen=True)
class ModelSpec:
    """One row's model: a GBPM checkpoint under a label, or a registered global model by name."""

    label: str
    name: str
    checkpoint: str = ""


def parse_map_models(items: list[str]) -> list[ModelSpec]:
    """LABEL=CHECKPOINT for a GBPM checkpoint (pretrained:gbpm included), or NAME of a global model that needs
    no checkpoint; ground-truth is always added."""
    specs = []
    for item in items:
        label, sep, ckpt = item.partition("=")
        if sep and (not label or not ckpt):
            raise HybridnavError(f"--models {item!r}: write LABEL=CHECKPOINT (e.g. gbpm=pretrained:gbpm) or NAME")
        specs.append(ModelSpec(label, "gbpm", ckpt) if sep else ModelSpec(item, item))
    if len({s.label for s in specs}) != len(specs):
        raise HybridnavError(f"--models: labels repeat ({', '.join(s.label for s in specs)}); give each its own")
    if not any(s.name == TRUTH for s in specs):
        specs.append(ModelSpec(TRUTH, TRUTH))
    return specs


def _build(spec: ModelSpec) -> GlobalModel:
    return create("global_model", spec.name, **({"checkpoint": spec.checkpoint} if spec.checkpoint else {}))


def _predict(model: GlobalModel, world: Any) -> RasterMap:
    if isinstance(model, PrivilegedObserver):
        model.observe_privileged(PrivilegedInputs(cost_grid=world.cost_grid()))
    prob = model.predict(world.overhead_map())
    data = np.asarray(prob.data, dtype=np.float64)
    if data.shape != world.cost_grid().shape:
        raise HybridnavError(
            f"global model {type(model).__name__}: map of shape {data.shape} on a world whose grid is "
            f"{world.cost_grid().shape}; predict must return the overhead map's grid"
        )
    if not np.isfinite(data).all():
        raise HybridnavError(f"global model {type(model).__name__}: its map has NaN or inf cells")
    return prob


def score_world(
    label: str, prob: RasterMap, world: Any, pairs: list, transform: CostTransform, world_seed: int
) -> dict[str, Any]:
    """One model on one world: every figure of the table, flat, for the CSV."""
    classes = world_terrain_classes(world)
    traversable = np.isin(classes.data, TRAVERSABLE_CLASSES)
    p = np.asarray(prob.data, dtype=np.float64)
    std, width = spread(p)
    row: dict[str, Any] = {
        "model": label,
        "world_seed": world_seed,
        "auroc": auroc_between(p[traversable], p[~traversable]),
        "ece": calibration_error(p, traversable),
        "spread_std": std,
        "spread_p5_p95": width,
        "mean_p_traversable": float(p[traversable].mean()),
        "mean_p_untraversable": float(p[~traversable].mean()) if (~traversable).any() else math.nan,
    }
    for name, (mean_p, auroc, cells) in class_scores(p, classes.data).items():
        key = name.replace(" ", "_")
        row.update({f"{key}_mean_p": mean_p, f"{key}_auroc": auroc, f"{key}_cells": cells})
    true_prob = prob.with_data(cost_to_probability(world.cost_grid().data, "the world's cost grid"))
    routes = route_scores(prob.with_data(p.astype(np.float32)), true_prob, classes, pairs, transform)
    row.update({f"routes_{k}": v for k, v in asdict(routes).items() if k != "by_class"})
    row.update({f"routes_on_{name.replace(' ', '_')}": v for name, v in routes.by_class.items()})
    return row


def score_maps(
    specs: list[ModelSpec],
    world_seeds: list[int],
    world: str,
    world_params: dict[str, Any],
    pairs: int,
    transform: CostTransform,
    seed: int,
    pictures: Path | None = None,
) -> list[dict[str, Any]]:
    """Every model (and the constant) on every world; models are built first, so a bad checkpoint fails
    before any world is."""
    models = {s.label: _build(s) for s in specs}
    rows = []
    progress = bar("map quality", total=len(world_seeds), unit="world")
    for ws in world_seeds:
        w = create("world", world, **{**world_params, "world_seed": ws})
        try:
            pair_list = route_pairs(world_terrain_classes(w), pairs, np.random.default_rng([seed, ws]))
            maps = {CONSTANT: ConstantGlobalModel(0.5).predict(w.overhead_map())}
            maps.update({label: _predict(m, w) for label, m in models.items()})
            rows.extend(score_world(label, prob, w, pair_list, transform, ws) for label, prob in maps.items())
            if pictures is not None:
                from hybridnav.eval.report.map_pictures import write_map_picture

                write_map_picture(pictures / f"world{ws:06d}.png", w, maps)
        finally:
            getattr(w, "close", lambda: None)()
        progress.update(1)
    progress.close()
    return rows


def _mean(rows: list[dict[str, Any]], key: str) -> float:
    values = [float(r[key]) for r in rows if isinstance(r.get(key), (int, float)) and math.isfinite(r[key])]
    return float(np.mean(values)) if values else math.nan


def _fmt(value: float, digits: int = 3, percent: bool = False) -> str:
    if not math.isfinite(value):
        return "–"
    return f"{100 * value:.1f}%" if percent else f"{value:.{digits}f}"


def summary_rows(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per model: the mean over worlds of each figure (route counts summed), and the range of the main
    AUROC."""
    out = []
    for label in dict.fromkeys(r["model"] for r in rows):
        mine = [r for r in rows if r["model"] == label]
        keys = [k for k, v in mine[0].items() if isinstance(v, (int, float)) and k != "world_seed"]
        summary = {"model": label, "worlds": len(mine), **{k: _mean(mine, k) for k in keys}}
        for k in ("routes_found", "routes_pairs"):  # counts add up over worlds
            summary[k] = float(sum(r[k] for r in mine))
        aurocs = [r["auroc"] for r in mine if math.isfinite(r["auroc"])]
        summary["auroc_min"], summary["auroc_max"] = (min(aurocs), max(aurocs)) if aurocs else (math.nan, math.nan)
        out.append(summary)
    return out


def write_map_report(
    rows: list[dict[str, Any]], out: Path, specs: list[ModelSpec], worlds: list[int], setting: str
) -> Path:
    """map_quality.md and map_quality.csv in `out`; returns the Markdown file."""
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "map_quality.csv", "w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    header = ["model", "AUROC [min–max]", *(f"{c} AUROC" for c in TABLE_CLASSES[:6]), "ECE", "spread (std)"]
    header += ["route on untraversable", "routes touching", "length / true route", "routes found"]
    table = []
    for s in summary_rows(rows):
        cls = [_fmt(s.get(f"{c.replace(' ', '_')}_auroc", math.nan)) for c in TABLE_CLASSES[:6]]
        table.append(
            [
                s["model"],
                f"{_fmt(s['auroc'])} [{_fmt(s['auroc_min'])}–{_fmt(s['auroc_max'])}]",
                *cls,
                _fmt(s["ece"]),
                _fmt(s["spread_std"]),
                _fmt(s["routes_untraversable_share"], percent=True),
                _fmt(s["routes_touching"], percent=True),
                _fmt(s["routes_length_ratio"], 2),
                f"{s['routes_found']:.0f}/{s['routes_pairs']:.0f}",
            ]
        )
    means = [
        [s["model"], *(_fmt(s.get(f"{c.replace(' ', '_')}_mean_p", math.nan)) for c in ("open ground", *TABLE_CLASSES))]
        for s in summary_rows(rows)
    ]
    straight = _mean(rows, "routes_straight_untraversable_share")
    lines = [
        "# Global maps against the truth",
        "",
        f"{len(worlds)} world(s), seeds {', '.join(str(w) for w in worlds)}; {setting}. AUROC: a traversable "
        "cell scoring above an untraversable one; per class, open ground above that class. Routes: grid A* on "
        "the map's cost between random pairs, scored on the truth (the straight line puts "
        f"{_fmt(straight, percent=True)} "
        "of its length on untraversable cells).",
        "",
        *markdown_table(header, table),
        "",
        "Mean probability per truth class (reeds and shallow mud are drivable):",
        "",
        *markdown_table(["model", "open ground", *TABLE_CLASSES], means),
        "",
        "Checkpoints:",
        "",
    ]
    for spec in specs:
        if spec.checkpoint:
            lines.append(f"- {spec.label}: {provenance_line(checkpoint_provenance(spec.checkpoint))}")
        else:
            lines.append(f"- {spec.label}: the registered global model `{spec.name}` (no weights)")
    path = out / "map_quality.md"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def run_map_eval(
    models: list[str],
    out: str | Path,
    world_seed: int = 970000,
    worlds: int = 5,
    world: str = "mujoco-outdoor",
    world_params: dict[str, Any] | None = None,
    pairs: int = 50,
    cost_weight: float = 1.0,
    p_lethal: float = 0.05,
    seed: int = 0,
) -> Path:
    """`hybridnav eval map`: every model in `models` (LABEL=CKPT or NAME) on `worlds` worlds from `world_seed`,
    with the table, the CSV and a picture per world written into `out`; returns map_quality.md."""
    from hybridnav.outputs import check_output_dir

    check_output_dir(out)
    specs = parse_map_models(models)
    params = dict(world_params or {})
    seeds = [world_seed + i for i in range(worlds)]
    transform = CostTransform(weight=cost_weight, p_lethal=p_lethal)
    out = Path(out)
    rows = score_maps(specs, seeds, world, params, pairs, transform, seed, out / "pictures")
    setting = f"{world} {params}; routes on cost 1 + {cost_weight:g}·(−log p), lethal below p = {p_lethal:g}"
    path = write_map_report(rows, out, specs, seeds, setting)
    print(path.read_text(encoding="utf-8"))
    print(f"wrote {path}, {out / 'map_quality.csv'} and a picture per world in {out / 'pictures'}")
    return path
