"""The shipped weights' check set: are the checkpoints in hybridnav/pretrained/ the ones the manifest names, and
do they, with today's code, still give the figures recorded when they were exported?

The check set is recordings generated from world seeds no training used (the cpu plan trains on seed 0's worlds,
0–11; these are 2000+), so `hybridnav pretrained check --figures` and the tests can regenerate the same
recordings at any time, and GBPM's map is scored against the truth of two worlds no training used (the first
two of `hybridnav eval map`).
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

from hybridnav.errors import HybridnavError

# 2 worlds × 2 recordings × 150 frames, from world seeds 2000+.
CHECK_SET: dict[str, Any] = {
    "worlds": 2,
    "steps": 150,
    "trajectories_per_world": 2,
    "seed": 2,
    "world_params": {"size_m": 120},
    "explore_params": {"goal_min": 2.0, "goal_max": 6.0},
}
MAP_CHECK_WORLDS = (970000, 970001)
MAP_CHECK_TOLERANCE = 0.01  # AUROC; the same weights on the same worlds agree to about 1e-3 across hosts


def _check_set(out: Path, terrain: str) -> dict[str, Any]:
    return {**CHECK_SET, "out": out, "world_params": {**CHECK_SET["world_params"], "terrain": terrain}}


def generate_check_set(out: Path, terrain: str) -> Path:
    """The check set's recordings in `out` (resumed if there), on the terrain the weights were trained on."""
    from hybridnav.data.make_dataset import generate_dataset

    generate_dataset(**_check_set(out, terrain))
    return out


def check_figures(data: Path, models: list[str], out: Path) -> dict[str, list[float]]:
    """Far/close [value, low, high] of each shipped local model on every recording of `data`."""
    from hybridnav.eval.offline.temporal_distance import run_offline
    from hybridnav.pretrained import PREFIX

    rows = run_offline(data, {m: Path(f"{PREFIX}{m}") for m in models}, out, device="cpu", every_recording=True)
    return {m: [round(float(v), 4) for v in rows[m]["far_close"]] for m in models}


def check_map(terrain: str) -> dict[str, float]:
    """The shipped GBPM's mean AUROC and spread against the truth on MAP_CHECK_WORLDS."""
    from hybridnav.costmap import CostTransform
    from hybridnav.eval.offline.map_eval import ModelSpec, score_maps, summary_rows
    from hybridnav.pretrained import PREFIX

    spec = ModelSpec("gbpm", "gbpm", f"{PREFIX}gbpm")
    params = {"size_m": 120.0, "terrain": terrain}
    rows = score_maps([spec], list(MAP_CHECK_WORLDS), "mujoco-outdoor", params, 0, CostTransform(), 0)
    (mine,) = (r for r in summary_rows(rows) if r["model"] == "gbpm")
    return {"auroc": round(mine["auroc"], 4), "spread_std": round(mine["spread_std"], 4)}


def local_models(doc: dict[str, Any]) -> list[str]:
    """The shipped local models of a manifest."""
    return [m for m, e in doc["checkpoints"].items() if e["kind"] == "local_model"]


def shipped_terrain(doc: dict[str, Any]) -> str:
    """The one terrain every shipped checkpoint was trained on: the check set is generated on it."""
    terrains = {e["source"]["terrain"] for e in doc["checkpoints"].values()}
    if len(terrains) != 1:
        raise HybridnavError(f"the shipped checkpoints come from several terrains ({terrains}); re-export one run")
    return str(terrains.pop())


def export_figures(run: Path, doc: dict[str, Any]) -> dict[str, Any]:
    """The manifest's "check": a newly exported set scored on the check set, in `run`/pretrained-check."""
    from hybridnav.data.make_dataset import generate_command

    folder, terrain = run / "pretrained-check", shipped_terrain(doc)
    data = generate_check_set(folder / "data", terrain)
    command = generate_command(**_check_set(data, terrain))
    figures: dict[str, Any] = {
        "generate": command[command.index("--worlds") :],  # the folder is the reader's to choose
        "far_close": check_figures(data, local_models(doc), folder / "table1"),
    }
    if "gbpm" in doc["checkpoints"]:
        figures["map"] = {"worlds": list(MAP_CHECK_WORLDS), **check_map(terrain)}
    return figures


