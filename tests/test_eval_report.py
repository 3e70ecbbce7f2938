"""Report from a small hand-made store: tables, ablations and plots, with numbers checked by hand."""

from __future__ import annotations

import csv
import random
from pathlib import Path

import pytest

from hybridnav.config import ComponentSpec
from hybridnav.errors import HybridnavError
from hybridnav.eval.closed_loop.specs import AgentSpec, EpisodeTask, ScenarioSpec
from hybridnav.eval.closed_loop.store import ResultStore
from hybridnav.eval.report import write_report
from hybridnav.eval.stats import geometric_mean_ci, mcnemar_exact, wilson_interval


def spec(kind: str, name: str, **params: object) -> ComponentSpec:
    return ComponentSpec(kind, name, dict(params))


def make_agent(name: str, local: str, global_model: str | None = None, k: float = 0.5) -> AgentSpec:
    return AgentSpec(
        name,
        spec("local_model", local),
        spec("selector", "fusion", k=k),
        spec("tracker", "mpc"),
        checkpoint="/ckpt",
        global_model=spec("global_model", global_model) if global_model else None,
    )


def put(
    store: ResultStore, agent: AgentSpec, scenario: ScenarioSpec, seed: int, success: bool, disp: float, dist: float
) -> None:
    task = EpisodeTask(agent, scenario, spec("world", "w"), seed, None)
    metrics = {
        "success": success,
        "displacement_m": disp,
        "avg_velocity_mps": 1.0,
        "spl": 0.5 if success else 0.0,
        "collisions": 0,
        "path_length_m": disp + 1,
        "episode_time_s": 10.0,
        "goal_distance_m": dist,
        "shortest_path_m": dist,
        "inference_ms_median": 5.0,
        "planning_ms_median": float("nan"),
        "random_init": False,
        "shortest_path_source": "grid planner",
        "kind": scenario.kind,
        "difficulty": scenario.difficulty,
        "waypoints_reached": 1,
        "waypoints_total": 1,
    }
    store.put(
        task,
        {
            "status": "ok",
            "metrics": metrics,
            "trajectory": [[0, 0, 0, 0], [10, disp, 0, 0]],
            "goals": [[dist, 0.0]],
            "start": [0, 0, 0],
            "world_key": "w1",
            "overhead": None,
        },
    )


