"""The report's per-agent tables: the paper's Tables II and III, classes side by side, scenarios, routes, planners."""

from __future__ import annotations

import json
from collections.abc import Sequence
from functools import partial

import numpy as np

from hybridnav.eval.closed_loop.metrics import FAILURES
from hybridnav.eval.closed_loop.store import EpisodeRow
from hybridnav.eval.report.grouping import (
    AGENT_CLASSES,
    DIFFICULTIES,
    agent_class,
    component_name,
    difficulty,
    episode_barn,
    episode_spl,
    learned_local_model,
    metric_values,
    paper_key,
    row_order,
)
from hybridnav.eval.report.paper import PAPER_TABLE2, PAPER_TABLE3, PAPER_TRIALS
from hybridnav.eval.table import Table, fmt_mean, fmt_rate, numbers


class ReportTables:
    """A store's rows, sorted once (the same store gives the same report), and the tables read from them."""

    def __init__(self, rows: list[EpisodeRow], agent_order: Sequence[str], scenario_order: Sequence[str] = ()) -> None:
        rows = sorted(rows, key=row_order)
        self.rows = rows
        self.ok = [r for r in rows if r.status == "ok"]
        seen = list(dict.fromkeys([*agent_order, *(r.agent for r in rows)]))
        self.agents = [a for a in seen if any(r.agent == a for r in rows)]
        self.agent_configs = {r.agent: r.agent_config for r in rows}
        self.scenario_configs = {r.scenario: r.scenario_config for r in rows}
        seen = list(dict.fromkeys([*scenario_order, *(r.scenario for r in rows)]))
        self.scenarios = [s for s in seen if s in self.scenario_configs]
        explore = [r for r in self.ok if r.scenario_config.get("kind", "exploration") == "exploration"]
        nominal = [r for r in explore if not r.scenario_config.get("world")]
        self.table_rows = nominal or explore  # Tables II/III: undegraded scenarios when there are any

    def _of(self, agent: str, rows: list[EpisodeRow] | None = None) -> list[EpisodeRow]:
        return [r for r in (self.ok if rows is None else rows) if r.agent == agent]

    def table2(self) -> Table:
        t = Table(
            "Table II: single-target exploration success",
            ["agent", "Easy <10 m", "Medium 10–20 m", "Hard >20 m", "paper (of 5)"],
            "Successes/trials (rate [Wilson 95% CI]); success = within 2 m of the GNSS goal before the time "
            "limit with no collision. Paper: 5 real-world trials per cell.",
        )
        for agent in self.agents:
            mine = self._of(agent, self.table_rows)
            cells = []
            for d in DIFFICULTIES:
                cell = [r for r in mine if difficulty(r) == d]
                cells.append(fmt_rate(sum(bool(r.metrics["success"]) for r in cell), len(cell)))
            paper = PAPER_TABLE2.get(paper_key(self.agent_configs[agent]))  # None: a row the paper never ran
            t.add(agent, *cells, " / ".join(f"{p}/{PAPER_TRIALS}" for p in paper) if paper else "–")
        return t

    def table3(self) -> Table:
        t = Table(
            "Table III: average displacement and velocity in single-target exploration",
            [
                "agent",
                "avg displacement (m)",
                *[f"{d} (m)" for d in DIFFICULTIES],
                "avg velocity (m/s)",
                "paper displacement (m)",
                "paper velocity (m/s)",
            ],
            "Displacement = straight-line distance from start to where the episode ended; mean [bootstrap "
            "95% CI] over episodes.",
        )
        for agent in self.agents:
            mine = self._of(agent, self.table_rows)
            per = [
                fmt_mean([r.metrics.get("displacement_m") for r in mine if difficulty(r) == d]) for d in DIFFICULTIES
            ]
            paper = PAPER_TABLE3.get(paper_key(self.agent_configs[agent]))  # None: a row the paper never ran
            t.add(
                agent,
                fmt_mean([r.metrics.get("displacement_m") for r in mine]),
                *per,
                fmt_mean([r.metrics.get("avg_velocity_mps") for r in mine], 2),
                paper[0] if paper else "–",
                paper[1] if paper else "–",
            )
        return t

    def side_by_side(self) -> Table | None:
        """Classical, hybrid and learned agents per band and on the route scenarios; None with one class only."""
        classes = {
            a: agent_class(
                self.agent_configs[a],
                learned_local_model([r for r in self.rows if r.agent == a], self.agent_configs[a]),
            )
            for a in self.agents
        }
        if len(set(classes.values())) < 2:
            return None
        routes = [
            s
            for s in self.scenarios
            if self.scenario_configs[s].get("kind") == "route" and not self.scenario_configs[s].get("world")
        ]
        t = Table(
            "Classical, hybrid and learned side by side",
            [
                "class",
                "agent",
                "map",
                "route planner",
                "Easy <10 m",
                "Medium 10–20 m",
                "Hard >20 m",
                *routes,
                "episodes with a collision",
            ],
            "Successes/trials (rate [Wilson 95% CI]) on the scenarios without degradation knobs. Classical: no "
            "learned local model; hybrid: a learned local model kept in a global route's corridor; learned: a "
            "learned local model choosing by itself. Collisions pool every cell of the row.",
        )
        for cls in AGENT_CLASSES:
            for agent in (a for a in self.agents if classes[a] == cls):
                config = self.agent_configs[agent]
                cells = [[r for r in self._of(agent, self.table_rows) if difficulty(r) == d] for d in DIFFICULTIES]
                cells += [[r for r in self._of(agent) if r.scenario == s] for s in routes]
                pooled = [r for cell in cells for r in cell]
                t.add(
                    cls,
                    agent,
                    component_name(config, "global_model") or "none",
                    component_name(config, "global_planner") or "–",
                    *[fmt_rate(sum(bool(r.metrics["success"]) for r in cell), len(cell)) for cell in cells],
                    fmt_rate(sum(bool(r.metrics.get("collisions")) for r in pooled), len(pooled)),
                )
        return t

    def failure_reasons(self) -> Table | None:
        """Why episodes failed, per agent and scenario: what separates a world's classes of agent is often not
        how many fail but how (a depth-only planner sinks in mud it saw as flat; a learned one collides)."""
        if not any("failure" in r.metrics for r in self.ok):
            return None
        t = Table(
            "Failure reasons",
            ["agent", "scenario", "episodes", *FAILURES],
            "Each episode's first cause (failure_reason, eval/closed_loop/metrics.py): tipped or stuck end an episode "
            "at once; a contact fails it even if the goal is reached; otherwise time ran out.",
        )
        for agent in self.agents:
            for scenario in self.scenarios:
                mine = [r for r in self._of(agent) if r.scenario == scenario and "failure" in r.metrics]
                if mine:
                    counts = [sum(r.metrics["failure"] == f for r in mine) for f in FAILURES]
                    t.add(agent, scenario, len(mine), *counts)
        return t

    def per_scenario(self) -> Table:
        t = Table(
            "All scenarios",
            [
                "agent",
                "scenario",
                "episodes",
                "failed runs",
                "success",
                "SPL",
                "BARN score",
                "collisions",
                "displacement (m)",
                "path length (m)",
                "episode time (s)",
                "inference ms (median)",
                "planning ms (median)",
                "candidate spread (m)",
            ],
        )
        for agent in self.agents:
            for scenario in self.scenarios:
                allr = [r for r in self.rows if r.agent == agent and r.scenario == scenario]
                mine = [r for r in allr if r.status == "ok"]
                if not allr:
                    continue
                m = partial(metric_values, mine)
                t.add(
                    agent,
                    scenario,
                    len(allr),
                    len(allr) - len(mine),
                    fmt_rate(sum(bool(x) for x in m("success")), len(mine)),
                    fmt_mean(numbers([episode_spl(r) for r in mine]), 2),
                    fmt_mean(numbers([episode_barn(r) for r in mine]), 3),
                    fmt_mean(numbers(m("collisions")), 2),
                    fmt_mean(numbers(m("displacement_m"))),
                    fmt_mean(numbers(m("path_length_m"))),
                    fmt_mean(numbers(m("episode_time_s"))),
                    fmt_mean(numbers(m("inference_ms_median")), 2),
                    fmt_mean(numbers(m("planning_ms_median")), 2),
                    fmt_mean(numbers(m("candidate_spread_m")), 2),
                )
        return t

    def routes(self) -> Table | None:
        names = [s for s in self.scenarios if self.scenario_configs[s].get("kind") == "route"]
        if not names:
            return None
        t = Table(
            "Route navigation",
            [
                "agent",
                "scenario",
                "success",
                "waypoints reached",
                "collisions",
                "path length (m)",
                "route length (m)",
                "under canopy",
            ],
            "Success = the final GNSS waypoint reached (intermediate ones advance within 2 m) with no collision.",
        )
        for agent in self.agents:
            for s in names:
                mine = [r for r in self.ok if r.agent == agent and r.scenario == s]
                if not mine:
                    continue
                frac = [r.metrics["waypoints_reached"] / max(1, r.metrics["waypoints_total"]) for r in mine]
                t.add(
                    agent,
                    s,
                    fmt_rate(sum(bool(r.metrics["success"]) for r in mine), len(mine)),
                    fmt_mean(frac, 2),
                    fmt_mean(numbers([r.metrics.get("collisions") for r in mine]), 2),
                    fmt_mean(numbers([r.metrics.get("path_length_m") for r in mine])),
                    fmt_mean(numbers([r.metrics.get("shortest_path_m") for r in mine])),
                    fmt_mean(numbers([r.metrics.get("canopy_fraction") for r in mine]), 2),
                )
        return t

    def planners(self) -> Table | None:
        """The global planner ablation: per local + global model pair that ran with a planner, the agent without
        one (the fusion selector) first, then each planner (through its selector). None without planners."""
        groups: dict[str, list[str]] = {}
        for agent in self.agents:
            config = self.agent_configs[agent]
            if config.get("global_model"):
                key = json.dumps([config.get("local_model"), config.get("global_model")], sort_keys=True)
                groups.setdefault(key, []).append(agent)
        groups = {k: v for k, v in groups.items() if any(self.agent_configs[a].get("global_planner") for a in v)}
        if not groups:
            return None
        t = Table(
            "Global planner ablation",
            [
                "agent",
                "global planner",
                "selector",
                "episodes",
                "success",
                "SPL",
                "collisions",
                "route found",
                "route length (m)",
                "route cost",
                "planning ms (median)",
                "planning ms (p95)",
            ],
            "Per local + global model: no planner first, then each planner. Route found = share of (re)plans "
            "that returned a route; route length and cost (∫ cost ds on the stack's cost map, the same for "
            "every planner) are the first plan's, from the start; planning times: median over episodes of "
            "each episode's median and 95th percentile. All scenarios pooled.",
        )
        for members in groups.values():
            for agent in sorted(members, key=lambda a: bool(self.agent_configs[a].get("global_planner"))):
                config, mine = self.agent_configs[agent], self._of(agent)
                m = partial(_finite_metric, mine)
                median = partial(_median_cell, mine)
                t.add(
                    agent,
                    component_name(config, "global_planner") or "none",
                    component_name(config, "selector"),
                    len(mine),
                    fmt_rate(sum(bool(r.metrics["success"]) for r in mine), len(mine)),
                    fmt_mean(numbers([episode_spl(r) for r in mine]), 2),
                    fmt_mean(m("collisions"), 2),
                    fmt_mean(m("route_found_rate"), 2),
                    fmt_mean(m("route_length_m")),
                    fmt_mean(m("route_cost")),
                    median("planning_ms_median"),
                    median("planning_ms_p95"),
                )
        return t


def _finite_metric(rows: list[EpisodeRow], key: str) -> list[float]:
    return numbers(metric_values(rows, key))


def _median_cell(rows: list[EpisodeRow], key: str) -> str:
    values = _finite_metric(rows, key)
    return f"{np.median(values):.1f}" if values else "–"
