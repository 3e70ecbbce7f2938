"""The sweep's result store: one SQLite row per episode, committed the moment the episode ends.

SQLite in WAL mode with one writer (the sweep's parent process) survives a kill at any instant: a
row is either committed or absent, so rerunning the sweep skips exactly the committed keys. Each row
carries a hash of everything that shaped it; resuming with a changed config refuses rather than
silently mixing results from two configurations.
"""

from __future__ import annotations

import json
import math
import sqlite3
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hybridnav.errors import HybridnavError
from hybridnav.eval.closed_loop.code_identity import code_change
from hybridnav.eval.closed_loop.specs import EpisodeTask

STORE_NAME = "results.sqlite"
PROVENANCE = "provenance"  # key of a row's agent_config: the checkpoints and files the agent ran with
CODE = "code"  # key of a row's agent_config: version and source hash of each component (eval.code_identity)
SCHEMA = """
CREATE TABLE IF NOT EXISTS episodes (
    agent TEXT NOT NULL, scenario TEXT NOT NULL, seed INTEGER NOT NULL,
    config_hash TEXT NOT NULL, status TEXT NOT NULL, error TEXT,
    metrics TEXT, trajectory TEXT, goals TEXT, start TEXT, world TEXT,
    agent_config TEXT, scenario_config TEXT, wall_s REAL, finished_at REAL,
    PRIMARY KEY (agent, scenario, seed));
CREATE TABLE IF NOT EXISTS worlds (world TEXT PRIMARY KEY, overhead BLOB, x_min REAL, y_max REAL, resolution REAL);
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT);
"""


@dataclass
class EpisodeRow:
    agent: str
    scenario: str
    seed: int
    status: str
    error: str | None
    metrics: dict[str, Any]
    trajectory: list[list[float]]
    goals: list[list[float]]
    start: list[float]
    world: str
    agent_config: dict[str, Any]
    scenario_config: dict[str, Any]
    wall_s: float


def _json(value: Any) -> str:
    """JSON with NaN written as null, so any reader can parse it."""

    def clean(v: Any) -> Any:
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [clean(x) for x in v]
        return v

    return json.dumps(clean(value), sort_keys=True, default=str)


def _refuse_emptied(path: Path) -> None:
    """A store cut to 0 bytes (a failed copy, a full disk) would open as a new, empty one and every episode would
    quietly run again. A live store can be 0 bytes only while its rows are still in the write-ahead log."""
    wal = path.with_name(path.name + "-wal")
    if path.is_file() and path.stat().st_size == 0 and not (wal.is_file() and wal.stat().st_size > 0):
        raise HybridnavError(
            f"{path}: the result store is empty (0 bytes), so the episodes it held are lost; restore it from a "
            "copy, or delete it to run every episode again"
        )


