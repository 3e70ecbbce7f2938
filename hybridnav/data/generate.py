"""`hybridnav data generate`: worlds × trajectories of exploration, written as RECON files.

Resumable by construction: every trajectory file is written atomically and its randomness is a
function of (seed, world index, trajectory index) alone, so rerunning the same command skips the
finished files and regenerates exactly the missing ones. manifest.json records the arguments; a
rerun with different ones into the same directory is refused rather than mixing datasets.
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import math
import os
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from hybridnav.data.explore import ExploreConfig, Explorer
from hybridnav.data.files import atomic_write
from hybridnav.data.recon import write_recon
from hybridnav.errors import HybridnavError
from hybridnav.interfaces import World
from hybridnav.progress import bar
from hybridnav.source_identity import world_generator
from hybridnav.workers import spawn_pool, worker_threads

MANIFEST = "manifest.json"
FORMAT = "hybridnav-generated/1"


@dataclass
class GenerateConfig:
    out: Path
    worlds: int
    steps: int
    seed: int = 0
    trajectories_per_world: int = 1
    world: str = "mujoco-outdoor"
    world_params: dict[str, Any] = field(default_factory=dict)
    explore_params: dict[str, Any] = field(default_factory=dict)  # ExploreConfig fields to override

    def explore_config(self) -> ExploreConfig:
        known = {f.name: f.type for f in fields(ExploreConfig)}
        for key, value in self.explore_params.items():
            if key not in known:
                raise HybridnavError(f"--explore-param {key}: not an exploration setting; settings: {', '.join(known)}")
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise HybridnavError(f"--explore-param {key}={value!r}: expected a finite number")
        return ExploreConfig(**{k: float(v) if known[k] == "float" else v for k, v in self.explore_params.items()})

    def key(self) -> dict[str, Any]:
        """What must match for a rerun to resume this directory."""
        key = {
            "format": FORMAT,
            "seed": self.seed,
            "steps": self.steps,
            "world": self.world,
            "world_params": self.world_params,
            "trajectories_per_world": self.trajectories_per_world,
            # Recordings from two versions of the simulator are two datasets; checkpoints record this too.
            "world_generator": world_generator(),
        }
        if self.explore_params:  # absent when default, so directories generated before the option still resume
            key["explore_params"] = self.explore_params
        return key


WORLDS_PER_SEED = 1000


def world_seed(seed: int, index: int) -> int:
    """Distinct across seeds for index < WORLDS_PER_SEED, and readable in file names."""
    return seed * WORLDS_PER_SEED + index


def trajectory_file(world_seed_: int, j: int) -> str:
    return f"world{world_seed_:06d}_traj{j:03d}.hdf5"


def read_manifest(out: Path) -> dict[str, Any] | None:
    path = out / MANIFEST
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except ValueError as exc:
        raise HybridnavError(
            f"{path}: not valid JSON ({exc}); delete it, or the whole directory, and regenerate"
        ) from exc


def _write_manifest(out: Path, manifest: dict[str, Any]) -> None:
    text = json.dumps(manifest, indent=1)
    atomic_write(out / MANIFEST, lambda tmp: tmp.write_text(text, encoding="utf-8"))


WorldMaker = Callable[[int], World]


@dataclass(frozen=True)
class RegisteredWorld:
    """make_world for a registered world: picklable, so worker processes can build it too."""

    name: str
    params: dict[str, Any]

    def __call__(self, world_seed_: int) -> World:
        from hybridnav.registry import create

        return create("world", self.name, world_seed=world_seed_, **self.params)


def _record_world(
    cfg: GenerateConfig, make_world: WorldMaker, index: int, todo: list[int], on_frame: Callable[[], None]
) -> dict[str, Any]:
    """Drive world `index`'s missing trajectories `todo` into their files; returns its manifest entry.
    Each trajectory's randomness is (seed, world, trajectory), so any process may record any world."""
    out, ws = Path(cfg.out), world_seed(cfg.seed, index)
    names = [trajectory_file(ws, j) for j in range(cfg.trajectories_per_world)]
    world = make_world(ws)
    try:
        explorer = Explorer(world, cfg.explore_config())
        for j in todo:
            rng = np.random.default_rng([cfg.seed, index, j])
            write_recon(out / names[j], explorer.record(cfg.steps, rng, world_seed=ws, on_frame=on_frame))
    finally:
        getattr(world, "close", lambda: None)()  # one GL context at a time
    return {
        "seed": ws,
        "files": names,
        "camera": world.camera.to_dict(),
        "georef": {"lat0": world.georef.lat0, "lon0": world.georef.lon0},
        "dt": explorer.substeps * world.dt,
        "explore": asdict(explorer.cfg),
    }


