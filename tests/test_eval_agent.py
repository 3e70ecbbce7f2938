"""The navigation stack's timing in the harness: renders only when needed, 4 Hz context whatever the decision
rate, replanning."""

from __future__ import annotations

import fake_components as fakes
import numpy as np
import pytest
import torch

from hybridnav.config import ComponentSpec
from hybridnav.eval.closed_loop.agent import build_agent
from hybridnav.eval.closed_loop.episode import run_episode
from hybridnav.eval.closed_loop.scenarios import EpisodePlan
from hybridnav.eval.closed_loop.specs import AgentSpec, ScenarioSpec
from hybridnav.geometry import point_to_polyline
from hybridnav.interfaces import GlobalPlanner
from hybridnav.nav.config import StackConfig
from hybridnav.nav.stack import Mission, Robot
from hybridnav.registry import register
from hybridnav.types import Candidates, Command, RasterMap, Route


class ClockWorld(fakes.FakeWorld):
    """Every rendered frame is a flat image whose value is the step index, and renders are counted."""

    def reset(self, seed=None, options=None):
        self.steps, self.rendered = 0, [0]
        return super().reset(seed, options)

    def _obs(self, render: bool):
        obs = super()._obs(render)
        if render:
            self.rgb = np.full((24, 32, 3), self.steps % 256, np.uint8)
            obs.rgb = self.rgb
        return obs

    def step(self, command: Command, render: bool = True):
        self.steps += 1
        if render:
            self.rendered.append(self.steps)
        return super().step(command, render)


@register("local_model", "spy")
class Spy(fakes.FakeFan):
    seen: list[tuple[list[int], int]] = []

    def propose(self, decision, num_candidates, **kw) -> Candidates:
        context, current = decision.context, decision.current
        Spy.seen.append(
            ([int(round(float(c[0, 0, 0]) * 255)) for c in context], int(round(float(current[0, 0, 0]) * 255)))
        )
        return super().propose(decision, num_candidates, **kw)


@register("global_planner", "far-route")
class FarRoute(GlobalPlanner):
    """A route that either passes through the start or lies `offset` metres away from it."""

    def __init__(self, offset: float = 0.0) -> None:
        self.offset = offset

    def plan(self, cost: RasterMap, start: np.ndarray, goal: np.ndarray, time_budget: float) -> Route:
        shift = np.array([0.0, self.offset])
        return Route(np.array([start + shift, goal + shift]), True)


def spec(local: str = "spy", decision_hz: float = 4.0, planner: ComponentSpec | None = None, **params) -> AgentSpec:
    return AgentSpec(
        "a",
        ComponentSpec("local_model", local, {"context_size": 2}),
        ComponentSpec("selector", "fake-toward-goal"),
        ComponentSpec("tracker", "fake-pursuit"),
        global_model=ComponentSpec("global_model", "fake-truth") if planner else None,
        global_planner=planner,
        stack=StackConfig(decision_hz=decision_hz, **params),
    )


def plan_for(world: fakes.FakeWorld, goal: tuple[float, float] = (8.0, 0.0)) -> EpisodePlan:
    goals = np.array([goal], dtype=float)
    return EpisodePlan(np.array([-8.0, 0.0, 0.0]), goals, world.georef.to_latlon(goals), 16.0, "straight line", 16.0)


def test_a_route_time_limit_follows_the_reference_route_and_is_stored() -> None:
    """16 m of reference route at 4 m/s is 4 s, above the 2 s floor and below the 60 s ceiling; a fixed limit
    ignores the route."""
    route = ScenarioSpec("s", time_limit="route", route_speed_m_s=4.0, time_limit_floor_s=2.0)
    assert route.episode_time_limit(16.0) == 4.0 and route.episode_time_limit(1.0) == 2.0
    assert route.episode_time_limit(1e6) == 60.0 and ScenarioSpec("s").episode_time_limit(16.0) == 60.0
    world, agent = ClockWorld(obstacles=0), build_agent(spec())
    metrics, traj = run_episode(world, agent, plan_for(world, (19.0, 19.0)), route, 0)
    assert metrics["time_limit_s"] == 4.0 and metrics["episode_time_s"] == pytest.approx(4.0)


