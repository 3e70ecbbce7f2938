"""`hybridnav reproduce`: checkpoint wiring (quick), and the whole quick pipeline (slow)."""

import json
import sqlite3
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from hybridnav.eval.closed_loop.experiment import parse_experiment
from hybridnav.reproduce.plans import PLANS, experiment_with_checkpoints


@dataclass
class DryRun:
    """What `reproduce` asked for with its steps, sweeps and report stubbed out: each step's argv, each sweep's
    store."""

    issued: list[list[str]] = field(default_factory=list)
    stores: list[Path] = field(default_factory=list)


@pytest.fixture
def dry_run(monkeypatch: pytest.MonkeyPatch) -> DryRun:
    import hybridnav.eval.closed_loop.sweep as sweep
    import hybridnav.eval.report as report
    import hybridnav.reproduce.pipeline as reproduce

    run = DryRun()
    summary = {"ran": 0, "ok": 0, "failed": 0, "skipped": 0, "total": 0, "episodes_per_min": 0, "failed_in_store": 0}
    monkeypatch.setattr(reproduce, "run_step", lambda step: run.issued.append(step.argv))
    monkeypatch.setattr(sweep, "run_sweep", lambda experiment, store, *a: run.stores.append(store) or summary)
    monkeypatch.setattr(report, "write_report", lambda store, out: out / "report.md")
    return run


@pytest.mark.parametrize("plan", sorted(PLANS))
def test_every_learned_model_points_at_its_trained_checkpoint(plan, tmp_path):
    doc = experiment_with_checkpoints(PLANS[plan].experiment, tmp_path, "rough")
    seen = set()
    assert doc["world"]["terrain"] == "rough"  # the closed loop runs on the terrain the data was recorded on
    for agent in doc["agents"]:
        local = agent["local_model"]
        local = {"name": local} if isinstance(local, str) else local
        if local["name"] in ("viking", "gnm", "lbpm"):  # untrained planners (arc-fan) have no checkpoint
            assert local["checkpoint"] == str(tmp_path / local["name"])
        else:
            assert "checkpoint" not in local
        seen.add(local["name"])
        glob = agent.get("global_model")
        if isinstance(glob, dict) and glob["name"] == "gbpm":
            assert glob["checkpoint"] == str(tmp_path / "gbpm")
            seen.add("gbpm")
    assert {"viking", "gnm", "lbpm", "gbpm"} <= seen  # the paper's four agents are all there


def test_quick_plan_experiment_validates_once_checkpoints_exist(tmp_path):
    """The experiment is checked against the registry before anything runs (checkpoints are loaded later)."""
    experiment = parse_experiment(
        experiment_with_checkpoints(PLANS["quick"].experiment, tmp_path, "rough"), tmp_path / "x.toml"
    )
    assert {a.name for a in experiment.agents} == {"ViKiNG", "GNM", "GNM (topological map)", "LBPM", "LBPM+GBPM"}


def test_train_seeds_train_each_local_model_per_seed_and_table_i_scores_them_all(tmp_path, dry_run):
    """The commands `--train-seeds 3` issues (the sub-commands themselves are tested on their own)."""
    from hybridnav.cli.main import main

    issued = dry_run.issued
    out = tmp_path / "r"
    assert main(["reproduce", "--quick", "--out", str(out), "--seed", "4", "--train-seeds", "3"]) == 0
    trained = [(a[1], a[a.index("--seed") + 1], a[a.index("--out") + 1]) for a in issued if a[0] == "train"]
    assert trained[:4] == [(m, "4", str(out / m)) for m in ("viking", "gnm", "lbpm", "gbpm")]
    assert ("gnm", "6", str(out / "gnm-seed6")) in trained and len(trained) == 4 + 2 * 3  # GBPM once
    offline = next(a for a in issued if a[:2] == ["eval", "offline"])
    models = offline[offline.index("--models") + 1 :]
    assert [m for m in models if m.startswith("gnm=")] == [
        f"gnm={out / 'gnm'}",
        f"gnm={out / 'gnm-seed5'}",
        f"gnm={out / 'gnm-seed6'}",
    ]
    assert "table1 (3 training seeds)" in json.loads((out / "reproduce.json").read_text())["stages"]
    from hybridnav.config import load_toml

    agents = load_toml(out / PLANS["quick"].experiment)["agents"]  # the file the closed loop ran
    gnm = next(a for a in agents if a["local_model"]["name"] == "gnm")
    assert gnm["local_model"]["checkpoint"] == [str(out / "gnm"), str(out / "gnm-seed5"), str(out / "gnm-seed6")]
    fused = next(a for a in agents if isinstance(a.get("global_model"), dict))
    assert fused["global_model"]["checkpoint"] == str(out / "gbpm")  # trained once


