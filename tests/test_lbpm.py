"""LBPM: shapes, overfitting, exploration, deployment cache, checkpoints, input errors; trunk weights."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from safetensors.torch import save_file

from hybridnav.errors import HybridnavError
from hybridnav.models.efficientnet import EfficientNetTrunk
from hybridnav.models.goal_encoders import GOAL_ENCODERS
from hybridnav.models.lbpm import LBPM
from hybridnav.registry import create
from hybridnav.types import Candidates, DecisionInput

W, H = 64, 48
TINY: dict[str, Any] = dict(
    context_size=3,
    horizon=4,
    latent_dim=8,
    bev_channels=8,
    width_mult=0.25,
    depth_mult=0.25,
    image_width=W,
    image_height=H,
    embed_dim=32,
    lift_channels=16,
    fuse_channels=16,
)


def tiny(**overrides: Any) -> LBPM:
    torch.manual_seed(0)
    return LBPM(**{**TINY, **overrides})


def waypoints(samples: int, gen: torch.Generator, horizon: int = 4) -> torch.Tensor:
    """Plausible labels: x, y accumulated from 0.25 m steps, unit (cos, sin) headings."""
    heading = torch.cumsum(torch.randn(samples, horizon, generator=gen) * 0.3, dim=1)
    xy = torch.cumsum(0.25 * torch.stack([heading.cos(), heading.sin()], dim=-1), dim=1)
    return torch.cat([xy, heading.cos()[..., None], heading.sin()[..., None]], dim=-1)


def make_batch(seed: int = 0, samples: int = 3, depth: bool = False) -> dict[str, torch.Tensor]:
    """Shared-frame layout: a 3-frame context window sliding over one trajectory, goals at the end."""
    gen = torch.Generator().manual_seed(seed)
    n = samples + 3 + 2
    batch = {
        "frames": torch.rand(n, 3, H, W, generator=gen),
        "context_idx": torch.stack([torch.arange(i, i + 3) for i in range(samples)]),
        "current_idx": torch.arange(3, 3 + samples),
        "goal_idx": torch.tensor([n - 1 - (i % 2) for i in range(samples)]),
        "distance": torch.tensor([2.0, 12.0, 20.0, 6.0][:samples]),
        "waypoints": waypoints(samples, gen),
        "gnss_offset": torch.randn(samples, 2, generator=gen) * 5,
        "action_mask": torch.tensor([1.0, 1.0, 0.0, 1.0][:samples]),
        "negative": torch.tensor([False, False, True, False][:samples]),
    }
    if depth:
        batch["depth"] = torch.rand(n, H, W, generator=gen) * 25
    return batch


def test_registry_builds_lbpm_with_checked_params() -> None:
    model = create("local_model", "lbpm", **TINY)
    assert isinstance(model, LBPM) and model.context_size == 3
    with pytest.raises(HybridnavError, match="width_mult"):
        create("local_model", "lbpm", width_mult="wide")


def test_loss_predict_and_propose_shapes() -> None:
    model = tiny(depth_supervision=True)
    batch = make_batch(depth=True)
    loss, parts = model.loss(batch)
    assert loss.ndim == 0 and torch.isfinite(loss)
    assert set(parts) == {"distance_mse", "action_mse", "gnss_mse", "kl", "depth_ce"}
    loss.backward()
    assert model.trunk.conv_stem.weight.grad is not None and float(model.trunk.conv_stem.weight.grad.abs().sum()) > 0
    model.eval()
    assert model.predict_distance(batch).shape == (3,)
    frames = batch["frames"]
    assert (
        "bev"
        not in model.propose(DecisionInput(current=frames[3], context=frames[:3], goal=frames[-1]), 5, seed=0).extras
    )  # recordings only
    model.clear_cache()
    model.recording_extras = True
    cands = model.propose(DecisionInput(current=frames[3], context=frames[:3], goal=frames[-1]), 5, seed=0)
    assert isinstance(cands, Candidates) and len(cands) == 5
    assert cands.waypoints.shape == (5, 4, 4) and cands.distance.shape == (5,) and cands.gnss_offset.shape == (5, 2)
    np.testing.assert_allclose(np.linalg.norm(cands.waypoints[..., 2:], axis=-1), 1.0, rtol=1e-6)
    assert cands.extras["bev"].shape == (100, 100)


def test_uint8_observation_images_are_accepted() -> None:
    model = tiny().eval()
    rgb = np.random.default_rng(0).integers(0, 255, (4, H, W, 3), dtype=np.uint8)
    as_float = torch.from_numpy(rgb).permute(0, 3, 1, 2).float() / 255
    a = model.propose(DecisionInput(current=rgb[3], context=rgb[:3]), 2, seed=1)
    model.clear_cache()
    b = model.propose(DecisionInput(current=as_float[3], context=as_float[:3]), 2, seed=1)
    np.testing.assert_allclose(a.waypoints, b.waypoints, rtol=1e-5, atol=1e-6)


def test_tiny_dataset_overfits() -> None:
    model = tiny()
    batch = make_batch(samples=4)
    opt = torch.optim.Adam(model.parameters(), lr=2e-3)
    first = None
    for _ in range(60):
        loss, _ = model.loss(batch)
        first = first if first is not None else float(loss.detach())
        opt.zero_grad()
        loss.backward()
        opt.step()
    last = float(model.loss(batch)[0].detach())
    assert last < first / 10, (first, last)


def test_exploration_candidates_are_distinct_and_seeded() -> None:
    model = tiny().eval()
    frames = make_batch()["frames"]
    a = model.propose(DecisionInput(current=frames[3], context=frames[:3]), 6, seed=7)
    flat = a.waypoints.reshape(6, -1)
    gaps = np.abs(flat[:, None] - flat[None]).max(axis=-1)
    assert gaps[~np.eye(6, dtype=bool)].min() > 1e-4
    assert len(np.unique(np.round(a.distance, 6))) == 6
    b = model.propose(DecisionInput(current=frames[3], context=frames[:3]), 6, seed=7)
    np.testing.assert_array_equal(a.waypoints, b.waypoints)
    c = model.propose(DecisionInput(current=frames[3], context=frames[:3]), 6, seed=8)
    assert np.abs(a.waypoints - c.waypoints).max() > 1e-4
    with_goal = model.propose(DecisionInput(current=frames[3], context=frames[:3], goal=frames[-1]), 6, seed=7)
    assert np.abs(with_goal.distance - a.distance).max() > 1e-6


def test_feature_cache_reencodes_only_new_frames_and_changes_nothing() -> None:
    model = tiny().eval()
    model.recording_extras = True  # the BEV summary is cached and compared too
    frames = make_batch(samples=4)["frames"]
    goal = frames[-1]
    model.propose(
        DecisionInput(current=frames[3], context=frames[0:3], goal=goal, frame_ids=[0, 1, 2, 3], goal_id="g"), 4, seed=0
    )
    assert model.cache_stats == {"hits": 0, "misses": 4}  # the stacked goal encoder reads pixels: no goal entry
    step = model.propose(
        DecisionInput(current=frames[4], context=frames[1:4], goal=goal, frame_ids=[1, 2, 3, 4], goal_id="g"), 4, seed=0
    )
    assert model.cache_stats == {"hits": 3, "misses": 5}
    model.clear_cache()
    fresh = model.propose(
        DecisionInput(current=frames[4], context=frames[1:4], goal=goal), 4, seed=0
    )  # keyed by pixel digest, all re-encoded
    np.testing.assert_allclose(step.waypoints, fresh.waypoints, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(step.extras["bev"], fresh.extras["bev"], rtol=1e-5, atol=1e-6)
    digest_again = model.propose(DecisionInput(current=frames[4], context=frames[1:4], goal=goal), 4, seed=0)
    assert model.cache_stats["hits"] == 3 + 4
    np.testing.assert_array_equal(digest_again.waypoints, fresh.waypoints)
    model.train()
    assert len(model._cache) == 0  # weights may change from here on


@pytest.mark.parametrize(
    "goal_encoder, goal_key, goal_entry",
    [
        ("stacked", "goal_net.1.weight", None),
        ("bev", "goal_net.5.weight", "obs"),
        ("pooled", "goal_net.0.weight", "goal"),
    ],
)
def test_each_goal_encoder_keeps_its_checkpoint_names_and_caches_what_it_reads(
    goal_encoder: str, goal_key: str, goal_entry: str | None
) -> None:
    """The names are those of checkpoints written before the goal encoders were modules (the linear layer
    after the MobileNet, after bev_fusion's convolutions, or alone); the goal frame is cached only where the
    encoder reads an encoding of it rather than its pixels."""
    model = tiny(goal_encoder=goal_encoder).eval()
    assert type(model.goal_net) is GOAL_ENCODERS[goal_encoder] and goal_key in model.state_dict()
    assert all(k.split(".")[1].isdigit() for k in model.state_dict() if k.startswith("goal_net."))  # no wrapper
    frames = make_batch()["frames"]
    model.propose(
        DecisionInput(current=frames[3], context=frames[:3], goal=frames[-1], frame_ids=[0, 1, 2, 3], goal_id="g"),
        2,
        seed=0,
    )
    assert list(model._cache.entries) == [("obs", i) for i in range(4)] + ([(goal_entry, "g")] if goal_entry else [])
    with pytest.raises(HybridnavError, match="goal_encoder in"):
        tiny(goal_encoder="late")


def test_checkpoint_round_trip(tmp_path: Path) -> None:
    from hybridnav.checkpoint import load_model, save_checkpoint

    model = tiny()
    assert model.config()["camera"]["cam_to_robot"][2][3] == pytest.approx(0.9)  # the world camera, stored
    batch = make_batch()
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    for _ in range(2):  # move weights and BN statistics away from init
        loss, _ = model.loss(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
    model.eval()
    save_checkpoint(tmp_path, model, "lbpm")
    loaded = load_model(tmp_path)
    assert isinstance(loaded, LBPM) and loaded.config() == model.config()
    with torch.no_grad():
        torch.testing.assert_close(loaded.predict_distance(batch), model.predict_distance(batch))


@pytest.mark.parametrize(
    "frames, match",
    [
        (torch.rand(8, 3, 96, 128), r"expected \(N, 3, 48, 64\)"),
        (torch.rand(8, 1, H, W), r"expected \(N, 3, 48, 64\)"),
        ((torch.rand(8, 3, H, W) * 255).to(torch.uint8), "float"),
    ],
)
def test_wrong_image_size_or_channels_fail_clearly(frames: torch.Tensor, match: str) -> None:
    model = tiny()
    batch = {**make_batch(), "frames": frames}
    with pytest.raises(HybridnavError, match=match):
        model.loss(batch)


def test_bad_batches_and_propose_inputs_fail_clearly() -> None:
    model = tiny()
    batch = make_batch()
    with pytest.raises(HybridnavError, match="'gnss_offset'"):
        model.loss({k: v for k, v in batch.items() if k != "gnss_offset"})
    with pytest.raises(HybridnavError, match="context_size=3"):
        model.loss({**batch, "context_idx": batch["context_idx"][:, :2]})
    with pytest.raises(HybridnavError, match="no 'depth'"):
        tiny(depth_supervision=True).loss(batch)
    frames = batch["frames"]
    with pytest.raises(HybridnavError, match="lbpm.propose context"):
        model.propose(DecisionInput(current=frames[3], context=frames[:2]), 2)
    with pytest.raises(HybridnavError, match="lbpm.propose goal"):
        model.propose(DecisionInput(current=frames[3], context=frames[:3], goal=torch.rand(3, 96, 128)), 2)
    with pytest.raises(HybridnavError, match="frame_ids"):
        model.propose(DecisionInput(current=frames[3], context=frames[:3], frame_ids=[1, 2]), 2)
    with pytest.raises(HybridnavError, match="camera"):
        LBPM(**{**TINY, "camera": {"width": 64}})


def test_trunk_weights_load_and_reject_mismatches(tmp_path: Path) -> None:
    torch.manual_seed(1)
    src = EfficientNetTrunk(width_mult=0.25, depth_mult=0.25)
    good = tmp_path / "trunk.safetensors"
    save_file({k: v.contiguous() for k, v in src.state_dict().items()}, str(good))
    dst = EfficientNetTrunk(width_mult=0.25, depth_mult=0.25)
    dst.load_weights(good)
    for k, v in src.state_dict().items():
        torch.testing.assert_close(dst.state_dict()[k], v)
    pt = tmp_path / "trunk.pt"
    torch.save(src.state_dict(), pt)
    EfficientNetTrunk(width_mult=0.25, depth_mult=0.25).load_weights(pt)
    with pytest.raises(HybridnavError, match="width_mult"):
        EfficientNetTrunk(width_mult=0.5, depth_mult=0.25).load_weights(good)
    broken = tmp_path / "broken.safetensors"
    broken.write_bytes(good.read_bytes()[:100])
    with pytest.raises(HybridnavError, match="cannot read"):
        dst.load_weights(broken)
    with pytest.raises(HybridnavError, match="not found"):
        dst.load_weights(tmp_path / "missing.safetensors")


def test_b0_trunk_has_b0_shape() -> None:
    trunk = EfficientNetTrunk()
    assert trunk.out_channels == [40, 112, 320]
    assert sum(len(stage) for stage in trunk.blocks) == 16
    feats = trunk.eval()(torch.rand(1, 3, 96, 128))
    assert [tuple(f.shape[1:]) for f in feats] == [(40, 12, 16), (112, 6, 8), (320, 3, 4)]


def test_default_lbpm_runs_at_the_paper_size() -> None:
    """The default config (B0 trunk, 128×96, context 5, 64 BEV channels) end to end, once."""
    torch.manual_seed(0)
    model = LBPM()
    gen = torch.Generator().manual_seed(0)
    frames = torch.rand(8, 3, 96, 128, generator=gen)
    batch = {
        "frames": frames,
        "context_idx": torch.stack([torch.arange(0, 5), torch.arange(1, 6)]),
        "current_idx": torch.tensor([5, 6]),
        "goal_idx": torch.tensor([7, 7]),
        "distance": torch.tensor([4.0, 3.0]),
        "waypoints": waypoints(2, gen, horizon=5),
        "gnss_offset": torch.zeros(2, 2),
        "action_mask": torch.ones(2),
        "negative": torch.zeros(2, dtype=torch.bool),
    }
    loss, _ = model.loss(batch)
    loss.backward()
    assert torch.isfinite(loss)
    model.eval().recording_extras = True
    cands = model.propose(DecisionInput(current=frames[5], context=frames[:5], goal=frames[7]), 8, seed=0)
    assert cands.waypoints.shape == (8, 5, 4) and cands.extras["bev"].shape == (100, 100)


def test_the_bev_summary_is_built_while_an_episode_is_recorded(tmp_path: Path) -> None:
    """The recorder turns recording_extras on for its episode and off after it; LBPM builds the 100×100
    BEV energy image only while it is on (the decision step itself never builds the grid)."""
    from types import SimpleNamespace

    from hybridnav.eval.closed_loop.recording import EpisodeRecorder

    model = tiny().eval()
    frames = make_batch(samples=4)["frames"]
    assert (
        not model.recording_extras
        and "bev" not in model.propose(DecisionInput(current=frames[3], context=frames[:3]), 2, seed=0).extras
    )
    recorder = EpisodeRecorder(tmp_path / "episode.rrd", "test")
    recorder.episode_start(
        None, SimpleNamespace(local_planner=model, prob_map=None), SimpleNamespace(goals=np.zeros((1, 2)))
    )
    assert model.recording_extras
    cands = model.propose(DecisionInput(current=frames[4], context=frames[1:4]), 2, seed=0)
    assert cands.extras["bev"].shape == (100, 100) and float(cands.extras["bev"].max()) > 0
    recorder.close()
    assert not model.recording_extras
