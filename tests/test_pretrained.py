"""Shipped weights: the export from a cpu-plan run, `pretrained:<model>` references, staleness warnings, the
`--plan pretrained` wiring, and the shipped set itself (hashes, loading, far/close on the check set)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import torch

import hybridnav.pretrained as pretrained
from hybridnav.checkpoint import WEIGHTS, load_model, save_checkpoint
from hybridnav.errors import HybridnavError
from hybridnav.io import file_sha256
from hybridnav.models.gbpm import GBPM
from hybridnav.registry import create
from hybridnav.source_identity import trained_with, world_generator
from hybridnav.train.profiles import PROFILES

LOCAL = ("lbpm", "gnm", "viking")


def _trainer(epoch: int, epochs: int, val: float) -> dict:
    history = [{"epoch": e, "val_far_close": val - 0.01 * (e != epoch), "val_le3": 0.3} for e in range(1, epochs + 1)]
    selection = {"metric": "val_far_close", "value": val, "epoch": epoch, "higher_is_better": True}
    return {"epoch": epoch, "epochs": epochs, "seed": 0, "history": history, "selection": selection, "settings": []}


def _gbpm_trainer(spread: float) -> dict:
    history = [{"epoch": 1, "val_auroc": 0.7, "val_spread": spread}]
    selection = {"metric": "val_auroc", "value": 0.7, "epoch": 1, "higher_is_better": True}
    return {"epoch": 1, "epochs": 1, "seed": 0, "history": history, "selection": selection, "settings": []}


@pytest.fixture(scope="module")
def fake_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished cpu-plan run folder with tiny models: what `pretrained export` reads."""
    run = tmp_path_factory.mktemp("run")
    tiny = PROFILES["tiny"]
    torch.manual_seed(0)
    for name in LOCAL:
        model = create("local_model", name, **tiny.model_kwargs(name))
        ident = trained_with(model, world_generator())
        save_checkpoint(run / name, model, name, trainer=_trainer(2, 3, 0.8), chosen=True, trained_with=ident)
    gbpm = GBPM(**tiny.model_kwargs("gbpm"))
    save_checkpoint(run / "gbpm", gbpm, "gbpm", "network", trainer=_gbpm_trainer(0.08), chosen=True)
    (run / "gbpm" / "map_worlds.json").write_text(json.dumps({"train": [0, 12, 13], "val": [1]}))
    log = {"plan": "cpu", "terrain": "rough", "stages": {"train lbpm": {"commits": ["abc123", "def456"]}}}
    (run / "reproduce.json").write_text(json.dumps(log))
    (run / "data").mkdir()
    recipe = {"seed": 0, "steps": 300, "world": "mujoco-outdoor", "world_generator": world_generator()}
    (run / "data" / "manifest.json").write_text(json.dumps(recipe))
    split = {"train": ["world000000_traj000"], "val": ["world000001_traj000"], "test": ["world000002_traj001"]}
    (run / "data" / "split.json").write_text(json.dumps(split))
    rows = {n: {"registry_name": n, "far_close": [80.0, 78.0, 82.0], "le3": [40.0, 38.0, 42.0]} for n in LOCAL}
    (run / "table1").mkdir()
    (run / "table1" / "table1.json").write_text(json.dumps({"rows": rows}))
    return run


