"""The one least-recently-used cache: per-frame encodings in the models, worlds and agents in the closed loop.

A decision step with a sliding context window sees each frame several times, and a sweep runs many episodes in
one world with one agent; each keeps what it built by key and drops the entry used longest ago once `size` is
exceeded. One class, so that eviction order and the hit and miss counts mean the same everywhere.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Hashable, Mapping, Sequence
from typing import Generic, TypeVar

K = TypeVar("K", bound=Hashable)
V = TypeVar("V")


class LRUCache(Generic[K, V]):
    """Values by key, least recently used first out; size 0 keeps nothing (every lookup builds afresh)."""

    def __init__(self, size: int) -> None:
        self.size = size
        self.entries: OrderedDict[K, V] = OrderedDict()
        self.stats = {"hits": 0, "misses": 0}

    def __len__(self) -> int:
        return len(self.entries)

    def clear(self) -> None:
        self.entries.clear()

    def get(self, key: K, make: Callable[[], V]) -> V:
        """The entry of `key`, built by make() when it is not cached."""
        return self.lookup([key], lambda missing: {0: make()})[0]

    def lookup(self, keys: Sequence[K], build: Callable[[list[int]], Mapping[int, V]]) -> list[V]:
        """The entries of `keys`; build(positions in `keys`) is called once, for the keys not cached, and returns
        {position: value}, so that a model encodes all its new frames in one batch."""
        missing = [i for i, k in enumerate(keys) if k not in self.entries]
        self.stats["hits"] += len(keys) - len(missing)
        self.stats["misses"] += len(missing)
        fresh = build(missing) if missing else {}
        out = []
        for i, k in enumerate(keys):
            if i in fresh:
                value = fresh[i]
                if self.size:
                    self.entries[k] = value
            else:
                value = self.entries[k]
                self.entries.move_to_end(k)
            out.append(value)
        while len(self.entries) > self.size:
            self.entries.popitem(last=False)
        return out
