import sqlite3

import numpy as np
import pytest
from ompl.tools import readBenchmarkLog

from hybridnav.cli.main import main
from hybridnav.planners.ompl_benchmark_db import RUN_PROPERTIES, STATUS_NAMES, BenchmarkDB, column

# A minimal log in OMPL's benchmark log format, with every run property this benchmark writes.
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
1 enum types
status|{status}
1 planners
ompl-rrtstar
1 common properties
goal_bias = 0.05
{nprops} properties for each run
{props}
1 runs
{values}
.
"""


def _ompl_db(tmp_path):
    log = tmp_path / "bench.log"
    log.write_text(_LOG.format(status="|".join(STATUS_NAMES), nprops=len(RUN_PROPERTIES),
                               props="\n".join(f"{p} {t}" for p, t in RUN_PROPERTIES),
                               values="1; " * len(RUN_PROPERTIES)))
    readBenchmarkLog(str(tmp_path / "ompl.db"), [str(log)], False)
    return sqlite3.connect(tmp_path / "ompl.db")


def _schema(conn, table):
    return [(row[1], row[2]) for row in conn.execute(f"PRAGMA table_info({table})")]


def test_schema_matches_ompl_log_reader(tmp_path):
    ompl = _ompl_db(tmp_path)
    db = BenchmarkDB(tmp_path / "ours.db")
    exp = db.experiment("tiny", 1.0, 1, 0, "setup", {})
    pid = db.planner_config("ompl-rrtstar", {"goal_bias": 0.05})
    db.add_run(exp, pid, {"time": 0.5, "status": 6, "solved": True, "solution length": float("nan"), "pair": 0},
               np.zeros((2, 2)))
    assert db.has_run(exp, pid, 0) and not db.has_run(exp, pid, 1)
    db.close()
    ours = sqlite3.connect(tmp_path / "ours.db")
    for table in ("experiments", "plannerConfigs", "enums", "runs", "progress"):
        assert _schema(ours, table) == _schema(ompl, table), table
    assert ours.execute("SELECT description FROM enums WHERE name='status' AND value=6").fetchone() == ("Exact solution",)
    row = ours.execute("SELECT time, solved, solution_length FROM runs").fetchone()
    assert row == (0.5, 1, None)  # NaN is stored as NULL, as OMPL's reader does
    views = {r[0] for r in ours.execute("SELECT name FROM sqlite_master WHERE type='view'")}
    assert {"bestPlannerConfigs", "bestPlannerConfigsPerExperiment"} <= views
    assert column("approximate solution") == "approximate_solution"


def test_corrupt_db_is_a_clear_error(tmp_path, capsys):
    (tmp_path / "results.db").write_bytes(b"not a database at all" * 100)
    code = main(["bench", "planners", "--source", "synthetic", "--worlds", "1", "--pairs", "1",
                 "--out", str(tmp_path), "--planners", "grid-astar"])
    assert code == 2 and "results.db" in capsys.readouterr().err


def test_bench_cli_end_to_end_and_resume(tmp_path, capsys):
    args = ["bench", "planners", "--source", "synthetic", "--worlds", "1", "--pairs", "2", "--world-size", "40",
            "--min-distance", "10", "--time-budget", "0.1", "--planners", "grid-astar,ompl-rrtconnect",
            "--out", str(tmp_path)]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "| ground-truth | grid-astar | 2 | 100% |" in out and "Ground-truth map only" in out
    assert (tmp_path / "summary.csv").read_text().startswith("map,planner,runs,success")
    assert (tmp_path / "routes_synthetic0_ground-truth.png").stat().st_size > 0
    conn = sqlite3.connect(tmp_path / "results.db")
    assert conn.execute("SELECT COUNT(*) FROM runs").fetchone() == (4,)
    grid = conn.execute("SELECT cost_ratio FROM runs JOIN plannerConfigs ON plannerid = plannerConfigs.id "
                        "WHERE name = 'grid-astar'").fetchall()
    assert [r[0] for r in grid] == pytest.approx([1.0, 1.0])  # the grid route is the optimum it is divided by
    conn.close()
    assert main(args) == 0  # resumed: nothing re-run, nothing duplicated
    assert sqlite3.connect(tmp_path / "results.db").execute("SELECT COUNT(*) FROM runs").fetchone() == (4,)
    capsys.readouterr()
    args[args.index("--time-budget") + 1] = "0.2"
    assert main(args) == 2 and "same options" in capsys.readouterr().err  # would mix budgets


def test_unknown_planner_is_a_clear_error(tmp_path, capsys):
    code = main(["bench", "planners", "--source", "synthetic", "--out", str(tmp_path), "--planners", "ompl-nope"])
    assert code == 2 and "ompl-nope" in capsys.readouterr().err


def test_gbpm_map_branch(tmp_path, monkeypatch, capsys):
    """With a GBPM, routes are also planned on its map and still scored on the true one."""
    import hybridnav.planners.benchmark as bench
    from hybridnav.models.gbpm import GBPM, GBPMGlobalModel

    monkeypatch.setattr(bench, "_load_gbpm",
                        lambda ckpt: GBPMGlobalModel.from_module(GBPM(base_width=4, depth=2), tile=64, overlap=16))
    args = ["bench", "planners", "--source", "synthetic", "--worlds", "1", "--pairs", "1", "--world-size", "20",
            "--min-distance", "5", "--planners", "grid-astar", "--gbpm", "tiny", "--out", str(tmp_path)]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "| gbpm | grid-astar | 1 |" in out and "| ground-truth | grid-astar | 1 | 100% |" in out
    assert (tmp_path / "routes_synthetic0_gbpm.png").exists()
