"""Finding dataset files, and reading the usable trajectories out of them."""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

from hybridnav.errors import HybridnavError

# data/generate.py imports atomic_write from here: its source is part of the world-generator hash, so it keeps
# its import line and the one writer lives in hybridnav.io.
from hybridnav.io import atomic_write as atomic_write
from hybridnav.progress import progress
from hybridnav.types import Trajectory

log = logging.getLogger(__name__)
PROGRESS_MIN_UNITS = 50  # below this, reading is quick and a bar would be noise


def dataset_files(path: str | Path, patterns: tuple[str, ...], what: str) -> list[Path]:
    """One file, or the sorted matching files under a directory; none is an error naming the fix."""
    path = Path(path)
    if path.is_file():
        return [path]
    if not path.is_dir():
        raise HybridnavError(f"{path}: no such file or directory; pass a {what} file or a directory of them")
    files = sorted({p for pattern in patterns for p in path.rglob(pattern) if p.is_file()})
    if not files:
        raise HybridnavError(
            f"{path}: directory has no {'/'.join(patterns)} files; pass a directory of {what} "
            "files (or generate one with `hybridnav data generate --out DIR`)"
        )
    return files


def usable_trajectories(
    units: Sequence[Path], load: Callable[[Path], list[Trajectory]], nothing_usable: str
) -> Iterator[Trajectory]:
    """Trajectories from every loadable unit (file or folder); a bad unit is skipped with one warning line.

    With a single unit its error is raised as is; when nothing at all is usable the first problem
    (or `nothing_usable`) is raised, so an all-bad dataset never looks like an empty one.
    """
    first_problem, yielded = None, 0
    many = len(units) > PROGRESS_MIN_UNITS
    for unit in progress(units, desc=f"read {Path(units[0]).parent.name}", total=len(units)) if many else units:
        try:
            pieces = load(unit)
        except HybridnavError as exc:
            if len(units) == 1:
                raise
            first_problem = first_problem or str(exc)
            log.warning("%s; skipped", exc)
            continue
        yielded += len(pieces)
        yield from pieces
    if yielded == 0:
        raise HybridnavError(first_problem or nothing_usable)
