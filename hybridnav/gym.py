"""Registers the Gymnasium environments on import: `import hybridnav.gym`, then `gymnasium.make(...)`.

Gymnasium 1.x no longer loads plugin entry points, so registration happens here, by module import (or in one
line, `gymnasium.make("hybridnav.gym:hybridnav/RoughOutdoor-v0")`, which imports this module first). The entry
points are strings, so nothing of the harness is imported until an environment is made.
"""

from __future__ import annotations

from hybridnav.errors import HybridnavError

try:
    import gymnasium
except ImportError as exc:  # an optional extra: say how to get it
    raise HybridnavError("hybridnav.gym needs gymnasium; install it with `pip install hybridnav[gym]`") from exc

ENTRY_POINT = "hybridnav.eval.closed_loop.gym_env:NavigationEnv"
ENVIRONMENTS = {"hybridnav/RoughOutdoor-v0": "rough", "hybridnav/FlatOutdoor-v0": "flat"}

for env_id, terrain in ENVIRONMENTS.items():
    if env_id not in gymnasium.registry:
        gymnasium.register(env_id, entry_point=ENTRY_POINT, kwargs={"terrain": terrain})
