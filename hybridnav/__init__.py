"""hybridnav: Dual-BEV Nav as a comparison framework for outdoor robot navigation."""

from hybridnav.errors import HybridnavError
from hybridnav.registry import create, names, register

__all__ = ["HybridnavError", "create", "names", "register"]
