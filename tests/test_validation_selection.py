"""The kept epoch is chosen on validation, and training never reads the test split."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from test_train import TinyData, _fresh, _same, _weights

from hybridnav.checkpoint import load_model, resolve
from hybridnav.cli.main import main
from hybridnav.data.recon import write_recon
from hybridnav.data.samples import SampleIndex
from hybridnav.data.synthetic import drive, synthetic_record
from hybridnav.eval.provenance import checkpoint_provenance, provenance_line
from hybridnav.train.local_data import read_trajectories, recording, split_trajectories
from hybridnav.train.trainer import Selection, fit

SCRIPTED = [0.55, 0.91, 0.74, 0.91]  # epoch 2 is best; epoch 4 only ties it, and the earlier epoch wins a tie


def test_the_kept_epoch_is_the_best_on_validation_and_resume_continues_from_the_last(tmp_path: Path):
    seen: dict[int, dict[str, torch.Tensor]] = {}

    def scripted(model, data, device):
        epoch = len(seen) + 1
        seen[epoch] = _weights(model)
        return {"val_far_close": SCRIPTED[epoch - 1]}

    settings = dict(model_name="tiny-train-test", lr=1e-2, batch_size=8, seed=3, evaluate=scripted)
    select = Selection("val_far_close", higher_is_better=True)
    history = fit(_fresh(), TinyData(), tmp_path / "run", epochs=4, select=select, **settings)
    assert [r["val_far_close"] for r in history] == SCRIPTED
    assert resolve(tmp_path / "run").name == "epoch_0002"  # what every table and episode loads
    assert resolve(tmp_path / "run", latest=True).name == "epoch_0004"  # what resume continues
    assert _same(_weights(load_model(tmp_path / "run")), seen[2]) and not _same(seen[2], seen[4])
    chosen = json.loads((tmp_path / "run" / "chosen.json").read_text())
    assert chosen["epoch"] == 2 and chosen["selection"] == {"metric": "val_far_close", "value": 0.91, "epoch": 2}
    kept = sorted(p.name for p in (tmp_path / "run").iterdir() if p.is_dir())
    assert kept == ["epoch_0002", "epoch_0004"]  # the chosen and the last, nothing else
    prov = checkpoint_provenance(tmp_path / "run")
    assert "epoch 2 of 4, chosen on val_far_close 0.91" in provenance_line(prov)
    rows = (tmp_path / "run" / "curves.csv").read_text().splitlines()
    assert [line.split(",")[1] for line in rows[1:]] == ["0", "1", "0", "0"]  # the `chosen` column

    # A lower-is-better figure (the default: validation loss) chooses its own minimum.
    loss_history = fit(_fresh(), TinyData(), tmp_path / "loss", epochs=3, **{**settings, "evaluate": None})
    best = min(loss_history, key=lambda r: r["val_loss"])
    assert resolve(tmp_path / "loss").name == f"epoch_{best['epoch']:04d}"


def _records(n: int = 5, frames: int = 44):
    for i in range(n):
        pos, yaw = drive(frames, 1.0, 0.1 * (i - 2), start=(5.0 * i, 0.0, 0.3 * i))
        yield f"rec{i:02d}", synthetic_record(pos, yaw, width=128, height=96, with_depth=False, seed=i)


def test_training_never_reads_the_test_split_and_table_i_does(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    data = tmp_path / "data"
    for name, rec in _records():
        write_recon(data / f"{name}.hdf5", rec)
    split = split_trajectories(data, read_trajectories(data, image_width=32, image_height=24))
    test_names = {recording(t.name) for t in split.test}
    assert test_names and split.val
    read: list[set[str]] = []
    original = SampleIndex.batch

    def spy(self, indices):
        names = {recording(self.trajectories[i].name) for i in np.unique(self.traj_index[np.asarray(indices)])}
        read.append(names | {recording(self.trajectories[i].name) for i in np.unique(self.goal_traj[indices])})
        return original(self, indices)

    monkeypatch.setattr(SampleIndex, "batch", spy)
    args = ["--data", str(data), "--profile", "tiny", "--device", "cpu", "--model-param", "image_width=32"]
    assert main(["train", "gnm", *args, "--model-param", "image_height=24", "--out", str(tmp_path / "gnm")]) == 0
    during_training = set().union(*read)
    assert during_training and during_training.isdisjoint(test_names)  # train and validation only
    header = (tmp_path / "gnm" / "curves.csv").read_text().splitlines()[0].split(",")
    assert {"val_far_close", "val_ade", "val_fde", "val_sideways_r"} <= set(header)  # the actions beside Table I's
    read.clear()
    assert (
        main(
            [
                "eval",
                "offline",
                "--data",
                str(data),
                "--models",
                f"gnm={tmp_path / 'gnm'}",
                "--out",
                str(tmp_path / "t1"),
            ]
        )
        == 0
    )
    assert set().union(*read) == test_names  # Table I reads the test split, and only it
    md = (tmp_path / "t1" / "table1.md").read_text()
    chosen = json.loads((tmp_path / "gnm" / "chosen.json").read_text())
    assert f"epoch {chosen['epoch']} of 2, chosen on val_far_close" in md
