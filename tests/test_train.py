"""Trainer and checkpoints on a tiny model: resume equality, determinism, corrupt files."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
import torch
from torch import nn

from hybridnav import registry
from hybridnav.checkpoint import load_model, resolve, save_checkpoint
from hybridnav.errors import HybridnavError
from hybridnav.interfaces import LearnedLocalModel, LocalPlanner
from hybridnav.train.trainer import batches_of, fit


@registry.register("local_model", "tiny-train-test")
class TinyModel(nn.Module, LearnedLocalModel):
    """Dropout and a BatchNorm make resume depend on RNG reseeding and on buffers being saved."""

    def __init__(self, width: int = 8) -> None:
        super().__init__()
        self.width = width
        self.net = nn.Sequential(
            nn.Linear(3, width), nn.BatchNorm1d(width), nn.ReLU(), nn.Dropout(0.2), nn.Linear(width, 1)
        )

    def loss(self, batch):
        pred = self.net(batch["x"]).squeeze(-1)
        mse = torch.mean((pred - batch["y"]) ** 2)
        return mse, {"mse": float(mse.detach())}

    def predict_distance(self, batch):
        return self.net(batch["x"]).squeeze(-1)

    def propose(self, decision, num_candidates):
        raise NotImplementedError("a regression net, trained only")

    def config(self):
        return {"width": self.width}


class ArcsOnly(LocalPlanner):
    """A planner with nothing to train."""

    image_size = None

    def propose(self, decision, num_candidates):
        raise NotImplementedError


class TinyData:
    def __init__(self, n: int = 48) -> None:
        g = torch.Generator().manual_seed(123)
        self.x = torch.randn(n, 3, generator=g)
        self.y = self.x @ torch.tensor([1.0, -2.0, 0.5]) + 0.1 * torch.randn(n, generator=g)

    def train_batches(self, epoch, batch_size, seed):
        order = torch.randperm(len(self.x), generator=torch.Generator().manual_seed(seed * 1000 + epoch)).tolist()
        for idx in batches_of(order, batch_size):
            if len(idx) > 1:
                yield {"x": self.x[idx], "y": self.y[idx]}

    def val_batches(self, batch_size):
        for idx in batches_of(list(range(8)), batch_size):
            yield {"x": self.x[idx], "y": self.y[idx]}

    def num_train_batches(self, batch_size):
        return len(self.x) // batch_size


def _weights(model: nn.Module) -> dict[str, torch.Tensor]:
    return {k: v.clone() for k, v in model.state_dict().items()}


def _same(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def _fresh(seed: int = 0) -> TinyModel:
    torch.manual_seed(seed)
    return TinyModel()


def test_resume_gives_the_same_weights_as_an_uninterrupted_run(tmp_path: Path):
    full = _fresh()
    fit(full, TinyData(), tmp_path / "full", model_name="tiny-train-test", epochs=3, batch_size=8, device="cpu")

    part = _fresh()
    fit(part, TinyData(), tmp_path / "part", model_name="tiny-train-test", epochs=1, batch_size=8, device="cpu")
    resumed = _fresh(seed=99)  # a new process would build the model from another init
    history = fit(
        resumed, TinyData(), tmp_path / "part", model_name="tiny-train-test", epochs=3, batch_size=8, device="cpu"
    )
    assert [h["epoch"] for h in history] == [1, 2, 3]
    assert _same(_weights(full), _weights(resumed))


def test_same_seed_same_weights_and_other_seed_differs(tmp_path: Path):
    runs = []
    for i, seed in enumerate([5, 5, 6]):
        model = _fresh(seed)
        fit(
            model,
            TinyData(),
            tmp_path / str(i),
            model_name="tiny-train-test",
            epochs=2,
            batch_size=8,
            seed=seed,
            device="cpu",
        )
        runs.append(_weights(model))
    assert _same(runs[0], runs[1])
    assert not _same(runs[0], runs[2])


def test_finished_run_is_not_retrained_and_loss_falls(tmp_path: Path):
    model = _fresh()
    history = fit(
        model, TinyData(), tmp_path, model_name="tiny-train-test", epochs=6, batch_size=8, lr=1e-2, device="cpu"
    )
    assert history[-1]["val_loss"] < 0.5 * history[0]["val_loss"]
    again = fit(
        _fresh(), TinyData(), tmp_path, model_name="tiny-train-test", epochs=6, batch_size=8, lr=1e-2, device="cpu"
    )
    assert again == history


def test_resume_with_other_settings_is_refused(tmp_path: Path):
    fit(_fresh(), TinyData(), tmp_path, model_name="tiny-train-test", epochs=1, batch_size=8, device="cpu")
    with pytest.raises(HybridnavError, match="lr"):
        fit(_fresh(), TinyData(), tmp_path, model_name="tiny-train-test", epochs=2, batch_size=8, lr=1e-3, device="cpu")


def test_checkpoint_round_trip_keeps_outputs(tmp_path: Path):
    model = _fresh().eval()
    x = torch.randn(4, 3)
    save_checkpoint(tmp_path, model, "tiny-train-test", "local_model")
    loaded = load_model(tmp_path)
    assert isinstance(loaded, TinyModel) and not loaded.training
    assert torch.equal(model.net(x), loaded.net(x))


def test_only_one_checkpoint_is_kept_and_pointer_names_it(tmp_path: Path):
    model = _fresh()
    save_checkpoint(tmp_path, model, "tiny-train-test", tag="epoch_0001")
    save_checkpoint(tmp_path, model, "tiny-train-test", tag="epoch_0002")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["epoch_0002", "latest.json"]
    assert resolve(tmp_path).name == "epoch_0002"


@pytest.mark.parametrize("damage", ["truncate", "flip", "delete", "config"])
def test_damaged_checkpoint_gives_one_line_error(tmp_path: Path, damage: str):
    ckpt = save_checkpoint(tmp_path, _fresh(), "tiny-train-test")
    weights = ckpt / "model.safetensors"
    if damage == "truncate":
        weights.write_bytes(weights.read_bytes()[:50])
    elif damage == "flip":
        raw = bytearray(weights.read_bytes())
        raw[-3] ^= 0xFF
        weights.write_bytes(bytes(raw))
    elif damage == "delete":
        weights.unlink()
    else:
        (ckpt / "config.json").write_text("{not json", encoding="utf-8")
    with pytest.raises(HybridnavError) as err:
        load_model(tmp_path)
    message = str(err.value)
    assert "\n" not in message and str(ckpt) in message


def test_missing_checkpoint_names_the_fix(tmp_path: Path):
    with pytest.raises(HybridnavError, match="hybridnav train"):
        load_model(tmp_path / "nothing")


def test_kill_between_write_and_pointer_swap_leaves_previous_valid(tmp_path: Path):
    model = _fresh()
    save_checkpoint(tmp_path, model, "tiny-train-test", tag="epoch_0001")
    # what a kill mid-save leaves: a half-written temp dir that the pointer does not name
    (tmp_path / ".epoch_0002.tmp").mkdir()
    (tmp_path / ".epoch_0002.tmp" / "model.safetensors").write_bytes(b"\x00" * 10)
    assert isinstance(load_model(tmp_path), TinyModel)
    save_checkpoint(tmp_path, model, "tiny-train-test", tag="epoch_0002")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["epoch_0002", "latest.json"]


def test_pointer_json_is_readable(tmp_path: Path):
    save_checkpoint(tmp_path, _fresh(), "tiny-train-test", tag="epoch_0004", trainer={"epoch": 4})
    assert json.loads((tmp_path / "latest.json").read_text())["epoch"] == 4


def test_resume_into_a_directory_of_another_model_config_is_refused(tmp_path: Path):
    fit(_fresh(), TinyData(), tmp_path, model_name="tiny-train-test", epochs=1, batch_size=8, device="cpu")
    with pytest.raises(HybridnavError, match="another --out"):
        fit(
            TinyModel(width=4), TinyData(), tmp_path, model_name="tiny-train-test", epochs=2, batch_size=8, device="cpu"
        )


def test_a_planner_without_a_training_interface_is_refused_in_one_line(tmp_path: Path):
    with pytest.raises(HybridnavError, match="not a LearnedLocalModel") as err:
        fit(ArcsOnly(), TinyData(), tmp_path / "run", model_name="arcs", epochs=1, device="cpu")
    assert "\n" not in str(err.value) and "hybridnav train" in str(err.value)


class InterruptedData(TinyData):
    """Stops the run at the start of epoch `stop` (0-based), as a kill between epochs would."""

    def __init__(self, stop: int) -> None:
        super().__init__()
        self.stop = stop

    def train_batches(self, epoch, batch_size, seed):
        if epoch == self.stop:
            raise KeyboardInterrupt
        return super().train_batches(epoch, batch_size, seed)


def test_cosine_schedule_resumes_on_the_same_curve_and_curves_are_written(tmp_path: Path):
    settings = dict(model_name="tiny-train-test", epochs=3, batch_size=8, device="cpu", lr_schedule="cosine")
    full = _fresh()
    history = fit(full, TinyData(), tmp_path / "full", **settings)
    with pytest.raises(KeyboardInterrupt):
        fit(_fresh(), InterruptedData(stop=1), tmp_path / "part", **settings)
    resumed = _fresh(seed=99)
    again = fit(resumed, TinyData(), tmp_path / "part", **settings)
    assert [r["lr_end"] for r in again] == [r["lr_end"] for r in history]
    assert _same(_weights(full), _weights(resumed))
    assert history[-1]["lr_end"] < history[0]["lr_end"]
    with pytest.raises(HybridnavError, match="planned_epochs"):  # a longer run would change the curve
        fit(_fresh(), TinyData(), tmp_path / "part", **{**settings, "epochs": 5})
    with (tmp_path / "full" / "curves.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [int(r["epoch"]) for r in rows] == [1, 2, 3] and "val_loss" in rows[0]
    assert (tmp_path / "full" / "curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (tmp_path / "full" / "curves.rrd").stat().st_size > 0
    with pytest.raises(HybridnavError, match="lr schedule"):
        fit(_fresh(), TinyData(), tmp_path / "bad", **{**settings, "lr_schedule": "linear"})


def test_curves_csv_is_the_same_bytes_after_a_resume(tmp_path: Path):
    """A resumed run's earlier epochs come back from trainer.json with sorted keys; the columns must not move."""
    import json

    from hybridnav.train.curves import CSV_NAME, write_curves

    live = [
        {"epoch": e, "train_seconds": 1.5 * e, "lr_end": 1e-3 / e, "train_loss": 1.0 / e, "val_loss": 2.0 / e}
        for e in (1, 2, 3)
    ]
    resumed = [json.loads(json.dumps(row, sort_keys=True)) for row in live[:2]] + live[2:]
    write_curves(tmp_path / "full", live, "t")
    write_curves(tmp_path / "resumed", resumed, "t")
    text = (tmp_path / "full" / CSV_NAME).read_bytes()
    assert text == (tmp_path / "resumed" / CSV_NAME).read_bytes()
    assert text.splitlines()[0] == b"epoch,chosen,train_loss,train_seconds,val_loss,lr_end"
