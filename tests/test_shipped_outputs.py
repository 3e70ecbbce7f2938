"""The shipped weights under today's model code: every checkpoint loads with no staleness warning, its tensors are
exactly the model's, and the distance heads compute what they computed before DistanceHead replaced four copies.

The manifest's notes record why the model-code hashes of the shipped checkpoints were re-recorded without
retraining (a refactor that changed no output); these tests are the part of that claim that can be rerun.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from safetensors.torch import load_file

from hybridnav import pretrained
from hybridnav.checkpoint import WEIGHTS, load_model
from hybridnav.data.recon import record_to_trajectories
from hybridnav.data.samples import SampleIndex
from hybridnav.data.synthetic import drive, synthetic_record
from hybridnav.models.heads import DistanceHead

SHIPPED = sorted(pretrained.manifest()["checkpoints"])
HEADED = [m for m in ("gnm", "viking", "vint", "nomad") if m in SHIPPED]


def _batch(model: torch.nn.Module) -> dict[str, torch.Tensor]:
    """Six samples of two synthetic drives at the model's image size and context: fixed, so outputs compare."""
    w, h, p = model.image_width, model.image_height, model.context_size
    trajectories = []
    for i in range(2):
        pos, yaw = drive(36, 1.0, 0.15 * (i + 1), start=(3.0 * i, 0.0, 0.0))
        rec = synthetic_record(pos, yaw, width=w, height=h, with_depth=False, seed=i)
        trajectories += record_to_trajectories(Path(f"t{i}.hdf5"), f"t{i}", rec, w, h, p + model.horizon + 2)
    index = SampleIndex(trajectories, context_size=p, horizon=model.horizon, seed=0, negative_prob=0.1)
    return index.batch(np.linspace(0, len(index) - 1, 6).round().astype(int))


@pytest.mark.parametrize("name", SHIPPED)
def test_a_shipped_checkpoint_loads_silently_with_exactly_its_tensors(name: str, capsys):
    model = load_model(f"{pretrained.PREFIX}{name}")
    assert capsys.readouterr().err == ""  # no "the model code changed" warning
    stored = load_file(str(pretrained.ROOT / name / WEIGHTS))
    assert set(model.state_dict()) == set(stored)


@pytest.mark.parametrize("name", HEADED)
def test_the_distance_head_is_bit_identical_to_the_formula_it_replaced(name: str):
    """mean + std · (W z + b), as GNM, ViKiNG, ViNT and NoMaD each wrote it, on the shipped weights."""
    model = load_model(f"{pretrained.PREFIX}{name}")
    (head,) = [m for m in model.modules() if isinstance(m, DistanceHead)]
    features: list[torch.Tensor] = []
    hook = head.register_forward_hook(lambda _m, args, _out: features.append(args[0]))
    with torch.no_grad():
        distance = model.predict_distance(_batch(model))
    hook.remove()
    cfg = model.config()
    with torch.no_grad():
        before = cfg["distance_mean"] + cfg["distance_std"] * F.linear(features[0], head.weight, head.bias).squeeze(-1)
    assert distance.shape == (6,) and torch.equal(distance, before)
    if cfg["distance_std"] != 1.0:  # the shipped heads are normalised: mean and std reach the output
        assert not torch.equal(distance, F.linear(features[0], head.weight, head.bias).squeeze(-1))