@pytest.mark.parametrize("decision_hz", [4.0, 2.0])
def test_context_is_4hz_and_renders_only_when_needed(decision_hz: float) -> None:
    torch.manual_seed(0)
    world, agent = ClockWorld(obstacles=0), build_agent(spec(decision_hz=decision_hz))
    Spy.seen = []
    metrics, _ = run_episode(world, agent, plan_for(world, (19.0, 19.0)), ScenarioSpec("s", time_limit_s=3.0), 0)
    assert metrics["decisions"] == len(Spy.seen) == int(3.0 * decision_hz)  # act() sees t = 0 … 2.9 s
    # Captures every 0.25 s fall on steps 0, 3, 5, 8, 10, …: only those steps are rendered.
    captures = sorted({int(np.ceil(k * 2.5 - 1e-9)) for k in range(13)})
    assert world.rendered == [s for s in captures if s <= world.steps]
    for context, current in Spy.seen[2:]:
        # The current frame is the fresh one; the context frames sit ~0.5 s and ~0.25 s earlier.
        assert current in captures
        assert abs(context[0] - (current - 5)) <= 1 and abs(context[1] - (current - 2.5)) <= 1


def test_goal_from_gnss_is_exact_without_noise_and_noisy_with_it() -> None:
    for noise, tol in ((0.0, 1e-6), (3.0, None)):
        world, stack = fakes.FakeWorld(obstacles=0, gnss_noise_m=noise), build_agent(spec(local="fake-fan")).stack
        obs, _ = world.reset(seed=1, options={"start": (-8.0, 0.0, 0.0)})
        stack.reset(
            obs, Robot(world.camera, world.georef, world.dt), Mission(world.georef.to_latlon(np.array([[5.0, 5.0]])))
        )
        stack.act(obs)
        err = np.linalg.norm(stack.goal_estimate() - [5.0, 5.0])
        assert err < tol if tol else err > 0.1


@pytest.mark.parametrize("offset, many", [(0.0, False), (10.0, True)])
def test_replans_only_when_strayed_from_route(offset: float, many: bool) -> None:
    world = fakes.FakeWorld(obstacles=0)
    agent = build_agent(
        spec(
            local="fake-fan",
            planner=ComponentSpec("global_planner", "far-route", {"offset": offset}),
            replan_distance_m=3.0,
        )
    )
    metrics, _ = run_episode(world, agent, plan_for(world), ScenarioSpec("s", time_limit_s=2.0), 0)
    assert (metrics["replans"] == metrics["decisions"]) if many else (metrics["replans"] == 1)


def test_point_to_polyline() -> None:
    line = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])
    assert point_to_polyline(np.array([5.0, 2.0]), line) == pytest.approx(2.0)
    assert point_to_polyline(np.array([12.0, 5.0]), line) == pytest.approx(2.0)
    assert point_to_polyline(np.array([-3.0, -4.0]), line) == pytest.approx(5.0)


def test_agent_loads_a_trained_checkpoint(tmp_path) -> None:
    from hybridnav.checkpoint import save_checkpoint

    torch.manual_seed(123)
    trained = fakes.FakeFan(context_size=3)
    save_checkpoint(tmp_path / "ckpt", trained, "fake-fan")
    agent = build_agent(
        AgentSpec(
            "a",
            ComponentSpec("local_model", "fake-fan"),
            ComponentSpec("selector", "fake-toward-goal"),
            ComponentSpec("tracker", "fake-pursuit"),
            checkpoint=str(tmp_path / "ckpt"),
        )
    )
    assert not agent.random_init and agent.stack.local_planner.context_size == 3
    assert torch.equal(agent.stack.local_planner.mix.weight, trained.mix.weight)


@pytest.mark.parametrize("stop", [True, False])
def test_collisions_counted_and_optionally_end_the_episode(stop: bool) -> None:
    world = fakes.FakeWorld(obstacles=1)
    cx, cy, r = world.circles[0]
    goals = np.array([[cx + r + 3.0, cy]])
    plan = EpisodePlan(np.array([cx - r - 1.5, cy, 0.0]), goals, world.georef.to_latlon(goals), 10.0, "test", 10.0)
    metrics, traj = run_episode(
        world, build_agent(spec(local="fake-fan")), plan, ScenarioSpec("s", time_limit_s=6.0, stop_on_collision=stop), 0
    )
    assert metrics["collisions"] >= 1 and not metrics["success"]  # drove straight into the obstacle
    assert (metrics["episode_time_s"] < 5.0) if stop else (metrics["episode_time_s"] == pytest.approx(6.0))
