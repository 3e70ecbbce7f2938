"""Closed-loop harness: episodes, metrics, config validation, store, executors, resume, report."""

from __future__ import annotations

import json
import math
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import fake_components as fakes
import numpy as np
import pytest

from hybridnav.errors import HybridnavError
from hybridnav.eval.closed_loop.experiment import load_experiment
from hybridnav.eval.closed_loop.metrics import displacement, episode_metrics, spl
from hybridnav.eval.closed_loop.store import ResultStore
from hybridnav.eval.closed_loop.sweep import run_sweep
from hybridnav.eval.report import write_report

PY = sys.executable

# untrained on purpose unless a test gives a checkpoint (the fake fan is a learned model)
AGENT = """
[[agents]]
name = "{name}"
local_model = {{ name = "fake-fan"{extra} }}
random_init = true
selector = "fake-toward-goal"
tracker = "fake-pursuit"
"""


def write_config(tmp: Path, agents: str, seeds: int = 2, scenarios: str | None = None, head: str = "") -> Path:
    scenarios = (
        scenarios
        or """
[[scenarios]]
name = "easy"
difficulty = "easy"
time_limit_s = 12
"""
    )
    text = f"""
[experiment]
name = "t"
seeds = {seeds}
plugins = ["{fakes.FAKES}"]
reference_planner = "fake-grid"
{head}
[world]
name = "fake-world"
size_m = 40
{agents}
{scenarios}
"""
    path = tmp / "exp.toml"
    path.write_text(text)
    return path


def agent(name: str, **params: object) -> str:
    extra = "".join(f", {k} = {v!r}".replace("'", '"') for k, v in params.items())
    return AGENT.format(name=name, extra=extra)


def store_rows(out: Path) -> list[tuple]:
    """(agent, scenario, seed, status, metrics without wall-clock timings) per stored episode."""
    db = sqlite3.connect(out / "results.sqlite")
    try:
        rows = db.execute("SELECT agent, scenario, seed, status, metrics FROM episodes").fetchall()
    finally:
        db.close()
    return [(*r[:4], {k: v for k, v in json.loads(r[4]).items() if "_ms" not in k}) for r in rows]


# an agent that uses every component kind, the global planner included
PLANNED_AGENT = """
[[agents]]
name = "planned"
local_model = "fake-fan"
random_init = true
global_model = "fake-truth"
global_planner = "fake-grid"
selector = "fake-toward-goal"
tracker = "fake-pursuit"
"""


# ------------------------------------------------------------------------------------------ metrics
def test_metrics_on_hand_made_trajectory() -> None:
    # An L-shaped drive: 3 m east then 4 m north; shortest path 5 m (straight line).
    xy = np.array([[0, 0], [1, 0], [2, 0], [3, 0], [3, 1], [3, 2], [3, 3], [3, 4]], dtype=float)
    m = episode_metrics(xy, 14.0, True, 0, 5.0, np.array([3.0, 4.5]), [2.0, 4.0, 9.0], [], success_radius_m=1.0)
    assert m["path_length_m"] == pytest.approx(7.0)
    assert m["displacement_m"] == pytest.approx(5.0)
    assert m["spl"] == pytest.approx(4.0 / 7.0)  # to the success disk: 5 m − 1 m
    assert m["avg_velocity_mps"] == pytest.approx(0.5)
    assert m["final_goal_distance_m"] == pytest.approx(0.5)
    assert (m["inference_ms_mean"], m["inference_ms_median"]) == pytest.approx((5.0, 4.0))
    assert math.isnan(m["planning_ms_median"])
    assert spl(False, 5.0, 5.0, 2.0) == 0.0 and spl(True, 5.0, 3.0, 2.0) == 1.0
    assert spl(True, 1.5, 0.0, 2.0) == 1.0  # started inside the disk


def test_spl_is_measured_to_the_success_disk() -> None:
    """Goal 10 m away, success within 2 m: paths of 8, 9 and 10 m all succeed, and only the 8 m one is
    shortest. Measured to the goal point, all three would score 1.00."""
    scores = [spl(True, 10.0, length, 2.0) for length in (8.0, 9.0, 10.0)]
    assert scores == pytest.approx([1.0, 8.0 / 9.0, 0.8])
    assert [spl(True, 10.0, length, 0.0) for length in (8.0, 9.0, 10.0)] == [1.0, 1.0, 1.0]
    assert displacement(np.zeros((0, 2))) == 0.0


