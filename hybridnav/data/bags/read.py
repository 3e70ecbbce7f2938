"""Opening a ROS 1 or ROS 2 bag with rosbags and reading the topics the topics file names.

rosbags is pure Python, so no ROS install is needed; its AnyReader takes a ROS 1 `.bag` file or a
ROS 2 bag folder (sqlite3 or MCAP). Everything a bag can get wrong (not a bag, no messages, a topic
missing or of the wrong type) is checked here, before anything is written, and is one line.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hybridnav.data.bags.topics import TopicsFile
from hybridnav.errors import HybridnavError, where

# Message types by topic key, as rosbags names them for both ROS versions.
SUPPORTED = {
    "camera": ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage"),
    "camera_info": ("sensor_msgs/msg/CameraInfo",),
    "odometry": ("nav_msgs/msg/Odometry",),
    "gnss": ("sensor_msgs/msg/NavSatFix",),
    "imu": ("sensor_msgs/msg/Imu",),
    "cmd_vel": ("geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped"),
}
TF_STATIC = "/tf_static"


@dataclass
class Stream:
    """One topic's messages as columns, sorted by time (s): a header stamp, else the bag's receive time."""

    t: np.ndarray
    columns: dict[str, np.ndarray] = field(default_factory=dict)


@dataclass
class BagContents:
    """What the importer needs from a bag, the camera's images left in the bag for the second pass."""

    start_s: float
    end_s: float
    camera_t: np.ndarray  # (N,) stamps, in the order the bag yields the camera's messages
    camera_info: Any
    camera_frame: str
    streams: dict[str, Stream]  # odometry, gnss, and imu / cmd_vel when named
    tf_static: list[Any]


@contextmanager
def open_bag(path: Path) -> Iterator[Any]:
    """An open AnyReader; an unreadable file or folder is one HybridnavError."""
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError as exc:
        raise HybridnavError(f"reading bags needs rosbags ({exc}); reinstall with `pip install -e .`") from exc
    if not path.exists():
        raise HybridnavError(f"{path}: no such bag; pass a ROS 1 .bag file or a ROS 2 bag folder")
    if path.is_dir() and not (path / "metadata.yaml").is_file():
        raise HybridnavError(
            f"{path}: a folder without metadata.yaml, so no ROS 2 bag; pass a ROS 1 .bag file or the ROS 2 bag's "
            "own folder (the one with metadata.yaml)"
        )
    try:
        reader = AnyReader([path], default_typestore=get_typestore(Stores.LATEST))
        reader.open()
    except Exception as exc:  # rosbags raises several types for a damaged file; all mean the same here
        raise HybridnavError(
            f"{path}: not a readable ROS bag ({type(exc).__name__}: {exc}); re-copy it, reindex a ROS 1 bag "
            "with `rosbag reindex`, or pass a ROS 2 bag as its folder (the one with metadata.yaml)"
        ) from exc
    try:
        yield reader
    finally:
        reader.close()


def check_topics(path: Path, reader: Any, topics: TopicsFile) -> None:
    """Refuse an empty bag, a missing topic (naming the bag's closest ones) or an unsupported type."""
    if reader.message_count == 0:
        raise HybridnavError(f"{path}: the bag holds no messages; record the topics again (or pass another bag)")
    present = {name: info.msgtype for name, info in reader.topics.items()}
    for key, topic in topics.streams().items():
        if topic not in present:
            # A topic of the right type is the likeliest intended one, however its name differs.
            fitting = [name for name, msgtype in present.items() if msgtype in SUPPORTED[key]]
            close = difflib.get_close_matches(topic, fitting, n=3, cutoff=0.0) or difflib.get_close_matches(
                topic, list(present), n=3, cutoff=0.4
            )
            named = ", ".join(f"{name} ({present[name]})" for name in close or sorted(present))
            hint = f"closest in the bag: {named}" if close else f"the bag has {named}"
            raise HybridnavError(f"{where(path, topic)}: no such topic for key '{key}'; {hint}")
        if present[topic] not in SUPPORTED[key]:
            raise HybridnavError(
                f"{where(path, topic)}: message type {present[topic]} is not supported for key '{key}'; "
                f"it takes {' or '.join(SUPPORTED[key])}"
            )
        if reader.topics[topic].msgcount == 0:
            raise HybridnavError(f"{where(path, topic)}: the topic (key '{key}') has no messages")


