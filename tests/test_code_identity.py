"""Each episode stores the code that ran it; a resume after a component's source changed is refused or restarted."""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

from test_bad_inputs import assert_refused, run_cli
from test_eval_harness import agent, write_config

from hybridnav.eval.closed_loop.store import CODE, ResultStore
from hybridnav.eval.closed_loop.sweep import run_sweep
from hybridnav.eval.report import write_report

PLUGIN = '''
import fake_components
from hybridnav.registry import register


@register("tracker", "my-pursuit")
class MyPursuit(fake_components.Pursuit):
    """A plugin tracker, as a user following docs/plugins.md writes one."""
'''


def sweep_with_a_plugin(tmp: Path) -> tuple[Path, Path]:
    plugin = tmp / "my_tracker.py"
    plugin.write_text(PLUGIN)
    mine = agent("mine").replace('tracker = "fake-pursuit"', 'tracker = "my-pursuit"')
    path = write_config(tmp, mine + agent("theirs"), seeds=1)
    path.write_text(path.read_text().replace("plugins = [", 'plugins = ["my_tracker.py", '))
    return path, plugin


def codes(out: Path) -> dict[str, dict]:
    with ResultStore(out, create=False) as store:
        return {r.agent: r.agent_config.get(CODE) for r in store.rows()}


def test_a_changed_plugin_is_refused_on_resume_and_restart_runs_its_episodes_again(tmp_path: Path, capsys) -> None:
    path, plugin = sweep_with_a_plugin(tmp_path)
    out = tmp_path / "o"
    assert run_sweep(path, out, workers=0)["ran"] == 2
    stored = codes(out)
    tracker = stored["mine"]["tracker"]
    assert tracker["name"] == "my-pursuit" and tracker["version"] is None and len(tracker["modules"]) == 1
    assert set(stored["mine"]) == {"world", "reference_planner", "local_model", "selector", "tracker"}
    assert stored["theirs"]["tracker"]["modules"].keys() == stored["mine"]["local_model"]["modules"].keys()
    assert stored["mine"]["world"]["version"] == stored["mine"]["local_model"]["version"] is None  # the fakes

    plugin.write_text(PLUGIN + "\n# propose() changed\n")
    before = (out / "results.sqlite").read_bytes()
    code, text = run_cli(["eval", "run", str(path), "--out", str(out), "--workers", "0"], capsys)
    assert_refused(code, text, f"the code of tracker 'my-pursuit' changed ({plugin.resolve()})", 0)
    assert "pass --restart to run the episodes whose code changed again" in text
    assert (out / "results.sqlite").read_bytes() == before

    code, text = run_cli(["eval", "run", str(path), "--out", str(out), "--workers", "0", "--restart"], capsys)
    assert code == 0 and "1 episodes run (1 ok, 0 failed), 1 already stored" in text, text
    assert codes(out)["mine"]["tracker"] != tracker
    assert run_sweep(path, out, workers=0)["ran"] == 0  # identity now matches: a plain resume

    report = write_report(out, tmp_path / "r").read_text()
    assert "| mine | tracker code | my-pursuit |" in report and "version none" in report


def test_a_store_without_code_identity_resumes_and_reports(tmp_path: Path) -> None:
    path, _ = sweep_with_a_plugin(tmp_path)
    out = tmp_path / "o"
    run_sweep(path, out, workers=0)
    db = sqlite3.connect(out / "results.sqlite")
    for key, config in db.execute("SELECT rowid, agent_config FROM episodes").fetchall():
        old = {k: v for k, v in json.loads(config).items() if k != CODE}
        db.execute("UPDATE episodes SET agent_config = ? WHERE rowid = ?", (json.dumps(old), key))
    db.commit()
    db.close()
    assert run_sweep(path, out, workers=0)["skipped"] == 2
    assert "tracker code" not in write_report(out, tmp_path / "r").read_text()


def test_a_built_in_component_is_identified_by_its_module_its_bases_and_the_hybridnav_version() -> None:
    from hybridnav.config import ComponentSpec
    from hybridnav.eval.closed_loop.code_identity import component_code

    code = component_code(ComponentSpec("tracker", "mpc", {}))
    assert code["version"].startswith("hybridnav ")
    assert {"hybridnav.control.mpc", "hybridnav.interfaces"} <= set(code["modules"])
