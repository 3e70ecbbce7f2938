"""The topics file: which topic of a bag is which RECON stream, and how to resample them.

One dataclass, checked by hybridnav.schema like every other file the project reads, so a typo or an
out-of-range tolerance fails naming the file, the key and the fix, and the key reference
(`hybridnav data import-bag --keys`, docs/data.md) is generated from these fields and their docstrings.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path
from typing import Annotated, Any

import numpy as np

from hybridnav.config import check_finite, load_toml
from hybridnav.errors import HybridnavError
from hybridnav.geometry import rigid_transform_problem
from hybridnav.schema import Count, Positive, Range, checked, schema_of


@checked
@dataclass(frozen=True)
class TopicsFile:
    """What `--topics FILE.toml` holds; the topic keys are the names scripts write."""

    camera: str
    """Image topic (sensor_msgs/Image or sensor_msgs/CompressedImage)."""
    camera_info: str
    """CameraInfo topic of that camera: intrinsics and the plumb_bob or equidistant distortion undone on import."""
    odometry: str
    """nav_msgs/Odometry topic: jackal/position, jackal/yaw and the robot's velocities, interpolated to each frame."""
    gnss: str
    """sensor_msgs/NavSatFix topic: gps/latlong, the nearest fix within gnss_tolerance_s."""
    imu: str = ""
    """Optional sensor_msgs/Imu topic: imu/roll and imu/pitch ("" for none)."""
    cmd_vel: str = ""
    """Optional geometry_msgs/Twist (or TwistStamped) topic: the commanded velocities ("" for none)."""
    rate_hz: Annotated[float, Range(gt=0.0, le=30.0, why="frames per second; the paper's models train at 4")] = 4.0
    """Frame rate the recording is resampled to (RECON's 4 Hz)."""
    image_tolerance_s: Positive = 0.1
    """Farthest a camera image may be from a frame's time; a frame with none nearer is a dropped frame and cuts."""
    pose_gap_s: Positive = 0.5
    """Longest odometry gap a pose is interpolated across; a longer one cuts the recording."""
    gnss_tolerance_s: Positive = 1.0
    """Farthest the nearest GNSS fix may be from a frame; beyond it the frame has no fix and the recording is cut."""
    gnss_max_std_m: Positive = 10.0
    """Largest horizontal standard deviation (from the fix's covariance) a fix may have; worse fixes cut."""
    tolerance_s: Positive = 0.5
    """Farthest the nearest imu or cmd_vel message may be from a frame; beyond it the recording is cut."""
    min_frames: Count = 8
    """Pieces shorter than this, between cuts, are dropped."""
    robot_frame: str = "base_link"
    """Robot frame the camera pose is looked up from in /tf_static (x forward, y left, z up)."""
    camera_to_robot: list[float] | None = None
    """16 numbers, the 4x4 transform from the camera's optical frame (x right, y down, z forward) to the robot
    frame row by row; used when /tf_static has no path from robot_frame to the image's frame_id."""

    def __post_init__(self) -> None:
        if self.image_tolerance_s >= 0.5 / self.rate_hz:
            raise HybridnavError(
                f"image_tolerance_s = {self.image_tolerance_s:g} must be under half a frame "
                f"({0.5 / self.rate_hz:g} s at rate_hz = {self.rate_hz:g}), or one image would fill two frames"
            )
        if self.camera_to_robot is not None and len(self.camera_to_robot) != 16:
            raise HybridnavError(
                f"camera_to_robot has {len(self.camera_to_robot)} numbers, expected 16 (a 4x4 transform row by "
                "row), e.g. [0, 0, 1, 0.45, -1, 0, 0, 0, 0, -1, 0, 0.95, 0, 0, 0, 1] for RECON's camera"
            )
        transform = self.transform()
        problem = None if transform is None else rigid_transform_problem(transform)
        if problem:
            raise HybridnavError(
                f"camera_to_robot is not a rigid transform: {problem}; give the camera's rotation and position, "
                "e.g. [0, 0, 1, 0.45, -1, 0, 0, 0, 0, -1, 0, 0.95, 0, 0, 0, 1] for RECON's camera"
            )

    def streams(self) -> dict[str, str]:
        """The topic keys that are set, key → topic name."""
        keys = ("camera", "camera_info", "odometry", "gnss", "imu", "cmd_vel")
        return {k: getattr(self, k) for k in keys if getattr(self, k)}

    def transform(self) -> np.ndarray | None:
        """camera_to_robot as the 4x4 matrix CameraModel takes."""
        return (
            None if self.camera_to_robot is None else np.asarray(self.camera_to_robot, dtype=np.float64).reshape(4, 4)
        )


def topic_keys() -> list[str]:
    """Every key, in file order (for --help)."""
    return [f.name for f in fields(TopicsFile)]


def load_topics(path: str | Path) -> TopicsFile:
    """Parse and check a topics file; every problem is one HybridnavError naming the file and key."""
    doc: dict[str, Any] = load_toml(path, "topics")
    check_finite(doc, str(path))
    schema_of(TopicsFile).check(doc, str(path))
    try:
        return TopicsFile(**doc)
    except HybridnavError as exc:
        raise HybridnavError(f"{path}: {exc}") from exc
