"""`hybridnav.reproduce.pipeline.reproduce` from Python, with no command line: the quick plan's stages call the
library functions, and the command each stage prints does what its call does (parsed by the CLI, it gives the
same arguments), so a stage rerun by hand from the log is the stage that ran.

The stages' work is replaced by recorders (the functions themselves are tested on their own, and the whole
quick plan end to end in tests/test_reproduce.py, marked slow)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest


@pytest.fixture
def recorded(monkeypatch: pytest.MonkeyPatch) -> tuple[list[Any], dict[str, list[tuple[Any, ...]]]]:
    import hybridnav.data.make_dataset as make_dataset
    import hybridnav.eval.closed_loop.sweep as sweep
    import hybridnav.eval.offline.map_eval as map_eval
    import hybridnav.eval.offline.temporal_distance as temporal_distance
    import hybridnav.eval.report as report
    import hybridnav.reproduce.pipeline as pipeline
    import hybridnav.train.run as train_run

    steps: list[Any] = []
    calls: dict[str, list[tuple[Any, ...]]] = {}

    def recorder(name: str) -> Any:
        return lambda *a, **k: calls.setdefault(name, []).append((a, k))

    monkeypatch.setattr(pipeline, "run_step", lambda step: steps.append(step) or step.work())
    for module, name in [
        (make_dataset, "generate_dataset"),
        (make_dataset, "generate_map_routes"),
        (train_run, "train_model"),
        (map_eval, "run_map_eval"),
        (temporal_distance, "table_one"),
    ]:
        monkeypatch.setattr(module, name, recorder(name))
    summary = {"ran": 3, "ok": 3, "failed": 0, "skipped": 0, "total": 3, "episodes_per_min": 1.0, "failed_in_store": 0}
    monkeypatch.setattr(
        sweep, "run_sweep", lambda experiment, store, *a: calls.setdefault("sweep", []).append(a) or summary
    )
    monkeypatch.setattr(report, "write_report", lambda store, out: out / "report.md")
    return steps, calls


def test_the_quick_plan_runs_from_python_and_each_printed_command_matches_its_call(recorded, tmp_path: Path):
    from hybridnav.cli.main import build_parser
    from hybridnav.reproduce.pipeline import reproduce

    steps, calls = recorded
    out = tmp_path / "quick"
    assert reproduce("quick", out, seed=3, train_seeds=2, workers=0, device="cpu") == 0

    parser = build_parser()
    parsed = [parser.parse_args(step.argv) for step in steps]
    ((gen_args, gen_kwargs),) = calls["generate_dataset"]
    gen = next(p for p in parsed if p.command == "data" and p.verb == "generate")
    assert gen_args == () and gen_kwargs["out"] == Path(gen.out) == out.resolve() / "data"
    assert (
        (gen_kwargs["worlds"], gen_kwargs["steps"], gen_kwargs["seed"])
        == (gen.worlds, gen.steps, gen.seed)
        == (4, 120, 3)
    )
    assert gen_kwargs["trajectories_per_world"] == gen.trajectories_per_world
    assert gen_kwargs["world_params"] == dict(gen.world_param) == {"size_m": 60, "terrain": "rough"}
    assert gen_kwargs["explore_params"] == dict(gen.explore_param or [])

    trains = [p for p in parsed if p.command == "train"]
    assert [(p.model, p.seed) for p in trains] == [
        *[(m, 3) for m in ("viking", "gnm", "lbpm", "gbpm")],
        *[(m, 4) for m in ("viking", "gnm", "lbpm")],  # GBPM once; the local models per training seed
    ]
    for p, (args, _) in zip(trains, calls["train_model"], strict=True):
        model, data, model_out, settings = args
        assert (model, str(data), str(model_out)) == (p.model, p.data, p.out)
        assert (
            (settings.profile, settings.seed, settings.device)
            == (p.profile, p.seed, p.device)
            == ("quick", p.seed, "cpu")
        )

    ((route_args, _),) = calls["generate_map_routes"]
    routes = next(p for p in parsed if p.command == "data" and p.verb == "routes")
    assert (str(route_args[0]), *route_args[1:]) == (routes.data, routes.routes, routes.extra_worlds)

    ((map_args, map_kwargs),) = calls["run_map_eval"]
    quality = next(p for p in parsed if p.command == "eval" and p.eval_command == "map")
    assert (map_args[0], str(map_args[1]), *map_args[2:]) == (
        quality.models,
        quality.out,
        quality.world_seed,
        quality.worlds,
    )
    assert map_kwargs["world_params"] == {"size_m": quality.size_m, "terrain": quality.terrain}

    ((t1_args, _),) = calls["table_one"]
    table = next(p for p in parsed if p.command == "eval" and p.eval_command == "offline")
    assert (str(t1_args[0]), t1_args[1], str(t1_args[2])) == (table.data, table.models, table.out)
    assert t1_args[3:] == (table.dataset, table.device, table.seed, table.every_recording)
    assert len(table.models) == 3 * 2  # every local model of both training seeds

    log = json.loads((out / "reproduce.json").read_text())
    assert {"data", "map routes", "train gnm", "train gnm seed 4", "table1 (2 training seeds)", "closed loop"} <= set(
        log["stages"]
    )
    assert log["closed_loop"]["ran"] == 3 and calls["sweep"] == [("local", 0, False)]

    # A second run resumes: the stages that keep their own progress are asked again, the finished ones are not.
    steps.clear()
    assert reproduce("quick", out, seed=3, train_seeds=2, workers=0, device="cpu") == 0
    assert not [s for s in steps if s.argv[:2] in (["eval", "map"], ["eval", "offline"])]
