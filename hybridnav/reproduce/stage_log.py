"""reproduce.json: the plan, and each stage's wall time and commit, saved after every stage, so a rerun resumes
where the last one stopped and the times add up over the runs that worked on a stage."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

from hybridnav.io import read_json, write_json
from hybridnav.reproduce.plans import Plan
from hybridnav.source_identity import checkout_commit


class StageLog:
    """reproduce.json: the plan, and each stage's wall time and commit, saved after every stage."""

    def __init__(self, out: Path, plan_name: str, plan: Plan, seed: int, terrain: str) -> None:
        self.path = out / "reproduce.json"
        fix = f"delete it to run the plan from its start, or give another --out than {out}"
        previous = read_json(self.path, fix) if self.path.is_file() else {}
        same = previous.get("plan") == plan_name and previous.get("seed") == seed and previous.get("terrain") == terrain
        self.doc: dict[str, Any] = {
            "plan": plan_name,
            "seed": seed,
            "terrain": terrain,
            "plan_sizes": asdict(plan),
            "stages": previous.get("stages", {}) if same else {},
        }

    def run(self, stage: str, work: Callable[[], Any]) -> Any:
        start = time.perf_counter()
        result = work()
        entry = self.doc["stages"].setdefault(stage, {"wall_s": 0.0, "runs": 0})
        entry["wall_s"] = round(entry["wall_s"] + time.perf_counter() - start, 1)
        entry["runs"] += 1
        entry["done"] = True
        commits, commit = entry.setdefault("commits", []), checkout_commit()  # a resumed stage may end on newer code
        if commit not in commits:
            commits.append(commit)
        self.save()
        return result

    def done(self, stage: str) -> bool:
        """Whether an earlier run finished `stage` (for stages that are not resumable inside)."""
        return bool(self.doc["stages"].get(stage, {}).get("done"))

    def save(self, **extra: Any) -> None:
        self.doc.update(extra)
        self.doc["total_wall_s"] = round(sum(s["wall_s"] for s in self.doc["stages"].values()), 1)
        write_json(self.path, self.doc, sort_keys=False)