def test_extended_trains_vint_and_nomad_after_the_plan_and_adds_their_agents(tmp_path, dry_run):
    """`--extended` on a finished plan: the plan's stages keep their times, ViNT and NoMaD train into OUT/vint
    and OUT/nomad, Table I scores all five, and the closed loop gains their agents in the same store."""
    from hybridnav.cli.main import main
    from hybridnav.config import load_toml

    issued, stores = dry_run.issued, dry_run.stores
    out = tmp_path / "r"
    assert main(["reproduce", "--quick", "--out", str(out)]) == 0
    plan_stages = json.loads((out / "reproduce.json").read_text())["stages"]
    issued.clear()
    assert main(["reproduce", "--quick", "--extended", "--out", str(out)]) == 0
    trained = [a[1] for a in issued if a[0] == "train"]
    assert trained == ["viking", "gnm", "lbpm", "vint", "nomad", "gbpm"]  # the finished ones resume at once
    offline = next(a for a in issued if a[:2] == ["eval", "offline"])
    assert offline[offline.index("--out") + 1] == str(out / "table1-extended")
    assert f"nomad={out / 'nomad'}" in offline and f"vint={out / 'vint'}" in offline
    assert stores == [out / "closed-loop", out / "closed-loop"]  # one store: the new agents pair with the old
    stages = json.loads((out / "reproduce.json").read_text())["stages"]
    assert {k: stages[k]["wall_s"] for k in plan_stages} == {k: v["wall_s"] for k, v in plan_stages.items()}
    assert {"train vint", "train nomad", "table1 (extended)", "closed loop (extended)"} <= set(stages)
    assert stages["train gnm"]["runs"] == 2 and len(stages["train gnm"]["commits"]) == 1  # one checkout here
    agents = {a["name"]: a for a in load_toml(out / "reproduce-quick-extended.toml")["agents"]}
    assert agents["NoMaD+GBPM"]["local_model"]["checkpoint"] == str(out / "nomad")
    assert agents["NoMaD+GBPM"]["global_model"]["checkpoint"] == str(out / "gbpm")
    assert agents["ViNT"]["goal_image"] and "LBPM+GBPM" in agents


def test_the_ship_plan_trains_every_model_on_the_curves_worlds_with_its_own_epochs(tmp_path, dry_run):
    """`--plan ship`: the cpu plan's recipe on SHIP_WORLDS worlds, ViNT and NoMaD without --extended, the data
    recorded by the plan's workers, and the ship profile: the cpu profile's models with fewer, longer epochs."""
    from hybridnav.cli.main import main
    from hybridnav.reproduce.plans import SHIP_WORLDS
    from hybridnav.train.profiles import get_profile

    issued = dry_run.issued
    out = tmp_path / "ship"
    assert main(["reproduce", "--plan", "ship", "--out", str(out), "--workers", "2"]) == 0
    data = next(a for a in issued if a[:2] == ["data", "generate"])
    assert data[data.index("--worlds") + 1] == str(SHIP_WORLDS) and data[data.index("--workers") + 1] == "2"
    assert SHIP_WORLDS > PLANS["cpu"].worlds
    trained = [(a[1], a[a.index("--profile") + 1]) for a in issued if a[0] == "train"]
    assert trained == [(m, "ship") for m in ("viking", "gnm", "lbpm", "vint", "nomad", "gbpm")]
    assert json.loads((out / "reproduce.json").read_text())["plan"] == "ship"
    ship, cpu = get_profile("ship"), get_profile("cpu")
    assert ship.models == cpu.models and ship.data == cpu.data and ship.lr == cpu.lr
    assert all(ship.epochs_for(m) <= cpu.epochs_for(m) for m in ("viking", "gnm", "lbpm", "vint"))


@pytest.mark.slow
def test_reproduce_quick_end_to_end(tmp_path):
    out = tmp_path / "quick"
    subprocess.run(
        [sys.executable, "-m", "hybridnav.cli.main", "reproduce", "--quick", "--out", str(out)],
        check=True,
        timeout=1800,
    )
    summary = json.loads((out / "reproduce.json").read_text())
    assert Path(summary["table1"]).is_file() and Path(summary["report"]).is_file()
    assert summary["closed_loop"]["failed"] == 0
    # a second run resumes: every stage finds its work done
    subprocess.run(
        [sys.executable, "-m", "hybridnav.cli.main", "reproduce", "--quick", "--out", str(out)], check=True, timeout=600
    )
    assert json.loads((out / "reproduce.json").read_text())["closed_loop"]["ran"] == 0


@pytest.mark.slow
def test_reproduce_cpu_plan_fits_the_hour_and_its_models_learn(tmp_path):
    """The whole cpu plan (about an hour on 2 cores): stage times recorded, the budget kept, held-out
    Table I above chance with intervals, 30 episodes per agent and band. docs/reproducing.md has the
    measured figures and the targets it does not reach."""
    out = tmp_path / "cpu"
    subprocess.run(
        [sys.executable, "-m", "hybridnav.cli.main", "reproduce", "--plan", "cpu", "--out", str(out)],
        check=True,
        timeout=2 * 3600,
    )
    summary = json.loads((out / "reproduce.json").read_text())
    assert summary["total_wall_s"] <= 3600
    assert {"data", "train lbpm", "table1", "closed loop", "report"} <= set(summary["stages"])
    rows = json.loads((out / "table1" / "table1.json").read_text())["rows"]
    est, low, high = rows["lbpm"]["far_close"]
    assert low > 75.0 and low <= est <= high
    with sqlite3.connect(out / "closed-loop" / "results.sqlite") as db:
        cells = [n for (n,) in db.execute("select count(*) from episodes group by agent, scenario")]
    assert cells and min(cells) >= 30
