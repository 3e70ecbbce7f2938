"""Table I: metric functions on hand-made predictions, pair construction, and the CLI end to end."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from hybridnav import registry
from hybridnav.checkpoint import save_checkpoint
from hybridnav.cli.main import main
from hybridnav.data.recon import write_recon
from hybridnav.data.samples import SampleIndex
from hybridnav.data.synthetic import drive, synthetic_record
from hybridnav.errors import HybridnavError
from hybridnav.eval.offline.temporal_distance import (
    FarClosePairs,
    cluster_share,
    far_close_correct,
    parse_models,
    run_offline,
    within,
)
from hybridnav.interfaces import LearnedLocalModel, LocalPlanner
from hybridnav.train.local_data import CONTEXT_SIZE, LocalTrainingData, read_trajectories, split_trajectories
from hybridnav.types import Candidates


@registry.register("local_model", "label-oracle-test")
class LabelOracle(nn.Module, LearnedLocalModel):
    """Predicts sign·label: +1 is a perfect model, −1 the worst one; both have exactly known scores."""

    context_size = CONTEXT_SIZE

    def __init__(self, sign: float = 1.0) -> None:
        super().__init__()
        self.sign = sign
        self.dummy = nn.Parameter(torch.zeros(1))

    def predict_distance(self, batch):
        return self.sign * batch["distance"] + 0 * self.dummy

    def loss(self, batch):
        raise NotImplementedError("scored only")

    def propose(self, decision, num_candidates):
        """Straight ahead, 0.25 m a frame (the synthetic drives' 1 m/s), whatever the goal."""
        x = 0.25 * np.arange(1, 6, dtype=np.float64)
        path = np.stack([x, np.zeros(5), np.ones(5), np.zeros(5)], axis=1)[None]
        return Candidates(waypoints=path, distance=np.zeros(1), gnss_offset=np.full((1, 2), np.nan))

    def config(self):
        return {"sign": self.sign}


@registry.register("local_model", "weightless-planner-test")
class WeightlessPlanner(nn.Module, LocalPlanner):
    """A torch module that plans but has no training interface, saved as if it were a checkpoint."""

    def __init__(self) -> None:
        super().__init__()
        self.dummy = nn.Parameter(torch.zeros(1))

    def propose(self, decision, num_candidates):
        raise NotImplementedError

    def config(self):
        return {}


def _records(n: int = 4, frames: int = 44, real_recon: bool = False):
    for i in range(n):
        pos, yaw = drive(frames, 1.0, 0.1 * (i - 1.5), start=(5.0 * i, 0.0, 0.3 * i))
        if real_recon:  # what users have: 640×480 JPEGs, no camera, depth or georeference in the file
            rec = synthetic_record(pos, yaw, width=640, height=480, with_depth=False, seed=i)
            rec.camera = rec.georef = None
        else:
            rec = synthetic_record(pos, yaw, width=128, height=96, with_depth=False, seed=i)
        yield f"jackal_2019-08-02-16-23-{i:02d}_0_r00", rec


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("recon")
    for name, rec in _records():
        write_recon(out / f"{name}.hdf5", rec)
    return out


def test_far_close_on_hand_made_predictions():
    far = np.array([12.0, 5.0, 9.0, 20.0])
    close = np.array([3.0, 6.0, 9.0, 0.0])
    assert far_close_correct(far, close).tolist() == [1.0, 0.0, 0.0, 1.0]  # the tie counts as wrong


def test_distance_accuracy_thresholds():
    pred = np.array([0.0, 2.5, 7.0, 10.0])
    label = np.array([1.0, 5.0, 4.0, 10.0])  # errors 1, 2.5, 3, 0
    assert within(pred, label, 3).mean() == 1.0
    assert within(pred, label, 2).mean() == 0.5
    assert within(pred, label, 1).mean() == 0.5


def test_cluster_bootstrap_resamples_recordings():
    hits = np.array([1, 1, 1, 1, 0, 0, 1, 0], dtype=float)
    groups = np.array(["a", "a", "a", "a", "b", "b", "c", "c"])
    est, lo, hi = cluster_share(hits, groups)
    assert est == pytest.approx(62.5) and lo <= est <= hi and hi - lo > 10
    assert cluster_share(hits, np.zeros(8)) == (62.5, 62.5, 62.5)  # one recording: no spread to resample


def test_pairs_share_anchors_and_respect_the_thresholds(data_dir):
    test = split_trajectories(data_dir, read_trajectories(data_dir)).test
    pairs = FarClosePairs.build(test, seed=3)
    close, far = pairs.close, pairs.far
    assert np.array_equal(close.traj_index[pairs.close_rows], far.traj_index[pairs.far_rows])
    assert np.array_equal(close.time[pairs.close_rows], far.time[pairs.far_rows])
    assert close.distance[pairs.close_rows].max() <= 10 and not close.negative.any()
    far_d = far.distance[pairs.far_rows]
    assert np.all((far_d > 10) | far.negative[pairs.far_rows]) and far_d.max() <= 20
    again = FarClosePairs.build(test, seed=3)
    assert np.array_equal(again.close.goal_time, close.goal_time)  # deterministic


def _oracle_checkpoint(path: Path, sign: float) -> Path:
    save_checkpoint(path, LabelOracle(sign), "label-oracle-test")
    return path


def test_known_models_give_known_figures(data_dir, tmp_path):
    models = {"perfect": _oracle_checkpoint(tmp_path / "p", 1.0), "inverted": _oracle_checkpoint(tmp_path / "n", -1.0)}
    rows = run_offline(data_dir, models, tmp_path / "table", device="cpu")
    assert rows["perfect"]["far_close"] == (100.0, 100.0, 100.0)
    assert all(rows["perfect"][c][0] == 100.0 for c in ("le3", "le2", "le1"))
    assert rows["inverted"]["far_close"][0] == 0.0
    test = split_trajectories(data_dir, read_trajectories(data_dir)).test
    index = SampleIndex(test, context_size=CONTEXT_SIZE, max_distance=20, horizon=5, seed=1)
    labels = index.distance[~index.negative]
    assert rows["inverted"]["n_samples"] == len(labels)
    for k in (3, 2, 1):  # |−d − d| = 2d ≤ k
        assert rows["inverted"][f"le{k}"][0] == pytest.approx(100.0 * np.mean(2 * labels <= k))


def test_actions_are_scored_against_the_recorded_future_beside_the_references(data_dir, tmp_path):
    """The drives turn at constant rates, so holding the last step's curvature predicts them exactly; a model
    that goes straight ahead at the right speed ties the straight reference and is flagged as not beating it."""
    out = tmp_path / "table"
    rows = run_offline(data_dir, {"straight": _oracle_checkpoint(tmp_path / "p", 1.0)}, out, device="cpu")
    refs = json.loads((out / "table1.json").read_text())["action_references"]
    curvature, straight = refs["constant curvature of the last step"], refs["straight ahead at the current speed"]
    assert curvature["ade"] < 1e-3 and curvature["cos"] > 0.999 and straight["ade"] > 0.005
    assert np.isnan(curvature["sideways_r"])  # one test recording, one turn rate: no sideways variation to match
    mine = rows["straight"]["actions"]
    assert mine["candidates"] == 1 and "best_of_k" not in mine
    assert mine["single"]["ade"] == pytest.approx(straight["ade"], abs=1e-6)
    md = (out / "table1.md").read_text()
    assert "| straight | 1 |" in md and "**does not beat a reference**" in md
    assert list(csv.reader((out / "actions.csv").open()))[0][:3] == ["model", "candidates", "ADE (m)"]


def test_train_then_table_i_from_the_command_line(data_dir, tmp_path, capsys):
    runs = tmp_path / "runs"
    assert (
        main(
            [
                "train",
                "gnm",
                "--profile",
                "tiny",
                "--data",
                str(data_dir),
                "--out",
                str(runs / "gnm"),
                "--device",
                "cpu",
            ]
        )
        == 0
    )
    first = json.loads((runs / "gnm" / "latest.json").read_text())
    assert first["epoch"] == 2
    assert main(["train", "gnm", "--profile", "tiny", "--data", str(data_dir), "--out", str(runs / "gnm")]) == 0
    assert "resuming gnm" in capsys.readouterr().out  # rerun resumes (here: nothing left to do)
    oracle = _oracle_checkpoint(tmp_path / "oracle", 1.0)
    out = tmp_path / "table"
    assert (
        main(
            [
                "eval",
                "offline",
                "--data",
                str(data_dir),
                "--models",
                f"GNM={runs / 'gnm'}",
                f"ours={oracle}",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    md = (out / "table1.md").read_text()
    assert "| GNM |" in md and "95.00 / 71.43 / 58.22 / 38.87" in md and "| ours |" in md
    rows = list(csv.DictReader((out / "table1.csv").open()))
    assert [r["model"] for r in rows] == ["GNM", "ours"]  # paper rows first
    gnm = rows[0]
    assert float(gnm["far_close_low"]) <= float(gnm["far_close"]) <= float(gnm["far_close_high"])
    assert gnm["paper_le1"] == "38.87" and rows[1]["paper_le1"] == ""


def test_real_recon_layout_is_resized_and_uses_the_published_camera(tmp_path):
    for name, rec in _records(n=2, frames=20, real_recon=True):
        write_recon(tmp_path / f"{name}.hdf5", rec)
    trajectories = read_trajectories(tmp_path)
    assert trajectories[0].images.shape[1:] == (96, 128, 3)
    assert trajectories[0].camera.fx == pytest.approx(272.547 * 128 / 640)


def test_bad_arguments_are_one_line_errors(data_dir, tmp_path, capsys):
    assert main(["train", "nosuch", "--data", str(data_dir), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "gnm" in err and "viking" in err and "gbpm" in err
    assert (
        main(
            [
                "eval",
                "offline",
                "--data",
                str(data_dir),
                "--models",
                f"x={tmp_path / 'none'}",
                "--out",
                str(tmp_path / "t"),
            ]
        )
        == 2
    )
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "hybridnav train" in err
    with pytest.raises(Exception, match="NAME=CHECKPOINT_DIR"):
        parse_models(["=x"])


def test_a_label_naming_a_model_must_hold_that_model(data_dir, tmp_path, capsys):
    from hybridnav.baselines.gnm import GNM

    save_checkpoint(tmp_path / "gnm", GNM(context_size=2, width_mult=0.25), "gnm")
    assert (
        main(
            [
                "eval",
                "offline",
                "--data",
                str(data_dir),
                "--models",
                f"viking={tmp_path / 'gnm'}",
                "--out",
                str(tmp_path / "t"),
            ]
        )
        == 2
    )
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "holds a 'gnm' local_model, not 'viking'" in err and f"gnm={tmp_path / 'gnm'}" in err
    assert not (tmp_path / "t").exists()


def test_table_i_names_each_checkpoint_with_epoch_hash_and_config(data_dir, tmp_path):
    from hybridnav.checkpoint import read_config

    oracle = _oracle_checkpoint(tmp_path / "p", 1.0)
    run_offline(data_dir, {"mine": oracle}, tmp_path / "table", device="cpu")
    sha = read_config(oracle)["weights_sha256"]
    md = (tmp_path / "table" / "table1.md").read_text()
    assert (
        f"- mine: {oracle} → {oracle / 'final'} (label-oracle-test, epoch ?, weights sha256 {sha[:12]}, "
        "config sign=1.0)" in md
    )
    row = next(csv.DictReader((tmp_path / "table" / "table1.csv").open()))
    assert row["weights_sha256"] == sha[:12] and row["checkpoint"] == str(oracle / "final")


def test_table_i_refuses_a_planner_without_distance_prediction(data_dir, tmp_path):
    save_checkpoint(tmp_path / "w", WeightlessPlanner(), "weightless-planner-test")
    with pytest.raises(HybridnavError, match="not a LearnedLocalModel") as err:
        run_offline(data_dir, {"w": tmp_path / "w"}, tmp_path / "table", device="cpu")
    assert "\n" not in str(err.value) and "Table I" in str(err.value)


def test_lifting_model_is_built_with_the_dataset_camera(data_dir):
    from hybridnav.train.profiles import get_profile
    from hybridnav.train.run import local_model_and_data

    model, data = local_model_and_data("lbpm", str(data_dir), get_profile("tiny"), seed=0, neighbour_run=1)
    camera = read_trajectories(data_dir)[0].camera
    assert model.camera.fx == pytest.approx(camera.fx) and np.allclose(model.camera.cam_to_robot, camera.cam_to_robot)
    assert data.model_context == model.context_size
    _, vdata = local_model_and_data("viking", str(data_dir), get_profile("tiny"), seed=0, neighbour_run=1)
    batch = next(iter(vdata.val_batches(4)))
    assert batch["context_idx"].shape[1] == 0  # ViKiNG: same samples, no context frames


def test_neighbour_runs_cover_every_sample_once_and_share_frames(data_dir):
    trajectories = read_trajectories(data_dir)
    split = split_trajectories(data_dir, trajectories)

    def epoch(run: int, seed: int = 0) -> list[dict]:
        data = LocalTrainingData.from_trajectories(split.train, split.val, neighbour_run=run)
        return list(data.train_batches(epoch=1, batch_size=16, seed=seed))

    def frames_per_batch(batches: list[dict]) -> float:
        return sum(b["frames"].shape[0] for b in batches) / len(batches)

    iid, runs = epoch(1), epoch(4)
    assert LocalTrainingData.from_trajectories(split.train, split.val, neighbour_run=4).sampling() == {
        "neighbour_run": 4
    }
    assert LocalTrainingData.from_trajectories(split.train, split.val).sampling() == {}
    # the same samples, each once; only the order differs
    labels = lambda bs: sorted(float(x) for b in bs for x in b["distance"])  # noqa: E731
    assert labels(iid) == labels(runs)
    assert all(torch.equal(a["frames"], b["frames"]) for a, b in zip(runs, epoch(4)))  # deterministic
    assert frames_per_batch(runs) < 0.75 * frames_per_batch(iid)
    with pytest.raises(HybridnavError, match="neighbour-run must be ≥ 1"):
        LocalTrainingData.from_trajectories(split.train, split.val, neighbour_run=0)


def test_resume_refuses_another_neighbour_run(data_dir, tmp_path):
    out = tmp_path / "gnm"
    base = ["train", "gnm", "--data", str(data_dir), "--out", str(out), "--profile", "tiny", "--epochs", "1"]
    assert main([*base, "--neighbour-run", "4"]) == 0
    assert main([*base, "--epochs", "2"]) == 2  # the saved run shuffled runs of 4: refused, one line


def test_action_figures_on_hand_made_paths():
    from hybridnav.train.action_scores import action_figures, path_scores

    rng = np.random.default_rng(0)
    label = np.cumsum(rng.normal([0.25, 0.0], [0.02, 0.05], (50, 5, 2)), axis=1)
    exact = path_scores(label, label)
    assert exact["ade"] == 0.0 and exact["sideways_r"] == pytest.approx(1.0) and exact["cos"] == pytest.approx(1.0)
    mirrored = path_scores(label * [1.0, -1.0], label)
    assert mirrored["sideways_r"] == pytest.approx(-1.0)
    paths = np.full((50, 8, 5, 2), np.nan)
    paths[:, 0] = label + [0.0, 0.5]  # the first candidate 0.5 m to the left of every recorded waypoint
    paths[:, 1] = label
    figures = action_figures(paths, label)
    assert figures["candidates"] == 2 and figures["single"]["ade"] == pytest.approx(0.5)
    assert figures["best_of_k"]["ade"] == 0.0


def test_one_test_recording_gives_no_interval_and_one_warning(data_dir, tmp_path, caplog, monkeypatch):
    """The bootstrap resamples recordings: with one, a "95% interval" of zero width would mean nothing."""
    from hybridnav.data import samples

    monkeypatch.setattr(samples, "_WARNED_ALONE", set())
    test = split_trajectories(data_dir, read_trajectories(data_dir)).test
    assert len({t.name for t in test}) == 1  # the fixture's four recordings leave one for the test side
    with caplog.at_level("WARNING", logger="hybridnav.data"):
        run_offline(data_dir, {"perfect": _oracle_checkpoint(tmp_path / "p", 1.0)}, tmp_path / "t", device="cpu")
    md = (tmp_path / "t" / "table1.md").read_text()
    assert "[100.00–100.00]" not in md and "with no interval: the test side holds 1 recording" in md
    alone = [r for r in caplog.records if "one trajectory only" in r.getMessage()]
    assert len(alone) == 1 and test[0].name in alone[0].getMessage()
