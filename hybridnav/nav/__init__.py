"""The navigation stack as a library object: what a robot runs, with no simulator or harness in it."""

from hybridnav.nav.config import StackConfig
from hybridnav.nav.stack import Decision, Mission, NavigationStack, Robot
from hybridnav.nav.topomap import TopomapConfig

__all__ = ["Decision", "Mission", "NavigationStack", "Robot", "StackConfig", "TopomapConfig"]
