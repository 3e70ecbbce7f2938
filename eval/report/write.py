"""The paper's closed-loop tables and more, from a result store (`hybridnav eval report DIR --out DIR`).

Tables II (success per difficulty, Wilson 95% intervals) and III (average displacement and velocity,
bootstrap 95% intervals) use the exploration scenarios without degradation knobs, with the paper's
figures beside ours. When agents of more than one class ran (classical: no learned local model;
hybrid: a learned one inside a global route; learned), one table puts the classes side by side per
band and route. Ablation tables group agents (or scenarios) that differ in exactly one setting,
so each table isolates one cause. Everything is written as Markdown (report.md, linking the rest),
CSV and PNG.

Python API: `write_report(store_dir, out_dir) -> Path` of report.md.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

from hybridnav.errors import HybridnavError
from hybridnav.eval.closed_loop.store import EpisodeRow, ResultStore
from hybridnav.eval.report.comparisons import Report
from hybridnav.eval.report.plots import plot_success_vs_difficulty, plot_success_vs_distance, plot_trajectories

# Success against measured episode difficulty (docs/difficulty.md), beside success against distance.
DIFFICULTY_PLOTS = ("difficulty_clearance_min_m", "difficulty_tortuosity", "difficulty_hazard_share")


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in text).strip("_").lower()[:60]


def write_report(store_dir: str | Path, out_dir: str | Path) -> Path:
    """Write report.md with its CSV tables and PNG plots into out_dir; returns the report's path."""
    with ResultStore(store_dir, create=False) as store:
        rows, overheads, meta = store.rows(), store.overheads(), store.meta()
    if not rows:
        raise HybridnavError(f"{store_dir}: the result store has no episodes yet; run `hybridnav eval run` first")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    head = meta.get("experiment", {})
    report = Report(rows, list(head.get("agents", [])), list(head.get("scenarios", [])))
    rows = report.rows
    name = head.get("name", Path(store_dir).name)
    tables = [report.table2(), report.table3(), *[t for t in (report.side_by_side(),) if t], report.per_scenario()]
    tables += [t for t in (report.routes(), report.versus(), report.claims(), report.planners()) if t]
    tables += report.ablations()
    tables += [t for t in (report.failure_reasons(), report.provenance(), report.failures()) if t]
    parts = [
        f"# Closed-loop evaluation: {name}",
        "",
        f"{len(rows)} episodes in the store ({len(report.ok)} ran to the end, "
        f"{len(rows) - len(report.ok)} crashed). Episodes per cell and 95% intervals are shown in every table.",
        "",
    ]
    untrained = sorted({r.agent for r in report.ok if r.metrics.get("random_init")})
    if untrained:
        parts += [
            f"**Untrained local models (random init, no checkpoint):** {', '.join(untrained)}. Their "
            "numbers measure the harness, not the method.",
            "",
        ]
    if any(t.title == "Checkpoint provenance" for t in tables):
        parts += [
            "The checkpoint behind each learned agent (directory, epoch, weights hash, config): "
            "[Checkpoint provenance](#checkpoint-provenance).",
            "",
        ]
    sources = sorted({str(r.metrics.get("shortest_path_source")) for r in report.ok})
    parts += [
        f"SPL's shortest path is the geodesic to the goal minus the success radius (docs/metrics.md); the "
        f"geodesic comes from: {', '.join(sources)}.",
        "",
    ]
    for t in tables:
        csv_name = f"{_slug(t.title)}.csv"
        t.write_csv(out / csv_name)
        parts += [t.markdown(), f"CSV: [{csv_name}]({csv_name})", ""]
    plot_success_vs_distance(report, out / "success_vs_distance.png")
    parts += ["## Plots", "", "![success vs goal distance](success_vs_distance.png)", ""]
    for metric in DIFFICULTY_PLOTS:
        rows_m = [
            {"agent": r.agent, "success": bool(r.metrics["success"]), metric: float(r.metrics[metric])}
            for r in report.ok
            if isinstance(r.metrics.get(metric), (int, float)) and math.isfinite(r.metrics[metric])
        ]
        if len({row[metric] for row in rows_m}) >= 4:  # a plot needs spread to bin by
            png = f"success_vs_{metric}.png"
            plot_success_vs_difficulty(rows_m, metric, out / png)
            parts += [f"![success vs {metric}]({png})", ""]
    for scenario in report.scenarios:
        worlds = list(dict.fromkeys(r.world for r in report.ok if r.scenario == scenario))[:2]
        for world in worlds:
            png = f"trajectories_{_slug(scenario)}_{world}.png"
            plot_trajectories(report, scenario, world, overheads.get(world), out / png)
            parts += [f"![trajectories {scenario}]({png})", ""]
    parts += ["Every episode's metrics: [episodes.csv](episodes.csv)", ""]
    path = out / "report.md"
    path.write_text("\n".join(parts), encoding="utf-8")
    _write_episodes_csv(rows, out / "episodes.csv")
    return path


def _write_episodes_csv(rows: list[EpisodeRow], path: Path) -> None:
    keys = sorted({k for r in rows for k, v in r.metrics.items() if not isinstance(v, (list, dict))})  # scalars
    with path.open("w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        writer.writerow(["agent", "scenario", "seed", "status", "error", *keys])
        for r in rows:
            writer.writerow([r.agent, r.scenario, r.seed, r.status, r.error or "", *[r.metrics.get(k) for k in keys]])
