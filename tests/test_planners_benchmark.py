import math
import sqlite3
import subprocess
import sys

import numpy as np
import pytest

from hybridnav.cli.main import main
from hybridnav.eval.planner_benchmark.ompl_db import (
    ENUMS,
    OUTCOME_NAMES,
    PROGRESS_PROPERTIES,
    RUN_PROPERTIES,
    BenchmarkDB,
    column,
)
from hybridnav.eval.planner_benchmark.peak_memory import PeakRSS
from hybridnav.eval.planner_benchmark.tables import summarise, write_tables
from hybridnav.planners.ompl_planner import RRTStar
from hybridnav.types import RasterMap

# A minimal log in OMPL's benchmark log format, with every run and progress property this benchmark
# writes and both enums, for OMPL's own ompl_benchmark_statistics script to turn into a database.
_LOG = """OMPL version 2.0.1
Experiment tiny
Running on host
Starting at 2026-01-01 00:00:00
<<<|
setup
|>>>
<<<|
cpu
|>>>
0 is the random seed
1 seconds per run
0 MB per run
1 runs per planner
0.5 seconds spent to collect the data
{nenums} enum types
{enums}
1 planners
ompl-rrtstar
1 common properties
goal_bias = 0.05
{nprops} properties for each run
{props}
1 runs
{values}
{nprogress} progress properties for each run
{progress}
1 runs
0.1,40.0,10,1.05,;0.2,39.0,20,1.01,;
.
"""


def _ompl_db(tmp_path):
    """The database OMPL's ompl_benchmark_statistics script (shipped in the ompl wheel) builds from _LOG."""
    log = tmp_path / "bench.log"
    log.write_text(
        _LOG.format(
            nenums=len(ENUMS),
            enums="\n".join("|".join([name, *values]) for name, values in ENUMS.items()),
            nprops=len(RUN_PROPERTIES),
            props="\n".join(f"{p} {t}" for p, t in RUN_PROPERTIES),
            values="1; " * len(RUN_PROPERTIES),
            nprogress=len(PROGRESS_PROPERTIES) + 1,
            progress="\n".join(f"{p} {t}" for p, t in [("time", "REAL"), *PROGRESS_PROPERTIES]),
        )
    )
    subprocess.run(
        [sys.executable, "-m", "ompl.ompl_benchmark_statistics", "-d", str(tmp_path / "ompl.db"), str(log)],
        check=True,
        capture_output=True,
    )
    return sqlite3.connect(tmp_path / "ompl.db")


def _schema(conn, table):
    return [(row[1], row[2]) for row in conn.execute(f"PRAGMA table_info({table})")]


def test_schema_matches_ompl_benchmark_statistics(tmp_path):
    ompl = _ompl_db(tmp_path)
    assert ompl.execute("SELECT COUNT(*) FROM progress").fetchone() == (2,)  # the script read our progress layout
    db = BenchmarkDB(tmp_path / "ours.db")
    exp = db.experiment("tiny", 1.0, 1, 0, "setup", {})
    pid = db.planner_config("ompl-rrtstar", {"goal_bias": 0.05})
    db.add_run(
        exp,
        pid,
        {"time": 0.5, "status": 6, "solved": True, "solution length": float("nan"), "pair": 0},
        np.zeros((2, 2)),
        [
            {"time": 0.1, "best cost": 40.0, "iterations": 10, "cost ratio": 1.05},
            {"time": 0.2, "best cost": math.inf, "iterations": None, "cost ratio": None},
        ],
    )
    assert db.has_run(exp, pid, 0) and not db.has_run(exp, pid, 1)
    db.close()
    ours = sqlite3.connect(tmp_path / "ours.db")
    for table in ("experiments", "plannerConfigs", "enums", "runs", "progress"):
        assert _schema(ours, table) == _schema(ompl, table), table
    assert sorted(ours.execute("SELECT * FROM enums")) == sorted(ompl.execute("SELECT * FROM enums"))
    row = ours.execute("SELECT time, solved, solution_length FROM runs").fetchone()
    assert row == (0.5, 1, None)  # NaN is stored as NULL, as OMPL's reader does
    assert ours.execute("SELECT time, best_cost FROM progress ORDER BY time").fetchall() == [(0.1, 40.0), (0.2, None)]
    # OMPL's script also (re)computes Planner Arena's views on our database without complaint.
    subprocess.run(
        [sys.executable, "-m", "ompl.ompl_benchmark_statistics", "-d", str(tmp_path / "ours.db"), "-v"],
        check=True,
        capture_output=True,
    )
    views = {r[0] for r in ours.execute("SELECT name FROM sqlite_master WHERE type='view'")}
    assert {"bestPlannerConfigs", "bestPlannerConfigsPerExperiment"} <= views
    assert column("approximate solution") == "approximate_solution"


