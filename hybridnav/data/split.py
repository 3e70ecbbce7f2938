"""Train/validation/test split by whole trajectories, saved beside the data so every run uses the same one.

Splitting by trajectory (not by sample) keeps near-duplicate neighbouring frames out of the test
set, as visualnav-transformer does. Recordings driven in the same generated world go to the same
side, so test worlds are never seen in training: a model is scored on terrain it has not
memorised. The split file records the seed and fractions it was made with.

Three sides, not two: the trainer scores every epoch on the validation worlds and keeps the best
epoch there, so the test worlds are read once, by Table I, and a checkpoint is never chosen on the
figures it is reported with. The split does not depend on the training seed: every seed of a model
trains and is chosen on the same worlds.
"""

from __future__ import annotations

import json
import logging
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hybridnav.errors import HybridnavError
from hybridnav.io import atomic_write, read_json

log = logging.getLogger("hybridnav.data")

SPLIT_FILE = "split.json"
_GENERATED_NAME = re.compile(r"^(world\d+)_traj\d+")  # hybridnav.data.generate's file names


def split_group(name: str) -> str:
    """What must stay on one side of the split: the world of a generated recording, else the recording."""
    match = _GENERATED_NAME.match(name)
    return match.group(1) if match else name


@dataclass(frozen=True)
class Split:
    """Three disjoint lists of trajectory names. `val` chooses the kept epoch; `test` is read only by Table I."""

    train: list[str]
    val: list[str]
    test: list[str]
    seed: int
    test_fraction: float
    val_fraction: float


TEST_FRACTION, VAL_FRACTION = 0.2, 0.15


def _count(fraction: float, groups: int, reserve: int) -> int:
    """Groups for one held-out side: the rounded share, at least one, leaving `reserve` groups for the rest."""
    if fraction == 0.0:
        return 0
    return max(0, min(max(int(round(fraction * groups)), 1), groups - reserve))


def make_split(
    names: Sequence[str], test_fraction: float = TEST_FRACTION, val_fraction: float = VAL_FRACTION, seed: int = 0
) -> Split:
    """Seeded shuffle of the sorted split groups (see split_group): the first ones are test, the next
    validation, the rest train. With three or more groups each side gets at least one."""
    for key, value in (("test_fraction", test_fraction), ("val_fraction", val_fraction)):
        if not 0.0 <= value < 1.0:
            raise HybridnavError(f"{key} must be in [0, 1), got {value}")
    if test_fraction + val_fraction >= 1.0:
        raise HybridnavError(
            f"test_fraction + val_fraction must leave training data, got {test_fraction + val_fraction}"
        )
    if len(set(names)) != len(names):
        raise HybridnavError("trajectory names are not unique; a split by name needs unique names")
    groups = sorted({split_group(n) for n in names})
    order = [groups[i] for i in np.random.default_rng(seed).permutation(len(groups))]
    n_test = _count(test_fraction, len(groups), reserve=1)
    n_val = _count(val_fraction, len(groups), reserve=1 + n_test)
    test_groups, val_groups = set(order[:n_test]), set(order[n_test : n_test + n_val])
    side = {g: "test" if g in test_groups else "val" if g in val_groups else "train" for g in groups}
    pick = lambda which: sorted(n for n in names if side[split_group(n)] == which)  # noqa: E731
    return Split(pick("train"), pick("val"), pick("test"), seed, test_fraction, val_fraction)


def _carve_validation(path: Path, split: Split) -> Split:
    """A split file from before the validation side: its test list is kept (so earlier Table I rows stay
    comparable) and validation groups are drawn from its train list with its seed."""
    inner = make_split(split.train, 0.0, VAL_FRACTION / (1.0 - split.test_fraction), split.seed)
    log.warning("%s: no validation list; %d recordings moved from train to validation", path, len(inner.val))
    return Split(inner.train, inner.val, split.test, split.seed, split.test_fraction, VAL_FRACTION)


def _read(path: Path) -> tuple[Split, bool]:
    """The saved split, and whether its validation list had to be carved out now (the file is then rewritten)."""
    raw = read_json(path, "delete it to create a new split")
    try:
        split = Split(
            list(raw["train"]),
            list(raw.get("val", [])),
            list(raw["test"]),
            int(raw["seed"]),
            float(raw["test_fraction"]),
            float(raw.get("val_fraction", 0.0)),
        )
    except (ValueError, KeyError, TypeError) as exc:
        raise HybridnavError(f"{path}: not a valid split file ({exc}); delete it to create a new split") from exc
    overlap = (
        (set(split.train) & set(split.val)) | (set(split.train) & set(split.test)) | (set(split.val) & set(split.test))
    )
    if overlap:
        raise HybridnavError(
            f"{path}: '{sorted(overlap)[0]}' is on two sides of the split; delete split.json to re-split"
        )
    return (split, False) if "val" in raw else (_carve_validation(path, split), True)


def read_split(data_dir: str | Path) -> Split | None:
    """The split saved in data_dir/split.json, read without writing anything; None when there is none yet."""
    path = Path(data_dir) / SPLIT_FILE
    return _read(path)[0] if path.is_file() else None


def _write(path: Path, split: Split) -> None:
    doc = {
        "seed": split.seed,
        "test_fraction": split.test_fraction,
        "val_fraction": split.val_fraction,
        "train": split.train,
        "val": split.val,
        "test": split.test,
    }
    text = json.dumps(doc, indent=1)
    atomic_write(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def load_or_create_split(
    data_dir: str | Path,
    names: Sequence[str],
    test_fraction: float = TEST_FRACTION,
    val_fraction: float = VAL_FRACTION,
    seed: int = 0,
    check: Callable[[Split], None] | None = None,
) -> Split:
    """The saved split in data_dir/split.json if there is one, else a new one written there.

    `check` may refuse a split (raise); a new one is checked before it is written, so a refusal leaves no
    split.json behind to be reused by the next run.

    A saved split is reused as is (seed and fractions included, even if the arguments differ), so
    results stay comparable and every training seed sees the same split; one that names trajectories
    no longer in the data is an error. Trajectories added since are on no side: delete split.json to
    re-split.
    """
    data_dir = Path(data_dir)
    if data_dir.is_file():
        data_dir = data_dir.parent
    path = data_dir / SPLIT_FILE
    if path.is_file():
        split, carved = _read(path)
        missing = sorted(set(split.train + split.val + split.test) - set(names))
        if missing:
            raise HybridnavError(
                f"{path}: names {len(missing)} trajectories not in the data (e.g. '{missing[0]}'); "
                "restore them or delete split.json to re-split"
            )
        if check is not None:
            check(split)
        if carved:
            _write(path, split)
        return split
    split = make_split(names, test_fraction, val_fraction, seed)
    if check is not None:
        check(split)
    _write(path, split)
    return split
