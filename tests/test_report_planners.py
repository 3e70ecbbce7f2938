"""The global planner ablation table, and the paper's figures only on rows the paper ran."""

from __future__ import annotations

import csv
from pathlib import Path

from hybridnav.config import ComponentSpec
from hybridnav.eval.closed_loop.specs import AgentSpec, EpisodeTask, ScenarioSpec
from hybridnav.eval.closed_loop.store import ResultStore
from hybridnav.eval.report import write_report


def spec(kind: str, name: str, **params: object) -> ComponentSpec:
    return ComponentSpec(kind, name, dict(params))


def agent(name: str, planner: str | None = None, w_goal: float = 0.0) -> AgentSpec:
    selector = spec("selector", "corridor") if planner else spec("selector", "fusion", k=0.5, w_goal=w_goal)
    return AgentSpec(
        name,
        spec("local_model", "lbpm"),
        selector,
        spec("tracker", "mpc"),
        checkpoint="/ckpt",
        global_model=spec("global_model", "gbpm"),
        global_planner=spec("global_planner", planner) if planner else None,
    )


def put(
    store: ResultStore,
    who: AgentSpec,
    scenario: ScenarioSpec,
    seed: int,
    success: bool,
    route: tuple[float, float, float] | None,
) -> None:
    metrics = {
        "success": success,
        "displacement_m": 20.0,
        "avg_velocity_mps": 1.0,
        "collisions": 0,
        "path_length_m": 26.0,
        "episode_time_s": 30.0,
        "goal_distance_m": 25.0,
        "shortest_path_m": 25.0,
        "random_init": False,
        "kind": "exploration",
        "difficulty": "hard",
        "shortest_path_source": "grid",
        "waypoints_reached": 1,
        "waypoints_total": 1,
    }
    if route is not None:
        found, length, cost = route
        metrics.update(
            route_found_rate=found,
            route_length_m=length,
            route_cost=cost,
            planning_ms_median=12.0,
            planning_ms_p95=30.0,
            route_xy=[[0.0, 0.0], [12.0, 5.0], [25.0, 0.0]],
        )
    store.put(
        EpisodeTask(who, scenario, spec("world", "w"), seed, None),
        {
            "status": "ok",
            "metrics": metrics,
            "trajectory": [[0, 0, 0, 0], [30, 20, 0, 0]],
            "goals": [[25.0, 0.0]],
            "start": [0, 0, 0],
            "world_key": "w1",
            "overhead": None,
        },
    )


def test_planner_rows_follow_the_no_planner_row_and_carry_route_figures(tmp_path: Path) -> None:
    fusion, astar, rrt = (
        agent("LBPM+GBPM"),
        agent("LBPM+GBPM+A*", "grid-astar"),
        agent("LBPM+GBPM+RRT*", "ompl-rrtstar"),
    )
    progress = agent("LBPM+GBPM w_goal 1", w_goal=1.0)
    hard = ScenarioSpec("hard", difficulty="hard", min_distance_m=20, max_distance_m=30)
    with ResultStore(tmp_path / "store") as store:
        for seed in range(4):
            put(store, rrt, hard, seed, seed < 1, (0.5, 31.0, 40.0))
            put(store, astar, hard, seed, seed < 3, (1.0, 27.0, 33.0))
            put(store, fusion, hard, seed, seed < 2, None)
            put(store, progress, hard, seed, seed < 2, None)
    text = write_report(tmp_path / "store", tmp_path / "rep").read_text()
    rows = list(csv.DictReader((tmp_path / "rep" / "global_planner_ablation.csv").open()))
    # the agents with the same local and global model but a different selector table form separate groups
    assert [r["agent"] for r in rows if r["agent"] in ("LBPM+GBPM", "LBPM+GBPM+A*", "LBPM+GBPM+RRT*")][0] == "LBPM+GBPM"
    by = {r["agent"]: r for r in rows}
    assert by["LBPM+GBPM+A*"]["global planner"] == "grid-astar" and by["LBPM+GBPM"]["global planner"] == "none"
    assert by["LBPM+GBPM+A*"]["route length (m)"].startswith("27.0") and by["LBPM+GBPM+RRT*"]["route found"].startswith(
        "0.50"
    )
    assert by["LBPM+GBPM+A*"]["planning ms (p95)"] == "30.0" and by["LBPM+GBPM"]["route found"] == "–"
    table2 = list(csv.DictReader((tmp_path / "rep" / "table_ii__single_target_exploration_success.csv").open()))
    paper = {r["agent"]: r["paper (of 5)"] for r in table2}
    assert paper["LBPM+GBPM"] == "5/5 / 5/5 / 4/5"  # the paper's system, its cost as printed
    assert paper["LBPM+GBPM+A*"] == paper["LBPM+GBPM w_goal 1"] == "–"  # variants the paper never ran
    assert "Global planner ablation" in text
    assert (tmp_path / "rep" / "trajectories_hard_w1.png").exists()


def test_the_papers_ordering_claims_are_tested_on_paired_episodes(tmp_path: Path) -> None:
    def plain(name: str, local: str) -> AgentSpec:
        return AgentSpec(
            name, spec("local_model", local), spec("selector", "heuristic"), spec("tracker", "pd"), checkpoint="/ckpt"
        )

    fused, gnm, viking = agent("LBPM+GBPM"), plain("GNM", "gnm"), plain("ViKiNG", "viking")
    hard = ScenarioSpec("hard", difficulty="hard", min_distance_m=20, max_distance_m=30)
    with ResultStore(tmp_path / "store") as store:
        for seed in range(12):
            put(store, fused, hard, seed, True, None)  # 12/12
            put(store, gnm, hard, seed, seed < 1, None)  # 1/12: 11 discordant pairs, p = 0.001
            put(store, viking, hard, seed, seed < 2, None)  # ViKiNG above GNM, which the paper has the other way
    write_report(tmp_path / "store", tmp_path / "rep")
    rows = list(csv.DictReader((tmp_path / "rep" / "the_paper_s_claims__tested.csv").open()))
    verdict = {(r["A"], r["B"]): r["verdict"] for r in rows}
    assert verdict[("LBPM+GBPM", "GNM")] == "supported" and verdict[("LBPM+GBPM", "ViKiNG")] == "supported"
    assert verdict[("GNM", "ViKiNG")] == "not resolved"  # 1 vs 2 of 12: one discordant pair
    assert all("of 15" in r["claim (paper's Table II)"] for r in rows)