def test_report_tables_numbers_and_plots(tmp_path: Path) -> None:
    lbpm = make_agent("LBPM", "lbpm")
    fused = make_agent("LBPM+GBPM", "lbpm", "gbpm")
    fused_k = make_agent("LBPM+GBPM k=0.9", "lbpm", "gbpm", k=0.9)
    easy = ScenarioSpec("easy", difficulty="easy", min_distance_m=4, max_distance_m=10)
    hard = ScenarioSpec("hard", difficulty="hard", min_distance_m=20, max_distance_m=30)
    hard_noisy = ScenarioSpec(
        "hard-gnss3", difficulty="hard", min_distance_m=20, max_distance_m=30, world={"gnss_noise_m": 3.0}
    )
    with ResultStore(tmp_path / "store") as store:
        for seed, ok in enumerate([True, True, True, False]):  # LBPM easy: 3/4, displacements 8, 8, 8, 2
            put(store, lbpm, easy, seed, ok, 8.0 if ok else 2.0, 8.0)
        for seed in range(4):  # LBPM+GBPM hard 2/4; degraded: 0/4
            put(store, fused, hard, seed, seed < 2, 25.0, 25.0)
            put(store, fused, hard_noisy, seed, False, 5.0, 25.0)
            put(store, fused_k, hard, seed, True, 25.0, 25.0)
        store.put(
            EpisodeTask(lbpm, hard, spec("world", "w"), 9, None),
            {"status": "failed", "error": "RuntimeError: boom", "wall_s": 0.1},
        )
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
    t3 = {
        r[0]: r
        for r in csv.reader((tmp_path / "rep" / next(p.name for p in (tmp_path / "rep").glob("table_iii*.csv"))).open())
    }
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
    ceiling = AgentSpec(
        "ceiling",
        spec("local_model", "dwa"),
        spec("selector", "corridor"),
        spec("tracker", "mpc"),
        global_model=spec("global_model", "ground-truth"),
        global_planner=spec("global_planner", "grid-astar"),
    )
    hybrid = AgentSpec(
        "hybrid",
        spec("local_model", "lbpm"),
        spec("selector", "corridor"),
        spec("tracker", "mpc"),
        checkpoint="/ckpt",
        global_model=spec("global_model", "gbpm"),
        global_planner=spec("global_planner", "ompl-bitstar"),
    )
    learned = make_agent("LBPM+GBPM", "lbpm", "gbpm")
    easy = ScenarioSpec("easy", difficulty="easy", min_distance_m=4, max_distance_m=10)
    route = ScenarioSpec("route 65 m", kind="route")
    with ResultStore(tmp_path / "store") as store:
        for agent, flag in ((learned, None), (hybrid, None), (ceiling, False)):  # no flag: an older store
            for seed in range(4):
                for scenario in (easy, route):
                    task = EpisodeTask(agent, scenario, spec("world", "w"), seed, None)
                    metrics = {
                        "success": seed < (3 if agent is ceiling else 1),
                        "collisions": int(seed == 3),
                        "goal_distance_m": 8.0,
                        "kind": scenario.kind,
                        "difficulty": scenario.difficulty,
                        "waypoints_reached": 1,
                        "waypoints_total": 1,
                    }
                    if flag is not None:
                        metrics["learned_local_model"] = flag
                    store.put(
                        task,
                        {
                            "status": "ok",
                            "metrics": metrics,
                            "trajectory": [[0, 0, 0, 0]],
                            "goals": [[8.0, 0.0]],
                            "start": [0, 0, 0],
                            "world_key": "w1",
                        },
                    )
    text = write_report(tmp_path / "store", tmp_path / "rep").read_text()
    assert "### Classical, hybrid and learned side by side" in text
    rows = list(csv.reader((tmp_path / "rep" / "classical__hybrid_and_learned_side_by_side.csv").open()))
    assert rows[0] == [
        "class",
        "agent",
        "map",
        "route planner",
        "Easy <10 m",
        "Medium 10–20 m",
        "Hard >20 m",
        "route 65 m",
        "episodes with a collision",
    ]
    assert [r[:4] for r in rows[1:]] == [
        ["classical", "ceiling", "ground-truth", "grid-astar"],
        ["hybrid", "hybrid", "gbpm", "ompl-bitstar"],
        ["learned", "LBPM+GBPM", "gbpm", "–"],
    ]
    lo, hi = wilson_interval(3, 4)
    assert rows[1][4] == rows[1][7] == f"3/4 (75% [{100 * lo:.0f}–{100 * hi:.0f}])" and rows[1][5] == "–"
    assert rows[1][8].startswith("2/8") and rows[3][4].startswith("1/4")


def test_one_class_only_adds_no_side_by_side_table(tmp_path: Path) -> None:
    with ResultStore(tmp_path / "store") as store:
        put(store, make_agent("LBPM", "lbpm"), ScenarioSpec("easy", difficulty="easy"), 0, True, 8.0, 8.0)
    assert "side by side" not in write_report(tmp_path / "store", tmp_path / "rep").read_text()


def put_episode(
    store: ResultStore,
    agent: AgentSpec,
    scenario: ScenarioSpec,
    seed: int,
    success: bool,
    length: float,
    shortest: float = 10.0,
    spl: float = 1.0,
) -> None:
    task = EpisodeTask(agent, scenario, spec("world", "w"), seed, None)
    metrics = {
        "success": success,
        "path_length_m": length,
        "shortest_path_m": shortest,
        "spl": spl,
        "displacement_m": 8.0,
        "collisions": 0,
        "goal_distance_m": shortest,
        "kind": scenario.kind,
        "difficulty": scenario.difficulty,
        "shortest_path_source": "grid planner",
    }
    store.put(
        task,
        {
            "status": "ok",
            "metrics": metrics,
            "trajectory": [[0, 0, 0, 0], [1, length, 0, 0]],
            "goals": [[shortest, 0.0]],
            "start": [0, 0, 0],
            "world_key": f"w{seed % 2}",
        },
    )


def test_exact_mcnemar_and_geometric_mean_on_known_values() -> None:
    assert mcnemar_exact(6, 1) == pytest.approx(2 * (1 + 7) / 2**7)  # 0.125
    assert mcnemar_exact(10, 0) == pytest.approx(2 / 2**10) and mcnemar_exact(0, 0) == 1.0
    assert mcnemar_exact(5, 5) == 1.0 and mcnemar_exact(1, 6) == mcnemar_exact(6, 1)
    est, lo, hi = geometric_mean_ci([2.0, 0.5, 2.0, 0.5])
    assert est == pytest.approx(1.0) and lo < 1.0 < hi


