"""One writer per result store and per training folder, checked with a second process holding the lock."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from test_bad_inputs import assert_refused, experiment, files_under, run_cli

from hybridnav.errors import HybridnavError
from hybridnav.lock import LOCK_NAME, writer_lock

HOLD = """
import sys
from hybridnav.lock import writer_lock
with writer_lock(sys.argv[1], "result store"):
    print("held", flush=True)
    sys.stdin.read()
"""


@pytest.fixture
def holder(tmp_path: Path) -> Iterator[tuple[subprocess.Popen[str], Path]]:
    """Another process holding tmp/held, until the test kills it or ends."""
    folder = tmp_path / "held"
    proc = subprocess.Popen(
        [sys.executable, "-c", HOLD, str(folder)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout is not None and proc.stdout.readline().strip() == "held"
    yield proc, folder
    proc.kill()
    proc.wait(timeout=10)


@pytest.mark.parametrize("command", ["eval run", "train"])
def test_a_second_writer_is_refused_naming_the_holder(tmp_path: Path, holder, capsys, command: str) -> None:
    proc, folder = holder
    if command == "eval run":
        argv = ["eval", "run", str(experiment(tmp_path)), "--out", str(folder), "--workers", "0"]
    else:
        argv = ["train", "gnm", "--profile", "tiny", "--data", str(tmp_path / "no-data"), "--out", str(folder)]
    before = files_under(tmp_path)
    start = time.perf_counter()
    code, text = run_cli(argv, capsys)
    assert_refused(code, text, f"another process writes this {command.replace('eval run', 'result store')}", 0)
    assert_refused(code, text, f"(pid {proc.pid} on ", time.perf_counter() - start)
    assert "wait for it to finish or stop it, or pass another --out" in text
    assert files_under(tmp_path) == before


def test_a_killed_holder_leaves_a_lock_that_is_taken_over_and_rewritten(tmp_path: Path, holder) -> None:
    proc, folder = holder
    proc.kill()  # no clean-up runs: the lock file stays, naming a dead process
    proc.wait(timeout=10)
    assert json.loads((folder / LOCK_NAME).read_text())["pid"] == proc.pid
    with writer_lock(folder, "result store"):
        assert json.loads((folder / LOCK_NAME).read_text())["pid"] == os.getpid()
        with writer_lock(folder, "result store"):  # this process holds it already
            pass
    assert not (folder / LOCK_NAME).exists()


def test_a_lock_taken_in_a_new_folder_leaves_nothing_behind_when_nothing_was_written(tmp_path: Path) -> None:
    with pytest.raises(HybridnavError, match="bad data"):
        with writer_lock(tmp_path / "new", "training folder"):
            raise HybridnavError("bad data")
    assert not (tmp_path / "new").exists()
