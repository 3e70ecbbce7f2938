"""Reading JSON a person may have damaged, and writing files that a kill at any moment never leaves half written.

Every JSON file hybridnav reads back (checkpoint config and pointers, the shipped manifest, a run's
reproduce.json, a data folder's manifest) is read here, so that a missing, corrupt or non-object file is the
same one line everywhere: the file, what is wrong, and the fix the caller names. Every file it writes for
later reading goes through `atomic_write`: readers see the old file or the whole new one.
"""

from __future__ import annotations

import csv
import hashlib
import json
import os
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

from hybridnav.errors import HybridnavError

PARTIAL_SUFFIX = ".partial"  # a file being written; never read, removed when the write fails


def atomic_write(path: str | Path, write: Callable[[Path], object]) -> None:
    """Run write(tmp), flush tmp to disk, then rename it onto path (the parent folder is made if missing)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + PARTIAL_SUFFIX)
    try:
        write(tmp)
        with tmp.open("rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_csv_rows(path: str | Path, rows: Iterable[Sequence[Any]]) -> None:
    """`rows` (the header first) as CSV at `path`, atomically."""

    def write(tmp: Path) -> None:
        with tmp.open("w", newline="", encoding="utf-8") as fh:
            csv.writer(fh).writerows(rows)

    atomic_write(path, write)


def write_json(path: str | Path, payload: Any, *, sort_keys: bool = True, newline: bool = False) -> None:
    """`payload` as indented JSON at `path`, atomically; a value JSON cannot hold is refused before any write."""
    text = json.dumps(payload, indent=2, sort_keys=sort_keys) + ("\n" if newline else "")
    atomic_write(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def read_json(path: str | Path, fix: str, what: str = "") -> dict[str, Any]:
    """The JSON object in `path`; missing, unreadable, not JSON or not an object is one line ending in `fix`.

    `what` says what a corrupt file is ("the checkpoint is corrupt, "), before the fix."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise HybridnavError(f"{path}: file missing; {fix}") from exc
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise HybridnavError(f"{path}: not valid JSON ({exc.__class__.__name__}); {what}{fix}") from exc
    except OSError as exc:
        raise HybridnavError(f"{path}: cannot be read ({exc.strerror or exc}); {fix}") from exc
    if not isinstance(data, dict):
        raise HybridnavError(f"{path}: expected a JSON object; {what}{fix}")
    return data


def file_sha256(path: str | Path) -> str:
    """The full sha256 (64 hex digits) of a file, read in 1 MiB pieces so a large weights file is not held whole."""
    digest = hashlib.sha256()
    with Path(path).open("rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()
