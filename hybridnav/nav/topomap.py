"""Topological-map navigation: localise on a prior traversal by predicted temporal distance, as visualnav deploys
GNM, ViNT and NoMaD (`deployment/src/navigate.py` of visualnav-transformer; settings in docs/facts.md).

A prior traversal is a list of node images recorded at a fixed spacing along a route, the last one at the goal.
At each decision the local model is asked, once per node image in a window around the last localised node,
what it would do to reach that image; the node it predicts the smallest temporal distance to is where the robot
is. If that distance is under the close threshold the robot is as good as there, and the subgoal is the next
node; otherwise the localised node itself. The subgoal's candidates go on to the selector and the tracker.
Localising to the last node means the model believes it is at the goal, and the robot stops there, as
visualnav's controller does on `reached_goal` (`topomap_arrival = "localised"`). A distance head whose error is
near the node spacing localises to the last node from several nodes short of it, and stops there for good;
`topomap_arrival = "close"` also asks that the predicted distance to the last node be under the close threshold,
the rule by which navigate.py counts every other node reached.

Nothing here knows one model from another: any local planner that takes a goal image (`propose` with
`DecisionInput.goal`) and predicts a temporal distance (`Candidates.distance`) navigates this way. A planner whose
proposals are costly and whose distance is not (NoMaD's diffusion) may also give `goal_distance` (DistanceToGoal):
localisation then asks it of every node, and proposes once, for the subgoal.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Annotated, Any, Protocol, runtime_checkable

import numpy as np

from hybridnav.errors import HybridnavError
from hybridnav.schema import NonNegative, Range, checked
from hybridnav.types import Candidates, DecisionInput

ARRIVAL_RULES = ("localised", "close")


@checked
@dataclass(frozen=True)
class TopomapConfig:
    topomap_radius: Annotated[int, Range(ge=0, le=100, why="each node in the window costs one model call")] = 4
    """Topological map: nodes behind the last localised node that localisation looks at (it looks one more
    ahead), navigate.py's --radius (docs/facts.md)."""
    topomap_close_threshold: NonNegative = 3.0
    """Topological map: a predicted temporal distance (steps of 0.25 s) under which the localised node counts as
    reached and the next node becomes the subgoal, navigate.py's --close-threshold (docs/facts.md)."""
    topomap_arrival: str = "localised"
    """Topological map: when the robot stops at the goal. "localised": once localised to the last node, as
    navigate.py's reached_goal; "close": once localised to it with a predicted distance under the close
    threshold (docs/plugins.md, "On a topological map")."""

    def __post_init__(self) -> None:
        if self.topomap_arrival not in ARRIVAL_RULES:
            raise HybridnavError(
                f"key 'topomap_arrival' must be one of {', '.join(ARRIVAL_RULES)}, got {self.topomap_arrival!r}"
            )


@runtime_checkable
class DistanceToGoal(Protocol):
    """What a local planner may add for topological maps: the temporal distance (steps) to the decision's goal
    image alone, without proposing actions."""

    def goal_distance(self, decision: DecisionInput) -> float: ...


def node_distance(candidates: Candidates) -> float:
    """The model's temporal distance to one node: the smallest finite one over its candidates (all candidates of
    a goal-conditioned proposal share the goal), inf when it gives none."""
    d = np.asarray(candidates.distance, dtype=np.float64).reshape(-1)
    d = d[np.isfinite(d)]
    return float(d.min()) if d.size else float("inf")


def localise(distances: Sequence[float], start: int, previous: int, close_threshold: float) -> tuple[int, int]:
    """(localised node, subgoal node) from the distances to the window's nodes start, start + 1, …

    The localised node is the window's closest by predicted distance; the subgoal is the next one when that
    distance is under the close threshold, never past the window's end (the window ends at the last node at the
    latest). A window where the model gives no finite distance leaves the robot where it was localised."""
    d = np.asarray(distances, dtype=np.float64)
    if not np.isfinite(d).any():
        return previous, previous
    best = int(np.argmin(np.where(np.isfinite(d), d, np.inf)))
    subgoal = min(best + int(d[best] < close_threshold), len(d) - 1)
    return start + best, start + subgoal


class TopologicalMap:
    """One episode's traversal: the node images, and where the model last localised the robot on them."""

    def __init__(self, nodes: Sequence[Any], config: TopomapConfig) -> None:
        if not nodes:
            raise ValueError("a topological map needs at least one node")
        self.nodes, self.config = list(nodes), config
        self.node = 0  # the last localised node; an episode starts at the traversal's start
        self.subgoal = 0
        self.node_distance = float("inf")  # the model's distance to the localised node at the last decision
        self.localised: list[tuple[float, int]] = []  # (robot clock, localised node) per decision, for the record

    @property
    def last(self) -> int:
        return len(self.nodes) - 1

    @property
    def at_goal(self) -> bool:
        """The model believes the robot is at the goal: localised to the last node (and, with arrival "close",
        nearer to it than the close threshold)."""
        if self.node != self.last:
            return False
        return self.config.topomap_arrival == "localised" or self.node_distance < self.config.topomap_close_threshold

    def window(self) -> range:
        """The nodes localisation looks at: radius behind the last localised node to radius + 1 ahead."""
        r = self.config.topomap_radius
        return range(max(self.node - r, 0), min(self.node + r + 1, self.last) + 1)

    def propose(
        self,
        propose: Callable[[DecisionInput], Candidates],
        decision: DecisionInput,
        goal_id: Callable[[int], Any],
        distance: Callable[[DecisionInput], float] | None = None,
    ) -> Candidates:
        """Localise on the window's nodes (the decision with each node as its goal image, named goal_id(node) for
        caches) and return the subgoal's candidates: with `distance`, one distance per node and one proposal for
        the subgoal; without, one proposal per node, whose candidates give the distance."""
        window = self.window()
        asks = [replace(decision, goal=self.nodes[i], goal_id=goal_id(i)) for i in window]
        if distance is None:
            proposals = [propose(d) for d in asks]
            distances = [node_distance(c) for c in proposals]
        else:
            proposals, distances = [], [distance(d) for d in asks]
        self.node, self.subgoal = localise(distances, window.start, self.node, self.config.topomap_close_threshold)
        self.node_distance = float(distances[self.node - window.start])
        self.localised.append((decision.scene.time if decision.scene is not None else float("nan"), self.node))
        return proposals[self.subgoal - window.start] if proposals else propose(asks[self.subgoal - window.start])
