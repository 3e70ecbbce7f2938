"""Topological-map navigation: the localisation rule, the traversal every agent gets, and a drive along one."""

from __future__ import annotations

from dataclasses import replace

import fake_components as fakes
import numpy as np
import pytest
import torch

from hybridnav.config import ComponentSpec
from hybridnav.errors import HybridnavError
from hybridnav.eval.closed_loop.agent import build_agent
from hybridnav.eval.closed_loop.episode import run_episode
from hybridnav.eval.closed_loop.scenarios import FreeSpace, sample_episode
from hybridnav.eval.closed_loop.specs import AgentSpec, ScenarioSpec
from hybridnav.eval.closed_loop.traversal import driver_route, node_poses, traversal_poses, traversal_views
from hybridnav.nav.frames import image_tensor
from hybridnav.nav.topomap import TopologicalMap, TopomapConfig, localise
from hybridnav.planners.grid import GridAStarPlanner
from hybridnav.types import Candidates, DecisionInput

THRESHOLD = 3.0


# ------------------------------------------------------------------------------------------ the localisation rule
def test_the_closest_node_in_the_window_is_localised_and_the_next_is_the_subgoal_once_close() -> None:
    assert localise([9.0, 5.0, 4.0, 7.0], start=3, previous=4, close_threshold=THRESHOLD) == (5, 5)  # far: itself
    assert localise([9.0, 2.0, 4.0, 7.0], start=3, previous=4, close_threshold=THRESHOLD) == (4, 5)  # close: next
    assert localise([9.0, 7.0, 4.0, 1.0], start=3, previous=4, close_threshold=THRESHOLD) == (6, 6)  # window's end
    assert localise([np.nan, np.inf], start=2, previous=3, close_threshold=THRESHOLD) == (3, 3)  # no finite distance
    assert localise([np.nan, 5.0], start=2, previous=2, close_threshold=THRESHOLD) == (3, 3)


def candidates(distance: float) -> Candidates:
    return Candidates(np.zeros((1, 5, 4)), np.array([distance]), np.full((1, 2), np.nan))


def drive(topomap: TopologicalMap, where: float) -> list[int]:
    """One decision with the robot at node position `where`: distances grow with the gap in nodes."""
    asked: list[int] = []

    def propose(decision: DecisionInput) -> Candidates:
        asked.append(int(decision.goal))
        return candidates(4.0 * abs(float(decision.goal) - where))

    topomap.propose(propose, DecisionInput(), lambda i: i)
    return asked


def test_with_a_distance_alone_localisation_proposes_once_for_the_subgoal() -> None:
    """A planner with goal_distance (NoMaD) is asked the distance of every node in the window and one proposal,
    for the subgoal; the localisation is the one its proposals' distances would give."""
    nodes = [torch.full((3, 4, 4), float(i)) for i in range(8)]
    truth = [6.0, 4.0, 2.0, 5.0, 8.0, 9.0, 9.0, 9.0]  # node 2 is closest and under the threshold: subgoal 3
    proposed: list[float] = []

    def propose(d: DecisionInput) -> Candidates:
        proposed.append(float(d.goal[0, 0, 0]))
        return Candidates(np.zeros((1, 5, 4)), np.array([truth[int(d.goal[0, 0, 0])]]), np.full((1, 2), np.nan))

    def distance(d: DecisionInput) -> float:
        return truth[int(d.goal[0, 0, 0])]

    decision = DecisionInput(current=torch.zeros(3, 4, 4), context=None)
    both = TopologicalMap(nodes, TopomapConfig()), TopologicalMap(nodes, TopomapConfig())
    both[0].propose(propose, decision, lambda i: i)
    assert proposed == [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]  # one proposal per node of the window
    proposed.clear()
    chosen = both[1].propose(propose, decision, lambda i: i, distance)
    assert proposed == [3.0] and (both[1].node, both[1].subgoal) == (both[0].node, both[0].subgoal) == (2, 3)
    assert chosen.distance[0] == truth[3]


