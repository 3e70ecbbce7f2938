"""An experiment's agent: the library's NavigationStack built from an AgentSpec through the registry.

The harness only drives the stack (hybridnav.nav); what the agent is made of and how it navigates
live there. This module adds what the harness reports about an agent: whether its local planner is
learned at all, and whether a learned one runs without trained weights.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from hybridnav.eval.closed_loop.specs import AgentSpec
from hybridnav.interfaces import LearnedLocalModel, LocalPlanner
from hybridnav.nav.stack import NavigationStack


@dataclass(frozen=True)
class Agent:
    """Built once per worker and agent, reset per episode through its stack."""

    spec: AgentSpec
    stack: NavigationStack
    random_init: bool  # a learned local model without a checkpoint (flagged in reports); a plugin planner is not
    learned: bool  # the local planner has weights (a LearnedLocalModel): what classes agents in the reports


def build_local_planner(spec: AgentSpec) -> LocalPlanner:
    if spec.checkpoint is not None:
        from hybridnav.checkpoint import load_model

        planner = load_model(spec.checkpoint)
    else:
        planner = spec.local_model.build()
    if isinstance(planner, torch.nn.Module):
        planner.eval()
    return planner


def build_agent(spec: AgentSpec) -> Agent:
    # Built in this order, under the caller's seed, so untrained weights depend only on the spec.
    local = build_local_planner(spec)
    global_model = spec.global_model.build() if spec.global_model else None
    global_planner = spec.global_planner.build() if spec.global_planner else None
    topomap = spec.topomap if spec.topological_map else None
    stack = NavigationStack(
        local, spec.selector.build(), spec.tracker.build(), global_model, global_planner, spec.stack, topomap
    )
    learned = isinstance(local, LearnedLocalModel)
    return Agent(spec, stack, random_init=spec.checkpoint is None and learned, learned=learned)
