"""Simulator truth a robot never has, entering the navigation stack through one named door.

Ablation upper bounds, like the ground-truth global model, need it; nothing else may see it. The
harness builds PrivilegedInputs from its world; a component that reads them implements
PrivilegedObserver, and the stack refuses to start an episode for it without them, so a robot's
stack can never lean on truth by accident.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

from hybridnav.types import RasterMap


@dataclass(frozen=True)
class PrivilegedInputs:
    """What only a simulator knows about this episode's world."""

    cost_grid: RasterMap  # true traversal cost in [0, 1], 1 lethal (World.cost_grid())


class PrivilegedObserver(ABC):
    """A component that reads simulator truth; the stack hands it the truth once per episode."""

    @abstractmethod
    def observe_privileged(self, truth: PrivilegedInputs) -> None:
        """Called at the start of every episode, before the component's other methods."""