def verify_shipped() -> list[str]:
    """One line per shipped checkpoint: its hash against the manifest, and whether it rebuilds and loads."""
    from hybridnav.checkpoint import WEIGHTS, verify_checkpoint
    from hybridnav.io import file_sha256
    from hybridnav.pretrained import PREFIX, ROOT, manifest

    lines = []
    for name, entry in sorted(manifest()["checkpoints"].items()):
        weights = ROOT / name / WEIGHTS
        if not weights.is_file() or file_sha256(weights) != entry["sha256"]:
            raise HybridnavError(
                f"{weights}: missing, or its sha256 differs from {ROOT / 'manifest.json'}; reinstall hybridnav"
            )
        verify_checkpoint(f"{PREFIX}{name}")
        lines.append(f"{PREFIX}{name}: sha256 {entry['sha256'][:12]} matches the manifest, and it loads")
    return lines


def check_shipped(figures: bool) -> int:
    """`hybridnav pretrained check [--figures]`: prints a line per check; returns 1 when a figure is off."""
    from hybridnav.map_checks import constant_map_problem
    from hybridnav.pretrained import PREFIX, manifest

    for line in verify_shipped():
        print(line)
    if "gbpm" in manifest()["checkpoints"]:
        problem = constant_map_problem(f"{PREFIX}gbpm")
        print(f"warning: {problem}" if problem else f"{PREFIX}gbpm: its kept epoch's map varies (val_spread)")
    if not figures:
        return 0
    doc = manifest()
    recorded = doc.get("check", {}).get("far_close", {})
    with tempfile.TemporaryDirectory() as tmp:
        data = generate_check_set(Path(tmp) / "data", shipped_terrain(doc))
        now = check_figures(data, local_models(doc), Path(tmp) / "table1")
    failed = 0
    if "gbpm" in doc["checkpoints"]:
        want, got = doc.get("check", {}).get("map"), check_map(shipped_terrain(doc))
        ok = want is not None and abs(got["auroc"] - want["auroc"]) <= MAP_CHECK_TOLERANCE
        failed += not ok
        was = "not recorded" if want is None else f"recorded {want['auroc']:.3f}"
        print(
            f"{PREFIX}gbpm: AUROC against the truth {got['auroc']:.3f} (spread {got['spread_std']:.3f}) on worlds "
            f"{', '.join(map(str, MAP_CHECK_WORLDS))}, {was}: {'ok' if ok else 'OFF'}"
        )
    for model, (value, low, high) in sorted(now.items()):
        want = recorded.get(model)
        ok = want is not None and want[1] <= value <= want[2]
        failed += not ok
        was = "not recorded" if want is None else f"recorded {want[0]:.1f} [{want[1]:.1f}–{want[2]:.1f}]"
        verdict = "ok" if ok else "OFF"
        print(f"{PREFIX}{model}: far/close {value:.1f} [{low:.1f}–{high:.1f}] on the check set, {was}: {verdict}")
    return 1 if failed else 0


def shipped_table() -> list[str]:
    """`hybridnav pretrained list`: the shipped checkpoints, where each came from and its figures, as lines."""
    from hybridnav.eval.table import fmt_interval, markdown_table
    from hybridnav.pretrained import ROOT, manifest

    doc = manifest()
    if not doc["checkpoints"]:
        return [f"no checkpoints shipped in {ROOT}; `{doc.get('retrain', 'hybridnav pretrained export --run DIR')}`"]
    rows = []
    for _, e in sorted(doc["checkpoints"].items()):
        src, fig = e["source"], e["figures"]
        sel = src.get("selection") or {}
        val = fig["validation"].get("val_far_close", fig["validation"].get("val_auroc"))
        t1 = fig.get("table1") and fig["table1"]["far_close"]
        rows.append(
            [
                e["reference"],
                e["model"],
                f"{src['epoch']} of {src['epochs']} ({sel.get('metric', '—')})",
                "—" if val is None else f"{100 * val:.1f}",
                fmt_interval(t1) if t1 else "—",
                e["sha256"][:12],
                f"{e['bytes'] / 1e6:.2f}",
            ]
        )
    header = ["reference", "model", "epoch (chosen on)", "validation (far/close, GBPM: AUROC)", "Table I far/close"]
    header += ["sha256", "MB"]
    commits = {e["source"]["commit"] for e in doc["checkpoints"].values()}
    return [
        *markdown_table(header, rows),
        f"\nfrom the cpu plan at commit {', '.join(sorted(str(c) for c in commits))}; retrain: `{doc['retrain']}`",
    ]
