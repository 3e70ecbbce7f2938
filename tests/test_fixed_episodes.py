"""Behaviour pinned across refactors: 40 fixed episodes give the closed-loop metrics stored before one.

The episodes cover four classical agents (the ceiling, DWA alone, an arc fan with a heuristic and with the
fusion selector) and all three trackers, on the flat world. Wall-clock timings are left out; every other metric
must match to 1e-6 (metrics added after the file was written are not compared). Not 1e-9: on another host of
the same CPU family (2026-12-23) the same code and packages put the ceiling's route episode 4 at a final goal distance
1e-8 m (5e-9 relative) from the stored one, a float-kernel difference between CPUs; any change of behaviour
moves a metric by far more than 1e-6. Regenerate
tests/data/fixed_episodes.json only for a change meant to move behaviour, and say so in the commit.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from hybridnav.eval.closed_loop.store import ResultStore
from hybridnav.eval.closed_loop.sweep import run_sweep

DATA = Path(__file__).resolve().parent / "data"


def _timing(key: str) -> bool:
    return key.endswith("_ms") or "_ms_" in key


def _same(a: object, b: object) -> bool:
    if isinstance(a, float) and isinstance(b, (int, float)):
        return (math.isnan(a) and math.isnan(b)) or math.isclose(a, b, rel_tol=1e-6, abs_tol=1e-6)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return a == b


def test_fixed_episodes_keep_their_metrics(tmp_path: Path):
    summary = run_sweep(DATA / "fixed_episodes.toml", tmp_path / "store", workers=0)
    assert summary["failed"] == 0, summary["failures"]
    rows = sorted(
        [r.agent, r.scenario, r.seed, r.status, {k: v for k, v in r.metrics.items() if not _timing(k)}]
        for r in ResultStore(tmp_path / "store").rows()
    )
    expected = json.loads((DATA / "fixed_episodes.json").read_text())
    assert len(rows) == len(expected) == 40
    for got, want in zip(rows, expected, strict=True):
        assert got[:4] == want[:4]
        changed = {k: (got[4].get(k), v) for k, v in want[4].items() if not _same(got[4].get(k), v)}
        assert not changed, f"{got[:3]}: {changed}"  # metrics added since are not pinned
