"""Train/test split by whole trajectories, saved beside the data so every run uses the same one.

Splitting by trajectory (not by sample) keeps near-duplicate neighbouring frames out of the test
set, as visualnav-transformer does. The split file records the seed and fraction it was made with.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hybridnav.data.files import atomic_write
from hybridnav.errors import HybridnavError

SPLIT_FILE = "split.json"


@dataclass(frozen=True)
class Split:
    train: list[str]
    test: list[str]
    seed: int
    test_fraction: float


def make_split(names: Sequence[str], test_fraction: float = 0.2, seed: int = 0) -> Split:
    """Seeded shuffle of the sorted names; at least one test trajectory when there are two or more."""
    if not 0.0 <= test_fraction < 1.0:
        raise HybridnavError(f"test_fraction must be in [0, 1), got {test_fraction}")
    ordered = sorted(set(names))
    if len(ordered) != len(names):
        raise HybridnavError("trajectory names are not unique; a split by name needs unique names")
    perm = np.random.default_rng(seed).permutation(len(ordered))
    n_test = int(round(test_fraction * len(ordered)))
    if test_fraction > 0 and len(ordered) >= 2:
        n_test = min(max(n_test, 1), len(ordered) - 1)
    test = sorted(ordered[i] for i in perm[:n_test])
    train = sorted(ordered[i] for i in perm[n_test:])
    return Split(train, test, seed, test_fraction)


def load_or_create_split(data_dir: str | Path, names: Sequence[str], test_fraction: float = 0.2,
                         seed: int = 0) -> Split:
    """The saved split in data_dir/split.json if there is one, else a new one written there.

    A saved split is reused as is (seed and fraction included, even if the arguments differ),
    so results stay comparable; one that names trajectories no longer in the data is an error.
    Trajectories added since are not in either list: delete split.json to re-split.
    """
    data_dir = Path(data_dir)
    if data_dir.is_file():
        data_dir = data_dir.parent
    path = data_dir / SPLIT_FILE
    if path.is_file():
        try:
            raw = json.loads(path.read_text(encoding="utf-8"))
            split = Split(list(raw["train"]), list(raw["test"]), int(raw["seed"]), float(raw["test_fraction"]))
        except (ValueError, KeyError, TypeError) as exc:
            raise HybridnavError(f"{path}: not a valid split file ({exc}); delete it to create a new split") from exc
        missing = sorted(set(split.train + split.test) - set(names))
        if missing:
            raise HybridnavError(f"{path}: names {len(missing)} trajectories not in the data (e.g. '{missing[0]}'); "
                                 "restore them or delete split.json to re-split")
        return split
    split = make_split(names, test_fraction, seed)
    text = json.dumps({"seed": seed, "test_fraction": test_fraction, "train": split.train, "test": split.test},
                      indent=1)
    atomic_write(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))
    return split
