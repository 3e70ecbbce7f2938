"""The report's PNG plots: success against goal distance and against measured difficulty, and trajectories over
the overhead map."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from hybridnav.eval.closed_loop.difficulty import METRIC_LABELS, success_by_difficulty
from hybridnav.eval.report.comparisons import Report
from hybridnav.eval.stats import wilson_interval


def plot_success_vs_distance(report: Report, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    edges = np.arange(0.0, 45.0, 5.0)
    fig, ax = plt.subplots(figsize=(7, 4.2))
    markers = "osD^v<>ph*"
    dodge = 0.35  # m between agents' points in a bin, so identical curves stay visible side by side
    for k, agent in enumerate(report.agents):
        mine = [r for r in report.ok if r.agent == agent and r.scenario_config.get("kind") == "exploration"]
        d = np.array([r.metrics.get("goal_distance_m", np.nan) for r in mine], dtype=np.float64)
        s = np.array([bool(r.metrics["success"]) for r in mine])
        xs, ps, los, his = [], [], [], []
        for a, b in zip(edges[:-1], edges[1:]):
            sel = (d >= a) & (d < b)
            if sel.sum() == 0:
                continue
            lo, hi = wilson_interval(int(s[sel].sum()), int(sel.sum()))
            xs.append((a + b) / 2 + dodge * (k - (len(report.agents) - 1) / 2))
            ps.append(s[sel].mean()), los.append(lo), his.append(hi)
        if xs:
            (line,) = ax.plot(xs, ps, marker=markers[k % len(markers)], ls=("-", "--", ":", "-.")[k % 4], label=agent)
            ax.fill_between(xs, los, his, color=line.get_color(), alpha=0.15)
    for x in (10, 20):
        ax.axvline(x, color="grey", lw=0.8, ls=":")
    ax.set(
        xlabel="straight-line goal distance (m)",
        ylabel="success rate",
        ylim=(-0.02, 1.02),
        title="Success vs goal distance (Wilson 95% bands)",
    )
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_trajectories(
    report: Report,
    scenario: str,
    world: str,
    overhead: tuple[bytes, float, float, float] | None,
    path: Path,
    max_per_agent: int = 6,
) -> None:
    import cv2
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 7))
    if overhead is not None and overhead[0]:
        png, x_min, y_max, res = overhead
        img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
        if img is not None:
            img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
            ax.imshow(img, extent=(x_min, x_min + img.shape[1] * res, y_max - img.shape[0] * res, y_max))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, agent in enumerate(report.agents):
        mine = [r for r in report.ok if r.agent == agent and r.scenario == scenario and r.world == world]
        for j, r in enumerate(mine[:max_per_agent]):
            traj = np.asarray(r.trajectory, dtype=np.float64)
            if len(traj) == 0:
                continue
            ax.plot(
                traj[:, 1],
                traj[:, 2],
                color=colors[i % len(colors)],
                lw=1.3,
                alpha=0.9,
                label=agent if j == 0 else None,
            )
            route = r.metrics.get("route_xy")
            if route:  # the global plan the agent started on, dashed in its colour
                xy = np.asarray(route, dtype=np.float64)
                ax.plot(xy[:, 0], xy[:, 1], "--", color=colors[i % len(colors)], lw=0.9, alpha=0.8)
            goals = np.asarray(r.goals, dtype=np.float64).reshape(-1, 2)
            ax.plot(traj[0, 1], traj[0, 2], "o", color="white", mec="black", ms=5)
            ax.plot(goals[:, 0], goals[:, 1], "*", color="gold", mec="black", ms=11)
            if len(goals) > 1:
                ax.plot(np.r_[traj[0, 1], goals[:, 0]], np.r_[traj[0, 2], goals[:, 1]], "--", color="gold", lw=0.8)
    ax.set(xlabel="x east (m)", ylabel="y north (m)", title=f"Trajectories: {scenario}", aspect="equal")
    ax.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_success_vs_difficulty(
    rows: Sequence[Mapping[str, Any]], metric: str, path: str | Path, bins: int | Sequence[float] = 4
) -> Path:
    """PNG of success rate per difficulty bin and agent, at each bin's median metric, Wilson bars."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    table = success_by_difficulty(rows, metric, bins)
    agents = list(dict.fromkeys(t["agent"] for t in table))
    xs_all = np.array([t["median"] for t in table if np.isfinite(t["median"])])
    span = float(np.ptp(xs_all)) if len(xs_all) > 1 and np.ptp(xs_all) > 0 else 1.0
    label = METRIC_LABELS.get(metric.removeprefix("difficulty_"), f"{metric} ({'m' if metric.endswith('_m') else '-'})")
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for k, agent in enumerate(agents):
        mine = [t for t in table if t["agent"] == agent and t["n"] > 0]
        if not mine:
            continue
        dodge = 0.012 * span * (k - (len(agents) - 1) / 2)  # identical curves stay visible side by side
        x = np.array([t["median"] for t in mine]) + dodge
        y = np.array([t["rate"] for t in mine])
        err = np.clip([[t["rate"] - t["wilson_low"] for t in mine], [t["wilson_high"] - t["rate"] for t in mine]], 0, 1)
        ax.errorbar(x, y, yerr=err, marker="osD^v<>ph*"[k % 10], capsize=3, label=agent)
    n_bins = len({t["bin"] for t in table})
    ax.set(
        xlabel=f"{label}, bin median",
        ylabel="success rate",
        ylim=(-0.02, 1.02),
        title=f"Success vs {metric}: {n_bins} bins, Wilson 95% intervals",
    )
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)