def _no_frame() -> None:
    """A worker's frames are counted in the parent when its world is done."""


def generate(cfg: GenerateConfig, make_world: WorldMaker, workers: int = 1) -> dict[str, Any]:
    """Generate (or finish generating) the dataset; make_world(world_seed) builds one world. Returns the manifest.

    With workers > 1, worlds are recorded in that many spawned processes (make_world must then be picklable,
    e.g. a RegisteredWorld); the files are the same as with one, and only this process writes the manifest.
    """
    if cfg.worlds < 1 or cfg.steps < 1 or cfg.trajectories_per_world < 1 or workers < 1:
        raise HybridnavError("--worlds, --steps, --trajectories-per-world and --workers must all be at least 1")
    if cfg.worlds > WORLDS_PER_SEED:
        raise HybridnavError(
            f"--worlds {cfg.worlds}: at most {WORLDS_PER_SEED} per --seed (world seeds are "
            f"seed*{WORLDS_PER_SEED} + i); generate more under another --seed into another --out"
        )
    cfg.explore_config()  # a bad setting fails before anything is written
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    manifest = read_manifest(out) or {**cfg.key(), "worlds": [], "complete": False}
    for k, v in cfg.key().items():
        if manifest.get(k) != v and k == "world_generator":
            raise HybridnavError(
                f"{out / MANIFEST}: this directory was generated by another version of the world generator "
                f"({manifest.get(k)}, now {v}); generate into a fresh --out, so the two are not mixed"
            )
        if manifest.get(k) != v:
            raise HybridnavError(
                f"{out / MANIFEST}: this directory was generated with {k}={manifest.get(k)!r}, "
                f"not {v!r}; use another --out or the original arguments to resume"
            )
    done = {w["seed"]: w for w in manifest["worlds"]}
    pending: list[tuple[int, list[int]]] = []
    for i in range(cfg.worlds):
        files = [trajectory_file(world_seed(cfg.seed, i), j) for j in range(cfg.trajectories_per_world)]
        todo = [j for j, name in enumerate(files) if not (out / name).is_file()]
        if todo or world_seed(cfg.seed, i) not in done:
            pending.append((i, todo))
    total = cfg.worlds * cfg.trajectories_per_world * cfg.steps
    initial = total - sum(len(todo) for _, todo in pending) * cfg.steps

    def finished(entry: dict[str, Any]) -> None:
        done[entry["seed"]] = entry
        manifest["worlds"] = [done[s] for s in sorted(done)]
        _write_manifest(out, manifest)

    with bar("generate frames", total, unit="frame", initial=initial) as progress:
        if workers == 1 or len(pending) <= 1:
            for i, todo in pending:
                finished(_record_world(cfg, make_world, i, todo, lambda: progress.update(1)))
        else:
            n = min(workers, len(pending))
            with worker_threads(max(1, (os.cpu_count() or 1) // n)):
                pool = spawn_pool(n)
            try:
                jobs = {pool.submit(_record_world, cfg, make_world, i, todo, _no_frame): todo for i, todo in pending}
                for job in cf.as_completed(jobs):
                    finished(job.result())
                    progress.update(len(jobs[job]) * cfg.steps)
            finally:  # on an error, the worlds not yet started are not started
                pool.shutdown(wait=True, cancel_futures=True)
    wanted = {world_seed(cfg.seed, i) for i in range(cfg.worlds)}
    manifest["complete"] = wanted <= set(done) and all(
        (out / f).is_file() for w in manifest["worlds"] for f in w["files"]
    )
    _write_manifest(out, manifest)
    return manifest
