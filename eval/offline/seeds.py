"""Table I across training seeds: each seed's row, the mean with an interval across seeds, and which
orderings hold in every seed.

A row from one training run carries a bootstrap interval over test recordings: it says how sure the
figure is for THAT set of weights. Whether model A beats model B is a claim about the training
recipe, and retraining with another seed moves a row by several points (docs/reproducing.md), so
the claims the table supports are the ones that hold seed by seed. Seeds are matched by their
training seed, so "LBPM > GNM in 3 of 3 seeds" compares runs that saw the same sample order.
"""

from __future__ import annotations

from collections.abc import Sequence
from itertools import combinations
from typing import Any

import numpy as np

from hybridnav.eval.stats import t_interval
from hybridnav.eval.table import markdown_table

PAPER_ORDER = ("lbpm", "gnm", "viking")  # Dual-BEV Nav Table I: LBPM > GNM > ViKiNG on every column


def seed_label(label: str, seed: int | None) -> str:
    return f"{label} (seed {'?' if seed is None else seed})"


def group_summary(rows: dict[str, dict[str, Any]], columns: Sequence[str]) -> dict[str, dict[str, Any]]:
    """Per group of seed rows: the seeds, and per column (mean, low, high, min, max) across them."""
    groups: dict[str, list[dict[str, Any]]] = {}
    for row in rows.values():
        if row.get("group"):
            groups.setdefault(row["group"], []).append(row)
    out = {}
    for group, members in groups.items():
        members = sorted(members, key=lambda r: (r["train_seed"] is None, r["train_seed"]))
        summary: dict[str, Any] = {
            "seeds": [r["train_seed"] for r in members],
            "registry_name": members[0]["registry_name"],
        }
        for column in columns:
            values = np.array([r[column][0] for r in members])
            summary[column] = (*t_interval(values), float(values.min()), float(values.max()))
        summary["by_seed"] = {r["train_seed"]: {c: r[c][0] for c in columns} for r in members}
        out[group] = summary
    return out


def _wins(a: dict[str, Any], b: dict[str, Any], column: str) -> tuple[int, int, int]:
    """(seeds where a > b, seeds where b > a, seeds compared), over the training seeds both groups have."""
    shared = set(a["by_seed"]) & set(b["by_seed"])
    above = sum(a["by_seed"][s][column] > b["by_seed"][s][column] for s in shared)
    below = sum(a["by_seed"][s][column] < b["by_seed"][s][column] for s in shared)
    return above, below, len(shared)


def comparison_lines(summary: dict[str, dict[str, Any]], columns: Sequence[str], headers: dict[str, str]) -> list[str]:
    """Each pair of groups, per column: in how many shared seeds the one is above the other."""
    lines = []
    for a, b in combinations(summary, 2):
        parts = []
        for column in columns:
            wins, losses, n = _wins(summary[a], summary[b], column)
            if n == 0:
                continue
            if wins == n:
                parts.append(f"{headers[column]}: {a} > {b} in every seed ({n})")
            elif losses == n:
                parts.append(f"{headers[column]}: {b} > {a} in every seed ({n})")
            else:
                parts.append(f"{headers[column]}: {a} > {b} in {wins} of {n} seeds, no ordering holds")
        if parts:
            lines.append("; ".join(parts))
    lines += _paper_order_lines(summary, columns[0], headers[columns[0]])
    return lines


def _paper_order_lines(summary: dict[str, dict[str, Any]], column: str, header: str) -> list[str]:
    """Whether the paper's LBPM > GNM > ViKiNG holds in each seed, when all three have seed rows."""
    by_name = {s["registry_name"]: s for s in summary.values()}
    if not all(name in by_name for name in PAPER_ORDER):
        return []
    seeds = sorted(set.intersection(*(set(by_name[n]["by_seed"]) for n in PAPER_ORDER)), key=str)
    holds = [
        s
        for s in seeds
        if by_name["lbpm"]["by_seed"][s][column]
        > by_name["gnm"]["by_seed"][s][column]
        > by_name["viking"]["by_seed"][s][column]
    ]
    fails = [s for s in seeds if s not in holds]
    text = f"the paper's ordering LBPM > GNM > ViKiNG ({header}) holds in {len(holds)} of {len(seeds)} seeds"
    return [text + (f"; not in seed {', '.join(map(str, fails))}" if fails else "")]


def seed_table(summary: dict[str, dict[str, Any]], columns: Sequence[str], headers: dict[str, str]) -> list[str]:
    """Markdown: mean [95% t-interval across seeds] (min–max) per group and column."""
    if not summary:
        return []
    cells = [
        [group, ", ".join(map(str, s["seeds"]))]
        + [f"{s[c][0]:.1f} [{s[c][1]:.1f}–{s[c][2]:.1f}] ({s[c][3]:.1f}–{s[c][4]:.1f})" for c in columns]
        for group, s in summary.items()
    ]
    lines = ["", "## Across training seeds", ""]
    lines += markdown_table(["model", "training seeds", *(headers[c] for c in columns)], cells)
    lines += [
        "",
        "Mean over seeds [95% Student-t interval of the mean] (lowest–highest seed). The bootstrap intervals in the "
        "table above are each run's, over test recordings; this one is over retraining.",
        "",
    ]
    lines += [f"- {line}" for line in comparison_lines(summary, columns, headers)]
    return lines
