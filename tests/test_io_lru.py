"""hybridnav.io and hybridnav.lru: the one JSON reader, atomic writer and LRU cache every layer uses."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest

from hybridnav.errors import HybridnavError
from hybridnav.io import PARTIAL_SUFFIX, atomic_write, file_sha256, read_json, write_json
from hybridnav.lru import LRUCache


def test_read_json_names_the_file_the_problem_and_the_fix(tmp_path: Path):
    path = tmp_path / "doc.json"
    with pytest.raises(HybridnavError, match=r"doc.json: file missing; rerun it$"):
        read_json(path, "rerun it")
    path.write_text("{not json")
    with pytest.raises(HybridnavError, match=r"not valid JSON \(JSONDecodeError\); it is corrupt, rerun it$"):
        read_json(path, "rerun it", "it is corrupt, ")
    path.write_text("[1, 2]")
    with pytest.raises(HybridnavError, match="expected a JSON object"):
        read_json(path, "rerun it")
    path.write_bytes(b"\xff\xfe{}")
    with pytest.raises(HybridnavError, match="UnicodeDecodeError"):
        read_json(path, "rerun it")


def test_a_failed_write_keeps_the_old_file_and_leaves_no_partial(tmp_path: Path):
    path = tmp_path / "sub" / "doc.json"
    write_json(path, {"b": 1, "a": 2})
    assert path.read_text() == '{\n  "a": 2,\n  "b": 1\n}' and read_json(path, "") == {"a": 2, "b": 1}

    def broken(tmp: Path) -> None:
        tmp.write_text("half")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        atomic_write(path, broken)
    assert read_json(path, "") == {"a": 2, "b": 1}
    assert not (path.parent / (path.name + PARTIAL_SUFFIX)).exists()
    with pytest.raises(TypeError):  # not JSON: refused before anything is written
        write_json(path, {"a": object()})
    assert read_json(path, "") == {"a": 2, "b": 1}
    write_json(path, {"b": 1, "a": 2}, sort_keys=False, newline=True)
    assert path.read_text() == '{\n  "b": 1,\n  "a": 2\n}\n'


def test_file_sha256_is_the_whole_digest(tmp_path: Path):
    path = tmp_path / "f"
    path.write_bytes(b"abc" * 700_000)  # more than one read chunk
    assert file_sha256(path) == hashlib.sha256(b"abc" * 700_000).hexdigest()


def test_lru_evicts_the_least_recently_used_and_counts():
    cache: LRUCache[str, int] = LRUCache(2)
    built: list[str] = []

    def make(key: str):
        return lambda: built.append(key) or len(built)

    assert cache.get("a", make("a")) == 1 and cache.get("b", make("b")) == 2
    assert cache.get("a", make("a")) == 1  # a hit: a is now the most recent
    cache.get("c", make("c"))  # evicts b, not a
    assert list(cache.entries) == ["a", "c"] and built == ["a", "b", "c"]
    assert cache.stats == {"hits": 1, "misses": 3}


def test_lru_lookup_builds_only_the_missing_keys_in_one_call():
    cache: LRUCache[int, str] = LRUCache(3)
    calls: list[list[int]] = []

    def build(missing: list[int]) -> dict[int, str]:
        calls.append(missing)
        return {i: f"v{i}" for i in missing}

    assert cache.lookup([10, 11], build) == ["v0", "v1"]
    assert cache.lookup([11, 12], build) == ["v1", "v1"]  # 11 cached; 12 built at position 1
    assert calls == [[0, 1], [1]] and len(cache) == 3


def test_a_zero_size_lru_keeps_nothing():
    cache: LRUCache[str, int] = LRUCache(0)
    assert cache.get("a", lambda: 1) == 1 and cache.get("a", lambda: 2) == 2
    assert len(cache) == 0 and cache.stats == {"hits": 0, "misses": 2}
