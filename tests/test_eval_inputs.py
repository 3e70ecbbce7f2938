"""Provenance checks before a sweep runs: checkpoints that exist and hold the declared model, finite numbers,
a resume guard that follows content rather than paths, and an exit status that reports failed episodes."""

from __future__ import annotations

import hashlib
import shutil
from pathlib import Path

import fake_components as fakes
import pytest
import torch
from test_eval_harness import agent, write_config

from hybridnav.checkpoint import save_checkpoint
from hybridnav.cli.main import main
from hybridnav.errors import HybridnavError
from hybridnav.eval.closed_loop.experiment import load_experiment
from hybridnav.eval.closed_loop.store import ResultStore
from hybridnav.eval.closed_loop.sweep import run_sweep


def fan_checkpoint(path: Path, seed: int = 0) -> Path:
    torch.manual_seed(seed)
    save_checkpoint(path, fakes.FakeFan(), "fake-fan", trainer={"epoch": 3})
    return path


def one_line_error(path: Path) -> str:
    with pytest.raises(HybridnavError) as err:
        load_experiment(path)
    text = str(err.value)
    assert "\n" not in text and str(path) in text
    return text


def test_missing_checkpoint_names_file_key_and_fix_before_anything_runs(tmp_path: Path, capsys) -> None:
    fan_checkpoint(tmp_path / "runs" / "fan")
    path = write_config(tmp_path, agent("a", checkpoint="runs/fan") + agent("b") + agent("c", checkpoint="runs/nope"))
    text = one_line_error(path)
    assert "agents[2].local_model.checkpoint" in text and str(tmp_path / "runs" / "nope") in text
    assert "hybridnav train fake-fan" in text and "experiment file's folder" in text
    assert main(["eval", "validate", str(path)]) == 2
    assert main(["eval", "run", str(path), "--out", str(tmp_path / "o"), "--workers", "0"]) == 2
    assert "agents[2].local_model.checkpoint" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()  # refused before the store was made


def test_validate_lists_each_checkpoint_with_hash_and_epoch(tmp_path: Path, capsys) -> None:
    fan_checkpoint(tmp_path / "fan")
    path = write_config(tmp_path, agent("a", checkpoint="fan") + agent("b"), seeds=3)
    assert main(["eval", "validate", str(path)]) == 0
    out = capsys.readouterr().out
    assert "2 agents × 1 scenarios × 3 seeds = 6 episodes" in out
    assert f"a local_model.checkpoint: {tmp_path / 'fan'} (sha256 " in out and "epoch 3)" in out


def test_checkpoint_of_another_model_is_refused(tmp_path: Path) -> None:
    from hybridnav.baselines.gnm import GNM

    save_checkpoint(tmp_path / "gnm", GNM(context_size=2, width_mult=0.25), "gnm")
    path = write_config(tmp_path, agent("a"))
    path.write_text(path.read_text().replace('{ name = "fake-fan" }', '{ name = "viking", checkpoint = "gnm" }'))
    text = one_line_error(path)
    assert "agents[0].local_model.checkpoint" in text and "holds a 'gnm' local_model, not 'viking'" in text
    assert 'declare name = "gnm"' in text


@pytest.mark.parametrize(
    "table, message",
    [
        ('{ name = "gbpm", checkpoint = "missing" }', "does not exist"),
        ('{ name = "gbpm", checkpoint = "fan" }', "holds a 'fake-fan' local_model, not 'gbpm'"),
        ('{ name = "gbpm", checkpoint = "" }', "key 'checkpoint' is empty"),
        ('"gbpm"', "key 'checkpoint' is empty"),
    ],
)
def test_global_model_checkpoint_is_checked_too(tmp_path: Path, table: str, message: str) -> None:
    fan_checkpoint(tmp_path / "fan")
    path = write_config(tmp_path, agent("a"))
    path.write_text(
        path.read_text().replace('tracker = "fake-pursuit"', f'tracker = "fake-pursuit"\nglobal_model = {table}')
    )
    text = one_line_error(path)
    assert "agents[0].global_model" in text and message in text