@pytest.fixture(scope="module")
def shipped(fake_run: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    from hybridnav.train.export import export

    dest = tmp_path_factory.mktemp("shipped")
    export(fake_run, dest, fp16=True)
    return dest


def test_export_writes_each_checkpoint_with_where_it_came_from(fake_run: Path, shipped: Path):
    doc = json.loads((shipped / "manifest.json").read_text())
    assert sorted(doc["checkpoints"]) == ["gbpm", "gnm", "lbpm", "viking"]
    assert "reproduce --plan cpu" in doc["retrain"]
    lbpm = doc["checkpoints"]["lbpm"]
    assert lbpm["reference"] == "pretrained:lbpm" and lbpm["sha256"] == file_sha256(shipped / "lbpm" / WEIGHTS)
    assert lbpm["source"]["epoch"] == 2 and lbpm["source"]["epochs"] == 3 and lbpm["source"]["commit"] == "abc123"
    assert lbpm["source"]["selection"]["metric"] == "val_far_close"
    assert lbpm["source"]["run"] == fake_run.name and lbpm["source"]["checkpoint"] == "lbpm/final"  # no machine's path
    assert (shipped / "lbpm" / WEIGHTS).stat().st_mode == (shipped / "lbpm" / "config.json").stat().st_mode
    assert lbpm["figures"]["validation"]["val_far_close"] == pytest.approx(0.8)
    assert lbpm["figures"]["table1"]["far_close"] == [80.0, 78.0, 82.0]
    assert lbpm["data"]["world_seeds"] == {"train": [0], "val": [1], "test": [2]}
    assert lbpm["data"]["recipe"]["world_generator"] == world_generator()
    assert lbpm["trained_with"]["world_generator"] == world_generator()
    assert doc["checkpoints"]["gbpm"]["figures"]["table1"] is None  # Table I scores local models only
    shipped_trainer = json.loads((shipped / "gbpm" / "trainer.json").read_text())
    assert shipped_trainer["history"] == [{"epoch": 1, "val_auroc": 0.7, "val_spread": 0.08}]  # the kept epoch only
    # GBPM's own worlds: route-only worlds trained it, and the split's test worlds never reached it
    assert doc["checkpoints"]["gbpm"]["data"]["world_seeds"] == {"train": [0, 12, 13], "val": [1], "test": []}
    assert not (shipped / "lbpm" / "optimizer.pt").exists()  # the optimiser state stays behind


def test_export_refuses_a_near_constant_gbpm_before_writing_anything(fake_run: Path, tmp_path: Path):
    from hybridnav.train.export import export

    run = tmp_path / "run"
    shutil.copytree(fake_run, run)
    gbpm = GBPM(**PROFILES["tiny"].model_kwargs("gbpm"))
    save_checkpoint(run / "gbpm", gbpm, "gbpm", "network", trainer=_gbpm_trainer(0.019), chosen=True)
    dest = tmp_path / "shipped"
    with pytest.raises(HybridnavError, match=r"refuses it: .*gbpm: GBPM's kept epoch has val_spread 0.019, below 0.03"):
        export(run, dest, fp16=True)
    assert not dest.exists()


def test_export_only_replaces_the_named_models_and_keeps_the_rest(fake_run: Path, tmp_path: Path):
    from hybridnav.train.export import export

    dest = tmp_path / "shipped"
    before = export(fake_run, dest, fp16=True)["checkpoints"]
    run = tmp_path / "run"
    shutil.copytree(fake_run, run)
    torch.manual_seed(1)
    gbpm = GBPM(**PROFILES["tiny"].model_kwargs("gbpm"))
    save_checkpoint(run / "gbpm", gbpm, "gbpm", "network", trainer=_gbpm_trainer(0.09), chosen=True)
    (run / "lbpm").rename(run / "lbpm-gone")  # a model not named is not read at all
    after = export(run, dest, fp16=True, only=("gbpm",))["checkpoints"]
    assert after["gbpm"]["sha256"] != before["gbpm"]["sha256"]
    assert {m: after[m] for m in LOCAL} == {m: before[m] for m in LOCAL}
    assert file_sha256(dest / "lbpm" / WEIGHTS) == before["lbpm"]["sha256"]
    with pytest.raises(HybridnavError, match="--only gbmp: not a shipped model"):
        export(run, dest, fp16=True, only=("gbmp",))


def test_fp16_storage_halves_the_weights_and_changes_outputs_by_rounding_only(fake_run: Path, shipped: Path):
    from hybridnav.train.export import export

    full = shipped.parent / "shipped-fp32"
    export(fake_run, full, fp16=False)
    small, big = (root / "gnm" / WEIGHTS for root in (shipped, full))
    assert small.stat().st_size < 0.6 * big.stat().st_size
    a, b = load_model(shipped / "gnm"), load_model(full / "gnm")
    for (name, pa), pb in zip(a.state_dict().items(), b.state_dict().values(), strict=True):
        assert pa.dtype == pb.dtype == torch.float32 or not pa.is_floating_point(), name  # loaded back as fp32
        assert torch.allclose(pa, pb, rtol=1e-3, atol=1e-4), name


def test_a_pretrained_reference_resolves_and_an_unknown_one_is_one_line(shipped: Path, monkeypatch):
    from hybridnav.checkpoint import resolve

    monkeypatch.setattr(pretrained, "ROOT", shipped)
    assert resolve("pretrained:gnm") == shipped / "gnm"
    with pytest.raises(HybridnavError) as err:
        resolve("pretrained:gmn")
    assert "\n" not in str(err.value) and "pretrained:gnm" in str(err.value)


def test_an_experiment_names_a_shipped_checkpoint_and_its_provenance_says_so(shipped: Path, monkeypatch, tmp_path):
    from hybridnav.eval.closed_loop.experiment import parse_experiment

    monkeypatch.setattr(pretrained, "ROOT", shipped)
    doc = {
        "experiment": {"name": "t", "seeds": 1},
        "world": {"name": "mujoco-outdoor", "size_m": 40},
        "agents": [
            {
                "name": "GNM",
                "local_model": {"name": "gnm", "checkpoint": "pretrained:gnm"},
                "goal_image": True,
                "selector": "heuristic",
                "tracker": "pd",
            }
        ],
        "scenarios": [{"name": "easy", "difficulty": "easy"}],
    }
    experiment = parse_experiment(doc, tmp_path / "deep" / "x.toml")  # not taken relative to the file's folder
    agent = experiment.agents[0]
    assert agent.checkpoint == "pretrained:gnm"
    prov = experiment.check_inputs()[agent.name]["local_model.checkpoint"]
    assert prov["path"] == "pretrained:gnm" and prov["weights_sha256"] == file_sha256(shipped / "gnm" / WEIGHTS)
    from hybridnav.eval.provenance import CheckpointProvenance

    assert CheckpointProvenance(**prov).location() == f"pretrained:gnm ({shipped / 'gnm'})"  # the report's cell


def _stale_copy(fake_run: Path, tmp_path: Path, **changed: object) -> Path:
    model = load_model(fake_run / "gnm")
    ident = {**trained_with(model, world_generator()), **changed}
    save_checkpoint(tmp_path / "gnm", model, "gnm", trained_with=ident)
    return tmp_path / "gnm"


def test_loading_warns_once_when_the_model_code_changed(fake_run: Path, tmp_path: Path, capsys):
    folder = _stale_copy(fake_run, tmp_path, model_code={"hybridnav.baselines.gnm": "0" * 16})
    capsys.readouterr()
    load_model(folder)
    load_model(folder)
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("warning:") and "the model code changed" in err[0]
    assert "hybridnav.baselines.gnm" in err[0] and "retrain with `hybridnav train gnm" in err[0]


def test_loading_warns_when_the_world_generator_changed(fake_run: Path, tmp_path: Path, capsys):
    folder = _stale_copy(fake_run, tmp_path, world_generator="0" * 16)
    capsys.readouterr()
    load_model(folder)
    err = capsys.readouterr().err
    assert "the world generator changed" in err and "0" * 16 in err and "code changed" not in err


def test_loading_is_quiet_when_nothing_changed(fake_run: Path, tmp_path: Path, capsys):
    folder = _stale_copy(fake_run, tmp_path)
    capsys.readouterr()
    load_model(folder)
    assert capsys.readouterr().err == ""


def test_a_shipped_checkpoint_names_the_command_that_retrains_the_set(fake_run: Path, shipped: Path, capsys):
    from hybridnav.train.export import SHIPPING_PLANS

    config = json.loads((shipped / "viking" / "config.json").read_text())
    assert config["retrain"] == SHIPPING_PLANS["cpu"]  # the fake run is a cpu-plan run
    config["trained_with"]["world_generator"] = "f" * 16
    stale = shipped.parent / "stale-viking"
    stale.mkdir()
    for f in (shipped / "viking").iterdir():
        (stale / f.name).write_bytes(f.read_bytes())
    (stale / "config.json").write_text(json.dumps(config))
    capsys.readouterr()
    load_model(stale)
    assert f"retrain with `{SHIPPING_PLANS['cpu']}`" in capsys.readouterr().err


def test_the_pretrained_plan_scores_shipped_weights_on_unseen_worlds(shipped: Path, monkeypatch, tmp_path):
    """The commands `--plan pretrained` issues: no training, fresh data seeds, every recording scored, and a
    closed loop whose learned agents all run `pretrained:<model>` (the sub-commands are tested on their own)."""
    import hybridnav.eval.closed_loop.sweep as sweep
    import hybridnav.eval.report as report
    import hybridnav.reproduce.pipeline as reproduce
    from hybridnav.cli.main import main
    from hybridnav.config import load_toml

    monkeypatch.setattr(pretrained, "ROOT", shipped)
    issued: list[list[str]] = []
    monkeypatch.setattr(reproduce, "run_step", lambda step: issued.append(step.argv))
    summary = {"ran": 0, "ok": 0, "failed": 0, "skipped": 0, "total": 0, "episodes_per_min": 0, "failed_in_store": 0}
    monkeypatch.setattr(sweep, "run_sweep", lambda *a: summary)
    monkeypatch.setattr(report, "write_report", lambda store, out: out / "report.md")
    out = tmp_path / "p"
    assert main(["reproduce", "--plan", "pretrained", "--out", str(out)]) == 0
    assert not [a for a in issued if a[0] == "train"]
    generate = next(a for a in issued if a[:2] == ["data", "generate"])
    assert generate[generate.index("--seed") + 1] == "1"  # world seeds 1000+, none the fake set trained on
    offline = next(a for a in issued if a[:2] == ["eval", "offline"])
    assert "--every-recording" in offline
    assert offline[offline.index("--models") + 1 :] == [f"{m}=pretrained:{m}" for m in ("viking", "gnm", "lbpm")]
    doc = load_toml(out / "reproduce-pretrained.toml")
    assert doc["experiment"]["seeds"] == 12 and doc["world"]["world_seed"] == 910000
    learned = [a for a in doc["agents"] if isinstance(a["local_model"], dict) and "checkpoint" in a["local_model"]]
    assert learned and all(a["local_model"]["checkpoint"].startswith("pretrained:") for a in learned)
    assert "arc-fan+GBPM" not in {a["name"] for a in doc["agents"]}


def test_the_pretrained_plan_refuses_worlds_the_shipped_models_saw(shipped: Path, monkeypatch, tmp_path, capsys):
    from hybridnav.cli.main import main

    monkeypatch.setattr(pretrained, "ROOT", shipped)
    assert main(["reproduce", "--plan", "pretrained", "--seed", "-1", "--out", str(tmp_path / "p")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "pick another --seed" in err


# ------------------------------------------------------------------------------------------ the shipped set
def test_every_shipped_checkpoint_matches_the_manifest_and_loads():
    from hybridnav.eval.offline.shipped_check import verify_shipped

    doc = pretrained.manifest()
    assert {"lbpm", "gnm", "viking", "gbpm"} <= set(doc["checkpoints"])  # at least the paper's four
    assert sum(e["bytes"] for e in doc["checkpoints"].values()) <= 30e6
    for name, entry in doc["checkpoints"].items():
        config = json.loads((pretrained.ROOT / name / "config.json").read_text())
        assert config["weights_sha256"] == entry["sha256"] == file_sha256(pretrained.ROOT / name / WEIGHTS)
        assert entry["source"]["plan"] == "cpu" and entry["source"]["epoch"] and entry["source"]["commit"]
        assert entry["trained_with"]["model_code"] and entry["data"]["recipe"]["world_generator"]
        assert not any(Path(entry["source"][k]).is_absolute() for k in ("run", "checkpoint")), entry["source"]
    assert len(verify_shipped()) == len(doc["checkpoints"])


def test_the_classical_vs_learned_experiment_runs_on_the_shipped_weights_as_it_is(capsys):
    from hybridnav.cli.main import main

    config = Path(__file__).resolve().parents[1] / "eval" / "configs" / "classical-vs-learned.toml"
    assert main(["eval", "validate", str(config)]) == 0, capsys.readouterr().err


def test_far_close_on_the_check_set_stays_within_the_recorded_interval(tmp_path: Path):
    """Regenerates the export's check set (world seeds no training used) and scores every shipped local model."""
    from hybridnav.eval.offline.shipped_check import check_figures, generate_check_set, local_models, shipped_terrain

    doc = pretrained.manifest()
    data = generate_check_set(tmp_path / "data", shipped_terrain(doc))
    now = check_figures(data, local_models(doc), tmp_path / "table1")
    for model, (value, _, _) in now.items():
        _, low, high = doc["check"]["far_close"][model]
        assert low <= value <= high, (model, value, low, high)