def stamp(msg: Any, bag_ns: int) -> float:
    """Seconds: the header stamp when the message has a set one, else when the bag received it."""
    header = getattr(msg, "header", None)
    if header is not None and (header.stamp.sec or header.stamp.nanosec):
        return header.stamp.sec + header.stamp.nanosec * 1e-9
    return bag_ns * 1e-9


def _yaw_pitch_roll(q: Any) -> tuple[float, float, float]:
    """ZYX Euler angles of a geometry_msgs/Quaternion."""
    yaw = math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (q.w * q.y - q.z * q.x))))
    roll = math.atan2(2 * (q.w * q.x + q.y * q.z), 1 - 2 * (q.x * q.x + q.y * q.y))
    return yaw, pitch, roll


def _odometry(msg: Any) -> dict[str, float]:
    p, twist = msg.pose.pose.position, msg.twist.twist
    yaw, _, _ = _yaw_pitch_roll(msg.pose.pose.orientation)
    return {"x": p.x, "y": p.y, "z": p.z, "yaw": yaw, "v": twist.linear.x, "omega": twist.angular.z}


def _gnss(msg: Any) -> dict[str, float]:
    cov = np.asarray(msg.position_covariance, dtype=np.float64)
    known = msg.position_covariance_type != 0 and cov.size == 9  # COVARIANCE_TYPE_UNKNOWN
    std = math.sqrt(max(cov[0], cov[4], 0.0)) if known else 0.0
    return {"lat": msg.latitude, "lon": msg.longitude, "status": msg.status.status, "std": std}


def _imu(msg: Any) -> dict[str, float]:
    _, pitch, roll = _yaw_pitch_roll(msg.orientation)
    return {"roll": roll, "pitch": -pitch}  # ROS pitch > 0 is nose down; RECON's imu/pitch is nose up


def _cmd_vel(msg: Any) -> dict[str, float]:
    twist = getattr(msg, "twist", msg)  # TwistStamped wraps the Twist
    return {"v": twist.linear.x, "omega": twist.angular.z}


COLUMNS = {"odometry": _odometry, "gnss": _gnss, "imu": _imu, "cmd_vel": _cmd_vel}


def _stream(rows: list[tuple[float, dict[str, float]]]) -> Stream:
    rows.sort(key=lambda r: r[0])
    t = np.array([r[0] for r in rows], dtype=np.float64)
    names = rows[0][1].keys() if rows else ()
    return Stream(t, {n: np.array([r[1][n] for r in rows], dtype=np.float64) for n in names})


def read_contents(path: Path, reader: Any, topics: TopicsFile) -> BagContents:
    """First pass: every message but the images' pixels (only the camera's stamps are kept)."""
    wanted = topics.streams()
    by_topic = {topic: key for key, topic in wanted.items()}
    connections = [c for c in reader.connections if c.topic in by_topic or c.topic == TF_STATIC]
    rows: dict[str, list[tuple[float, dict[str, float]]]] = {k: [] for k in COLUMNS if k in wanted}
    camera_t, camera_info, camera_frame, tf_static = [], None, "", []
    try:
        for conn, bag_ns, raw in reader.messages(connections=connections):
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic == TF_STATIC:
                tf_static.extend(msg.transforms)
                continue
            key = by_topic[conn.topic]
            if key == "camera":
                camera_t.append(stamp(msg, bag_ns))
                camera_frame = camera_frame or msg.header.frame_id
            elif key == "camera_info":
                camera_info = camera_info or msg
            else:
                rows[key].append((stamp(msg, bag_ns), COLUMNS[key](msg)))
    except Exception as exc:  # a truncated chunk or a message that does not decode
        raise HybridnavError(
            f"{path}: a message does not decode ({type(exc).__name__}: {exc}); the bag is damaged"
        ) from exc
    return BagContents(
        start_s=reader.start_time * 1e-9,
        end_s=reader.end_time * 1e-9,
        camera_t=np.asarray(camera_t, dtype=np.float64),
        camera_info=camera_info,
        camera_frame=camera_frame,
        streams={k: _stream(v) for k, v in rows.items()},
        tf_static=tf_static,
    )


def read_images(path: Path, reader: Any, topic: str, wanted: set[int]) -> Iterator[tuple[int, Any]]:
    """Second pass: the camera messages whose index (in bag order) is wanted, deserialized."""
    connections = [c for c in reader.connections if c.topic == topic]
    try:
        for i, (conn, _, raw) in enumerate(reader.messages(connections=connections)):
            if i in wanted:
                yield i, reader.deserialize(raw, conn.msgtype)
    except Exception as exc:
        raise HybridnavError(f"{where(path, topic)}: an image does not decode ({type(exc).__name__}: {exc})") from exc