def _row(planner, outcome, time=None, ratio=None):
    return {
        "map": "gbpm",
        "budget": 1.0,
        "planner": planner,
        "outcome": OUTCOME_NAMES.index(outcome),
        "time": time,
        "first_solution_time": time,
        "cost_ratio": ratio,
        "grid_cost_ratio": ratio,
        "solution_length": 1.0,
        "solution_smoothness": 0.0,
        "solution_clearance": 1.0,
        "mean_cost": 1.0,
        "max_cost": 1.0,
        "memory": None,
    }


def test_outcomes_are_separate_and_no_valid_run_has_no_time(tmp_path):
    rows = [
        _row("a", "valid", 0.5, 1.01),
        _row("a", "invalid on truth", 0.4),
        _row("a", "not found", 0.0),
        _row("a", "not found", 0.0),
        _row("b", "not found", 0.0),
        _row("b", "invalid on truth", 0.3),
    ]
    a, b = summarise(rows)
    assert (a["valid"], a["invalid_on_truth"], a["not_found"]) == (0.25, 0.25, 0.5)
    assert a["time_s"] == 0.5  # over the valid run only
    assert a["valid_lo"] < 0.25 < a["valid_hi"] and b["valid_lo"] == 0.0 < b["valid_hi"]  # Wilson, sane at 0/n
    assert math.isnan(b["time_s"]) and math.isnan(b["cost_ratio"])
    md = write_tables(tmp_path, rows, ["ground-truth", "gbpm"]).read_text()
    line = next(line for line in md.splitlines() if line.startswith("| gbpm | 1 | b |"))
    assert "| 0% [0%, 66%] | 50% [9%, 91%] | 50% [9%, 91%] | – | – | – |" in line
    assert "0.000" not in line
    csv_b = (tmp_path / "summary.csv").read_text().splitlines()[2].split(",")
    assert csv_b[:4] == ["gbpm", "1.0", "b", "2"] and csv_b[13] == ""  # time_s empty, not 0
    assert "- gbpm, 1 s: no OMPL planner was valid on every run" in md


def test_intervals_are_deterministic(tmp_path):
    rows = [_row("a", "valid", t, 1.0 + t / 10) for t in np.linspace(0.1, 1.0, 9)]
    assert summarise(rows) == summarise(rows)


def test_anytime_progress_is_sampled_and_improves():
    data = np.ones((60, 60))
    data[20:40, 10:50] = 5.0
    cost = RasterMap(data, 1.0, 0.0, 60.0)
    planner = RRTStar()
    route = planner.plan(cost, np.array([5.5, 30.5]), np.array([55.5, 30.5]), 0.3)
    samples = planner.last_stats["progress"]
    assert route.found and len(samples) >= 5
    times = [p["time"] for p in samples]
    costs = [p["best cost"] for p in samples if math.isfinite(p["best cost"])]
    # within the search (a slice may overrun the 0.3 s budget on a loaded CPU: the sample is timed, not assumed)
    assert times == sorted(times) and times[-1] <= planner.last_stats["time"]
    assert costs == sorted(costs, reverse=True) and costs[-1] >= route.cost - 1e-9  # simplification only lowers it


