"""The decision step's runtimes: onnxruntime gives torch's candidates, tracks weight changes, and is chosen or
refused by the stack's local_runtime key."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import fake_components as fakes
import numpy as np
import pytest
import torch
from test_eval_harness import AGENT, write_config
from test_lbpm import TINY, make_batch
from test_nav_stack import PeriodTracker

from hybridnav.baselines.arcs import ArcFan
from hybridnav.baselines.gnm import GNM
from hybridnav.baselines.viking import ViKiNG
from hybridnav.errors import HybridnavError
from hybridnav.eval.closed_loop.experiment import load_experiment
from hybridnav.models.lbpm import LBPM
from hybridnav.nav.config import StackConfig
from hybridnav.nav.runtime import decision_runtime
from hybridnav.nav.stack import NavigationStack
from hybridnav.types import DecisionInput

TOLERANCE_M = 1e-4  # float rounding of a reordered sum; docs/speed.md states the measured difference


def trained(goal_encoder: str = "stacked", steps: int = 3) -> LBPM:
    """A tiny LBPM a few steps away from init, so BatchNorm statistics and GroupNorm scales are not trivial."""
    torch.manual_seed(0)
    model = LBPM(**{**TINY, "goal_encoder": goal_encoder})
    model.recording_extras = True  # candidates and the recorded BEV summary are compared
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    for seed in range(steps):
        loss, _ = model.loss(make_batch(seed=seed))
        opt.zero_grad()
        loss.backward()
        opt.step()
    return model.eval()


def sliding_steps(model: LBPM, frames: torch.Tensor, goal: torch.Tensor | None) -> list[Any]:
    """Three steps of a sliding window: the first encodes every frame, the others one new frame each."""
    model.clear_cache()
    p = model.context_size
    return [
        model.propose(
            DecisionInput(
                current=frames[i + p],
                context=frames[i : i + p],
                goal=goal,
                frame_ids=list(range(i, i + p + 1)),
                goal_id="goal",
            ),
            5,
            seed=i,
        )
        for i in range(3)
    ]


def assert_same_candidates(a: list[Any], b: list[Any]) -> None:
    for x, y in zip(a, b, strict=True):
        np.testing.assert_allclose(x.waypoints, y.waypoints, atol=TOLERANCE_M, rtol=0)
        np.testing.assert_allclose(x.distance, y.distance, atol=1e-3, rtol=0)
        np.testing.assert_allclose(x.gnss_offset, y.gnss_offset, atol=TOLERANCE_M, rtol=0)
        np.testing.assert_allclose(x.extras["bev"], y.extras["bev"], rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("goal_encoder", ["stacked", "bev", "pooled"])
def test_onnxruntime_gives_torch_candidates_cold_and_cached(goal_encoder: str) -> None:
    model = trained(goal_encoder)
    frames = torch.rand(8, 3, TINY["image_height"], TINY["image_width"], generator=torch.Generator().manual_seed(1))
    for goal in (frames[-1], None):  # navigation and exploration
        model.set_runtime("torch")
        eager = sliding_steps(model, frames, goal)
        model.set_runtime("onnxruntime")
        exported = sliding_steps(model, frames, goal)
        assert_same_candidates(eager, exported)
    assert not np.array_equal(eager[0].waypoints, exported[0].waypoints)  # it did run elsewhere


@pytest.mark.parametrize("name", ["gnm", "viking"])
def test_the_baselines_on_onnxruntime_give_their_torch_candidates(name: str) -> None:
    torch.manual_seed(0)
    size = dict(image_width=TINY["image_width"], image_height=TINY["image_height"], horizon=4, width_mult=0.25)
    model = GNM(context_size=3, **size) if name == "gnm" else ViKiNG(**size)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    for seed in range(3):
        loss, _ = model.loss(make_batch(seed=seed))
        opt.zero_grad()
        loss.backward()
        opt.step()
    model.eval()
    frames = torch.rand(6, 3, TINY["image_height"], TINY["image_width"], generator=torch.Generator().manual_seed(3))

    def steps(runtime: str) -> list[Any]:
        model.set_runtime(runtime)
        out = []
        for i in range(2):
            torch.manual_seed(i)  # ViKiNG samples its latents from the global generator
            out.append(
                model.propose(DecisionInput(current=frames[i + 3], context=frames[i : i + 3], goal=frames[-1]), 4)
            )
        return out

    eager, exported = steps("torch"), steps("onnxruntime")
    for x, y in zip(eager, exported, strict=True):
        np.testing.assert_allclose(x.waypoints, y.waypoints, atol=TOLERANCE_M, rtol=0)
        np.testing.assert_allclose(x.distance, y.distance, atol=1e-3, rtol=0)
    assert not np.array_equal(eager[0].waypoints, exported[0].waypoints)  # it did run elsewhere


def test_export_keeps_every_module_in_its_mode_and_follows_weight_changes() -> None:
    model = trained()
    model.set_runtime("onnxruntime")
    assert not any(m.training for m in model.modules())  # a wrapper's default mode must not leak into BatchNorm
    frames = torch.rand(8, 3, TINY["image_height"], TINY["image_width"], generator=torch.Generator().manual_seed(2))
    before = sliding_steps(model, frames, frames[-1])
    other = trained(steps=6)
    model.load_state_dict(other.state_dict())  # new weights: the exported graphs must not survive
    after = sliding_steps(model, frames, frames[-1])
    other.set_runtime("torch")
    assert_same_candidates(after, sliding_steps(other, frames, frames[-1]))
    assert np.abs(before[0].waypoints - after[0].waypoints).max() > 1e-3


def test_the_stack_picks_the_runtime_and_refuses_one_that_cannot_run() -> None:
    model = trained()
    assert decision_runtime(StackConfig(), model) == "onnxruntime"
    assert decision_runtime(StackConfig(local_precision="bf16"), model) == "torch"
    assert decision_runtime(StackConfig(), ArcFan()) == "torch"
    with pytest.raises(HybridnavError, match="local_runtime.*cannot export"):
        decision_runtime(StackConfig(local_runtime="onnxruntime"), ArcFan())
    with pytest.raises(HybridnavError, match="local_runtime.*local_precision"):
        StackConfig(local_runtime="onnxruntime", local_precision="bf16")
    with pytest.raises(HybridnavError, match="local_runtime"):
        StackConfig(local_runtime="tensorrt")
    stack = NavigationStack(model, fakes.TowardGoal(), PeriodTracker(), config=StackConfig(local_runtime="torch"))
    assert stack.local_runtime == "torch" and model.runtime == "torch"


def test_an_experiment_asking_onnxruntime_of_a_planner_that_cannot_export_is_refused_before_running(
    tmp_path: Path,
) -> None:
    agent = AGENT.format(name="fan", extra="") + 'local_runtime = "onnxruntime"\n'
    with pytest.raises(HybridnavError, match=r"agents\[0\].*local_runtime.*'fake-fan' cannot export"):
        load_experiment(write_config(tmp_path, agent))
    load_experiment(write_config(tmp_path, AGENT.format(name="fan", extra="") + 'local_runtime = "auto"\n'))


def test_a_part_onnx_cannot_express_is_refused_in_one_line() -> None:
    from torch import nn

    from hybridnav.models.export import ExportedGraph

    with pytest.raises(HybridnavError, match=r"^pool: cannot export to ONNX \(.*local_runtime = \"torch\""):
        ExportedGraph(nn.AdaptiveAvgPool2d(4), (torch.zeros(1, 2, 7, 7),), "pool")
