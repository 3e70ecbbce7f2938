"""Generating a dataset from Python: `generate_dataset(out, worlds, steps)` is what `hybridnav data generate` and
`hybridnav reproduce` call.

The world's and the explorer's settings are checked against their declared names, types and ranges before
`out` is created: `size_m=abc` or `sizem=30` used to fail only once the first world was built, and left an
empty folder behind. Rerunning with the same `out` resumes (hybridnav.data.generate).
"""

from __future__ import annotations

import inspect
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from hybridnav.errors import HybridnavError
from hybridnav.outputs import check_output_dir
from hybridnav.schema import check_params


def generate_dataset(
    out: str | Path,
    worlds: int,
    steps: int,
    seed: int = 0,
    trajectories_per_world: int = 1,
    world: str = "mujoco-outdoor",
    world_params: Mapping[str, Any] | None = None,
    explore_params: Mapping[str, Any] | None = None,
    workers: int = 1,
) -> dict[str, Any]:
    """Explore `worlds` worlds (seeds seed*1000 + i) into RECON-format recordings in `out`, `workers` worlds at a
    time; returns the manifest. The recordings do not depend on `workers`."""
    from hybridnav.data.explore import ExploreConfig
    from hybridnav.data.generate import GenerateConfig, RegisteredWorld, generate
    from hybridnav.registry import get
    from hybridnav.workers import local_workers

    check_output_dir(out)
    params = dict(world_params or {})
    check_params(get("world", world), params, where=f"--world-param (world '{world}')")
    if "dt" in inspect.signature(get("world", world)).parameters:
        # Two world steps per 4 Hz record: the worlds' usual 0.1 s does not divide 0.25 s.
        params.setdefault("dt", ExploreConfig().record_dt / 2)
    cfg = GenerateConfig(
        out=Path(out),
        worlds=worlds,
        steps=steps,
        seed=seed,
        trajectories_per_world=trajectories_per_world,
        world=world,
        world_params=params,
        explore_params=dict(explore_params or {}),
    )
    explore = cfg.explore_config()  # unknown or non-numeric settings: one line, before any world is built
    if not 0.0 < explore.goal_min <= explore.goal_max:
        raise HybridnavError(
            f"--explore-param goal_min={explore.goal_min:g}, goal_max={explore.goal_max:g}: need 0 < goal_min ≤ "
            "goal_max (metres to the explorer's goals)"
        )
    manifest = generate(cfg, RegisteredWorld(world, params), local_workers(workers))
    files = sum(len(w["files"]) for w in manifest["worlds"])
    print(
        f"wrote {files} trajectories × {steps} frames in {out} "
        f"({'complete' if manifest['complete'] else 'incomplete'}); check with `hybridnav data inspect {out}`"
    )
    return manifest


def generate_map_routes(
    data: str | Path, routes: int = 300, extra_worlds: int = 0, goal_min: float = 8.0, goal_max: float = 35.0
) -> dict[str, int]:
    """GBPM's camera-free routes in every world of a generated `data` directory (resumed); returns the counts."""
    from hybridnav.data.map_data import generate_routes
    from hybridnav.data.map_routes import ROUTES_DIR, RouteConfig

    counts = generate_routes(Path(data), RouteConfig(routes=routes, goal_min=goal_min, goal_max=goal_max), extra_worlds)
    print(
        f"map routes: {counts['driven']} world(s) driven, {counts['kept']} kept from an earlier run, "
        f"{routes} routes each, in {Path(data) / ROUTES_DIR}; `hybridnav train gbpm --data {data}` "
        "learns from them"
    )
    return counts


def generate_command(
    out: str | Path,
    worlds: int,
    steps: int,
    seed: int = 0,
    trajectories_per_world: int = 1,
    world: str = "mujoco-outdoor",
    world_params: Mapping[str, Any] | None = None,
    explore_params: Mapping[str, Any] | None = None,
) -> list[str]:
    """The `hybridnav data generate` arguments that make the same dataset as generate_dataset(...) with the same
    arguments: printed and recorded beside what was generated, so it can be rerun by hand."""
    value = lambda v: f'"{v}"' if isinstance(v, str) else str(v)  # noqa: E731 - a TOML value, as --world-param reads
    return [
        *("--out", str(out), "--worlds", str(worlds), "--steps", str(steps), "--seed", str(seed)),
        *("--trajectories-per-world", str(trajectories_per_world)),
        *(["--world", world] if world != "mujoco-outdoor" else []),
        *[a for k, v in (world_params or {}).items() for a in ("--world-param", f"{k}={value(v)}")],
        *[a for k, v in (explore_params or {}).items() for a in ("--explore-param", f"{k}={value(v)}")],
    ]
