"""An action head must learn to turn toward the goal, not the average path: GNM and ViNT with the cpu profile's
steering settings (plain CNN encoder, no heading terms, mirrored batches) learn, on a toy where only the
comparison of the two views says which way to go, a sideways waypoint that correlates with the truth on
held-out pairs, and beat the average path's error. A constant prediction fails the same check.

The toy: frames are windows of one wide random texture; the goal's window is shifted sideways by s pixels
and the recorded path bends by BEND·s m over 5 waypoints, so nothing but the horizontal offset between the
current and the goal view carries the answer. The turn comes as a late phase whose step varies with the seed
and the thread count (300–600 steps for the seeds tried at this bend), hence 700 steps.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from hybridnav.registry import create
from hybridnav.train.local_data import mirrored
from hybridnav.train.profiles import PROFILES

W, H, HORIZON, SHIFT = 32, 24, 5, 6
BEND = 0.1  # metres of sideways end point per pixel of shift


def toy_batch(rng: np.random.Generator, n: int, strip: np.ndarray) -> dict[str, torch.Tensor]:
    shift = rng.integers(-SHIFT, SHIFT + 1, n)
    start = rng.integers(SHIFT, strip.shape[1] - W - SHIFT, n)
    row = rng.integers(0, strip.shape[0] - H, n)
    crops = [strip[r : r + H, c : c + W] for r, c in zip(row, start)]
    goals = [strip[r : r + H, c + s : c + s + W] for r, c, s in zip(row, start, shift)]
    frames = torch.from_numpy(np.stack(crops + goals)).permute(0, 3, 1, 2).float()
    steps = np.arange(1, HORIZON + 1) / HORIZON
    waypoints = np.zeros((n, HORIZON, 4), dtype=np.float32)
    waypoints[..., 0] = 0.25 * np.arange(1, HORIZON + 1)
    waypoints[..., 1] = BEND * shift[:, None] * steps**2
    waypoints[..., 2] = 1.0
    return {
        "frames": frames,
        "context_idx": torch.zeros(n, 0, dtype=torch.int64),
        "current_idx": torch.arange(n),
        "goal_idx": torch.arange(n, 2 * n),
        "distance": torch.full((n,), 5.0),
        "waypoints": torch.from_numpy(waypoints),
        "gnss_offset": torch.zeros(n, 2),
        "action_mask": torch.ones(n),
        "negative": torch.zeros(n, dtype=torch.bool),
    }


def sideways_r(pred: np.ndarray, label: np.ndarray) -> float:
    """Pearson r; 0 for a prediction that does not vary (float32 rounding leaves a constant a tiny spread)."""
    pred, label = pred.astype(np.float64), label.astype(np.float64)
    return 0.0 if pred.std() <= 1e-6 * label.std() else float(np.corrcoef(pred, label)[0, 1])


def steers(pred: np.ndarray, label: np.ndarray) -> bool:
    """The check: sideways r ≥ 0.5 and a mean error below the average path's."""
    mean_path = np.broadcast_to(label.mean(0), label.shape)
    ade = np.linalg.norm(pred - label, axis=-1).mean()
    ade_mean = np.linalg.norm(mean_path - label, axis=-1).mean()
    return sideways_r(pred[:, -1, 1], label[:, -1, 1]) >= 0.5 and ade < ade_mean


@pytest.mark.parametrize("name", ["gnm", "vint"])
def test_action_head_learns_to_turn_toward_the_goal(name: str) -> None:
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    strip = rng.random((H + 8, 4 * W, 3)).astype(np.float32)
    strip = (strip + np.roll(strip, 1, 1) + np.roll(strip, 1, 0)) / 3  # texture a 3×3 kernel can follow
    kwargs = {**PROFILES["cpu"].model_kwargs(name), "image_width": W, "image_height": H, "context_size": 0}
    model = create("local_model", name, **kwargs)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    for step in range(700):
        batch = toy_batch(rng, 32, strip)
        loss, _ = model.loss(mirrored(batch) if step % 2 else batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
    held_out = toy_batch(np.random.default_rng(1), 128, strip)
    model.eval()
    with torch.no_grad():  # the training forward pass, in eval mode (propose runs the same layers, one pair at a time)
        _, actions = model._forward_batch(held_out) if name == "vint" else model(*model._inputs(held_out))
    pred = actions[..., :2].numpy() * model.waypoint_spacing
    label = held_out["waypoints"][..., :2].numpy()
    assert steers(pred, label), f"{name}: sideways r {sideways_r(pred[:, -1, 1], label[:, -1, 1]):+.2f}"
    assert not steers(np.broadcast_to(label.mean(0), label.shape).copy(), label)  # the average path fails


def test_a_mirrored_batch_flips_the_images_and_every_sideways_label() -> None:
    batch = toy_batch(np.random.default_rng(0), 4, np.random.default_rng(1).random((32, 128, 3)).astype(np.float32))
    batch["gnss_offset"] = torch.tensor([[3.0, 2.0]] * 4)
    batch["depth"] = torch.arange(8 * H * W, dtype=torch.float32).reshape(8, H, W)
    out = mirrored(batch)
    assert torch.equal(out["frames"], batch["frames"].flip(-1)) and torch.equal(out["depth"], batch["depth"].flip(-1))
    assert torch.equal(out["waypoints"][..., [0, 2]], batch["waypoints"][..., [0, 2]])
    assert torch.equal(out["waypoints"][..., [1, 3]], -batch["waypoints"][..., [1, 3]])
    assert out["gnss_offset"].tolist() == [[3.0, -2.0]] * 4
    assert torch.equal(mirrored(out)["waypoints"], batch["waypoints"])  # its own inverse