# ------------------------------------------------------------------------------------------ config
@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda s: s.replace('difficulty = "easy"', 'difficulty = "easy"\ntime_limt_s = 3'), "time_limt_s"),
        (lambda s: s.replace("seeds = 2", 'seeds = "two"'), "'seeds' must be"),
        (lambda s: s.replace('tracker = "fake-pursuit"', 'tracker = "no-such-tracker"'), "no-such-tracker"),
        (
            lambda s: s.replace('tracker = "fake-pursuit"', 'tracker = { name = "fake-pursuit", speed = "fast" }'),
            "'speed' must be float",
        ),
        (lambda s: s.replace("size_m = 40", "size_m = 40\nbogus = 1"), "bogus"),
        (lambda s: s.replace('difficulty = "easy"', 'difficulty = "extreme"'), "difficulty"),
        (lambda s: s.replace("time_limit_s = 12", "time_limit_s = 12\nworld = { gnss_noise = 1.0 }"), "gnss_noise"),
        (
            lambda s: s.replace('{ name = "fake-fan" }', '{ name = "fake-fan", checkpoint = "c", horizon = 3 }'),
            "horizon",
        ),
        (
            lambda s: s.replace('tracker = "fake-pursuit"', 'tracker = "fake-pursuit"\nglobal_planner = "fake-grid"'),
            "global_model",
        ),
        (lambda s: s.replace('tracker = "fake-pursuit"', 'tracker = "fake-pursuit"\ndecison_hz = 2.0'), "decision_hz"),
        (
            lambda s: s.replace('tracker = "fake-pursuit"', 'tracker = "fake-pursuit"\ncontrol_hz = "fast"'),
            "'control_hz' must be float",
        ),
        (
            lambda s: s.replace('tracker = "fake-pursuit"', 'tracker = "fake-pursuit"\ncontrol_hz = 0'),
            "'control_hz' must be in (0, 1000]",
        ),
    ],
)
def test_config_errors_name_file_and_key(tmp_path: Path, mutate, message: str) -> None:
    path = write_config(tmp_path, agent("a"))
    path.write_text(mutate(path.read_text()))
    with pytest.raises(HybridnavError) as err:
        load_experiment(path)
    text = str(err.value)
    assert message in text and str(path) in text and "\n" not in text


