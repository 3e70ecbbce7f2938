"""Paired comparison of two agents on the episodes both ran: same scenario, world and seed.

Every agent gets the same start and goals for a (scenario, seed) (hybridnav.eval.closed_loop.scenarios), so two
agents' episodes pair up, and a paired test resolves differences that two separate success rates
with their wide intervals cannot: the exact McNemar test on the discordant pairs for success, and
for efficiency the geometric mean of per-episode path-length ratios over the episodes both agents
succeeded in, with a seeded bootstrap interval (so the same store always gives the same figures).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hybridnav.eval.closed_loop.store import EpisodeRow
from hybridnav.eval.stats import bootstrap_ci, geometric_mean_ci, mcnemar_exact


@dataclass(frozen=True)
class PairedComparison:
    a: str
    b: str
    shared: int  # episodes both agents ran to the end
    a_successes: int
    b_successes: int
    a_only: int  # discordant pairs: A succeeded and B did not
    b_only: int
    p_value: float  # two-sided exact McNemar
    difference: tuple[float, float, float]  # A − B success share, bootstrap 95% interval over pairs
    both: int  # pairs in which both succeeded (having moved): the path-length ratio's sample
    length_ratio: tuple[float, float, float]  # geometric mean of A/B path lengths over `both`, bootstrap 95%
    # A − B success share per training seed, when either agent pools checkpoints: pairs grouped by the
    # checkpoints the two ran (episode seed j ran pool entry j mod N), in the order the episodes first use them
    by_checkpoint: tuple[float, ...] = ()


def episode_key(row: EpisodeRow) -> tuple[str, str, int]:
    """What makes two agents' episodes the same episode."""
    return row.scenario, row.world, row.seed


def compare(a: str, b: str, rows: list[EpisodeRow], seed: int = 0) -> PairedComparison | None:
    """A against B on their shared, completed episodes (rows in a fixed order); None when they share none."""
    mine = {name: {episode_key(r): r for r in rows if r.agent == name and r.status == "ok"} for name in (a, b)}
    keys = sorted(mine[a].keys() & mine[b].keys())
    if not keys:
        return None
    pairs = [(mine[a][k], mine[b][k]) for k in keys]
    sa = np.array([bool(x.metrics["success"]) for x, _ in pairs])
    sb = np.array([bool(y.metrics["success"]) for _, y in pairs])
    length = lambda r: float(r.metrics.get("path_length_m") or 0.0)  # noqa: E731
    ratios = [
        length(x) / length(y)
        for x, y in pairs
        if x.metrics["success"] and y.metrics["success"] and length(x) > 0.0 and length(y) > 0.0
    ]
    a_only, b_only = int((sa & ~sb).sum()), int((sb & ~sa).sum())
    nan3 = (float("nan"),) * 3
    groups: dict[tuple[str, str], list[float]] = {}
    for (x, y), da in zip(pairs, sa.astype(np.float64) - sb.astype(np.float64)):
        groups.setdefault((_checkpoint(x), _checkpoint(y)), []).append(float(da))
    return PairedComparison(
        a,
        b,
        len(keys),
        int(sa.sum()),
        int(sb.sum()),
        a_only,
        b_only,
        mcnemar_exact(a_only, b_only),
        bootstrap_ci(sa.astype(np.float64) - sb.astype(np.float64), seed=seed),
        len(ratios),
        geometric_mean_ci(np.array(ratios), seed=seed) if ratios else nan3,
        tuple(float(np.mean(g)) for g in groups.values()) if len(groups) > 1 else (),
    )


def _checkpoint(row: EpisodeRow) -> str:
    return str((row.agent_config.get("local_model") or {}).get("checkpoint", ""))


def in_every_seed(differences: tuple[float, ...]) -> str:
    """Whether A − B keeps its sign in every training seed's share of the episodes."""
    if not differences:
        return "–"
    cells = " / ".join(f"{100 * d:+.0f}" for d in differences)
    if all(d > 0 for d in differences):
        return f"A in every seed ({cells} pp)"
    if all(d < 0 for d in differences):
        return f"B in every seed ({cells} pp)"
    return f"not in every seed ({cells} pp)"