def test_the_window_spans_radius_behind_to_radius_plus_one_ahead_and_never_passes_the_last_node() -> None:
    nodes = [torch.tensor(float(i)) for i in range(12)]
    topomap = TopologicalMap(nodes, TopomapConfig(topomap_radius=2, topomap_close_threshold=THRESHOLD))
    assert drive(topomap, 0.0) == [0, 1, 2, 3]  # nothing behind the start
    assert (topomap.node, topomap.subgoal) == (0, 1)
    assert drive(topomap, 3.4) == [0, 1, 2, 3]  # the robot is 3.4 nodes on, but only 3 was in the window
    assert (topomap.node, topomap.subgoal) == (3, 3)  # 2.4 steps from 3 is close, but 4 was outside the window
    assert drive(topomap, 3.4) == [1, 2, 3, 4, 5, 6]
    assert (topomap.node, topomap.subgoal) == (3, 4)
    assert drive(topomap, 30.0) == [1, 2, 3, 4, 5, 6]  # localisation moves at most radius + 1 nodes a decision
    assert drive(topomap, 30.0) == [4, 5, 6, 7, 8, 9]
    assert drive(topomap, 30.0) == [7, 8, 9, 10, 11]
    assert (topomap.node, topomap.subgoal) == (11, 11) and topomap.at_goal
    assert drive(topomap, 30.0) == [9, 10, 11]
    assert [node for _, node in topomap.localised] == [0, 3, 3, 6, 9, 11, 11]


def test_a_model_that_sees_no_progress_stays_at_its_node() -> None:
    topomap = TopologicalMap([torch.tensor(float(i)) for i in range(8)], TopomapConfig())
    for _ in range(5):
        drive(topomap, 1.0)
    assert (topomap.node, topomap.subgoal) == (1, 2) and not topomap.at_goal


def test_arrival_close_stops_only_once_the_last_node_is_predicted_near() -> None:
    """Localised to the last node from far short of it (a distance head whose error is near the node spacing),
    "localised" stops the robot for good; "close" drives on until the model predicts the goal within the threshold."""
    nodes = [torch.tensor(float(i)) for i in range(4)]
    published = TopologicalMap(nodes, TopomapConfig(topomap_close_threshold=THRESHOLD))
    close = TopologicalMap(nodes, TopomapConfig(topomap_close_threshold=THRESHOLD, topomap_arrival="close"))
    for topomap in (published, close):
        drive(topomap, 30.0)  # every node is far; the last is the least far
    assert published.node == close.node == 3 and published.at_goal and not close.at_goal
    drive(close, 2.6)  # 1.6 steps from the last node: under the threshold
    assert close.node == 3 and close.node_distance == pytest.approx(1.6) and close.at_goal


def test_an_unknown_arrival_rule_is_one_line_naming_the_key() -> None:
    with pytest.raises(HybridnavError, match="key 'topomap_arrival' must be one of localised, close, got 'near'"):
        TopomapConfig(topomap_arrival="near")


# ------------------------------------------------------------------------------------------ the traversal
def episode(world_seed: int = 3, seed: int = 1, dt_s: float = 1.0) -> tuple:
    world = fakes.FakeWorld(size_m=40.0, world_seed=world_seed)
    space = FreeSpace(world, GridAStarPlanner())
    scenario = ScenarioSpec("topo", min_distance_m=10.0, max_distance_m=16.0, traversal=True, traversal_dt_s=dt_s)
    plan = sample_episode(scenario, world, space, seed)
    return world, space, scenario, plan


def test_a_traversal_runs_from_the_start_to_the_goal_at_the_drivers_spacing() -> None:
    world, space, scenario, plan = episode()
    route = driver_route(plan, space)
    assert np.allclose(route[0], plan.start[:2]) and np.allclose(route[-1], plan.goals[-1])
    poses = node_poses(route, world, 1.0, 1.2)
    gaps = np.linalg.norm(np.diff(poses[:, :2], axis=0), axis=1)
    assert np.allclose(poses[0, :2], plan.start[:2]) and np.allclose(poses[-1, :2], plan.goals[-1])
    assert gaps[:-1].max() <= 1.2 + 1e-6 and np.median(gaps[:-1]) > 1.0  # 1 s at 1.2 m/s, shorter in turns
    assert 0.6 - 1e-6 <= gaps[-1] <= 1.8 + 1e-6  # the last tick is dropped within half a step of the goal
    assert np.isfinite(poses).all() and len(poses) >= 8


class SlowStrip(fakes.FakeWorld):
    """Ground at x > 0 slows the robot to half its speed."""

    def speed_factor(self, xy: np.ndarray) -> np.ndarray:
        return np.where(np.asarray(xy)[..., 0] > 0.0, 0.5, 1.0)