def test_cli_reports_config_error_in_one_line(tmp_path: Path) -> None:
    path = write_config(tmp_path, agent("a"))
    path.write_text(path.read_text().replace("time_limit_s = 12", "time_limit_s = 12\nspeed = 3"))
    proc = subprocess.run(
        [PY, "-m", "hybridnav.cli.main", "eval", "run", str(path), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "speed" in lines[0] and str(path) in lines[0]
    assert not (tmp_path / "o" / "results.sqlite").exists()  # validated before anything ran


# ------------------------------------------------------------------------------------------ episodes
def test_same_seed_same_metrics_and_seeds_differ(tmp_path: Path) -> None:
    path = write_config(tmp_path, agent("a"), seeds=2)
    run_sweep(path, tmp_path / "one", workers=0)
    run_sweep(path, tmp_path / "two", workers=0)
    one = {r[:3]: r[4] for r in store_rows(tmp_path / "one")}
    two = {r[:3]: r[4] for r in store_rows(tmp_path / "two")}
    assert one == two and len(one) == 2
    for out in ("one", "two"):  # each store gets the overhead map its trajectory plots need
        assert len(ResultStore(tmp_path / out).world_keys()) == 1
    assert one[("a", "easy", 0)] != one[("a", "easy", 1)]


def test_route_scenario_and_planner_agent(tmp_path: Path) -> None:
    agents = agent("plain") + PLANNED_AGENT
    scen = """
[[scenarios]]
name = "route"
kind = "route"
route_length_m = 30
leg_min_m = 6
leg_max_m = 10
min_turn_deg = 70
time_limit_s = 50
"""
    run_sweep(write_config(tmp_path, agents, seeds=1, scenarios=scen), tmp_path / "o", workers=0)
    rows = ResultStore(tmp_path / "o").rows()
    assert {r.status for r in rows} == {"ok"}
    planned = next(r for r in rows if r.agent == "planned")
    assert planned.metrics["replans"] >= planned.metrics["waypoints_total"] - 1  # one plan per waypoint at least
    assert not math.isnan(planned.metrics["planning_ms_median"])
    goals = np.asarray(planned.goals)
    start = np.asarray(planned.start)[:2]
    legs = np.diff(np.vstack([start, goals]), axis=0)
    assert np.linalg.norm(legs, axis=1).sum() == pytest.approx(30.0, abs=0.01)  # stored to mm
    heading = np.arctan2(legs[:, 1], legs[:, 0])
    turns = np.abs((np.diff(heading) + np.pi) % (2 * np.pi) - np.pi)
    assert (turns >= np.radians(70) - 1e-6).all()  # every turn at least as sharp as asked
    # Both agents got the same episode (sampling does not depend on the agent).
    assert rows[0].goals == rows[1].goals


# ------------------------------------------------------------------------------------------ failures
def test_crashing_components_are_reported_and_sweep_goes_on(tmp_path: Path) -> None:
    agents = agent("good") + agent("raises", crash="raise") + agent("dies", crash="exit")
    summary = run_sweep(write_config(tmp_path, agents, seeds=1), tmp_path / "o", workers=2)
    rows = {r.agent: r for r in ResultStore(tmp_path / "o").rows()}
    status = {(r[0], r[2]): r[3] for r in store_rows(tmp_path / "o")}
    assert status == {("good", 0): "ok", ("raises", 0): "failed", ("dies", 0): "failed"}
    assert "fake model crashed" in rows["raises"].error
    assert "worker process died" in rows["dies"].error
    assert summary["ok"] == 1 and summary["failed"] == 2
    report = write_report(tmp_path / "o", tmp_path / "rep").read_text()
    assert "Failed runs" in report and "worker process died" in report


def test_resume_after_kill_completes_without_duplicates(tmp_path: Path) -> None:
    path = write_config(tmp_path, agent("slow", delay_s=0.01), seeds=6)
    out = tmp_path / "o"
    cmd = [PY, "-m", "hybridnav.cli.main", "eval", "run", str(path), "--out", str(out), "--workers", "1"]
    proc = subprocess.Popen(
        cmd, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
    )
    deadline = time.time() + 90
    try:
        while time.time() < deadline:
            try:
                if (out / "results.sqlite").exists() and len(store_rows(out)) >= 1:
                    break
            except sqlite3.OperationalError:  # the sweep is still creating its tables
                pass
            time.sleep(0.05)
        os.killpg(proc.pid, signal.SIGKILL)  # the whole sweep, workers included, mid-episode
    finally:
        proc.wait(timeout=30)
    first = store_rows(out)
    assert 1 <= len(first) < 6, "kill the sweep while it still had work left"
    summary = run_sweep(path, out, workers=1)
    rows = store_rows(out)
    keys = [r[:3] for r in rows]
    assert sorted(keys) == [("slow", "easy", s) for s in range(6)] and len(set(keys)) == 6
    assert summary["skipped"] == len(first) and summary["ran"] == 6 - len(first)
    assert all(r[3] == "ok" for r in rows)
    # Rows committed before the kill are kept as they were, not rerun.
    before = {r[:3]: r[4] for r in first}
    assert all(dict((r[:3], r[4]) for r in rows)[k] == v for k, v in before.items())


def test_resume_refuses_a_changed_config(tmp_path: Path) -> None:
    path = write_config(tmp_path, agent("a"), seeds=1)
    run_sweep(path, tmp_path / "o", workers=0)
    path.write_text(path.read_text().replace('"fake-fan"', '"fake-fan", horizon = 4'))
    with pytest.raises(HybridnavError, match="another configuration"):
        run_sweep(path, tmp_path / "o", workers=0)


def test_ray_executor_on_local_instance(tmp_path: Path) -> None:
    pytest.importorskip("ray")
    path = write_config(tmp_path, agent("a") + agent("raises", crash="raise"), seeds=2)
    summary = run_sweep(path, tmp_path / "ray", executor="ray", workers=1)
    run_sweep(path, tmp_path / "inline", workers=0)
    ray_rows = {r[:3]: (r[3], r[4]) for r in store_rows(tmp_path / "ray")}
    assert summary["ok"] == 2 and summary["failed"] == 2
    assert ray_rows == {r[:3]: (r[3], r[4]) for r in store_rows(tmp_path / "inline")}  # same metrics as inline


# ------------------------------------------------------------------------------------------ recording
def test_record_writes_rrd_per_episode(tmp_path: Path) -> None:
    agents = PLANNED_AGENT
    run_sweep(write_config(tmp_path, agents, seeds=1), tmp_path / "o", workers=0, record=True)
    rrd = tmp_path / "o" / "recordings" / "planned__easy__0.rrd"
    assert rrd.is_file() and rrd.stat().st_size > 10_000
    rerun_cli = Path(sys.executable).with_name("rerun")
    if rerun_cli.exists():  # the SDK's own reader lists what the file holds
        listing = subprocess.run(
            [str(rerun_cli), "rrd", "print", str(rrd)], capture_output=True, text=True, timeout=60
        ).stdout
        for entity in (
            "/camera/rgb",
            "/bev/features",
            "/maps/gbpm",
            "/world/candidates",
            "/world/chosen",
            "/world/route",
            "/world/robot",
        ):
            assert entity in listing, entity


# ------------------------------------------------------------------------------------------ real components
def test_real_components_closed_loop(tmp_path: Path) -> None:
    """The built-in world, models, planner, selectors and trackers run through the harness."""
    text = f"""
[experiment]
name = "real"
seeds = 1
plugins = ["{fakes.FAKES}"]

[world]
name = "mujoco-outdoor"
size_m = 40

[[agents]]
name = "fan+oracle"
local_model = "fake-fan"
random_init = true
global_model = "ground-truth"
global_planner = "grid-astar"
selector = "corridor"
tracker = "pure-pursuit"

[[agents]]
name = "lbpm"
local_model = {{ name = "lbpm", width_mult = 0.25, context_size = 2 }}
random_init = true
selector = {{ name = "fusion", k = 0.5 }}
tracker = "mpc"

[[agents]]
name = "gnm"
local_model = {{ name = "gnm", width_mult = 0.25, context_size = 2 }}
random_init = true
goal_image = true
selector = "heuristic"
tracker = "pd"

[[scenarios]]
name = "easy"
difficulty = "easy"
time_limit_s = 3
"""
    path = tmp_path / "real.toml"
    path.write_text(text)
    summary = run_sweep(path, tmp_path / "o", workers=0)
    rows = {r.agent: r for r in ResultStore(tmp_path / "o").rows()}
    assert summary["failed"] == 0, summary["failures"]
    oracle = rows["fan+oracle"].metrics
    assert oracle["path_length_m"] > 1.0 and oracle["replans"] >= 1
    assert oracle["shortest_path_source"] in ("grid planner", "straight line (free)")
    assert rows["lbpm"].metrics["decisions"] >= 10 and rows["lbpm"].metrics["random_init"]
    assert not math.isnan(rows["gnm"].metrics["inference_ms_median"])
    # local_runtime "auto": the learned models export their decision steps, the fan planner cannot
    assert [rows[a].metrics["local_runtime"] for a in ("lbpm", "gnm", "fan+oracle")] == ["onnxruntime"] * 2 + ["torch"]


def test_failed_episodes_are_skipped_on_resume_unless_retried(tmp_path: Path) -> None:
    path = write_config(tmp_path, agent("ok") + agent("raises", crash="raise"), seeds=1)
    first = run_sweep(path, tmp_path / "o", workers=0)
    again = run_sweep(path, tmp_path / "o", workers=0)
    retried = run_sweep(path, tmp_path / "o", workers=0, retry_failed=True)
    assert (first["ok"], first["failed"]) == (1, 1)
    assert again["ran"] == 0 and again["skipped"] == 2
    assert retried["ran"] == 1 and retried["failed"] == 1 and len(store_rows(tmp_path / "o")) == 2


def test_degradation_knobs_keep_the_same_episodes(tmp_path: Path) -> None:
    scen = """
[[scenarios]]
name = "medium"
difficulty = "medium"
time_limit_s = 1

[[scenarios]]
name = "medium, coarse map, noisy GNSS"
difficulty = "medium"
time_limit_s = 1
world = { resolution = 0.4, gnss_noise_m = 2.0 }
"""
    run_sweep(write_config(tmp_path, agent("a"), seeds=3, scenarios=scen), tmp_path / "o", workers=0)
    rows = ResultStore(tmp_path / "o").rows()
    by = {(r.scenario, r.seed): (r.start, r.goals) for r in rows}
    for seed in range(3):
        assert by[("medium", seed)] == by[("medium, coarse map, noisy GNSS", seed)]
    assert by[("medium", 0)] != by[("medium", 1)]


def test_hung_episode_fails_on_wall_clock_limit(tmp_path: Path) -> None:
    path = write_config(tmp_path, agent("hangs", delay_s=5.0) + agent("ok"), seeds=1, head="episode_timeout_s = 1")
    start = time.perf_counter()
    summary = run_sweep(path, tmp_path / "o", workers=0)
    rows = {r.agent: r for r in ResultStore(tmp_path / "o").rows()}
    assert rows["hangs"].status == "failed" and "wall-clock limit of 1 s" in rows["hangs"].error
    assert rows["ok"].status == "ok" and summary["failed"] == 1
    assert time.perf_counter() - start < 10


def test_relative_paths_resolve_against_the_experiment_files_folder(tmp_path: Path, monkeypatch) -> None:
    from hybridnav.checkpoint import save_checkpoint

    folder = tmp_path / "experiments" / "sweep"
    folder.mkdir(parents=True)
    save_checkpoint(folder / "ckpt" / "lbpm", fakes.FakeFan(), "fake-fan")
    path = write_config(folder, agent("a", checkpoint="ckpt/lbpm"))
    path.write_text(
        path.read_text().replace(
            f'plugins = ["{fakes.FAKES}"]', f'plugins = ["{os.path.relpath(fakes.FAKES, folder)}"]'
        )
    )
    monkeypatch.chdir(tmp_path)  # anywhere but the file's folder
    exp = load_experiment(path.relative_to(tmp_path))
    assert exp.agents[0].checkpoint == str(folder / "ckpt" / "lbpm")
    assert exp.plugins == (str(Path(fakes.FAKES).resolve()),)
