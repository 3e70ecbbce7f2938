"""The robot's front camera: one spec that yields both the MJCF camera and the CameraModel.

Deriving both from the same numbers keeps the exposed intrinsics and extrinsics exactly what
MuJoCo renders, which the BEV lift depends on. MuJoCo cameras look down their -z with y up;
the CameraModel frame is OpenCV's (x right, y down, z forward).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hybridnav.errors import HybridnavError
from hybridnav.types import CameraModel


@dataclass(frozen=True)
class FrontCameraSpec:
    width: int = 128
    height: int = 96
    hfov_deg: float = 100.0  # close to RECON's wide-angle front camera
    x_offset: float = 0.3  # metres ahead of the robot origin
    z_height: float = 0.9  # metres above the ground (RECON's camera is at 0.95 m)
    pitch_deg: float = 8.0  # tilted down so more ground is in view for the BEV lift

    def __post_init__(self) -> None:
        if self.width < 8 or self.height < 8:
            raise HybridnavError(f"world parameters image_width/image_height = {self.width}x{self.height}: "
                                 "need at least 8x8 pixels")
        if not 10.0 <= self.hfov_deg <= 160.0:
            raise HybridnavError(f"world parameter hfov_deg = {self.hfov_deg}: use a horizontal field of view "
                                 "between 10 and 160 degrees")

    @property
    def focal(self) -> float:
        """fx = fy in pixels; MuJoCo renders square pixels, so one focal length serves both."""
        return (self.width / 2.0) / math.tan(math.radians(self.hfov_deg) / 2.0)

    @property
    def fovy_deg(self) -> float:
        """The vertical field of view MuJoCo takes, chosen so that fy equals `focal` exactly."""
        return math.degrees(2.0 * math.atan((self.height / 2.0) / self.focal))

    def _axes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(right, up, forward) unit vectors of the camera in the robot frame."""
        p = math.radians(self.pitch_deg)
        forward = np.array([math.cos(p), 0.0, -math.sin(p)])
        up = np.array([math.sin(p), 0.0, math.cos(p)])
        right = np.array([0.0, -1.0, 0.0])
        return right, up, forward

    def mjcf_attributes(self) -> str:
        right, up, _ = self._axes()
        xyaxes = " ".join(f"{v:.9f}" for v in (*right, *up))
        return f'pos="{self.x_offset} 0 {self.z_height}" xyaxes="{xyaxes}" fovy="{self.fovy_deg:.9f}"'

    def sky_rows(self) -> np.ndarray:
        """(H, 3) uint8 sky colour per image row: pale at the horizon, bluer with elevation."""
        rows = (np.arange(self.height) - (self.height - 1) / 2.0) / self.focal
        rays = self.model().cam_to_robot[:3, :3] @ np.stack([np.zeros_like(rows), rows, np.ones_like(rows)])
        elevation = np.clip(rays[2] / np.linalg.norm(rays, axis=0) * 1.5, 0.0, 1.0)[:, None]
        horizon, zenith = np.array([235.0, 240.0, 245.0]), np.array([120.0, 160.0, 215.0])
        return (horizon + elevation * (zenith - horizon)).astype(np.uint8)

    def model(self) -> CameraModel:
        """Intrinsics with pixel centres at integer coordinates (OpenCV), plus cam_to_robot."""
        right, up, forward = self._axes()
        cam_to_robot = np.eye(4)
        cam_to_robot[:3, 0], cam_to_robot[:3, 1], cam_to_robot[:3, 2] = right, -up, forward
        cam_to_robot[:3, 3] = (self.x_offset, 0.0, self.z_height)
        f = self.focal
        return CameraModel(self.width, self.height, f, f, (self.width - 1) / 2.0, (self.height - 1) / 2.0, cam_to_robot)
