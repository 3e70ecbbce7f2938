"""Which code produced a thing: source hashes of a component's modules and of the world generator.

A checkpoint outlives the code it was trained with. Weights that still load after the model's code or the
simulator changed give figures that no longer describe the code that runs them, so a checkpoint records
both identities when it is written and loading compares them (hybridnav.checkpoint). The same module hashes
tell a resumed sweep that a component's code changed (hybridnav.eval.closed_loop.code_identity).

The world generator is hashed by file, not by import, so the core can name it without importing the
simulator: every module of hybridnav/sim and the exploration driver that turns a world into recordings.
"""

from __future__ import annotations

import hashlib
import inspect
import subprocess
import sys
from functools import cache
from pathlib import Path
from typing import Any

from hybridnav.io import file_sha256

_PACKAGE = Path(__file__).resolve().parent
# What shapes a generated recording: the worlds, sensors and physics, and the driver and sampler of data generate.
_GENERATOR_FILES = ("sim/*.py", "data/explore.py", "data/generate.py")


def source_hash(path: str | Path) -> str:
    """The first 16 hex digits of a source file's sha256: enough to tell two sources apart, short enough to print."""
    return file_sha256(path)[:16]


def defining_modules(factory: Any) -> list[str]:
    """The modules that define `factory` and its base classes from the same top-level package.

    An edit to the component or to what it inherits is what a plugin author changes; hashing whole packages
    would flag every edit anywhere in hybridnav."""
    top = factory.__module__.split(".")[0]
    classes = inspect.getmro(factory) if isinstance(factory, type) else (factory,)
    names = {c.__module__ for c in classes if c.__module__.split(".")[0] == top}
    return sorted(n for n in names if getattr(sys.modules.get(n), "__file__", None))


def module_hashes(factory: Any) -> dict[str, str]:
    """{module: sha256 of its source} for `factory`'s defining modules."""
    return {m: source_hash(str(sys.modules[m].__file__)) for m in defining_modules(factory)}


@cache
def world_generator() -> str:
    """One 16-digit hash of the world generator's sources (hybridnav/sim and data generation's driver)."""
    files = sorted(p for pattern in _GENERATOR_FILES for p in _PACKAGE.glob(pattern))
    text = ",".join(f"{p.relative_to(_PACKAGE).as_posix()}={source_hash(p)}" for p in files)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def trained_with(model: Any, world_generator_of_data: str | None) -> dict[str, Any]:
    """What a checkpoint records of the code that trained it: the model's module hashes, and the world
    generator the training data came from (None for data that was not generated, e.g. imported bags)."""
    return {"model_code": module_hashes(type(model)), "world_generator": world_generator_of_data}


def staleness(recorded: dict[str, Any] | None, model: Any) -> list[str]:
    """What changed since a checkpoint was trained, in words; [] when nothing did or nothing was recorded."""
    if not recorded:
        return []
    changes = []
    now = module_hashes(type(model))
    old = recorded.get("model_code") or {}
    changed = sorted(m for m in {*old, *now} if old.get(m) != now.get(m))
    if changed:
        changes.append(f"the model code changed ({', '.join(changed)})")
    data_generator = recorded.get("world_generator")
    if data_generator is not None and data_generator != world_generator():
        changes.append(f"the world generator changed ({data_generator} → {world_generator()})")
    return changes


def checkout_commit(path: str | Path = _PACKAGE) -> str | None:
    """The git commit of the checkout `path` is in, with "+dirty" when it has uncommitted changes; None outside
    git (an installed wheel), so a run can say which code it ran."""
    try:
        head = subprocess.run(["git", "-C", str(path), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10)
        if head.returncode != 0:
            return None
        dirty = subprocess.run(
            ["git", "-C", str(path), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=10,
        )
    except OSError:
        return None
    return head.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")