@pytest.mark.parametrize(
    "old, new, key",
    [
        ("time_limit_s = 12", "time_limit_s = inf", "scenarios[0].time_limit_s"),
        ('selector = "fake-toward-goal"', 'selector = { name = "fake-toward-goal", k = nan }', "agents[0].selector.k"),
        ("size_m = 40", "size_m = -inf", "world.size_m"),
        ("seeds = 2", "seeds = 2\nepisode_timeout_s = nan", "experiment.episode_timeout_s"),
    ],
)
def test_non_finite_numbers_are_refused(tmp_path: Path, old: str, new: str, key: str) -> None:
    path = write_config(tmp_path, agent("a"))
    path.write_text(path.read_text().replace(old, new))
    text = one_line_error(path)
    assert f"key '{key}'" in text and "finite" in text


def test_moved_checkpoint_resumes_and_retrained_one_is_refused(tmp_path: Path) -> None:
    fan_checkpoint(tmp_path / "old")
    path = write_config(tmp_path, agent("a", checkpoint="old"), seeds=2)
    first = run_sweep(path, tmp_path / "o", workers=0)
    assert first["ran"] == 2 and first["failed_in_store"] == 0
    shutil.move(tmp_path / "old", tmp_path / "new")  # same weights, another place
    path.write_text(path.read_text().replace('"old"', '"new"'))
    again = run_sweep(path, tmp_path / "o", workers=0)
    assert again["ran"] == 0 and again["skipped"] == 2
    fan_checkpoint(tmp_path / "new", seed=1)  # retrained in place: other weights
    with pytest.raises(HybridnavError, match="another configuration.*weights changed"):
        run_sweep(path, tmp_path / "o", workers=0)
    row = ResultStore(tmp_path / "o").rows()[0]
    prov = row.agent_config["provenance"]["local_model.checkpoint"]
    assert prov["epoch"] == 3 and prov["name"] == "fake-fan" and len(prov["weights_sha256"]) == 64


def test_store_written_before_content_hashing_still_resumes(tmp_path: Path) -> None:
    fan_checkpoint(tmp_path / "fan")
    path = write_config(tmp_path, agent("a", checkpoint="fan"), seeds=1)
    run_sweep(path, tmp_path / "o", workers=0)
    with ResultStore(tmp_path / "o") as store:  # rewrite the row's hash the way older versions computed it
        task = load_experiment(path).tasks()[0]
        store.db.execute("UPDATE episodes SET config_hash = ?", (task.config_hash(by_content=False),))
        store.db.commit()
    assert run_sweep(path, tmp_path / "o", workers=0)["skipped"] == 1


def test_eval_run_exits_non_zero_while_the_store_holds_failed_episodes(tmp_path: Path, capsys) -> None:
    path = write_config(tmp_path, agent("raises", crash="raise"), seeds=2)
    cmd = ["eval", "run", str(path), "--out", str(tmp_path / "o"), "--workers", "0"]
    assert main(cmd) == 1
    assert "2 of 2 episodes in the store failed (2 in this run)" in capsys.readouterr().out
    assert main(cmd) == 1  # a rerun runs nothing, and still says so
    assert "2 of 2 episodes in the store failed (0 in this run)" in capsys.readouterr().out
    ok = write_config(tmp_path, agent("fine"), seeds=1)
    assert main(["eval", "run", str(ok), "--out", str(tmp_path / "ok"), "--workers", "0"]) == 0


def test_reproduce_experiment_is_checked_once_its_checkpoints_are_trained(tmp_path: Path) -> None:
    from hybridnav.eval.closed_loop.experiment import parse_experiment
    from hybridnav.reproduce.plans import PLANS, experiment_with_checkpoints

    doc = experiment_with_checkpoints(PLANS["quick"].experiment, tmp_path, "rough")
    experiment = parse_experiment(doc, tmp_path / "x.toml")  # before training: parses, reads no checkpoint
    with pytest.raises(HybridnavError, match=r"agents\[0\]\.local_model\.checkpoint: .* does not exist"):
        experiment.check_inputs()


