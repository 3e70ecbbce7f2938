"""Which rows belong together in the report: agent classes, paper rows, difficulty bands, one-setting groups."""

from __future__ import annotations

import json
from collections import defaultdict
from typing import Any

from hybridnav.errors import HybridnavError
from hybridnav.eval.closed_loop.metrics import barn_score, spl
from hybridnav.eval.closed_loop.specs import DIFFICULTY_BANDS, ScenarioSpec
from hybridnav.eval.closed_loop.store import CODE, PROVENANCE, EpisodeRow
from hybridnav.interfaces import LearnedLocalModel
from hybridnav.registry import get

DIFFICULTIES = list(DIFFICULTY_BANDS)


def component_name(config: dict[str, Any], key: str) -> str | None:
    value = config.get(key)
    return value.get("name") if isinstance(value, dict) else value


def paper_key(config: dict[str, Any]) -> tuple[str | None, str | None] | None:
    """The paper row an agent reproduces, or None for a variant the paper never ran: with a global planner,
    or with a fusion cost other than the paper's (w_goal > 0). Only such rows get the paper's figures."""
    selector = config.get("selector")
    w_goal = selector.get("w_goal", 0.0) if isinstance(selector, dict) else 0.0
    if config.get("global_planner") or (component_name(config, "selector") == "fusion" and w_goal):
        return None
    return component_name(config, "local_model"), component_name(config, "global_model")


AGENT_CLASSES = ("classical", "hybrid", "learned")


def agent_class(config: dict[str, Any], learned_local_model: bool) -> str:
    """classical: no learned local model; hybrid: a learned one kept in a global planner's route; learned: a
    learned one choosing by itself (with or without a map)."""
    if not learned_local_model:
        return "classical"
    return "hybrid" if config.get("global_planner") else "learned"


def learned_local_model(rows: list[EpisodeRow], config: dict[str, Any]) -> bool:
    """Whether an agent's local planner has weights: as its episodes recorded it, or (a store written before
    they did) as the registry's class says; a planner this process cannot find counts as learned."""
    flags = [r.metrics["learned_local_model"] for r in rows if "learned_local_model" in r.metrics]
    if flags:
        return bool(flags[0])
    try:
        factory = get("local_model", str(component_name(config, "local_model")))
    except HybridnavError:
        return True
    return not isinstance(factory, type) or issubclass(factory, LearnedLocalModel)


def difficulty(row: EpisodeRow) -> str | None:
    """The scenario's band, or for a scenario without one the band its straight-line goal distance falls in."""
    label = row.scenario_config.get("difficulty")
    if label:
        return label
    d = row.metrics.get("goal_distance_m")
    if d is None:
        return None
    names = list(DIFFICULTY_BANDS)  # a stored distance outside every band reads as the nearest band
    return next((name for name in names[:-1] if d <= DIFFICULTY_BANDS[name][1]), names[-1])


def metric_values(rows: list[EpisodeRow], key: str) -> list[Any]:
    """One metric of each row, None where a row lacks it (older stores)."""
    return [r.metrics.get(key) for r in rows]


def _flatten(d: dict[str, Any], prefix: str = "") -> dict[str, str]:
    out: dict[str, str] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):  # an empty table adds no setting (a missing key reads as null)
            out.update(_flatten(v, key + "."))
        else:
            out[key] = json.dumps(v, sort_keys=True)
    return out


def one_setting_groups(configs: dict[str, dict[str, Any]]) -> list[tuple[str, list[tuple[str, str]]]]:
    """[(setting, [(member name, its value), ...])] for members that differ in that one setting only.

    A checkpoint's provenance follows its path, and a component's code identity its name, so neither is a
    setting of its own."""
    own = ("name", PROVENANCE, CODE)
    flat = {name: _flatten({k: v for k, v in cfg.items() if k not in own}) for name, cfg in configs.items()}
    keys = sorted({k for f in flat.values() for k in f})
    out = []
    for key in keys:
        values = {name: f.get(key, "null") for name, f in flat.items()}
        if len(set(values.values())) < 2:
            continue
        groups: dict[str, list[str]] = defaultdict(list)
        for name, f in flat.items():
            rest = json.dumps({k: v for k, v in f.items() if k != key and not k.startswith(key + ".")}, sort_keys=True)
            groups[rest].append(name)
        for members in groups.values():
            if len({values[m] for m in members}) >= 2:
                out.append((key, [(m, values[m]) for m in members]))
    return out


def episode_spl(row: EpisodeRow) -> float | None:
    """SPL from what the episode stored, so episodes stored under an older SPL definition count the same way."""
    shortest, length = row.metrics.get("shortest_path_m"), row.metrics.get("path_length_m")
    if shortest is None or length is None:
        return None
    radius = row.scenario_config.get("success_radius_m", ScenarioSpec.success_radius_m)
    return spl(bool(row.metrics["success"]), float(shortest), float(length), float(radius))


def episode_barn(row: EpisodeRow) -> float | None:
    """BARN score from what the episode stored; None for worlds (or older stores) without a top speed."""
    m = row.metrics
    if m.get("max_speed_mps") is None or m.get("shortest_path_m") is None or m.get("episode_time_s") is None:
        return None
    return barn_score(
        bool(m["success"]), float(m["shortest_path_m"]), float(m["episode_time_s"]), float(m["max_speed_mps"])
    )


def row_order(row: EpisodeRow) -> tuple[str, str, str, int]:
    """The order rows are read in before any seeded bootstrap: the same store gives the same report,
    whatever order its episodes finished in."""
    return row.agent, row.scenario, row.world, row.seed
