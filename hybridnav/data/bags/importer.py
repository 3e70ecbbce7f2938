"""`hybridnav data import-bag`: ROS bags to RECON files, one bag at a time.

Every bag is opened and its topics checked before any is converted, so a typo in the topics file
or a bad bag among several fails at once, with nothing written. Each bag is then read in two
passes (everything but the pixels, then only the images the kept frames use), so a long
recording from a fast camera never sits decoded in memory.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from hybridnav.data.bags.camera import camera_model, undistorter
from hybridnav.data.bags.cuts import cut_frames
from hybridnav.data.bags.images import decode_image
from hybridnav.data.bags.read import check_topics, open_bag, read_contents, read_images
from hybridnav.data.bags.resample import resample
from hybridnav.data.bags.summary import BagSummary
from hybridnav.data.bags.tf import camera_to_robot
from hybridnav.data.bags.topics import TopicsFile
from hybridnav.data.bags.write import piece_record, write_pieces
from hybridnav.data.images import encode_jpeg
from hybridnav.errors import HybridnavError, where
from hybridnav.geometry import rigid_transform_problem


def recording_name(bag: Path) -> str:
    """`run1.bag` and the ROS 2 folder `run1/` are both recording `run1`."""
    return bag.stem if bag.is_file() else bag.name


def import_bags(bags: Sequence[Path], topics: TopicsFile, out: Path) -> list[BagSummary]:
    names = [recording_name(b) for b in bags]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise HybridnavError(
            f"two bags are both recording '{twice[0]}'; rename one, or import them into separate --out"
        )
    for bag in bags:
        with open_bag(bag) as reader:
            check_topics(bag, reader, topics)
    return [import_bag(bag, topics, out) for bag in bags]


def _camera_pose(bag: Path, transforms: list, topics: TopicsFile, camera_frame: str) -> tuple[np.ndarray, str]:
    """cam_to_robot and where it came from: /tf_static first, the topics file's transform when that lacks it."""
    found = camera_to_robot(transforms, topics.robot_frame, camera_frame)
    problem = None if found is None else rigid_transform_problem(found)
    if problem:
        raise HybridnavError(
            f"{bag}: /tf_static's transform from '{topics.robot_frame}' to '{camera_frame}' is not a rigid "
            f"transform ({problem}); fix the bag's /tf_static or name another robot_frame"
        )
    if found is not None:
        return found, f"/tf_static ({topics.robot_frame} → {camera_frame})"
    if topics.transform() is not None:
        return topics.transform(), "the topics file's camera_to_robot"
    raise HybridnavError(
        f"{bag}: /tf_static has no transform from '{topics.robot_frame}' to the camera frame '{camera_frame}'; "
        "give camera_to_robot in the topics file (or robot_frame, if the robot frame is named otherwise)"
    )


def import_bag(bag: Path, topics: TopicsFile, out: Path) -> BagSummary:
    """Convert one bag; nothing is written unless every kept frame decoded."""
    with open_bag(bag) as reader:
        check_topics(bag, reader, topics)
        contents = read_contents(bag, reader, topics)
        cam_to_robot, pose_source = _camera_pose(bag, contents.tf_static, topics, contents.camera_frame)
        try:
            frames = resample(contents, topics)
        except HybridnavError as exc:
            raise HybridnavError(f"{bag}: {exc}") from exc
        runs, cuts = cut_frames(frames, topics.min_frames)
        if not runs:
            reasons = "; ".join(dict.fromkeys(r for c in cuts for r in c.reasons)) or "too short"
            raise HybridnavError(
                f"{bag}: no stretch of {topics.min_frames} good frames ({reasons}); nothing written. "
                "Check the topics, or widen the tolerances in the topics file"
            )
        info = contents.camera_info
        fix = undistorter(bag, topics.camera_info, info)
        wanted = {int(frames.image[i]) for run in runs for i in range(run.start, run.stop)}
        jpegs = {}
        for i, msg in read_images(bag, reader, topics.camera, wanted):
            rgb = decode_image(msg, where(bag, topics.camera))
            if rgb.shape[:2] != (info.height, info.width):
                raise HybridnavError(
                    f"{where(bag, topics.camera)}: images are {rgb.shape[1]}x{rgb.shape[0]} but {topics.camera_info} "
                    f"says {info.width}x{info.height}; name the camera's own camera_info topic"
                )
            jpegs[i] = encode_jpeg(fix(rgb))
    camera = camera_model(info, cam_to_robot)
    records = [piece_record(frames, run, jpegs, camera, 1.0 / topics.rate_hz) for run in runs]
    kept = sum(len(r) for r in records)
    whole = len(runs) == 1 and not cuts
    files = write_pieces(out, recording_name(bag), records, whole)
    good = len(frames) - sum(c.frames for c in cuts)
    return BagSummary(
        bag=bag,
        duration_s=contents.end_s - contents.start_s,
        frames=len(frames),
        kept=kept,
        files=files,
        cuts=cuts,
        short_dropped=good - kept,
        camera_pose=pose_source,
    )


def import_bag_files(bags: Sequence[str | Path], topics: str | Path, out: str | Path) -> list[BagSummary]:
    """`hybridnav data import-bag`: every bag into `out` with the topics file's settings, refusing an `out` that
    would overwrite a bag; prints each bag's summary."""
    from hybridnav.data.bags.topics import load_topics
    from hybridnav.outputs import check_not_an_input, check_output_dir

    settings = load_topics(topics)
    folder = check_output_dir(out)
    check_not_an_input(folder, {f"bag {b}": b for b in bags})
    summaries = import_bags([Path(b) for b in bags], settings, folder)
    for summary in summaries:
        print("\n".join(summary.lines()))
    print(f"check with `hybridnav data inspect {folder}`")
    return summaries
