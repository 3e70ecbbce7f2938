"""docs/experiments.md is generated from the code and kept in sync; docs only cite files that exist."""

from __future__ import annotations

import re
from pathlib import Path

from hybridnav.eval.closed_loop.experiment import ExperimentSettings, agent_schema
from hybridnav.eval.closed_loop.schema_doc import attribute_docs, experiment_reference
from hybridnav.eval.closed_loop.specs import AgentSpec, ScenarioSpec
from hybridnav.nav.config import StackConfig
from hybridnav.nav.topomap import TopomapConfig

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "experiments.md"


def test_experiments_md_is_what_hybridnav_eval_keys_prints():
    assert DOC.read_text(encoding="utf-8") == experiment_reference(), (
        "docs/experiments.md is stale; regenerate it with `hybridnav eval keys > docs/experiments.md`"
    )


def test_every_file_key_has_a_meaning():
    for cls in (ExperimentSettings, ScenarioSpec, StackConfig, TopomapConfig):
        assert set(attribute_docs(cls)) == set(cls.__dataclass_fields__), cls
    agent_docs = {**attribute_docs(AgentSpec), **attribute_docs(StackConfig), **attribute_docs(TopomapConfig)}
    assert set(agent_schema().keys) <= set(agent_docs)


def _cited(path: Path) -> set[str]:
    """Relative Markdown links (in .md files) and docs/*.md mentions (anywhere)."""
    text = path.read_text(encoding="utf-8")
    links = {m for m in re.findall(r"\]\(([^)#\s]+)", text) if "://" not in m} if path.suffix == ".md" else set()
    return links | set(re.findall(r"\bdocs/[\w./-]+\.md\b", text))


def test_docs_cite_only_files_in_the_repository():
    missing = []
    for path in [
        ROOT / "README.md",
        *(ROOT / "docs").glob("*.md"),
        *(p for d in ("hybridnav", "eval", "planners", "baselines", "benchmarks") for p in (ROOT / d).rglob("*.py")),
    ]:
        for ref in _cited(path):
            target = (ROOT / ref) if ref.startswith("docs/") else (path.parent / ref)
            if not target.exists():
                missing.append(f"{path.relative_to(ROOT)} → {ref}")
    assert missing == []