def test_report_names_the_checkpoint_behind_each_learned_agent(tmp_path: Path) -> None:
    from hybridnav.checkpoint import read_config
    from hybridnav.eval.report import write_report

    fan_checkpoint(tmp_path / "fan")
    path = write_config(tmp_path, agent("trained", checkpoint="fan") + agent("untrained"), seeds=1)
    run_sweep(path, tmp_path / "o", workers=0)
    text = write_report(tmp_path / "o", tmp_path / "rep").read_text()
    assert "[Checkpoint provenance](#checkpoint-provenance)" in text and "### Checkpoint provenance" in text
    sha = read_config(tmp_path / "fan")["weights_sha256"]
    assert (
        f"| trained | local_model.checkpoint | fake-fan | {tmp_path / 'fan' / 'final'} | epoch 3 | {sha[:12]} | "
        "context_size=2, horizon=5 | torch |"
    ) in text  # the fake fan cannot export: "auto" ran torch
    assert "| untrained | local_model.checkpoint | fake-fan | none (random init) | – | – | – | torch |" in text


def test_other_files_a_component_names_are_checked_and_hashed(tmp_path: Path) -> None:
    path = write_config(tmp_path, agent("a"))
    path.write_text(path.read_text().replace('{ name = "fake-fan" }', '{ name = "lbpm", trunk_weights = "trunk.pt" }'))
    text = one_line_error(path)
    assert "agents[0].local_model.trunk_weights" in text and str(tmp_path / "trunk.pt") in text
    (tmp_path / "trunk.pt").write_bytes(b"weights")
    inputs = load_experiment(path).check_inputs()["a"]
    assert inputs["local_model.trunk_weights"]["sha256"] == hashlib.sha256(b"weights").hexdigest()


def test_a_checkpoint_pool_spreads_the_episodes_over_training_seeds(tmp_path: Path, capsys) -> None:
    """`checkpoint = [A, B]`: seed index j runs checkpoint j % 2, and the report names both with their counts."""
    from hybridnav.eval.report import write_report

    for s in range(2):
        fan_checkpoint(tmp_path / f"fan{s}", seed=s)
    path = write_config(
        tmp_path, agent("pooled", checkpoint=["fan0", "fan1"]) + agent("single", checkpoint="fan0"), seeds=4
    )
    assert main(["eval", "validate", str(path)]) == 0
    listed = capsys.readouterr().out
    assert f"pooled @ {tmp_path / 'fan1'} local_model.checkpoint: {tmp_path / 'fan1'}" in listed
    run_sweep(path, tmp_path / "o", workers=0)
    store = ResultStore(tmp_path / "o" / "results.sqlite")
    ran = {r.seed: r.agent_config["local_model"]["checkpoint"] for r in store.rows() if r.agent == "pooled"}
    assert ran == {
        0: str(tmp_path / "fan0"),
        1: str(tmp_path / "fan1"),
        2: str(tmp_path / "fan0"),
        3: str(tmp_path / "fan1"),
    }
    text = write_report(tmp_path / "o", tmp_path / "rep").read_text()
    assert text.count("| pooled | local_model.checkpoint (2 episodes) | fake-fan |") == 2
    assert "| single | local_model.checkpoint | fake-fan |" in text
    assert "in every seed (" in text  # the paired table splits pooled vs single by training seed
    # a rerun finds every episode stored: each one's config names its own checkpoint
    assert run_sweep(path, tmp_path / "o", workers=0)["ran"] == 0


@pytest.mark.parametrize("pool", ['["fan0"]', '["fan0", "fan0"]', '["fan0", 3]'])
def test_a_checkpoint_pool_needs_two_distinct_directories(tmp_path: Path, pool: str) -> None:
    fan_checkpoint(tmp_path / "fan0")
    path = write_config(tmp_path, agent("a"))
    path.write_text(path.read_text().replace('{ name = "fake-fan" }', f'{{ name = "fake-fan", checkpoint = {pool} }}'))
    assert "two or more distinct directories" in one_line_error(path)