def test_nodes_lie_closer_where_the_ground_slows_the_driver() -> None:
    route = np.array([[-10.0, 0.0], [10.0, 0.0]])
    poses = node_poses(route, SlowStrip(obstacles=0), 1.0, 1.2)
    gaps = np.diff(poses[:, 0])
    assert np.allclose(gaps[poses[1:, 0] < -0.1], 1.2) and np.allclose(gaps[poses[:-1, 0] > 0.1][:-1], 0.6)
    assert np.allclose(poses[:, 2], 0.0) and poses[-1, 0] == 10.0


def test_every_agent_gets_the_same_traversal_for_a_seed_and_another_seed_another() -> None:
    world, space, scenario, plan = episode()
    first = traversal_poses(plan, scenario, world, space)
    world2, space2, scenario2, plan2 = episode()  # another worker: its own world, free space and planner
    second = traversal_poses(plan2, scenario2, world2, space2)
    assert np.array_equal(first, second)
    views, views2 = traversal_views(world, first, 7), traversal_views(world2, second, 7)
    assert len(views) == len(first) and all(np.array_equal(a, b) for a, b in zip(views, views2))
    assert not np.array_equal(views[0], views[-1])
    world3, space3, scenario3, plan3 = episode(seed=2)
    assert not np.array_equal(traversal_poses(plan3, scenario3, world3, space3), first)


# ------------------------------------------------------------------------------------------ a drive
def topological_agent(**params: object) -> AgentSpec:
    return AgentSpec(
        "topo",
        ComponentSpec("local_model", "fake-place-oracle"),
        ComponentSpec("selector", "fusion"),
        ComponentSpec("tracker", "pd"),
        topological_map=True,
        topomap=TopomapConfig(**params),
    )


def test_an_image_goal_model_driven_along_a_generated_traversal_advances_to_its_last_node() -> None:
    world, space, scenario, plan = episode()
    plan.traversal = traversal_poses(plan, scenario, world, space)
    agent = build_agent(topological_agent())
    oracle = agent.stack.local_planner
    oracle.learn(traversal_views(world, plan.traversal, 0), plan.traversal)
    # A success radius the robot never enters, so the episode runs on until the model believes it has arrived.
    scenario = ScenarioSpec("topo", time_limit_s=40.0, success_radius_m=0.01, traversal=True)
    metrics, traj = run_episode(world, agent, plan, scenario, 0)
    times, localised = zip(*agent.stack.topomap.localised)
    last = len(plan.traversal) - 1
    assert list(times) == sorted(times) and times[0] == 0.0
    assert localised[-1] == last and metrics["topomap_node"] == last == metrics["topomap_nodes"] - 1
    assert list(localised) == sorted(localised) and len(set(localised)) > last // 2  # node by node, not in a jump
    assert metrics["topomap_node_error"] < 1.0  # an honest model is localised where the robot truly is
    assert max(oracle.asked) == last and agent.stack.path is None  # it stopped once it believed it had arrived
    assert metrics["topomap_true_node"] == last and np.linalg.norm(traj[-1, 1:3] - plan.goals[-1]) < 1.0
    assert metrics["collisions"] == 0


def test_a_model_whose_distances_say_nothing_is_never_localised_past_the_first_node() -> None:
    """The drive above can fail: a model with one distance for every node has no node closer than another. This
    one's waypoints still lead to the goal, so the robot gets there while its localisation stays behind."""
    world, space, scenario, plan = episode()
    plan.traversal = traversal_poses(plan, scenario, world, space)
    agent = build_agent(topological_agent())
    oracle = agent.stack.local_planner
    views = traversal_views(world, plan.traversal, 0)
    oracle.learn(views, plan.traversal)
    honest, goal = oracle.propose, image_tensor(views[-1], oracle.image_size)
    oracle.propose = lambda d, k: Candidates(
        honest(replace(d, goal=goal), k).waypoints, np.array([10.0]), np.full((1, 2), np.nan)
    )
    metrics, _ = run_episode(world, agent, plan, ScenarioSpec("topo", time_limit_s=20.0, traversal=True), 0)
    assert metrics["topomap_node"] == 0 and metrics["topomap_node_error"] > 2.0 and metrics["topomap_true_node"] > 2


def test_a_topological_stack_without_a_traversal_is_refused_in_one_line() -> None:
    world, space, scenario, plan = episode()
    agent = build_agent(topological_agent())
    with pytest.raises(HybridnavError, match="no traversal"):
        run_episode(world, agent, plan, scenario, 0)
