"""The classical rows of eval/configs/classical-vs-learned.toml: the ceiling agent keeps succeeding on a fixed set.

The ceiling (ground-truth map + grid A* + dwa-oracle + corridor + mpc, on the rough terrain with its real
sensors) is what calibrates the harness
(docs/classical.md): if it stops reaching goals, a world, success rule, stack or tracker change broke
something every agent depends on, and this test says so before a sweep does.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

from hybridnav.config import load_toml
from hybridnav.eval.closed_loop.experiment import parse_experiment
from hybridnav.eval.closed_loop.store import ResultStore
from hybridnav.eval.closed_loop.sweep import run_sweep
from hybridnav.eval.report import agent_class

CONFIG = Path(__file__).resolve().parents[1] / "eval" / "configs" / "classical-vs-learned.toml"


def _toml_table(table: dict) -> str:
    def value(v: object) -> str:
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{k} = {value(x)}" for k, x in v.items()) + " }"
        return f'"{v}"' if isinstance(v, str) else repr(v)

    return "\n".join(f"{k} = {value(v)}" for k, v in table.items())


def test_the_shipped_experiment_has_every_class():
    exp = parse_experiment(load_toml(CONFIG), CONFIG)  # its checkpoints are trained by `reproduce`, not shipped
    classes = {a.name: agent_class(a.to_dict(), a.checkpoint is not None) for a in exp.agents}
    assert classes["ceiling: oracle map + A* + DWA"] == "classical"
    assert {classes[a] for a in ("GBPM + A* + DWA", "GBPM + BIT* + DWA", "GBPM + FMT* + DWA")} == {"classical"}
    assert classes["GBPM + BIT* + LBPM"] == "hybrid"
    assert {classes[a] for a in ("LBPM+GBPM", "GNM", "ViKiNG")} == {"learned"}
    assert [s.name for s in exp.scenarios] == ["easy", "medium", "hard", "route 65 m"] and len(exp.seeds) >= 30


def test_the_ceiling_agent_reaches_every_goal_of_a_fixed_set(tmp_path: Path):
    ceiling = tomllib.loads(CONFIG.read_text())["agents"][0]
    assert ceiling["name"].startswith("ceiling")
    path = tmp_path / "ceiling.toml"
    path.write_text(f"""
[experiment]
seeds = 3
worlds = 3

[world]
name = "mujoco-outdoor"
size_m = 60
gnss_noise_m = 0.5

[[agents]]
{_toml_table(ceiling)}

[[scenarios]]
name = "easy"
difficulty = "easy"
time_limit_s = 40

[[scenarios]]
name = "hard"
difficulty = "hard"
time_limit_s = 90

[[scenarios]]
name = "route 30 m"
kind = "route"
route_length_m = 30
waypoint_radius_m = 3.0  # GNSS under canopy is 1.5 m off (1 sigma): a 2 m gate is luck (docs/classical.md)
time_limit_s = 120
""")
    summary = run_sweep(path, tmp_path / "o", workers=0)
    assert summary["failed"] == 0, summary["failures"]
    rows = ResultStore(tmp_path / "o").rows()
    missed = [
        (r.scenario, r.seed, r.metrics["collisions"], round(r.metrics["final_goal_distance_m"], 1))
        for r in rows
        if not r.metrics["success"]
    ]
    assert len(rows) == 9 and missed == []
