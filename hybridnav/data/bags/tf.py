"""The camera's pose on the robot from /tf_static: the chain of static transforms from the robot frame.

ROS puts an image in its camera's optical frame (x right, y down, z forward, REP 103), which is the
camera frame CameraModel.cam_to_robot starts from, so the chain from the robot frame to the image's
frame_id is exactly the transform LBPM's lift needs.
"""

from __future__ import annotations

from typing import Any

import numpy as np


def _matrix(transform: Any) -> np.ndarray:
    """4x4 of a geometry_msgs/Transform: child-frame points to the parent frame."""
    t, q = transform.translation, transform.rotation
    x, y, z, w = q.x, q.y, q.z, q.w
    n = x * x + y * y + z * z + w * w
    s = 2.0 / n if n > 0 else 0.0
    m = np.eye(4)
    m[:3, :3] = [
        [1 - s * (y * y + z * z), s * (x * y - z * w), s * (x * z + y * w)],
        [s * (x * y + z * w), 1 - s * (x * x + z * z), s * (y * z - x * w)],
        [s * (x * z - y * w), s * (y * z + x * w), 1 - s * (x * x + y * y)],
    ]
    m[:3, 3] = [t.x, t.y, t.z]
    return m


def _name(frame: str) -> str:
    return frame.lstrip("/")  # ROS 1 allowed a leading slash


def camera_to_robot(transforms: list[Any], robot_frame: str, camera_frame: str) -> np.ndarray | None:
    """T_robot_camera composed along the parents of camera_frame, or None when robot_frame is not among them."""
    parent = {_name(ts.child_frame_id): (_name(ts.header.frame_id), _matrix(ts.transform)) for ts in transforms}
    frame, chain = _name(camera_frame), np.eye(4)
    for _ in range(len(parent) + 1):  # a cycle in a broken tree ends the walk
        if frame == _name(robot_frame):
            return chain
        if frame not in parent:
            return None
        frame, link = parent[frame]
        chain = link @ chain
    return None
