"""The camera of a bag: its CameraInfo as a pinhole CameraModel, and undoing its lens distortion.

The models (LBPM's BEV lift above all) assume a pinhole camera, so a distorted image is remapped
onto the pinhole camera with the same K: plumb_bob (and its 8-coefficient rational_polynomial
form) with cv2.undistort, equidistant (fisheye) with cv2.fisheye.undistortImage. The imported file
stores that pinhole model, so nothing downstream needs to know the lens.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from hybridnav.errors import HybridnavError, where
from hybridnav.types import CameraModel

PINHOLE_MODELS = ("plumb_bob", "rational_polynomial")
FISHEYE_MODELS = ("equidistant", "fisheye")


def _field(msg: Any, name: str) -> np.ndarray:
    """CameraInfo's arrays are K, D in ROS 1 and k, d in ROS 2."""
    value = getattr(msg, name, None)
    return np.asarray(getattr(msg, name.upper()) if value is None else value)


def intrinsics(info: Any) -> tuple[np.ndarray, np.ndarray, str]:
    """(K 3x3, distortion coefficients, model name) of a CameraInfo."""
    k = _field(info, "k").astype(np.float64).reshape(3, 3)
    d = _field(info, "d").astype(np.float64).reshape(-1)
    return k, d, str(info.distortion_model)


def undistorter(path: Path, topic: str, info: Any) -> Callable[[np.ndarray], np.ndarray]:
    """A function taking a distorted image to the pinhole camera with the same K (identity when undistorted)."""
    k, d, model = intrinsics(info)
    if not np.any(d):
        return lambda image: image
    if model in PINHOLE_MODELS:
        return lambda image: cv2.undistort(image, k, d, None, k)
    if model in FISHEYE_MODELS:
        if d.size < 4:
            raise HybridnavError(f"{where(path, topic)}: equidistant distortion needs 4 coefficients, got {d.size}")
        return lambda image: cv2.fisheye.undistortImage(image, k, d[:4], Knew=k)
    raise HybridnavError(
        f"{where(path, topic)}: distortion model '{model}' is not supported; "
        f"it takes {', '.join(PINHOLE_MODELS + FISHEYE_MODELS)} (or all-zero coefficients)"
    )


def camera_model(info: Any, cam_to_robot: np.ndarray) -> CameraModel:
    """The pinhole camera the undistorted images are seen through."""
    k, _, _ = intrinsics(info)
    return CameraModel(int(info.width), int(info.height), k[0, 0], k[1, 1], k[0, 2], k[1, 2], cam_to_robot)
