"""`hybridnav pretrained list|export|check`: the trained weights shipped inside the package.

`export` turns a finished cpu-plan run into the shipped set (hybridnav/pretrained/) and scores it on a small
check set: recordings generated from world seeds no training used, so `check` (and the tests) can regenerate
the same recordings later and see whether the shipped weights, with today's code, still give the figures
the manifest recorded.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path
from typing import Any

from hybridnav.errors import HybridnavError

# 2 worlds × 2 recordings × 150 frames, from world seeds 2000+ (the cpu plan trains on seed 0's, 0–11).
CHECK_SEED = 2
CHECK_GENERATE = [
    "--worlds",
    "2",
    "--steps",
    "150",
    "--trajectories-per-world",
    "2",
    "--seed",
    str(CHECK_SEED),
    "--world-param",
    "size_m=120",
    "--explore-param",
    "goal_min=2.0",
    "--explore-param",
    "goal_max=6.0",
]


def generate_check_set(parser: argparse.ArgumentParser, out: Path, terrain: str) -> Path:
    """The check set's recordings in `out` (resumed if there), on the terrain the weights were trained on."""
    terrain_arg = ["--world-param", f'terrain="{terrain}"']
    args = parser.parse_args(["data", "generate", "--out", str(out), *CHECK_GENERATE, *terrain_arg])
    args.func(args)
    return out


def check_figures(data: Path, models: list[str], out: Path) -> dict[str, list[float]]:
    """Far/close [value, low, high] of each shipped local model on every recording of `data`."""
    from hybridnav.eval.offline.temporal_distance import run_offline
    from hybridnav.pretrained import PREFIX

    rows = run_offline(data, {m: Path(f"{PREFIX}{m}") for m in models}, out, device="cpu", every_recording=True)
    return {m: [round(float(v), 4) for v in rows[m]["far_close"]] for m in models}


# GBPM's check: its map against the truth of two worlds no training used (`hybridnav eval map`'s first two).
MAP_CHECK_WORLDS = (970000, 970001)
MAP_CHECK_TOLERANCE = 0.01  # AUROC; the same weights on the same worlds agree to about 1e-3 across hosts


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


def _local_models(doc: dict[str, Any]) -> list[str]:
    return [m for m, e in doc["checkpoints"].items() if e["kind"] == "local_model"]


def _terrain(doc: dict[str, Any]) -> str:
    terrains = {e["source"]["terrain"] for e in doc["checkpoints"].values()}
    if len(terrains) != 1:
        raise HybridnavError(f"the shipped checkpoints come from several terrains ({terrains}); re-export one run")
    return str(terrains.pop())


def run_export(args: argparse.Namespace) -> int:
    from hybridnav.pretrained import ROOT
    from hybridnav.train.export import export

    run = Path(args.run)

    def check(doc: dict[str, Any]) -> dict[str, Any]:
        folder = run / "pretrained-check"
        data = generate_check_set(args.parser, folder / "data", _terrain(doc))
        figures: dict[str, Any] = {
            "generate": [*CHECK_GENERATE, "--world-param", f'terrain="{_terrain(doc)}"'],
            "far_close": check_figures(data, _local_models(doc), folder / "table1"),
        }
        if "gbpm" in doc["checkpoints"]:
            figures["map"] = {"worlds": list(MAP_CHECK_WORLDS), **check_map(_terrain(doc))}
        return figures

    doc = export(run, ROOT, fp16=not args.fp32, only=tuple(args.only or ()), check=check)
    total = sum(e["bytes"] for e in doc["checkpoints"].values())
    print(f"shipped {len(doc['checkpoints'])} checkpoints from {run} in {ROOT} ({total / 1e6:.1f} MB)")
    return run_list(args)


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


def run_check(args: argparse.Namespace) -> int:
    from hybridnav.map_checks import constant_map_problem
    from hybridnav.pretrained import PREFIX, manifest

    for line in verify_shipped():
        print(line)
    if "gbpm" in manifest()["checkpoints"]:
        problem = constant_map_problem(f"{PREFIX}gbpm")
        print(f"warning: {problem}" if problem else f"{PREFIX}gbpm: its kept epoch's map varies (val_spread)")
    if not args.figures:
        return 0
    doc = manifest()
    recorded = doc.get("check", {}).get("far_close", {})
    with tempfile.TemporaryDirectory() as tmp:
        data = generate_check_set(args.parser, Path(tmp) / "data", _terrain(doc))
        now = check_figures(data, _local_models(doc), Path(tmp) / "table1")
    failed = 0
    if "gbpm" in doc["checkpoints"]:
        want, got = doc.get("check", {}).get("map"), check_map(_terrain(doc))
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


def run_list(args: argparse.Namespace) -> int:
    from hybridnav.pretrained import ROOT, manifest

    doc = manifest()
    if not doc["checkpoints"]:
        print(f"no checkpoints shipped in {ROOT}; `{doc.get('retrain', 'hybridnav pretrained export --run DIR')}`")
        return 0
    from hybridnav.eval.table import fmt_interval, markdown_table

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
    print("\n".join(markdown_table(header, rows)))
    commits = {e["source"]["commit"] for e in doc["checkpoints"].values()}
    print(f"\nfrom the cpu plan at commit {', '.join(sorted(str(c) for c in commits))}; retrain: `{doc['retrain']}`")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("pretrained", help="the trained checkpoints shipped with hybridnav: list, check, export")
    verbs = p.add_subparsers(dest="pretrained_command", required=True)
    verbs.add_parser("list", help="the shipped checkpoints, where each came from and its figures").set_defaults(
        func=run_list
    )
    c = verbs.add_parser("check", help="each shipped checkpoint's hash against the manifest, and that it loads")
    c.add_argument(
        "--figures",
        action="store_true",
        help="also regenerate the check set (about a minute) and compare far/close with the recorded interval",
    )
    c.set_defaults(func=run_check)
    e = verbs.add_parser("export", help="replace the shipped set with a finished cpu-plan run's chosen checkpoints")
    e.add_argument("--run", required=True, help="the --out of `hybridnav reproduce --plan cpu [--extended]`")
    e.add_argument("--fp32", action="store_true", help="store fp32 weights (default fp16: half the size)")
    e.add_argument(
        "--only",
        nargs="+",
        metavar="MODEL",
        help="replace only these shipped models (e.g. gbpm), keeping the others and their manifest entries",
    )
    e.set_defaults(func=run_export)