class ResultStore:
    def __init__(self, path: str | Path, create: bool = True) -> None:
        path = Path(path)
        if path.is_dir() or path.suffix != ".sqlite":
            path = path / STORE_NAME
        if not create and not path.is_file():
            raise HybridnavError(f"{path}: no result store here; pass the --out directory of `hybridnav eval run`")
        _refuse_emptied(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        try:
            self.db = sqlite3.connect(str(path), timeout=30.0)
            self.db.execute("PRAGMA journal_mode=WAL")
            self.db.execute("PRAGMA synchronous=NORMAL")
            self.db.executescript(SCHEMA)
            self.db.commit()
        except sqlite3.DatabaseError as exc:
            # sqlite's words for a folder or file it may not write: that is no broken store to move away
            if isinstance(exc, sqlite3.OperationalError) and ("readonly" in str(exc) or "unable to open" in str(exc)):
                raise HybridnavError(
                    f"{path}: result store is not writable ({exc}); fix the permissions of {path.parent} "
                    "or pass another --out"
                ) from exc
            raise HybridnavError(f"{path}: not a readable result store ({exc}); move it away and rerun") from exc

    def close(self) -> None:
        self.db.close()

    def __enter__(self) -> ResultStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ writing (sweep parent only)
    def set_meta(self, key: str, value: Any) -> None:
        self.db.execute("INSERT OR REPLACE INTO meta(key, value) VALUES (?, ?)", (key, _json(value)))
        self.db.commit()

    def done(
        self, tasks: list[EpisodeTask], retry_failed: bool = False, restart: bool = False
    ) -> set[tuple[str, str, int]]:
        """Keys of `tasks` already stored; a stored key from another configuration is an error, and so is one
        stored by other code (a component's source or version), unless `restart`: then it is left out, to run
        again. Rows stored before code identity was recorded have none to compare and count as stored."""
        stored = {
            (a, s, int(seed)): (h, st, config)
            for a, s, seed, h, st, config in self.db.execute(
                "SELECT agent, scenario, seed, config_hash, status, agent_config FROM episodes"
            )
        }
        out = set()
        for task in tasks:
            if task.key not in stored:
                continue
            chash, status, config = stored[task.key]
            if chash not in (task.config_hash(), task.config_hash(by_content=False)):
                raise HybridnavError(
                    f"{self.path}: episode {task.key} was stored with another configuration (hash {chash}, now "
                    f"{task.config_hash()}): an agent, scenario, world or checkpoint's weights changed (a moved "
                    "checkpoint does not count); use a new --out directory, or delete the store to start over"
                )
            change = code_change(json.loads(config or "{}").get(CODE, {}), task.code)
            if change and not restart:
                raise HybridnavError(
                    f"{self.path}: episode {task.key} was stored before {change}; pass --restart to run the "
                    "episodes whose code changed again, or use a new --out directory"
                )
            if not change and (status == "ok" or not retry_failed):
                out.add(task.key)
        return out

    def put(self, task: EpisodeTask, result: dict[str, Any]) -> None:
        """Store one finished (or failed) episode and commit at once."""
        row = (
            task.agent.name,
            task.scenario.name,
            task.seed,
            task.config_hash(),
            result["status"],
            result.get("error"),
            _json(result.get("metrics", {})),
            _json(result.get("trajectory", [])),
            _json(result.get("goals", [])),
            _json(result.get("start", [])),
            result.get("world_key", ""),
            _json(
                {
                    **task.agent.to_dict(),
                    **({PROVENANCE: task.inputs} if task.inputs else {}),
                    **({CODE: task.code} if task.code else {}),
                }
            ),
            _json(task.scenario.to_dict()),
            float(result.get("wall_s", 0.0)),
            time.time(),
        )
        self.db.execute("INSERT OR REPLACE INTO episodes VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)", row)
        overhead = result.get("overhead")
        if overhead:
            self.db.execute(
                "INSERT OR IGNORE INTO worlds VALUES (?, ?, ?, ?, ?)",
                (result["world_key"], overhead["png"], overhead["x_min"], overhead["y_max"], overhead["resolution"]),
            )
        self.db.commit()

    # ------------------------------------------------------------------ reading
    def rows(self) -> list[EpisodeRow]:
        out = []
        cursor = self.db.execute(
            "SELECT agent, scenario, seed, status, error, metrics, trajectory, goals, start, world, agent_config, "
            "scenario_config, wall_s FROM episodes ORDER BY rowid"
        )
        for r in cursor:
            try:
                out.append(
                    EpisodeRow(
                        r[0],
                        r[1],
                        int(r[2]),
                        r[3],
                        r[4],
                        json.loads(r[5] or "{}"),
                        json.loads(r[6] or "[]"),
                        json.loads(r[7] or "[]"),
                        json.loads(r[8] or "[]"),
                        r[9] or "",
                        json.loads(r[10] or "{}"),
                        json.loads(r[11] or "{}"),
                        float(r[12] or 0.0),
                    )
                )
            except json.JSONDecodeError as exc:
                raise HybridnavError(
                    f"{self.path}: episode {r[:3]} has a corrupt record ({exc}); "
                    "delete that row or rerun the sweep in a new directory"
                ) from exc
        return out

    def statuses(self) -> dict[tuple[str, str, int], str]:
        """Each stored episode's status, by (agent, scenario, seed)."""
        return {
            (a, s, int(seed)): st
            for a, s, seed, st in self.db.execute("SELECT agent, scenario, seed, status FROM episodes")
        }

    def world_keys(self) -> set[str]:
        return {w for (w,) in self.db.execute("SELECT world FROM worlds")}

    def overheads(self) -> dict[str, tuple[bytes, float, float, float]]:
        return {w: (bytes(png), x, y, res) for w, png, x, y, res in self.db.execute("SELECT * FROM worlds")}

    def meta(self) -> dict[str, Any]:
        return {k: json.loads(v) for k, v in self.db.execute("SELECT key, value FROM meta")}
