"""Report from a small hand-made store: tables, ablations and plots, with numbers checked by hand."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from hybridnav.eval.experiment import AgentSpec, EpisodeTask, ScenarioSpec
from hybridnav.eval.report import write_report
from hybridnav.eval.stats import wilson_interval
from hybridnav.eval.store import ResultStore
from hybridnav.config import ComponentSpec
from hybridnav.errors import HybridnavError


def spec(kind: str, name: str, **params: object) -> ComponentSpec:
    return ComponentSpec(kind, name, dict(params))


def make_agent(name: str, local: str, global_model: str | None = None, k: float = 0.5) -> AgentSpec:
    return AgentSpec(name, spec("local_model", local), spec("selector", "fusion", k=k), spec("tracker", "mpc"),
                     checkpoint="/ckpt", global_model=spec("global_model", global_model) if global_model else None)


def put(store: ResultStore, agent: AgentSpec, scenario: ScenarioSpec, seed: int, success: bool, disp: float,
        dist: float) -> None:
    task = EpisodeTask(agent, scenario, spec("world", "w"), seed, None)
    metrics = {"success": success, "displacement_m": disp, "avg_velocity_mps": 1.0, "spl": 0.5 if success else 0.0,
               "collisions": 0, "path_length_m": disp + 1, "episode_time_s": 10.0, "goal_distance_m": dist,
               "inference_ms_median": 5.0, "planning_ms_median": float("nan"), "random_init": False,
               "shortest_path_source": "grid planner", "kind": scenario.kind, "difficulty": scenario.difficulty,
               "waypoints_reached": 1, "waypoints_total": 1}
    store.put(task, {"status": "ok", "metrics": metrics, "trajectory": [[0, 0, 0, 0], [10, disp, 0, 0]],
                     "goals": [[dist, 0.0]], "start": [0, 0, 0], "world_key": "w1",
                     "overhead": None})


def test_report_tables_numbers_and_plots(tmp_path: Path) -> None:
    lbpm = make_agent("LBPM", "lbpm")
    fused = make_agent("LBPM+GBPM", "lbpm", "gbpm")
    fused_k = make_agent("LBPM+GBPM k=0.9", "lbpm", "gbpm", k=0.9)
    easy = ScenarioSpec("easy", difficulty="easy", min_distance_m=4, max_distance_m=10)
    hard = ScenarioSpec("hard", difficulty="hard", min_distance_m=20, max_distance_m=30)
    hard_noisy = ScenarioSpec("hard-gnss3", difficulty="hard", min_distance_m=20, max_distance_m=30,
                              world={"gnss_noise_m": 3.0})
    with ResultStore(tmp_path / "store") as store:
        for seed, ok in enumerate([True, True, True, False]):  # LBPM easy: 3/4, displacements 8, 8, 8, 2
            put(store, lbpm, easy, seed, ok, 8.0 if ok else 2.0, 8.0)
        for seed in range(4):  # LBPM+GBPM hard 2/4; degraded: 0/4
            put(store, fused, hard, seed, seed < 2, 25.0, 25.0)
            put(store, fused, hard_noisy, seed, False, 5.0, 25.0)
            put(store, fused_k, hard, seed, True, 25.0, 25.0)
        store.put(EpisodeTask(lbpm, hard, spec("world", "w"), 9, None),
                  {"status": "failed", "error": "RuntimeError: boom", "wall_s": 0.1})
    report = write_report(tmp_path / "store", tmp_path / "rep")
    text = report.read_text()
    lo, hi = wilson_interval(3, 4)
    assert f"3/4 (75% [{100 * lo:.0f}–{100 * hi:.0f}])" in text
    rows = list(csv.reader((tmp_path / "rep" / "table_ii__single_target_exploration_success.csv").open()))
    assert rows[0][0] == "agent"
    by_agent = {r[0]: r for r in rows[1:]}
    assert by_agent["LBPM"][1].startswith("3/4") and by_agent["LBPM"][3] == "–"  # no hard trials: none stored ok
    assert by_agent["LBPM"][4] == "5/5 / 4/5 / 3/5"  # the paper's row beside ours
    assert by_agent["LBPM+GBPM"][3].startswith("2/4")  # nominal scenario only; the degraded one is excluded
    assert by_agent["LBPM+GBPM"][4] == "5/5 / 5/5 / 4/5"
    t3 = {r[0]: r for r in csv.reader((tmp_path / "rep" / next(
        p.name for p in (tmp_path / "rep").glob("table_iii*.csv"))).open())}
    assert t3["LBPM"][1].startswith("6.5 ")  # (8+8+8+2)/4
    assert t3["LBPM"][6] == "22" and t3["LBPM+GBPM"][6] == "31"
    assert "Ablation over agents: selector.k" in text  # the two fused agents differ only in k
    assert "Ablation over scenarios (degradation): world.gnss_noise_m" in text
    assert "| hard-gnss3 | 3.0 | – | 0/4 (0% " in text
    assert "| LBPM+GBPM | 0.5 | 4 | 2/4 " in text  # k ablation pools only the scenarios both agents ran
    assert "Failed runs" in text and "boom" in text
    for png in ["success_vs_distance.png", "trajectories_easy_w1.png"]:
        assert (tmp_path / "rep" / png).stat().st_size > 5_000
        assert f"]({png})" in text


def test_report_on_missing_store_is_one_line_error(tmp_path: Path) -> None:
    with pytest.raises(HybridnavError, match="no result store"):
        write_report(tmp_path / "nothing", tmp_path / "rep")


def test_corrupt_store_is_one_line_error(tmp_path: Path) -> None:
    (tmp_path / "results.sqlite").write_bytes(b"this is not a database" * 100)
    with pytest.raises(HybridnavError, match="not a readable result store") as err:
        write_report(tmp_path, tmp_path / "rep")
    assert "\n" not in str(err.value)


def test_classical_hybrid_and_learned_side_by_side(tmp_path: Path) -> None:
    ceiling = AgentSpec("ceiling", spec("local_model", "dwa"), spec("selector", "corridor"), spec("tracker", "mpc"),
                        global_model=spec("global_model", "ground-truth"),
                        global_planner=spec("global_planner", "grid-astar"))
    hybrid = AgentSpec("hybrid", spec("local_model", "lbpm"), spec("selector", "corridor"), spec("tracker", "mpc"),
                       checkpoint="/ckpt", global_model=spec("global_model", "gbpm"),
                       global_planner=spec("global_planner", "ompl-bitstar"))
    learned = make_agent("LBPM+GBPM", "lbpm", "gbpm")
    easy = ScenarioSpec("easy", difficulty="easy", min_distance_m=4, max_distance_m=10)
    route = ScenarioSpec("route 65 m", kind="route")
    with ResultStore(tmp_path / "store") as store:
        for agent, flag in ((learned, None), (hybrid, None), (ceiling, False)):  # no flag: an older store
            for seed in range(4):
                for scenario in (easy, route):
                    task = EpisodeTask(agent, scenario, spec("world", "w"), seed, None)
                    metrics = {"success": seed < (3 if agent is ceiling else 1), "collisions": int(seed == 3),
                               "goal_distance_m": 8.0, "kind": scenario.kind, "difficulty": scenario.difficulty,
                               "waypoints_reached": 1, "waypoints_total": 1}
                    if flag is not None:
                        metrics["learned_local_model"] = flag
                    store.put(task, {"status": "ok", "metrics": metrics, "trajectory": [[0, 0, 0, 0]],
                                     "goals": [[8.0, 0.0]], "start": [0, 0, 0], "world_key": "w1"})
    text = write_report(tmp_path / "store", tmp_path / "rep").read_text()
    assert "### Classical, hybrid and learned side by side" in text
    rows = list(csv.reader((tmp_path / "rep" / "classical__hybrid_and_learned_side_by_side.csv").open()))
    assert rows[0] == ["class", "agent", "map", "route planner", "Easy <10 m", "Medium 10–20 m", "Hard >20 m",
                       "route 65 m", "episodes with a collision"]
    assert [r[:4] for r in rows[1:]] == [["classical", "ceiling", "ground-truth", "grid-astar"],
                                         ["hybrid", "hybrid", "gbpm", "ompl-bitstar"],
                                         ["learned", "LBPM+GBPM", "gbpm", "–"]]
    lo, hi = wilson_interval(3, 4)
    assert rows[1][4] == rows[1][7] == f"3/4 (75% [{100 * lo:.0f}–{100 * hi:.0f}])" and rows[1][5] == "–"
    assert rows[1][8].startswith("2/8") and rows[3][4].startswith("1/4")


def test_one_class_only_adds_no_side_by_side_table(tmp_path: Path) -> None:
    with ResultStore(tmp_path / "store") as store:
        put(store, make_agent("LBPM", "lbpm"), ScenarioSpec("easy", difficulty="easy"), 0, True, 8.0, 8.0)
    assert "side by side" not in write_report(tmp_path / "store", tmp_path / "rep").read_text()
