"""The learned-model guide (docs/plugins.md): its example package learns, installs, trains through the CLI
with the sizes it declares next to its class, and Table I scores it; a plugin's `profiles` are read as
documented."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from hybridnav.data.recon import record_to_trajectories, write_recon
from hybridnav.data.samples import SampleIndex
from hybridnav.data.synthetic import drive, synthetic_record
from hybridnav.errors import HybridnavError
from hybridnav.interfaces import LearnedLocalModel
from hybridnav.registry import _registered, register
from hybridnav.train.profiles import PROFILES
from hybridnav.types import DecisionInput

EXAMPLE = Path(__file__).parents[1] / "docs" / "examples" / "patchmhp"
W, H = 32, 24


@pytest.fixture(scope="module")
def patch_mhp():
    sys.path.insert(0, str(EXAMPLE))
    try:
        from hybridnav_patchmhp import PatchMHP

        yield PatchMHP
    finally:
        sys.path.remove(str(EXAMPLE))


def drives(seeds: range) -> list:
    out = []
    for i in seeds:
        pos, yaw = drive(40, 1.0, 0.3 * np.sin(i + 1.0), start=(4.0 * i, 2.0 * (i % 3), 0.5 * i))
        rec = synthetic_record(pos, yaw, width=W, height=H, with_depth=False, seed=i)
        out += record_to_trajectories(Path(f"d{i}.hdf5"), f"d{i}", rec, W, H, 2)
    return out


def test_the_example_learns_distance_and_proposes_its_hypotheses(patch_mhp) -> None:
    torch.manual_seed(0)
    model = patch_mhp(width=16, image_width=W, image_height=H)
    train = SampleIndex(drives(range(6)), context_size=0, max_distance=12, negative_prob=0.0, seed=0)
    held = drives(range(10, 13))
    close = SampleIndex(held, context_size=0, max_distance=4, negative_prob=0.0, seed=1)
    far = SampleIndex(held, context_size=0, min_distance=8, max_distance=12, negative_prob=0.0, seed=2)

    def far_close() -> float:
        with torch.no_grad():
            c, f = (model.eval().predict_distance(s.batch(np.arange(len(s)))).numpy() for s in (close, far))
        at = {(tr, tm): i for i, (tr, tm) in enumerate(zip(close.traj_index, close.time))}
        pairs = [(at[k], j) for j, k in enumerate(zip(far.traj_index, far.time)) if k in at]
        return float(np.mean([f[j] > c[i] for i, j in pairs]))

    full = train.batch(np.arange(len(train)))
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3)
    model.train()
    losses = []
    for _ in range(150):
        loss, _ = model.loss(full)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    assert np.mean(losses[-5:]) < 0.5 * np.mean(losses[:5]), (losses[:5], losses[-5:])
    assert far_close() >= 0.75  # held-out drives; chance is 0.5
    frames = full["frames"]
    explore = model.propose(DecisionInput(current=frames[0]), 8)
    assert explore.waypoints.shape == (4, 5, 4) and np.array_equal(explore.distance, np.zeros(4))  # M < K
    nav = model.propose(DecisionInput(current=frames[0], goal=frames[5]), 2)
    assert len(nav) == 2 and np.isfinite(nav.distance).all() and np.isnan(nav.gnss_offset).all()


def test_a_plugin_declares_its_sizes_per_profile_next_to_its_class() -> None:
    @register("local_model", "test-profiled-model")
    class Profiled(LearnedLocalModel):
        profiles = {"quick": {"width": 8}, "cpu": {"width": 32}}

        def __init__(self, width: int = 64) -> None:
            self.width = width

        def propose(self, decision, num_candidates): ...
        def loss(self, batch): ...
        def predict_distance(self, batch): ...
        def config(self): ...

    try:
        assert PROFILES["cpu"].model_kwargs("test-profiled-model") == {"width": 32}
        assert PROFILES["tiny"].model_kwargs("test-profiled-model") == {"width": 8}  # tiny trains quick's sizes
        assert PROFILES["paper"].model_kwargs("test-profiled-model") == {}  # the constructor's defaults
        assert PROFILES["cpu"].model_kwargs("gnm")["obs_encoding_size"] == 128  # built-ins keep their entries
        Profiled.profiles = {"cpuu": {"width": 32}}
        with pytest.raises(HybridnavError, match="unknown profile.*cpuu"):
            PROFILES["cpu"].model_kwargs("test-profiled-model")
    finally:
        _registered["local_model"].pop("test-profiled-model")


def test_the_example_installs_trains_with_its_quick_sizes_and_is_scored(tmp_path) -> None:
    site = tmp_path / "site"
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation", "--target", str(site)]
        + [str(EXAMPLE)],
        check=True,
        capture_output=True,
    )
    data = tmp_path / "recon"
    for i in range(5):
        pos, yaw = drive(40, 1.0, 0.1 * (i - 2), start=(5.0 * i, 0.0, 0.3 * i))
        write_recon(
            data / f"jackal_2019-08-02-16-23-{i:02d}_0_r00.hdf5",
            synthetic_record(pos, yaw, width=64, height=48, with_depth=False, seed=i),
        )
    env = {"PYTHONPATH": str(site), "PATH": "/usr/bin:/bin", "OMP_NUM_THREADS": "1"}
    cli = [sys.executable, "-m", "hybridnav.cli.main"]
    listed = subprocess.run([*cli, "plugins"], env=env, capture_output=True, text=True, check=True).stdout
    assert "patch-mhp" in next(line for line in listed.splitlines() if line.startswith("local_model"))
    keys = subprocess.run([*cli, "eval", "keys", "--plugins"], env=env, capture_output=True, text=True, check=True)
    assert "#### `patch-mhp`" in keys.stdout and "| `hypotheses` | integer | `4` |" in keys.stdout
    out = tmp_path / "run"
    size = ["--model-param", f"image_width={W}", "--model-param", f"image_height={H}"]
    train = [
        *cli,
        "train",
        "patch-mhp",
        "--profile",
        "tiny",
        "--epochs",
        "1",
        "--data",
        str(data),
        "--out",
        str(out),
        *size,
    ]
    run = subprocess.run(train, env=env, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    epoch = json.loads((out / "latest.json").read_text())["checkpoint"]
    config = json.loads((out / epoch / "config.json").read_text())["config"]
    assert config["width"] == 16 and (config["image_width"], config["image_height"]) == (W, H)  # its quick sizes
    table = [*cli, "eval", "offline", "--data", str(data), "--models", f"mine={out}", "--out", str(tmp_path / "t1")]
    run = subprocess.run(table, env=env, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    assert "| mine |" in (tmp_path / "t1" / "table1.md").read_text()