def test_paired_table_on_episodes_with_a_known_answer(tmp_path: Path) -> None:
    """10 shared episodes: A succeeds in 8, B in 3, A alone in 6, B alone in 1, both in 2, where A's paths are
    twice B's. Exact McNemar p = 2·(C(7,0) + C(7,1))/2⁷ = 0.125; the length ratio is 2 in every pair."""
    a, b, c = make_agent("A", "lbpm"), make_agent("B", "gnm"), make_agent("C", "viking")
    easy = ScenarioSpec("easy", difficulty="easy")
    outcomes = [(1, 1), (1, 1), (1, 0), (1, 0), (1, 0), (1, 0), (1, 0), (1, 0), (0, 1), (0, 0)]
    with ResultStore(tmp_path / "store") as store:
        for seed, (sa, sb) in enumerate(outcomes):
            put_episode(store, a, easy, seed, bool(sa), 12.0)
            put_episode(store, b, easy, seed, bool(sb), 6.0)
        put_episode(store, c, ScenarioSpec("other"), 0, True, 5.0)  # shares no episode with A or B
    text = write_report(tmp_path / "store", tmp_path / "rep").read_text()
    assert "### Paired comparisons (A vs B)" in text
    rows = list(csv.reader((tmp_path / "rep" / "paired_comparisons__a_vs_b.csv").open()))
    assert rows[0][:3] == ["A", "B", "shared episodes"] and len(rows) == 2  # C pairs with nobody
    row = dict(zip(rows[0], rows[1]))
    assert (row["shared episodes"], row["A success"], row["B success"]) == ("10", "8/10", "3/10")
    assert row["A − B success (pp)"].startswith("50 [") and row["A only / B only"] == "6 / 1"
    assert row["McNemar p"] == "0.125" and row["both succeeded"] == "2"
    assert row["path length A/B"] == "2.00 [2.00–2.00]"


def test_report_spl_is_measured_to_the_success_disk_whatever_the_store_says(tmp_path: Path) -> None:
    """Stored SPLs of 1.0 (the old definition) are recomputed: goal 10 m, radius 2 m, paths 8, 9 and 10 m."""
    lbpm = make_agent("LBPM", "lbpm")
    easy = ScenarioSpec("easy", difficulty="easy", success_radius_m=2.0)
    with ResultStore(tmp_path / "store") as store:
        for seed, length in enumerate((8.0, 9.0, 10.0)):
            put_episode(store, lbpm, easy, seed, True, length, spl=1.0)
    write_report(tmp_path / "store", tmp_path / "rep")
    rows = list(csv.DictReader((tmp_path / "rep" / "all_scenarios.csv").open()))
    mean = (1.0 + 8 / 9 + 0.8) / 3
    assert rows[0]["SPL"].startswith(f"{mean:.2f} [")


def test_same_store_contents_give_the_same_report_byte_for_byte(tmp_path: Path) -> None:
    agents = [make_agent("A", "lbpm"), make_agent("B", "gnm", "gbpm")]
    scenarios = [
        ScenarioSpec("easy", difficulty="easy"),
        ScenarioSpec("hard", difficulty="hard", min_distance_m=20, max_distance_m=30),
    ]
    episodes = [
        (a, s, seed, (seed * 7 + i) % 3 != 0, 9.0 + (seed * 13 + 5 * i) % 7)
        for i, a in enumerate(agents)
        for s in scenarios
        for seed in range(12)
    ]
    outputs = []
    for order in range(2):
        shuffled = list(episodes) if order == 0 else random.Random(3).sample(episodes, len(episodes))
        with ResultStore(tmp_path / str(order) / "store") as store:
            for a, s, seed, success, length in shuffled:
                put_episode(store, a, s, seed, success, length)
        out = tmp_path / str(order) / "rep"
        write_report(tmp_path / str(order) / "store", out)
        outputs.append({p.name: p.read_bytes() for p in sorted(out.iterdir()) if p.suffix in (".md", ".csv")})
    assert outputs[0].keys() == outputs[1].keys() and len(outputs[0]) > 5
    for name in outputs[0]:
        assert outputs[0][name] == outputs[1][name], name
