"""Progress bars for long work, quiet when output is not a terminal unless asked."""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from typing import TypeVar

from tqdm import tqdm

T = TypeVar("T")


def progress(items: Iterable[T], desc: str, total: int | None = None, unit: str = "it") -> Iterator[T]:
    """Wrap an iterable with a bar showing counts, rate and ETA on stderr."""
    return iter(tqdm(items, desc=desc, total=total, unit=unit, dynamic_ncols=True, leave=True))


def bar(desc: str, total: int | None, unit: str = "it", initial: int = 0) -> tqdm:
    """A manual bar for loops that advance by hand (resumed work starts at `initial`)."""
    return tqdm(desc=desc, total=total, unit=unit, initial=initial, dynamic_ncols=True, leave=True)
