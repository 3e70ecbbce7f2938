"""A file too short for any training sample is a listed problem, not a silent member of the split."""

from __future__ import annotations

import logging
from pathlib import Path

from hybridnav.data.recon import write_recon
from hybridnav.data.summary import summarize
from hybridnav.data.synthetic import drive, synthetic_record
from hybridnav.train.local_data import read_trajectories, split_trajectories


def write(path: Path, frames: int, seed: int) -> None:
    pos, yaw = drive(frames, 1.0, 0.1, start=(3.0 * seed, 0.0, 0.0))
    write_recon(path, synthetic_record(pos, yaw, width=128, height=96, with_depth=False, seed=seed))


def test_inspect_of_a_three_frame_file_names_the_problem(tmp_path: Path) -> None:
    write(tmp_path / "tiny.hdf5", 3, 0)
    s = summarize(tmp_path)
    assert s.samples == 0
    assert any("tiny" in p and "3 frames" in p and "needs 11" in p for p in s.problems), s.problems
    assert any("no training samples" in p for p in s.problems)


def test_short_file_in_a_mixed_folder_is_left_out_of_the_split_with_a_warning(tmp_path: Path, caplog) -> None:
    for i in range(3):
        write(tmp_path / f"long{i}.hdf5", 30, i)
    write(tmp_path / "tiny.hdf5", 3, 9)
    assert any("tiny" in p for p in summarize(tmp_path).problems)
    trajectories = read_trajectories(tmp_path)
    with caplog.at_level(logging.WARNING, logger="hybridnav.data"):
        split = split_trajectories(tmp_path, trajectories)
    names = {t.name for t in split.train + split.val + split.test}
    assert not any("tiny" in n for n in names) and len(names) == 3
    assert any("tiny" in r.getMessage() and "fewer than 11 frames" in r.getMessage() for r in caplog.records)