def test_peak_memory_sees_a_freed_allocation():
    with PeakRSS() as peak:
        block = np.ones(40_000_000 // 8)  # 40 MB, freed before the block ends
        del block
    if peak.mb is None:
        pytest.skip("this system cannot reset the resident high-water mark (/proc/self/clear_refs)")
    assert 35 <= peak.mb <= 200


def test_corrupt_db_is_a_clear_error(tmp_path, capsys):
    (tmp_path / "results.db").write_bytes(b"not a database at all" * 100)
    code = main(
        [
            "bench",
            "planners",
            "--source",
            "synthetic",
            "--worlds",
            "1",
            "--pairs",
            "1",
            "--out",
            str(tmp_path),
            "--planners",
            "grid-astar",
        ]
    )
    assert code == 2 and "results.db" in capsys.readouterr().err


def test_bench_cli_end_to_end_sweep_and_resume(tmp_path, capsys):
    args = [
        "bench",
        "planners",
        "--source",
        "synthetic",
        "--worlds",
        "1",
        "--pairs",
        "2",
        "--world-size",
        "40",
        "--min-distance",
        "10",
        "--time-budgets",
        "0.1",
        "--planners",
        "grid-astar,ompl-rrtstar",
        "--out",
        str(tmp_path),
    ]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "| ground-truth | 0.1 | grid-astar | 2 | 100% [34%, 100%] | 0% [0%, 66%] | 0% [0%, 66%] |" in out
    assert "Ground-truth map only" in out and "- ground-truth, 0.1 s: ompl-rrtstar" in out
    assert (tmp_path / "summary.csv").read_text().startswith("map,budget_s,planner,runs,valid,valid_lo,valid_hi")
    assert (tmp_path / "routes_synthetic0_ground-truth.png").stat().st_size > 0
    conn = sqlite3.connect(tmp_path / "results.db")
    assert conn.execute("SELECT COUNT(*) FROM runs").fetchone() == (4,)
    grid = conn.execute(
        "SELECT cost_ratio, grid_cost_ratio, outcome, memory FROM runs JOIN plannerConfigs "
        "ON plannerid = plannerConfigs.id WHERE name = 'grid-astar'"
    ).fetchall()
    assert [r[1] for r in grid] == pytest.approx([1.0, 1.0])  # the grid route is the optimum it is divided by
    assert all(r[0] > 1.0 for r in grid)  # and the continuous reference is cheaper than the grid's optimum
    assert all(r[2] == OUTCOME_NAMES.index("valid") and r[3] is not None for r in grid)
    samples = conn.execute(
        "SELECT runid, COUNT(*), MIN(best_cost), MAX(best_cost) FROM progress GROUP BY runid"
    ).fetchall()
    assert len(samples) == 4 and max(n for _, n, _, _ in samples) >= 5  # RRT*'s runs have cost-versus-time curves
    conn.close()
    assert main(args) == 0  # resumed: nothing re-run, nothing duplicated
    assert sqlite3.connect(tmp_path / "results.db").execute("SELECT COUNT(*) FROM runs").fetchone() == (4,)
    args[args.index("--time-budgets") + 1] = "0.1,0.05"  # the sweep grows by one experiment
    assert main(args) == 0
    conn = sqlite3.connect(tmp_path / "results.db")
    assert conn.execute("SELECT COUNT(*) FROM runs").fetchone() == (8,)
    assert conn.execute("SELECT name, timelimit FROM experiments ORDER BY id").fetchall() == [
        ("synthetic0-ground-truth-0.1s", 0.1),
        ("synthetic0-ground-truth-0.05s", 0.05),
    ]
    capsys.readouterr()
    assert main([*args, "--cost-weight", "2"]) == 2 and "same options" in capsys.readouterr().err  # would mix maps


def test_bad_time_budgets_are_a_clear_error(tmp_path, capsys):
    for bad in ("0.5,x", "0,1"):
        code = main(["bench", "planners", "--source", "synthetic", "--out", str(tmp_path), "--time-budgets", bad])
        assert code == 2 and "--time-budgets" in capsys.readouterr().err


def test_unknown_planner_is_a_clear_error(tmp_path, capsys):
    code = main(["bench", "planners", "--source", "synthetic", "--out", str(tmp_path), "--planners", "ompl-nope"])
    assert code == 2 and "ompl-nope" in capsys.readouterr().err


def test_gbpm_map_branch(tmp_path, monkeypatch, capsys):
    """With a GBPM, routes are also planned on its map and still scored on the true one."""
    import hybridnav.eval.planner_benchmark.benchmark as bench
    from hybridnav.models.gbpm import GBPM, GBPMGlobalModel

    monkeypatch.setattr(
        bench, "_load_gbpm", lambda ckpt: GBPMGlobalModel.from_module(GBPM(base_width=4, depth=2), tile=64, overlap=16)
    )
    args = [
        "bench",
        "planners",
        "--source",
        "synthetic",
        "--worlds",
        "1",
        "--pairs",
        "1",
        "--world-size",
        "20",
        "--min-distance",
        "5",
        "--planners",
        "grid-astar",
        "--gbpm",
        "tiny",
        "--out",
        str(tmp_path),
    ]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "| gbpm | 1 | grid-astar | 1 |" in out and "| ground-truth | 1 | grid-astar | 1 | 100% [" in out
    assert (tmp_path / "routes_synthetic0_gbpm.png").exists()
