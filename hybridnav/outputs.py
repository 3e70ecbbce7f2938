"""The one check every writing command makes of its --out before any work: can it be created and written?

Without it a file in the way, a read-only folder or a full disk surfaced as a traceback, or after an
epoch of training. The check writes a probe file into the folder (or into the nearest existing folder
above it, which must be able to hold the new one), because permission bits say nothing when running
as root or on a read-only mount; it creates nothing that stays.
"""

from __future__ import annotations

import errno
import os
import shutil
import tempfile
from pathlib import Path

from hybridnav.errors import HybridnavError

MIN_FREE_BYTES = 1 << 20  # below a MiB nothing a command writes fits: a checkpoint, a store, a report


def check_output_dir(path: str | Path, flag: str = "--out") -> Path:
    """Refuse `path` as an output folder unless it is (or can become) a writable directory; returns it."""
    path = Path(path).expanduser()
    if path.exists() and not path.is_dir():
        raise HybridnavError(f"{path}: a file is in the way of the output folder; move it or pass another {flag}")
    existing = next(p for p in (path, *path.parents) if p.exists())  # "." or "/" at the latest
    if not existing.is_dir():
        raise HybridnavError(
            f"{path}: cannot create the output folder, {existing} is a file; pass another {flag} or move the file"
        )
    try:
        with tempfile.TemporaryFile(dir=existing, prefix=".hybridnav-write-check-"):
            pass
    except OSError as exc:
        if exc.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
            why = f"{existing}: {exc.strerror}); fix its permissions or"
        else:  # /proc answers "No such file or directory" for a folder that plainly exists
            said = (exc.strerror or "an error").lower()
            why = f"{existing} takes no new files, {said} on creating one: not an ordinary folder);"
        raise HybridnavError(f"{path}: output folder is not writable ({why} pass another {flag}") from exc
    free = shutil.disk_usage(existing).free
    if free < MIN_FREE_BYTES:
        raise HybridnavError(
            f"{path}: no space left for the output ({free} bytes free); free some or pass another {flag}"
        )
    return path


def check_not_an_input(out: str | Path, inputs: dict[str, str | Path], flag: str = "--out") -> None:
    """Refuse an output folder that is, or lies inside, one of the input folders (`inputs`: what names it → path).

    Written there, outputs mix with what the command reads: `import-bag` would put its HDF5 files into a ROS 2
    bag folder and `eval offline` its Table I into the recordings, where the next scan of the folder finds them."""
    target = Path(os.path.realpath(Path(out).expanduser()))  # realpath: a symlink loop is no traceback
    for name, path in inputs.items():
        folder = Path(os.path.realpath(Path(path).expanduser()))
        if folder.is_dir() and (target == folder or folder in target.parents):
            where = "is" if target == folder else "lies inside"
            raise HybridnavError(f"{flag} {out} {where} the input folder {path} ({name}); write the output elsewhere")
