"""Trained weights inside the package: the cpu plan's checkpoints, named `pretrained:<model>` anywhere a
checkpoint directory is accepted (an experiment's `checkpoint = "pretrained:lbpm"`, `eval offline --models
lbpm=pretrained:lbpm`).

Each one is an ordinary checkpoint directory (config.json, model.safetensors, trainer.json), so loading,
verification and provenance treat it like any trained folder. manifest.json says where each came from: the
plan, epoch, data recipe and commit, and its validation and Table I figures (docs/pretrained.md).
`hybridnav pretrained export --run DIR` rebuilds the set from a finished `reproduce --plan cpu` run.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from hybridnav.errors import HybridnavError
from hybridnav.io import read_json

PREFIX = "pretrained:"
ROOT = Path(__file__).resolve().parent
MANIFEST = "manifest.json"
FORMAT = "hybridnav-pretrained/1"


_WORLD = re.compile(r"world(\d+)_traj")


def world_of(recording_name: str) -> int | None:
    """The world seed in a generated recording's name (world000012_traj003 → 12); None for other data."""
    m = _WORLD.search(recording_name)
    return int(m.group(1)) if m else None


def seen_worlds(reference: str | Path) -> set[int]:
    """World seeds a shipped checkpoint was trained or had its epoch chosen on (manifest.json); {} for a folder."""
    if not is_pretrained(reference):
        return set()
    entry = manifest()["checkpoints"].get(str(reference)[len(PREFIX) :], {})
    sides = entry.get("data", {}).get("world_seeds", {})
    return {int(w) for side in ("train", "val") for w in sides.get(side, [])}


def is_pretrained(reference: str | Path) -> bool:
    """Whether a checkpoint reference names a shipped checkpoint rather than a folder."""
    return str(reference).startswith(PREFIX)


def manifest(root: Path | None = None) -> dict[str, Any]:
    """The shipped set's manifest.json (of `root`, default the package's); {"checkpoints": {}} if none is shipped."""
    path = (root or ROOT) / MANIFEST
    if not path.is_file():
        return {"format": FORMAT, "checkpoints": {}}
    doc = read_json(path, "reinstall hybridnav or rerun the export")
    if doc.get("format") != FORMAT or not isinstance(doc.get("checkpoints"), dict):
        raise HybridnavError(f"{path}: key 'format' is not '{FORMAT}'; reinstall hybridnav or rerun the export")
    return doc


def pretrained_dir(reference: str | Path, root: Path | None = None) -> Path:
    """`pretrained:<name>` → the shipped checkpoint directory; an unknown name is refused with the known ones."""
    root = root or ROOT
    name = str(reference)[len(PREFIX) :]
    shipped = manifest(root)["checkpoints"]
    if name not in shipped or not (root / name).is_dir():
        known = ", ".join(f"{PREFIX}{n}" for n in sorted(shipped)) or "none in this install"
        raise HybridnavError(f"'{reference}': no such shipped checkpoint; shipped: {known}")
    return root / name
