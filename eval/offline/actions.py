"""The actions table beside Table I: one row per model and candidate kind, then the references, from the figures
of hybridnav.train.action_scores (what they measure is explained there and in docs/training-and-table1.md)."""

from __future__ import annotations

import math
from typing import Any

from hybridnav.train.action_scores import ACTION_HORIZON, GOAL_MAX, GOAL_MIN, MAX_SAMPLES, beats_references


def _cells(s: dict[str, float]) -> list[str]:
    r = s["sideways_r"]
    return [f"{s['ade']:.3f}", f"{s['fde']:.3f}", f"{s['cos']:.2f}", "—" if math.isnan(r) else f"{r:+.2f}"]


def action_table(rows: dict[str, dict[str, Any]], references: dict[str, dict[str, float]]) -> list[list[str]]:
    """Rows of the actions table: each model (single, and best of K where it has several), then the references."""
    table = []
    for label, row in rows.items():
        figures = row.get("actions") or {}
        if not figures.get("single"):
            table.append([label, "—", "—", "—", "—", "—", "no candidates of the scored horizon"])
            continue
        verdict = "beats both references" if beats_references(figures, references) else "**does not beat a reference**"
        table.append([label, str(figures["candidates"]), *_cells(figures["single"]), verdict])
        if "best_of_k" in figures:
            table.append(
                [f"{label}, best of {figures['candidates']}", "", *_cells(figures["best_of_k"]), "oracle choice"]
            )
    for name, figures in references.items():
        table.append([f"reference: {name}", "1", *_cells(figures), ""])
    return table


ACTION_HEADER = ["model", "candidates", "ADE (m)", "FDE (m)", "cosine", "sideways r", ""]
ACTION_NOTE = (
    f"Actions: the first {ACTION_HORIZON} proposed waypoints ({ACTION_HORIZON / 4:g} s) toward a goal image "
    f"{GOAL_MIN}–{GOAL_MAX} frames ahead, against the recorded future, at most {MAX_SAMPLES} test samples "
    "(hybridnav/train/action_scores.py). visualnav publishes no offline action figure for these models to compare with."
)
