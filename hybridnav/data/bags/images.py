"""A ROS image message as an RGB array (OpenCV decodes compressed ones; raw ones are reshaped)."""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from hybridnav.errors import HybridnavError

# Raw encodings → (channels, conversion to RGB, or None when already RGB).
RAW = {
    "rgb8": (3, None),
    "bgr8": (3, cv2.COLOR_BGR2RGB),
    "rgba8": (4, cv2.COLOR_RGBA2RGB),
    "bgra8": (4, cv2.COLOR_BGRA2RGB),
    "mono8": (1, cv2.COLOR_GRAY2RGB),
    "8UC1": (1, cv2.COLOR_GRAY2RGB),
    "8UC3": (3, cv2.COLOR_BGR2RGB),  # OpenCV's own order, as cv_bridge writes it
}


def decode_image(msg: Any, where: str) -> np.ndarray:
    """(H, W, 3) uint8 RGB; an encoding we cannot turn into colour is one HybridnavError naming it."""
    if not hasattr(msg, "encoding"):  # sensor_msgs/CompressedImage
        bgr = cv2.imdecode(np.asarray(msg.data, dtype=np.uint8), cv2.IMREAD_COLOR)
        if bgr is None:
            raise HybridnavError(f"{where}: a compressed image ({msg.format}) does not decode; the bag is damaged")
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    if msg.encoding not in RAW:
        raise HybridnavError(
            f"{where}: image encoding '{msg.encoding}' is not supported; it takes {', '.join(RAW)} "
            "(or a sensor_msgs/CompressedImage topic)"
        )
    channels, conversion = RAW[msg.encoding]
    rows = np.asarray(msg.data, dtype=np.uint8).reshape(msg.height, msg.step)
    image = rows[:, : msg.width * channels].reshape(msg.height, msg.width, channels)
    return np.ascontiguousarray(image if conversion is None else cv2.cvtColor(image, conversion))
